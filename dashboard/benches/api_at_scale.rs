//! Every page's API calls on a store of a million evaluations: builds the store (one
//! campaign of 1000 generations × 1000 designs, its last generation still running,
//! fronts of 40, 16 measured transfers, 8 workers), serves the dashboard on 127.0.0.1:0
//! with a lease source as the coordinator's (the 8 workers holding the running
//! generation's 500 unevaluated jobs between them) and times each call over HTTP (40
//! samples after 3 warm-ups), printing p50, p95 and the largest, and failing if a p95
//! reaches 300 ms.
//!
//! `cargo bench -p dashboard --bench api_at_scale`
//! (`DASH_BENCH_EVALUATIONS=100000` for a smaller store; `DASH_BENCH_DB=postgres://...`
//! to build it in a fresh PostgreSQL database instead of an SQLite file).

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dashboard::{Dashboard, LiveFarm, LiveLease, LiveWorker};
use flapfarm_tests::http;
use flapfarm_tests::testdb::{individual, key, ok_eval, parsable_campaign};
use serde_json::json;
use store::{
    CampaignId, FrontMember, GenerationSummary, NewCampaign, NewTransfer, Store, TransferResult,
    WorkerId, WorkerRegistration,
};

const POPULATION: u32 = 1000;
const FRONT: u32 = 40;
const SAMPLES: usize = 40;
const TARGET_MS: f64 = 300.0;

fn campaign(generations: u32) -> NewCampaign {
    let mut c = parsable_campaign("scale");
    c.config_json["nsga"] = json!({"population_size": POPULATION, "generations": generations});
    c
}

async fn build(store: &Store, evaluations: u64) -> (CampaignId, u32) {
    let generations = u32::try_from(evaluations / u64::from(POPULATION))
        .unwrap_or(1)
        .max(2);
    let c = store
        .create_campaign(&campaign(generations - 1))
        .await
        .expect("campaign");
    let mut workers = Vec::new();
    for w in 0..8 {
        let id = store
            .upsert_worker(&WorkerRegistration {
                name: format!("w{w}"),
                host: "bench".into(),
                sim_version: "sim-1".into(),
                protocol_version: 1,
                threads: 4,
            })
            .await
            .expect("worker");
        workers.push(id);
    }
    let started = Instant::now();
    for g in 0..generations {
        fill_generation(store, c, g, &workers, g + 1 < generations).await;
        if g % 100 == 99 {
            eprintln!(
                "  {} generations stored ({:.0} s)",
                g + 1,
                started.elapsed().as_secs_f64()
            );
        }
    }
    measured_transfers(store, c, generations - 2).await;
    (c, generations)
}

async fn fill_generation(
    store: &Store,
    c: CampaignId,
    g: u32,
    workers: &[WorkerId],
    complete: bool,
) {
    let inds: Vec<_> = (0..POPULATION).map(|i| individual(g, i)).collect();
    store
        .insert_generation_individuals(c, g, &inds)
        .await
        .expect("individuals");
    // The running generation has half its evaluations.
    let n = if complete { POPULATION } else { POPULATION / 2 };
    let evals: Vec<_> = (0..n)
        .map(|i| {
            let w = workers[i as usize % workers.len()];
            ok_eval(key(c, g, i), 1.0 + f64::from(i % 97) * 0.01, Some(w))
        })
        .collect();
    store.ingest_evaluations(&evals).await.expect("evaluations");
    if complete {
        let front = (0..FRONT)
            .map(|i| FrontMember {
                generation: g,
                index: i * (POPULATION / FRONT),
            })
            .collect();
        store
            .complete_generation(
                c,
                g,
                &GenerationSummary {
                    engine_state: None,
                    hypervolume: Some(1.0 - 1.0 / f64::from(g + 2)),
                    igd: None,
                    front,
                },
            )
            .await
            .expect("complete");
    }
}

async fn measured_transfers(store: &Store, c: CampaignId, g: u32) {
    for t in 0..16u32 {
        let i = t * (POPULATION / FRONT);
        let id = store
            .create_transfer(&NewTransfer {
                source: Some(key(c, g, i)),
                design_wing: json!({"span_m": 0.1}),
                sim_lift_mean_n: 1.0 + f64::from(t) * 0.1,
                c_ms: Some(0.05 + 0.05 * f64::from(t)),
                rig: "rig".into(),
            })
            .await
            .expect("transfer");
        store
            .record_transfer_result(
                id,
                &TransferResult {
                    lift_mean_n: 0.9 + f64::from(t % 5) * 0.12,
                    lift_sd_n: 0.02,
                    artefact_path: format!("raw/{t}"),
                    artefact_sha256: "cd".repeat(32),
                    emulated: true,
                },
            )
            .await
            .expect("result");
    }
}

/// The running generation's unevaluated half, leased round-robin to the 8 workers (ids
/// 1 to 8, as the store numbers them), as the coordinator's lease table would hold it.
fn leases(c: CampaignId, running: u32) -> LiveFarm {
    let workers = (0..8u32)
        .map(|w| LiveWorker {
            worker_id: i64::from(w + 1),
            name: format!("w{w}"),
            capacity: 4,
            silent_ms: 120,
            jobs: (POPULATION / 2..POPULATION)
                .filter(|i| i % 8 == w)
                .map(|i| LiveLease {
                    key: format!("{}/{running}/{i}", c.0),
                    attempt: 1,
                    holding: "lease",
                    age_ms: Some(u64::from(i)),
                })
                .collect(),
        })
        .collect();
    LiveFarm {
        workers,
        pending: 0,
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Time `SAMPLES` calls of `path` (a live stream: until its first event).
fn time_call(addr: SocketAddr, path: &str) -> (f64, f64, f64) {
    let once = || {
        let t = Instant::now();
        if path.starts_with("/api/live/") {
            http::first_event(
                addr,
                path,
                None,
                event_of(path),
                Duration::from_secs(30),
                |_| true,
            )
            .expect("an event");
        } else {
            let r = http::get(addr, path, None).expect("request");
            assert_eq!(r.status, 200, "{path}: {}", r.body);
        }
        t.elapsed().as_secs_f64() * 1e3
    };
    for _ in 0..3 {
        once();
    }
    let mut v: Vec<f64> = (0..SAMPLES).map(|_| once()).collect();
    v.sort_by(f64::total_cmp);
    (percentile(&v, 0.5), percentile(&v, 0.95), v[v.len() - 1])
}

fn event_of(path: &str) -> &'static str {
    if path == "/api/live/campaigns" {
        "campaigns"
    } else {
        "progress"
    }
}

fn main() {
    let evaluations: u64 = std::env::var("DASH_BENCH_EVALUATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let url = std::env::var("DASH_BENCH_DB")
        .unwrap_or_else(|_| format!("sqlite://{}", dir.path().join("scale.db").display()));
    eprintln!(
        "building a store of {evaluations} evaluations at {}",
        store::redact_url(&url)
    );
    let t = Instant::now();
    let (c, generations) = rt.block_on(async {
        let store = Store::open(&url).await.expect("open");
        let out = build(&store, evaluations).await;
        store.close().await;
        out
    });
    eprintln!("built in {:.0} s", t.elapsed().as_secs_f64());
    let addr = rt.block_on(async {
        let store = Store::open_read_only(&url).await.expect("open read-only");
        let live = leases(c, generations - 1);
        let mut d = Dashboard::new(store).with_leases(move || live.clone());
        d.live_interval = Duration::from_millis(1000);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let router = dashboard::router(d, None);
        tokio::spawn(dashboard::serve(
            listener,
            router,
            None,
            std::future::pending(),
        ));
        addr
    });
    let last_done = generations - 2;
    let member = format!("{last_done}/0");
    let calls: Vec<(&str, String)> = vec![
        ("campaigns", "/api/campaigns".into()),
        ("campaigns", "/api/live/campaigns".into()),
        ("campaign", format!("/api/campaigns/{}", c.0)),
        ("campaign", format!("/api/campaigns/{}/hypervolume", c.0)),
        (
            "campaign",
            format!("/api/campaigns/{}/hypervolume?after={}", c.0, last_done - 1),
        ),
        ("campaign", format!("/api/campaigns/{}/front", c.0)),
        (
            "campaign",
            format!("/api/campaigns/{}/designs/{member}", c.0),
        ),
        (
            "campaign",
            format!(
                "/api/campaigns/{}/evaluations?after={}:0&limit=200",
                c.0,
                generations / 2
            ),
        ),
        ("campaign", format!("/api/live/campaigns/{}", c.0)),
        ("transfers", format!("/api/transfers?campaign={}", c.0)),
        ("workers", "/api/workers".into()),
        ("bench", "/api/bench".into()),
    ];
    println!("| page | call | p50 ms | p95 ms | max ms |");
    println!("| --- | --- | ---: | ---: | ---: |");
    let mut worst: f64 = 0.0;
    for (page, path) in &calls {
        let (p50, p95, max) = time_call(addr, path);
        worst = worst.max(p95);
        println!("| {page} | `{path}` | {p50:.1} | {p95:.1} | {max:.1} |");
    }
    println!("\n{evaluations} evaluations; worst p95 {worst:.1} ms (target < {TARGET_MS} ms)");
    if worst >= TARGET_MS {
        eprintln!("a p95 is at or over {TARGET_MS} ms");
        std::process::exit(1);
    }
}
