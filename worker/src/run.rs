//! The worker process's loop: register, lease ahead, evaluate on every core, report in
//! batches, heartbeat, reconnect, drain. See the crate docs for the behaviour as a
//! whole; this module is the mechanics.
//!
//! # Tasks of one registration ("session")
//!
//! * the **leaser** (a tokio task) keeps `capacity + max_jobs` jobs leased and not yet
//!   done, so the next lease is there before the threads run dry, and sizes each lease
//!   to ~`lease_target_ms` of work per thread;
//! * the **heartbeat** (a tokio task) calls Heartbeat every `heartbeat_interval_ms`;
//! * the **reporter** (the session's own future) collects finished chunks from the
//!   pool and sends a Report when `report_batch_max` results wait, when the oldest has
//!   waited `report_flush_ms`, at once when every leased job is done (so the end of a
//!   generation is not held up by the flush interval), and at once when a Lease answer
//!   says the coordinator's queue has drained (`queue_drained`: the generation's last
//!   jobs are out, so the results held are stored while those run and only the last
//!   few are left to store when they finish).
//!
//! Calls that fail with a transient status (UNAVAILABLE, DEADLINE_EXCEEDED, ...) are
//! retried under the same worker id with backoff — the tonic channel reconnects by
//! itself — so a network blip loses nothing. NOT_FOUND (the coordinator does not know
//! this id: it restarted or expired us) ends the session: its queued jobs and unsent
//! results are dropped (the coordinator re-queues those jobs) and the worker registers
//! again. Any other unexpected status also ends the session, after a best-effort Drain
//! so its leases return at once.

use std::convert::Infallible;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use flapfarm_proto::v1::{self, worker_service_client::WorkerServiceClient};
use flapfarm_rpc::security::{ClientSecurity, TokenInterceptor};
use flapfarm_rpc::telemetry::{self, Readiness};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;
use tonic::{Code, Request};
use tracing::{debug, error, info, warn};

use crate::config::WorkerConfig;
use crate::pool::{self, Done, Pool, Shared, Submitter};
use crate::{Error, Result};
use eval::wire::SimVersionMemo;
use flapfarm_rpc::Backoff;

/// The coordinator client: the channel (TLS for `https://`) with the token attached.
type Client = WorkerServiceClient<InterceptedService<Channel, TokenInterceptor>>;

/// Largest gRPC message the worker sends or accepts, bytes.
/// Timeout of a Register, Report, Heartbeat or Drain call (a Lease gets its wait on top).
const CALL_TIMEOUT: Duration = Duration::from_secs(30);

/// What a worker did, logged at exit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WorkerStats {
    /// Evaluation threads.
    pub capacity: usize,
    /// Successful registrations (more than 1 after the coordinator restarted).
    pub registrations: u64,
    /// Lease calls answered.
    pub lease_calls: u64,
    /// Jobs received in leases.
    pub jobs_leased: u64,
    /// Jobs evaluated.
    pub evaluated: u64,
    /// Of those, failures (bad task, simulator error or panic).
    pub failed: u64,
    /// Jobs leased but not started (leaving, or their registration was lost).
    pub skipped: u64,
    /// Jobs not run because their result came from another worker's backup lease.
    pub cancelled: u64,
    /// Report calls answered.
    pub report_calls: u64,
    /// Results acknowledged by the coordinator (accepted or duplicate).
    pub reported: u64,
    /// Results the coordinator rejected (logged at warn).
    pub rejected: u64,
    /// Results evaluated but never acknowledged.
    pub dropped: u64,
    /// Total evaluation time over all threads, s.
    pub busy_s: f64,
    /// Wall time of [`run`], s.
    pub wall_s: f64,
}

impl WorkerStats {
    /// Fraction of the threads' wall time spent evaluating, in [0, 1].
    pub fn utilisation(&self) -> f64 {
        if self.wall_s > 0.0 && self.capacity > 0 {
            (self.busy_s / (self.wall_s * self.capacity as f64)).min(1.0)
        } else {
            0.0
        }
    }

    fn collect(shared: &Shared, capacity: usize, wall: Duration) -> Self {
        let get = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
        WorkerStats {
            capacity,
            registrations: get(&shared.registrations),
            lease_calls: get(&shared.lease_calls),
            jobs_leased: get(&shared.jobs_leased),
            evaluated: get(&shared.evaluated),
            failed: get(&shared.failed),
            skipped: get(&shared.skipped),
            cancelled: get(&shared.cancelled),
            report_calls: get(&shared.report_calls),
            reported: get(&shared.reported),
            rejected: get(&shared.rejected),
            dropped: get(&shared.dropped),
            busy_s: get(&shared.busy_ns) as f64 / 1e9,
            wall_s: wall.as_secs_f64(),
        }
    }
}

/// Run a worker until `shutdown` resolves, the coordinator asks it to drain, or the
/// coordinator refuses it. Returns what it did; an `Err` only for a refusal
/// (FAILED_PRECONDITION, after draining), a sim-version mismatch, or a bad config.
pub async fn run(config: WorkerConfig, shutdown: impl Future<Output = ()>) -> Result<WorkerStats> {
    config.validate()?;
    let started = Instant::now();
    // TLS files and the token are read once, here: a missing file is a bad argument.
    let security = ClientSecurity::load(&config.security, &config.coordinator_url)
        .map_err(|e| Error::invalid("security", e.to_string()))?;
    let endpoint = security
        .endpoint(&config.coordinator_url)
        .map_err(|e| Error::invalid("coordinator", e.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(Duration::from_secs(10))
        .keep_alive_timeout(Duration::from_secs(20));
    let interceptor = security
        .interceptor()
        .map_err(|e| Error::invalid("token", e.to_string()))?;
    let client = WorkerServiceClient::with_interceptor(endpoint.connect_lazy(), interceptor)
        .max_decoding_message_size(flapfarm_rpc::DEFAULT_MAX_MESSAGE_BYTES)
        .max_encoding_message_size(flapfarm_rpc::DEFAULT_MAX_MESSAGE_BYTES);
    let pool = Pool::start(
        config.capacity,
        config.max_lease_jobs as usize,
        config.report_batch_max,
    )?;
    // Ready (GET /ready answers 200) while registered with the coordinator.
    let readiness = Readiness::new();
    if let Some(addr) = &config.metrics_listen {
        let (registry, hook) = crate::metrics::registry(pool.shared.clone(), config.capacity);
        telemetry::spawn_metrics_server(addr, registry, Some(hook), readiness.clone())
            .await
            .map_err(|e| {
                Error::invalid("metrics_listen", format!("cannot listen on {addr}: {e}"))
            })?;
    }
    let (leave_tx, leave_rx) = watch::channel(false);
    let watcher = async move {
        shutdown.await;
        info!("shutdown requested: finishing running jobs, then draining");
        let _ = leave_tx.send(true);
        std::future::pending::<Infallible>().await
    };
    let mut worker = Worker {
        config: &config,
        client,
        pool: &pool,
        leave_rx,
        readiness,
    };
    let result = tokio::select! {
        r = worker.drive() => r,
        never = watcher => match never {},
    };
    drop(worker);
    let shared = pool.shared.clone();
    // The threads finish their current chunk (skipping what is not started) and exit.
    shared.stopping.store(true, Ordering::Relaxed);
    let _ = tokio::task::spawn_blocking(move || pool.join()).await;
    let stats = WorkerStats::collect(&shared, config.capacity, started.elapsed());
    info!(
        evaluated = stats.evaluated,
        failed = stats.failed,
        reported = stats.reported,
        rejected = stats.rejected,
        dropped = stats.dropped,
        skipped = stats.skipped,
        cancelled = stats.cancelled,
        registrations = stats.registrations,
        report_calls = stats.report_calls,
        lease_calls = stats.lease_calls,
        busy_s = stats.busy_s,
        wall_s = stats.wall_s,
        utilisation = stats.utilisation(),
        "worker exiting"
    );
    result.map(|()| stats)
}

/// How a session ended.
enum Ending {
    /// Leave the farm: shutdown requested, drain asked, or a fatal refusal.
    Leave(Result<()>),
    /// The coordinator does not know us: register again.
    Lost(String),
    /// Something unexpected: Drain (best effort), then register again.
    Reset(String),
}

struct Worker<'a> {
    config: &'a WorkerConfig,
    client: Client,
    pool: &'a Pool,
    leave_rx: watch::Receiver<bool>,
    readiness: Readiness,
}

/// One registration's state.
struct Session {
    worker_id: i64,
    epoch: u64,
    heartbeat: Duration,
    batch: Vec<v1::JobResult>,
    oldest: Option<Instant>,
}

impl Worker<'_> {
    fn leaving(&self) -> bool {
        *self.leave_rx.borrow()
    }

    fn wait_leave(&self) -> impl Future<Output = ()> + use<> {
        let mut rx = self.leave_rx.clone();
        async move {
            // An Err means the sender is gone, which only happens at the very end.
            let _ = rx.wait_for(|v| *v).await;
        }
    }

    /// Register (with backoff) and run sessions until the worker leaves.
    async fn drive(&mut self) -> Result<()> {
        let mut backoff = Backoff::new(self.config.backoff_initial_ms, self.config.backoff_max_ms);
        loop {
            if self.leaving() {
                return Ok(());
            }
            let req = v1::RegisterRequest {
                protocol_version: flapfarm_proto::PROTOCOL_VERSION,
                sim_version: wing::sim::SIM_VERSION.to_string(),
                capacity: u32::try_from(self.config.capacity).unwrap_or(u32::MAX),
                hostname: self.config.hostname.clone(),
                name: self.config.name.clone(),
                // None declared: this worker serves the built-in problems.
                problems: Vec::new(),
            };
            let mut request = Request::new(req);
            request.set_timeout(CALL_TIMEOUT);
            let mut client = self.client.clone();
            let answer = tokio::select! {
                r = client.register(request) => r,
                () = self.wait_leave() => return Ok(()),
            };
            match answer {
                Ok(resp) => {
                    backoff.reset();
                    let resp = resp.into_inner();
                    let shared = &self.pool.shared;
                    shared.registrations.fetch_add(1, Ordering::Relaxed);
                    let epoch = shared.epoch.fetch_add(1, Ordering::Relaxed) + 1;
                    info!(
                        worker_id = resp.worker_id,
                        heartbeat_ms = resp.heartbeat_interval_ms,
                        lease_timeout_ms = resp.lease_timeout_ms,
                        capacity = self.config.capacity,
                        "registered with {}",
                        self.config.coordinator_url
                    );
                    let session = Session {
                        worker_id: resp.worker_id,
                        epoch,
                        heartbeat: Duration::from_millis(u64::from(
                            resp.heartbeat_interval_ms.max(10),
                        )),
                        batch: Vec::new(),
                        oldest: None,
                    };
                    self.readiness.set(true);
                    let ending = self.session(session).await;
                    self.readiness.set(false);
                    match ending {
                        Ending::Leave(r) => return r,
                        Ending::Lost(why) | Ending::Reset(why) => {
                            // One short jittered pause, so a coordinator that forgets
                            // workers at once cannot make us re-register in a hot loop.
                            let delay = backoff.next_delay();
                            warn!("registration lost ({why}); registering again in {delay:?}");
                            tokio::select! {
                                () = tokio::time::sleep(delay) => {}
                                () = self.wait_leave() => return Ok(()),
                            }
                        }
                    }
                }
                Err(s) if is_fatal_at_register(s.code()) => {
                    error!(code = ?s.code(), "the coordinator refused registration: {}", s.message());
                    return Err(Error::Refused {
                        call: "Register",
                        message: s.message().to_string(),
                    });
                }
                Err(s) => {
                    let delay = backoff.next_delay();
                    if backoff.attempts() == 1 || backoff.attempts().is_multiple_of(10) {
                        warn!(code = ?s.code(), attempt = backoff.attempts(), "coordinator unreachable ({}); retrying in {delay:?}", s.message());
                    } else {
                        debug!(code = ?s.code(), "register failed: {}", s.message());
                    }
                    tokio::select! {
                        () = tokio::time::sleep(delay) => {}
                        () = self.wait_leave() => return Ok(()),
                    }
                }
            }
        }
    }

    /// Run one registration until it ends.
    async fn session(&mut self, mut s: Session) -> Ending {
        let shared = self.pool.shared.clone();
        let mut leaser: JoinHandle<Ending> = tokio::spawn(lease_loop(
            LeaseCtx {
                client: self.client.clone(),
                worker_id: s.worker_id,
                epoch: s.epoch,
                config: self.config.clone(),
                shared: shared.clone(),
            },
            self.pool.submitter(),
        ));
        let mut heart: JoinHandle<Ending> = tokio::spawn(heartbeat_loop(
            self.client.clone(),
            s.worker_id,
            s.heartbeat,
        ));
        let (mut leaser_done, mut heart_done) = (false, false);
        let ending = loop {
            let flush_at = s.oldest.map(|t| t + self.config.flush_interval());
            let leave = self.wait_leave();
            tokio::select! {
                biased;
                () = leave => break Ending::Leave(Ok(())),
                r = &mut leaser, if !leaser_done => {
                    leaser_done = true;
                    break joined(r, "lease task");
                }
                r = &mut heart, if !heart_done => {
                    heart_done = true;
                    break joined(r, "heartbeat task");
                }
                () = shared.results_ready.notified() => {
                    self.collect(&mut s, false);
                    if s.batch.is_empty() {
                        // Nothing of this registration's (stale chunks only): the next
                        // result must wake us again.
                        self.collect(&mut s, true);
                    }
                    let idle = shared.in_flight.load(Ordering::Acquire) == 0;
                    let due = s.batch.len() >= self.config.report_batch_max
                        || (idle && !s.batch.is_empty());
                    if due && let Err(e) = self.flush(&mut s, None).await {
                        break e;
                    }
                }
                () = sleep_until_opt(flush_at) => {
                    if let Err(e) = self.flush(&mut s, None).await {
                        break e;
                    }
                }
                // The generation's last jobs are out: what is held now is stored while
                // the last jobs run, not after them.
                () = shared.flush_now.notified() => {
                    if let Err(e) = self.flush(&mut s, None).await {
                        break e;
                    }
                }
            }
        };
        // Stop both and wait until they are gone (they hold a queue handle and a client).
        if !leaser_done {
            leaser.abort();
            let _ = leaser.await;
        }
        if !heart_done {
            heart.abort();
            let _ = heart.await;
        }
        match ending {
            Ending::Leave(result) => {
                self.leave(&mut s).await;
                Ending::Leave(result)
            }
            Ending::Lost(why) => {
                self.abandon(&mut s);
                Ending::Lost(why)
            }
            Ending::Reset(why) => {
                self.abandon(&mut s);
                let deadline = Instant::now() + Duration::from_secs(2);
                self.drain(&s, deadline).await;
                Ending::Reset(why)
            }
        }
    }

    /// Take the finished chunks from the pool's done list (`reporting`: all of them are
    /// about to be sent).
    fn collect(&self, s: &mut Session, reporting: bool) {
        for d in self.pool.shared.take_done(reporting) {
            self.accept(s, d);
        }
    }

    /// Keep a finished chunk's results if they belong to this registration.
    fn accept(&self, s: &mut Session, d: Done) {
        let shared = &self.pool.shared;
        if d.epoch == s.epoch {
            if s.oldest.is_none() && !d.results.is_empty() {
                s.oldest = Some(Instant::now());
            }
            s.batch.extend(d.results);
        } else {
            shared
                .dropped
                .fetch_add(d.results.len() as u64, Ordering::Relaxed);
        }
    }

    /// Drop this registration's queued jobs and unsent results.
    fn abandon(&self, s: &mut Session) {
        let shared = &self.pool.shared;
        // Chunks still queued under this epoch are discarded by the threads.
        shared.epoch.fetch_add(1, Ordering::Relaxed);
        shared
            .dropped
            .fetch_add(s.batch.len() as u64, Ordering::Relaxed);
        s.batch.clear();
        s.oldest = None;
    }

    /// Leaving: skip jobs not started, wait for the running ones, report them, Drain.
    async fn leave(&mut self, s: &mut Session) {
        let shared = self.pool.shared.clone();
        shared.stopping.store(true, Ordering::Relaxed);
        loop {
            self.collect(s, false);
            if shared.in_flight.load(Ordering::Acquire) == 0 {
                self.collect(s, false);
                break;
            }
            // The last chunk wakes us; the timeout only bounds a missed wake-up.
            let _ =
                tokio::time::timeout(Duration::from_millis(50), shared.results_ready.notified())
                    .await;
        }
        let deadline = Instant::now() + self.config.drain_timeout();
        match self.flush(s, Some(deadline)).await {
            Ok(()) => self.drain(s, deadline).await,
            Err(Ending::Lost(why)) => {
                info!("not draining: the coordinator no longer knows this worker ({why})");
            }
            Err(_) => self.drain(s, deadline).await,
        }
    }

    /// Send the waiting results. Transient failures are retried under the same worker
    /// id; with a `deadline` (leaving) the results are dropped once it passes.
    async fn flush(&mut self, s: &mut Session, deadline: Option<Instant>) -> Result<(), Ending> {
        self.collect(s, true);
        s.oldest = None;
        if s.batch.is_empty() {
            return Ok(());
        }
        let results = std::mem::take(&mut s.batch);
        let n = results.len() as u64;
        let shared = self.pool.shared.clone();
        let mut backoff = Backoff::new(self.config.backoff_initial_ms, self.config.backoff_max_ms);
        let mut request = v1::ReportRequest {
            worker_id: s.worker_id,
            results,
        };
        loop {
            let mut req = Request::new(request.clone());
            req.set_timeout(CALL_TIMEOUT);
            let mut client = self.client.clone();
            let status = match client.report(req).await {
                Ok(r) => {
                    let r = r.into_inner();
                    shared.cancel(&r.cancelled);
                    shared.report_calls.fetch_add(1, Ordering::Relaxed);
                    shared.reported.fetch_add(
                        u64::from(r.accepted) + u64::from(r.duplicates),
                        Ordering::Relaxed,
                    );
                    shared
                        .rejected
                        .fetch_add(r.rejected.len() as u64, Ordering::Relaxed);
                    for why in &r.rejected {
                        warn!(worker_id = s.worker_id, "result rejected: {why}");
                    }
                    debug!(
                        results = n,
                        accepted = r.accepted,
                        duplicates = r.duplicates,
                        "reported"
                    );
                    return Ok(());
                }
                Err(status) => status,
            };
            let lose = |shared: &Shared| {
                shared.dropped.fetch_add(n, Ordering::Relaxed);
            };
            match status.code() {
                Code::NotFound => {
                    lose(&shared);
                    return Err(Ending::Lost(format!("Report: {}", status.message())));
                }
                c if is_transient(c) => {
                    let delay = backoff.next_delay();
                    if let Some(d) = deadline {
                        if Instant::now() + delay > d {
                            lose(&shared);
                            warn!(
                                results = n,
                                "coordinator unreachable while leaving; results dropped (their leases expire)"
                            );
                            return Err(Ending::Reset("report deadline passed".into()));
                        }
                        tokio::time::sleep(delay).await;
                    } else {
                        debug!(code = ?c, "report failed, retrying in {delay:?}: {}", status.message());
                        tokio::select! {
                            () = tokio::time::sleep(delay) => {}
                            () = self.wait_leave() => {
                                // Keep the results for the leaving flush.
                                s.batch = std::mem::take(&mut request.results);
                                return Err(Ending::Leave(Ok(())));
                            }
                        }
                    }
                }
                c => {
                    lose(&shared);
                    error!(code = ?c, results = n, "report refused: {}", status.message());
                    return Err(Ending::Reset(format!("Report: {status}")));
                }
            }
        }
    }

    /// Call Drain, retrying transient failures until `deadline`.
    async fn drain(&self, s: &Session, deadline: Instant) {
        let mut backoff = Backoff::new(self.config.backoff_initial_ms, self.config.backoff_max_ms);
        loop {
            let mut req = Request::new(v1::DrainRequest {
                worker_id: s.worker_id,
            });
            req.set_timeout(
                CALL_TIMEOUT
                    .min(deadline.saturating_duration_since(Instant::now()))
                    .max(Duration::from_millis(10)),
            );
            let mut client = self.client.clone();
            match client.drain(req).await {
                Ok(r) => {
                    info!(
                        worker_id = s.worker_id,
                        returned_leases = r.into_inner().returned_leases,
                        "drained"
                    );
                    return;
                }
                Err(st) if is_transient(st.code()) => {
                    let delay = backoff.next_delay();
                    if Instant::now() + delay > deadline {
                        warn!(
                            "could not drain ({}); the coordinator will expire this worker's leases",
                            st.message()
                        );
                        return;
                    }
                    tokio::time::sleep(delay).await;
                }
                Err(st) => {
                    warn!(code = ?st.code(), "drain refused: {}", st.message());
                    return;
                }
            }
        }
    }
}

/// What the lease task needs.
struct LeaseCtx {
    client: Client,
    worker_id: i64,
    epoch: u64,
    config: WorkerConfig,
    shared: Arc<Shared>,
}

/// Jobs to ask for in the next lease: ~`lease_target_ms` of work per thread.
fn lease_size(config: &WorkerConfig, shared: &Shared) -> usize {
    let cap = config.capacity;
    let max = config.max_lease_jobs as usize;
    let n = match shared.mean_job_ms() {
        Some(ms) => (cap as f64 * config.lease_target_ms / ms).round() as usize,
        None => cap * 4,
    };
    n.clamp(cap.min(max), max)
}

/// Lease slots taken from [`Shared::lease_slots`] for one Lease call: the slots of the
/// jobs that arrive stay taken (the evaluation threads return them as the jobs finish),
/// the rest go back when this is dropped.
struct LeaseRoom<'a> {
    shared: &'a Shared,
    taken: usize,
    held: usize,
}

impl LeaseRoom<'_> {
    /// `jobs` of the taken slots now hold leased jobs.
    fn hold(mut self, jobs: usize) {
        self.held = jobs.min(self.taken);
        if jobs > self.taken {
            warn!(
                jobs,
                asked_at_most = self.taken,
                "the coordinator leased more jobs than asked for"
            );
        }
    }
}

impl Drop for LeaseRoom<'_> {
    fn drop(&mut self) {
        self.shared.lease_slots.add_permits(self.taken - self.held);
    }
}

/// Wait until at most `capacity + max_jobs − 1` jobs are leased and not done, then take
/// the slots for the next lease. `None` if the semaphore was closed.
async fn wait_for_lease_room<'a>(
    config: &WorkerConfig,
    shared: &'a Shared,
    max_jobs: usize,
) -> Option<LeaseRoom<'a>> {
    let window = pool::lease_window(config.capacity, config.max_lease_jobs as usize);
    // Free slots ≥ window − (capacity + max_jobs − 1) ⇔ held ≤ capacity + max_jobs − 1.
    let need = window
        .saturating_sub(config.capacity + max_jobs - 1)
        .max(max_jobs);
    let permits = shared
        .lease_slots
        .acquire_many(u32::try_from(need).unwrap_or(u32::MAX))
        .await
        .ok()?;
    permits.forget();
    Some(LeaseRoom {
        shared,
        taken: need,
        held: 0,
    })
}

/// Keep `capacity + lease_size` jobs leased and not yet done; queue what arrives.
async fn lease_loop(ctx: LeaseCtx, submitter: Submitter) -> Ending {
    let LeaseCtx {
        mut client,
        worker_id,
        epoch,
        config,
        shared,
    } = ctx;
    let mut backoff = Backoff::new(config.backoff_initial_ms, config.backoff_max_ms);
    let mut versions = SimVersionMemo::default();
    loop {
        let max_jobs = lease_size(&config, &shared);
        let Some(slots) = wait_for_lease_room(&config, &shared, max_jobs).await else {
            return Ending::Leave(Ok(()));
        };
        let mut req = Request::new(v1::LeaseRequest {
            worker_id,
            max_jobs: u32::try_from(max_jobs).unwrap_or(u32::MAX),
            wait_ms: config.lease_wait_ms,
        });
        req.set_timeout(CALL_TIMEOUT + Duration::from_millis(u64::from(config.lease_wait_ms)));
        let asked = Instant::now();
        match client.lease(req).await {
            Ok(resp) => {
                backoff.reset();
                let resp = resp.into_inner();
                shared.cancel(&resp.cancelled);
                if resp.queue_drained {
                    shared.flush_now.notify_one();
                }
                let jobs = resp.jobs;
                shared.lease_calls.fetch_add(1, Ordering::Relaxed);
                if jobs.is_empty() {
                    // A coordinator that answers "nothing" at once must not make us spin
                    // (an answer carrying only cancellations, or that the queue has just
                    // drained, is news, not nothing).
                    if resp.cancelled.is_empty()
                        && !resp.queue_drained
                        && asked.elapsed() < Duration::from_millis(10)
                    {
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                    continue;
                }
                for job in &jobs {
                    // A task that cannot be decoded fails as a result; a decodable one
                    // of another version is not run at all.
                    if let Ok(mine) = versions.expected(job)
                        && mine != job.sim_version
                    {
                        error!(key = ?job.key, "leased a job of sim_version {:?}, this worker runs {mine:?}: not running it; leaving", job.sim_version);
                        return Ending::Leave(Err(Error::SimVersionMismatch {
                            job: job.sim_version.clone(),
                            worker: mine,
                        }));
                    }
                }
                shared
                    .jobs_leased
                    .fetch_add(jobs.len() as u64, Ordering::Relaxed);
                shared.in_flight.fetch_add(jobs.len(), Ordering::AcqRel);
                slots.hold(jobs.len());
                submitter.submit(epoch, jobs);
            }
            Err(status) => match status.code() {
                Code::NotFound => return Ending::Lost(format!("Lease: {}", status.message())),
                Code::FailedPrecondition => {
                    error!(
                        "the coordinator refused this worker's leases: {}",
                        status.message()
                    );
                    return Ending::Leave(Err(Error::Refused {
                        call: "Lease",
                        message: status.message().to_string(),
                    }));
                }
                c if is_transient(c) => {
                    let delay = backoff.next_delay();
                    if backoff.attempts() == 1 || backoff.attempts().is_multiple_of(10) {
                        warn!(code = ?c, "lease failed ({}); retrying in {delay:?}", status.message());
                    }
                    tokio::time::sleep(delay).await;
                }
                c => {
                    error!(code = ?c, "lease refused: {}", status.message());
                    return Ending::Reset(format!("Lease: {status}"));
                }
            },
        }
    }
}

/// Heartbeat every `period` until the coordinator asks us to drain or forgets us.
async fn heartbeat_loop(mut client: Client, worker_id: i64, period: Duration) -> Ending {
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tick.tick().await;
    loop {
        tick.tick().await;
        let mut req = Request::new(v1::HeartbeatRequest { worker_id });
        req.set_timeout(CALL_TIMEOUT.min(period * 4).max(Duration::from_secs(1)));
        match client.heartbeat(req).await {
            Ok(r) if r.get_ref().drain => {
                info!("the coordinator asked this worker to drain");
                return Ending::Leave(Ok(()));
            }
            Ok(_) => {}
            Err(s) if s.code() == Code::NotFound => {
                return Ending::Lost(format!("Heartbeat: {}", s.message()));
            }
            Err(s) => debug!(code = ?s.code(), "heartbeat failed: {}", s.message()),
        }
    }
}

fn joined(r: std::result::Result<Ending, tokio::task::JoinError>, what: &str) -> Ending {
    r.unwrap_or_else(|e| Ending::Reset(format!("{what} ended: {e}")))
}

async fn sleep_until_opt(t: Option<Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t.into()).await,
        None => std::future::pending().await,
    }
}

/// Statuses worth retrying under the same worker id.
fn is_transient(c: Code) -> bool {
    matches!(
        c,
        Code::Unavailable
            | Code::DeadlineExceeded
            | Code::Cancelled
            | Code::ResourceExhausted
            | Code::Aborted
            | Code::Unknown
    )
}

/// Statuses at registration that retrying cannot cure.
fn is_fatal_at_register(c: Code) -> bool {
    matches!(
        c,
        Code::FailedPrecondition
            | Code::InvalidArgument
            | Code::Unauthenticated
            | Code::PermissionDenied
            | Code::Unimplemented
    )
}
