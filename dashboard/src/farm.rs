//! The workers page: every registered worker with its last heartbeat and what it stored
//! in the generations now running (evaluations, failures, evaluations per second,
//! simulation time), and, when the dashboard is served by the coordinator, the
//! connected workers' leases.
//!
//! Leases live in the coordinator's memory, not in the store. The coordinator hands the
//! dashboard a [`LeaseSource`] (a read-only snapshot of its lease table, taken under its
//! lock and copied out); a dashboard over a store alone has none and says so, showing
//! what the store knows. The dashboard depends on no process crate: the source is a
//! trait object, and the types it returns are this module's.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use serde::Serialize;

use crate::AppState;
use crate::error::Result;

/// Most job keys listed per worker (the count and the oldest lease's age cover the rest).
pub const MAX_JOBS_LISTED: usize = 32;

/// Why a dashboard over a store alone shows no leases.
pub const NO_LIVE_LEASES: &str = "Leases live in the coordinator's memory: this dashboard \
    reads the store only. Serve it from the coordinator (flapfarm coordinator \
    --metrics-listen ADDR --dashboard) to see connected workers and their leases.";

/// Where live leases come from: the coordinator serving this dashboard. Any
/// `Fn() -> LiveFarm` is one.
pub trait LeaseSource: Send + Sync + 'static {
    /// The connected workers and the jobs they hold, now.
    fn snapshot(&self) -> LiveFarm;
}

impl<F> LeaseSource for F
where
    F: Fn() -> LiveFarm + Send + Sync + 'static,
{
    fn snapshot(&self) -> LiveFarm {
        self()
    }
}

/// A shared lease source.
pub type SharedLeaseSource = Arc<dyn LeaseSource>;

/// The lease table at one instant.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LiveFarm {
    /// Connected workers.
    pub workers: Vec<LiveWorker>,
    /// Jobs waiting for a lease.
    pub pending: usize,
}

/// A connected worker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveWorker {
    /// Its id (the store's worker id).
    pub worker_id: i64,
    /// Its name.
    pub name: String,
    /// Simulations it runs at once.
    pub capacity: u32,
    /// Milliseconds since its last call to the coordinator.
    pub silent_ms: u64,
    /// The jobs it holds, oldest lease first.
    pub jobs: Vec<LiveLease>,
}

/// One job a worker holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveLease {
    /// The job's key, `CAMPAIGN/GENERATION/INDEX`.
    pub key: String,
    /// The attempt the worker was given.
    pub attempt: u32,
    /// `lease`, `backup` (a second copy of a job another worker holds) or `reporting`
    /// (its result is being written).
    pub holding: &'static str,
    /// Milliseconds since the job was leased.
    pub age_ms: Option<u64>,
}

/// A worker as the page lists it.
#[derive(Debug, Clone, Serialize)]
pub struct WorkerView {
    /// Its id.
    pub id: i64,
    /// Its name.
    pub name: String,
    /// Its host.
    pub host: String,
    /// Its simulator version.
    pub sim_version: String,
    /// Threads it offers.
    pub threads: u32,
    /// First registration, ISO-8601 UTC.
    pub registered_at: String,
    /// Last heartbeat, ISO-8601 UTC.
    pub last_heartbeat_at: String,
    /// Evaluations it stored in the running generations.
    pub running_evaluations: u64,
    /// Of which failed.
    pub running_failed: u64,
    /// Their mean simulation time, ms.
    pub mean_wall_time_ms: Option<f64>,
    /// Its rate in the running generations, evaluations per second.
    pub evaluations_per_s: Option<f64>,
    /// What the coordinator holds for it: `None` without a lease source.
    pub live: Option<LiveView>,
}

/// A worker's live state, from the lease source.
#[derive(Debug, Clone, Serialize)]
pub struct LiveView {
    /// Connected to the coordinator now.
    pub connected: bool,
    /// Simulations it runs at once.
    pub capacity: u32,
    /// Milliseconds since its last call.
    pub silent_ms: u64,
    /// Jobs it holds.
    pub leases: usize,
    /// Age of its oldest lease, ms.
    pub oldest_lease_ms: Option<u64>,
    /// The jobs it holds, oldest first, at most [`MAX_JOBS_LISTED`].
    pub jobs: Vec<LiveLease>,
}

/// The answer of `GET /api/workers`.
#[derive(Debug, Clone, Serialize)]
pub struct WorkersPage {
    /// Leases are shown (the dashboard has a lease source).
    pub live: bool,
    /// Why they are not, when they are not.
    pub note: Option<&'static str>,
    /// Jobs waiting for a lease (live only).
    pub pending: Option<usize>,
    /// Jobs leased out (live only).
    pub leased: Option<usize>,
    /// Every worker, connected ones first.
    pub workers: Vec<WorkerView>,
}

/// `GET /api/workers`.
pub async fn workers(State(d): State<AppState>) -> Result<Json<WorkersPage>> {
    let mut views = stored_workers(&d).await?;
    let live = d.leases.as_ref().map(|s| s.snapshot());
    if let Some(live) = &live {
        join_live(&mut views, live);
    }
    Ok(Json(WorkersPage {
        live: live.is_some(),
        note: live.is_none().then_some(NO_LIVE_LEASES),
        pending: live.as_ref().map(|l| l.pending),
        leased: live
            .as_ref()
            .map(|l| l.workers.iter().map(|w| w.jobs.len()).sum()),
        workers: views,
    }))
}

/// Every registered worker with its activity in the running generations.
async fn stored_workers(d: &AppState) -> Result<Vec<WorkerView>> {
    let workers = d.store.list_workers().await?;
    let activity = d.store.worker_activity().await?;
    Ok(workers
        .into_iter()
        .map(|w| {
            let a = activity.iter().find(|a| a.worker_id == w.id.0);
            WorkerView {
                id: w.id.0,
                name: w.registration.name,
                host: w.registration.host,
                sim_version: w.registration.sim_version,
                threads: w.registration.threads,
                registered_at: w.registered_at,
                last_heartbeat_at: w.last_heartbeat_at,
                running_evaluations: a.map_or(0, |a| a.evaluations),
                running_failed: a.map_or(0, |a| a.failed),
                mean_wall_time_ms: a
                    .filter(|a| a.evaluations > 0)
                    .map(|a| a.wall_time_ms / a.evaluations as f64),
                evaluations_per_s: a.and_then(|a| a.evaluations_per_s()),
                live: None,
            }
        })
        .collect())
}

/// Mark each stored worker connected or not, with its leases; connected workers first.
fn join_live(views: &mut [WorkerView], live: &LiveFarm) {
    for v in views.iter_mut() {
        let w = live.workers.iter().find(|w| w.worker_id == v.id);
        v.live = Some(match w {
            Some(w) => LiveView {
                connected: true,
                capacity: w.capacity,
                silent_ms: w.silent_ms,
                leases: w.jobs.len(),
                oldest_lease_ms: w.jobs.iter().filter_map(|j| j.age_ms).max(),
                jobs: w.jobs.iter().take(MAX_JOBS_LISTED).cloned().collect(),
            },
            None => LiveView {
                connected: false,
                capacity: 0,
                silent_ms: 0,
                leases: 0,
                oldest_lease_ms: None,
                jobs: Vec::new(),
            },
        });
    }
    views.sort_by_key(|v| (!v.live.as_ref().is_some_and(|l| l.connected), v.id));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(id: i64) -> WorkerView {
        WorkerView {
            id,
            name: format!("w{id}"),
            host: String::new(),
            sim_version: String::new(),
            threads: 1,
            registered_at: String::new(),
            last_heartbeat_at: String::new(),
            running_evaluations: 0,
            running_failed: 0,
            mean_wall_time_ms: None,
            evaluations_per_s: None,
            live: None,
        }
    }

    #[test]
    fn connected_workers_come_first_with_their_leases_and_the_rest_are_marked_gone() {
        let lease = |i: u32, age: u64| LiveLease {
            key: format!("1/0/{i}"),
            attempt: 1,
            holding: "lease",
            age_ms: Some(age),
        };
        let live = LiveFarm {
            workers: vec![LiveWorker {
                worker_id: 3,
                name: "w3".into(),
                capacity: 2,
                silent_ms: 40,
                jobs: (0..40).map(|i| lease(i, 900 - u64::from(i))).collect(),
            }],
            pending: 7,
        };
        let mut views = vec![view(1), view(3)];
        join_live(&mut views, &live);
        assert_eq!(views[0].id, 3);
        let l = views[0].live.as_ref().unwrap();
        assert!(l.connected);
        assert_eq!((l.leases, l.oldest_lease_ms), (40, Some(900)));
        assert_eq!(l.jobs.len(), MAX_JOBS_LISTED);
        let gone = views[1].live.as_ref().unwrap();
        assert!(!gone.connected && gone.jobs.is_empty());
    }
}
