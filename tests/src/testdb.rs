//! A fresh store database per test on each backend, and a small but complete campaign
//! to query.
//!
//! PostgreSQL tests need `DATABASE_URL` (e.g. `postgres://postgres@127.0.0.1/test`);
//! each test creates its own uniquely named database from it and drops it afterwards.
//! [`both_backends!`](crate::both_backends) marks the PostgreSQL half `#[ignore]` (with
//! the reason, so `cargo test` lists it as ignored, never as passed) when the crate was
//! built without `DATABASE_URL`; the crate's build script sets the `pg_tests` cfg from
//! it. `.ci/run` always sets it.

use std::sync::atomic::{AtomicU32, Ordering};

use serde_json::json;
use sqlx::Connection;
use store::{
    CampaignId, EvalStatus, EvaluationRow, FrontMember, GenerationSummary, IndividualRow, JobKey,
    NewCampaign, NewTransfer, Store, TransferResult, WorkerId,
};

/// A database for one test; dropped (PostgreSQL) or deleted (SQLite) with it.
pub struct TestDb {
    /// URL to open it with.
    pub url: String,
    /// For SQLite, the directory holding the file.
    pub dir: Option<tempfile::TempDir>,
    pg: Option<(String, String)>,
}

impl TestDb {
    /// The SQLite file's path (SQLite only).
    pub fn path(&self) -> std::path::PathBuf {
        self.dir
            .as_ref()
            .expect("an SQLite test database")
            .path()
            .join("store.db")
    }
}

impl Drop for TestDb {
    fn drop(&mut self) {
        if let Some((admin, name)) = self.pg.take() {
            // Drop runs outside any runtime we may use: a thread with its own.
            let _ = std::thread::spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .expect("a tokio runtime for cleanup");
                rt.block_on(async {
                    if let Ok(mut c) = sqlx::PgConnection::connect(&admin).await {
                        let sql = format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)");
                        let _ = sqlx::raw_sql(sqlx::AssertSqlSafe(sql))
                            .execute(&mut c)
                            .await;
                    }
                });
            })
            .join();
        }
    }
}

/// A fresh SQLite file in a temporary directory.
pub fn sqlite() -> TestDb {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let url = format!("sqlite://{}", dir.path().join("store.db").display());
    TestDb {
        url,
        dir: Some(dir),
        pg: None,
    }
}

/// Replace the database name of a PostgreSQL URL.
pub fn with_database(url: &str, name: &str) -> String {
    let (base, query) = match url.split_once('?') {
        Some((b, q)) => (b, Some(q)),
        None => (url, None),
    };
    let (scheme, rest) = base.split_once("://").expect("a URL with a scheme");
    let host = rest.split_once('/').map_or(rest, |(h, _)| h);
    match query {
        Some(q) => format!("{scheme}://{host}/{name}?{q}"),
        None => format!("{scheme}://{host}/{name}"),
    }
}

/// A fresh PostgreSQL database made from `DATABASE_URL`. Panics without it: a
/// PostgreSQL test that cannot reach its database fails, it never passes.
pub async fn postgres() -> TestDb {
    let admin = match std::env::var("DATABASE_URL") {
        Ok(u) if !u.is_empty() => u,
        _ => panic!(
            "the PostgreSQL store tests need DATABASE_URL, e.g. \
             DATABASE_URL=postgres://postgres@127.0.0.1/test"
        ),
    };
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let name = format!(
        "flapfarm_t_{}_{}_{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed),
        nanos
    );
    let mut c = sqlx::PgConnection::connect(&admin)
        .await
        .unwrap_or_else(|e| panic!("cannot connect to DATABASE_URL={admin}: {e}"));
    sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .execute(&mut c)
        .await
        .expect("CREATE DATABASE for a test");
    TestDb {
        url: with_database(&admin, &name),
        dir: None,
        pg: Some((admin, name)),
    }
}

/// Generate tests `sqlite::<case>` and `postgres::<case>` for each `case(url: &str)`.
#[macro_export]
macro_rules! both_backends {
    ($($case:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $case() {
                    let db = $crate::testdb::sqlite();
                    super::$case(&db.url).await;
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                #[cfg_attr(
                    not(pg_tests),
                    ignore = "needs PostgreSQL: build and run with DATABASE_URL set"
                )]
                async fn $case() {
                    let db = $crate::testdb::postgres().await;
                    super::$case(&db.url).await;
                }
            )*
        }
    };
}

/// A campaign as submitted.
pub fn new_campaign(name: &str) -> NewCampaign {
    NewCampaign {
        name: name.to_string(),
        config_toml: "seed = 7\n[nsga]\npopulation = 4\n".to_string(),
        config_json: json!({"seed": 7, "nsga": {"population": 4}}),
        seed: 7,
        sim_version: "sim-1".to_string(),
    }
}

/// Individual `i` with a hash unique to (generation, i) and B, S, C_MS from `i`.
pub fn individual(generation: u32, i: u32) -> IndividualRow {
    let blades = 1 + i % 6;
    let span_m = 0.02 + 0.005 * f64::from(i);
    IndividualRow {
        index: i,
        // Genes as every campaign stores them: an array of numbers.
        genotype: json!([span_m, f64::from(i)]),
        genotype_hash: format!("h{generation}-{i}"),
        wing: Some(json!({"span_m": span_m})),
        blades: Some(blades),
        span_m: Some(span_m),
        c_ms: Some(0.5 * (f64::from(blades) / 6.0 + span_m / 0.526)),
    }
}

/// An `ok` evaluation of `key` with lift `lift_n` and power `2·lift_n`.
pub fn ok_eval(key: JobKey, lift_n: f64, worker: Option<WorkerId>) -> EvaluationRow {
    EvaluationRow {
        key,
        status: EvalStatus::Ok,
        error: None,
        objectives: Some(vec![-lift_n, 2.0 * lift_n]),
        lift_mean_n: Some(lift_n),
        lift_cycle_sd_n: Some(0.01 * lift_n),
        power_mean_w: Some(2.0 * lift_n),
        peak_torque_nm: Some(0.001 * lift_n),
        peak_twist_rad: Some(0.3),
        diagnostics: Some(json!({"steps": 1200, "engine": "chain"}).into()),
        worker,
        attempt: 1,
        wall_time_ms: 12.5,
        sim_version: "sim-1".to_string(),
    }
}

/// The job key of individual `index` of `generation`.
pub fn key(campaign: CampaignId, generation: u32, index: u32) -> JobKey {
    JobKey {
        campaign,
        generation,
        index,
    }
}

/// A campaign with two completed generations of 4 (lift of individual i of generation g
/// is `g + i + 1` N), fronts, and three measured transfers with L_S 1, 2, 4 N and L_R
/// 0.8, 2.2, 1.0 N (the last emulated).
pub async fn populate(store: &Store) -> CampaignId {
    populate_campaign(store, &new_campaign("demo")).await
}

/// A campaign whose config this flapfarm parses (ZDT1, population 4, two generations),
/// for readers that interpret the config (the report, the dashboard).
pub fn parsable_campaign(name: &str) -> NewCampaign {
    let toml = format!(
        "name = \"{name}\"\nseed = 7\n[problem]\ntype = \"test\"\nname = \"zdt1\"\n\
         [nsga]\npopulation_size = 4\ngenerations = 1\n"
    );
    NewCampaign {
        name: name.to_string(),
        config_json: json!({
            "name": name, "seed": 7,
            "problem": {"type": "test", "name": "zdt1"},
            "nsga": {"population_size": 4, "generations": 1},
        }),
        config_toml: toml,
        seed: 7,
        sim_version: "sim-1".to_string(),
    }
}

/// [`populate`] with the campaign `campaign`.
pub async fn populate_campaign(store: &Store, campaign: &NewCampaign) -> CampaignId {
    let c = store
        .create_campaign(campaign)
        .await
        .expect("create campaign");
    for g in 0..2u32 {
        let inds: Vec<IndividualRow> = (0..4).map(|i| individual(g, i)).collect();
        store
            .insert_generation_individuals(c, g, &inds)
            .await
            .expect("individuals");
        let evals: Vec<EvaluationRow> = (0..4)
            .map(|i| ok_eval(key(c, g, i), f64::from(g + i + 1), None))
            .collect();
        store.ingest_evaluations(&evals).await.expect("ingest");
        let front = vec![
            FrontMember {
                generation: g,
                index: 3,
            },
            FrontMember {
                generation: 0,
                index: 0,
            },
        ];
        store
            .complete_generation(
                c,
                g,
                &GenerationSummary {
                    engine_state: Some(json!({"generation": g, "rng": [1, 2, 3]})),
                    hypervolume: Some(1.5 + f64::from(g)),
                    igd: None,
                    front,
                },
            )
            .await
            .expect("complete generation");
    }
    for (i, (ls, lr)) in [(1.0, 0.8), (2.0, 2.2), (4.0, 1.0)].into_iter().enumerate() {
        let t = store
            .create_transfer(&NewTransfer {
                source: Some(key(c, 1, i as u32)),
                design_wing: json!({"span_m": 0.1}),
                sim_lift_mean_n: ls,
                c_ms: Some(0.2 * (i as f64 + 1.0)),
                rig: "rig-a".to_string(),
            })
            .await
            .expect("transfer");
        store
            .record_transfer_result(
                t,
                &TransferResult {
                    lift_mean_n: lr,
                    lift_sd_n: 0.05,
                    artefact_path: format!("raw/{i}.csv"),
                    artefact_sha256: "ab".repeat(32),
                    emulated: i == 2,
                },
            )
            .await
            .expect("transfer result");
    }
    store
        .create_profile(&demo_profile())
        .await
        .expect("simulator profile");
    c
}

/// The demo's simulator profile (as `flapfarm calibrate` would store one).
fn demo_profile() -> store::NewProfile {
    store::NewProfile {
        name: "demo".into(),
        base_sim_version: "wing-sim/1.2.0+0000000000000000".into(),
        engine: "chain".into(),
        values: [0.98, 0.85, 1.2],
        sds: [0.005, 0.03, 0.2],
        covariance_log: json!([[2.6e-5, 0.0, 0.0], [0.0, 1.2e-3, 0.0], [0.0, 0.0, 0.028]]),
        lift_sd_n: 0.004,
        rmse_unprofiled_n: 0.012,
        rmse_loo_n: Some(0.006),
        transfers: vec![1, 2, 3],
        loo: json!([]),
        method: "demo".into(),
    }
}
