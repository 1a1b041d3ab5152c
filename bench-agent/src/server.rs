//! The agent's gRPC server: `BenchService`, the standard health service (overall and
//! `flapfarm.v1.BenchService`), reflection (v1 and v1alpha, so `grpcurl` works without
//! the protos), bounded message sizes, graceful shutdown. It takes its listener, so
//! tests bind `127.0.0.1:0` and read the port back.
//!
//! Security: the one `tonic::transport::Server` of the process comes from
//! [`ServerSecurity::server_builder`] — TLS (if configured) and the token layer over
//! every service, with `flapfarm_proto::security::BENCH_AGENT_ACCESS` as the method →
//! role table (SubmitJob/CancelJob: `submitter`; OperatorStep: `operator`; the rest of
//! BenchService: `reader`; health and reflection open). See `docs/security.md`.

use std::future::Future;

use flapfarm_proto::security::ServerSecurity;
use flapfarm_proto::v1::bench_service_server::BenchServiceServer;
use tokio::net::TcpListener;

use crate::agent::Agent;
use crate::error::Error;
use crate::service::BenchSvc;

/// Largest message accepted or sent, bytes (a build sheet's SVG is the largest).
pub const MAX_MESSAGE_BYTES: usize = 16 * 1024 * 1024;

/// Serve `agent` on `listener` with `security` until `shutdown` resolves.
pub async fn serve(
    agent: Agent,
    listener: TcpListener,
    security: &ServerSecurity,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), Error> {
    let (health, health_service) = tonic_health::server::health_reporter();
    health.set_serving::<BenchServiceServer<BenchSvc>>().await;
    let reflection = |b: tonic_reflection::server::Builder<'static>| {
        b.register_encoded_file_descriptor_set(flapfarm_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_err = |e: tonic_reflection::server::Error| Error::State {
        reason: format!("building the reflection service failed: {e}"),
    };
    let reflection_v1 = reflection(tonic_reflection::server::Builder::configure())
        .build_v1()
        .map_err(reflection_err)?;
    let reflection_v1alpha = reflection(tonic_reflection::server::Builder::configure())
        .build_v1alpha()
        .map_err(reflection_err)?;
    security
        .server_builder(None)
        .map_err(|e| Error::config("security", e.to_string()))?
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(
            BenchServiceServer::new(BenchSvc(agent))
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
        )
        .serve_with_incoming_shutdown(
            tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
            shutdown,
        )
        .await
        .map_err(|e| Error::State {
            reason: format!("the gRPC server stopped: {e}"),
        })
}
