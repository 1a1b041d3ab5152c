//! The gRPC server every flapfarm process runs, built one way: TLS and the auth layer
//! from [`ServerSecurity`], the standard health service (`grpc.health.v1.Health`) and
//! reflection (v1 and v1alpha, so `grpcurl` works without the protos; it lists only the
//! services the server runs), then the process's own services, served with TCP_NODELAY,
//! HTTP/2 keepalive and an idle-connection timeout ([`crate::connections`]) until a
//! shutdown future resolves.
//!
//! A server takes its listener, so tests bind `127.0.0.1:0` and read the port back:
//!
//! ```ignore
//! let router = flapfarm_rpc::server::router(
//!     &security,
//!     Some("limits.max_message_mib"),
//!     health,
//!     &["flapfarm.v1.MyService"],
//!     ConnectionSettings::default(),
//! )?;
//! let router = router.add_service(MyServiceServer::new(svc));
//! flapfarm_rpc::server::serve(router, listener, ConnectionSettings::default(), shutdown).await?;
//! ```

use std::future::Future;

use tokio::net::TcpListener;
use tonic::transport::server::Router;
use tonic_health::server::{HealthReporter, HealthService};

use crate::Error;
use crate::connections::{ActivityLayer, ConnectionSettings, IdleIncoming};
use crate::security::ServerSecurity;

/// The layers [`ServerSecurity::server_builder`] puts over every service.
pub type SecurityLayers = tower_layer::Stack<
    crate::security::RefusalLayer,
    tower_layer::Stack<crate::security::AuthLayer, tower_layer::Identity>,
>;

/// Every layer of a [`router`]: security's, and the count of each connection's calls.
pub type SecureLayers = tower_layer::Stack<crate::connections::ActivityLayer, SecurityLayers>;

/// A router with security, health and reflection in place; add services and [`serve`].
pub type SecureRouter = Router<SecureLayers>;

/// The health service's name, listed by reflection on every server.
const HEALTH_SERVICE: &str = "grpc.health.v1.Health";

/// A server builder from `security` (its refusals of oversized messages name
/// `size_setting`, the setting that raises the message limit, if there is one) with
/// health (answering from `health`) and reflection already added. Reflection lists
/// `services` (the process's own, fully qualified, e.g. `flapfarm.v1.WorkerService`),
/// health and itself, not every service of the protos: a client must not be shown an
/// rpc this server answers UNIMPLEMENTED.
pub fn router(
    security: &ServerSecurity,
    size_setting: Option<&'static str>,
    health: HealthReporter,
    services: &[&str],
    connections: ConnectionSettings,
) -> Result<SecureRouter, Error> {
    let health_service = tonic_health::pb::health_server::HealthServer::new(
        HealthService::from_health_reporter(health),
    );
    let reflection = |reflection_service: &str| {
        let builder = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(flapfarm_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .with_service_name(HEALTH_SERVICE)
            .with_service_name(reflection_service);
        services
            .iter()
            .fold(builder, |b, name| b.with_service_name(*name))
    };
    let reflection_v1 = reflection("grpc.reflection.v1.ServerReflection")
        .build_v1()
        .map_err(|e| Error::Reflection(e.to_string()))?;
    let reflection_v1alpha = reflection("grpc.reflection.v1alpha.ServerReflection")
        .build_v1alpha()
        .map_err(|e| Error::Reflection(e.to_string()))?;
    Ok(security
        .server_builder(size_setting)?
        .http2_keepalive_interval(connections.keepalive_interval)
        .http2_keepalive_timeout(Some(connections.keepalive_timeout))
        .layer(ActivityLayer)
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha))
}

/// Serve `router` (from [`router`] with the same `connections`) on `listener` until
/// `shutdown` resolves, closing connections idle for `connections.idle_timeout`.
pub async fn serve(
    router: SecureRouter,
    listener: TcpListener,
    connections: ConnectionSettings,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), Error> {
    router
        .serve_with_incoming_shutdown(
            IdleIncoming::new(listener, connections.idle_timeout),
            shutdown,
        )
        .await
        .map_err(|e| Error::Serve(e.to_string()))
}
