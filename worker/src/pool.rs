//! The evaluation pool: `capacity` OS threads that take chunks of leased jobs from one
//! queue, evaluate them with [`eval::wire::evaluate_job`] and hand the results to
//! the reporter. A chunk is several cheap jobs (so 1 µs test-problem evaluations do not
//! pay a queue hand-off each) or one expensive one (so the threads stay balanced).
//!
//! Bookkeeping is shared through atomics: `in_flight` counts jobs leased and not yet
//! finished (exact: incremented before a chunk is queued, decremented by the thread
//! once the chunk's results are in the done list), so "every leased job is done" and
//! "there is room for another lease" need no locks; `epoch` names the current
//! registration, and a chunk of an older one is discarded unevaluated (its leases
//! belong to a worker id the coordinator has forgotten); `stopping` makes the threads
//! skip jobs not yet started when the worker leaves; a job the coordinator reports
//! *cancelled* (its result was stored from another worker's backup copy) is skipped if
//! it has not started. The threads hand the reporter finished chunks through a done list
//! (below), not a channel, so a chunk costs no hand-off wake-up either.
//!
//! # Waking the I/O thread only when it has something to do
//!
//! A finished chunk goes into the *done list* (a mutex-guarded list), not down a channel:
//! waking the worker's I/O thread after every job cost a context switch per job and,
//! on a machine whose cores all run simulations, the woken thread preempted a
//! simulation thread. A thread wakes the reporter ([`Shared::results_ready`]) only
//! when the done list receives its first result since the last report (so the flush
//! timer starts), when it holds `report_batch_max` results, or when nothing leased is
//! left to run. The leaser waits on a semaphore of lease slots
//! ([`Shared::lease_slots`]): a finished chunk returns its jobs' slots, and the leaser's
//! `acquire_many` is woken only once enough slots are free for its next lease (the
//! level at which it asks for more, `capacity + lease size` jobs leased and not done).
//! Mid-generation that is one wake per lease instead of one per job.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::Instant;

use flapfarm_proto::v1::{Job, JobKey, JobResult, job_result};
use tokio::sync::{Notify, Semaphore};

use crate::{Error, Result};
use eval::wire::evaluate_job;

/// A slice of one lease, evaluated by one thread.
pub(crate) struct Chunk {
    epoch: u64,
    jobs: Vec<Job>,
}

/// What a thread hands the reporter for one chunk.
pub(crate) struct Done {
    /// Registration the chunk was leased under.
    pub epoch: u64,
    /// Jobs in the chunk (evaluated or skipped).
    pub jobs: usize,
    /// Results of the evaluated ones.
    pub results: Vec<JobResult>,
}

/// Finished chunks the reporter has not collected yet.
#[derive(Default)]
struct DoneList {
    done: Vec<Done>,
    /// Results in `done`, and in the reporter's batch since its last report (the
    /// threads wake the reporter again once this reaches `report_batch_max`).
    held: usize,
    /// The reporter has been woken for results it has not reported yet (its flush
    /// timer runs): the next results need not wake it.
    armed: bool,
}

/// Counters and flags shared by the pool, the leaser and the reporter.
pub(crate) struct Shared {
    /// Jobs leased and not finished (their results not in the done list yet).
    pub in_flight: AtomicUsize,
    /// Free slots of the lease window: [`LEASE_WINDOW`]`(capacity, max_lease_jobs)`
    /// minus `in_flight`, outside the leaser's hold (see [`lease_window`]).
    pub lease_slots: Semaphore,
    /// Finished chunks waiting for the reporter.
    done_list: Mutex<DoneList>,
    /// Results in the done list that wake the reporter at once, >= 1.
    report_batch_max: AtomicUsize,
    /// Signalled when the reporter has something to do (see the module docs).
    pub results_ready: Notify,
    /// Current registration; chunks of another are discarded.
    pub epoch: AtomicU64,
    /// Leaving: do not start queued jobs.
    pub stopping: AtomicBool,
    /// Jobs evaluated.
    pub evaluated: AtomicU64,
    /// Of those, results that are failures.
    pub failed: AtomicU64,
    /// Jobs discarded unevaluated (leaving, or leased under a forgotten registration).
    pub skipped: AtomicU64,
    /// Jobs not run because the coordinator had their result from another worker.
    pub cancelled: AtomicU64,
    /// Keys of such jobs not reached yet (campaign, generation, index).
    cancelled_keys: Mutex<HashSet<(i64, u32, u32)>>,
    /// Sum of evaluation wall times, ns.
    pub busy_ns: AtomicU64,
    /// Moving average of one job's evaluation time, ms, as f64 bits (0 = none yet).
    mean_job_ms_bits: AtomicU64,
    /// Successful registrations.
    pub registrations: AtomicU64,
    /// Lease calls answered.
    pub lease_calls: AtomicU64,
    /// Jobs received in leases.
    pub jobs_leased: AtomicU64,
    /// Report calls answered.
    pub report_calls: AtomicU64,
    /// Results the coordinator acknowledged (accepted or duplicate).
    pub reported: AtomicU64,
    /// Results the coordinator rejected.
    pub rejected: AtomicU64,
    /// Results evaluated but never acknowledged (registration lost, or the coordinator
    /// unreachable while leaving).
    pub dropped: AtomicU64,
}

/// The lease window of a worker: the most jobs it holds leased and not done, slots of
/// [`Shared::lease_slots`]. The leaser asks for `n` more when at most `capacity + n − 1`
/// are held, so `capacity + 2·max_lease_jobs` always fits.
pub(crate) fn lease_window(capacity: usize, max_lease_jobs: usize) -> usize {
    capacity + 2 * max_lease_jobs
}

impl Shared {
    /// Fresh bookkeeping for a lease window of `window` jobs.
    pub fn new(window: usize) -> Shared {
        Shared {
            in_flight: AtomicUsize::new(0),
            lease_slots: Semaphore::new(window),
            done_list: Mutex::default(),
            report_batch_max: AtomicUsize::new(1),
            results_ready: Notify::new(),
            epoch: AtomicU64::new(0),
            stopping: AtomicBool::new(false),
            evaluated: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            cancelled: AtomicU64::new(0),
            cancelled_keys: Mutex::default(),
            busy_ns: AtomicU64::new(0),
            mean_job_ms_bits: AtomicU64::new(0),
            registrations: AtomicU64::new(0),
            lease_calls: AtomicU64::new(0),
            jobs_leased: AtomicU64::new(0),
            report_calls: AtomicU64::new(0),
            reported: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    fn done_list(&self) -> std::sync::MutexGuard<'_, DoneList> {
        // A poisoned lock only means a thread panicked while pushing; the list is whole.
        self.done_list.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A thread finished a chunk: queue it for the reporter, count it off `in_flight`,
    /// and wake the reporter or the leaser if they have something to do.
    fn finish(&self, done: Done) {
        let (jobs, results) = (done.jobs, done.results.len());
        let wake_reporter_early = {
            let mut o = self.done_list();
            o.done.push(done);
            o.held += results;
            let first = results > 0 && !o.armed;
            o.armed |= first;
            first || o.held >= self.report_batch_max.load(Ordering::Relaxed)
        };
        // After the push: whoever sees in_flight == 0 finds every result in the done list.
        let left = self.in_flight.fetch_sub(jobs, Ordering::SeqCst) - jobs;
        self.lease_slots.add_permits(jobs);
        if wake_reporter_early || left == 0 {
            self.results_ready.notify_one();
        }
    }

    /// The reporter takes the finished chunks. With `reported`, it is about to send
    /// everything it holds: the count restarts and the next result wakes it again.
    pub fn take_done(&self, reported: bool) -> Vec<Done> {
        let mut o = self.done_list();
        if reported {
            o.held = 0;
            o.armed = false;
        }
        std::mem::take(&mut o.done)
    }

    /// Remember jobs the coordinator reports done elsewhere, to skip them.
    pub fn cancel(&self, keys: &[JobKey]) {
        if keys.is_empty() {
            return;
        }
        let mut set = self
            .cancelled_keys
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        // Keys of jobs that had already run are never looked up again: a bound keeps
        // the set from growing over a long run (a key dropped early only costs one
        // evaluation whose result is a duplicate).
        if set.len() > 4096 {
            set.clear();
        }
        set.extend(keys.iter().map(|k| (k.campaign_id, k.generation, k.index)));
    }

    /// Was this job reported done elsewhere? (Forgets it: it is asked once.)
    fn take_cancelled(&self, job: &Job) -> bool {
        let Some(k) = &job.key else {
            return false;
        };
        let mut set = self
            .cancelled_keys
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        !set.is_empty() && set.remove(&(k.campaign_id, k.generation, k.index))
    }

    /// Moving average of one evaluation's wall time, ms, if any job was timed.
    pub fn mean_job_ms(&self) -> Option<f64> {
        let m = f64::from_bits(self.mean_job_ms_bits.load(Ordering::Relaxed));
        (m > 0.0).then_some(m)
    }

    fn record_chunk(&self, jobs: usize, busy_ns: u64) {
        if jobs == 0 {
            return;
        }
        self.busy_ns.fetch_add(busy_ns, Ordering::Relaxed);
        let sample = (busy_ns as f64 / 1e6 / jobs as f64).max(1e-6);
        let old = f64::from_bits(self.mean_job_ms_bits.load(Ordering::Relaxed));
        // Exponential moving average, weight 0.2 per chunk; the racy read-modify-write
        // between threads loses a sample at worst.
        let new = if old > 0.0 {
            0.8 * old + 0.2 * sample
        } else {
            sample
        };
        self.mean_job_ms_bits
            .store(new.to_bits(), Ordering::Relaxed);
    }
}

/// The evaluation threads and their queue.
pub(crate) struct Pool {
    pub shared: Arc<Shared>,
    submitter: Submitter,
    threads: Vec<JoinHandle<()>>,
}

/// A handle to queue leased jobs (the lease task holds one).
#[derive(Clone)]
pub(crate) struct Submitter {
    queue: mpsc::Sender<Chunk>,
    shared: Arc<Shared>,
    capacity: usize,
}

impl Pool {
    /// Start `capacity` threads that put finished chunks in the done list
    /// ([`Shared::take_done`]) and wake the reporter once `report_batch_max` results
    /// wait there (or on the other occasions in the module docs).
    pub fn start(capacity: usize, max_lease_jobs: usize, report_batch_max: usize) -> Result<Pool> {
        let shared = Arc::new(Shared::new(lease_window(capacity, max_lease_jobs)));
        shared
            .report_batch_max
            .store(report_batch_max.max(1), Ordering::Relaxed);
        let (tx, rx) = mpsc::channel::<Chunk>();
        let rx = Arc::new(Mutex::new(rx));
        let mut threads = Vec::with_capacity(capacity);
        for i in 0..capacity {
            let (rx, shared) = (rx.clone(), shared.clone());
            let t = std::thread::Builder::new()
                .name(format!("flapfarm-eval-{i}"))
                .spawn(move || eval_thread(&rx, &shared))
                .map_err(Error::Thread)?;
            threads.push(t);
        }
        Ok(Pool {
            submitter: Submitter {
                queue: tx,
                shared: shared.clone(),
                capacity,
            },
            shared,
            threads,
        })
    }

    /// A handle to queue jobs.
    pub fn submitter(&self) -> Submitter {
        self.submitter.clone()
    }

    /// Stop the threads (once every submitter is gone and the queue is empty) and wait
    /// for them.
    pub fn join(self) {
        let Pool {
            submitter, threads, ..
        } = self;
        drop(submitter);
        for t in threads {
            // A thread that panicked outside catch_unwind has nothing left to report.
            let _ = t.join();
        }
    }
}

impl Submitter {
    /// Queue the jobs of one lease (already counted in `in_flight`), split into chunks
    /// of about `lease / (4 × capacity)` jobs, at most ~2 ms of work each.
    pub fn submit(&self, epoch: u64, jobs: Vec<Job>) {
        let n = jobs.len();
        let by_share = n.div_ceil(4 * self.capacity).max(1);
        let by_time = match self.shared.mean_job_ms() {
            Some(ms) => ((2.0 / ms) as usize).max(1),
            None => 1,
        };
        let chunk = by_share.min(by_time);
        let mut jobs = jobs.into_iter();
        loop {
            let part: Vec<Job> = jobs.by_ref().take(chunk).collect();
            if part.is_empty() {
                break;
            }
            // The receiver lives as long as the threads, which outlive every submitter.
            if self.queue.send(Chunk { epoch, jobs: part }).is_err() {
                break;
            }
        }
    }
}

fn eval_thread(rx: &Mutex<mpsc::Receiver<Chunk>>, shared: &Shared) {
    loop {
        let chunk = {
            // A poisoned lock only means another thread panicked while holding it; the
            // receiver itself is still sound.
            let guard = rx.lock().unwrap_or_else(|p| p.into_inner());
            guard.recv()
        };
        let Ok(chunk) = chunk else { return };
        let jobs = chunk.jobs.len();
        let mut results = Vec::with_capacity(jobs);
        let mut busy_ns = 0u64;
        for job in &chunk.jobs {
            if shared.stopping.load(Ordering::Relaxed)
                || shared.epoch.load(Ordering::Relaxed) != chunk.epoch
            {
                shared.skipped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            if shared.take_cancelled(job) {
                shared.cancelled.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let t0 = Instant::now();
            let r = evaluate_job(job);
            busy_ns += t0.elapsed().as_nanos() as u64;
            if matches!(r.outcome, Some(job_result::Outcome::Failure(_))) {
                shared.failed.fetch_add(1, Ordering::Relaxed);
            }
            results.push(r);
        }
        shared
            .evaluated
            .fetch_add(results.len() as u64, Ordering::Relaxed);
        shared.record_chunk(results.len(), busy_ns);
        shared.finish(Done {
            epoch: chunk.epoch,
            jobs,
            results,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flapfarm_proto::v1::{TestProblemTask, job::Task};

    fn job(i: u32) -> Job {
        Job {
            key: Some(JobKey {
                campaign_id: 1,
                generation: 0,
                index: i,
            }),
            attempt: 1,
            sim_version: "test-problem/zdt1".into(),
            task: Some(Task::TestProblem(TestProblemTask {
                problem: "zdt1".into(),
                x: vec![0.5; 30],
                panic_below_x0: None,
            })),
        }
    }

    /// Chunks from the done list until `jobs` jobs came back (10 s at most).
    fn wait_done(shared: &Shared, jobs: usize) -> Vec<Done> {
        let until = Instant::now() + std::time::Duration::from_secs(10);
        let (mut got, mut n) = (Vec::new(), 0);
        while n < jobs {
            assert!(Instant::now() < until, "only {n} of {jobs} jobs came back");
            for d in shared.take_done(false) {
                n += d.jobs;
                got.push(d);
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        got
    }

    #[test]
    fn a_job_cancelled_before_it_starts_is_skipped_and_counted() {
        let pool = Pool::start(1, 10, 100).unwrap();
        let shared = pool.shared.clone();
        shared.cancel(&[JobKey {
            campaign_id: 1,
            generation: 0,
            index: 1,
        }]);
        shared.in_flight.fetch_add(3, Ordering::AcqRel);
        pool.submitter().submit(0, vec![job(0), job(1), job(2)]);
        let mut done: Vec<u32> = wait_done(&shared, 3)
            .into_iter()
            .flat_map(|d| d.results)
            .map(|r| r.key.unwrap().index)
            .collect();
        done.sort_unstable();
        assert_eq!(done, [0, 2]);
        assert_eq!(shared.cancelled.load(Ordering::Relaxed), 1);
        assert_eq!(shared.evaluated.load(Ordering::Relaxed), 2);
        assert_eq!(shared.in_flight.load(Ordering::Acquire), 0);
        // Asked once: the same key is not skipped a second time.
        shared.in_flight.fetch_add(1, Ordering::AcqRel);
        pool.submitter().submit(0, vec![job(1)]);
        assert_eq!(wait_done(&shared, 1)[0].results.len(), 1);
        pool.join();
    }

    /// Whether `n` holds a wake-up (consumes it).
    fn woken(n: &Notify) -> bool {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        rt.block_on(async {
            tokio::time::timeout(std::time::Duration::from_millis(1), n.notified())
                .await
                .is_ok()
        })
    }

    fn finished(results: usize) -> Done {
        Done {
            epoch: 0,
            jobs: 1,
            results: (0..results)
                .map(|i| JobResult {
                    key: job(i as u32).key,
                    ..JobResult::default()
                })
                .collect(),
        }
    }

    #[test]
    fn the_reporter_is_woken_only_when_it_has_work_and_slots_come_back() {
        // A window of 6 slots, all holding leased jobs.
        let shared = Shared::new(6);
        shared.report_batch_max.store(3, Ordering::Relaxed);
        shared.in_flight.store(6, Ordering::SeqCst);
        shared.lease_slots.try_acquire_many(6).unwrap().forget();
        // The first result starts the reporter's flush timer; its slot is free again.
        shared.finish(finished(1));
        assert!(woken(&shared.results_ready));
        assert_eq!(shared.lease_slots.available_permits(), 1);
        // The second does not wake it: the reporter knows results wait.
        shared.finish(finished(1));
        assert!(!woken(&shared.results_ready));
        // 3 results held: a full batch; 3 slots free, enough for a lease of 3.
        shared.finish(finished(1));
        assert_eq!(shared.lease_slots.available_permits(), 3);
        assert!(woken(&shared.results_ready));
        assert_eq!(shared.take_done(false).len(), 3);
        // Collected but not reported: still a full batch, the reporter is woken again.
        shared.finish(finished(0));
        assert!(woken(&shared.results_ready));
        // Reported: the count restarts, and the next result wakes the reporter.
        assert_eq!(shared.take_done(true).len(), 1);
        shared.finish(finished(0));
        assert!(!woken(&shared.results_ready));
        // The last leased job: the reporter sends what it holds at once.
        shared.finish(finished(1));
        assert_eq!(shared.in_flight.load(Ordering::SeqCst), 0);
        assert!(woken(&shared.results_ready));
    }
}
