//! Worker loss: the leases of a worker that goes silent (or is SIGKILLed) expire after
//! the coordinator's `--lease-timeout-ms`, go back to the queue and are leased to
//! another worker; the campaign completes with exactly one evaluation per job key.

use std::time::{Duration, Instant};

use flapfarm_proto::PROTOCOL_VERSION;
use flapfarm_proto::v1;
use flapfarm_proto::v1::CampaignStatus;
use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::Farm;
use flapfarm_tests::rpc::{WatchEnd, wait_until_done, watch_to_end};
use flapfarm_tests::store;
use flapfarm_tests::zdt::zdt1;

const LEASE_TIMEOUT_MS: u64 = 1000;
const TIMEOUT: Duration = Duration::from_secs(180);

/// The test leases a whole generation as a worker and then falls silent (what a
/// SIGKILLed worker looks like from the coordinator); a real worker started afterwards
/// gets those jobs once the leases expire.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_workers_leases_expire_and_are_re_leased() {
    let (pop, gens) = (8, 3);
    // Backup leases off: this is about the leases expiring (with them, the real worker
    // would take the ghost's jobs as backups at once).
    let mut farm = Farm::start_with_args(
        0,
        None,
        Some(LEASE_TIMEOUT_MS),
        &["--backup-leases", "false"],
    )
    .expect("coordinator");
    let mut clients = farm.clients().await.expect("connect");
    let campaign = clients
        .submit(&campaigns::zdt1("worker-loss-silent", 5, pop, gens))
        .await
        .expect("submit");
    let id = campaign.campaign_id;
    let ghost = clients
        .workers
        .register(v1::RegisterRequest {
            protocol_version: PROTOCOL_VERSION,
            sim_version: campaign.sim_version.clone(),
            capacity: 8,
            hostname: "localhost".into(),
            name: "ghost".into(),
            problems: Vec::new(),
        })
        .await
        .expect("register")
        .into_inner();
    assert!(
        u64::from(ghost.lease_timeout_ms) == LEASE_TIMEOUT_MS,
        "the coordinator announces a lease timeout of {} ms, not the {LEASE_TIMEOUT_MS} it was given",
        ghost.lease_timeout_ms
    );
    let leased = clients
        .workers
        .lease(v1::LeaseRequest {
            worker_id: ghost.worker_id,
            max_jobs: 100,
            wait_ms: 10_000,
        })
        .await
        .expect("lease")
        .into_inner();
    assert_eq!(
        leased.jobs.len(),
        pop as usize,
        "the ghost should hold generation 0"
    );
    let leased_at = Instant::now();

    // A real worker: it finds nothing to do until the ghost's leases expire.
    farm.add_worker(Some(1)).expect("worker");
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    let c = wait_until_done(&mut clients, id, TIMEOUT)
        .await
        .expect("done");
    assert_eq!(
        c.status,
        CampaignStatus::Finished as i32,
        "{c:?}\n{}",
        farm.logs()
    );
    assert!(
        leased_at.elapsed() >= Duration::from_millis(LEASE_TIMEOUT_MS),
        "finished before the ghost's leases could have expired"
    );
    let counts = farm.counts(id).expect("counts");
    assert!(
        counts.exactly_once(expected_evaluations(pop, gens)),
        "{counts:?}"
    );

    // Every job the ghost held was evaluated by the real worker, on a later attempt.
    for job in &leased.jobs {
        let k = job.key.expect("key");
        let rows = store::query(
            &farm.db,
            &format!(
                "SELECT worker_id, attempt FROM evaluations WHERE campaign_id = {} \
                 AND generation = {} AND idx = {}",
                k.campaign_id, k.generation, k.index
            ),
        )
        .expect("row");
        assert_eq!(rows.len(), 1, "{k:?}");
        assert_ne!(
            rows[0]["worker_id"], ghost.worker_id,
            "{k:?} stored for the ghost"
        );
        let attempt = rows[0]["attempt"].as_u64().unwrap_or(0);
        assert!(
            attempt > u64::from(job.attempt),
            "{k:?}: stored attempt {attempt}, the ghost had {}",
            job.attempt
        );
    }

    // The ghost comes back with its old results: refused (its session and leases are
    // gone; nothing it says now is stored).
    let late: Vec<v1::JobResult> = leased
        .jobs
        .iter()
        .map(|j| {
            let x = match &j.task {
                Some(v1::job::Task::TestProblem(t)) => t.x.clone(),
                _ => Vec::new(),
            };
            v1::JobResult {
                key: j.key,
                attempt: j.attempt,
                wall_time_ms: 0.0,
                outcome: Some(v1::job_result::Outcome::Objectives(v1::Objectives {
                    values: zdt1(&x).map(|f| f.to_vec()).unwrap_or_default(),
                })),
            }
        })
        .collect();
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: ghost.worker_id,
            results: late,
        })
        .await;
    match r {
        Ok(r) => assert_eq!(
            r.into_inner().accepted,
            0,
            "a late, expired report was accepted"
        ),
        Err(s) => assert_eq!(s.code(), tonic::Code::NotFound, "{s:?}"),
    }
    let after = farm.counts(id).expect("counts");
    assert_eq!(after, counts, "the late report changed the store");
}

/// A real worker process is SIGKILLed while it simulates wings; the campaign completes
/// on the other worker, nothing lost, nothing doubled, and at least one job was
/// re-leased (stored with attempt ≥ 2).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sigkilled_worker_loses_its_leases_and_the_campaign_completes() {
    let (pop, gens) = (8, 3);
    // Forty times the paper's cycles (~75 ms a simulation): far longer than the 20 ms
    // report flush these workers are given, so w0's first stored result comes from a
    // flush while it still works through its lease, not from the report it sends once
    // every leased job is done (when it holds nothing to lose). At ten times (~18 ms
    // since the fused multiply-adds) the two were close, and a third of the runs killed
    // an idle w0; with the default 100 ms flush the first report was often that last one.
    let config = campaigns::paper_slow("worker-loss-kill", pop, gens, 40).expect("config");
    // Backup leases off: this is about a lost lease returning to the queue. With them,
    // the job w0 held when killed may have been only a backup of w1's (w1's primary
    // result then stands, attempt 1) and nothing needs re-leasing; the determinism
    // tests kill workers with backups on and check exactly one evaluation per key.
    let mut farm = Farm::start_with_all_args(
        2,
        Some(1),
        Some(LEASE_TIMEOUT_MS),
        &["--backup-leases", "false"],
        &["--report-flush-ms", "20"],
    )
    .expect("farm");
    let mut clients = farm.clients().await.expect("connect");
    let id = clients.submit(&config).await.expect("submit").campaign_id;

    // Kill w0 once it has stored an evaluation and generation 0 is still in progress.
    let deadline = Instant::now() + TIMEOUT;
    loop {
        let n = store::scalar(
            &farm.db,
            &format!(
                "SELECT COUNT(*) FROM evaluations e JOIN workers w ON w.worker_id = e.worker_id \
                 WHERE e.campaign_id = {id} AND w.name LIKE '%w0%'"
            ),
        )
        .unwrap_or(0);
        if n >= 1 {
            farm.workers[0].kill().expect("SIGKILL w0");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "w0 never stored anything\n{}",
            farm.logs()
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let done_at_kill = farm.counts(id).expect("counts").generations_done;
    assert!(
        done_at_kill < i64::from(gens),
        "killed after the campaign finished"
    );

    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    let c = wait_until_done(&mut clients, id, TIMEOUT)
        .await
        .expect("done");
    assert_eq!(
        c.status,
        CampaignStatus::Finished as i32,
        "{c:?}\n{}",
        farm.logs()
    );
    let counts = farm.counts(id).expect("counts");
    assert_eq!(
        counts.individuals,
        expected_evaluations(pop, gens),
        "{counts:?}"
    );
    assert_eq!(counts.evaluations, counts.individuals, "{counts:?}");
    assert_eq!(counts.distinct_keys, counts.individuals, "{counts:?}");
    assert_eq!((counts.missing, counts.orphans), (0, 0), "{counts:?}");
    let retried = store::scalar(
        &farm.db,
        &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND attempt >= 2"),
    )
    .expect("retried");
    assert!(
        retried >= 1,
        "no job was re-leased after w0 was killed mid-simulation\n{}",
        farm.logs()
    );
}
