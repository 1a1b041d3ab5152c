//! The tonic handlers: thin adapters from the wire to [`Farm`] and the [`Store`], with
//! every failure a gRPC status carrying a sentence (see `From<Error> for Status` in
//! [`crate::error`]).
//!
//! The caller's identity ([`flapfarm_rpc::security::Caller`], put in the request by
//! the server's auth layer) is the `actor` of the `campaign.submitted`,
//! `campaign.cancelled` and `campaign.resumed` events. [`CampaignSvc`] enforces the campaign-size limits and
//! the number of `WatchCampaign` streams each identity may hold ([`ServerLimits`]).

use std::collections::HashMap;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use flapfarm_proto::v1;
use flapfarm_proto::v1::campaign_service_server::CampaignService;
use flapfarm_proto::v1::query_service_server::QueryService;
use flapfarm_proto::v1::worker_service_server::WorkerService;
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

use flapfarm_rpc::telemetry::logged;

use super::{Event, Farm};
use crate::campaign::{Progress, lineage};
use crate::config::ServerLimits;
use crate::{Error, Result};
use eval::{CampaignConfig, Evaluator};
use store::{CampaignId, CampaignStatus, Cell, QueryOptions, Store};

/// `flapfarm.v1.WorkerService`.
#[derive(Clone)]
pub struct WorkerSvc(pub Farm);

/// `flapfarm.v1.CampaignService`.
#[derive(Clone)]
pub struct CampaignSvc {
    farm: Farm,
    limits: ServerLimits,
    /// Bytes of config text one `ListCampaigns` answer may carry in all.
    listed_config_budget_bytes: usize,
    /// Open `WatchCampaign` streams per caller name.
    watchers: Arc<Mutex<HashMap<String, u32>>>,
}

impl CampaignSvc {
    /// The service over `farm`, holding clients to `limits`, its answers within
    /// `max_message_bytes`.
    pub fn new(farm: Farm, limits: ServerLimits, max_message_bytes: usize) -> CampaignSvc {
        CampaignSvc {
            farm,
            limits,
            // Half the message for config text leaves the rest for the other fields.
            listed_config_budget_bytes: max_message_bytes / 2,
            watchers: Arc::default(),
        }
    }
}

/// One of a caller's limited slots (an open `WatchCampaign` stream, a running
/// `Query`); released when dropped.
struct CallerSlot {
    watchers: Arc<Mutex<HashMap<String, u32>>>,
    name: String,
}

/// What a caller holds slots of, for the refusal's sentence: the things and the limit.
struct SlotKind {
    what: &'static str,
    limit: &'static str,
}

const WATCH_STREAMS: SlotKind = SlotKind {
    what: "WatchCampaign streams",
    limit: "max_watch_streams_per_client",
};

const RUNNING_QUERIES: SlotKind = SlotKind {
    what: "running queries",
    limit: "max_queries_per_client",
};

/// Whose quota a call counts against: its token's name; on a server without tokens
/// (every caller `anonymous`) its connection, so that one client cannot use up the
/// quota of every other.
fn quota_owner<T>(req: &Request<T>) -> String {
    let caller = flapfarm_rpc::security::caller(req);
    let anonymous = flapfarm_rpc::security::Caller::anonymous();
    match req.remote_addr() {
        Some(peer) if caller.role.is_none() && caller.name == anonymous.name => {
            format!("{}@{peer}", caller.name)
        }
        _ => caller.name,
    }
}

impl CallerSlot {
    fn take(
        watchers: &Arc<Mutex<HashMap<String, u32>>>,
        name: &str,
        max: u32,
        kind: &SlotKind,
    ) -> Result<CallerSlot, Status> {
        let mut w = watchers.lock().unwrap_or_else(|p| p.into_inner());
        let n = w.entry(name.to_string()).or_insert(0);
        if *n >= max {
            return Err(Status::resource_exhausted(format!(
                "{name:?} already holds {n} {}, the limit {} = {max}; wait for one to end",
                kind.what, kind.limit
            )));
        }
        *n += 1;
        Ok(CallerSlot {
            watchers: watchers.clone(),
            name: name.to_string(),
        })
    }
}

impl Drop for CallerSlot {
    fn drop(&mut self) {
        let mut w = self.watchers.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(n) = w.get_mut(&self.name) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                w.remove(&self.name);
            }
        }
    }
}

/// `flapfarm.v1.QueryService`: read-only SQL, on its own read-only connection pool.
#[derive(Clone)]
pub struct QuerySvc {
    store: Store,
    limits: ServerLimits,
    /// Running queries per caller name.
    running: Arc<Mutex<HashMap<String, u32>>>,
}

impl QuerySvc {
    /// The service over the read-only `store`, holding callers to `limits`
    /// (`query_timeout_ms`, `max_queries_per_client`).
    pub fn new(store: Store, limits: ServerLimits) -> QuerySvc {
        QuerySvc {
            store,
            limits,
            running: Arc::default(),
        }
    }

    /// `Query`: the caller's slot, the row limit, then the read-only store.
    async fn run_query(
        &self,
        req: Request<v1::QueryRequest>,
    ) -> Result<Response<v1::QueryResponse>, Status> {
        let _slot = CallerSlot::take(
            &self.running,
            &quota_owner(&req),
            self.limits.max_queries_per_client,
            &RUNNING_QUERIES,
        )?;
        let r = req.get_ref();
        let max = match r.max_rows {
            0 => DEFAULT_ROWS,
            n if n > MAX_ROWS => {
                return Err(Error::invalid("max_rows", format!("{n} exceeds {MAX_ROWS}")).into());
            }
            n => n,
        } as usize;
        let opts = QueryOptions {
            max_rows: Some(max),
            timeout: Some(Duration::from_millis(self.limits.query_timeout_ms)),
        };
        let (result, truncated) = self.store.query_read_only_with(&r.sql, opts).await?;
        let rows = result
            .rows
            .into_iter()
            .map(|row| v1::Row {
                values: row
                    .into_iter()
                    .map(|c| v1::Value {
                        kind: Some(match c {
                            Cell::Null => v1::value::Kind::Null(true),
                            Cell::Int(i) => v1::value::Kind::Integer(i),
                            Cell::Real(x) => v1::value::Kind::Real(x),
                            Cell::Bool(b) => v1::value::Kind::Integer(i64::from(b)),
                            Cell::Text(t) => v1::value::Kind::Text(t),
                            Cell::Json(j) => v1::value::Kind::Text(j.to_string()),
                            Cell::Blob(b) => v1::value::Kind::Text(
                                b.iter().map(|x| format!("{x:02x}")).collect(),
                            ),
                        }),
                    })
                    .collect(),
            })
            .collect();
        Ok(Response::new(v1::QueryResponse {
            columns: result.columns,
            rows,
            truncated,
        }))
    }
}

#[tonic::async_trait]
impl WorkerService for WorkerSvc {
    // No name or host name in the span: they are the caller's text, checked inside.
    #[tracing::instrument(skip_all)]
    async fn register(
        &self,
        req: Request<v1::RegisterRequest>,
    ) -> Result<Response<v1::RegisterResponse>, Status> {
        logged(self.0.register(req.get_ref()).await.map_err(Status::from)).map(Response::new)
    }

    type WorkStream = WorkStream;

    async fn work(
        &self,
        req: Request<Streaming<v1::WorkerMessage>>,
    ) -> Result<Response<WorkStream>, Status> {
        let inbound = req.into_inner();
        let (out, rx) = tokio::sync::mpsc::channel(super::stream::OUTBOUND_BUFFER);
        let farm = self.0.clone();
        tokio::spawn(async move { farm.work(inbound, out).await });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn lease(
        &self,
        req: Request<v1::LeaseRequest>,
    ) -> Result<Response<v1::LeaseResponse>, Status> {
        Ok(Response::new(self.0.lease(req.get_ref()).await?))
    }

    #[tracing::instrument(skip_all, fields(worker = req.get_ref().worker_id, results = req.get_ref().results.len()))]
    async fn report(
        &self,
        req: Request<v1::ReportRequest>,
    ) -> Result<Response<v1::ReportResponse>, Status> {
        logged(self.0.report(req.get_ref()).await.map_err(Status::from)).map(Response::new)
    }

    async fn heartbeat(
        &self,
        req: Request<v1::HeartbeatRequest>,
    ) -> Result<Response<v1::HeartbeatResponse>, Status> {
        Ok(Response::new(self.0.heartbeat(req.get_ref())?))
    }

    async fn drain(
        &self,
        req: Request<v1::DrainRequest>,
    ) -> Result<Response<v1::DrainResponse>, Status> {
        Ok(Response::new(self.0.drain(req.get_ref())?))
    }
}

fn wire_status(s: CampaignStatus) -> v1::CampaignStatus {
    match s {
        CampaignStatus::Pending => v1::CampaignStatus::Pending,
        CampaignStatus::Running | CampaignStatus::Paused => v1::CampaignStatus::Running,
        CampaignStatus::Completed => v1::CampaignStatus::Finished,
        CampaignStatus::Cancelled => v1::CampaignStatus::Cancelled,
        CampaignStatus::Failed => v1::CampaignStatus::Failed,
    }
}

/// Milliseconds since the Unix epoch of a time the store wrote (RFC 3339 UTC on both
/// backends, `YYYY-MM-DDTHH:MM:SS.fffZ`). Text the store cannot have written is an
/// internal fault, not a time of 1970.
fn unix_ms(iso: &str) -> Result<i64, Error> {
    let at = time::OffsetDateTime::parse(iso, &time::format_description::well_known::Rfc3339)
        .map_err(|e| Error::Internal {
            reason: format!("the store holds an unreadable time {iso:?}: {e}"),
        })?;
    Ok(i64::try_from(at.unix_timestamp_nanos() / 1_000_000).unwrap_or(i64::MAX))
}

impl CampaignSvc {
    /// `SubmitCampaign`: the limits, then the farm; the caller is the event's actor.
    async fn submit(
        &self,
        req: Request<v1::SubmitCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        let caller = flapfarm_rpc::security::caller(&req);
        let text = &req.get_ref().config_toml;
        self.limits.check_config_size(text.len())?;
        if let Ok(c) = CampaignConfig::from_toml(text) {
            self.limits
                .check_campaign(c.nsga.population_size as u64, c.nsga.generations)?;
            refuse_transfers(&c)?;
        }
        let id = self.farm.submit(text).await?;
        let campaign = self.campaign(id).await?;
        self.log(
            id,
            &caller,
            "campaign.submitted",
            serde_json::json!({ "name": campaign.name, "seed": campaign.seed }),
        )
        .await;
        Ok(Response::new(campaign))
    }

    /// `CancelCampaign`; the caller is the event's actor.
    async fn cancel(
        &self,
        req: Request<v1::CancelCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        let caller = flapfarm_rpc::security::caller(&req);
        let id = CampaignId(req.get_ref().campaign_id);
        self.farm.cancel(id).await?;
        self.log(id, &caller, "campaign.cancelled", serde_json::json!({}))
            .await;
        Ok(Response::new(self.campaign(id).await?))
    }

    /// `ResumeCampaign`; the caller is the `campaign.resumed` event's actor (when it
    /// did start it).
    async fn resume(
        &self,
        req: Request<v1::ResumeCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        let caller = flapfarm_rpc::security::caller(&req);
        let id = CampaignId(req.get_ref().campaign_id);
        if self.farm.resume(id).await? {
            self.log(id, &caller, "campaign.resumed", serde_json::json!({}))
                .await;
        }
        Ok(Response::new(self.campaign(id).await?))
    }

    /// Record `kind` with the caller as actor; the campaign itself is already stored,
    /// so a failure here is logged, not returned.
    async fn log(
        &self,
        id: CampaignId,
        caller: &flapfarm_rpc::security::Caller,
        kind: &str,
        detail: serde_json::Value,
    ) {
        if let Err(e) = self
            .farm
            .store()
            .log_event(Some(id), &caller.actor(), kind, &detail)
            .await
        {
            tracing::error!(campaign = %id, kind, error = %e, "cannot record the event");
        }
    }

    /// Start a stored extension or fork and log `kind`.
    async fn start_derived(
        &self,
        id: CampaignId,
        parent: CampaignId,
        caller: &flapfarm_rpc::security::Caller,
        kind: &str,
    ) -> Result<Response<v1::Campaign>, Status> {
        self.farm.start_stored(id).await?;
        let campaign = self.campaign(id).await?;
        self.log(
            id,
            caller,
            kind,
            serde_json::json!({
                "parent_campaign_id": parent.0,
                "parent_generation": campaign.parent_generation,
                "generations": campaign.generations_total,
            }),
        )
        .await;
        Ok(Response::new(campaign))
    }

    async fn campaign(&self, id: CampaignId) -> Result<v1::Campaign> {
        let store = self.farm.store();
        let row = store.get_campaign(id).await?;
        let total = CampaignConfig::from_toml(&row.config_toml)
            .map(|c| c.nsga.generations)
            .unwrap_or(0);
        let (done, evaluations, hv) = match self.farm.live_progress(id) {
            Some((Some(p), _)) => (p.generation + 1, p.evaluations, p.hypervolume),
            _ => {
                let p = store.campaign_progress(id).await?;
                (
                    u64::from(p.generations_done),
                    p.evaluations,
                    p.hypervolume.unwrap_or(0.0),
                )
            }
        };
        let error = if row.status == CampaignStatus::Failed {
            store
                .events(Some(id))
                .await?
                .into_iter()
                .rev()
                .find(|e| e.kind == "campaign.failed")
                .and_then(|e| {
                    e.detail
                        .get("error")
                        .and_then(|v| v.as_str())
                        .map(String::from)
                })
                .unwrap_or_default()
        } else {
            String::new()
        };
        let lineage = store.campaign_lineage(id).await?;
        Ok(v1::Campaign {
            parent_campaign_id: lineage.map_or(0, |l| l.parent.0),
            parent_generation: lineage.map_or(0, |l| l.parent_generation),
            lineage: lineage.map_or(String::new(), |l| l.kind.as_str().to_string()),
            campaign_id: row.id.0,
            name: row.name,
            status: wire_status(row.status).into(),
            seed: row.seed,
            sim_version: row.sim_version,
            generations_done: u32::try_from(done).unwrap_or(u32::MAX),
            generations_total: u32::try_from(total).unwrap_or(u32::MAX),
            evaluations,
            hypervolume: hv,
            config_toml: row.config_toml,
            error,
            created_unix_ms: unix_ms(&row.created_at)?,
            failure_kind: row
                .failure_kind
                .map_or(String::new(), |k| k.as_str().to_string()),
        })
    }
}

fn progress_message(p: &Progress, status: v1::CampaignStatus, lift: bool) -> v1::CampaignProgress {
    v1::CampaignProgress {
        campaign_id: p.campaign.0,
        generation: u32::try_from(p.generation).unwrap_or(u32::MAX),
        generations_total: u32::try_from(p.generations_total).unwrap_or(u32::MAX),
        evaluations: p.evaluations,
        evaluations_per_s: p.evaluations_per_s,
        hypervolume: p.hypervolume,
        best_lift_n: if lift {
            p.best_first_objective
                .filter(|v| v.is_finite())
                .unwrap_or(0.0)
        } else {
            0.0
        },
        status: status.into(),
    }
}

/// A submitted campaign must not carry `[transfers]`: that section is run by
/// `flapfarm run` (which starts or dials a bench-agent when its campaign ends), never by
/// a coordinator, and accepting it here would drop it without a word.
fn refuse_transfers(c: &CampaignConfig) -> Result<()> {
    if c.transfers.is_some() {
        return Err(Error::invalid(
            "transfers",
            "a [transfers] section runs only under `flapfarm run`; a coordinator does not \
             measure designs on a rig. Remove it, and once the campaign has a front send its \
             designs to a bench-agent with `flapfarm transfer submit --campaign ID --agent URL`",
        ));
    }
    Ok(())
}

/// Default and largest number of campaigns a `ListCampaigns` answers with.
const DEFAULT_LISTED: u32 = 100;
const MAX_LISTED: u32 = 1000;

/// Largest config text a `ListCampaigns` answer carries for one campaign, bytes; a
/// larger one is left empty there (`GetCampaign` has it).
pub const LISTED_CONFIG_MAX_BYTES: usize = 64 * 1024;

/// In a `ListCampaigns` answer, leave `campaign`'s config text empty if it is larger
/// than [`LISTED_CONFIG_MAX_BYTES`] or than what is left of `budget` (bytes of config
/// text the answer may still carry), so that large stored configs cannot make the
/// default listing exceed the message limit.
fn omit_large_config(campaign: &mut v1::Campaign, budget: &mut usize) {
    let n = campaign.config_toml.len();
    if n > LISTED_CONFIG_MAX_BYTES || n > *budget {
        campaign.config_toml.clear();
    } else {
        *budget -= n;
    }
}

type WorkStream = Pin<Box<dyn Stream<Item = Result<v1::CoordinatorMessage, Status>> + Send>>;
type ProgressStream = Pin<Box<dyn Stream<Item = Result<v1::CampaignProgress, Status>> + Send>>;

#[tonic::async_trait]
impl CampaignService for CampaignSvc {
    #[tracing::instrument(skip_all)]
    async fn submit_campaign(
        &self,
        req: Request<v1::SubmitCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        logged(self.submit(req).await)
    }

    async fn list_campaigns(
        &self,
        req: Request<v1::ListCampaignsRequest>,
    ) -> Result<Response<v1::ListCampaignsResponse>, Status> {
        let limit = match req.get_ref().limit {
            0 => DEFAULT_LISTED,
            n if n > MAX_LISTED => {
                return Err(Error::invalid("limit", format!("{n} exceeds {MAX_LISTED}")).into());
            }
            n => n,
        } as usize;
        let mut rows = self
            .farm
            .store()
            .list_campaigns()
            .await
            .map_err(Status::from)?;
        rows.sort_by_key(|c| std::cmp::Reverse(c.id.0));
        let mut budget = self.listed_config_budget_bytes;
        let mut campaigns = Vec::new();
        for c in rows.into_iter().take(limit) {
            let mut campaign = self.campaign(c.id).await?;
            omit_large_config(&mut campaign, &mut budget);
            campaigns.push(campaign);
        }
        Ok(Response::new(v1::ListCampaignsResponse { campaigns }))
    }

    async fn get_campaign(
        &self,
        req: Request<v1::GetCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        Ok(Response::new(
            self.campaign(CampaignId(req.get_ref().campaign_id)).await?,
        ))
    }

    type WatchCampaignStream = ProgressStream;

    async fn watch_campaign(
        &self,
        req: Request<v1::WatchCampaignRequest>,
    ) -> Result<Response<Self::WatchCampaignStream>, Status> {
        let slot = CallerSlot::take(
            &self.watchers,
            &quota_owner(&req),
            self.limits.max_watch_streams_per_client,
            &WATCH_STREAMS,
        )?;
        let id = CampaignId(req.get_ref().campaign_id);
        let row = self.farm.store().get_campaign(id).await?;
        let lift = CampaignConfig::from_toml(&row.config_toml)
            .ok()
            .and_then(|c| Evaluator::new(&c).ok())
            .is_some_and(|e| matches!(e, Evaluator::Wing { .. }));
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        match self.farm.subscribe(id) {
            Some((latest, mut events)) => {
                tokio::spawn(async move {
                    // The slot is held while the stream is open.
                    let _slot = slot;
                    if let Some(p) = latest
                        && tx
                            .send(Ok(progress_message(&p, v1::CampaignStatus::Running, lift)))
                            .await
                            .is_err()
                    {
                        return;
                    }
                    loop {
                        // A client that went away releases its slot now, not at the
                        // next progress message.
                        let ev = tokio::select! {
                            ev = events.recv() => ev,
                            () = tx.closed() => return,
                        };
                        match ev {
                            Ok(Event::Progress(p)) => {
                                let done = p.generation + 1 >= p.generations_total;
                                let status = if done {
                                    v1::CampaignStatus::Finished
                                } else {
                                    v1::CampaignStatus::Running
                                };
                                if tx
                                    .send(Ok(progress_message(&p, status, lift)))
                                    .await
                                    .is_err()
                                {
                                    return;
                                }
                            }
                            Ok(Event::Finished(..)) => return,
                            Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                                tracing::warn!(campaign = %id, skipped = n, "a slow watcher missed progress messages");
                            }
                            Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                        }
                    }
                });
            }
            None => {
                // Not running here: one message with where it stands, then the end.
                let p = self.farm.store().campaign_progress(id).await?;
                let total = CampaignConfig::from_toml(&row.config_toml)
                    .map(|c| c.nsga.generations)
                    .unwrap_or(0);
                let msg = v1::CampaignProgress {
                    campaign_id: id.0,
                    generation: p.generations_done.saturating_sub(1),
                    generations_total: u32::try_from(total).unwrap_or(u32::MAX),
                    evaluations: p.evaluations,
                    evaluations_per_s: 0.0,
                    hypervolume: p.hypervolume.unwrap_or(0.0),
                    best_lift_n: 0.0,
                    status: wire_status(row.status).into(),
                };
                let _ = tx.send(Ok(msg)).await;
            }
        }
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    #[tracing::instrument(skip_all, fields(campaign = req.get_ref().campaign_id))]
    async fn cancel_campaign(
        &self,
        req: Request<v1::CancelCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        logged(self.cancel(req).await)
    }

    #[tracing::instrument(skip_all, fields(campaign = req.get_ref().campaign_id))]
    async fn resume_campaign(
        &self,
        req: Request<v1::ResumeCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        logged(self.resume(req).await)
    }

    #[tracing::instrument(skip_all, err, fields(campaign = req.get_ref().campaign_id))]
    async fn extend_campaign(
        &self,
        req: Request<v1::ExtendCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        let caller = flapfarm_rpc::security::caller(&req);
        let r = req.get_ref();
        let parent = CampaignId(r.campaign_id);
        let id = lineage::extend(self.farm.store(), &self.limits, parent, r.generations).await?;
        self.start_derived(id, parent, &caller, "campaign.extended")
            .await
    }

    #[tracing::instrument(skip_all, err, fields(campaign = req.get_ref().campaign_id))]
    async fn fork_campaign(
        &self,
        req: Request<v1::ForkCampaignRequest>,
    ) -> Result<Response<v1::Campaign>, Status> {
        let caller = flapfarm_rpc::security::caller(&req);
        let r = req.get_ref();
        let parent = CampaignId(r.campaign_id);
        let config = (!r.config_toml.is_empty()).then_some(r.config_toml.as_str());
        let id = lineage::fork(
            self.farm.store(),
            &self.limits,
            parent,
            r.from_generation,
            config,
            &r.set,
        )
        .await?;
        self.start_derived(id, parent, &caller, "campaign.forked")
            .await
    }

    async fn get_front(
        &self,
        req: Request<v1::GetFrontRequest>,
    ) -> Result<Response<v1::Front>, Status> {
        let id = CampaignId(req.get_ref().campaign_id);
        let store = self.farm.store();
        let row = store.get_campaign(id).await?;
        let evaluator = CampaignConfig::from_toml(&row.config_toml)
            .ok()
            .and_then(|c| Evaluator::new(&c).ok());
        let names = evaluator
            .as_ref()
            .map(|e| e.objective_names())
            .unwrap_or_default();
        let gene_names = evaluator.map(|e| e.gene_names()).unwrap_or_default();
        let Some(front) = store.front_details(id, req.get_ref().generation).await? else {
            return Err(Status::not_found(match req.get_ref().generation {
                Some(g) => format!("campaign {id} has not completed generation {g}"),
                None => format!("campaign {id} has not completed a generation yet"),
            }));
        };
        Ok(Response::new(v1::Front {
            campaign_id: id.0,
            generation: front.generation,
            objective_names: names,
            gene_names,
            hypervolume: front.hypervolume.unwrap_or(0.0),
            members: front
                .members
                .into_iter()
                .map(|m| v1::FrontMember {
                    generation: m.generation,
                    index: m.index,
                    genes: m.genes,
                    objectives: m.objectives.unwrap_or_default(),
                    blades: m.blades.unwrap_or(0),
                    span_m: m.span_m.unwrap_or(0.0),
                    c_ms: m.c_ms.unwrap_or(0.0),
                    wing_json: m.wing.map(|w| w.to_string()).unwrap_or_default(),
                })
                .collect(),
        }))
    }
}

/// Default and largest row counts of a query.
const DEFAULT_ROWS: u32 = 10_000;
const MAX_ROWS: u32 = 1_000_000;

#[tonic::async_trait]
impl QueryService for QuerySvc {
    #[tracing::instrument(skip_all)]
    async fn query(
        &self,
        req: Request<v1::QueryRequest>,
    ) -> Result<Response<v1::QueryResponse>, Status> {
        logged(self.run_query(req).await)
    }
}
