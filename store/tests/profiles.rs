//! Simulator profiles (`sim_profiles`, migration `20261224230000_sim_profiles.sql`) and
//! the measured transfers a calibration reads, on SQLite and PostgreSQL: versions count
//! up per name, a stored row reads back as written and cannot be changed, bad input is
//! refused before anything is written, and failed, cancelled and unmeasured transfers
//! are not results.

use flapfarm_tests::both_backends;
use flapfarm_tests::testdb::populate;

use serde_json::json;
use store::{
    CampaignId, Error, NewProfile, NewTransfer, Store, TransferId, TransferResult, TransferStatus,
};

both_backends!(
    profiles_are_versioned_per_name_and_immutable,
    calibration_reads_only_measured_transfers
);

fn profile(name: &str) -> NewProfile {
    NewProfile {
        name: name.into(),
        base_sim_version: "wing-sim/1.2.0+0123456789abcdef".into(),
        engine: "chain".into(),
        values: [0.93, 0.81, 1.7],
        sds: [0.01, 0.04, 0.3],
        covariance_log: json!([[1e-4, 0.0, 0.0], [0.0, 2e-3, 0.0], [0.0, 0.0, 0.03]]),
        lift_sd_n: 0.002,
        rmse_unprofiled_n: 0.01,
        rmse_loo_n: Some(0.003),
        transfers: vec![1, 2, 3],
        loo: json!([{"transfer_id": 1, "l_r_n": 0.01}]),
        method: "test".into(),
    }
}

async fn profiles_are_versioned_per_name_and_immutable(url: &str) {
    let store = Store::open(url).await.expect("open");
    let a1 = store.create_profile(&profile("rig-a")).await.expect("a1");
    let b1 = store.create_profile(&profile("rig-b")).await.expect("b1");
    let a2 = store.create_profile(&profile("rig-a")).await.expect("a2");
    assert_eq!((a1.version, b1.version, a2.version), (1, 1, 2));
    assert_eq!(a1.profile, profile("rig-a"), "reads back as written");
    assert_eq!(store.get_profile(a2.id).await.expect("get"), a2);
    assert_eq!(
        store.latest_profile("rig-a").await.expect("latest").id,
        a2.id
    );
    assert_eq!(store.list_profiles().await.expect("list").len(), 3);
    assert!(matches!(
        store.get_profile(999).await,
        Err(Error::NotFound { .. })
    ));
    assert!(matches!(
        store.latest_profile("nobody").await,
        Err(Error::NotFound { .. })
    ));

    for bad in [
        NewProfile {
            name: " ".into(),
            ..profile("x")
        },
        NewProfile {
            values: [f64::NAN, 1.0, 1.0],
            ..profile("x")
        },
        NewProfile {
            values: [0.0, 1.0, 1.0],
            ..profile("x")
        },
        NewProfile {
            transfers: vec![],
            ..profile("x")
        },
    ] {
        assert!(
            matches!(store.create_profile(&bad).await, Err(Error::Invalid { .. })),
            "{bad:?}"
        );
    }
    assert_eq!(
        store.list_profiles().await.expect("list").len(),
        3,
        "nothing written"
    );
    store.close().await;

    // A stored profile cannot be changed, even with SQL.
    let store = Store::open(url).await.expect("reopen");
    let sql = format!(
        "UPDATE sim_profiles SET stroke_gain = 1.0 WHERE profile_id = {}",
        a1.id
    );
    assert!(raw_execute(&store, &sql).await.is_err(), "immutable");
    assert_eq!(
        store.get_profile(a1.id).await.expect("get").profile,
        profile("rig-a")
    );
    store.close().await;
}

async fn raw_execute(store: &Store, sql: &str) -> Result<(), String> {
    // The read-only query path refuses writes by construction; a write through a
    // second, writable connection is what a user with sqlite3 or psql could try.
    let url = store.url().to_string();
    if url.starts_with("postgres") {
        use sqlx::Connection;
        let mut c = sqlx::PgConnection::connect(&url)
            .await
            .map_err(|e| e.to_string())?;
        sqlx::raw_sql(sqlx::AssertSqlSafe(sql.to_string()))
            .execute(&mut c)
            .await
            .map(|_| ())
            .map_err(|e| e.to_string())
    } else {
        use sqlx::Connection;
        let path = url.trim_start_matches("sqlite://");
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{path}"))
            .await
            .map_err(|e| e.to_string())?;
        sqlx::raw_sql(sqlx::AssertSqlSafe(sql.to_string()))
            .execute(&mut c)
            .await
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

async fn transfer(store: &Store, campaign: Option<CampaignId>) -> TransferId {
    let source = campaign.map(|c| flapfarm_tests::testdb::key(c, 1, 3));
    store
        .create_transfer(&NewTransfer {
            source,
            design_wing: json!({"label": "w"}),
            sim_lift_mean_n: 0.01,
            c_ms: Some(0.5),
            rig: "emulated".into(),
        })
        .await
        .expect("transfer")
}

fn result(lift: f64) -> TransferResult {
    TransferResult {
        lift_mean_n: lift,
        lift_sd_n: 1e-4,
        artefact_path: "/archive/x.rec.gz".into(),
        artefact_sha256: "ab".repeat(32),
        emulated: true,
    }
}

async fn calibration_reads_only_measured_transfers(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = populate(&store).await;
    let before: Vec<i64> = store
        .measured_transfers(Some(c), true)
        .await
        .expect("before")
        .iter()
        .map(|t| t.transfer_id)
        .collect();
    let measured = transfer(&store, Some(c)).await;
    store
        .record_transfer_result(measured, &result(0.012))
        .await
        .expect("measured");
    let failed = transfer(&store, Some(c)).await;
    store
        .update_transfer(failed, TransferStatus::Failed, None, Some("sensor fault"))
        .await
        .expect("failed");
    let cancelled = transfer(&store, Some(c)).await;
    store
        .update_transfer(cancelled, TransferStatus::Cancelled, None, Some("operator"))
        .await
        .expect("cancelled");
    let _queued = transfer(&store, Some(c)).await;
    let hand = transfer(&store, None).await;
    store
        .record_transfer_result(hand, &result(0.02))
        .await
        .expect("hand");

    let ids = |rows: Vec<store::MeasuredTransfer>| -> Vec<i64> {
        rows.iter()
            .map(|t| t.transfer_id)
            .filter(|id| !before.contains(id))
            .collect()
    };
    let with_hand = store.measured_transfers(Some(c), true).await.expect("read");
    let m = with_hand
        .iter()
        .find(|t| t.transfer_id == measured.0)
        .expect("the measured one");
    assert_eq!(m.lift_mean_n, 0.012);
    assert_eq!(
        m.artefact,
        Some(("/archive/x.rec.gz".to_string(), "ab".repeat(32)))
    );
    assert_eq!(ids(with_hand), vec![measured.0, hand.0]);
    assert_eq!(
        ids(store
            .measured_transfers(Some(c), false)
            .await
            .expect("read")),
        vec![measured.0],
        "failed, cancelled and queued jobs are not results"
    );
    assert_eq!(
        ids(store.measured_transfers(None, true).await.expect("read")),
        vec![hand.0]
    );
    store.close().await;
}
