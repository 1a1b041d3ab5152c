//! Determinism end to end (issue #5's main bar): a seeded campaign gives the same final
//! front, bit for bit, however it is evaluated — in-process, by 1 worker, by 3 workers,
//! by 3 workers one of which is SIGKILLed mid-run, and with the coordinator SIGKILLed
//! mid-run and restarted on the same port and store while the workers keep running —
//! and in every case the store holds exactly one `ok` evaluation per job key, none
//! missing, none doubled.
//!
//! The reference is the in-process run (`flapfarm run --in-process`: same driver, no
//! farm). Every farm case compares three things: `GetFront` over gRPC, the front the
//! store holds, and the reference.

use std::sync::OnceLock;
use std::time::Duration;

use flapfarm_proto::v1::CampaignStatus;
use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::{Farm, InProcess, run_in_process};
use flapfarm_tests::rpc::{FrontBits, WatchEnd, wait_until_done, watch_to_end};

const POP: u32 = 40;
const GENS: u32 = 25;
const SEED: u64 = 7;
/// Short, so leases a killed worker held come back quickly.
const LEASE_TIMEOUT_MS: u64 = 1500;
const TIMEOUT: Duration = Duration::from_secs(180);

fn zdt1_config() -> String {
    campaigns::zdt1("e2e-determinism-zdt1", SEED, POP, GENS)
}

/// The in-process run of the ZDT1 campaign, computed once per test binary.
fn reference() -> &'static InProcess {
    static REF: OnceLock<InProcess> = OnceLock::new();
    REF.get_or_init(|| run_in_process(&zdt1_config(), 2).expect("in-process reference run"))
}

/// Check a finished farm campaign against the reference: status, counts, fronts.
async fn check_against(farm: &Farm, id: i64, reference: &InProcess, expected: i64, case: &str) {
    let mut clients = farm.clients().await.expect("connect");
    let campaign = wait_until_done(&mut clients, id, TIMEOUT)
        .await
        .unwrap_or_else(|e| panic!("{case}: {e}\n{}", farm.logs()));
    assert_eq!(
        campaign.status,
        CampaignStatus::Finished as i32,
        "{case}: campaign ended {campaign:?}\n{}",
        farm.logs()
    );
    let counts = farm.counts(id).expect("counts");
    assert!(
        counts.exactly_once(expected),
        "{case}: the store must hold exactly one ok evaluation per job key \
         ({expected} of them): {counts:?}"
    );
    assert_eq!(
        counts.generations_done,
        i64::from(GENS),
        "{case}: {counts:?}"
    );
    assert_eq!(
        reference.counts, counts,
        "{case}: farm and in-process stores count differently"
    );

    let rpc_front = FrontBits::from(&clients.front(id).await.expect("GetFront"));
    let stored_front = farm.stored_front(id).expect("stored front");
    assert!(!rpc_front.is_empty(), "{case}: empty front");
    assert_eq!(
        rpc_front, stored_front,
        "{case}: GetFront differs from the stored front"
    );
    assert_eq!(
        stored_front, reference.front,
        "{case}: the farm's front differs from the in-process one"
    );
}

#[test]
fn the_in_process_reference_is_complete() {
    let r = reference();
    assert!(
        r.counts.exactly_once(expected_evaluations(POP, GENS)),
        "{:?}",
        r.counts
    );
    assert_eq!(r.counts.generations_done, i64::from(GENS));
    assert!(!r.front.is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_worker_gives_the_reference_front() {
    let reference = reference();
    let farm = Farm::start(1, None, Some(LEASE_TIMEOUT_MS)).expect("farm");
    let mut clients = farm.clients().await.expect("connect");
    let id = clients
        .submit(&zdt1_config())
        .await
        .expect("submit")
        .campaign_id;
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    check_against(
        &farm,
        id,
        reference,
        expected_evaluations(POP, GENS),
        "1 worker",
    )
    .await;
    // The event log tells the campaign's life: created, submitted, completed.
    let events = flapfarm_tests::store::query(
        &farm.db,
        &format!("SELECT actor, kind FROM events WHERE campaign_id = {id} ORDER BY event_id"),
    )
    .expect("events");
    let mut kinds: Vec<&str> = events.iter().filter_map(|e| e["kind"].as_str()).collect();
    assert_eq!(kinds.first(), Some(&"campaign.created"), "{events:?}");
    // (submitted is recorded after the submit returns, so it may follow completed)
    kinds.sort_unstable();
    assert_eq!(
        kinds,
        [
            "campaign.completed",
            "campaign.created",
            "campaign.submitted"
        ],
        "{events:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_workers_give_the_reference_front() {
    let reference = reference();
    let farm = Farm::start(3, Some(1), Some(LEASE_TIMEOUT_MS)).expect("farm");
    let mut clients = farm.clients().await.expect("connect");
    let id = clients
        .submit(&zdt1_config())
        .await
        .expect("submit")
        .campaign_id;
    let mut seen = Vec::new();
    let end = watch_to_end(&mut clients, id, TIMEOUT, |p| {
        seen.push(p.generation);
        true
    })
    .await
    .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    // One progress message per completed generation, in order.
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert_eq!(seen.last().copied(), Some(GENS - 1), "{seen:?}");
    check_against(
        &farm,
        id,
        reference,
        expected_evaluations(POP, GENS),
        "3 workers",
    )
    .await;
    // More than one worker really took part.
    let workers = flapfarm_tests::store::scalar(
        &farm.db,
        &format!("SELECT COUNT(DISTINCT worker_id) FROM evaluations WHERE campaign_id = {id}"),
    )
    .expect("workers");
    assert!(
        workers >= 2,
        "only {workers} worker(s) produced evaluations"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_sigkilled_mid_run_changes_nothing() {
    let reference = reference();
    let mut farm = Farm::start(3, Some(1), Some(LEASE_TIMEOUT_MS)).expect("farm");
    let mut clients = farm.clients().await.expect("connect");
    let id = clients
        .submit(&zdt1_config())
        .await
        .expect("submit")
        .campaign_id;
    let mut killed_at = None;
    let victim = &mut farm.workers[0];
    let end = watch_to_end(&mut clients, id, TIMEOUT, |p| {
        if killed_at.is_none() && p.generation >= 3 {
            victim.kill().expect("SIGKILL worker");
            killed_at = Some(p.generation);
        }
        true
    })
    .await
    .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    let killed_at = killed_at.expect("the campaign never reached generation 3");
    assert!(killed_at < GENS - 1, "killed after the last generation");
    check_against(
        &farm,
        id,
        reference,
        expected_evaluations(POP, GENS),
        "3 workers, one SIGKILLed",
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_coordinator_sigkilled_and_restarted_changes_nothing() {
    let reference = reference();
    let mut farm = Farm::start(3, Some(1), Some(LEASE_TIMEOUT_MS)).expect("farm");
    let mut clients = farm.clients().await.expect("connect");
    let id = clients
        .submit(&zdt1_config())
        .await
        .expect("submit")
        .campaign_id;
    // Watch until a few generations are done, then SIGKILL the coordinator.
    let end = watch_to_end(&mut clients, id, TIMEOUT, |p| p.generation < 5)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Stopped), "{end:?}\n{}", farm.logs());
    farm.coordinator.kill().expect("SIGKILL coordinator");
    drop(clients);
    let done_at_kill = farm.counts(id).expect("counts").generations_done;
    assert!(
        done_at_kill < i64::from(GENS),
        "the campaign had finished before the kill ({done_at_kill} generations)"
    );
    // The workers keep running (and retrying) while the coordinator is away.
    for w in &mut farm.workers {
        assert!(
            w.try_exit_status().is_none(),
            "{} exited when the coordinator went away:\n{}",
            w.name(),
            w.stderr_tail()
        );
    }
    // Same port, same store: it resumes the campaign; the workers reconnect.
    let restarted = farm
        .coordinator
        .restart_same_port()
        .expect("restart coordinator");
    assert_eq!(restarted.addr, farm.coordinator.addr);
    farm.coordinator = restarted;
    let mut clients = farm.clients().await.expect("reconnect");
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    check_against(
        &farm,
        id,
        reference,
        expected_evaluations(POP, GENS),
        "coordinator SIGKILLed and restarted",
    )
    .await;
    // The workers had to register again with the restarted coordinator: routine, so
    // neither side logs it (or the refusals that lead to it) as an error.
    let coordinator_log = farm.coordinator.proc.stderr_all();
    assert!(
        !coordinator_log.lines().any(|l| l.contains("ERROR")),
        "{coordinator_log}"
    );
    // A worker still backing off when the campaign ended registers at its next try.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while std::time::Instant::now() < deadline
        && !farm
            .workers
            .iter()
            .all(|w| w.stderr_all().contains("registering again"))
    {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    for w in &farm.workers {
        let log = w.stderr_all();
        assert!(log.contains("registering again"), "{}: {log}", w.name());
        assert!(
            !log.lines().any(|l| l.contains("ERROR")),
            "{}: {log}",
            w.name()
        );
    }
}

/// `examples/paper.toml` shrunk: 12 wings, 4 generations, with 1 and with 2 workers
/// and in-process: the same front, bit for bit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_small_wing_campaign_is_the_same_with_one_and_two_workers() {
    let config = campaigns::paper_shrunk("e2e-determinism-wing", 12, 4).expect("config");
    let expected = expected_evaluations(12, 4);
    let inproc = run_in_process(&config, 2).expect("in-process run");
    assert!(inproc.counts.exactly_once(expected), "{:?}", inproc.counts);
    for workers in [1usize, 2] {
        let farm = Farm::start(workers, Some(1), Some(LEASE_TIMEOUT_MS)).expect("farm");
        let mut clients = farm.clients().await.expect("connect");
        let id = clients.submit(&config).await.expect("submit").campaign_id;
        let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
            .await
            .expect("watch");
        assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
        let case = format!("wing, {workers} worker(s)");
        let campaign = wait_until_done(&mut clients, id, TIMEOUT)
            .await
            .expect("done");
        assert_eq!(
            campaign.status,
            CampaignStatus::Finished as i32,
            "{case}: {campaign:?}"
        );
        let counts = farm.counts(id).expect("counts");
        assert_eq!(counts, inproc.counts, "{case}");
        let rpc_front = FrontBits::from(&clients.front(id).await.expect("GetFront"));
        assert_eq!(rpc_front, farm.stored_front(id).expect("stored"), "{case}");
        assert_eq!(rpc_front, inproc.front, "{case}: differs from in-process");
        // Every stored wing row carries the physics, not just objectives.
        let bare = flapfarm_tests::store::scalar(
            &farm.db,
            &format!(
                "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} \
                 AND (lift_mean_n IS NULL OR power_mean_w IS NULL)"
            ),
        )
        .expect("bare rows");
        assert_eq!(bare, 0, "{case}: evaluations without lift or power");
    }
}
