//! Resuming between two stored engine states: the engine state is stored only every
//! `ENGINE_STATE_EVERY` generations, so a campaign stopped after a generation without
//! one resumes from an older state and replays the generations after it from their
//! stored evaluations. The resumed campaign must end with the uninterrupted run's front,
//! bit for bit, compute only what was never stored, and hold one evaluation per job key.
//! The interrupted run and the resume both go through the deferred writer, as the farm
//! does, so the boundary between replayed and new generations is exercised. A few
//! designs of a replayed generation failed (as designs that crash the simulator do):
//! failures are not in the evaluation cache, so only telling the stored outcomes
//! replays them.

use coordinator::campaign::driver::ENGINE_STATE_EVERY;
use coordinator::campaign::{CampaignDriver, RunOptions, RunSummary, run_campaign};
use eval::Evaluation;
use store::Store;
use store::writer::Writer;

const POPULATION: u64 = 20;
const GENERATIONS: u64 = 25;
/// The generation some of whose designs fail (replayed after the stop below).
const FAILING: u64 = ENGINE_STATE_EVERY as u64 + 1;
/// How many of the designs it hands out fail.
const FAILURES: usize = 3;

fn config() -> String {
    format!(
        "name = \"replay\"\nseed = 5\n[problem]\ntype = \"test\"\nname = \"zdt1\"\n\
         [nsga]\npopulation_size = {POPULATION}\ngenerations = {GENERATIONS}\n"
    )
}

/// Run the campaign through the deferred writer, as the farm does. With `stop`, stop
/// in generation `stop.0` once `stop.1` of the designs it hands out are evaluated and
/// stored (or all, if fewer; before the generation ends): a crash, with everything
/// queued so far committed. Then `None`.
async fn drive(store: &Store, stop: Option<(u64, usize)>) -> Option<RunSummary> {
    let mut driver = CampaignDriver::open(store, &config()).await.expect("open");
    let writer = Writer::spawn(store.clone());
    driver.defer_writes(writer.clone());
    let mut acks = Vec::new();
    loop {
        let generation = driver.generations_done();
        let Some(todo) = driver.begin_generation().await.expect("begin") else {
            break;
        };
        acks.extend(driver.take_acks());
        let stop_after = stop.and_then(|(g, n)| (g == generation).then_some(n));
        for (i, p) in todo
            .iter()
            .take(stop_after.unwrap_or(usize::MAX))
            .enumerate()
        {
            let ev = if generation == FAILING && i < FAILURES {
                Evaluation::failed("the simulator crashed")
            } else {
                driver.evaluator().evaluate(&p.genes)
            };
            let row = driver.evaluation_row(p.key, &ev, None, 1).expect("row");
            writer.write(vec![row]).await.expect("write");
            driver.tell(p.key, ev.outcome).expect("tell");
        }
        if stop_after.is_some() {
            for ack in acks {
                ack.await.expect("a queued write");
            }
            return None;
        }
        driver.end_generation().await.expect("end");
    }
    for ack in acks {
        ack.await.expect("a queued write");
    }
    Some(driver.finish().await.expect("finish"))
}

fn bits(s: &RunSummary) -> Vec<(u32, u32, Vec<u64>, Vec<u64>)> {
    let mut v: Vec<_> = s
        .front
        .iter()
        .map(|f| {
            (
                f.member.generation,
                f.member.index,
                f.individual.genes.iter().map(|x| x.to_bits()).collect(),
                f.individual
                    .objectives
                    .iter()
                    .flatten()
                    .map(|x| x.to_bits())
                    .collect(),
            )
        })
        .collect();
    v.sort();
    v
}

async fn count(store: &Store, sql: &str) -> i64 {
    let q = store.query_read_only(sql).await.expect("query");
    match &q.rows[0][0] {
        store::Cell::Int(n) => *n,
        other => panic!("not a count: {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_campaign_stopped_between_engine_states_replays_to_the_same_front() {
    let dir = tempfile::tempdir().expect("tempdir");
    let open = |name: &str| {
        let url = format!("sqlite://{}", dir.path().join(name).display());
        async move { Store::open(&url).await.expect("open store") }
    };
    let reference = open("a.db").await;
    let uninterrupted = drive(&reference, None).await.expect("ran to the end");
    assert_eq!(uninterrupted.evaluations, POPULATION * GENERATIONS);

    // Stopped in generation 13, half of it stored: the newest state is generation 10's.
    let stopped_in = u64::from(ENGINE_STATE_EVERY) + 3;
    let store = open("b.db").await;
    assert!(drive(&store, Some((stopped_in, 7))).await.is_none());
    let campaign = store.list_campaigns().await.expect("list")[0].id;
    let (state_of, _) = store
        .latest_engine_state(campaign)
        .await
        .expect("state")
        .expect("a stored state");
    assert_eq!(u64::from(state_of), u64::from(ENGINE_STATE_EVERY));
    assert_eq!(
        store
            .last_recorded_generation(campaign)
            .await
            .expect("last"),
        Some(stopped_in as u32)
    );
    let stored_before = count(&store, "SELECT COUNT(*) FROM evaluations").await;
    assert!(stored_before > (stopped_in * POPULATION) as i64);
    let computed_before = count(
        &store,
        "SELECT COUNT(*) FROM evaluations \
         WHERE COALESCE(diagnostics_json, '') NOT LIKE '%cached_from%'",
    )
    .await as u64;
    let failed = "SELECT COUNT(*) FROM evaluations WHERE status = 'failed'";
    assert_eq!(count(&store, failed).await, FAILURES as i64);

    // Resumed, twice over: once more stopped inside the replayed span (in generation
    // 12, whose evaluations are all stored), then to the end.
    assert!(drive(&store, Some((stopped_in - 1, 5))).await.is_none());
    assert_eq!(
        count(&store, "SELECT COUNT(*) FROM evaluations").await,
        stored_before,
        "a replay stores nothing new"
    );
    let resumed = drive(&store, None).await.expect("ran to the end");
    assert!(resumed.resumed);
    assert_eq!(resumed.evaluations, POPULATION * GENERATIONS);
    assert_eq!(
        bits(&resumed),
        bits(&uninterrupted),
        "the resumed front differs from the uninterrupted one"
    );
    // Exactly what was never stored is computed (cache hits are copied, not computed),
    // and the stored failures stay failures.
    let total = POPULATION * GENERATIONS;
    assert_eq!(
        resumed.evaluations_computed,
        uninterrupted.evaluations_computed - computed_before
    );
    assert_eq!(count(&store, failed).await, FAILURES as i64);
    assert_eq!(
        count(&store, "SELECT COUNT(*) FROM evaluations").await,
        total as i64
    );
    assert_eq!(
        count(
            &store,
            "SELECT COUNT(DISTINCT generation * 100000 + idx) FROM evaluations"
        )
        .await,
        total as i64,
        "one evaluation per job key"
    );
    // The states stored: every ENGINE_STATE_EVERY-th generation and the last one.
    let with_state = count(
        &store,
        "SELECT COUNT(*) FROM generations WHERE engine_state_json IS NOT NULL",
    )
    .await;
    let expected = (GENERATIONS - 1) / u64::from(ENGINE_STATE_EVERY) + 1 + 1;
    assert_eq!(with_state as u64, expected);
    assert_eq!(
        count(
            &store,
            "SELECT COUNT(*) FROM generations WHERE completed_at IS NOT NULL"
        )
        .await as u64,
        GENERATIONS
    );

    // The in-process runner reads the completed campaign back without computing.
    let again = run_campaign(&store, &config(), &RunOptions::default(), |_| {})
        .await
        .expect("again");
    assert_eq!(again.evaluations_computed, 0);
    assert_eq!(bits(&again), bits(&uninterrupted));
}
