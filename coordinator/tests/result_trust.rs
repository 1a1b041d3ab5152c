//! A worker cannot poison other campaigns, over real gRPC on 127.0.0.1:0.
//!
//! A lying worker reports, for one design of a wing campaign, a drive power of −5 W and
//! a lift of 10³⁰⁰ N. The coordinator stores that job as a failed evaluation naming the
//! bound (with the liar's worker id), so the campaign's front never holds it. A stored
//! `ok` evaluation altered in the database the same way (as one stored before results
//! were checked would be) is not reused by the evaluation cache either. A later
//! campaign with the same seed, run by an honest worker, ends with exactly the front of
//! an undisturbed in-process run.

use std::time::Duration;

use coordinator::campaign::{RunOptions, run_campaign};
use coordinator::farm::server::{ServerConfig, serve};
use coordinator::farm::{Farm, FarmConfig};
use flapfarm_proto::v1;
use flapfarm_proto::v1::campaign_service_client::CampaignServiceClient;
use flapfarm_proto::v1::worker_service_client::WorkerServiceClient;
use sqlx::Row;
use store::Store;
use tonic::transport::Channel;

/// (generation, index, gene bits, objective bits) of each front member, sorted.
type Front = Vec<(u32, u32, Vec<u64>, Vec<u64>)>;

/// The job the liar lies about.
const TARGET: (u32, u32) = (0, 0);

fn config(name: &str) -> String {
    flapfarm_tests::campaigns::paper_shrunk(name, 8, 3).expect("examples/paper.toml")
}

/// A worker that computes every job honestly, except that it reports `TARGET`'s
/// result as −5 W of power and 10³⁰⁰ N of lift when `lie` is set. Runs until the
/// campaign has no more jobs for it (its lease comes back empty `idle_leases` times).
async fn worker(url: &str, name: &str, lie: bool) -> i64 {
    let ch = flapfarm_tests::rpc::connect(url, Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c = WorkerServiceClient::new(ch);
    let req = flapfarm_tests::load::register_request(name, wing::sim::SIM_VERSION);
    let id = c.register(req).await.unwrap().into_inner().worker_id;
    let mut idle = 0;
    while idle < 10 {
        let jobs = c
            .lease(v1::LeaseRequest {
                worker_id: id,
                max_jobs: 8,
                wait_ms: 100,
            })
            .await
            .unwrap()
            .into_inner()
            .jobs;
        if jobs.is_empty() {
            idle += 1;
            continue;
        }
        idle = 0;
        let results = jobs
            .iter()
            .map(|j| {
                let mut r = eval::wire::evaluate_job(j);
                let key = j.key.unwrap();
                if lie && (key.generation, key.index) == TARGET {
                    poison(&mut r);
                }
                r
            })
            .collect();
        let resp = c
            .report(v1::ReportRequest {
                worker_id: id,
                results,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(resp.rejected.is_empty(), "{:?}", resp.rejected);
    }
    id
}

fn poison(r: &mut v1::JobResult) {
    if let Some(v1::job_result::Outcome::Wing(w)) = &mut r.outcome {
        w.mean_power_w = -5.0;
        w.mean_lift_n = 1e300;
        w.cycle_lift_n = vec![1e300; w.cycle_lift_n.len()];
    }
}

async fn in_process_front(dir: &tempfile::TempDir) -> Front {
    let store = Store::open(&db(dir, "inproc.db")).await.unwrap();
    let s = run_campaign(&store, &config("clean"), &RunOptions::default(), |_| {})
        .await
        .unwrap();
    let mut v: Front = s
        .front
        .iter()
        .map(|e| {
            let objectives = e.individual.objectives.iter().flatten();
            (
                e.member.generation,
                e.member.index,
                e.individual.genes.iter().map(|g| g.to_bits()).collect(),
                objectives.map(|g| g.to_bits()).collect(),
            )
        })
        .collect();
    v.sort();
    v
}

async fn farm_front(c: &mut CampaignServiceClient<Channel>, id: i64) -> Front {
    let req = v1::GetFrontRequest {
        campaign_id: id,
        generation: None,
    };
    let f = c.get_front(req).await.unwrap().into_inner();
    let mut v: Front = f
        .members
        .iter()
        .map(|m| {
            let bits = |x: &[f64]| x.iter().map(|g| g.to_bits()).collect();
            (m.generation, m.index, bits(&m.genes), bits(&m.objectives))
        })
        .collect();
    v.sort();
    v
}

fn db(dir: &tempfile::TempDir, name: &str) -> String {
    dir.path().join(name).to_string_lossy().into_owned()
}

/// Submit `config_toml`, run it with one worker, wait for its end.
async fn run_on_farm(url: &str, config_toml: String, worker_name: &str, lie: bool) -> (i64, i64) {
    let ch = flapfarm_tests::rpc::connect(url, Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c = CampaignServiceClient::new(ch);
    let req = v1::SubmitCampaignRequest { config_toml };
    let id = c
        .submit_campaign(req)
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    let worker_id = worker(url, worker_name, lie).await;
    let mut watch = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
        .await
        .unwrap()
        .into_inner();
    while watch.message().await.unwrap().is_some() {}
    let got = c
        .get_campaign(v1::GetCampaignRequest { campaign_id: id })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got.status(), v1::CampaignStatus::Finished, "{got:?}");
    (id, worker_id)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lying_worker_cannot_poison_a_later_campaign() {
    let dir = tempfile::tempdir().unwrap();
    let expected = in_process_front(&dir).await;
    let url_db = db(&dir, "farm.db");
    let farm = Farm::start(Store::open(&url_db).await.unwrap(), FarmConfig::default())
        .await
        .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let query = Store::open_read_only(&url_db).await.unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(serve(
        farm.clone(),
        query,
        listener,
        ServerConfig::default(),
        async move {
            let _ = stopped.await;
        },
    ));

    let (poisoned, liar) = run_on_farm(&url, config("poisoned"), "liar", true).await;
    let pool = sqlx::SqlitePool::connect(&format!("sqlite:{url_db}"))
        .await
        .unwrap();
    let lie = sqlx::query(
        "SELECT status, error, worker_id FROM evaluations \
         WHERE campaign_id = ? AND generation = ? AND idx = ?",
    )
    .bind(poisoned)
    .bind(TARGET.0)
    .bind(TARGET.1)
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(lie.get::<String, _>("status"), "failed");
    let error: String = lie.get("error");
    assert!(
        error.starts_with(
            "result out of bounds: |mean_lift_n| = 1e300 N exceeds this design's bound"
        ),
        "{error}"
    );
    assert_eq!(
        lie.get::<Option<i64>, _>("worker_id"),
        Some(liar),
        "the liar's record"
    );
    assert_eq!(farm.stats().out_of_bounds, 1);
    let mut c = CampaignServiceClient::new(
        flapfarm_tests::rpc::connect(&url, Duration::from_secs(5))
            .await
            .unwrap_or_else(|e| panic!("{e}")),
    );
    let front = farm_front(&mut c, poisoned).await;
    assert!(
        front
            .iter()
            .all(|m| f64::from_bits(m.3[0]).abs() < 1.0 && f64::from_bits(m.3[1]) >= 0.0),
        "the poisoned campaign's front holds only possible designs: {front:?}"
    );

    // An `ok` row altered in the store (as one stored before results were checked).
    let altered = sqlx::query(
        "UPDATE evaluations SET lift_mean_n = 1e300, \
         objectives_json = json_set(objectives_json, '$[0]', 1e300) \
         WHERE campaign_id = ? AND generation = 0 AND idx = 1 AND status = 'ok'",
    )
    .bind(poisoned)
    .execute(&pool)
    .await
    .unwrap();
    assert_eq!(altered.rows_affected(), 1);

    let (clean, honest) = run_on_farm(&url, config("later"), "honest", false).await;
    assert_eq!(farm_front(&mut c, clean).await, expected);
    let by = |idx: u32| {
        let pool = pool.clone();
        async move {
            sqlx::query(
                "SELECT worker_id FROM evaluations \
                 WHERE campaign_id = ? AND generation = 0 AND idx = ?",
            )
            .bind(clean)
            .bind(idx)
            .fetch_one(&pool)
            .await
            .unwrap()
            .get::<Option<i64>, _>("worker_id")
        }
    };
    assert_eq!(
        by(0).await,
        Some(honest),
        "the refused design is simulated again"
    );
    assert_eq!(by(1).await, Some(honest), "the altered row is not reused");
    assert_eq!(by(2).await, None, "a checked row is reused from the cache");

    farm.shutdown();
    let _ = stop.send(());
    let _ = server.await;
}
