//! The farm over real gRPC on 127.0.0.1:0, with small workers written in the test
//! (register, lease, evaluate ZDT1, report): a campaign on the farm ends with the same
//! front, bit for bit, as the in-process runner; a restarted coordinator resumes it; a
//! silent worker's leases go to another worker; bad requests get clear statuses and
//! store nothing.

use std::time::Duration;

use coordinator::campaign::{RunOptions, run_campaign};
use coordinator::farm::server::{ServerConfig, serve};
use coordinator::farm::{Farm, FarmConfig, LeaseConfig};
use flapfarm_proto::v1;
use flapfarm_proto::v1::campaign_service_client::CampaignServiceClient;
use flapfarm_proto::v1::query_service_client::QueryServiceClient;
use flapfarm_proto::v1::worker_service_client::WorkerServiceClient;
use store::Store;
use tokio::sync::watch;
use tonic::Code;
use tonic::transport::Channel;

const CONFIG: &str = r#"
name = "farm-zdt1"
seed = 7

[problem]
type = "test"
name = "zdt1"

[nsga]
population_size = 24
generations = 10
"#;

struct Coordinator {
    url: String,
    farm: Farm,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    server: tokio::task::JoinHandle<coordinator::Result<()>>,
}

impl Coordinator {
    async fn start(db: &str, lease_ms: u64) -> Coordinator {
        Coordinator::start_with(db, lease_ms, true).await
    }

    async fn start_with(db: &str, lease_ms: u64, backup_leases: bool) -> Coordinator {
        let store = Store::open(db).await.unwrap();
        let query = Store::open_read_only(db).await.unwrap();
        let farm = Farm::start(
            store,
            FarmConfig {
                queue: LeaseConfig {
                    lease_timeout: Duration::from_millis(lease_ms),
                    backup_leases,
                    ..LeaseConfig::default()
                },
                resume: true,
                ..FarmConfig::default()
            },
        )
        .await
        .unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("http://{}", listener.local_addr().unwrap());
        let (stop, rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(serve(
            farm.clone(),
            query,
            listener,
            ServerConfig {
                max_message_bytes: 1024 * 1024,
                ..ServerConfig::default()
            },
            async move {
                let _ = rx.await;
            },
        ));
        Coordinator {
            url,
            farm,
            stop: Some(stop),
            server,
        }
    }

    async fn stop(mut self) {
        self.farm.shutdown();
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        let _ = self.server.await;
    }
}

async fn channel(url: &str) -> Channel {
    flapfarm_tests::rpc::connect(url, Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"))
}

fn register_request(name: &str) -> v1::RegisterRequest {
    flapfarm_tests::load::register_request(name, wing::sim::SIM_VERSION)
}

/// A worker: lease, evaluate, report until `stop` says so; re-registers when the
/// coordinator forgets it.
async fn worker(url: String, name: String, mut stop: watch::Receiver<bool>) -> u64 {
    let mut done = 0u64;
    'outer: loop {
        if *stop.borrow() {
            return done;
        }
        let Ok(ch) = Channel::from_shared(url.clone()).unwrap().connect().await else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        let mut c = WorkerServiceClient::new(ch);
        let Ok(reg) = c.register(register_request(&name)).await else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        let id = reg.into_inner().worker_id;
        loop {
            if *stop.borrow() {
                let _ = c.drain(v1::DrainRequest { worker_id: id }).await;
                return done;
            }
            let lease = tokio::select! {
                r = c.lease(v1::LeaseRequest { worker_id: id, max_jobs: 50, wait_ms: 100 }) => r,
                _ = stop.changed() => continue,
            };
            let Ok(lease) = lease else {
                continue 'outer;
            };
            let jobs = lease.into_inner().jobs;
            if jobs.is_empty() {
                continue;
            }
            let results: Vec<v1::JobResult> =
                jobs.iter().map(flapfarm_tests::load::evaluate).collect();
            match c
                .report(v1::ReportRequest {
                    worker_id: id,
                    results,
                })
                .await
            {
                Ok(r) => done += u64::from(r.into_inner().accepted),
                Err(_) => continue 'outer,
            }
        }
    }
}

fn temp_db(dir: &tempfile::TempDir, name: &str) -> String {
    dir.path().join(name).to_string_lossy().into_owned()
}

async fn in_process_front(dir: &tempfile::TempDir) -> Vec<(u32, u32, Vec<u64>, Vec<u64>)> {
    let store = Store::open(&temp_db(dir, "inproc.db")).await.unwrap();
    let s = run_campaign(&store, CONFIG, &RunOptions::default(), |_| {})
        .await
        .unwrap();
    let mut v: Vec<_> = s
        .front
        .iter()
        .map(|e| {
            (
                e.member.generation,
                e.member.index,
                e.individual.genes.iter().map(|g| g.to_bits()).collect(),
                e.individual
                    .objectives
                    .iter()
                    .flatten()
                    .map(|g| g.to_bits())
                    .collect(),
            )
        })
        .collect();
    v.sort();
    v
}

async fn farm_front(url: &str, id: i64) -> Vec<(u32, u32, Vec<u64>, Vec<u64>)> {
    let mut c = CampaignServiceClient::new(channel(url).await);
    let f = c
        .get_front(v1::GetFrontRequest {
            campaign_id: id,
            generation: None,
        })
        .await
        .unwrap()
        .into_inner();
    let mut v: Vec<_> = f
        .members
        .iter()
        .map(|m| {
            (
                m.generation,
                m.index,
                m.genes.iter().map(|g| g.to_bits()).collect(),
                m.objectives.iter().map(|g| g.to_bits()).collect(),
            )
        })
        .collect();
    v.sort();
    v
}

async fn count(url: &str, sql: &str) -> i64 {
    let mut q = QueryServiceClient::new(channel(url).await);
    let r = q
        .query(v1::QueryRequest {
            sql: sql.into(),
            max_rows: 0,
        })
        .await
        .unwrap()
        .into_inner();
    match r.rows[0].values[0].kind {
        Some(v1::value::Kind::Integer(n)) => n,
        ref other => panic!("not a count: {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn farm_gives_the_in_process_front_and_one_evaluation_per_job() {
    let dir = tempfile::tempdir().unwrap();
    let expected = in_process_front(&dir).await;

    let coord = Coordinator::start(&temp_db(&dir, "farm.db"), 2000).await;
    let (stop_tx, stop) = watch::channel(false);
    let workers: Vec<_> = (0..2)
        .map(|i| tokio::spawn(worker(coord.url.clone(), format!("w{i}"), stop.clone())))
        .collect();
    let mut c = CampaignServiceClient::new(channel(&coord.url).await);
    let campaign = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.into(),
        })
        .await
        .unwrap()
        .into_inner();
    let mut watch = c
        .watch_campaign(v1::WatchCampaignRequest {
            campaign_id: campaign.campaign_id,
        })
        .await
        .unwrap()
        .into_inner();
    let mut generations = Vec::new();
    while let Some(p) = watch.message().await.unwrap() {
        generations.push(p.generation);
    }
    assert_eq!(generations.last(), Some(&9), "watched {generations:?}");
    let got = c
        .get_campaign(v1::GetCampaignRequest {
            campaign_id: campaign.campaign_id,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got.status(), v1::CampaignStatus::Finished);
    assert_eq!(got.generations_done, 10);
    assert_eq!(got.evaluations, 240);

    assert_eq!(farm_front(&coord.url, campaign.campaign_id).await, expected);
    let id = campaign.campaign_id;
    assert_eq!(
        count(
            &coord.url,
            &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND status = 'ok'")
        )
        .await,
        240
    );
    assert_eq!(
        count(&coord.url, &format!("SELECT COUNT(*) FROM individuals i LEFT JOIN evaluations e ON e.campaign_id = i.campaign_id AND e.generation = i.generation AND e.idx = i.idx WHERE i.campaign_id = {id} AND e.idx IS NULL")).await,
        0,
        "every individual has its evaluation"
    );
    stop_tx.send(true).unwrap();
    let mut total = 0;
    for w in workers {
        total += w.await.unwrap();
    }
    // Clones of parents come from the cache, not from a worker.
    let cached = count(
        &coord.url,
        &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND worker_id IS NULL"),
    )
    .await;
    assert_eq!(total as i64 + cached, 240);

    // The same design under the same simulator is evaluated once: the same campaign
    // under another name comes entirely from the cache, with no worker running.
    let again = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.replace("farm-zdt1", "farm-zdt1-again"),
        })
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    let mut watch = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: again })
        .await
        .unwrap()
        .into_inner();
    while watch.message().await.unwrap().is_some() {}
    assert_eq!(farm_front(&coord.url, again).await, expected);
    assert_eq!(
        count(
            &coord.url,
            &format!(
                "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {again} AND worker_id IS NULL"
            )
        )
        .await,
        240,
        "every evaluation of the second campaign is a cache hit"
    );
    coord.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_coordinator_resumes_the_campaign_to_the_same_front() {
    let dir = tempfile::tempdir().unwrap();
    let expected = in_process_front(&dir).await;
    let db = temp_db(&dir, "farm.db");

    let coord = Coordinator::start(&db, 2000).await;
    let (stop_tx, stop) = watch::channel(false);
    let w = tokio::spawn(worker(coord.url.clone(), "w".into(), stop.clone()));
    let mut c = CampaignServiceClient::new(channel(&coord.url).await);
    let id = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.into(),
        })
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    let mut watch = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
        .await
        .unwrap()
        .into_inner();
    while let Some(p) = watch.message().await.unwrap() {
        if p.generation >= 3 {
            break;
        }
    }
    // The coordinator goes away mid-campaign; the worker keeps trying.
    stop_tx.send(true).unwrap();
    w.await.unwrap();
    coord.stop().await;

    let coord = Coordinator::start(&db, 2000).await;
    let (stop_tx, stop) = watch::channel(false);
    let w = tokio::spawn(worker(coord.url.clone(), "w".into(), stop.clone()));
    let mut c = CampaignServiceClient::new(channel(&coord.url).await);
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
    assert_eq!(got.status(), v1::CampaignStatus::Finished);
    assert_eq!(farm_front(&coord.url, id).await, expected);
    assert_eq!(
        count(
            &coord.url,
            &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id}")
        )
        .await,
        240
    );
    stop_tx.send(true).unwrap();
    w.await.unwrap();
    coord.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_workers_leases_go_to_another_worker() {
    let dir = tempfile::tempdir().unwrap();
    // Backup leases off: this is about the lease expiring (with them, the idle live
    // worker takes the silent worker's jobs as backups at once, and the silent one's
    // late report is a duplicate instead; the queue's unit tests cover that).
    let coord = Coordinator::start_with(&temp_db(&dir, "farm.db"), 300, false).await;
    let mut c = CampaignServiceClient::new(channel(&coord.url).await);
    let id = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.into(),
        })
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    // A worker that leases the whole first generation and is never heard of again.
    let mut silent = WorkerServiceClient::new(channel(&coord.url).await);
    let sid = silent
        .register(register_request("silent"))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    let taken = silent
        .lease(v1::LeaseRequest {
            worker_id: sid,
            max_jobs: 1000,
            wait_ms: 2000,
        })
        .await
        .unwrap()
        .into_inner()
        .jobs;
    assert_eq!(taken.len(), 24);
    let (stop_tx, stop) = watch::channel(false);
    let w = tokio::spawn(worker(coord.url.clone(), "live".into(), stop.clone()));
    let mut watch = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
        .await
        .unwrap()
        .into_inner();
    while watch.message().await.unwrap().is_some() {}
    assert_eq!(
        count(&coord.url, &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND generation = 0 AND attempt = 2")).await,
        24,
        "the first generation was evaluated on the second attempt"
    );
    // The silent worker's late report is refused (it lost the session) and stores nothing.
    let late = silent
        .report(v1::ReportRequest {
            worker_id: sid,
            results: taken.iter().map(flapfarm_tests::load::evaluate).collect(),
        })
        .await
        .unwrap_err();
    assert_eq!(late.code(), Code::NotFound, "{late:?}");
    stop_tx.send(true).unwrap();
    w.await.unwrap();
    coord.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_get_clear_statuses_and_store_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coordinator::start(&temp_db(&dir, "farm.db"), 5000).await;
    let ch = channel(&coord.url).await;
    let mut w = WorkerServiceClient::new(ch.clone());
    let mut c = CampaignServiceClient::new(ch.clone());
    let mut q = QueryServiceClient::new(ch.clone());

    let mut wrong = register_request("old");
    wrong.protocol_version = 99;
    let e = w.register(wrong).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(
        e.message().contains("protocol version 99"),
        "{}",
        e.message()
    );
    let mut zero = register_request("zero");
    zero.capacity = 0;
    assert_eq!(
        w.register(zero).await.unwrap_err().code(),
        Code::InvalidArgument
    );
    let e = w
        .lease(v1::LeaseRequest {
            worker_id: 12345,
            max_jobs: 1,
            wait_ms: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert_eq!(
        w.heartbeat(v1::HeartbeatRequest { worker_id: 12345 })
            .await
            .unwrap_err()
            .code(),
        Code::NotFound
    );
    let id = w
        .register(register_request("ok"))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    let e = w
        .lease(v1::LeaseRequest {
            worker_id: id,
            max_jobs: 0,
            wait_ms: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("max_jobs"), "{}", e.message());

    // A campaign with results for it that were never leased.
    let cid = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.into(),
        })
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    // Job 0 is leased to this worker; job 3 is not.
    let jobs = w
        .lease(v1::LeaseRequest {
            worker_id: id,
            max_jobs: 1,
            wait_ms: 1000,
        })
        .await
        .unwrap()
        .into_inner()
        .jobs;
    assert_eq!(jobs.len(), 1);
    let forged = v1::JobResult {
        key: Some(v1::JobKey {
            campaign_id: cid,
            generation: 0,
            index: 3,
        }),
        attempt: 1,
        wall_time_ms: 1.0,
        outcome: Some(v1::job_result::Outcome::Objectives(v1::Objectives {
            values: vec![0.0, 0.0],
        })),
    };
    let r = w
        .report(v1::ReportRequest {
            worker_id: id,
            results: vec![forged.clone()],
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((r.accepted, r.duplicates, r.rejected.len()), (0, 0, 1));
    assert!(r.rejected[0].contains("not leased"), "{:?}", r.rejected);
    let mut keyless = forged.clone();
    keyless.key = None;
    let e = w
        .report(v1::ReportRequest {
            worker_id: id,
            results: vec![forged, keyless],
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("results[1].key"), "{}", e.message());
    // A result of the wrong shape for its campaign (3 objectives for ZDT1).
    let mut bad = flapfarm_tests::load::evaluate(&jobs[0]);
    bad.outcome = Some(v1::job_result::Outcome::Objectives(v1::Objectives {
        values: vec![0.0, 0.0, 0.0],
    }));
    let r = w
        .report(v1::ReportRequest {
            worker_id: id,
            results: vec![bad],
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.accepted, 0);
    assert!(r.rejected[0].contains("objective"), "{:?}", r.rejected);
    // An oversized request is refused by the transport; the server keeps serving.
    let huge = v1::ReportRequest {
        worker_id: id,
        results: vec![v1::JobResult {
            key: jobs[0].key,
            attempt: 1,
            wall_time_ms: 0.0,
            outcome: Some(v1::job_result::Outcome::Failure(
                "x".repeat(2 * 1024 * 1024),
            )),
        }],
    };
    let e = w.report(huge).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("Report") && e.message().contains("max_message_mib"),
        "{e:?}"
    );
    assert_eq!(
        count(
            &coord.url,
            &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {cid}")
        )
        .await,
        0,
        "nothing was stored"
    );

    // Campaign service.
    assert_eq!(
        c.get_campaign(v1::GetCampaignRequest { campaign_id: 999 })
            .await
            .unwrap_err()
            .code(),
        Code::NotFound
    );
    assert_eq!(
        c.watch_campaign(v1::WatchCampaignRequest { campaign_id: 999 })
            .await
            .unwrap_err()
            .code(),
        Code::NotFound
    );
    let e = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.replace("population_size = 24", "population_size = 1"),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("population_size"), "{}", e.message());
    let e = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: format!("{CONFIG}\nbogus = 1\n"),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("bogus"), "{}", e.message());
    let cancelled = c
        .cancel_campaign(v1::CancelCampaignRequest { campaign_id: cid })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cancelled.status(), v1::CampaignStatus::Cancelled);
    assert_eq!(
        c.cancel_campaign(v1::CancelCampaignRequest { campaign_id: cid })
            .await
            .unwrap_err()
            .code(),
        Code::FailedPrecondition
    );

    // Query service: read-only.
    let e = q
        .query(v1::QueryRequest {
            sql: "DELETE FROM campaigns".into(),
            max_rows: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    let e = q
        .query(v1::QueryRequest {
            sql: "SELEKT 1".into(),
            max_rows: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert_eq!(
        count(&coord.url, "SELECT COUNT(*) FROM campaigns").await,
        1,
        "nothing was deleted"
    );

    // Health stays SERVING.
    let mut h = tonic_health::pb::health_client::HealthClient::new(ch);
    let s = h
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        s.status(),
        tonic_health::pb::health_check_response::ServingStatus::Serving
    );
    coord.stop().await;
}

// ---- the Work stream -------------------------------------------------------------

type Outbox = tokio::sync::mpsc::Sender<v1::WorkerMessage>;
type Inbox = tonic::Streaming<v1::CoordinatorMessage>;

fn say(m: v1::worker_message::Message) -> v1::WorkerMessage {
    v1::WorkerMessage { message: Some(m) }
}

/// Open a `Work` stream for worker `id`, granting `credit`, still holding `held`.
async fn open_stream(
    url: &str,
    id: i64,
    credit: u32,
    held: Vec<v1::JobKey>,
) -> Result<(Outbox, Inbox), tonic::Status> {
    use v1::worker_message::Message as Out;
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    tx.send(say(Out::Open(v1::WorkOpen {
        worker_id: id,
        credit,
        held,
    })))
    .await
    .unwrap();
    let mut c = WorkerServiceClient::new(channel(url).await);
    let answers = c
        .work(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await?
        .into_inner();
    Ok((tx, answers))
}

/// The next message of a kind `pick` accepts, skipping the rest (the stream's news).
async fn next<T>(
    rx: &mut Inbox,
    pick: impl Fn(v1::coordinator_message::Message) -> Option<T>,
) -> Result<Option<T>, tonic::Status> {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(30), rx.message())
            .await
            .expect("the coordinator answers within 30 s")?;
        let Some(m) = m else { return Ok(None) };
        if let Some(t) = m.message.and_then(&pick) {
            return Ok(Some(t));
        }
    }
}

fn jobs_of(m: v1::coordinator_message::Message) -> Option<Vec<v1::Job>> {
    match m {
        v1::coordinator_message::Message::Jobs(b) => Some(b.jobs),
        _ => None,
    }
}

fn ack_of(m: v1::coordinator_message::Message) -> Option<v1::ResultAck> {
    match m {
        v1::coordinator_message::Message::Ack(a) => Some(a),
        _ => None,
    }
}

/// Poll `cond` on the farm's counters until it holds (bounded, so a bug fails the test).
async fn until_stats(
    farm: &Farm,
    what: &str,
    cond: impl Fn(&coordinator::farm::FarmStats) -> bool,
) {
    for _ in 0..3000 {
        if cond(&farm.stats()) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("timed out waiting for {what}: {:?}", farm.stats());
}

/// A worker on the `Work` stream: evaluates what is pushed, reports each batch and
/// grants its credit back; drains when `stop` says so.
async fn stream_worker(url: String, name: String, mut stop: watch::Receiver<bool>) -> u64 {
    use v1::coordinator_message::Message as In;
    use v1::worker_message::Message as Out;
    let mut done = 0u64;
    'outer: loop {
        if *stop.borrow() {
            return done;
        }
        let Ok(ch) = Channel::from_shared(url.clone()).unwrap().connect().await else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        let Ok(reg) = WorkerServiceClient::new(ch)
            .register(register_request(&name))
            .await
        else {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        };
        let id = reg.into_inner().worker_id;
        let Ok((tx, mut rx)) = open_stream(&url, id, 50, Vec::new()).await else {
            continue;
        };
        let mut seq = 0;
        loop {
            let m = tokio::select! {
                m = rx.message() => m,
                _ = stop.changed() => {
                    let _ = tx.send(say(Out::Drain(true))).await;
                    while let Ok(Some(m)) = rx.message().await {
                        if let Some(In::Ack(a)) = m.message {
                            done += u64::from(a.accepted);
                        }
                    }
                    return done;
                }
            };
            let Ok(Some(m)) = m else { continue 'outer };
            match m.message {
                Some(In::Jobs(b)) => {
                    seq += 1;
                    let n = u32::try_from(b.jobs.len()).unwrap();
                    let results = b.jobs.iter().map(flapfarm_tests::load::evaluate).collect();
                    let batch = v1::ResultBatch { seq, results };
                    if tx.send(say(Out::Results(batch))).await.is_err()
                        || tx.send(say(Out::Credit(n))).await.is_err()
                    {
                        continue 'outer;
                    }
                }
                Some(In::Ack(a)) => done += u64::from(a.accepted),
                _ => {}
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_workers_give_the_in_process_front() {
    let dir = tempfile::tempdir().unwrap();
    let expected = in_process_front(&dir).await;
    let coord = Coordinator::start(&temp_db(&dir, "farm.db"), 2000).await;
    let (stop_tx, stop) = watch::channel(false);
    let workers: Vec<_> = (0..2)
        .map(|i| {
            tokio::spawn(stream_worker(
                coord.url.clone(),
                format!("s{i}"),
                stop.clone(),
            ))
        })
        .collect();
    let mut c = CampaignServiceClient::new(channel(&coord.url).await);
    let id = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: CONFIG.into(),
        })
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    let mut watch = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
        .await
        .unwrap()
        .into_inner();
    while watch.message().await.unwrap().is_some() {}
    assert_eq!(farm_front(&coord.url, id).await, expected);
    stop_tx.send(true).unwrap();
    let mut total = 0;
    for w in workers {
        total += w.await.unwrap();
    }
    let stored = count(
        &coord.url,
        &format!(
            "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND worker_id IS NOT NULL"
        ),
    )
    .await;
    assert_eq!(
        total as i64, stored,
        "every acknowledged result is stored, once"
    );
    assert_eq!(coord.farm.stats().workers, 0, "both workers drained");
    coord.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_pushes_up_to_its_credit_and_a_new_one_resumes_what_was_held() {
    use v1::worker_message::Message as Out;
    let dir = tempfile::tempdir().unwrap();
    let coord = Coordinator::start_with(&temp_db(&dir, "farm.db"), 60_000, false).await;
    let mut c = CampaignServiceClient::new(channel(&coord.url).await);
    c.submit_campaign(v1::SubmitCampaignRequest {
        config_toml: CONFIG.into(),
    })
    .await
    .unwrap();
    until_stats(&coord.farm, "the first generation queued", |s| {
        s.pending == 24
    })
    .await;
    let mut w = WorkerServiceClient::new(channel(&coord.url).await);
    let id = w
        .register(register_request("streamer"))
        .await
        .unwrap()
        .into_inner()
        .worker_id;

    // Ten jobs of credit: ten jobs pushed, the rest stay queued.
    let (tx, mut rx) = open_stream(&coord.url, id, 10, Vec::new()).await.unwrap();
    let mut got = Vec::new();
    while got.len() < 10 {
        got.extend(next(&mut rx, jobs_of).await.unwrap().expect("jobs"));
    }
    assert_eq!(got.len(), 10);
    until_stats(&coord.farm, "ten leased", |s| {
        s.leased == 10 && s.pending == 14
    })
    .await;

    // The stream breaks; a new one holds four of them: the other six are queued again.
    drop((tx, rx));
    let held: Vec<v1::JobKey> = got[..4].iter().map(|j| j.key.unwrap()).collect();
    let (tx, mut rx) = open_stream(&coord.url, id, 0, held).await.unwrap();
    until_stats(&coord.farm, "six returned", |s| {
        s.leased == 4 && s.pending == 20
    })
    .await;
    let results = got[..4]
        .iter()
        .map(flapfarm_tests::load::evaluate)
        .collect();
    tx.send(say(Out::Results(v1::ResultBatch { seq: 7, results })))
        .await
        .unwrap();
    let ack = next(&mut rx, ack_of).await.unwrap().expect("an ack");
    assert_eq!(
        (ack.seq, ack.accepted, ack.duplicates),
        (7, 4, 0),
        "{ack:?}"
    );
    assert!(ack.rejected.is_empty(), "{ack:?}");
    // A job it no longer holds is refused, and the same four again are duplicates.
    let mut again: Vec<v1::JobResult> = got[..5]
        .iter()
        .map(flapfarm_tests::load::evaluate)
        .collect();
    again.rotate_left(4);
    tx.send(say(Out::Results(v1::ResultBatch {
        seq: 8,
        results: again,
    })))
    .await
    .unwrap();
    let ack = next(&mut rx, ack_of).await.unwrap().expect("an ack");
    assert_eq!(
        (ack.seq, ack.accepted, ack.duplicates, ack.rejected.len()),
        (8, 0, 4, 1),
        "{ack:?}"
    );

    // Only the newest stream pushes: the older one, given credit, ends instead. (The
    // newer one's first job shows its open was taken.)
    let (newer_tx, mut newer_rx) = open_stream(&coord.url, id, 1, Vec::new()).await.unwrap();
    let pushed = next(&mut newer_rx, jobs_of).await.unwrap().expect("a job");
    assert_eq!(pushed.len(), 1);
    tx.send(say(Out::Credit(5))).await.unwrap();
    assert!(
        next(&mut rx, jobs_of).await.unwrap().is_none(),
        "a superseded stream pushes nothing and ends"
    );
    until_stats(&coord.farm, "one leased", |s| s.leased == 1).await;
    drop(newer_tx);
    coord.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_streams_get_clear_statuses() {
    use v1::worker_message::Message as Out;
    let dir = tempfile::tempdir().unwrap();
    let coord = Coordinator::start(&temp_db(&dir, "farm.db"), 5000).await;
    let status = |r: Result<Option<Vec<v1::Job>>, tonic::Status>| r.expect_err("refused");

    let unknown = open_stream(&coord.url, 4242, 1, Vec::new()).await;
    let s = match unknown {
        Err(s) => s,
        Ok((_tx, mut rx)) => status(next(&mut rx, jobs_of).await),
    };
    assert_eq!(s.code(), Code::NotFound, "{s:?}");
    assert!(s.message().contains("4242"), "{s:?}");

    let mut w = WorkerServiceClient::new(channel(&coord.url).await);
    let id = w
        .register(register_request("bad"))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    for (what, m) in [
        (
            "open twice",
            Out::Open(v1::WorkOpen {
                worker_id: id,
                credit: 0,
                held: Vec::new(),
            }),
        ),
        ("credit beyond the bound", Out::Credit(u32::MAX)),
    ] {
        let (tx, mut rx) = open_stream(&coord.url, id, 0, Vec::new()).await.unwrap();
        tx.send(say(m)).await.unwrap();
        let s = status(next(&mut rx, jobs_of).await);
        assert_eq!(s.code(), Code::InvalidArgument, "{what}: {s:?}");
    }
    // A stream that does not begin with `open`.
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(say(Out::Credit(3))).await.unwrap();
    let mut c = WorkerServiceClient::new(channel(&coord.url).await);
    let s = match c
        .work(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
    {
        Err(s) => s,
        Ok(r) => status(next(&mut r.into_inner(), jobs_of).await),
    };
    assert_eq!(s.code(), Code::InvalidArgument, "{s:?}");
    assert!(s.message().contains("open"), "{s:?}");
    coord.stop().await;
}
