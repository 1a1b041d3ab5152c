//! A read-only picture of the lease table for people watching the farm (the
//! dashboard's Workers page): every connected worker with the jobs it holds, each
//! lease's attempt and age. Taken under the farm's one lock in O(leases held), copied
//! out, so a viewer never holds the lock while it renders.

use std::time::{Duration, Instant};

use store::{JobKey, WorkerId};

use super::{JobState, LeaseTable};
use crate::farm::{Farm, lock};

/// How a worker holds a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Holding {
    /// The job's lease.
    Lease,
    /// A backup lease: a second copy of a job another worker holds.
    Backup,
    /// Its result from this worker is being written to the store.
    Reporting,
}

/// One job a worker holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeldJob {
    /// The job.
    pub key: JobKey,
    /// The attempt this worker was given.
    pub attempt: u32,
    /// How it holds it.
    pub holding: Holding,
    /// Since the job was last leased (its holder's lease; a backup's own start is not
    /// recorded, so this is the time the job has been out).
    pub age: Option<Duration>,
}

/// A connected worker and what it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerLeases {
    /// Its id (the store's `workers.worker_id`).
    pub worker: WorkerId,
    /// Its display name.
    pub name: String,
    /// Simulations it runs at once.
    pub capacity: u32,
    /// Since its last call (heartbeat, lease or report).
    pub silent_for: Duration,
    /// Moving average of its jobs' wall time, ms.
    pub job_ms: Option<f64>,
    /// The jobs it holds, oldest lease first.
    pub jobs: Vec<HeldJob>,
}

/// The whole table at one instant.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LeaseSnapshot {
    /// Connected workers, by id.
    pub workers: Vec<WorkerLeases>,
    /// Jobs waiting for a lease.
    pub pending: usize,
}

impl LeaseTable {
    /// The connected workers and their leases as of `now`.
    pub fn snapshot(&self, now: Instant) -> LeaseSnapshot {
        let mut workers: Vec<WorkerLeases> = self
            .workers
            .iter()
            .map(|(&id, s)| WorkerLeases {
                worker: id,
                name: s.name.clone(),
                capacity: s.capacity,
                silent_for: now.saturating_duration_since(s.last_seen),
                job_ms: s.job_ms,
                jobs: self.held_by(id, s.leases.iter().copied(), now),
            })
            .collect();
        workers.sort_by_key(|w| w.worker);
        LeaseSnapshot {
            workers,
            pending: self.pending.len(),
        }
    }

    fn held_by(
        &self,
        id: WorkerId,
        keys: impl Iterator<Item = JobKey>,
        now: Instant,
    ) -> Vec<HeldJob> {
        let mut jobs: Vec<HeldJob> = keys
            .filter_map(|key| {
                let e = self.jobs.get(&key)?;
                let age = e.leased_at.map(|t| now.saturating_duration_since(t));
                let (attempt, holding) = match (e.state, e.backup) {
                    (JobState::Reporting { worker, attempt }, _) if worker == id => {
                        (attempt, Holding::Reporting)
                    }
                    (
                        JobState::Leased {
                            worker, attempt, ..
                        },
                        _,
                    ) if worker == id => (attempt, Holding::Lease),
                    (_, Some(b)) if b.worker == id => (b.attempt, Holding::Backup),
                    // Held in name only (the other copy is being written): not shown.
                    _ => return None,
                };
                Some(HeldJob {
                    key,
                    attempt,
                    holding,
                    age,
                })
            })
            .collect();
        jobs.sort_by(|a, b| b.age.cmp(&a.age).then(a.key.cmp(&b.key)));
        jobs
    }
}

impl Farm {
    /// The lease table as of now: connected workers and the jobs they hold.
    pub fn lease_snapshot(&self) -> LeaseSnapshot {
        lock(&self.inner.leases).snapshot(Instant::now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::farm::LeaseConfig;
    use flapfarm_proto::v1;
    use store::CampaignId;

    fn key(i: u32) -> JobKey {
        JobKey {
            campaign: CampaignId(1),
            generation: 0,
            index: i,
        }
    }

    fn job(i: u32) -> v1::Job {
        v1::Job {
            key: Some(v1::JobKey {
                campaign_id: 1,
                generation: 0,
                index: i,
            }),
            attempt: 0,
            sim_version: "test-problem/zdt1".into(),
            task: None,
        }
    }

    #[test]
    fn a_snapshot_shows_each_workers_jobs_their_attempts_and_ages() {
        let mut q = LeaseTable::new(LeaseConfig {
            backup_leases: false,
            ..LeaseConfig::default()
        });
        q.open_generation(CampaignId(1), "test-problem/zdt1", 0);
        q.enqueue((0..5).map(|i| (key(i), job(i))));
        let t0 = Instant::now();
        q.register(WorkerId(2), LeaseTable::session("sim", 2, "b"), t0);
        q.register(WorkerId(1), LeaseTable::session("sim", 1, "a"), t0);
        q.lease(WorkerId(1), 2, t0).unwrap().unwrap();
        let t1 = t0 + Duration::from_millis(500);
        q.lease(WorkerId(2), 1, t1).unwrap().unwrap();
        assert_eq!(
            q.begin_report(WorkerId(2), key(2), 1),
            super::super::Verdict::Accept
        );

        let s = q.snapshot(t1 + Duration::from_millis(100));
        assert_eq!(s.pending, 2);
        let ids: Vec<WorkerId> = s.workers.iter().map(|w| w.worker).collect();
        assert_eq!(ids, [WorkerId(1), WorkerId(2)], "sorted by id");
        let a = &s.workers[0];
        assert_eq!((a.name.as_str(), a.capacity), ("a", 1));
        assert_eq!(a.silent_for, Duration::from_millis(600));
        let held: Vec<(u32, u32, Holding)> = a
            .jobs
            .iter()
            .map(|j| (j.key.index, j.attempt, j.holding))
            .collect();
        assert_eq!(held, [(0, 1, Holding::Lease), (1, 1, Holding::Lease)]);
        assert!(
            a.jobs
                .iter()
                .all(|j| j.age == Some(Duration::from_millis(600)))
        );
        let b = &s.workers[1];
        assert_eq!(b.jobs.len(), 1);
        assert_eq!(b.jobs[0].key, key(2));
        assert_eq!(b.jobs[0].holding, Holding::Reporting);
        assert_eq!(b.jobs[0].age, Some(Duration::from_millis(100)));
    }
}
