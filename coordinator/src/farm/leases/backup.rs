//! Choosing backup leases: which jobs other workers hold an idle worker may run a
//! second copy of (see the [module docs](super)).
//!
//! A holder runs its `capacity` oldest leases, so only its newest beyond those are sure
//! not to have started: a copy of a running job can only lose to an equal worker, and it
//! would keep the copier from the next generation's first job. Its leases include jobs
//! it finished and has not reported yet: at its last Report everything finished was
//! reported, and since then it has finished about `capacity` jobs per typical job time,
//! its oldest first, so that many are taken off too. A running job is backed up once it
//! has been held [`STRAGGLER_FACTOR`] typical job times (a slow or stuck holder).

use std::collections::HashMap;
use std::time::Instant;

use flapfarm_proto::v1;
use store::{JobKey, WorkerId};

use super::{Backup, JobEntry, JobState, LeaseTable, Serves};

/// A running job is backed up only once it has been held this many typical job times.
pub(super) const STRAGGLER_FACTOR: f64 = 16.0;

impl LeaseTable {
    /// Nothing worker `id` (which `serves`) can run is pending and it holds nothing:
    /// back up the jobs other workers will reach last, at most one per evaluation thread
    /// of it and `max` in all, into `out`.
    pub(super) fn lease_backups(
        &mut self,
        id: WorkerId,
        serves: &Serves,
        max: usize,
        now: Instant,
        deadline: Instant,
        out: &mut Vec<v1::Job>,
    ) {
        let Some(session) = self.workers.get(&id) else {
            return;
        };
        let want = max.min(session.capacity.max(1) as usize);
        let chosen = self.choose_backups(id, serves, want, now);
        let Some(session) = self.workers.get_mut(&id) else {
            return;
        };
        for key in chosen {
            let Some(entry) = self.jobs.get_mut(&key) else {
                continue;
            };
            let job = entry.next_attempt();
            if let Some(c) = &mut entry.check {
                c.leased_to(id);
            }
            entry.backup = Some(Backup {
                worker: id,
                attempt: job.attempt,
                deadline,
            });
            out.push(job);
            session.leases.insert(key);
            self.backups += 1;
        }
    }

    /// Up to `want` jobs for worker `id` to back up, the most recently leased first: those
    /// their holder surely has not started, and those a straggler has held too long.
    fn choose_backups(
        &self,
        id: WorkerId,
        serves: &Serves,
        want: usize,
        now: Instant,
    ) -> Vec<JobKey> {
        let mut not_started = self.not_started(now);
        let mut chosen = Vec::with_capacity(want);
        for (_, key) in self.backup_candidates(id, serves) {
            if chosen.len() == want {
                break;
            }
            let Some(entry) = self.jobs.get(&key) else {
                continue;
            };
            let JobState::Leased { worker, .. } = entry.state else {
                continue;
            };
            let behind = not_started.get_mut(&worker).filter(|n| **n > 0);
            if let Some(n) = behind {
                *n -= 1;
                chosen.push(key);
            } else if self.straggling(entry, worker, now) {
                chosen.push(key);
            }
        }
        chosen
    }

    /// Per worker, how many of its leases it surely has not started: those beyond the
    /// `capacity` it runs and the jobs it has finished since its last Report.
    fn not_started(&self, now: Instant) -> HashMap<WorkerId, usize> {
        self.workers
            .iter()
            .map(|(w, s)| {
                let unreported = s
                    .leases
                    .iter()
                    .filter(|k| {
                        self.jobs
                            .get(k)
                            .is_some_and(|e| matches!(e.state, JobState::Leased { .. }))
                    })
                    .count();
                let since_ms = now.saturating_duration_since(s.reported_at).as_secs_f64() * 1e3;
                let finished_since = s
                    .job_ms
                    .or(self.job_ms)
                    .filter(|ms| *ms > 0.0)
                    .map_or(0.0, |ms| (f64::from(s.capacity) * since_ms / ms).floor());
                let behind = unreported as f64 - f64::from(s.capacity) - finished_since;
                (*w, behind.max(0.0) as usize)
            })
            .collect()
    }

    /// Jobs leased to another worker than `id`, not backed up yet, of campaigns
    /// it can run: (lease order, key), the most recently leased first.
    fn backup_candidates(&self, id: WorkerId, serves: &Serves) -> Vec<(u64, JobKey)> {
        let mut newest: Vec<(u64, JobKey)> = self
            .jobs
            .iter()
            .filter(|(k, e)| {
                e.backup.is_none()
                    && matches!(e.state, JobState::Leased { worker, .. } if worker != id)
                    && !e.check.as_ref().is_some_and(|c| c.knows(id))
                    && self
                        .campaigns
                        .get(&k.campaign)
                        .is_some_and(|c| serves.runs(&c.sim_version))
            })
            .map(|(k, e)| (e.leased_seq, *k))
            .collect();
        newest.sort_unstable_by(|a, b| b.cmp(a));
        newest
    }

    /// Has `holder` held this job longer than [`STRAGGLER_FACTOR`] job times after it can
    /// have started (the jobs ahead of it in its holder's queue done first)?
    fn straggling(&self, e: &JobEntry, holder: WorkerId, now: Instant) -> bool {
        let (Some(ms), Some(at)) = (self.job_ms, e.leased_at) else {
            return false;
        };
        let capacity = self.workers.get(&holder).map_or(1, |s| s.capacity.max(1));
        let job_times = STRAGGLER_FACTOR + f64::from(e.ahead) / f64::from(capacity);
        now.saturating_duration_since(at).as_secs_f64() * 1e3 > job_times * ms
    }
}
