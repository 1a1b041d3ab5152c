//! One gRPC server for the coordinator: the worker, campaign and query services, the
//! standard health service (`grpc.health.v1.Health`, overall and per service) and
//! reflection (v1 and v1alpha, so `grpcurl` works without the protos), bounded message
//! sizes, and a graceful shutdown future. The server takes its listener, so tests bind
//! `127.0.0.1:0` and read the port back.
//!
//! Security is one value, [`ServerConfig::security`]
//! ([`flapfarm_rpc::security::ServerSecurity`]): TLS on the listener and one auth
//! layer over every service with the coordinator's method → role table
//! ([`COORDINATOR_ACCESS`]). Readiness: with [`ServerConfig::health`] given (made by
//! [`not_ready`]), health answers NOT_SERVING (overall and per service) until the
//! caller calls [`set_ready`] (the store is open and campaigns are resumed), so a load
//! balancer or Kubernetes sends no traffic early.

use std::future::Future;

use flapfarm_rpc::security::{COORDINATOR_ACCESS, ServerSecurity};
use tonic_health::ServingStatus;
use tonic_health::server::HealthReporter;

use flapfarm_proto::v1::campaign_service_server::CampaignServiceServer;
use flapfarm_proto::v1::query_service_server::QueryServiceServer;
use flapfarm_proto::v1::transfer_service_server::TransferServiceServer;
use flapfarm_proto::v1::worker_service_server::WorkerServiceServer;
use tokio::net::TcpListener;

use super::Farm;
use super::service::{CampaignSvc, QuerySvc, WorkerSvc};
use super::transfers::TransferSvc;
use crate::config::ServerLimits;
use crate::{Error, Result};
use store::Store;

pub use flapfarm_rpc::DEFAULT_MAX_MESSAGE_BYTES;

/// Server settings.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Largest message accepted or sent, bytes; larger requests get RESOURCE_EXHAUSTED.
    pub max_message_bytes: usize,
    /// Campaign sizes and streams per client allowed (its `max_message_mib` is not
    /// read here: `max_message_bytes` is).
    pub limits: ServerLimits,
    /// TLS and tokens; default: none (loopback servers inside a command, tests).
    pub security: ServerSecurity,
    /// The health statuses to serve (from [`not_ready`]); `None`: SERVING at once.
    pub health: Option<HealthReporter>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            limits: ServerLimits::default(),
            security: ServerSecurity::open(&COORDINATOR_ACCESS),
            health: None,
        }
    }
}

/// The services health reports on, beside the overall status `""`.
const SERVICES: [&str; 4] = [
    <WorkerServiceServer<WorkerSvc> as tonic::server::NamedService>::NAME,
    <CampaignServiceServer<CampaignSvc> as tonic::server::NamedService>::NAME,
    <QueryServiceServer<QuerySvc> as tonic::server::NamedService>::NAME,
    <TransferServiceServer<TransferSvc> as tonic::server::NamedService>::NAME,
];

/// Health statuses that say NOT_SERVING (overall and per service) until [`set_ready`].
pub async fn not_ready() -> HealthReporter {
    let health = HealthReporter::new();
    set_all(&health, ServingStatus::NotServing).await;
    health
}

/// Report SERVING, overall and per service.
pub async fn set_ready(health: &HealthReporter) {
    set_all(health, ServingStatus::Serving).await;
}

async fn set_all(health: &HealthReporter, status: ServingStatus) {
    for name in std::iter::once("").chain(SERVICES) {
        health.set_service_status(name, status).await;
    }
}

/// Serve `farm` on `listener` until `shutdown` resolves; queries run on `query_store`
/// (open it with [`Store::open_read_only`]).
pub async fn serve(
    farm: Farm,
    query_store: Store,
    listener: TcpListener,
    config: ServerConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let n = config.max_message_bytes;
    let health = match config.health.clone() {
        Some(h) => h,
        None => {
            let h = HealthReporter::new();
            set_ready(&h).await;
            h
        }
    };
    let campaigns = CampaignSvc::new(farm.clone(), config.limits, n);
    let router = flapfarm_rpc::server::router(
        &config.security,
        Some("limits.max_message_mib (--max-message-mib)"),
        health,
        &SERVICES,
        config.limits.connection_settings(),
    )
    .map_err(|e| Error::Precondition {
        reason: e.to_string(),
    })?
    .add_service(
        WorkerServiceServer::new(WorkerSvc(farm.clone()))
            .max_decoding_message_size(n)
            .max_encoding_message_size(n),
    )
    .add_service(
        CampaignServiceServer::new(campaigns)
            .max_decoding_message_size(n)
            .max_encoding_message_size(n),
    )
    .add_service(
        TransferServiceServer::new(TransferSvc(farm.store().clone()))
            .max_decoding_message_size(n)
            .max_encoding_message_size(n),
    )
    .add_service(
        QueryServiceServer::new(QuerySvc::new(query_store, config.limits))
            .max_decoding_message_size(n)
            .max_encoding_message_size(n),
    );
    flapfarm_rpc::server::serve(
        router,
        listener,
        config.limits.connection_settings(),
        shutdown,
    )
    .await
    .map_err(|e| Error::Internal {
        reason: e.to_string(),
    })
}

/// Whether `Query` may be served over `query_store` (see `store::roles`): on
/// PostgreSQL its role must not be privileged (a superuser, a member of
/// pg_read_server_files, ...) unless `allow_privileged` (`[query]
/// allow_privileged_role`) says so; a role that can write the store's tables, or cannot
/// read some of them, is served with a warning. SQLite has no roles.
pub async fn check_query_role(query_store: &Store, allow_privileged: bool) -> Result<()> {
    let Some(audit) = query_store.audit_role().await? else {
        return Ok(());
    };
    let role = &audit.role;
    if !audit.privileged.is_empty() {
        let what = audit.privileged.join(", ");
        if !allow_privileged {
            return Err(Error::Precondition {
                reason: format!(
                    "the Query service's database role {role:?} is privileged ({what}), so \
                     user SQL could read server files or stop other sessions: give [query] db \
                     (--query-db, $FLAPFARM_QUERY_DB) a least-privilege role made with \
                     `flapfarm db create-reader-role` (docs/security.md), or set [query] \
                     allow_privileged_role = true"
                ),
            });
        }
        tracing::warn!(%role, privileged = %what, "Query runs as a privileged role ([query] allow_privileged_role = true)");
    }
    if !audit.writable.is_empty() {
        tracing::warn!(
            %role,
            writable = %audit.writable.join(", "),
            "Query runs as a role that may write the store (statements are still read-only); \
             prefer a reader role (`flapfarm db create-reader-role`)"
        );
    }
    if !audit.unreadable.is_empty() {
        tracing::warn!(
            %role,
            unreadable = %audit.unreadable.join(", "),
            "the Query role cannot read these documented relations; run \
             `flapfarm db create-reader-role` again (a migration may have replaced a view)"
        );
    }
    Ok(())
}
