//! The workers page: every registered worker with its last heartbeat, and what it
//! stored in the generations now running (evaluations, failures, simulation time).
//! Leases live in the coordinator's memory, not in the store; the page shows what the
//! store knows.

use axum::Json;
use axum::extract::State;
use serde::Serialize;

use crate::AppState;
use crate::error::Result;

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
}

/// `GET /api/workers`.
pub async fn workers(State(d): State<AppState>) -> Result<Json<Vec<WorkerView>>> {
    let workers = d.store.list_workers().await?;
    let activity = d.store.worker_activity().await?;
    let views = workers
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
            }
        })
        .collect();
    Ok(Json(views))
}
