//! Verification by recomputation: jobs whose result is accepted only once two
//! independent computations agree bit for bit, and the workers caught disagreeing.
//!
//! Simulations are deterministic, so honest workers give the same bits for a job
//! (BOINC's redundancy and validation rest on the same property). A *checked* job
//! collects opinions: the result each worker reported for it (and, for a cached result
//! being reused for the first time, the stored result and its worker). Its first result
//! does not complete it: the job goes back to the queue for a worker that has not
//! given an opinion yet. When two opinions agree, that result is stored and every
//! worker whose opinion differs is a liar, to be quarantined. When two disagree, a
//! third opinion decides: the coordinator's own computation where it can compute the
//! job (the built-in problems), else a third worker's. Nothing about a checked job
//! tells its worker it is one: its lease and its Report answer are those of any job.
//!
//! Which jobs are checked is chosen by a keyed hash of the job key with a key drawn at
//! random when the table is made, so a worker cannot tell which of its jobs will be
//! compared, and an honest farm's results (and fronts) are exactly what they would be
//! unchecked.

use std::collections::HashSet;
use std::hash::BuildHasher;

use eval::Evaluation;
use store::{JobKey, WorkerId};

use super::{JobState, LeaseTable};

/// Who computed an opinion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// A worker.
    Worker(WorkerId),
    /// The coordinator itself (trusted).
    Coordinator,
}

/// One computation of a checked job's result.
#[derive(Debug, Clone)]
pub struct Opinion {
    /// Who computed it.
    pub source: Source,
    /// Its result.
    pub evaluation: Evaluation,
    /// The attempt it was reported under (the stored row's attempt if it is chosen).
    pub attempt: u32,
}

/// A checked job's opinions so far.
#[derive(Debug, Clone, Default)]
pub struct Check {
    opinions: Vec<Opinion>,
    /// The stored evaluation being verified by this job (a cache hit's first reuse).
    verifies: Option<JobKey>,
    /// Every worker that held a lease of it: a late copy from one of them (a lost
    /// backup, a lease given up) is a duplicate once the job is back in the queue.
    held: HashSet<WorkerId>,
}

impl Check {
    /// A check of a sampled job: no opinion yet.
    pub fn sampled() -> Check {
        Check::default()
    }

    /// A check of a cached result `evaluation` (stored as `from`, computed by `worker`)
    /// before its first reuse: the stored result is the first opinion.
    pub fn of_cached(from: JobKey, worker: WorkerId, evaluation: Evaluation) -> Check {
        Check {
            opinions: vec![Opinion {
                source: Source::Worker(worker),
                evaluation,
                attempt: 1,
            }],
            verifies: Some(from),
            held: HashSet::new(),
        }
    }

    /// Has worker `id` given an opinion (so another must be asked)?
    pub fn heard_from(&self, id: WorkerId) -> bool {
        self.opinions.iter().any(|o| o.source == Source::Worker(id))
    }

    /// Worker `id` is given a lease of the job.
    pub(super) fn leased_to(&mut self, id: WorkerId) {
        self.held.insert(id);
    }

    /// Has worker `id` held a lease of the job, or given an opinion on it?
    pub(super) fn knows(&self, id: WorkerId) -> bool {
        self.held.contains(&id) || self.heard_from(id)
    }

    /// The agreed result, if two opinions agree, or (with the coordinator's opinion in)
    /// the coordinator's result.
    fn agreed(&self) -> Option<&Opinion> {
        for (i, a) in self.opinions.iter().enumerate() {
            if self.opinions[i + 1..]
                .iter()
                .any(|b| a.evaluation.same_result(&b.evaluation))
            {
                return Some(a);
            }
        }
        self.opinions
            .iter()
            .find(|o| o.source == Source::Coordinator)
    }
}

/// Where a checked job stands after an opinion.
#[derive(Debug, Clone)]
pub enum Decision {
    /// Its result is known: store and tell `agreed`; quarantine the `liars` (workers whose
    /// opinion differs); mark `verifies` (the cached evaluation checked) verified if it
    /// was right.
    Agreed {
        /// The result two computations agree on.
        agreed: Box<Opinion>,
        /// Workers whose result differs.
        liars: Vec<WorkerId>,
        /// The stored evaluation this job verified, if it was right.
        verifies: Option<JobKey>,
    },
    /// It needs another opinion: the coordinator's, or (queued again with
    /// [`LeaseTable::requeue_for_opinion`]) a worker's that has not given one.
    Another {
        /// Do the opinions so far disagree?
        disputed: bool,
    },
}

impl LeaseTable {
    /// Is job `key` one of the sampled share to check (see the module docs)?
    pub fn sampled(&self, key: JobKey) -> bool {
        if self.sample <= 0.0 {
            return false;
        }
        // The top 53 bits as a uniform number in [0, 1).
        ((self.sample_key.hash_one(key) >> 11) as f64) / ((1u64 << 53) as f64) < self.sample
    }

    /// Check job `key` (queued): its result is stored only once two computations agree.
    pub fn require_check(&mut self, key: JobKey, check: Check) {
        if let Some(e) = self.jobs.get_mut(&key) {
            e.check = Some(check);
        }
    }

    /// Is job `key` checked?
    pub fn is_checked(&self, key: JobKey) -> bool {
        self.jobs.get(&key).is_some_and(|e| e.check.is_some())
    }

    /// Add an opinion to checked job `key`, whose result is being reported (accepted by
    /// [`LeaseTable::begin_report`]) or computed by the coordinator. `None` if the job is
    /// not checked (or gone).
    pub fn add_opinion(&mut self, key: JobKey, opinion: Opinion) -> Option<Decision> {
        let entry = self.jobs.get_mut(&key)?;
        let check = entry.check.as_mut()?;
        check.opinions.push(opinion);
        if let Some(agreed) = check.agreed().cloned() {
            let liars: Vec<WorkerId> = check
                .opinions
                .iter()
                .filter(|o| !o.evaluation.same_result(&agreed.evaluation))
                .filter_map(|o| match o.source {
                    Source::Worker(w) => Some(w),
                    Source::Coordinator => None,
                })
                .collect();
            let verifies = check.verifies.filter(|_| {
                check
                    .opinions
                    .first()
                    .is_some_and(|o| o.evaluation.same_result(&agreed.evaluation))
            });
            return Some(Decision::Agreed {
                agreed: Box::new(agreed),
                liars,
                verifies,
            });
        }
        let disputed = check.opinions.len() > 1;
        Some(Decision::Another { disputed })
    }

    /// Put a checked job whose reported result was taken as an opinion back at the front
    /// of the queue, out of its reporter's leases.
    pub fn requeue_for_opinion(&mut self, key: JobKey) {
        let Some(entry) = self.jobs.get_mut(&key) else {
            return;
        };
        if let JobState::Reporting { worker, .. } = entry.state
            && let Some(s) = self.workers.get_mut(&worker)
        {
            s.leases.remove(&key);
        }
        // `loser` stays: its late copy of the job is a duplicate (see `begin_report`).
        if !matches!(entry.state, JobState::Pending) {
            entry.state = JobState::Pending;
            self.pending.push_front(key);
        }
    }

    /// Can a connected worker that has neither given an opinion on checked job `key` nor
    /// held it run it? (A worker that held it may have been told it was done elsewhere,
    /// and would skip it.)
    pub fn another_worker_for(&self, key: JobKey) -> bool {
        let Some(entry) = self.jobs.get(&key) else {
            return false;
        };
        let Some(check) = &entry.check else {
            return false;
        };
        let Some(campaign) = self.campaigns.get(&key.campaign) else {
            return false;
        };
        self.workers
            .iter()
            .any(|(id, s)| !check.knows(*id) && s.serves.runs(&campaign.sim_version))
    }

    /// Quarantine worker `id`: its session ends (its leases return to the queue), it is
    /// refused from now on, and its opinions on checked jobs are forgotten (another
    /// worker's are asked instead).
    pub fn quarantine(&mut self, id: WorkerId) {
        self.drop_session(id);
        self.quarantined.insert(id);
        for entry in self.jobs.values_mut() {
            if let Some(c) = &mut entry.check {
                // A cached result of the liar's is not verified by this job any more.
                if c.opinions
                    .first()
                    .is_some_and(|o| o.source == Source::Worker(id))
                {
                    c.verifies = None;
                }
                c.opinions.retain(|o| o.source != Source::Worker(id));
            }
        }
    }

    /// Is worker `id` quarantined?
    pub fn is_quarantined(&self, id: WorkerId) -> bool {
        self.quarantined.contains(&id)
    }

    /// PERMISSION_DENIED for a quarantined worker.
    pub fn refuse_quarantined(&self, id: WorkerId) -> crate::Result<()> {
        if self.is_quarantined(id) {
            return Err(crate::Error::Quarantined { worker: id });
        }
        Ok(())
    }

    /// Checked jobs waiting in the queue that the connected workers may not take (each
    /// that could run it has computed or held it): the coordinator must compute them.
    /// None while no connected worker could run them at all (the farm is empty).
    pub fn stranded_checks(&self) -> Vec<JobKey> {
        self.pending
            .iter()
            .filter(|k| {
                self.is_checked(**k) && self.runnable_here(**k) && !self.another_worker_for(**k)
            })
            .copied()
            .collect()
    }

    /// Can some connected worker run job `key`'s campaign?
    fn runnable_here(&self, key: JobKey) -> bool {
        self.campaigns
            .get(&key.campaign)
            .is_some_and(|c| self.workers.values().any(|s| s.serves.runs(&c.sim_version)))
    }
}
