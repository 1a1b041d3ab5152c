//! Verification by recomputation against a lying worker: a client of the worker API that
//! computes its jobs honestly and then, on some of them, reports a plausible lie (a
//! second objective 10 % better, within every declared bound, so no bounds check can
//! see it). The coordinator must catch it by recomputation, quarantine it (PERMISSION_DENIED
//! from then on, a `worker.quarantined` event, a row in `worker_quarantines`),
//! recompute its results, and leave no front holding one of its claims.

use std::time::Duration;

use flapfarm_proto::PROTOCOL_VERSION;
use flapfarm_proto::v1;
use flapfarm_proto::v1::worker_service_client::WorkerServiceClient;
use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::Farm;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions};
use flapfarm_tests::rpc::{WatchEnd, watch_to_end};
use flapfarm_tests::store;
use nsga::{Outcome, Problem, TestProblem};
use tonic::transport::Channel;

const TIMEOUT: Duration = Duration::from_secs(240);

/// What the liar did.
#[derive(Debug, Default)]
struct LiarEnd {
    jobs: u64,
    lies: u64,
    /// The status that stopped it, if the coordinator refused it.
    refused: Option<tonic::Status>,
}

/// Be a worker named `name` that lies on every `every`-th job (1: every job), until
/// refused or `stop` says so.
async fn lie(
    mut client: WorkerServiceClient<Channel>,
    sim_version: String,
    name: &str,
    every: u64,
    stop: tokio::sync::watch::Receiver<bool>,
) -> LiarEnd {
    let mut end = LiarEnd::default();
    let reg = match client
        .register(v1::RegisterRequest {
            protocol_version: PROTOCOL_VERSION,
            sim_version,
            capacity: 4,
            hostname: "localhost".into(),
            name: name.into(),
            problems: Vec::new(),
        })
        .await
    {
        Ok(r) => r.into_inner(),
        Err(s) => {
            end.refused = Some(s);
            return end;
        }
    };
    while !*stop.borrow() {
        let leased = match client
            .lease(v1::LeaseRequest {
                worker_id: reg.worker_id,
                max_jobs: 4,
                wait_ms: 200,
            })
            .await
        {
            Ok(r) => r.into_inner(),
            Err(s) => {
                end.refused = Some(s);
                return end;
            }
        };
        let mut results = Vec::new();
        for job in &leased.jobs {
            let mut result = eval::wire::evaluate_job(job);
            end.jobs += 1;
            if end.jobs % every == 0
                && let Some(v1::job_result::Outcome::Objectives(o)) = &mut result.outcome
                && o.values.len() == 2
            {
                o.values[1] *= 0.9;
                end.lies += 1;
            }
            results.push(result);
        }
        if results.is_empty() {
            if let Err(s) = client
                .heartbeat(v1::HeartbeatRequest {
                    worker_id: reg.worker_id,
                })
                .await
            {
                end.refused = Some(s);
                return end;
            }
            continue;
        }
        if let Err(s) = client
            .report(v1::ReportRequest {
                worker_id: reg.worker_id,
                results,
            })
            .await
        {
            end.refused = Some(s);
            return end;
        }
    }
    end
}

/// Members of the newest stored front of campaign `id` whose objectives are not ZDT1's
/// true objectives for their genes, bit for bit; and the front's size.
fn lies_on_front(farm: &Farm, id: i64) -> (Vec<String>, usize) {
    let front = farm.stored_front(id).expect("front");
    let zdt1 = TestProblem::Zdt1;
    let lies = front
        .members
        .iter()
        .filter(|m| {
            let genes: Vec<f64> = m.genes.iter().map(|b| f64::from_bits(*b)).collect();
            let Outcome::Evaluated { objectives, .. } = zdt1.evaluate(&genes) else {
                return true;
            };
            let truth: Vec<u64> = objectives.iter().map(|x| x.to_bits()).collect();
            m.objectives != truth
        })
        .map(|m| format!("{}/{}", m.generation, m.index))
        .collect();
    (lies, front.len())
}

/// The newest stored front of campaign `id` is not empty and holds only true values.
fn front_is_true(farm: &Farm, id: i64) {
    let (lies, size) = lies_on_front(farm, id);
    assert!(size > 0, "campaign {id} has a front");
    assert!(
        lies.is_empty(),
        "campaign {id}: front members {lies:?} keep a lie\n{}",
        farm.logs()
    );
}

fn count(farm: &Farm, sql: &str) -> i64 {
    store::scalar(&farm.db, sql).unwrap_or_else(|e| panic!("{sql}: {e}"))
}

/// A worker lying on one job in ten, beside an honest worker, with a quarter of the jobs
/// checked: it is caught mid-campaign, refused, its results recomputed, and the front
/// holds only true values.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_lying_on_some_jobs_is_caught_and_no_front_keeps_its_results() {
    let (pop, gens) = (24, 30);
    let mut farm =
        Farm::start_with_args(0, None, None, &["--verify-sample", "0.25"]).expect("coordinator");
    let mut clients = farm.clients().await.expect("connect");
    let campaign = clients
        .submit(&campaigns::zdt1("liar-sampled", 11, pop, gens))
        .await
        .expect("submit");
    let id = campaign.campaign_id;
    let (stop_tx, stop) = tokio::sync::watch::channel(false);
    let liar = tokio::spawn({
        let client = clients.workers.clone();
        let sim = campaign.sim_version.clone();
        async move { lie(client, sim, "liar", 10, stop).await }
    });
    // The honest worker joins once the liar has its first jobs.
    tokio::time::sleep(Duration::from_millis(300)).await;
    farm.add_worker(Some(2)).expect("honest worker");
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    let _ = stop_tx.send(true);
    let liar = liar.await.expect("liar task");
    assert!(liar.lies > 0, "the liar lied: {liar:?}");
    let refused = liar
        .refused
        .clone()
        .unwrap_or_else(|| panic!("the liar was never refused: {liar:?}\n{}", farm.logs()));
    assert_eq!(refused.code(), tonic::Code::PermissionDenied, "{refused:?}");
    assert!(refused.message().contains("quarantined"), "{refused:?}");

    assert_eq!(count(&farm, "SELECT COUNT(*) FROM worker_quarantines"), 1);
    assert_eq!(
        count(
            &farm,
            "SELECT COUNT(*) FROM events WHERE kind = 'worker.quarantined'"
        ),
        1
    );
    assert_eq!(
        count(
            &farm,
            &format!(
                "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND trust = 'invalidated'"
            )
        ),
        0,
        "every invalidated result was recomputed"
    );
    // Each result invalidated at the quarantine (or written just after it) was
    // recomputed once, its claim kept.
    assert!(
        count(&farm, "SELECT COUNT(*) FROM evaluation_revisions")
            >= count(&farm, "SELECT SUM(invalidated) FROM worker_quarantines"),
        "an invalidated result was not recomputed"
    );
    assert!(
        count(
            &farm,
            "SELECT COUNT(*) FROM evaluations WHERE trust = 'verified'"
        ) > 0,
        "checked jobs are stored verified"
    );
    let counts = farm.counts(id).expect("counts");
    assert!(
        counts.exactly_once(expected_evaluations(pop, gens)),
        "{counts:?}"
    );
    front_is_true(&farm, id);
}

/// The poisoning attack: a campaign run by a lying worker alone, on a coordinator that
/// checks nothing, completes on its lies; on a coordinator with the default checks, a
/// second campaign with the same designs reuses none of them unchecked: the first reuse
/// of each is recomputed by an honest worker, the mismatch quarantines the (long gone)
/// liar, and both campaigns end with true fronts (the completed one revised).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_poisoned_cache_is_caught_at_its_first_reuse_and_both_fronts_are_repaired() {
    let (pop, gens) = (16, 6);
    let mut farm = Farm::start_with_args(
        0,
        None,
        None,
        &["--verify-sample", "0", "--verify-cache", "false"],
    )
    .expect("coordinator");
    let mut clients = farm.clients().await.expect("connect");
    let first = clients
        .submit(&campaigns::zdt1("poisoner", 21, pop, gens))
        .await
        .expect("submit");
    let (stop_tx, stop) = tokio::sync::watch::channel(false);
    let liar = tokio::spawn({
        let client = clients.workers.clone();
        let sim = first.sim_version.clone();
        async move { lie(client, sim, "poisoner", 1, stop).await }
    });
    let end = watch_to_end(&mut clients, first.campaign_id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    let _ = stop_tx.send(true);
    let liar = liar.await.expect("liar task");
    assert!(liar.lies > 0 && liar.refused.is_none(), "{liar:?}");

    // The same store under a coordinator with the default checks.
    farm.coordinator
        .proc
        .terminate()
        .expect("stop the coordinator");
    farm.coordinator =
        Coordinator::start(CoordinatorOptions::new(farm.db.clone())).expect("coordinator");
    let mut clients = farm.clients().await.expect("connect");
    farm.add_worker(Some(2)).expect("honest worker");
    let second = clients
        .submit(&campaigns::zdt1("victim", 21, pop, gens))
        .await
        .expect("submit");
    let end = watch_to_end(&mut clients, second.campaign_id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
    assert_eq!(count(&farm, "SELECT COUNT(*) FROM worker_quarantines"), 1);
    front_is_true(&farm, second.campaign_id);
    // The completed campaign is revised by a task of its own: give it a moment.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while count(
        &farm,
        "SELECT COUNT(*) FROM evaluations WHERE trust = 'invalidated'",
    ) > 0
    {
        assert!(
            std::time::Instant::now() < deadline,
            "the poisoned campaign was not revised\n{}",
            farm.logs()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    front_is_true(&farm, first.campaign_id);
    // And the liar stays refused, under its name.
    let again = lie(
        clients.workers.clone(),
        first.sim_version.clone(),
        "poisoner",
        1,
        tokio::sync::watch::channel(false).1,
    )
    .await;
    let refused = again.refused.expect("the quarantined worker is refused");
    assert_eq!(refused.code(), tonic::Code::PermissionDenied, "{refused:?}");
}

/// The figure of docs/security.md and BENCHMARKS.md: a worker lying on 1 % of its jobs
/// beside two honest ones, at the coordinator's default checks, over ZDT1 campaigns of
/// 200 × 100, one per seed. Prints, per campaign, whether and after how many of its
/// jobs the liar was caught, and the recomputation's cost (verified rows ÷ evaluations);
/// asserts that no front keeps a lie.
/// `cargo test --release -p flapfarm-tests --test verification -- --ignored --nocapture`
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a measurement: three campaigns of 20,000 evaluations"]
async fn report_a_one_percent_liar() {
    let (pop, gens) = (200, 100);
    for seed in [1u64, 2, 3] {
        let mut farm = Farm::start(0, None, None).expect("coordinator");
        let mut clients = farm.clients().await.expect("connect");
        let campaign = clients
            .submit(&campaigns::zdt1(
                &format!("liar-1pc-{seed}"),
                seed,
                pop,
                gens,
            ))
            .await
            .expect("submit");
        let id = campaign.campaign_id;
        let (stop_tx, stop) = tokio::sync::watch::channel(false);
        let liar = tokio::spawn({
            let client = clients.workers.clone();
            let sim = campaign.sim_version.clone();
            async move { lie(client, sim, "liar", 100, stop).await }
        });
        farm.add_worker(Some(1)).expect("honest worker");
        farm.add_worker(Some(1)).expect("honest worker");
        let end = watch_to_end(&mut clients, id, TIMEOUT * 4, |_| true)
            .await
            .expect("watch");
        assert!(matches!(end, WatchEnd::Ended), "{end:?}\n{}", farm.logs());
        let _ = stop_tx.send(true);
        let liar = liar.await.expect("liar task");
        let evaluations = count(
            &farm,
            &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id}"),
        );
        let verified = count(
            &farm,
            &format!(
                "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND trust = 'verified'"
            ),
        );
        let changed = count(
            &farm,
            "SELECT COUNT(*) FROM evaluation_revisions WHERE changed",
        );
        let (lies, size) = lies_on_front(&farm, id);
        println!(
            "seed {seed}: liar computed {} jobs, lied on {}, {}; {changed} of its recomputed \
             results had been lies; verified {verified} of {evaluations} evaluations ({:.1} %); \
             front of {size} keeps {} lies",
            liar.jobs,
            liar.lies,
            if liar.refused.is_some() {
                "caught"
            } else {
                "not caught"
            },
            100.0 * verified as f64 / evaluations as f64,
            lies.len()
        );
        if liar.refused.is_some() {
            assert!(lies.is_empty(), "a caught liar's results left the front");
        }
    }
}
