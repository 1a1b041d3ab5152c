//! Ingest throughput of the store: evaluation rows per second into SQLite and
//! PostgreSQL, batched (one transaction per `ingest_evaluations` call of many rows) and
//! naive (one row per call, so one transaction per row). Prints medians over repeats on
//! fresh databases.
//!
//! `cargo bench -p store --bench ingest` (PostgreSQL too when `DATABASE_URL`
//! is set, in scratch databases it creates and drops).

use std::time::Instant;

use serde_json::json;
use sqlx::Connection;
use store::{CampaignId, EvalStatus, EvaluationRow, IndividualRow, JobKey, NewCampaign, Store};

fn rows(c: CampaignId, generation: u32, n: u32) -> Vec<EvaluationRow> {
    (0..n)
        .map(|i| {
            let lift = 0.01 * f64::from(i % 100);
            EvaluationRow {
                key: JobKey {
                    campaign: c,
                    generation,
                    index: i,
                },
                status: EvalStatus::Ok,
                error: None,
                objectives: Some(vec![-lift, 0.5 + lift]),
                lift_mean_n: Some(lift),
                lift_cycle_sd_n: Some(0.001),
                power_mean_w: Some(0.5 + lift),
                peak_torque_nm: Some(0.002),
                peak_twist_rad: Some(0.31),
                diagnostics: Some(
                    json!({"steps": 1200, "engine": "chain", "converged": true}).into(),
                ),
                worker: None,
                attempt: 1,
                wall_time_ms: 11.25,
                sim_version: "sim-bench-1".into(),
            }
        })
        .collect()
}

/// A campaign with `generations` generations of `per_gen` individuals.
async fn setup(store: &Store, generations: u32, per_gen: u32) -> CampaignId {
    let c = store
        .create_campaign(&NewCampaign {
            name: "bench".into(),
            config_toml: String::new(),
            config_json: json!({}),
            seed: 1,
            sim_version: "sim-bench-1".into(),
        })
        .await
        .expect("campaign");
    for g in 0..generations {
        let inds: Vec<IndividualRow> = (0..per_gen)
            .map(|i| IndividualRow {
                index: i,
                genotype: json!({"i": i}),
                genotype_hash: format!("{g}-{i}"),
                wing: None,
                blades: Some(3),
                span_m: Some(0.05),
                c_ms: Some(0.5),
            })
            .collect();
        store
            .insert_generation_individuals(c, g, &inds)
            .await
            .expect("individuals");
    }
    c
}

/// Rows/s of ingesting `generations` batches of `per_batch` rows, each batch one call.
async fn batched(url: &str, generations: u32, per_batch: u32) -> f64 {
    let store = Store::open(url).await.expect("open");
    let c = setup(&store, generations, per_batch).await;
    let batches: Vec<_> = (0..generations).map(|g| rows(c, g, per_batch)).collect();
    let t0 = Instant::now();
    for b in &batches {
        let r = store.ingest_evaluations(b).await.expect("ingest");
        assert_eq!(r.inserted, u64::from(per_batch));
    }
    let s = t0.elapsed().as_secs_f64();
    store.close().await;
    f64::from(generations * per_batch) / s
}

/// Rows/s of ingesting `n` rows one call (one transaction) each.
async fn naive(url: &str, n: u32) -> f64 {
    let store = Store::open(url).await.expect("open");
    let c = setup(&store, 1, n).await;
    let all = rows(c, 0, n);
    let t0 = Instant::now();
    for r in &all {
        store
            .ingest_evaluations(std::slice::from_ref(r))
            .await
            .expect("ingest");
    }
    let s = t0.elapsed().as_secs_f64();
    store.close().await;
    f64::from(n) / s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A scratch PostgreSQL database.
struct Scratch {
    admin: String,
    name: String,
}

impl Scratch {
    async fn create(admin: &str, i: usize) -> (Scratch, String) {
        let name = format!("flapfarm_bench_{}_{i}", std::process::id());
        let mut c = sqlx::PgConnection::connect(admin).await.expect("connect");
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&mut c)
            .await
            .expect("create database");
        let base = admin.rsplit_once('/').map_or(admin, |(b, _)| b);
        let url = format!("{base}/{name}");
        (
            Scratch {
                admin: admin.to_string(),
                name,
            },
            url,
        )
    }

    async fn remove(self) {
        let mut c = sqlx::PgConnection::connect(&self.admin)
            .await
            .expect("connect");
        let sql = format!("DROP DATABASE IF EXISTS {} WITH (FORCE)", self.name);
        sqlx::raw_sql(sqlx::AssertSqlSafe(sql))
            .execute(&mut c)
            .await
            .expect("drop database");
    }
}

fn report(what: &str, runs: &[f64]) {
    let shown: Vec<String> = runs.iter().map(|r| format!("{r:.0}")).collect();
    println!(
        "{what:<46} median {:>9.0} rows/s   runs [{}]",
        median(runs.to_vec()),
        shown.join(", ")
    );
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` does not: run a smoke size.
    let quick = !std::env::args().any(|a| a == "--bench");
    let (reps, gens, per) = if quick { (1, 2, 500) } else { (5, 20, 5_000) };
    let naive_n = if quick { 50 } else { 2_000 };

    let mut b = Vec::new();
    let mut n = Vec::new();
    for _ in 0..reps {
        let dir = tempfile::tempdir().expect("tempdir");
        let url = format!("sqlite://{}", dir.path().join("bench.db").display());
        b.push(batched(&url, gens, per).await);
        let dir2 = tempfile::tempdir().expect("tempdir");
        let url2 = format!("sqlite://{}", dir2.path().join("bench.db").display());
        n.push(naive(&url2, naive_n).await);
    }
    report(&format!("sqlite batched ({gens} x {per} rows)"), &b);
    report(&format!("sqlite naive (1 row/transaction, {naive_n})"), &n);

    match std::env::var("DATABASE_URL") {
        Ok(admin) if admin.starts_with("postgres") => {
            let (pg_gens, pg_per) = if quick { (2, 500) } else { (10, 5_000) };
            let pg_reps = if quick { 1 } else { 3 };
            let mut b = Vec::new();
            let mut n = Vec::new();
            for i in 0..pg_reps {
                let (s, url) = Scratch::create(&admin, 2 * i).await;
                b.push(batched(&url, pg_gens, pg_per).await);
                s.remove().await;
                let (s, url) = Scratch::create(&admin, 2 * i + 1).await;
                n.push(naive(&url, naive_n).await);
                s.remove().await;
            }
            report(&format!("postgres batched ({pg_gens} x {pg_per} rows)"), &b);
            report(
                &format!("postgres naive (1 row/transaction, {naive_n})"),
                &n,
            );
        }
        _ => println!("postgres: skipped (set DATABASE_URL=postgres://... to include it)"),
    }
}
