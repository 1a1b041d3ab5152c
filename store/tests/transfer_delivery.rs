//! Transfers delivered by a bench-agent (`Store::record_delivered_transfer`, migration
//! `20261214000000_transfer_delivery.sql`), on SQLite and PostgreSQL: stored exactly once
//! per (agent_id, job_id), a redelivery writing nothing, a reused key with a different
//! archive refused, a campaign design's stored C_MS used, an unknown design NOT_FOUND,
//! non-finite fields refused before anything is written, and the rows listed with STR
//! as `transfer_gap` computes it.

use flapfarm_tests::both_backends;
use flapfarm_tests::testdb as store_support;

use serde_json::json;
use store::Error;
use store::{DeliveredTransfer, Store, TransferResult, TransferStatus};
use store_support::{key, populate};

both_backends!(delivered_transfers_are_stored_exactly_once);

fn delivered(agent_job_id: i64, source: Option<store::JobKey>) -> DeliveredTransfer {
    DeliveredTransfer {
        agent_id: "rig-a".into(),
        agent_job_id,
        source,
        design_wing: json!({"span_m": 0.1}),
        label: "CD-A".into(),
        sim_lift_mean_n: 2.0,
        c_ms: Some(0.9),
        rig: "emulated (seed 1)".into(),
        stroke: json!({"kind": "sinusoid", "frequency_hz": 5.0}),
        cycles: 3,
        per_cycle_lift_n: vec![1.4, 1.5, 1.6],
        drive_power_mean_w: Some(0.3),
        mechanisms: None,
        result: TransferResult {
            lift_mean_n: 1.5,
            lift_sd_n: 0.1,
            artefact_path: format!("/archive/job-{agent_job_id}.rec.gz"),
            artefact_sha256: "cd".repeat(32),
            emulated: true,
        },
    }
}

async fn count(store: &Store) -> usize {
    store.list_transfers(None, 1000).await.expect("list").len()
}

async fn delivered_transfers_are_stored_exactly_once(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = populate(&store).await;
    let before = count(&store).await;

    let t = delivered(7, Some(key(c, 1, 3)));
    let (id, created) = store.record_delivered_transfer(&t).await.expect("store");
    assert!(created);
    let (again, created) = store
        .record_delivered_transfer(&t)
        .await
        .expect("redeliver");
    assert_eq!(again, id, "a redelivery answers the stored transfer");
    assert!(!created);
    assert_eq!(count(&store).await, before + 1, "exactly once");
    assert_eq!(
        store
            .delivered_transfer_id("rig-a", 7)
            .await
            .expect("lookup"),
        Some(id)
    );

    // The same key with another archive is another measurement: refused.
    let mut other = t.clone();
    other.result.artefact_sha256 = "ef".repeat(32);
    let e = store
        .record_delivered_transfer(&other)
        .await
        .expect_err("reused key");
    assert!(matches!(e, Error::Precondition { .. }), "{e}");

    // An unknown design, non-finite numbers: refused, nothing written.
    let e = store
        .record_delivered_transfer(&delivered(8, Some(key(c, 9, 0))))
        .await
        .expect_err("unknown design");
    assert!(matches!(e, Error::NotFound { .. }), "{e}");
    let mut nan = delivered(9, None);
    nan.result.lift_mean_n = f64::NAN;
    let e = store
        .record_delivered_transfer(&nan)
        .await
        .expect_err("NaN");
    assert!(e.to_string().contains("lift_mean_n"), "{e}");
    let mut bad_cycle = delivered(10, None);
    bad_cycle.per_cycle_lift_n[1] = f64::INFINITY;
    let e = store
        .record_delivered_transfer(&bad_cycle)
        .await
        .expect_err("inf");
    assert!(e.to_string().contains("per_cycle_lift_n[1]"), "{e}");
    assert_eq!(count(&store).await, before + 1);

    // Listed with the design's stored C_MS (not the request's), STR from the view.
    let rows = store.list_transfers(Some(c), 1000).await.expect("list");
    let row = rows.iter().find(|r| r.id == id).expect("listed");
    assert_eq!(row.agent_id.as_deref(), Some("rig-a"));
    assert_eq!(row.agent_job_id, Some(7));
    assert_eq!(row.status, TransferStatus::Measured);
    assert_eq!(row.emulated, Some(true));
    assert_eq!(row.lift_mean_n, Some(1.5));
    assert_eq!(row.lift_sd_n, Some(0.1));
    let stored_c_ms = store_support::individual(1, 3).c_ms.expect("c_ms");
    assert_eq!(row.c_ms, Some(stored_c_ms));
    // L_max over the campaign's transfers is 4 N (populate's third transfer).
    let str_gap = row.str_gap.expect("str");
    assert!((str_gap - (1.5 - 2.0) / 4.0).abs() < 1e-12, "{str_gap}");
    assert!(row.measured_at.is_some());

    // A hand design (no campaign) keeps the request's C_MS.
    let (hand, created) = store
        .record_delivered_transfer(&delivered(11, None))
        .await
        .expect("hand design");
    assert!(created);
    let rows = store.list_transfers(None, 1000).await.expect("list");
    let row = rows.iter().find(|r| r.id == hand).expect("listed");
    assert_eq!(row.c_ms, Some(0.9));
    assert!(row.source.is_none());
}
