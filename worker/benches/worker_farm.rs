//! Worker throughput against the in-memory fake coordinator of the tests (gRPC over
//! loopback, no store): ZDT1 evaluations per second, and evaluation-thread utilisation
//! with wing simulations, each beside the same jobs evaluated in-process by
//! `evaluate_job` on the same number of threads. Prints medians of `REPEATS` runs.
//!
//! `cargo bench -p worker --bench worker_farm`

#[path = "../tests/fake/mod.rs"]
#[allow(missing_docs)]
mod fake;

use std::time::{Duration, Instant};

use eval::wire::evaluate_job;
use fake::{Fake, serve, zdt1_jobs};
use flapfarm_proto::v1::{self, Job, JobKey};
use worker::{WorkerConfig, WorkerStats};

const REPEATS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn wing_jobs(n: u32) -> Vec<Job> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/wings/ev-a.json"
    ))
    .expect("examples/wings/ev-a.json");
    let w = wing::Wing::from_json(&text).expect("EV-A parses");
    let opts = wing::sim::SimOptions::default();
    (0..n)
        .map(|i| Job {
            key: Some(JobKey {
                campaign_id: 1,
                generation: 0,
                index: i,
            }),
            attempt: 1,
            sim_version: format!(
                "{}+{}",
                wing::sim::SIM_VERSION,
                wing::sim::config_hash(wing::sim::EngineKind::Chain, &opts)
            ),
            task: Some(v1::job::Task::Wing(v1::WingTask {
                wing: Some(v1::Wing::from(&w)),
                settings: Some(v1::SimSettings {
                    engine: "chain".into(),
                    options_json: serde_json::to_string(&opts).expect("serialise"),
                }),
            })),
        })
        .collect()
}

/// Jobs through the farm: (wall s from first lease to last result, worker stats).
async fn farm(jobs: Vec<Job>, capacity: usize) -> (f64, WorkerStats) {
    let n = jobs.len();
    let fake = Fake::new(1, jobs);
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let cfg = WorkerConfig {
        coordinator_url: served.url(),
        capacity,
        ..WorkerConfig::default()
    };
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(worker::run(cfg, async {
        let _ = rx.await;
    }));
    // Clock starts at registration, so dialling is not counted.
    fake.wait_until("registered", |s| !s.registrations.is_empty())
        .await;
    let t0 = Instant::now();
    fake.wait_until("all results", |s| s.results.len() == n)
        .await;
    let wall = t0.elapsed().as_secs_f64();
    let _ = tx.send(());
    let stats = handle.await.expect("join").expect("worker ok");
    served.shut_down().await;
    (wall, stats)
}

/// The same jobs in-process on `capacity` threads: wall s.
fn in_process(jobs: &[Job], capacity: usize) -> f64 {
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for part in jobs.chunks(jobs.len().div_ceil(capacity)) {
            s.spawn(move || {
                for j in part {
                    std::hint::black_box(evaluate_job(j));
                }
            });
        }
    });
    t0.elapsed().as_secs_f64()
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let capacity = 2;

    let n_zdt = 50_000u32;
    let zdt = zdt1_jobs(1, n_zdt);
    let (mut farm_rate, mut local_rate, mut calls) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..REPEATS {
        let (wall, stats) = rt.block_on(farm(zdt.clone(), capacity));
        farm_rate.push(f64::from(n_zdt) / wall);
        calls.push((stats.lease_calls as f64, stats.report_calls as f64));
        local_rate.push(f64::from(n_zdt) / in_process(&zdt, capacity));
    }
    let (f, l) = (median(farm_rate), median(local_rate));
    println!(
        "zdt1 x{n_zdt}, capacity {capacity}: farm {f:.0} evals/s, in-process {l:.0} evals/s, \
         ratio {:.1}; leases {:.0}, reports {:.0} (median run)",
        l / f,
        median(calls.iter().map(|c| c.0).collect()),
        median(calls.iter().map(|c| c.1).collect()),
    );

    let n_wing = 1000u32;
    let wings = wing_jobs(n_wing);
    let (mut farm_wall, mut local_wall, mut util) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..REPEATS {
        // In-process first this time, so neither always runs second.
        local_wall.push(in_process(&wings, capacity));
        let (wall, stats) = rt.block_on(farm(wings.clone(), capacity));
        farm_wall.push(wall);
        util.push(stats.busy_s / (wall * capacity as f64));
        println!(
            "  run: busy {:.3} s over {} evaluations",
            stats.busy_s, stats.evaluated
        );
    }
    let (f, l) = (median(farm_wall), median(local_wall));
    println!(
        "wing EV-A x{n_wing} (chain, defaults), capacity {capacity}: farm {f:.3} s, in-process {l:.3} s \
         (farm/in-process {:.2}), thread utilisation {:.1} % (median run)",
        f / l,
        median(util) * 100.0
    );
    std::thread::sleep(Duration::from_millis(10));
}
