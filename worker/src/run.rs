//! The worker process's loop: register, lease ahead, evaluate on every core, report in
//! batches, heartbeat, reconnect, drain. See the crate docs for the behaviour as a
//! whole; this module is the mechanics.
//!
//! Registration is retried with backoff until the coordinator answers; each
//! registration then runs as a session on the coordinator's `Work` stream (see the
//! `session` module: credit, pushed jobs, batched reports, heartbeats, reconnects,
//! leaving). A session lost to NOT_FOUND (the coordinator restarted or expired us)
//! registers again; a refusal ends the worker.

use std::convert::Infallible;
use std::future::Future;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use flapfarm_proto::v1::{self, worker_service_client::WorkerServiceClient};
use flapfarm_rpc::security::{ClientSecurity, TokenInterceptor};
use flapfarm_rpc::telemetry::{self, Readiness};
use tokio::sync::watch;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;
use tonic::{Code, Request};
use tracing::{debug, error, info, warn};

use crate::config::WorkerConfig;
use crate::pool::{Pool, Shared};
use crate::session::Session;
use crate::{Error, Result};
use flapfarm_rpc::Backoff;

/// The coordinator client: the channel (TLS for `https://`) with the token attached.
pub(crate) type Client = WorkerServiceClient<InterceptedService<Channel, TokenInterceptor>>;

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
pub(crate) enum Ending {
    /// Leave the farm: shutdown requested, drain asked, or a fatal refusal.
    Leave(Result<()>),
    /// The coordinator does not know us: register again.
    Lost(String),
    /// Something unexpected: Drain (best effort), then register again.
    Reset(String),
}

pub(crate) struct Worker<'a> {
    pub(crate) config: &'a WorkerConfig,
    pub(crate) client: Client,
    pub(crate) pool: &'a Pool,
    leave_rx: watch::Receiver<bool>,
    readiness: Readiness,
}

impl Worker<'_> {
    fn leaving(&self) -> bool {
        *self.leave_rx.borrow()
    }

    pub(crate) fn wait_leave(&self) -> impl Future<Output = ()> + use<> {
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
                    let session = Session::new(
                        resp.worker_id,
                        epoch,
                        Duration::from_millis(u64::from(resp.heartbeat_interval_ms.max(10))),
                    );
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
