//! # The farm: campaigns fanned out to simulation workers over gRPC
//!
//! The coordinator side of `proto/flapfarm/v1/worker.proto`. Many campaigns run at
//! once, each as a task driving its [`CampaignDriver`] (the same generation loop as the
//! in-process runner, so the two give the same fronts bit for bit). A generation's
//! designs become jobs keyed by (campaign, generation, index) in one shared [`LeaseTable`];
//! each worker's `Work` stream is pushed jobs up to the credit it grants and carries its
//! results and heartbeats back ([`stream`]); the unary Lease, Report, Heartbeat and
//! Drain calls do the same one call at a time.
//!
//! # Layout
//! | module | what it is for |
//! | --- | --- |
//! | [`leases`] | the lease table: jobs, leases, attempts, worker sessions; pure state with time passed in |
//! | [`service`] | the tonic handlers of the worker, campaign and query services |
//! | [`stream`] | a worker's `Work` stream: jobs pushed up to its credit, results and heartbeats back |
//! | [`server`] | one gRPC server with the services, health and reflection, graceful shutdown |
//! | [`transfers`] | the transfer service: bench results from bench-agents, stored exactly once |
//! | [`rounds`] | a guided campaign's rig rounds: pick, submit, follow, refit, between generations |
//! | [`verify`] | verification by recomputation: checked jobs settled, liars quarantined, their results recomputed |
//!
//! Every row a running campaign writes goes through the store's one [`Writer`] task
//! (group commit of reported results, the generation bookkeeping in order behind them).
//!
//! # Nothing lost, nothing doubled
//! - A result is acknowledged to its worker only after it is committed to the store; the
//!   engine is told only committed results. A coordinator killed at any point loses no
//!   acknowledged result, and on restart ([`FarmConfig::resume`]) every unfinished
//!   campaign resumes from the store: finished generations are not redone and the
//!   generation in progress is completed from the evaluations already stored.
//! - The store's primary key on the job key makes a repeated report a no-op; the queue
//!   accepts a result only from the worker holding the job's lease with its attempt.
//! - A worker that stops heartbeating loses its leases, which return to the queue. A
//!   job whose worker is lost [`LeaseConfig::max_attempts`] times is stored as a failed
//!   evaluation (the engine treats it as infeasible) instead of stalling the campaign.
//! - A database fault is weather: the store retries transient errors (a dropped
//!   connection, a restarting PostgreSQL, a busy SQLite file) with backoff for its retry
//!   budget ([`store::retry`]), and the campaign waits. A campaign failed by the store
//!   all the same is recorded as such ([`FailureKind::Store`]) and resumed at the next
//!   start or by `ResumeCampaign` ([`Farm::resume`]), ending with the same front.
//! - A design whose wing cannot even be built is a failed evaluation at once, without a
//!   worker; identical designs under the same simulator version come from the
//!   evaluation cache ([`crate::campaign::driver`]).

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use tokio::sync::{Notify, broadcast, mpsc, watch};

use crate::campaign::{CampaignDriver, Pending, Progress, RunSummary};
use crate::{Error, Result};
use eval::{Evaluation, Evaluator};
use leases::serves::{MAX_WORKER_CAPACITY, MAX_WORKER_TEXT_BYTES, Serves, declared_problems};
use nsga::{Key, Outcome};
use store::{
    CampaignId, CampaignStatus, EvaluationRow, FailureKind, JobKey, Store, WorkerId,
    WorkerRegistration,
};

pub mod leases;
pub mod metrics;
pub mod rounds;
pub mod server;
pub mod service;
pub mod stream;
pub mod transfers;
pub mod verify;

use leases::{Check, Opinion, Source};
pub use leases::{DrainNotice, LeaseConfig, LeaseTable, Verdict};
pub use rounds::BenchLink;
use store::writer::{Ack, Writer};
pub use verify::VerifyConfig;

/// How the farm runs.
#[derive(Debug, Clone)]
pub struct FarmConfig {
    /// Leasing rules.
    pub queue: LeaseConfig,
    /// Resume every unfinished campaign of the store at start (a lone coordinator);
    /// `flapfarm run` resumes only its own.
    pub resume: bool,
    /// How guided campaigns reach their bench-agent (`[transferability]`).
    pub bench: BenchLink,
    /// Which results are checked by recomputation ([`verify`]).
    pub verify: VerifyConfig,
}

impl Default for FarmConfig {
    fn default() -> Self {
        FarmConfig {
            queue: LeaseConfig::default(),
            resume: true,
            verify: VerifyConfig::default(),
            bench: BenchLink::default(),
        }
    }
}

impl FarmConfig {
    /// How often workers are told to heartbeat: a third of the lease timeout.
    pub fn heartbeat_interval(&self) -> Duration {
        (self.queue.lease_timeout / 3).max(Duration::from_millis(10))
    }
}

/// Something that happened to a running campaign, for watchers.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A generation completed.
    Progress(Progress),
    /// The campaign stopped: completed, failed (with the reason) or cancelled.
    Finished(CampaignStatus, Option<String>),
}

/// A reported result outside its bounds is stored as a failed evaluation; say so in
/// the log (with the worker, whose honesty is in question) and count it.
fn note_out_of_bounds(inner: &Inner, worker: WorkerId, key: JobKey, ev: &Evaluation) {
    if let Outcome::Failed { reason } = &ev.outcome
        && reason.starts_with(eval::evaluator::OUT_OF_BOUNDS)
    {
        inner.out_of_bounds.fetch_add(1, Ordering::Relaxed);
        tracing::warn!(%worker, job = %key, %reason, "a worker reported a result out of bounds");
    }
}

/// Why a campaign task's error failed it: the database's fault ([`FailureKind::Store`],
/// to be resumed once it is well) or the campaign's own.
fn failure_kind(e: &Error) -> FailureKind {
    match e {
        Error::Store(s) if s.is_store_fault() => FailureKind::Store,
        _ => FailureKind::Campaign,
    }
}

/// The wait between attempts to record a campaign's failure while the store is away.
const FAILURE_RECORD_RETRY: Duration = Duration::from_secs(1);

/// How a campaign task ended, for [`Farm::wait`].
type Done = Option<std::result::Result<RunSummary, String>>;

/// A campaign started by [`Farm::submit_or_resume`].
pub struct CampaignHandle {
    /// Its id.
    pub id: CampaignId,
    /// Whether it had completed generations in the store already.
    pub resumed: bool,
    done: watch::Receiver<Done>,
}

impl CampaignHandle {
    /// Wait for the campaign's end: its summary, or why it stopped.
    pub async fn wait(mut self) -> Result<RunSummary> {
        loop {
            if let Some(r) = self.done.borrow().clone() {
                return r.map_err(|reason| Error::Precondition { reason });
            }
            if self.done.changed().await.is_err() {
                return match self.done.borrow().clone() {
                    Some(r) => r.map_err(|reason| Error::Precondition { reason }),
                    // The task ended without saying how: it panicked, or the runtime shut down.
                    None => Err(Error::Internal {
                        reason: format!("campaign {} stopped before it finished", self.id),
                    }),
                };
            }
        }
    }
}

struct Active {
    evaluator: Arc<Evaluator>,
    sim_version: String,
    sink: mpsc::UnboundedSender<(Key, Outcome)>,
    events: broadcast::Sender<Event>,
    latest: Option<Progress>,
    generations_total: u64,
    cancel: watch::Sender<bool>,
    /// A store fault met on the campaign's behalf (its results could not be stored for
    /// the whole retry budget): the campaign task fails with it.
    fault: watch::Sender<Option<Arc<store::Error>>>,
    /// Its task has stopped and is recording how (see [`Farm::finish`]).
    ending: bool,
    done: watch::Receiver<Done>,
}

struct Inner {
    store: Store,
    config: FarmConfig,
    leases: Mutex<LeaseTable>,
    work: Notify,
    writer: Writer,
    campaigns: Mutex<HashMap<CampaignId, Active>>,
    names: AtomicU64,
    stopping: watch::Sender<bool>,
    /// Results stored from Reports since the start (a metric).
    evaluations_stored: AtomicU64,
    /// Reported results outside their bounds since the start (a metric).
    out_of_bounds: AtomicU64,
    /// The bench-agent `agent = "spawn"` means, once `flapfarm run` has spawned it.
    spawned_agent: Mutex<Option<String>>,
    /// Counts quarantines: a campaign that sees it change recomputes the invalidated
    /// results it holds at its next generation boundary.
    quarantines: watch::Sender<u64>,
}

/// The farm: shared by the gRPC handlers, cheap to clone.
#[derive(Clone)]
pub struct Farm {
    inner: Arc<Inner>,
}

/// Counters for logs and metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FarmStats {
    /// Jobs waiting for a lease.
    pub pending: usize,
    /// Jobs leased out (or being reported).
    pub leased: usize,
    /// Workers connected.
    pub workers: usize,
    /// Campaigns running here.
    pub campaigns: usize,
    /// Results stored from workers' Reports since the start.
    pub evaluations_stored: u64,
    /// Leases lost to a deadline or a silent worker since the start.
    pub lease_expiries: u64,
    /// Backup leases handed to idle workers since the start.
    pub backup_leases: u64,
    /// Reported results outside their design's bounds (stored as failed) since the start.
    pub out_of_bounds: u64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding the lock leaves plain data behind; keep serving.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Farm {
    /// Start the farm over `store`: the writer, the lease sweeper and (with
    /// [`FarmConfig::resume`]) every unfinished campaign.
    pub async fn start(store: Store, config: FarmConfig) -> Result<Farm> {
        let (stopping, _) = watch::channel(false);
        let farm = Farm {
            inner: Arc::new(Inner {
                writer: Writer::spawn(store.clone()),
                leases: Mutex::new(LeaseTable::new(config.queue).with_sample(config.verify.sample)),
                store,
                config,
                work: Notify::new(),
                campaigns: Mutex::new(HashMap::new()),
                names: AtomicU64::new(0),
                stopping,
                evaluations_stored: AtomicU64::new(0),
                out_of_bounds: AtomicU64::new(0),
                spawned_agent: Mutex::new(None),
                quarantines: watch::channel(0).0,
            }),
        };
        for id in farm.inner.store.quarantined_workers().await? {
            lock(&farm.inner.leases).quarantine(id);
        }
        tokio::spawn(sweeper(Arc::downgrade(&farm.inner)));
        if farm.inner.config.resume {
            farm.resume_unfinished().await?;
        }
        Ok(farm)
    }

    /// The bench-agent that guided campaigns with `agent = "spawn"` use (`flapfarm run`
    /// spawns it once the coordinator serves, so it is known only then).
    pub fn set_spawned_agent(&self, url: impl Into<String>) {
        *lock(&self.inner.spawned_agent) = Some(url.into());
    }

    /// The bench link of the guided campaigns: the config's, with the spawned agent.
    fn bench_link(&self) -> BenchLink {
        BenchLink {
            spawned_url: lock(&self.inner.spawned_agent)
                .clone()
                .or_else(|| self.inner.config.bench.spawned_url.clone()),
            security: self.inner.config.bench.security.clone(),
        }
    }

    /// Start every pending or running campaign of the store that is not running here
    /// (what [`Farm::start`] does with [`FarmConfig::resume`]; a server that must
    /// answer health checks while it resumes starts with `resume = false` and calls
    /// this, then reports itself ready).
    /// A campaign the database failed ([`FailureKind::Store`]) is resumed too.
    pub async fn resume_unfinished(&self) -> Result<()> {
        for c in self.inner.store.list_campaigns().await? {
            if is_resumable(&c) && !lock(&self.inner.campaigns).contains_key(&c.id) {
                match CampaignDriver::resume(&self.inner.store, &c).await {
                    Ok(d) => {
                        self.launch(d);
                    }
                    Err(e) => {
                        tracing::error!(campaign = %c.id, error = %e, "cannot resume campaign")
                    }
                }
            }
        }
        Ok(())
    }

    /// Start a stored campaign again ([`is_resumable`]: one the database failed, or one
    /// left pending or running that is not running here); whether it was started (a
    /// campaign running here is left alone). FAILED_PRECONDITION for one that
    /// completed, was cancelled, or failed for a reason of its own.
    pub async fn resume(&self, id: CampaignId) -> Result<bool> {
        let ending = match lock(&self.inner.campaigns).get(&id) {
            Some(a) if !a.ending => return Ok(false),
            Some(a) => Some(a.done.clone()),
            None => None,
        };
        // A task that just failed is still recording it: resume after it is done.
        if let Some(mut done) = ending {
            let _ = done.wait_for(Option::is_some).await;
        }
        let row = self.inner.store.get_campaign(id).await?;
        if !is_resumable(&row) {
            return Err(Error::Precondition {
                reason: match row.status {
                    CampaignStatus::Failed => format!(
                        "campaign {id} failed for a reason of its own (its error says which), \
                         not the database's, and would fail again; submit a corrected config"
                    ),
                    other => format!("campaign {id} is {other}; there is nothing to resume"),
                },
            });
        }
        let driver = CampaignDriver::resume(&self.inner.store, &row).await?;
        // Running before it is launched: the answer shows it so.
        self.inner
            .store
            .set_campaign_status(id, CampaignStatus::Running)
            .await?;
        if self.launch_unless_running(driver).is_err() {
            return Ok(false);
        }
        tracing::info!(campaign = %id, "campaign resumed");
        Ok(true)
    }

    /// The store.
    pub fn store(&self) -> &Store {
        &self.inner.store
    }

    /// The farm's settings.
    pub fn config(&self) -> &FarmConfig {
        &self.inner.config
    }

    /// Stop every campaign task (they stay `running` in the store, to be resumed) and
    /// ask workers to drain.
    pub fn shutdown(&self) {
        let _ = self.inner.stopping.send(true);
        lock(&self.inner.leases).drain_all();
        self.inner.work.notify_waiters();
    }

    /// Counters.
    pub fn stats(&self) -> FarmStats {
        let q = lock(&self.inner.leases);
        FarmStats {
            pending: q.pending_len(),
            leased: q.leased_len(),
            workers: q.workers().len(),
            campaigns: lock(&self.inner.campaigns).len(),
            evaluations_stored: self.inner.evaluations_stored.load(Ordering::Relaxed),
            lease_expiries: q.lease_expiries(),
            backup_leases: q.backups(),
            out_of_bounds: self.inner.out_of_bounds.load(Ordering::Relaxed),
        }
    }

    /// Validate and store a new campaign, and start it.
    pub async fn submit(&self, config_toml: &str) -> Result<CampaignId> {
        self.check_bench_agent(config_toml)?;
        let id = CampaignDriver::create(&self.inner.store, config_toml).await?;
        let row = self.inner.store.get_campaign(id).await?;
        let driver = CampaignDriver::resume(&self.inner.store, &row).await?;
        self.launch(driver);
        Ok(id)
    }

    /// A guided campaign whose agent is `"spawn"` needs the agent `flapfarm run` spawns:
    /// refused up front where there is none, instead of failing at its first round.
    fn check_bench_agent(&self, config_toml: &str) -> Result<()> {
        let Ok(config) = eval::CampaignConfig::from_toml(config_toml) else {
            // The campaign's own validation names what is wrong.
            return Ok(());
        };
        match config.transferability {
            Some(t) if t.spawns_agent() && self.bench_link().spawned_url.is_none() => {
                Err(Error::invalid(
                    "transferability.agent",
                    "\"spawn\" means the emulated bench-agent that `flapfarm run` starts; \
                     on a coordinator, give the URL of a bench-agent that delivers to it \
                     (agent = \"http://HOST:PORT\")",
                ))
            }
            _ => Ok(()),
        }
    }

    /// Start a campaign already in the store (an extension or a fork stored by
    /// [`crate::campaign::lineage`]) unless it is running here.
    pub async fn start_stored(&self, id: CampaignId) -> Result<()> {
        if lock(&self.inner.campaigns).contains_key(&id) {
            return Ok(());
        }
        let row = self.inner.store.get_campaign(id).await?;
        let driver = CampaignDriver::resume(&self.inner.store, &row).await?;
        self.launch(driver);
        Ok(())
    }

    /// The campaign with this name, config and simulator version if the store has one
    /// (resumed, or already complete), else a new one; started unless it is running
    /// here already. The handle waits for its end.
    pub async fn submit_or_resume(&self, config_toml: &str) -> Result<CampaignHandle> {
        let driver = CampaignDriver::open(&self.inner.store, config_toml).await?;
        let id = driver.campaign();
        let resumed = driver.generations_done() > 0;
        let running = lock(&self.inner.campaigns).get(&id).map(|a| a.done.clone());
        let done = match running {
            Some(done) => done,
            None => self.launch(driver),
        };
        Ok(CampaignHandle { id, resumed, done })
    }

    /// Wait for a campaign running here to end; its summary, or why it stopped.
    pub async fn wait(&self, id: CampaignId) -> Result<RunSummary> {
        let done = lock(&self.inner.campaigns).get(&id).map(|a| a.done.clone());
        let Some(done) = done else {
            return Err(Error::NotFound {
                what: format!("running campaign {id}"),
            });
        };
        CampaignHandle {
            id,
            resumed: false,
            done,
        }
        .wait()
        .await
    }

    /// Follow a running campaign: its latest progress and a receiver of what happens
    /// next; `None` if it is not running here.
    pub fn subscribe(
        &self,
        id: CampaignId,
    ) -> Option<(Option<Progress>, broadcast::Receiver<Event>)> {
        lock(&self.inner.campaigns)
            .get(&id)
            .map(|a| (a.latest.clone(), a.events.subscribe()))
    }

    /// Generations done, total, evaluations and hypervolume of a running campaign.
    pub fn live_progress(&self, id: CampaignId) -> Option<(Option<Progress>, u64)> {
        lock(&self.inner.campaigns)
            .get(&id)
            .map(|a| (a.latest.clone(), a.generations_total))
    }

    /// Cancel a campaign: it stops at once, its stored results stay.
    pub async fn cancel(&self, id: CampaignId) -> Result<()> {
        let row = self.inner.store.get_campaign(id).await?;
        if matches!(
            row.status,
            CampaignStatus::Completed | CampaignStatus::Failed | CampaignStatus::Cancelled
        ) {
            return Err(Error::Precondition {
                reason: format!("campaign {id} is already {}", row.status.as_str()),
            });
        }
        self.inner
            .store
            .set_campaign_status(id, CampaignStatus::Cancelled)
            .await?;
        if let Some(a) = lock(&self.inner.campaigns).get(&id) {
            let _ = a.cancel.send(true);
        }
        Ok(())
    }

    /// Start a campaign task for `driver`; the receiver of its end. A campaign already
    /// running here is left alone (the receiver is the running task's).
    fn launch(&self, driver: CampaignDriver) -> watch::Receiver<Done> {
        match self.launch_unless_running(driver) {
            Ok(done) | Err(done) => done,
        }
    }

    /// [`Farm::launch`], saying whether it started the task (`Ok`) or found one running
    /// (`Err`): the check and the start are one step, so two callers never start two.
    fn launch_unless_running(
        &self,
        driver: CampaignDriver,
    ) -> std::result::Result<watch::Receiver<Done>, watch::Receiver<Done>> {
        let id = driver.campaign();
        let (sink, rx) = mpsc::unbounded_channel();
        let (events, _) = broadcast::channel(4096);
        let (cancel, cancel_rx) = watch::channel(false);
        let (fault, fault_rx) = watch::channel(None);
        let (done_tx, done) = watch::channel(None);
        let active = Active {
            evaluator: driver.evaluator().clone(),
            sim_version: driver.sim_version().to_string(),
            sink,
            events,
            latest: (driver.generations_done() > 0).then(|| driver.progress()),
            generations_total: driver.config().nsga.generations,
            cancel,
            fault,
            ending: false,
            done,
        };
        let handle = active.done.clone();
        {
            let mut campaigns = lock(&self.inner.campaigns);
            if let Some(running) = campaigns.get(&id) {
                return Err(running.done.clone());
            }
            campaigns.insert(id, active);
        }
        let farm = self.clone();
        tokio::spawn(async move {
            let inbox = CampaignInbox {
                results: rx,
                cancel: cancel_rx,
                fault: fault_rx,
                stopping: farm.inner.stopping.subscribe(),
            };
            let result = farm.drive(driver, inbox).await;
            let done = farm.finish(id, result).await;
            let _ = done_tx.send(done);
        });
        Ok(handle)
    }

    /// Record how a campaign task ended and forget it; what [`Farm::wait`] returns.
    async fn finish(&self, id: CampaignId, result: Result<Option<RunSummary>>) -> Done {
        if let Some(a) = lock(&self.inner.campaigns).get_mut(&id) {
            a.ending = true;
        }
        let stopping = *self.inner.stopping.borrow();
        let (status, reason, done): (Option<CampaignStatus>, Option<String>, Done) = match result {
            Ok(Some(summary)) => (Some(CampaignStatus::Completed), None, Some(Ok(summary))),
            // Stopping: the campaign stays `running` in the store and resumes on restart.
            Ok(None) | Err(_) if stopping => {
                (None, None, Some(Err("the coordinator is stopping".into())))
            }
            Ok(None) => (
                Some(CampaignStatus::Cancelled),
                None,
                Some(Err(format!("campaign {id} was cancelled"))),
            ),
            Err(e) => {
                let reason = e.to_string();
                let kind = failure_kind(&e);
                tracing::error!(campaign = %id, error = %reason, kind = %kind, "campaign failed");
                self.record_failure(id, kind, &reason).await;
                (
                    Some(CampaignStatus::Failed),
                    Some(reason.clone()),
                    Some(Err(reason)),
                )
            }
        };
        lock(&self.inner.leases).remove_campaign(id, status == Some(CampaignStatus::Completed));
        if let Some(active) = lock(&self.inner.campaigns).remove(&id)
            && let Some(status) = status
        {
            let _ = active.events.send(Event::Finished(status, reason));
        }
        done
    }

    /// Store that a campaign failed, and why. A store error may be why it failed, and the
    /// database may still be away: the record is tried again until it is written or the
    /// coordinator stops (then the campaign stays `running` and is resumed at the next
    /// start), so a failed campaign never looks like a running one.
    async fn record_failure(&self, id: CampaignId, kind: FailureKind, reason: &str) {
        let mut stopping = self.inner.stopping.subscribe();
        loop {
            match self.inner.store.fail_campaign(id, kind, reason).await {
                Ok(()) => return,
                Err(e) if e.is_store_fault() && !*stopping.borrow() => {
                    tracing::warn!(campaign = %id, error = %e, "cannot mark the campaign failed yet; trying again");
                }
                Err(e) => {
                    tracing::error!(campaign = %id, error = %e, "cannot mark the campaign failed");
                    return;
                }
            }
            tokio::select! {
                _ = tokio::time::sleep(FAILURE_RECORD_RETRY) => {}
                _ = stopping.changed() => {}
            }
        }
    }

    /// Run a campaign's generations through the lease table to the end: its summary, or
    /// `None` if it was cancelled or the coordinator is stopping.
    async fn drive(
        &self,
        mut driver: CampaignDriver,
        mut inbox: CampaignInbox,
    ) -> Result<Option<RunSummary>> {
        let id = driver.campaign();
        self.inner
            .store
            .set_campaign_status(id, CampaignStatus::Running)
            .await?;
        // The generation bookkeeping is written behind the jobs, in order; a failed
        // write fails the campaign (awaited while the generation runs).
        driver.defer_writes(self.inner.writer.clone());
        driver.verify_cache(self.inner.config.verify.cache);
        let mut quarantines = self.inner.quarantines.subscribe();
        quarantines.mark_changed();
        let mut acks: VecDeque<Ack> = VecDeque::new();
        loop {
            if inbox.interrupted() {
                return Ok(None);
            }
            if quarantines.has_changed().unwrap_or(false) {
                quarantines.mark_unchanged();
                // Recomputed results replace rows the queued writes may still hold.
                for ack in acks.drain(..) {
                    ack.await?;
                }
                for ack in driver.take_acks() {
                    ack.await?;
                }
                driver.revise_invalidated().await?;
            }
            if let Some(due) = driver.due_round() {
                // The picks reference this campaign's stored individuals, and the agent
                // reads them from the store: every queued write must be in first.
                for ack in acks.drain(..) {
                    ack.await?;
                }
                for ack in driver.take_acks() {
                    ack.await?;
                }
                let link = self.bench_link();
                if !rounds::run_round(&self.inner.store, &mut driver, due, &link, &mut inbox)
                    .await?
                {
                    return Ok(None);
                }
                continue;
            }
            let t0 = Instant::now();
            // The generation about to begin (a replayed or fully cached one is complete
            // when begin_generation returns, so it must be read before).
            let generation = u32::try_from(driver.generations_done())
                .map_err(|_| Error::invalid("generation", "exceeds u32"))?;
            let Some(todo) = driver.begin_generation().await? else {
                break;
            };
            acks.extend(driver.take_acks());
            let t_begin = t0.elapsed();
            let unbuildable = self.enqueue_jobs(&driver, generation, todo);
            self.fail_unbuildable(&mut driver, unbuildable).await?;
            let t_enqueued = t0.elapsed();
            if let Waited::Interrupted = await_results(&mut driver, &mut inbox, &mut acks).await? {
                return Ok(None);
            }
            let t_told = t0.elapsed();
            let progress = driver.end_generation().await?;
            tracing::debug!(
                campaign = %id,
                generation,
                begin_ms = t_begin.as_secs_f64() * 1e3,
                enqueue_ms = (t_enqueued - t_begin).as_secs_f64() * 1e3,
                evaluate_ms = (t_told - t_enqueued).as_secs_f64() * 1e3,
                end_ms = (t0.elapsed() - t_told).as_secs_f64() * 1e3,
                backups_total = lock(&self.inner.leases).backups(),
                "generation done"
            );
            self.publish_progress(id, progress);
        }
        for ack in acks {
            ack.await?;
        }
        Ok(Some(driver.finish().await?))
    }

    /// Open the generation in the lease table and queue its jobs, longest first (LPT): the
    /// generation's tail is then made of its cheapest jobs, so the workers finish
    /// together. Results are told by key, so the order changes nothing but the wall
    /// time. The jobs go to the queue in chunks as they are built, so the waiting
    /// workers start on the first ones while the rest are encoded. Returns the designs
    /// whose task cannot be built, as failed evaluations.
    fn enqueue_jobs(
        &self,
        driver: &CampaignDriver,
        generation: u32,
        mut todo: Vec<Pending>,
    ) -> Vec<(Key, Evaluation)> {
        let id = driver.campaign();
        let sim_version = driver.sim_version();
        let evaluator = driver.evaluator();
        lock(&self.inner.leases).open_generation(id, sim_version, generation);
        todo.sort_by_key(|p| {
            (
                std::cmp::Reverse(expected_cost(p.wing.as_ref())),
                p.key.index,
            )
        });
        let mut unbuildable: Vec<(Key, Evaluation)> = Vec::new();
        let mut chunk = Vec::with_capacity(ENQUEUE_CHUNK);
        let mut checks = Vec::new();
        let n_todo = todo.len();
        for (i, p) in todo.iter_mut().enumerate() {
            match evaluator.task_for(&p.genes, p.wing.as_ref()) {
                Ok(task) => {
                    let (key, job) = job(id, generation, p.key.index, sim_version, task);
                    if let Some(c) = p.verifies.take() {
                        checks.push((key, Check::of_cached(c.from, c.worker, c.evaluation)));
                    }
                    chunk.push((key, job));
                }
                Err(reason) => unbuildable.push((p.key, Evaluation::failed(reason))),
            }
            if !chunk.is_empty() && (chunk.len() == ENQUEUE_CHUNK || i + 1 == n_todo) {
                let mut q = lock(&self.inner.leases);
                let keys: Vec<JobKey> = chunk.iter().map(|(k, _)| *k).collect();
                q.enqueue(std::mem::take(&mut chunk));
                for (key, check) in checks.drain(..) {
                    q.require_check(key, check);
                }
                for key in keys {
                    if !q.is_checked(key) && q.sampled(key) {
                        q.require_check(key, Check::sampled());
                    }
                }
                drop(q);
                self.inner.work.notify_waiters();
            }
        }
        unbuildable
    }

    /// Store the designs whose task cannot be built as failed evaluations, then tell
    /// them.
    async fn fail_unbuildable(
        &self,
        driver: &mut CampaignDriver,
        unbuildable: Vec<(Key, Evaluation)>,
    ) -> Result<()> {
        if unbuildable.is_empty() {
            return Ok(());
        }
        let rows: Vec<EvaluationRow> = unbuildable
            .iter()
            .map(|(k, ev)| driver.evaluation_row(*k, ev, None, 1))
            .collect::<Result<_>>()?;
        self.inner.writer.write(rows).await?;
        for (k, ev) in unbuildable {
            driver.tell(k, ev.outcome)?;
        }
        Ok(())
    }

    /// A completed generation's progress, for watchers.
    fn publish_progress(&self, id: CampaignId, progress: Progress) {
        if let Some(a) = lock(&self.inner.campaigns).get_mut(&id) {
            a.latest = Some(progress.clone());
            let _ = a.events.send(Event::Progress(progress));
        }
    }

    // ---- the worker protocol -------------------------------------------------------

    /// Register (or re-register) a worker: its id, heartbeat interval and lease
    /// timeout. Its name, host name and simulator version
    /// are at most [`MAX_WORKER_TEXT_BYTES`], its capacity at most
    /// [`MAX_WORKER_CAPACITY`] (else INVALID_ARGUMENT naming the field).
    pub async fn register(&self, r: &v1::RegisterRequest) -> Result<v1::RegisterResponse> {
        if r.protocol_version != flapfarm_proto::PROTOCOL_VERSION {
            return Err(Error::Precondition {
                reason: format!(
                    "worker protocol version {} differs from the coordinator's {}; \
                     run a worker built from the same flapfarm version",
                    r.protocol_version,
                    flapfarm_proto::PROTOCOL_VERSION
                ),
            });
        }
        if !(1..=MAX_WORKER_CAPACITY).contains(&r.capacity) {
            return Err(Error::invalid(
                "capacity",
                format!(
                    "{} is outside [1, {MAX_WORKER_CAPACITY}]: evaluations the worker runs at once",
                    r.capacity
                ),
            ));
        }
        if r.sim_version.trim().is_empty() {
            return Err(Error::invalid(
                "sim_version",
                "must name the worker's simulator version",
            ));
        }
        for (field, text) in [
            ("name", &r.name),
            ("hostname", &r.hostname),
            ("sim_version", &r.sim_version),
        ] {
            if text.len() > MAX_WORKER_TEXT_BYTES {
                return Err(Error::invalid(
                    field,
                    format!("{} bytes, at most {MAX_WORKER_TEXT_BYTES}", text.len()),
                ));
            }
        }
        let problems = declared_problems(&r.problems)?;
        lock(&self.inner.leases).can_serve(&Serves {
            sim_version: r.sim_version.clone(),
            problems: problems.clone(),
        })?;
        let name = if r.name.trim().is_empty() {
            format!(
                "{}/{}-{}",
                if r.hostname.is_empty() {
                    "worker"
                } else {
                    &r.hostname
                },
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_millis()),
                self.inner.names.fetch_add(1, Ordering::Relaxed)
            )
        } else {
            r.name.clone()
        };
        let id = self
            .inner
            .store
            .upsert_worker(&WorkerRegistration {
                name: name.clone(),
                host: r.hostname.clone(),
                sim_version: r.sim_version.clone(),
                protocol_version: r.protocol_version,
                threads: r.capacity,
            })
            .await?;
        lock(&self.inner.leases).refuse_quarantined(id)?;
        lock(&self.inner.leases).register(
            id,
            LeaseTable::session(&r.sim_version, r.capacity, &name).serving(problems),
            Instant::now(),
        );
        self.inner.work.notify_waiters();
        tracing::info!(worker = %id, %name, capacity = r.capacity, "worker registered");
        let cfg = &self.inner.config;
        Ok(v1::RegisterResponse {
            worker_id: id.0,
            heartbeat_interval_ms: u32::try_from(cfg.heartbeat_interval().as_millis())
                .unwrap_or(u32::MAX),
            lease_timeout_ms: u32::try_from(cfg.queue.lease_timeout.as_millis())
                .unwrap_or(u32::MAX),
        })
    }

    /// Lease deadline of jobs leased now, milliseconds since the Unix epoch.
    fn lease_deadline_unix_ms(&self) -> i64 {
        let deadline = std::time::SystemTime::now() + self.inner.config.queue.lease_timeout;
        deadline
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
    }

    fn unknown_worker(id: WorkerId) -> Error {
        Error::NotFound {
            what: format!("worker {id} (not registered with this coordinator; register again)"),
        }
    }

    /// Lease jobs, waiting up to `wait_ms` for some to appear.
    pub async fn lease(&self, r: &v1::LeaseRequest) -> Result<v1::LeaseResponse> {
        if r.max_jobs == 0 {
            return Err(Error::invalid("max_jobs", "must be at least 1"));
        }
        if r.wait_ms > 30_000 {
            return Err(Error::invalid(
                "wait_ms",
                format!("{} exceeds 30000", r.wait_ms),
            ));
        }
        let id = WorkerId(r.worker_id);
        let until = Instant::now() + Duration::from_millis(u64::from(r.wait_ms));
        let mut stopping = self.inner.stopping.subscribe();
        loop {
            let notified = self.inner.work.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let now = Instant::now();
            let (got, cancelled, drain) = {
                let mut q = lock(&self.inner.leases);
                q.refuse_quarantined(id)?;
                let got = q.lease(id, r.max_jobs as usize, now)?;
                (got, q.take_cancelled(id), q.note_drained(id))
            };
            let Some(jobs) = got else {
                return Err(Self::unknown_worker(id));
            };
            if !jobs.is_empty()
                || !cancelled.is_empty()
                || drain.news
                || now >= until
                || *stopping.borrow()
            {
                return Ok(v1::LeaseResponse {
                    jobs,
                    lease_deadline_unix_ms: self.lease_deadline_unix_ms(),
                    cancelled: cancelled.iter().map(|k| v1::JobKey::from(*k)).collect(),
                    queue_drained: drain.drained,
                });
            }
            tokio::select! {
                _ = notified => {}
                _ = tokio::time::sleep_until(until.into()) => {}
                _ = stopping.changed() => {}
            }
        }
    }

    /// Store and acknowledge results. The whole request is refused (nothing stored) if
    /// it is malformed; single results not leased to this worker are refused one by one.
    pub async fn report(&self, r: &v1::ReportRequest) -> Result<v1::ReportResponse> {
        let id = WorkerId(r.worker_id);
        let mut keyed = Vec::with_capacity(r.results.len());
        for (i, res) in r.results.iter().enumerate() {
            let Some(k) = &res.key else {
                return Err(Error::invalid(format!("results[{i}].key"), "is missing"));
            };
            if res.outcome.is_none() {
                return Err(Error::invalid(
                    format!("results[{i}].outcome"),
                    "is missing",
                ));
            }
            keyed.push((
                JobKey {
                    campaign: CampaignId(k.campaign_id),
                    generation: k.generation,
                    index: k.index,
                },
                res,
            ));
        }
        let now = Instant::now();
        let mut accepted = Vec::new();
        let mut duplicates = 0u32;
        let mut rejected = Vec::new();
        {
            let mut q = lock(&self.inner.leases);
            q.refuse_quarantined(id)?;
            if q.heartbeat(id, now).is_none() {
                return Err(Self::unknown_worker(id));
            }
            q.note_report(id, now);
            for (key, res) in keyed {
                match q.begin_report(id, key, res.attempt) {
                    Verdict::Accept => {
                        q.observe_job_ms(id, res.wall_time_ms);
                        let design = q.job(key).and_then(eval::wire::job_design);
                        let checked = q.is_checked(key);
                        accepted.push((key, res, design, checked));
                    }
                    Verdict::Duplicate => duplicates += 1,
                    Verdict::Reject(why) => rejected.push(why),
                }
            }
        }
        // Convert with each campaign's evaluator, checking each result against its
        // design's bounds (a violation is stored as a failed evaluation naming the
        // bound, with this worker's id); a result that does not fit its campaign at all
        // is refused (its lease then expires and the job is retried).
        let mut rows = Vec::with_capacity(accepted.len());
        let mut told = Vec::with_capacity(accepted.len());
        let mut bad = Vec::new();
        let mut opinions = Vec::new();
        {
            let campaigns = lock(&self.inner.campaigns);
            for (key, res, design, checked) in accepted {
                let Some(a) = campaigns.get(&key.campaign) else {
                    bad.push((key, format!("job {key}: campaign is not running")));
                    continue;
                };
                match a.evaluator.from_result(res, design.as_ref()) {
                    Ok(ev) if checked => opinions.push((
                        key,
                        Opinion {
                            source: Source::Worker(id),
                            evaluation: ev,
                            attempt: res.attempt,
                        },
                    )),
                    Ok(ev) => {
                        note_out_of_bounds(&self.inner, id, key, &ev);
                        let row = crate::campaign::driver::evaluation_row(
                            key.campaign,
                            key.generation,
                            key.index,
                            &ev,
                            &a.sim_version,
                            Some(id),
                            res.attempt,
                        )?;
                        rows.push(row);
                        told.push((key, ev.outcome));
                    }
                    Err(why) => bad.push((key, format!("job {key}: {why}"))),
                }
            }
        }
        if !bad.is_empty() {
            let mut q = lock(&self.inner.leases);
            for (key, why) in bad {
                q.abort_report(key, now);
                rejected.push(why);
            }
        }
        if let Err(e) = self.inner.writer.write(rows).await {
            let mut q = lock(&self.inner.leases);
            for (key, _) in &told {
                q.abort_report(*key, Instant::now());
            }
            drop(q);
            self.fault_campaigns(told.iter().map(|(k, _)| k.campaign), &e);
            return Err(e.into());
        }
        let accepted_n = u32::try_from(told.len() + opinions.len()).unwrap_or(u32::MAX);
        self.inner
            .evaluations_stored
            .fetch_add(told.len() as u64, Ordering::Relaxed);
        self.deliver(told);
        self.settle_opinions(opinions).await?;
        let cancelled = lock(&self.inner.leases).take_cancelled(id);
        Ok(v1::ReportResponse {
            accepted: accepted_n,
            duplicates,
            rejected,
            cancelled: cancelled.into_iter().map(v1::JobKey::from).collect(),
        })
    }

    /// The store gave up on results of these campaigns (unavailable for its whole retry
    /// budget): each fails with the error, to be resumed once the store is back, rather
    /// than wait for results that cannot be stored.
    fn fault_campaigns(&self, campaigns: impl Iterator<Item = CampaignId>, e: &store::Error) {
        if !matches!(e, store::Error::Unavailable { .. }) {
            return;
        }
        let shared = Arc::new(e.duplicate());
        let active = lock(&self.inner.campaigns);
        for id in campaigns.collect::<std::collections::BTreeSet<_>>() {
            if let Some(a) = active.get(&id) {
                let _ = a.fault.send(Some(shared.clone()));
            }
        }
    }

    /// Committed results leave the lease table and go to their campaigns' engines.
    fn deliver(&self, told: Vec<(JobKey, Outcome)>) {
        let mut q = lock(&self.inner.leases);
        let campaigns = lock(&self.inner.campaigns);
        for (key, outcome) in told {
            if q.commit(key)
                && let Some(a) = campaigns.get(&key.campaign)
            {
                let _ = a
                    .sink
                    .send((Key::new(u64::from(key.generation), key.index), outcome));
            }
        }
        // At a generation's end a worker whose last job was just stored may be waiting
        // in a Lease call: it is idle now, and may get a backup lease.
        if q.pending_len() == 0 && q.leased_len() > 0 && q.config().backup_leases {
            self.inner.work.notify_waiters();
        }
    }

    /// A heartbeat; whether the worker should drain.
    pub fn heartbeat(&self, r: &v1::HeartbeatRequest) -> Result<v1::HeartbeatResponse> {
        let id = WorkerId(r.worker_id);
        let mut q = lock(&self.inner.leases);
        q.refuse_quarantined(id)?;
        match q.heartbeat(id, Instant::now()) {
            Some(drain) => Ok(v1::HeartbeatResponse { drain }),
            None => Err(Self::unknown_worker(id)),
        }
    }

    /// A worker leaves; its unreported leases return to the queue.
    pub fn drain(&self, r: &v1::DrainRequest) -> Result<v1::DrainResponse> {
        let id = WorkerId(r.worker_id);
        let mut q = lock(&self.inner.leases);
        if !q.is_registered(id) {
            return Err(Self::unknown_worker(id));
        }
        let returned = q.drop_session(id);
        drop(q);
        self.inner.work.notify_waiters();
        tracing::info!(worker = %id, returned, "worker drained");
        Ok(v1::DrainResponse {
            returned_leases: u32::try_from(returned).unwrap_or(u32::MAX),
        })
    }

    /// One sweep: expire silent workers and overdue leases; store jobs given up on as
    /// failed evaluations.
    async fn sweep(&self) -> Result<Vec<WorkerId>> {
        let (gone, exhausted) = lock(&self.inner.leases).expire(Instant::now());
        for w in &gone {
            tracing::warn!(worker = %w, "worker stopped heartbeating; its leases return to the queue");
        }
        if !exhausted.is_empty() || !gone.is_empty() {
            self.inner.work.notify_waiters();
        }
        if !exhausted.is_empty() {
            let mut rows = Vec::new();
            let mut told = Vec::new();
            {
                let campaigns = lock(&self.inner.campaigns);
                for e in &exhausted {
                    let Some(a) = campaigns.get(&e.key.campaign) else {
                        continue;
                    };
                    let ev = Evaluation::failed(format!(
                        "given up after the worker evaluating it was lost {} times \
                         (the design may crash the simulator)",
                        e.lost
                    ));
                    rows.push(crate::campaign::driver::evaluation_row(
                        e.key.campaign,
                        e.key.generation,
                        e.key.index,
                        &ev,
                        &a.sim_version,
                        None,
                        e.lost,
                    )?);
                    told.push((e.key, ev.outcome));
                }
            }
            if let Err(e) = self.inner.writer.write(rows).await {
                self.fault_campaigns(told.iter().map(|(k, _)| k.campaign), &e);
                return Err(e.into());
            }
            self.deliver(told);
        }
        let live: Vec<WorkerId> = lock(&self.inner.leases).workers().keys().copied().collect();
        Ok(live)
    }
}

/// Whether a stored campaign is one to start again: unfinished (pending or running) or
/// failed by the database.
pub fn is_resumable(c: &store::CampaignRow) -> bool {
    match c.status {
        CampaignStatus::Pending | CampaignStatus::Running => true,
        CampaignStatus::Failed => c.failure_kind == Some(FailureKind::Store),
        _ => false,
    }
}

/// Whether a stored campaign is the one to carry on with when its config is run again:
/// anything but cancelled or failed for a reason of its own (a completed one is read
/// back to its end).
pub fn is_resumable_or_done(c: &store::CampaignRow) -> bool {
    match c.status {
        CampaignStatus::Cancelled => false,
        CampaignStatus::Failed => c.failure_kind == Some(FailureKind::Store),
        _ => true,
    }
}

/// What a campaign task listens to while it runs: its results (committed, from
/// [`Farm::deliver`]), its cancellation, a store fault that fails it, and the
/// coordinator's stopping.
struct CampaignInbox {
    results: mpsc::UnboundedReceiver<(Key, Outcome)>,
    cancel: watch::Receiver<bool>,
    fault: watch::Receiver<Option<Arc<store::Error>>>,
    stopping: watch::Receiver<bool>,
}

impl CampaignInbox {
    /// Is the campaign cancelled or the coordinator stopping?
    fn interrupted(&self) -> bool {
        *self.cancel.borrow() || *self.stopping.borrow()
    }
}

impl rounds::Interrupt for CampaignInbox {
    fn interrupted(&mut self) -> bool {
        CampaignInbox::interrupted(self)
    }
}

/// How waiting for a generation's results ended.
enum Waited {
    /// Every design of the generation was told.
    AllTold,
    /// The campaign was cancelled or the coordinator is stopping.
    Interrupted,
}

/// Tell the open generation's results as they are committed until every design is
/// told, meanwhile awaiting the deferred writes in order (a failed one fails the
/// campaign).
async fn await_results(
    driver: &mut CampaignDriver,
    inbox: &mut CampaignInbox,
    acks: &mut VecDeque<Ack>,
) -> Result<Waited> {
    while driver.remaining() > 0 {
        tokio::select! {
            m = inbox.results.recv() => {
                let Some((key, outcome)) = m else {
                    return Err(Error::Internal {
                        reason: "the result channel closed".into(),
                    });
                };
                driver.tell(key, outcome)?;
            }
            r = next_ack(acks) => {
                acks.pop_front();
                r?;
            }
            _ = inbox.cancel.changed() => return Ok(Waited::Interrupted),
            _ = inbox.fault.changed() => {
                if let Some(e) = inbox.fault.borrow().as_deref() {
                    return Err(Error::Store(e.duplicate()));
                }
            }
            _ = inbox.stopping.changed() => return Ok(Waited::Interrupted),
        }
    }
    Ok(Waited::AllTold)
}

/// The job evaluating design `index` of a campaign's generation.
fn job(
    campaign: CampaignId,
    generation: u32,
    index: u32,
    sim_version: &str,
    task: v1::job::Task,
) -> (JobKey, v1::Job) {
    (
        JobKey {
            campaign,
            generation,
            index,
        },
        v1::Job {
            key: Some(v1::JobKey {
                campaign_id: campaign.0,
                generation,
                index,
            }),
            attempt: 0,
            sim_version: sim_version.to_string(),
            task: Some(task),
        },
    )
}

/// The oldest deferred write's outcome; never ready when there is none.
async fn next_ack(acks: &mut VecDeque<Ack>) -> Result<()> {
    match acks.front_mut() {
        Some(ack) => Ok(ack.await?),
        None => std::future::pending().await,
    }
}

/// Jobs handed to the lease table at a time (see [`Farm::enqueue_jobs`]).
const ENQUEUE_CHUNK: usize = 16;

/// A design's expected simulation cost, in units of one rigid blade: each blade, plus
/// one per elastic joint (the engines' cost grows with the DOFs). `1` for a test
/// problem or a genotype that could not be expressed.
fn expected_cost(wing: Option<&wing::model::Wing>) -> usize {
    wing.map_or(1, |w| {
        w.blades
            .iter()
            .map(|b| 1 + usize::from(b.twist.is_some()) + usize::from(b.bend.is_some()))
            .sum()
    })
}

async fn sweeper(inner: std::sync::Weak<Inner>) {
    let mut last_persist = Instant::now();
    loop {
        let Some(strong) = inner.upgrade() else {
            return;
        };
        let period = (strong.config.queue.lease_timeout / 4)
            .clamp(Duration::from_millis(5), Duration::from_millis(500));
        let farm = Farm { inner: strong };
        match farm.sweep().await {
            Ok(live) => {
                if last_persist.elapsed() >= Duration::from_secs(5) {
                    last_persist = Instant::now();
                    if let Err(e) = farm.inner.store.heartbeat_many(&live).await {
                        tracing::warn!(error = %e, "cannot record worker heartbeats");
                    }
                }
            }
            Err(e) => tracing::error!(error = %e, "lease sweep failed"),
        }
        if let Err(e) = farm.settle_stranded().await {
            tracing::error!(error = %e, "cannot settle the checked jobs no worker can take");
        }
        drop(farm);
        tokio::time::sleep(period).await;
    }
}

#[cfg(test)]
mod tests {
    use super::expected_cost;
    use wing::model::{Blade, Spring, Wing};

    fn blade(twist: bool, bend: bool) -> Blade {
        let spring = Spring {
            stiffness_nm_per_rad: 0.01,
            damping_nms_per_rad: 0.0,
        };
        Blade {
            span_m: 0.05,
            chord_m: 0.05,
            mass_kg: 0.001,
            pitch_axis_chords: 0.0,
            twist: twist.then_some(spring),
            bend: bend.then_some(spring),
        }
    }

    #[test]
    fn the_expected_cost_counts_blades_and_elastic_joints() {
        let wing = |blades| Wing {
            label: String::new(),
            root_offset_m: 0.0,
            blades,
        };
        assert_eq!(expected_cost(None), 1);
        assert_eq!(expected_cost(Some(&wing(vec![blade(false, false)]))), 1);
        assert_eq!(expected_cost(Some(&wing(vec![blade(true, true)]))), 3);
        assert_eq!(
            expected_cost(Some(&wing(vec![
                blade(true, false),
                blade(false, true),
                blade(false, false)
            ]))),
            5
        );
    }
}
