//! The worker's Prometheus metrics (`--metrics-listen ADDR`, then
//! `GET http://ADDR/metrics`), copied from the pool's counters at each scrape.
//!
//! | metric | type | meaning |
//! | --- | --- | --- |
//! | `flapfarm_worker_evaluations_total` | counter | jobs evaluated (rate: evaluations/s) |
//! | `flapfarm_worker_evaluation_failures_total` | counter | of those, failure results |
//! | `flapfarm_worker_reported_total` | counter | results the coordinator acknowledged |
//! | `flapfarm_worker_busy_seconds_total` | counter | evaluation time summed over threads |
//! | `flapfarm_worker_reconnects_total` | counter | registrations after the first (coordinator restarts, expiries) |
//! | `flapfarm_worker_capacity` | gauge | evaluation threads |

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use flapfarm_rpc::telemetry::ScrapeHook;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;

use crate::pool::Shared;

/// The registry and its refresh hook over the pool's counters.
pub(crate) fn registry(shared: Arc<Shared>, capacity: usize) -> (Arc<Registry>, ScrapeHook) {
    let mut r = Registry::with_prefix("flapfarm_worker");
    let evaluations: Counter = Counter::default();
    let failures: Counter = Counter::default();
    let reported: Counter = Counter::default();
    let reconnects: Counter = Counter::default();
    let busy: Counter<f64, AtomicU64> = Counter::default();
    let cap: Gauge = Gauge::default();
    cap.set(i64::try_from(capacity).unwrap_or(i64::MAX));
    r.register("evaluations", "Jobs evaluated", evaluations.clone());
    r.register(
        "evaluation_failures",
        "Jobs whose result is a failure",
        failures.clone(),
    );
    r.register(
        "reported",
        "Results the coordinator acknowledged",
        reported.clone(),
    );
    r.register(
        "busy_seconds",
        "Evaluation time summed over threads",
        busy.clone(),
    );
    r.register(
        "reconnects",
        "Registrations after the first",
        reconnects.clone(),
    );
    r.register("capacity", "Evaluation threads", cap);
    let serial = Mutex::new(());
    let hook: ScrapeHook = Arc::new(move || {
        let _one = serial.lock().unwrap_or_else(|p| p.into_inner());
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let up = |c: &Counter, total: u64| c.inc_by(total.saturating_sub(c.get()));
        up(&evaluations, get(&shared.evaluated));
        up(&failures, get(&shared.failed));
        up(&reported, get(&shared.reported));
        up(&reconnects, get(&shared.registrations).saturating_sub(1));
        let busy_s = get(&shared.busy_ns) as f64 / 1e9;
        let delta = busy_s - busy.get();
        if delta > 0.0 {
            busy.inc_by(delta);
        }
    });
    (Arc::new(r), hook)
}
