//! The evaluation-cache lookup is driven from its keys through indexes on both backends,
//! whatever the store holds, and PostgreSQL's planner statistics are gathered by the
//! store itself (at open when stale, and after ingest).
//!
//! The preloads here are small (tens of thousands of rows, enough that a scan would be
//! a plan the databases consider); `cargo bench -p flapfarm-tests --bench store_scale`
//! measures the same lookup at ten million.

use flapfarm_tests::both_backends;
use flapfarm_tests::preload::preload;
use flapfarm_tests::testdb::{individual, key, new_campaign, ok_eval};
use store::{EvaluationRow, IndividualRow, Store};

both_backends!(
    the_lookup_probes_indexes_only,
    the_earliest_of_several_hits_wins
);

const SIM: &str = "sim-1";

/// The lines of a plan that read a whole table.
fn scans(plan: &str) -> Vec<&str> {
    plan.lines()
        .filter(|l| {
            let l = l.trim_start_matches([' ', '-', '>']);
            // SQLite: "SCAN i" (a table scan) but not "SCAN json_each" (the key list);
            // PostgreSQL: "Seq Scan on ...".
            (l.starts_with("SCAN ") && !l.contains("json_each")) || l.contains("Seq Scan")
        })
        .collect()
}

async fn the_lookup_probes_indexes_only(url: &str) {
    preload(url, SIM, 30_000, 1000, false)
        .await
        .expect("preload");
    // Opening the store analyses the freshly loaded tables (PostgreSQL).
    let store = Store::open(url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("probe"))
        .await
        .expect("campaign");
    let inds: Vec<IndividualRow> = (0..50).map(|i| individual(0, i)).collect();
    store
        .insert_generation_individuals(c, 0, &inds)
        .await
        .expect("individuals");
    let evals: Vec<EvaluationRow> = (0..50)
        .map(|i| ok_eval(key(c, 0, i), f64::from(i), None))
        .collect();
    store.ingest_evaluations(&evals).await.expect("ingest");

    let asked: Vec<String> = (0..1000).map(|i| format!("h0-{i}")).collect();
    let plan = store.cache_lookup_plan(SIM, &asked).await.expect("plan");
    assert!(
        plan.contains("individuals_by_genotype_hash"),
        "the lookup does not use the genotype-hash index:\n{plan}"
    );
    assert!(scans(&plan).is_empty(), "the lookup scans a table:\n{plan}");
    let hits = store.cached_evaluations(SIM, &asked).await.expect("lookup");
    assert_eq!(hits.len(), 50, "the 50 stored of the 1000 asked");
    assert_eq!(hits["h0-7"].row.key, key(c, 0, 7));
    if store.backend() == store::Backend::Postgres {
        let analysed = last_analyzed(url).await;
        assert_eq!(
            analysed,
            vec![true, true],
            "the store analyses individuals and evaluations at open after a bulk load"
        );
    }
}

/// Whether `individuals` and `evaluations` (in that order) were ever analysed.
async fn last_analyzed(url: &str) -> Vec<bool> {
    use sqlx::Connection;
    let mut c = sqlx::PgConnection::connect(url).await.expect("connect");
    sqlx::query_scalar(
        "SELECT (last_analyze IS NOT NULL OR last_autoanalyze IS NOT NULL) \
         FROM pg_stat_user_tables WHERE relname IN ('individuals', 'evaluations') \
         ORDER BY relname DESC",
    )
    .fetch_all(&mut c)
    .await
    .expect("read pg_stat_user_tables")
}

async fn the_earliest_of_several_hits_wins(url: &str) {
    let store = Store::open(url).await.expect("open");
    let mut campaigns = Vec::new();
    for name in ["first", "second"] {
        let c = store
            .create_campaign(&new_campaign(name))
            .await
            .expect("campaign");
        // Both campaigns hold the same two designs (hashes h0-0, h0-1).
        let inds: Vec<IndividualRow> = (0..2).map(|i| individual(0, i)).collect();
        store
            .insert_generation_individuals(c, 0, &inds)
            .await
            .expect("individuals");
        campaigns.push(c);
    }
    // The second campaign's evaluations are stored first.
    for &c in campaigns.iter().rev() {
        let evals: Vec<EvaluationRow> = (0..2)
            .map(|i| ok_eval(key(c, 0, i), f64::from(i) + 1.0, None))
            .collect();
        store.ingest_evaluations(&evals).await.expect("ingest");
        // evaluated_at has millisecond resolution on SQLite.
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    let asked = vec!["h0-1".to_string(), "h0-0".to_string(), "h0-1".to_string()];
    let hits = store.cached_evaluations(SIM, &asked).await.expect("lookup");
    assert_eq!(hits.len(), 2);
    for (h, i) in [("h0-0", 0), ("h0-1", 1)] {
        assert_eq!(
            hits[h].row.key,
            key(campaigns[1], 0, i),
            "{h}: earliest stored"
        );
    }
}
