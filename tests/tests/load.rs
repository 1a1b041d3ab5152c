//! Load: 200 concurrent simulated worker connections (tokio tasks, each with its own
//! tonic channel) against one coordinator process, with ZDT1 campaigns submitted back
//! to back (two in flight at any time) for a fixed time. Every job is completed exactly
//! once (asked of the store), the coordinator's memory stays bounded (RSS sampled from
//! `/proc/PID/status`: start, peak, end) and its health is SERVING throughout.
//!
//! `load_200_connections_briefly` runs in CI (a few seconds); the minute-long run is
//! `#[ignore]`d:
//!
//! ```sh
//! cargo build --release --bins -p flapfarm-cli -p worker
//! cargo test --release -p flapfarm-tests --test load -- --ignored --nocapture
//! ```
//!
//! `FLAPFARM_LOAD_SECONDS` and `FLAPFARM_LOAD_CONNECTIONS` override its size.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use flapfarm_proto::v1::CampaignStatus;
use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::Farm;
use flapfarm_tests::load::{Counters, SimWorkerConfig, monitor, sim_worker};
use flapfarm_tests::rpc::wait_until_done;

const POP: u32 = 200;
const GENS: u32 = 20;
/// Campaigns kept running at once.
const IN_FLIGHT: usize = 2;
/// Peak coordinator RSS allowed, KiB (a leak over a minute of traffic shows long before).
const RSS_LIMIT_KIB: u64 = 1 << 20;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

async fn run_load(connections: usize, seconds: f64) {
    let farm = Farm::start(0, None, None).expect("coordinator");
    let mut clients = farm.clients().await.expect("connect");
    let first = clients
        .submit(&campaigns::zdt1("load-0", 0, POP, GENS))
        .await
        .expect("submit");
    let stop = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(Counters::default());
    let mon = tokio::spawn(monitor(
        farm.coordinator.pid(),
        farm.coordinator.url(),
        Duration::from_millis(250),
        stop.clone(),
    ));
    let started = Instant::now();
    let config = SimWorkerConfig {
        url: farm.coordinator.url(),
        sim_version: first.sim_version.clone(),
        max_jobs: 8,
        wait_ms: 1000,
    };
    let tasks: Vec<_> = (0..connections)
        .map(|i| {
            tokio::spawn(sim_worker(
                i,
                config.clone(),
                stop.clone(),
                counters.clone(),
            ))
        })
        .collect();

    // Campaigns back to back until the time is up, then let the last ones finish.
    let deadline = started + Duration::from_secs_f64(seconds);
    let mut running = vec![first.campaign_id];
    let mut finished = Vec::new();
    let mut submitted = 1u64;
    while !running.is_empty() {
        let mut still = Vec::new();
        for id in running {
            let c = clients.campaign(id).await.expect("GetCampaign");
            match CampaignStatus::try_from(c.status).unwrap_or_default() {
                CampaignStatus::Finished => finished.push(id),
                CampaignStatus::Failed | CampaignStatus::Cancelled => {
                    panic!("campaign {id} ended {c:?}\n{}", farm.logs())
                }
                _ => still.push(id),
            }
        }
        running = still;
        while Instant::now() < deadline && running.len() < IN_FLIGHT {
            let c = clients
                .submit(&campaigns::zdt1(
                    &format!("load-{submitted}"),
                    submitted,
                    POP,
                    GENS,
                ))
                .await
                .expect("submit");
            submitted += 1;
            running.push(c.campaign_id);
        }
        assert!(
            started.elapsed() < Duration::from_secs_f64(seconds + 300.0),
            "campaigns did not finish within 300 s of the deadline\n{}",
            farm.logs()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let wall = started.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    for t in tasks {
        tokio::time::timeout(Duration::from_secs(60), t)
            .await
            .expect("a simulated worker did not stop")
            .expect("simulated worker task")
            .expect("simulated worker");
    }
    let mon = mon.await.expect("monitor task").expect("monitor");

    // Every campaign finished with every job completed exactly once.
    let mut total = 0i64;
    for id in &finished {
        let c = wait_until_done(&mut clients, *id, Duration::from_secs(10))
            .await
            .expect("done");
        assert_eq!(c.status, CampaignStatus::Finished as i32);
        let counts = farm.counts(*id).expect("counts");
        assert!(
            counts.exactly_once(expected_evaluations(POP, GENS)),
            "campaign {id}: {counts:?}"
        );
        total += counts.evaluations;
    }
    let get = Counters::get;
    let (rss0, peak, rss1) = mon.rss_start_peak_end();
    println!(
        "load: {connections} connections, {wall:.1} s, {} campaigns of {POP}x{GENS}, \
         {total} evaluations stored ({:.0}/s); registered {}, leases {}, jobs {}, accepted {}, \
         duplicates {}, rejected {}, heartbeats {}, call errors {}; coordinator RSS start {} \
         KiB, peak {} KiB, end {} KiB ({} samples); health {} checks, {} not SERVING",
        finished.len(),
        total as f64 / wall,
        get(&counters.registered),
        get(&counters.leases),
        get(&counters.jobs),
        get(&counters.accepted),
        get(&counters.duplicates),
        get(&counters.rejected),
        get(&counters.heartbeats),
        get(&counters.errors),
        rss0,
        peak,
        rss1,
        mon.rss_kib.len(),
        mon.health_checks,
        mon.health_bad,
    );
    assert_eq!(get(&counters.registered), connections as u64);
    assert_eq!(get(&counters.rejected), 0, "results rejected under load");
    assert_eq!(
        get(&counters.errors),
        0,
        "calls failed under load\n{}",
        farm.logs()
    );
    // Each stored evaluation was accepted once from a worker, or copied from the cache;
    // a verified one (checked by recomputation) took a second worker's result too.
    let verified = flapfarm_tests::store::scalar(
        &farm.db,
        "SELECT COUNT(*) FROM evaluations WHERE trust = 'verified'",
    )
    .expect("verified count");
    assert!(get(&counters.accepted) <= (total + verified) as u64);
    assert!(get(&counters.accepted) > 0);
    assert_eq!(mon.health_bad, 0, "health was not SERVING in some checks");
    assert!(mon.health_checks > 0);
    assert!(peak < RSS_LIMIT_KIB, "coordinator RSS peaked at {peak} KiB");
    assert!(
        !farm.coordinator.proc.stderr_all().contains("panicked"),
        "the coordinator panicked:\n{}",
        farm.logs()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn load_200_connections_briefly() {
    run_load(200, 5.0).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a minute of load; run with --ignored in release (see the module docs)"]
async fn load_200_connections_for_a_minute() {
    let connections = env_or("FLAPFARM_LOAD_CONNECTIONS", 200usize);
    let seconds = env_or("FLAPFARM_LOAD_SECONDS", 60.0f64);
    run_load(connections, seconds).await;
}
