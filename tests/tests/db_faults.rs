//! Database faults are weather, end to end: a `flapfarm coordinator` and two workers on
//! a private PostgreSQL server ([`PgServer`]), and three faults in the middle of a
//! campaign. Each campaign ends with exactly the front of an undisturbed in-process run,
//! bit for bit, and one evaluation per job key:
//!
//! 1. every connection of the store terminated (`pg_terminate_backend`), several times;
//! 2. the server restarted (`pg_ctl restart -m fast`, sessions ended as an operator's
//!    restart ends them);
//! 3. the server stopped until a tiny retry budget (1 s) is spent: the campaign fails
//!    for a store error (`failure_kind` "store"), and once the server is back,
//!    `ResumeCampaign` finishes it;
//! 4. the same failure, finished by the next start of the coordinator instead.
//!
//! One test runs the phases in order, in a binary of its own, on a server of its own: a
//! stopped or restarting server disturbs no other test. The server is stopped and
//! removed when the test ends, passed or failed.

use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_tests::campaigns::{expected_evaluations, zdt1};
use flapfarm_tests::farm::{InProcess, run_in_process};
use flapfarm_tests::pgserver::PgServer;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions, Proc, start_worker};
use flapfarm_tests::rpc::{Clients, WatchEnd, wait_until_done, watch_to_end};
use flapfarm_tests::store;
use sqlx::Connection;
use tonic::Code;

const POPULATION: u32 = 24;
const GENERATIONS: u32 = 60;
const CAMPAIGN_TIMEOUT: Duration = Duration::from_secs(600);

fn config() -> String {
    zdt1("weather", 11, POPULATION, GENERATIONS)
}

/// A coordinator on `db` and two workers; the coordinator serves Query as the server's
/// superuser (this test is not about privileges: `allow_privileged_role`).
struct Farm {
    workers: Vec<Proc>,
    coordinator: Coordinator,
    clients: Clients,
    _dir: tempfile::TempDir,
}

impl Farm {
    async fn start(db: &str, retry_budget_s: f64) -> Farm {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("coordinator.toml");
        std::fs::write(&config, "[query]\nallow_privileged_role = true\n").unwrap();
        let mut options = CoordinatorOptions::new(db).lease_timeout_ms(2000);
        options.extra_args = vec![
            "--config".into(),
            config.to_string_lossy().into_owned(),
            "--store-retry-budget-s".into(),
            retry_budget_s.to_string(),
        ];
        let coordinator = Coordinator::start(options).expect("start the coordinator");
        let workers = (0..2)
            .map(|i| start_worker(&coordinator.url(), Some(2), &format!("w{i}")).unwrap())
            .collect();
        let clients = Clients::connect(&coordinator.url()).await.unwrap();
        Farm {
            workers,
            coordinator,
            clients,
            _dir: dir,
        }
    }

    fn logs(&self) -> String {
        let mut s = format!(
            "--- coordinator ---\n{}\n",
            self.coordinator.proc.stderr_tail()
        );
        for w in &self.workers {
            s.push_str(&format!("--- {} ---\n{}\n", w.name(), w.stderr_tail()));
        }
        s
    }

    /// Follow campaign `id` until it has completed generation `g` (or ended).
    async fn until_generation(&mut self, id: i64, g: u32) -> WatchEnd {
        watch_to_end(&mut self.clients, id, CAMPAIGN_TIMEOUT, |p| {
            p.generation < g
        })
        .await
        .unwrap_or_else(|e| panic!("{e}\n{}", self.logs()))
    }

    async fn finished(&mut self, id: i64) -> v1::Campaign {
        let c = wait_until_done(&mut self.clients, id, CAMPAIGN_TIMEOUT)
            .await
            .unwrap_or_else(|e| panic!("{e}\n{}", self.logs()));
        assert_eq!(
            c.status,
            v1::CampaignStatus::Finished as i32,
            "{c:?}\n{}",
            self.logs()
        );
        c
    }
}

/// The campaign's stored front is the baseline's, bit for bit, and every job key has
/// exactly one evaluation.
fn assert_undisturbed(db: &str, id: i64, baseline: &InProcess, logs: &str) {
    let front = store::front(db, id).unwrap();
    assert_eq!(front, baseline.front, "the front differs\n{logs}");
    let counts = store::job_counts(db, id).unwrap();
    assert!(
        counts.exactly_once(expected_evaluations(POPULATION, GENERATIONS)),
        "{counts:?}\n{logs}"
    );
}

/// Terminate every session on database `name` but this one; how many.
async fn terminate_all(admin_url: &str, name: &str) -> i64 {
    let mut c = sqlx::PgConnection::connect(admin_url).await.unwrap();
    sqlx::query_scalar(
        "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity \
         WHERE datname = $1 AND pid <> pg_backend_pid()",
    )
    .bind(name)
    .fetch_one(&mut c)
    .await
    .unwrap()
}

async fn submit(farm: &mut Farm) -> i64 {
    farm.clients.submit(&config()).await.unwrap().campaign_id
}

async fn terminated_connections(pg: &PgServer, baseline: &InProcess) {
    let db = pg.create_database("terminated").unwrap();
    let mut farm = Farm::start(&db, 60.0).await;
    let id = submit(&mut farm).await;
    let mut terminated = 0;
    for g in [2, 8, 14, 20, 26] {
        if let WatchEnd::Ended = farm.until_generation(id, g).await {
            break;
        }
        terminated += terminate_all(&pg.url("postgres"), "terminated").await;
    }
    assert!(terminated > 0, "no session of the store was terminated");
    farm.finished(id).await;
    assert_undisturbed(&db, id, baseline, &farm.logs());
}

async fn restarted_server(pg: &PgServer, baseline: &InProcess) {
    let db = pg.create_database("restarted").unwrap();
    // A budget far above any restart, so a slow one is ridden out too.
    let mut farm = Farm::start(&db, 600.0).await;
    let id = submit(&mut farm).await;
    farm.until_generation(id, 3).await;
    let before = pg.postmaster_pid();
    pg.restart().unwrap();
    assert_ne!(pg.postmaster_pid(), before, "the server was not restarted");
    let during = farm.clients.campaign(id).await.unwrap();
    assert!(
        during.generations_done < GENERATIONS,
        "the campaign ended before the server was back: {during:?}"
    );
    farm.finished(id).await;
    assert_undisturbed(&db, id, baseline, &farm.logs());
}

/// Stop the server under campaign `id` until its 1 s retry budget is spent, then start
/// it again: the campaign is `failed` for the store.
async fn fail_for_the_store(pg: &PgServer, farm: &mut Farm, id: i64) {
    farm.until_generation(id, 3).await;
    pg.stop().unwrap();
    let failed = wait_for_log(&farm.coordinator.proc, "campaign failed", CAMPAIGN_TIMEOUT);
    pg.start_again().unwrap();
    assert!(failed, "the campaign did not fail\n{}", farm.logs());
    let c = wait_until_done(&mut farm.clients, id, CAMPAIGN_TIMEOUT)
        .await
        .unwrap();
    assert_eq!(c.status, v1::CampaignStatus::Failed as i32, "{c:?}");
    assert_eq!(c.failure_kind, "store", "{c:?}");
    assert!(c.error.contains("the store was unavailable"), "{c:?}");
}

async fn budget_spent_then_resumed_at_start(pg: &PgServer, baseline: &InProcess) {
    let db = pg.create_database("restarted_coordinator").unwrap();
    let mut farm = Farm::start(&db, 1.0).await;
    let id = submit(&mut farm).await;
    fail_for_the_store(pg, &mut farm, id).await;
    farm.coordinator.kill().unwrap();
    farm.coordinator = farm.coordinator.restart_same_port().unwrap();
    farm.clients = Clients::connect(&farm.coordinator.url()).await.unwrap();
    farm.finished(id).await;
    assert_undisturbed(&db, id, baseline, &farm.logs());
}

async fn budget_spent_then_resumed(pg: &PgServer, baseline: &InProcess) {
    let db = pg.create_database("resumed").unwrap();
    let mut farm = Farm::start(&db, 1.0).await;
    let id = submit(&mut farm).await;
    fail_for_the_store(pg, &mut farm, id).await;

    let resumed = farm
        .clients
        .campaigns
        .resume_campaign(v1::ResumeCampaignRequest { campaign_id: id })
        .await
        .unwrap_or_else(|s| panic!("ResumeCampaign: {s}\n{}", farm.logs()))
        .into_inner();
    assert_eq!(
        resumed.status,
        v1::CampaignStatus::Running as i32,
        "{resumed:?}"
    );
    assert_eq!(resumed.failure_kind, "", "{resumed:?}");
    farm.finished(id).await;
    assert_undisturbed(&db, id, baseline, &farm.logs());

    // Nothing is left to resume in a finished campaign, or in none at all.
    let again = farm
        .clients
        .campaigns
        .resume_campaign(v1::ResumeCampaignRequest { campaign_id: id })
        .await
        .unwrap_err();
    assert_eq!(again.code(), Code::FailedPrecondition, "{again}");
    let unknown = farm
        .clients
        .campaigns
        .resume_campaign(v1::ResumeCampaignRequest { campaign_id: 999 })
        .await
        .unwrap_err();
    assert_eq!(unknown.code(), Code::NotFound, "{unknown}");
}

/// Wait (up to `timeout`) until `proc`'s stderr has `text`; whether it did.
fn wait_for_log(proc: &Proc, text: &str, timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if proc.stderr_all().contains(text) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn database_faults_mid_campaign_end_with_the_undisturbed_front() {
    let baseline = tokio::task::spawn_blocking(|| run_in_process(&config(), 2))
        .await
        .unwrap()
        .expect("the undisturbed in-process run");
    let pg = PgServer::start().expect("a private PostgreSQL server");
    terminated_connections(&pg, &baseline).await;
    restarted_server(&pg, &baseline).await;
    budget_spent_then_resumed(&pg, &baseline).await;
    budget_spent_then_resumed_at_start(&pg, &baseline).await;
}
