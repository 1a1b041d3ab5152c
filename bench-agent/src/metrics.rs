//! The agent's Prometheus metrics (`metrics_listen = "ADDR"` in the config, then
//! `GET http://ADDR/metrics`; `/healthz` and `/ready` beside it, from
//! `flapfarm_rpc::telemetry::spawn_metrics_server`).
//!
//! The values live in the agent's job database (SQLite), which is async; the scrape hook is not.
//! So [`spawn_refresher`] re-reads them after every job change the agent announces and
//! at least every [`REFRESH_INTERVAL`], and a scrape returns the last values.
//!
//! | metric | type | meaning |
//! | --- | --- | --- |
//! | `flapfarm_agent_rig_state{state}` | stateset gauge | `idle`, `awaiting_build`, `awaiting_mount`, `running`: 1 for the current one |
//! | `flapfarm_agent_jobs{state}` | gauge | jobs in each state (queued ... interrupted) |
//! | `flapfarm_agent_outbox_pending` | gauge | measured results not yet acknowledged by the coordinator |
//! | `flapfarm_agent_delivery_failures_total` | counter | failed delivery attempts (persisted in the job database) |

use std::sync::Arc;
use std::time::Duration;

use flapfarm_rpc::telemetry::StateGauge;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;

use crate::agent::Agent;
use crate::error::Error;
use crate::jobs::JobState;

/// Longest time between two refreshes when nothing changes (the outbox retries).
pub const REFRESH_INTERVAL: Duration = Duration::from_secs(2);

/// The rig's states as the `rig_state` gauge names them.
pub const RIG_STATES: [&str; 4] = ["idle", "awaiting_build", "awaiting_mount", "running"];

/// The registry and the metrics in it. Cheap to clone.
#[derive(Clone)]
pub struct AgentMetrics {
    registry: Arc<Registry>,
    rig_state: StateGauge,
    jobs: Family<Vec<(String, String)>, Gauge>,
    outbox_pending: Gauge,
    delivery_failures: Counter,
}

impl std::fmt::Debug for AgentMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentMetrics").finish_non_exhaustive()
    }
}

impl Default for AgentMetrics {
    fn default() -> Self {
        AgentMetrics::new()
    }
}

impl AgentMetrics {
    /// Every metric registered, at zero (rig `idle`).
    pub fn new() -> AgentMetrics {
        let mut r = Registry::with_prefix("flapfarm_agent");
        let rig_state = StateGauge::register(
            &mut r,
            "rig_state",
            "The rig's state (1 for the current one)",
            &RIG_STATES,
        );
        rig_state.set("idle");
        let jobs = Family::<Vec<(String, String)>, Gauge>::default();
        r.register("jobs", "Jobs in each state", jobs.clone());
        for s in JobState::ALL {
            jobs.get_or_create(&vec![("state".to_string(), s.as_str().to_string())])
                .set(0);
        }
        let outbox_pending = Gauge::default();
        r.register(
            "outbox_pending",
            "Measured results not yet acknowledged by the coordinator",
            outbox_pending.clone(),
        );
        let delivery_failures = Counter::default();
        r.register(
            "delivery_failures",
            "Failed attempts to deliver a result to the coordinator",
            delivery_failures.clone(),
        );
        AgentMetrics {
            registry: Arc::new(r),
            rig_state,
            jobs,
            outbox_pending,
            delivery_failures,
        }
    }

    /// The registry to serve.
    pub fn registry(&self) -> Arc<Registry> {
        self.registry.clone()
    }

    /// Read the current values from `agent`'s job database.
    pub async fn refresh(&self, agent: &Agent) -> Result<(), Error> {
        let q = agent.jobdb();
        let rig = match q.active().await?.map(|j| j.state) {
            Some(s @ (JobState::AwaitingBuild | JobState::AwaitingMount | JobState::Running)) => {
                s.as_str()
            }
            _ => "idle",
        };
        self.rig_state.set(rig);
        for s in JobState::ALL {
            let n = q.count(s).await?;
            self.jobs
                .get_or_create(&vec![("state".to_string(), s.as_str().to_string())])
                .set(i64::from(n));
        }
        let (pending, _) = q.outbox_summary().await?;
        self.outbox_pending.set(i64::from(pending));
        let failures = q.delivery_failures().await?;
        self.delivery_failures
            .inc_by(failures.saturating_sub(self.delivery_failures.get()));
        Ok(())
    }
}

/// Keep `metrics` current in a background task: after every change `agent` announces,
/// and every [`REFRESH_INTERVAL`]. Ends when the agent's change channel closes.
pub fn spawn_refresher(agent: Agent, metrics: AgentMetrics) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut changes = agent.subscribe();
        loop {
            if let Err(e) = metrics.refresh(&agent).await {
                tracing::warn!(error = %e, "cannot refresh the metrics");
            }
            tokio::select! {
                r = changes.recv() => {
                    if matches!(r, Err(tokio::sync::broadcast::error::RecvError::Closed)) {
                        return;
                    }
                }
                _ = tokio::time::sleep(REFRESH_INTERVAL) => {}
            }
        }
    })
}
