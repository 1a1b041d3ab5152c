//! Operations shared by every flapfarm process: log set-up (text or JSON lines, filtered
//! by `RUST_LOG`), a small HTTP endpoint with Prometheus metrics (`GET /metrics`,
//! OpenMetrics text), liveness (`GET /healthz`) and readiness (`GET /ready`: 200 once
//! the process said it is [`Readiness::set`] ready, 503 before), and the systemd
//! notification protocol ([`systemd`]: `READY=1`, the watchdog).
//!
//! Metrics are [`prometheus_client`] types registered in a [`Registry`]; a process
//! passes a hook run before each scrape to copy gauges from its own state (queue depth,
//! workers connected), so no counter is kept twice.

pub mod systemd;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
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

/// Log a handler's failed answer at the level of whose fault it is, and pass it on: a
/// fault of the server (`INTERNAL`, `UNKNOWN`, `DATA_LOSS`) at ERROR, a passing state
/// of the service (`UNAVAILABLE`, `RESOURCE_EXHAUSTED`, `DEADLINE_EXCEEDED`, `ABORTED`)
/// at WARN, and the caller's (a bad argument, an unknown id, a refused write — e.g. a
/// worker that must register again after a restart) at INFO, as the auth layer logs a
/// refused call. Handlers use it instead of `#[instrument(err)]`, which logs every
/// failure at ERROR.
pub fn logged<T>(result: Result<T, tonic::Status>) -> Result<T, tonic::Status> {
    use tonic::Code;
    if let Err(s) = &result {
        let (code, reason) = (s.code(), s.message());
        match code {
            Code::Internal | Code::Unknown | Code::DataLoss => {
                tracing::error!(?code, reason, "call failed");
            }
            Code::Unavailable
            | Code::ResourceExhausted
            | Code::DeadlineExceeded
            | Code::Aborted => {
                tracing::warn!(?code, reason, "call failed");
            }
            _ => tracing::info!(?code, reason, "call refused"),
        }
    }
    result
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

/// A gauge with one series per state, `NAME{state="S"}`: 1 for the current state, 0
/// for the others (the OpenMetrics *stateset* idiom), e.g. the bench-agent's rig state
/// (`idle`, `awaiting_build`, `running`, ...). Cheap to clone.
#[derive(Debug, Clone)]
pub struct StateGauge {
    family: Family<Vec<(String, String)>, Gauge>,
    states: Arc<[String]>,
}

impl StateGauge {
    /// Register `name` in `registry` with every state at 0.
    pub fn register(registry: &mut Registry, name: &str, help: &str, states: &[&str]) -> Self {
        let family = Family::<Vec<(String, String)>, Gauge>::default();
        registry.register(name, help, family.clone());
        let g = StateGauge {
            family,
            states: states.iter().map(|s| s.to_string()).collect(),
        };
        for s in g.states.iter() {
            g.family.get_or_create(&g.labels(s)).set(0);
        }
        g
    }

    fn labels(&self, state: &str) -> Vec<(String, String)> {
        vec![("state".to_string(), state.to_string())]
    }

    /// Make `state` the current one. An unknown state is refused (`false`), nothing set.
    pub fn set(&self, state: &str) -> bool {
        if !self.states.iter().any(|s| s == state) {
            return false;
        }
        for s in self.states.iter() {
            self.family
                .get_or_create(&self.labels(s))
                .set(i64::from(s == state));
        }
        true
    }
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
/// `GET /ready` (200 when `readiness` is set, else 503); the bound address (for `:0`),
/// also announced on stdout as `flapfarm metrics listening on ADDR`.
pub async fn spawn_metrics_server(
    addr: &str,
    registry: Arc<Registry>,
    hook: Option<ScrapeHook>,
    readiness: Readiness,
) -> std::io::Result<SocketAddr> {
    spawn_metrics_server_with(addr, registry, hook, readiness, None).await
}

/// [`spawn_metrics_server`] with `extra` routes served beside `/metrics`, `/healthz`
/// and `/ready` on the same port (the coordinator's dashboard); `extra` does its own
/// access checks.
pub async fn spawn_metrics_server_with(
    addr: &str,
    registry: Arc<Registry>,
    hook: Option<ScrapeHook>,
    readiness: Readiness,
    extra: Option<axum::Router>,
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
        )
        .merge(extra.unwrap_or_default());
    tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, app).await {
            tracing::error!(error = %e, "the metrics endpoint stopped");
        }
    });
    tracing::info!(%bound, "metrics on http://{bound}/metrics");
    // Asked for port 0, a caller learns the port from this line (see `crate::ready`).
    crate::ready::announce("metrics", bound);
    Ok(bound)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_gauge_has_exactly_one_state_set() {
        let mut r = Registry::with_prefix("flapfarm_agent");
        let g = StateGauge::register(&mut r, "rig_state", "The rig's state", &["idle", "running"]);
        assert!(g.set("running"));
        assert!(!g.set("exploded"), "unknown states are refused");
        let text = render(&r, None);
        assert!(
            text.contains("flapfarm_agent_rig_state{state=\"running\"} 1"),
            "{text}"
        );
        assert!(
            text.contains("flapfarm_agent_rig_state{state=\"idle\"} 0"),
            "{text}"
        );
        assert!(g.set("idle"));
        let text = render(&r, None);
        assert!(
            text.contains("flapfarm_agent_rig_state{state=\"running\"} 0"),
            "{text}"
        );
    }

    #[test]
    fn hooks_run_before_each_scrape_and_readiness_is_shared() {
        let mut r = Registry::default();
        let g: Gauge = Gauge::default();
        r.register("depth", "Queue depth", g.clone());
        let hook: ScrapeHook = Arc::new(move || {
            g.inc();
        });
        assert!(render(&r, Some(&hook)).contains("depth 1"));
        assert!(render(&r, Some(&hook)).contains("depth 2"));
        let ready = Readiness::new();
        let clone = ready.clone();
        assert!(!ready.is_ready());
        clone.set(true);
        assert!(ready.is_ready());
    }
}
