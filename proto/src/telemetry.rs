//! Operations shared by every flapfarm process: log set-up (text or JSON lines, filtered
//! by `RUST_LOG`) and a Prometheus metrics endpoint (`GET /metrics`, OpenMetrics text).
//! It sits in `flapfarm-proto` for the same reason as [`crate::security`]: the
//! coordinator, the worker and the bench-agent all depend on this crate and on nothing
//! of each other.
//!
//! Metrics are [`prometheus_client`] types registered in a [`Registry`]; a process
//! passes a hook run before each scrape to copy gauges from its own state (queue depth,
//! workers connected), so no counter is kept twice.

use std::net::SocketAddr;
use std::sync::Arc;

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

/// Bind `addr` and serve `GET /metrics` on it in a background task until the process
/// ends; the bound address (for `:0`).
pub async fn spawn_metrics_server(
    addr: &str,
    registry: Arc<Registry>,
    hook: Option<ScrapeHook>,
) -> std::io::Result<SocketAddr> {
    let listener = TcpListener::bind(addr).await?;
    let bound = listener.local_addr()?;
    let app = axum::Router::new().route(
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
    );
    tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, app).await {
            tracing::error!(error = %e, "the metrics endpoint stopped");
        }
    });
    tracing::info!(%bound, "metrics on http://{bound}/metrics");
    Ok(bound)
}
