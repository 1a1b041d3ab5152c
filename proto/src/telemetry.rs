//! Operations shared by every flapfarm process: log set-up (text or JSON lines, filtered
//! by `RUST_LOG`), a small HTTP endpoint with Prometheus metrics (`GET /metrics`,
//! OpenMetrics text), liveness (`GET /healthz`) and readiness (`GET /ready`: 200 once
//! the process said it is [`Readiness::set`] ready, 503 before), and the systemd
//! notification protocol ([`systemd`]: `READY=1`, the watchdog).
//! It sits in `flapfarm-proto` for the same reason as [`crate::security`]: the
//! coordinator, the worker and the bench-agent all depend on this crate and on nothing
//! of each other.
//!
//! Metrics are [`prometheus_client`] types registered in a [`Registry`]; a process
//! passes a hook run before each scrape to copy gauges from its own state (queue depth,
//! workers connected), so no counter is kept twice.

pub mod systemd;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use prometheus_client::registry::Registry;
use tokio::net::TcpListener;

/// Log line format.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line (for log collectors).
    Json,
}

/// Install the global tracing subscriber: logs to stderr in `format`, filtered by
/// `RUST_LOG` (else `default_filter`, e.g. `info`). A second call does nothing.
pub fn init_logging(format: LogFormat, default_filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(false)
            .try_init(),
    };
}

/// Runs before every scrape (to refresh gauges from the process's state).
pub type ScrapeHook = Arc<dyn Fn() + Send + Sync>;

/// The content type of the OpenMetrics text format.
pub const METRICS_CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// Encode `registry` as OpenMetrics text (after running `hook`).
pub fn render(registry: &Registry, hook: Option<&ScrapeHook>) -> String {
    if let Some(h) = hook {
        h();
    }
    let mut out = String::new();
    if let Err(e) = prometheus_client::encoding::text::encode(&mut out, registry) {
        tracing::error!(error = %e, "cannot encode the metrics");
    }
    out
}

/// Whether a process is ready for traffic (the coordinator: store open and campaigns
/// resumed; a worker: registered). Cheap to clone; every clone shares the flag.
#[derive(Debug, Clone, Default)]
pub struct Readiness(Arc<AtomicBool>);

impl Readiness {
    /// Not ready yet.
    pub fn new() -> Readiness {
        Readiness::default()
    }

    /// Say whether the process is ready.
    pub fn set(&self, ready: bool) {
        self.0.store(ready, Ordering::Release);
    }

    /// Whether it is.
    pub fn is_ready(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }
}

/// Bind `addr` and serve, in a background task until the process ends, `GET /metrics`
/// (the registry, after `hook`), `GET /healthz` (200 while the process runs) and
/// `GET /ready` (200 when `readiness` is set, else 503); the bound address (for `:0`).
pub async fn spawn_metrics_server(
    addr: &str,
    registry: Arc<Registry>,
    hook: Option<ScrapeHook>,
    readiness: Readiness,
) -> std::io::Result<SocketAddr> {
    let listener = TcpListener::bind(addr).await?;
    let bound = listener.local_addr()?;
    let app = axum::Router::new()
        .route(
            "/metrics",
            axum::routing::get(move || {
                let registry = registry.clone();
                let hook = hook.clone();
                async move {
                    (
                        [(http::header::CONTENT_TYPE, METRICS_CONTENT_TYPE)],
                        render(&registry, hook.as_ref()),
                    )
                }
            }),
        )
        .route("/healthz", axum::routing::get(|| async { "ok\n" }))
        .route(
            "/ready",
            axum::routing::get(move || {
                let ready = readiness.is_ready();
                async move {
                    if ready {
                        (http::StatusCode::OK, "ready\n")
                    } else {
                        (http::StatusCode::SERVICE_UNAVAILABLE, "not ready\n")
                    }
                }
            }),
        );
    tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, app).await {
            tracing::error!(error = %e, "the metrics endpoint stopped");
        }
    });
    tracing::info!(%bound, "metrics on http://{bound}/metrics");
    Ok(bound)
}
