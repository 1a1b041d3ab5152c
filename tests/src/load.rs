//! Simulated workers for load tests: many tokio tasks, each with its own tonic channel,
//! doing what a worker does (register, lease, compute ZDT1 here, report, heartbeat,
//! drain) against one coordinator, while a monitor samples the coordinator's resident
//! memory (`/proc/PID/status`) and its health.
//!
//! Everything is bounded: the tasks stop when told, and every request loop ends with
//! them; traffic goes to the loopback address the coordinator printed.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use flapfarm_proto::PROTOCOL_VERSION;
use flapfarm_proto::v1;
use tonic_health::pb::health_check_response::ServingStatus;

use crate::process::rss_kib;
use crate::rpc::{Clients, connect};
use crate::zdt::zdt1;
use crate::{Error, Result};

/// Counters shared by every simulated worker.
#[derive(Debug, Default)]
pub struct Counters {
    /// Successful registrations.
    pub registered: AtomicU64,
    /// Lease calls answered.
    pub leases: AtomicU64,
    /// Jobs received.
    pub jobs: AtomicU64,
    /// Results accepted.
    pub accepted: AtomicU64,
    /// Results acknowledged as duplicates.
    pub duplicates: AtomicU64,
    /// Results rejected.
    pub rejected: AtomicU64,
    /// Heartbeats answered.
    pub heartbeats: AtomicU64,
    /// Calls that failed with a gRPC status or transport error.
    pub errors: AtomicU64,
}

impl Counters {
    fn add(c: &AtomicU64, n: u64) {
        c.fetch_add(n, Ordering::Relaxed);
    }

    /// Read a counter.
    pub fn get(c: &AtomicU64) -> u64 {
        c.load(Ordering::Relaxed)
    }
}

/// How each simulated worker behaves.
#[derive(Debug, Clone)]
pub struct SimWorkerConfig {
    /// The coordinator.
    pub url: String,
    /// Simulator version to register with (the campaigns').
    pub sim_version: String,
    /// Jobs asked for per lease.
    pub max_jobs: u32,
    /// Long-poll wait per lease, ms.
    pub wait_ms: u32,
}

/// Run one simulated worker until `stop` is set, then drain. Errors are counted, not
/// returned, except a failure to connect at all.
pub async fn sim_worker(
    index: usize,
    config: SimWorkerConfig,
    stop: Arc<AtomicBool>,
    counters: Arc<Counters>,
) -> Result<()> {
    let channel = connect(&config.url, Duration::from_secs(60)).await?;
    let mut clients = Clients::on(channel);
    let reg = clients
        .workers
        .register(register_request(
            &format!("sim-{index}"),
            &config.sim_version,
        ))
        .await
        .map_err(|s| Error::rpc("Register", s))?
        .into_inner();
    Counters::add(&counters.registered, 1);
    let worker_id = reg.worker_id;
    let heartbeat_every = Duration::from_millis(u64::from(reg.heartbeat_interval_ms.max(100)));
    let mut last_beat = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if last_beat.elapsed() >= heartbeat_every {
            match clients
                .workers
                .heartbeat(v1::HeartbeatRequest { worker_id })
                .await
            {
                Ok(_) => Counters::add(&counters.heartbeats, 1),
                Err(_) => Counters::add(&counters.errors, 1),
            }
            last_beat = Instant::now();
        }
        let leased = match clients
            .workers
            .lease(v1::LeaseRequest {
                worker_id,
                max_jobs: config.max_jobs,
                wait_ms: config.wait_ms,
            })
            .await
        {
            Ok(r) => r.into_inner(),
            Err(_) => {
                Counters::add(&counters.errors, 1);
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        Counters::add(&counters.leases, 1);
        if leased.jobs.is_empty() {
            continue;
        }
        Counters::add(&counters.jobs, leased.jobs.len() as u64);
        let results: Vec<v1::JobResult> = leased.jobs.iter().map(evaluate).collect();
        match clients
            .workers
            .report(v1::ReportRequest { worker_id, results })
            .await
        {
            Ok(r) => {
                let r = r.into_inner();
                Counters::add(&counters.accepted, u64::from(r.accepted));
                Counters::add(&counters.duplicates, u64::from(r.duplicates));
                Counters::add(&counters.rejected, r.rejected.len() as u64);
            }
            Err(_) => Counters::add(&counters.errors, 1),
        }
    }
    if clients
        .workers
        .drain(v1::DrainRequest { worker_id })
        .await
        .is_err()
    {
        Counters::add(&counters.errors, 1);
    }
    Ok(())
}

/// The Register request of a simulated worker of capacity 1 named `name`.
pub fn register_request(name: &str, sim_version: &str) -> v1::RegisterRequest {
    v1::RegisterRequest {
        protocol_version: PROTOCOL_VERSION,
        sim_version: sim_version.into(),
        capacity: 1,
        hostname: "localhost".into(),
        name: name.into(),
        problems: Vec::new(),
    }
}

/// A job's result as the real worker would compute it (ZDT1 only; anything else is
/// reported as a failure naming the task).
pub fn evaluate(job: &v1::Job) -> v1::JobResult {
    let started = Instant::now();
    let outcome = match &job.task {
        Some(v1::job::Task::TestProblem(t)) if t.problem == "zdt1" => match zdt1(&t.x) {
            Some(f) => v1::job_result::Outcome::Objectives(v1::Objectives { values: f.to_vec() }),
            None => v1::job_result::Outcome::Failure("zdt1 of no variables".into()),
        },
        other => v1::job_result::Outcome::Failure(format!(
            "the simulated worker only evaluates zdt1, not {other:?}"
        )),
    };
    v1::JobResult {
        key: job.key,
        attempt: job.attempt,
        wall_time_ms: started.elapsed().as_secs_f64() * 1e3,
        outcome: Some(outcome),
    }
}

/// What the monitor saw.
#[derive(Debug, Clone, Default)]
pub struct MonitorReport {
    /// (seconds since start, RSS KiB) samples.
    pub rss_kib: Vec<(f64, u64)>,
    /// Health checks made.
    pub health_checks: u64,
    /// Health checks that were not SERVING (or failed).
    pub health_bad: u64,
}

impl MonitorReport {
    /// First, peak and last RSS sample, KiB.
    pub fn rss_start_peak_end(&self) -> (u64, u64, u64) {
        let first = self.rss_kib.first().map_or(0, |s| s.1);
        let last = self.rss_kib.last().map_or(0, |s| s.1);
        let peak = self.rss_kib.iter().map(|s| s.1).max().unwrap_or(0);
        (first, peak, last)
    }
}

/// Sample `pid`'s RSS and `url`'s health every `every` until `stop` is set.
pub async fn monitor(
    pid: u32,
    url: String,
    every: Duration,
    stop: Arc<AtomicBool>,
) -> Result<MonitorReport> {
    let mut clients = Clients::connect(&url).await?;
    let start = Instant::now();
    let mut report = MonitorReport::default();
    while !stop.load(Ordering::Relaxed) {
        if let Some(kib) = rss_kib(pid) {
            report.rss_kib.push((start.elapsed().as_secs_f64(), kib));
        }
        report.health_checks += 1;
        match tokio::time::timeout(Duration::from_secs(5), clients.health()).await {
            Ok(Ok(ServingStatus::Serving)) => {}
            _ => report.health_bad += 1,
        }
        tokio::time::sleep(every).await;
    }
    Ok(report)
}
