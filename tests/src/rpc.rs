//! Talking to a coordinator over real gRPC.
//!
//! [`connect`] retries until the server answers (never a fixed sleep); [`Clients`]
//! holds the generated clients on one channel; [`watch_to_end`] follows a campaign
//! through `WatchCampaign` until its stream ends; [`FrontBits`] is a front reduced to
//! bit patterns (`f64::to_bits`), so two fronts compare equal only if identical bit
//! for bit.

use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_proto::v1::campaign_service_client::CampaignServiceClient;
use flapfarm_proto::v1::query_service_client::QueryServiceClient;
use flapfarm_proto::v1::worker_service_client::WorkerServiceClient;
use tokio_stream::StreamExt;
use tonic::transport::{Channel, Endpoint};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_reflection::pb::v1 as refl;

use crate::{Error, Result};

/// Connect to `url` (e.g. `http://127.0.0.1:PORT`), retrying for up to `timeout`.
pub async fn connect(url: &str, timeout: Duration) -> Result<Channel> {
    let endpoint = Endpoint::from_shared(url.to_string())
        .map_err(|e| Error::Connect {
            url: url.into(),
            message: e.to_string(),
        })?
        .connect_timeout(Duration::from_secs(2));
    let deadline = Instant::now() + timeout;
    loop {
        match endpoint.connect().await {
            Ok(ch) => return Ok(ch),
            Err(e) if Instant::now() >= deadline => {
                return Err(Error::Connect {
                    url: url.into(),
                    message: format!("{e:?}"),
                });
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}

/// The coordinator's clients on one channel.
#[derive(Debug, Clone)]
pub struct Clients {
    /// `flapfarm.v1.CampaignService`.
    pub campaigns: CampaignServiceClient<Channel>,
    /// `flapfarm.v1.WorkerService`.
    pub workers: WorkerServiceClient<Channel>,
    /// `flapfarm.v1.QueryService`.
    pub query: QueryServiceClient<Channel>,
    /// `grpc.health.v1.Health`.
    pub health: HealthClient<Channel>,
    /// The channel itself.
    pub channel: Channel,
}

impl Clients {
    /// Connect (with retry, up to 30 s) and build every client.
    pub async fn connect(url: &str) -> Result<Clients> {
        let channel = connect(url, Duration::from_secs(30)).await?;
        Ok(Clients::on(channel))
    }

    /// Every client on `channel`; outgoing and incoming messages up to 64 MiB (the
    /// server's own limits are what is tested).
    pub fn on(channel: Channel) -> Clients {
        const BIG: usize = 64 << 20;
        Clients {
            campaigns: CampaignServiceClient::new(channel.clone())
                .max_decoding_message_size(BIG)
                .max_encoding_message_size(BIG),
            workers: WorkerServiceClient::new(channel.clone())
                .max_decoding_message_size(BIG)
                .max_encoding_message_size(BIG),
            query: QueryServiceClient::new(channel.clone()).max_decoding_message_size(BIG),
            health: HealthClient::new(channel.clone()),
            channel,
        }
    }

    /// Submit a campaign config; the stored campaign.
    pub async fn submit(&mut self, config_toml: &str) -> Result<v1::Campaign> {
        self.campaigns
            .submit_campaign(v1::SubmitCampaignRequest {
                config_toml: config_toml.into(),
            })
            .await
            .map(tonic::Response::into_inner)
            .map_err(|s| Error::rpc("SubmitCampaign", s))
    }

    /// One campaign.
    pub async fn campaign(&mut self, id: i64) -> Result<v1::Campaign> {
        self.campaigns
            .get_campaign(v1::GetCampaignRequest { campaign_id: id })
            .await
            .map(tonic::Response::into_inner)
            .map_err(|s| Error::rpc("GetCampaign", s))
    }

    /// The latest front of a campaign.
    pub async fn front(&mut self, id: i64) -> Result<v1::Front> {
        self.campaigns
            .get_front(v1::GetFrontRequest {
                campaign_id: id,
                generation: None,
            })
            .await
            .map(tonic::Response::into_inner)
            .map_err(|s| Error::rpc("GetFront", s))
    }

    /// The overall health status (service "").
    pub async fn health(&mut self) -> Result<ServingStatus> {
        let r = self
            .health
            .check(HealthCheckRequest {
                service: String::new(),
            })
            .await
            .map_err(|s| Error::rpc("Health.Check", s))?;
        Ok(ServingStatus::try_from(r.into_inner().status).unwrap_or(ServingStatus::Unknown))
    }
}

/// Services listed by gRPC reflection v1 on `channel`.
pub async fn reflection_services(channel: Channel) -> Result<Vec<String>> {
    let mut client = refl::server_reflection_client::ServerReflectionClient::new(channel);
    let request = refl::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(
            refl::server_reflection_request::MessageRequest::ListServices(String::new()),
        ),
    };
    let mut stream = client
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .map_err(|s| Error::rpc("ServerReflectionInfo", s))?
        .into_inner();
    let mut names = Vec::new();
    while let Some(msg) = stream.next().await {
        let msg = msg.map_err(|s| Error::rpc("ServerReflectionInfo stream", s))?;
        if let Some(refl::server_reflection_response::MessageResponse::ListServicesResponse(l)) =
            msg.message_response
        {
            names.extend(l.service.into_iter().map(|s| s.name));
        }
    }
    Ok(names)
}

/// How a watch ended.
#[derive(Debug)]
pub enum WatchEnd {
    /// The stream ended normally (the campaign finished, failed or was cancelled).
    Ended,
    /// The stream broke (e.g. the coordinator was killed): the status.
    Broken(Box<tonic::Status>),
    /// `on_progress` asked to stop watching.
    Stopped,
}

/// Follow campaign `id` until its stream ends, calling `on_progress` for every message
/// (return `false` to stop early). Fails if nothing ends within `timeout`.
pub async fn watch_to_end(
    clients: &mut Clients,
    id: i64,
    timeout: Duration,
    mut on_progress: impl FnMut(&v1::CampaignProgress) -> bool,
) -> Result<WatchEnd> {
    let run = async {
        let mut stream = match clients
            .campaigns
            .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
            .await
        {
            Ok(r) => r.into_inner(),
            Err(s) => return Err(Error::rpc("WatchCampaign", s)),
        };
        while let Some(msg) = stream.next().await {
            match msg {
                Ok(p) => {
                    if !on_progress(&p) {
                        return Ok(WatchEnd::Stopped);
                    }
                }
                Err(s) => return Ok(WatchEnd::Broken(Box::new(s))),
            }
        }
        Ok(WatchEnd::Ended)
    };
    tokio::time::timeout(timeout, run)
        .await
        .map_err(|_| Error::Timeout {
            what: format!("campaign {id}'s watch stream to end"),
            seconds: timeout.as_secs_f64(),
        })?
}

/// Poll `GetCampaign` until the campaign is finished (or failed/cancelled); its last state.
pub async fn wait_until_done(
    clients: &mut Clients,
    id: i64,
    timeout: Duration,
) -> Result<v1::Campaign> {
    let deadline = Instant::now() + timeout;
    loop {
        let c = clients.campaign(id).await?;
        let status = v1::CampaignStatus::try_from(c.status).unwrap_or_default();
        if matches!(
            status,
            v1::CampaignStatus::Finished
                | v1::CampaignStatus::Failed
                | v1::CampaignStatus::Cancelled
        ) {
            return Ok(c);
        }
        if Instant::now() >= deadline {
            return Err(Error::Timeout {
                what: format!("campaign {id} to finish (last: {c:?})"),
                seconds: timeout.as_secs_f64(),
            });
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// One front member as bit patterns.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct MemberBits {
    /// Generation of the individual.
    pub generation: u32,
    /// Index within its generation.
    pub index: u32,
    /// `f64::to_bits` of each gene.
    pub genes: Vec<u64>,
    /// `f64::to_bits` of each objective.
    pub objectives: Vec<u64>,
}

/// A front as bit patterns, members sorted by key, so `==` is bit-for-bit identity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrontBits {
    /// Members, sorted.
    pub members: Vec<MemberBits>,
}

impl FrontBits {
    /// Members given as (generation, index, genes, objectives).
    pub fn new(members: impl IntoIterator<Item = (u32, u32, Vec<f64>, Vec<f64>)>) -> Self {
        let mut members: Vec<MemberBits> = members
            .into_iter()
            .map(|(generation, index, genes, objectives)| MemberBits {
                generation,
                index,
                genes: genes.iter().map(|g| g.to_bits()).collect(),
                objectives: objectives.iter().map(|o| o.to_bits()).collect(),
            })
            .collect();
        members.sort();
        FrontBits { members }
    }

    /// Number of members.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// True if there are none.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }
}

impl From<&v1::Front> for FrontBits {
    fn from(f: &v1::Front) -> Self {
        FrontBits::new(
            f.members
                .iter()
                .map(|m| (m.generation, m.index, m.genes.clone(), m.objectives.clone())),
        )
    }
}
