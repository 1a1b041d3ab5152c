//! The agent's gRPC server: `BenchService`, the standard health service (overall and
//! `flapfarm.v1.BenchService`), reflection (v1 and v1alpha, so `grpcurl` works without
//! the protos), bounded message sizes, graceful shutdown. It takes its listener, so
//! tests bind `127.0.0.1:0` and read the port back.
//!
//! Security: the one `tonic::transport::Server` of the process comes from
//! [`ServerSecurity::server_builder`] — TLS (if configured) and the token layer over
//! every service, with `flapfarm_rpc::security::BENCH_AGENT_ACCESS` as the method →
//! role table (SubmitJob/CancelJob: `submitter`; OperatorStep: `operator`; the rest of
//! BenchService: `reader`; health and reflection open). See `docs/security.md`.

use std::future::Future;

use flapfarm_proto::v1::bench_service_server::BenchServiceServer;
use flapfarm_rpc::DEFAULT_MAX_MESSAGE_BYTES;
use flapfarm_rpc::security::ServerSecurity;
use tokio::net::TcpListener;

use crate::agent::Agent;
use crate::error::Error;
use crate::service::BenchSvc;

/// Serve `agent` on `listener` with `security` until `shutdown` resolves.
pub async fn serve(
    agent: Agent,
    listener: TcpListener,
    security: &ServerSecurity,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), Error> {
    let (health, _) = tonic_health::server::health_reporter();
    health.set_serving::<BenchServiceServer<BenchSvc>>().await;
    let services = [<BenchServiceServer<BenchSvc> as tonic::server::NamedService>::NAME];
    let connections = flapfarm_rpc::connections::ConnectionSettings::default();
    let router = flapfarm_rpc::server::router(security, None, health, &services, connections)
        .map_err(|e| Error::config("security", e.to_string()))?
        .add_service(
            BenchServiceServer::new(BenchSvc(agent))
                .max_decoding_message_size(DEFAULT_MAX_MESSAGE_BYTES)
                .max_encoding_message_size(DEFAULT_MAX_MESSAGE_BYTES),
        );
    flapfarm_rpc::server::serve(router, listener, connections, shutdown)
        .await
        .map_err(|e| Error::internal(format!("the gRPC server stopped: {e}")))
}
