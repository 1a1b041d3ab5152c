//! The farm's lease table: its jobs, their leases and attempts, and the worker sessions.
//! Pure state, no I/O, time passed in.
//!
//! Every design of a generation that must be evaluated becomes a job keyed by
//! (campaign, generation, index). A job is *pending* (in the queue, a FIFO), *leased* to
//! one worker until a deadline, or *reporting* (its result is being written to the
//! store). It leaves the table only when its result is committed
//! ([`LeaseTable::commit`]).
//!
//! - Leases go out in batches, oldest job first, only to a worker that can run the
//!   job's campaign (its simulator version, or the external problem it declared:
//!   [`serves`]); every lease bumps the job's attempt number.
//! - A heartbeat extends all of a worker's leases. A worker silent for longer than the
//!   lease timeout loses its session; its leases, and any lease past its deadline,
//!   return to the front of the queue.
//! - A job whose lease was lost [`LeaseConfig::max_attempts`] times (a design that
//!   kills the worker that simulates it, again and again) is taken out and handed back
//!   as *exhausted*: the farm stores it as a failed evaluation, which the engine treats
//!   as infeasible, instead of stalling the campaign.
//! - A result is accepted only from the worker holding the job's lease with the
//!   attempt it was given; a result for a job already committed is a duplicate (an
//!   idempotent no-op); anything else is rejected with the reason.
//! - **Backup leases** (MapReduce's backup tasks, [`LeaseConfig::backup_leases`],
//!   chosen in the `backup` submodule): a
//!   worker that asks for work while holding none, when nothing it can run is pending,
//!   gets a second lease (its own attempt) of jobs other workers hold — the most
//!   recently leased first, i.e. those furthest back in their holder's local queue, and
//!   only those it cannot have started: behind the `capacity` it is running and the jobs
//!   it has finished since its last Report (about `capacity` per job time, from its own
//!   moving average of job times, [`LeaseTable::observe_job_ms`]). A running job is backed
//!   up only once it has been held 16 typical job times (`STRAGGLER_FACTOR`) past the
//!   time the jobs queued ahead of it took: a stuck or much slower holder. A copy of a
//!   job its holder is running can only lose to an equal worker, and would keep the
//!   copier from the next jobs. The
//!   first of the two results to arrive is stored; the other holder is told the job is
//!   done ([`LeaseTable::take_cancelled`], carried on its next Lease or Report answer) so it
//!   skips the job if it has not started it, and its result, if any, is a duplicate.
//!   Simulations are deterministic, so which copy wins changes nothing stored but the
//!   worker and the wall time. This keeps every worker busy until a generation's last
//!   result is in, instead of idling while one worker works through its prefetched
//!   jobs; if either holder is lost the other keeps the job.
//!
//! The whole structure sits behind one mutex in [`super::Farm`]; every operation is
//! O(jobs touched), never O(queue length), except leasing past jobs no asking worker
//! can run (it skips them in order) and choosing a backup lease (a scan of the jobs
//! in the queue, done only when nothing is pending: at a generation's end, when the
//! queue holds only the jobs still out).

use std::collections::{HashMap, HashSet, VecDeque};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;

use crate::{Error, Result};
use store::{CampaignId, JobKey, WorkerId};

mod backup;
pub mod checks;
pub mod serves;
pub mod snapshot;

pub use checks::{Check, Decision, Opinion, Source};
pub use serves::Serves;
pub use snapshot::{HeldJob, Holding, LeaseSnapshot, WorkerLeases};

/// Leasing rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LeaseConfig {
    /// A lease not reported or heartbeated within this long expires.
    pub lease_timeout: Duration,
    /// Lost leases after which a job is given up as failed, >= 1.
    pub max_attempts: u32,
    /// Most jobs one lease call hands out.
    pub max_lease_batch: usize,
    /// Hand idle workers backup leases of jobs other workers hold (see the module
    /// docs).
    pub backup_leases: bool,
}

impl Default for LeaseConfig {
    fn default() -> Self {
        LeaseConfig {
            lease_timeout: Duration::from_secs(10),
            max_attempts: 3,
            max_lease_batch: 4096,
            backup_leases: true,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum JobState {
    Pending,
    /// Leased to `worker` under `attempt` (and perhaps backed up).
    Leased {
        worker: WorkerId,
        attempt: u32,
        deadline: Instant,
    },
    /// Its result from `worker` (given `attempt`) is being written.
    Reporting {
        worker: WorkerId,
        attempt: u32,
    },
}

/// A backup lease: a second holder of a leased job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Backup {
    worker: WorkerId,
    attempt: u32,
    deadline: Instant,
}

#[derive(Debug)]
struct JobEntry {
    job: v1::Job,
    /// The last attempt number handed out.
    attempt: u32,
    lost: u32,
    state: JobState,
    /// The second holder while `state` is `Leased`.
    backup: Option<Backup>,
    /// When it was last leased (a queue-wide counter): backups go to the newest.
    leased_seq: u64,
    /// When it was last leased, if it was: a job held far longer than a typical job
    /// is a straggler's, worth a backup even if it is running.
    leased_at: Option<Instant>,
    /// Jobs its holder held when it got this one: queued (or finished and not
    /// reported) in front of it, so it started at most that many job times later.
    ahead: u32,
    /// The holder that did not report it, told once the result is committed.
    loser: Option<WorkerId>,
    /// Its opinions so far, if it is checked ([`checks`]).
    check: Option<Check>,
}

impl JobEntry {
    /// Hand the job out once more: the next attempt number, and the job carrying it.
    fn next_attempt(&mut self) -> v1::Job {
        self.attempt += 1;
        let mut job = self.job.clone();
        job.attempt = self.attempt;
        job
    }
}

/// A connected worker.
#[derive(Debug, Clone)]
pub struct Session {
    /// What it can run: its simulator version and the external problems it declared.
    pub serves: Serves,
    /// Simulations it runs at once.
    pub capacity: u32,
    /// Display name.
    pub name: String,
    last_seen: Instant,
    /// Its last Report call (or registration): then, every job it had finished was
    /// reported, so its leases still held were unfinished.
    reported_at: Instant,
    /// Moving average of its jobs' wall time, ms.
    job_ms: Option<f64>,
    leases: HashSet<JobKey>,
    /// The coordinator asked it to drain (told at its next heartbeat).
    drain_requested: bool,
    /// Jobs this worker holds whose result was stored from the other holder's copy.
    cancelled: Vec<JobKey>,
    /// Was the queue drained when it last asked for jobs? (See
    /// [`LeaseTable::note_drained`].)
    queue_was_drained: bool,
    /// Streams opened by this session ([`LeaseTable::open_stream`]): only the newest
    /// may push jobs.
    streams: u64,
}

impl Session {
    /// This session, of a worker that declared the external `problems` (non-empty:
    /// it then runs those problems' campaigns and no built-in one).
    pub fn serving(mut self, problems: Vec<String>) -> Session {
        self.serves.problems = problems;
        self
    }
}

#[derive(Debug)]
struct CampaignEntry {
    sim_version: String,
    generation: u32,
    committed: HashSet<u32>,
}

/// How a reported result was classified by [`LeaseTable::begin_report`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Leased to this worker with this attempt: now being written.
    Accept,
    /// Already committed: a no-op.
    Duplicate,
    /// Refused, with the reason.
    Reject(String),
}

/// Whether the queue is drained, as a Lease call tells a worker
/// ([`LeaseTable::note_drained`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DrainNotice {
    /// Nothing is pending: a generation's last jobs are out.
    pub drained: bool,
    /// That is news to the worker: it holds leases and the queue was not drained when it
    /// last asked. A Lease call answers at once with news, so a worker still busy with
    /// its last jobs learns to report what it holds instead of waiting for its flush
    /// interval; it hears it once per drain, so its lease calls do not spin, and a
    /// worker holding nothing (which reports at once anyway) keeps waiting for work.
    pub news: bool,
}

/// A job taken out of the table after too many lost leases.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exhausted {
    /// The job.
    pub key: JobKey,
    /// Leases lost.
    pub lost: u32,
}

/// The lease table; see the module docs.
#[derive(Debug)]
pub struct LeaseTable {
    config: LeaseConfig,
    jobs: HashMap<JobKey, JobEntry>,
    pending: VecDeque<JobKey>,
    workers: HashMap<WorkerId, Session>,
    campaigns: HashMap<CampaignId, CampaignEntry>,
    /// Leases lost to a deadline or a silent worker since the start (a metric).
    lease_expiries: u64,
    /// Leases handed out (orders them for the choice of backups).
    leases_seq: u64,
    /// Backup leases handed out since the start (a metric).
    backups: u64,
    /// Campaigns removed after completing (every job stored).
    completed: HashSet<CampaignId>,
    /// Moving average of reported jobs' wall time, ms (see [`LeaseTable::observe_job_ms`]).
    job_ms: Option<f64>,
    /// The share of jobs checked by recomputation ([`checks`]).
    sample: f64,
    /// The random key of the hash that samples them.
    sample_key: std::collections::hash_map::RandomState,
    /// Workers caught lying: refused for good.
    quarantined: HashSet<WorkerId>,
}

/// Can a worker of simulator version `worker` run jobs of a campaign whose evaluations
/// carry `campaign`? A wing campaign's version is `SIM_VERSION+confighash`; a test
/// problem's is `test-problem/<name>`, which every worker can run.
pub fn compatible(worker: &str, campaign: &str) -> bool {
    campaign.starts_with("test-problem/")
        || campaign == worker
        || campaign
            .strip_prefix(worker)
            .is_some_and(|rest| rest.starts_with('+'))
}

impl LeaseTable {
    /// An empty table.
    pub fn new(config: LeaseConfig) -> LeaseTable {
        LeaseTable {
            config: LeaseConfig {
                max_attempts: config.max_attempts.max(1),
                max_lease_batch: config.max_lease_batch.max(1),
                ..config
            },
            jobs: HashMap::new(),
            pending: VecDeque::new(),
            workers: HashMap::new(),
            campaigns: HashMap::new(),
            lease_expiries: 0,
            leases_seq: 0,
            backups: 0,
            completed: HashSet::new(),
            job_ms: None,
            sample: 0.0,
            sample_key: std::collections::hash_map::RandomState::new(),
            quarantined: HashSet::new(),
        }
    }

    /// Check this share of jobs by recomputation (0 to 1; see [`checks`]).
    pub fn with_sample(mut self, sample: f64) -> LeaseTable {
        self.sample = if sample.is_finite() {
            sample.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self
    }

    /// A job's wall time, ms, as reported by worker `id`: the moving averages (weight
    /// 1/16), over every worker and over this one, tell a straggler's running job from
    /// one that is merely running, and how far a holder has got since it last
    /// reported (workers sharing cores with the coordinator run slower than others).
    pub fn observe_job_ms(&mut self, id: WorkerId, ms: f64) {
        if ms.is_finite() && ms > 0.0 {
            let ewma = |old: Option<f64>| Some(old.map_or(ms, |m| m + (ms - m) / 16.0));
            self.job_ms = ewma(self.job_ms);
            if let Some(s) = self.workers.get_mut(&id) {
                s.job_ms = ewma(s.job_ms);
            }
        }
    }

    /// Backup leases handed out since the table was made.
    pub fn backups(&self) -> u64 {
        self.backups
    }

    /// Jobs this worker holds that were completed from another holder's copy since
    /// the last call: the worker should skip them.
    pub fn take_cancelled(&mut self, id: WorkerId) -> Vec<JobKey> {
        self.workers
            .get_mut(&id)
            .map(|s| std::mem::take(&mut s.cancelled))
            .unwrap_or_default()
    }

    /// Leases lost to a deadline or a silent worker since the table was made.
    pub fn lease_expiries(&self) -> u64 {
        self.lease_expiries
    }

    /// The rules.
    pub fn config(&self) -> LeaseConfig {
        self.config
    }

    /// Open (or move on) a campaign's current generation; results of earlier
    /// generations count as duplicates from now on.
    pub fn open_generation(&mut self, campaign: CampaignId, sim_version: &str, generation: u32) {
        let e = self
            .campaigns
            .entry(campaign)
            .or_insert_with(|| CampaignEntry {
                sim_version: sim_version.to_string(),
                generation,
                committed: HashSet::new(),
            });
        if e.generation != generation {
            e.generation = generation;
            e.committed.clear();
        }
    }

    /// Add jobs (of an open generation) at the back of the queue. A key already queued
    /// is left as it is.
    pub fn enqueue(&mut self, jobs: impl IntoIterator<Item = (JobKey, v1::Job)>) -> usize {
        let mut n = 0;
        for (key, job) in jobs {
            if self.jobs.contains_key(&key) {
                continue;
            }
            self.jobs.insert(
                key,
                JobEntry {
                    job,
                    attempt: 0,
                    lost: 0,
                    state: JobState::Pending,
                    backup: None,
                    leased_seq: 0,
                    leased_at: None,
                    ahead: 0,
                    loser: None,
                    check: None,
                },
            );
            self.pending.push_back(key);
            n += 1;
        }
        n
    }

    /// Remove a campaign and all its jobs (finished, failed or cancelled); leases of
    /// them simply vanish and later results for them are rejected — except for a
    /// `completed` campaign, every job of which has its result stored: a late result
    /// (the other copy of a backup lease) is then a duplicate.
    pub fn remove_campaign(&mut self, campaign: CampaignId, completed: bool) {
        if completed {
            self.completed.insert(campaign);
        }
        self.campaigns.remove(&campaign);
        self.jobs.retain(|k, _| k.campaign != campaign);
        self.pending.retain(|k| k.campaign != campaign);
        for s in self.workers.values_mut() {
            s.leases.retain(|k| k.campaign != campaign);
        }
    }

    /// The job of `key`, while it is in the table (pending, leased or being reported).
    pub fn job(&self, key: JobKey) -> Option<&v1::Job> {
        self.jobs.get(&key).map(|e| &e.job)
    }

    /// Jobs waiting for a lease.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }

    /// Jobs leased or being reported.
    pub fn leased_len(&self) -> usize {
        self.jobs.len() - self.pending.len()
    }

    /// Connected workers.
    pub fn workers(&self) -> &HashMap<WorkerId, Session> {
        &self.workers
    }

    /// Is there a running campaign this worker can work for (or none at all)?
    pub fn can_serve(&self, serves: &Serves) -> Result<()> {
        if self.campaigns.is_empty() || self.campaigns.values().any(|c| serves.runs(&c.sim_version))
        {
            return Ok(());
        }
        let mut needed: Vec<&str> = self
            .campaigns
            .values()
            .map(|c| c.sim_version.as_str())
            .collect();
        needed.sort_unstable();
        needed.dedup();
        Err(Error::Precondition {
            reason: format!(
                "{} cannot run any running campaign (they need {}); start a worker built \
                 from the same flapfarm version, or one that serves their problem",
                serves.describe(),
                needed.join(", ")
            ),
        })
    }

    /// Start a worker's session (a re-registration under the same id first returns the
    /// old session's leases to the queue).
    pub fn register(&mut self, id: WorkerId, session_template: Session, now: Instant) {
        self.drop_session(id);
        self.workers.insert(
            id,
            Session {
                last_seen: now,
                reported_at: now,
                job_ms: None,
                leases: HashSet::new(),
                drain_requested: false,
                cancelled: Vec::new(),
                streams: 0,
                ..session_template
            },
        );
    }

    /// A new session value for [`register`](Self::register), of a worker of the
    /// built-in problems (see [`Session::serving`]).
    pub fn session(sim_version: &str, capacity: u32, name: &str) -> Session {
        Session {
            serves: Serves::builtin(sim_version),
            capacity,
            name: name.to_string(),
            last_seen: Instant::now(),
            reported_at: Instant::now(),
            job_ms: None,
            leases: HashSet::new(),
            drain_requested: false,
            cancelled: Vec::new(),
            queue_was_drained: false,
            streams: 0,
        }
    }

    /// Worker `id` opens a `Work` stream, still holding the jobs `held`: its other
    /// leases (pushed on a stream that broke, perhaps never received) go to their backup
    /// holder or back to the front of the queue, without counting as lost. Returns the
    /// stream's token for [`LeaseTable::is_current_stream`], or `None` for an unknown
    /// worker.
    pub fn open_stream(
        &mut self,
        id: WorkerId,
        held: &HashSet<JobKey>,
        now: Instant,
    ) -> Option<u64> {
        let session = self.workers.get_mut(&id)?;
        session.streams += 1;
        session.last_seen = now;
        let token = session.streams;
        let lost: Vec<JobKey> = session
            .leases
            .iter()
            .filter(|k| !held.contains(k))
            .copied()
            .collect();
        for key in lost {
            self.give_up_lease(id, key);
        }
        self.heartbeat(id, now);
        Some(token)
    }

    /// Is `token` the newest stream of worker `id`? A stream superseded by a newer
    /// one (its worker reconnected before this side noticed the old connection die)
    /// must not push jobs into a connection nobody reads.
    pub fn is_current_stream(&self, id: WorkerId, token: u64) -> bool {
        self.workers.get(&id).is_some_and(|s| s.streams == token)
    }

    /// Whether the coordinator asked worker `id` to drain (`None`: unknown worker).
    pub fn drain_requested(&self, id: WorkerId) -> Option<bool> {
        self.workers.get(&id).map(|s| s.drain_requested)
    }

    /// Is nothing pending (a generation's last jobs are out), and is that news to
    /// worker `id`? Remembers what the worker was told, for its next call.
    pub fn note_drained(&mut self, id: WorkerId) -> DrainNotice {
        let drained = self.pending.is_empty();
        let Some(session) = self.workers.get_mut(&id) else {
            return DrainNotice {
                drained,
                news: false,
            };
        };
        let news = drained && !session.queue_was_drained && !session.leases.is_empty();
        session.queue_was_drained = drained;
        DrainNotice { drained, news }
    }

    /// Worker `id` is reporting: every job it has finished is in this call (see
    /// [`LeaseTable::lease`]'s backups).
    pub fn note_report(&mut self, id: WorkerId, now: Instant) {
        if let Some(s) = self.workers.get_mut(&id) {
            s.reported_at = now;
        }
    }

    /// Is this worker connected?
    pub fn is_registered(&self, id: WorkerId) -> bool {
        self.workers.contains_key(&id)
    }

    /// A heartbeat: the worker is alive and its leases are extended. Returns whether it
    /// should drain, or `None` for an unknown worker.
    pub fn heartbeat(&mut self, id: WorkerId, now: Instant) -> Option<bool> {
        let s = self.workers.get_mut(&id)?;
        s.last_seen = now;
        let deadline = now + self.config.lease_timeout;
        for k in &s.leases {
            let Some(j) = self.jobs.get_mut(k) else {
                continue;
            };
            if let JobState::Leased {
                worker,
                deadline: d,
                ..
            } = &mut j.state
                && *worker == id
            {
                *d = deadline;
            }
            if let Some(b) = &mut j.backup
                && b.worker == id
            {
                b.deadline = deadline;
            }
        }
        Some(s.drain_requested)
    }

    /// Ask every connected worker to drain at its next heartbeat.
    pub fn drain_all(&mut self) {
        for s in self.workers.values_mut() {
            s.drain_requested = true;
        }
    }

    /// Lease up to `max` jobs to a worker. `Ok(None)` for an unknown worker; an error
    /// if the queue holds work but none this worker's simulator version may run and no
    /// running campaign is compatible with it. An idle worker that finds nothing
    /// pending gets backup leases (see the module docs).
    pub fn lease(
        &mut self,
        id: WorkerId,
        max: usize,
        now: Instant,
    ) -> Result<Option<Vec<v1::Job>>> {
        // Asking is a sign of life.
        if let Some(session) = self.workers.get_mut(&id) {
            session.last_seen = now;
        }
        self.push(id, max, now)
    }

    /// Lease up to `max` jobs to a worker that did not ask (its stream has credit), as
    /// [`LeaseTable::lease`] does, but only to a worker heard from within two
    /// heartbeat intervals (two thirds of the lease timeout): pushing is no sign of
    /// life, and a worker cut off mid-stream must not be handed job after job that it
    /// will never see, each lease lost in turn until the job is given up.
    pub fn push(&mut self, id: WorkerId, max: usize, now: Instant) -> Result<Option<Vec<v1::Job>>> {
        let max = self.fair_share(max);
        let fresh = self.config.lease_timeout * 2 / 3;
        let Some(session) = self.workers.get_mut(&id) else {
            return Ok(None);
        };
        if now.saturating_duration_since(session.last_seen) > fresh {
            return Ok(Some(Vec::new()));
        }
        let serves = session.serves.clone();
        let idle = session.leases.is_empty();
        let deadline = now + self.config.lease_timeout;
        let mut out = self.lease_pending(id, &serves, max, now, deadline);
        if out.is_empty() && idle && self.config.backup_leases {
            self.lease_backups(id, &serves, max, now, deadline, &mut out);
        }
        if out.is_empty() && !self.pending.is_empty() {
            self.can_serve(&serves)?;
        }
        Ok(Some(out))
    }

    /// How many jobs a lease call asking for `max` may get: never more than the pending
    /// jobs divided among the connected workers (rounded up), so the end of a generation
    /// is spread over every worker instead of waiting on the one that leased the last big
    /// batch; at least 1, at most [`LeaseConfig::max_lease_batch`].
    fn fair_share(&self, max: usize) -> usize {
        let share = self.pending.len().div_ceil(self.workers.len().max(1));
        max.min(share.max(1)).clamp(1, self.config.max_lease_batch)
    }

    /// Lease up to `max` pending jobs, oldest first, to worker `id` (which `serves`).
    /// Jobs it cannot run stay pending, in their order.
    fn lease_pending(
        &mut self,
        id: WorkerId,
        serves: &Serves,
        max: usize,
        now: Instant,
        deadline: Instant,
    ) -> Vec<v1::Job> {
        let mut out = Vec::new();
        let Some(session) = self.workers.get_mut(&id) else {
            return out;
        };
        let mut skipped = Vec::new();
        while out.len() < max {
            let Some(key) = self.pending.pop_front() else {
                break;
            };
            let runnable = self
                .campaigns
                .get(&key.campaign)
                .is_some_and(|c| serves.runs(&c.sim_version));
            let Some(entry) = self.jobs.get_mut(&key) else {
                continue;
            };
            // A checked job goes to a worker that has neither computed nor held it (one
            // told it was done elsewhere would skip it).
            if !runnable || entry.check.as_ref().is_some_and(|c| c.knows(id)) {
                skipped.push(key);
                continue;
            }
            let job = entry.next_attempt();
            if let Some(c) = &mut entry.check {
                c.leased_to(id);
            }
            self.leases_seq += 1;
            entry.leased_seq = self.leases_seq;
            entry.leased_at = Some(now);
            entry.ahead = u32::try_from(session.leases.len()).unwrap_or(u32::MAX);
            entry.state = JobState::Leased {
                worker: id,
                attempt: job.attempt,
                deadline,
            };
            out.push(job);
            session.leases.insert(key);
        }
        for key in skipped.into_iter().rev() {
            self.pending.push_front(key);
        }
        out
    }

    /// Classify a reported result; an accepted one is marked as being written.
    pub fn begin_report(&mut self, id: WorkerId, key: JobKey, attempt: u32) -> Verdict {
        if let Some(entry) = self.jobs.get_mut(&key) {
            let other = match (entry.state, entry.backup) {
                (
                    JobState::Leased {
                        worker, attempt: a, ..
                    },
                    backup,
                ) if worker == id && a == attempt => Some(backup.map(|b| b.worker)),
                (JobState::Leased { worker, .. }, Some(b))
                    if b.worker == id && b.attempt == attempt =>
                {
                    Some(Some(worker))
                }
                _ => None,
            };
            if let Some(other) = other {
                entry.state = JobState::Reporting {
                    worker: id,
                    attempt,
                };
                entry.backup = None;
                entry.loser = other;
                // The other holder need not run it any more.
                if let Some(o) = other
                    && let Some(s) = self.workers.get_mut(&o)
                {
                    s.leases.remove(&key);
                    s.cancelled.push(key);
                }
                return Verdict::Accept;
            }
            // A checked job back in the queue for another opinion: a late copy from the
            // holder that lost it, or a second one from a worker already heard, adds
            // nothing.
            if entry.check.as_ref().is_some_and(|c| c.knows(id)) {
                return Verdict::Duplicate;
            }
            return match entry.state {
                // The other copy of a backed-up job is being stored.
                JobState::Reporting { .. } if entry.loser == Some(id) => Verdict::Duplicate,
                JobState::Leased { worker, .. } | JobState::Reporting { worker, .. }
                    if worker == id =>
                {
                    Verdict::Reject(format!(
                        "job {key}: attempt {attempt} is stale, the current attempt is {}",
                        entry.attempt
                    ))
                }
                JobState::Reporting { .. } => {
                    Verdict::Reject(format!("job {key} is being reported by another worker"))
                }
                _ => Verdict::Reject(format!("job {key} is not leased to worker {id}")),
            };
        }
        match self.campaigns.get(&key.campaign) {
            Some(c) if key.generation < c.generation || c.committed.contains(&key.index) => {
                Verdict::Duplicate
            }
            Some(_) => Verdict::Reject(format!("job {key} is not in the queue")),
            None if self.completed.contains(&key.campaign) => Verdict::Duplicate,
            None => Verdict::Reject(format!(
                "job {key}: campaign {} is not running on this coordinator",
                key.campaign
            )),
        }
    }

    /// The result of an accepted job could not be stored: it is leased again to the
    /// worker that reported it (which will retry), or queued if that worker is gone.
    pub fn abort_report(&mut self, key: JobKey, now: Instant) {
        let lease_timeout = self.config.lease_timeout;
        let Some(entry) = self.jobs.get_mut(&key) else {
            return;
        };
        entry.loser = None;
        if let JobState::Reporting { worker, attempt } = entry.state {
            if self.workers.contains_key(&worker) {
                entry.state = JobState::Leased {
                    worker,
                    attempt,
                    deadline: now + lease_timeout,
                };
            } else {
                entry.state = JobState::Pending;
                self.pending.push_front(key);
            }
        }
    }

    /// The job's result is stored: it leaves the queue. Returns whether it was there.
    pub fn commit(&mut self, key: JobKey) -> bool {
        let Some(entry) = self.jobs.remove(&key) else {
            return false;
        };
        let holders = match entry.state {
            JobState::Leased { worker, .. } | JobState::Reporting { worker, .. } => Some(worker),
            JobState::Pending => None,
        };
        for w in holders.into_iter().chain(entry.backup.map(|b| b.worker)) {
            if let Some(s) = self.workers.get_mut(&w) {
                s.leases.remove(&key);
            }
        }
        if entry.state == JobState::Pending {
            self.pending.retain(|k| *k != key);
        }
        if let Some(c) = self.campaigns.get_mut(&key.campaign)
            && c.generation == key.generation
        {
            c.committed.insert(key.index);
        }
        true
    }

    /// A worker leaves (drain or re-registration): its unreported leases go to their
    /// backup holder, or back to the front of the queue without counting as lost.
    /// Returns how many were given up.
    pub fn drop_session(&mut self, id: WorkerId) -> usize {
        let Some(s) = self.workers.get(&id) else {
            return 0;
        };
        let keys: Vec<JobKey> = s.leases.iter().copied().collect();
        let returned = keys
            .into_iter()
            .filter(|key| self.give_up_lease(id, *key))
            .count();
        self.workers.remove(&id);
        returned
    }

    /// Worker `id` gives up its lease of `key` (or its backup lease): the job stays
    /// with its other holder, or goes back to the front of the queue without counting
    /// as lost. Returns whether `id` was its primary holder.
    fn give_up_lease(&mut self, id: WorkerId, key: JobKey) -> bool {
        if let Some(s) = self.workers.get_mut(&id) {
            s.leases.remove(&key);
        }
        let Some(entry) = self.jobs.get_mut(&key) else {
            return false;
        };
        if entry.backup.is_some_and(|b| b.worker == id) {
            entry.backup = None;
            return false;
        }
        if !matches!(entry.state, JobState::Leased { worker, .. } if worker == id) {
            return false;
        }
        match entry.backup.take() {
            Some(b) => {
                entry.state = JobState::Leased {
                    worker: b.worker,
                    attempt: b.attempt,
                    deadline: b.deadline,
                }
            }
            None => {
                entry.state = JobState::Pending;
                self.pending.push_front(key);
            }
        }
        true
    }

    /// Expire silent workers and overdue leases. A lost lease of a backed-up job leaves
    /// it with the other holder; other lost leases go back to the front of the queue;
    /// jobs lost `max_attempts` times are removed and returned as exhausted. Also
    /// returns the workers whose sessions ended.
    pub fn expire(&mut self, now: Instant) -> (Vec<WorkerId>, Vec<Exhausted>) {
        let timeout = self.config.lease_timeout;
        let gone: Vec<WorkerId> = self
            .workers
            .iter()
            .filter(|(_, s)| now.saturating_duration_since(s.last_seen) > timeout)
            .map(|(id, _)| *id)
            .collect();
        for id in &gone {
            self.workers.remove(id);
        }
        let alive =
            |w: &WorkerId, deadline: Instant| deadline >= now && self.workers.contains_key(w);
        // (key, primary lost, backup lost)
        let mut lost: Vec<(JobKey, bool, bool)> = Vec::new();
        for (key, entry) in &self.jobs {
            if let JobState::Leased {
                worker, deadline, ..
            } = entry.state
            {
                let primary = !alive(&worker, deadline);
                let backup = entry.backup.is_some_and(|b| !alive(&b.worker, b.deadline));
                if primary || backup {
                    lost.push((*key, primary, backup));
                }
            }
        }
        lost.sort_unstable();
        let mut exhausted = Vec::new();
        for (key, primary, backup) in lost.into_iter().rev() {
            let max_attempts = self.config.max_attempts;
            let Some(entry) = self.jobs.get_mut(&key) else {
                continue;
            };
            let JobState::Leased { worker, .. } = entry.state else {
                continue;
            };
            if backup && let Some(b) = entry.backup.take() {
                if let Some(s) = self.workers.get_mut(&b.worker) {
                    s.leases.remove(&key);
                }
                entry.lost += 1;
                self.lease_expiries += 1;
            }
            if !primary {
                continue;
            }
            if let Some(s) = self.workers.get_mut(&worker) {
                s.leases.remove(&key);
            }
            entry.lost += 1;
            self.lease_expiries += 1;
            if let Some(b) = entry.backup.take() {
                // The backup holder carries on with it.
                entry.state = JobState::Leased {
                    worker: b.worker,
                    attempt: b.attempt,
                    deadline: b.deadline,
                };
            } else if entry.lost >= max_attempts {
                exhausted.push(Exhausted {
                    key,
                    lost: entry.lost,
                });
                entry.state = JobState::Reporting {
                    worker: WorkerId(0),
                    attempt: entry.attempt,
                };
            } else {
                entry.state = JobState::Pending;
                self.pending.push_front(key);
            }
        }
        exhausted.sort_by_key(|e| e.key);
        (gone, exhausted)
    }
}

#[cfg(test)]
mod tests;
