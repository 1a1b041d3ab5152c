//! The coordinator's Prometheus metrics (`flapfarm coordinator --metrics-listen ADDR`,
//! then `GET http://ADDR/metrics`). Gauges and counters are copied from
//! [`Farm::stats`] at each scrape, so the farm keeps each number once.
//!
//! | metric | type | meaning |
//! | --- | --- | --- |
//! | `flapfarm_evaluations_total` | counter | results stored from workers' reports (rate: evaluations/s) |
//! | `flapfarm_queue_depth` | gauge | jobs waiting for a lease |
//! | `flapfarm_leases_outstanding` | gauge | jobs leased and not yet reported |
//! | `flapfarm_workers_connected` | gauge | registered workers with a live session |
//! | `flapfarm_lease_expiries_total` | counter | leases lost to a deadline or a silent worker |
//! | `flapfarm_backup_leases_total` | counter | second leases of jobs other workers held, given to idle workers |
//! | `flapfarm_campaigns_running` | gauge | campaigns running in this coordinator |
//! | `flapfarm_results_out_of_bounds_total` | counter | reported results outside their design's physical or declared bounds, stored as failed |

use std::sync::{Arc, Mutex};

use flapfarm_rpc::telemetry::ScrapeHook;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;

use super::Farm;

/// The registry of `farm`'s metrics and the hook that refreshes them before a scrape.
pub fn registry(farm: &Farm) -> (Arc<Registry>, ScrapeHook) {
    let mut r = Registry::with_prefix("flapfarm");
    let evaluations: Counter = Counter::default();
    let expiries: Counter = Counter::default();
    let backups: Counter = Counter::default();
    let out_of_bounds: Counter = Counter::default();
    let depth: Gauge = Gauge::default();
    let leased: Gauge = Gauge::default();
    let workers: Gauge = Gauge::default();
    let campaigns: Gauge = Gauge::default();
    r.register(
        "evaluations",
        "Results stored from workers' reports",
        evaluations.clone(),
    );
    r.register("queue_depth", "Jobs waiting for a lease", depth.clone());
    r.register(
        "leases_outstanding",
        "Jobs leased and not yet reported",
        leased.clone(),
    );
    r.register(
        "workers_connected",
        "Registered workers with a live session",
        workers.clone(),
    );
    r.register(
        "lease_expiries",
        "Leases lost to a deadline or a silent worker",
        expiries.clone(),
    );
    r.register(
        "backup_leases",
        "Second leases of jobs other workers held, given to idle workers",
        backups.clone(),
    );
    r.register(
        "results_out_of_bounds",
        "Reported results outside their design's bounds, stored as failed",
        out_of_bounds.clone(),
    );
    r.register(
        "campaigns_running",
        "Campaigns running in this coordinator",
        campaigns.clone(),
    );
    let farm = farm.clone();
    // One scrape at a time: counters are advanced by the difference to the farm's total.
    let serial = Mutex::new(());
    let hook: ScrapeHook = Arc::new(move || {
        let _one = serial.lock().unwrap_or_else(|p| p.into_inner());
        let s = farm.stats();
        let gauge = |n: usize| i64::try_from(n).unwrap_or(i64::MAX);
        depth.set(gauge(s.pending));
        leased.set(gauge(s.leased));
        workers.set(gauge(s.workers));
        campaigns.set(gauge(s.campaigns));
        evaluations.inc_by(s.evaluations_stored.saturating_sub(evaluations.get()));
        expiries.inc_by(s.lease_expiries.saturating_sub(expiries.get()));
        backups.inc_by(s.backup_leases.saturating_sub(backups.get()));
        out_of_bounds.inc_by(s.out_of_bounds.saturating_sub(out_of_bounds.get()));
    });
    (Arc::new(r), hook)
}
