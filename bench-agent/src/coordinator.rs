//! The agent as a client of the coordinator: one lazily connected channel (reconnects
//! by itself after the coordinator restarts), the design lookup behind a campaign job
//! (`QueryService`: the individual's wing, C_MS and stored evaluation), and the
//! delivery call (`TransferService.RecordTransfer`).
//!
//! The channel is built once with [`ClientSecurity`] (TLS for `https://`), and every
//! client gets the [`TokenInterceptor`] (bearer token from the config's
//! `[coordinator_client] token_file` or `$FLAPFARM_TOKEN`). The token needs the
//! `worker` role (RecordTransfer) and `reader` (QueryService).

use std::time::Duration;

use flapfarm_proto::v1;
use flapfarm_proto::v1::query_service_client::QueryServiceClient;
use flapfarm_proto::v1::transfer_service_client::TransferServiceClient;
use flapfarm_rpc::security::{ClientSecurity, ClientSecurityArgs, TokenInterceptor};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::error::Error;
use crate::jobdb::DesignRef;

/// A design read from the coordinator's store.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedDesign {
    /// The wing, validated.
    pub wing: wing::Wing,
    /// Its C_MS as the campaign stored it, if stored.
    pub c_ms: Option<f64>,
    /// L_S: the campaign's simulated mean lift, N.
    pub sim_lift_n: f64,
}

/// A handle on the coordinator. Cheap to clone.
#[derive(Debug, Clone)]
pub struct Coordinator {
    url: String,
    channel: Channel,
    token: TokenInterceptor,
}

/// A channel with the bearer token on every call.
pub type AuthedChannel = InterceptedService<Channel, TokenInterceptor>;

impl Coordinator {
    /// A lazily connecting client of the coordinator at `url`, with the TLS files and
    /// token `security` names (read now: a missing file fails the start).
    pub fn new(url: &str, security: &ClientSecurityArgs) -> Result<Coordinator, Error> {
        let security = ClientSecurity::load(security, url)
            .map_err(|e| Error::config("coordinator_client", e.to_string()))?;
        Coordinator::with_security(url, &security)
    }

    /// As [`Coordinator::new`] with security already loaded (tests, embedding).
    pub fn with_security(url: &str, security: &ClientSecurity) -> Result<Coordinator, Error> {
        let endpoint = security
            .endpoint(url)
            .map_err(|e| Error::config("coordinator", e.to_string()))?
            .connect_timeout(Duration::from_secs(5))
            .tcp_nodelay(true);
        let token = security
            .interceptor()
            .map_err(|e| Error::config("coordinator_client.token_file", e.to_string()))?;
        Ok(Coordinator {
            url: url.to_string(),
            channel: endpoint.connect_lazy(),
            token,
        })
    }

    /// The URL.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The channel every call goes through, with the token attached.
    pub fn channel(&self) -> AuthedChannel {
        InterceptedService::new(self.channel.clone(), self.token.clone())
    }

    /// Read design `d` from the store: its wing, C_MS and simulated lift. NOT_FOUND if
    /// the individual is not there; FAILED_PRECONDITION if it has no wing or no
    /// successful evaluation; UNAVAILABLE if the coordinator cannot be reached.
    pub async fn resolve(&self, d: DesignRef) -> Result<ResolvedDesign, Error> {
        // Integers only are formatted into the statement; no text from the request.
        let sql = format!(
            "SELECT i.wing_json, i.c_ms, e.status, e.lift_mean_n, e.error \
             FROM individuals i LEFT JOIN evaluations e ON e.campaign_id = i.campaign_id \
             AND e.generation = i.generation AND e.idx = i.idx \
             WHERE i.campaign_id = {} AND i.generation = {} AND i.idx = {}",
            d.campaign_id, d.generation, d.index
        );
        let mut client = QueryServiceClient::new(self.channel());
        let mut req = tonic::Request::new(v1::QueryRequest { sql, max_rows: 2 });
        req.set_timeout(Duration::from_secs(10));
        let resp = client
            .query(req)
            .await
            .map_err(|s| Error::Rpc {
                what: format!(
                    "reading design {}/{}/{} from the coordinator at {}",
                    d.campaign_id, d.generation, d.index, self.url
                ),
                status: Box::new(s),
            })?
            .into_inner();
        let what = format!(
            "design {}/{}/{} (campaign/generation/index)",
            d.campaign_id, d.generation, d.index
        );
        let Some(row) = resp.rows.first() else {
            return Err(Error::NotFound {
                what: format!("{what} in the coordinator's store"),
            });
        };
        let cell = |i: usize| row.values.get(i).and_then(|v| v.kind.clone());
        use v1::value::Kind;
        let wing_json = match cell(0) {
            Some(Kind::Text(t)) => t,
            _ => {
                return Err(Error::State {
                    reason: format!("{what} has no wing (not a wing campaign)"),
                });
            }
        };
        let c_ms = match cell(1) {
            Some(Kind::Real(x)) => Some(x),
            Some(Kind::Integer(i)) => Some(i as f64),
            _ => None,
        };
        let status = match cell(2) {
            Some(Kind::Text(t)) => Some(t),
            _ => None,
        };
        let sim_lift_n = match (status.as_deref(), cell(3)) {
            (Some("ok"), Some(Kind::Real(x))) => x,
            (Some("ok"), Some(Kind::Integer(i))) => i as f64,
            (Some("failed"), _) => {
                let why = match cell(4) {
                    Some(Kind::Text(t)) => t,
                    _ => "no reason stored".into(),
                };
                return Err(Error::State {
                    reason: format!("{what} failed its simulation ({why}): it has no L_S"),
                });
            }
            _ => {
                return Err(Error::State {
                    reason: format!("{what} has no stored simulated lift yet"),
                });
            }
        };
        let wing = wing::Wing::from_json(&wing_json).map_err(|e| Error::State {
            reason: format!("{what}'s stored wing is not valid: {e}"),
        })?;
        Ok(ResolvedDesign {
            wing,
            c_ms,
            sim_lift_n,
        })
    }

    /// Deliver one measured transfer; the coordinator's (transfer_id, created).
    pub async fn record(
        &self,
        req: v1::RecordTransferRequest,
        timeout: Duration,
    ) -> Result<v1::RecordTransferResponse, Error> {
        let mut client = TransferServiceClient::new(self.channel());
        let mut r = tonic::Request::new(req);
        r.set_timeout(timeout);
        Ok(client
            .record_transfer(r)
            .await
            .map_err(|s| Error::Rpc {
                what: format!("delivering to the coordinator at {}", self.url),
                status: Box::new(s),
            })?
            .into_inner())
    }
}
