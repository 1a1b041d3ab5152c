//! The store's behaviour, written once and run against SQLite (a temp file) and
//! PostgreSQL (a fresh database from `DATABASE_URL`).

use flapfarm_tests::both_backends;
use flapfarm_tests::testdb as store_support;

use serde_json::json;
use store::Error;
use store::{
    CampaignStatus, Cell, EvalStatus, EvaluationRow, FrontMember, GenerationSummary, Store,
    TransferStatus, WorkerRegistration,
};
use store_support::{individual, key, new_campaign, ok_eval, populate};

both_backends!(
    campaigns_round_trip,
    ingest_is_idempotent,
    a_bad_batch_stores_nothing,
    engine_state_survives_reopen,
    evaluation_cache,
    workers_register_and_heartbeat,
    transfers_and_transfer_gap,
    latest_front_view,
    events_are_append_only,
    query_is_typed,
    query_refuses_writes,
    query_shows_syntax_errors,
    cookbook_queries_run,
);

fn is_iso_utc(s: &str) -> bool {
    // 2026-12-13T03:30:00.123Z
    let b = s.as_bytes();
    s.len() == 24
        && b[4] == b'-'
        && b[7] == b'-'
        && b[10] == b'T'
        && b[13] == b':'
        && b[16] == b':'
        && b[19] == b'.'
        && b[23] == b'Z'
}

async fn campaigns_round_trip(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("a"))
        .await
        .expect("create");
    let d = store
        .create_campaign(&new_campaign("b"))
        .await
        .expect("create");
    assert_ne!(c, d);
    let row = store.get_campaign(c).await.expect("get");
    assert_eq!(row.name, "a");
    assert_eq!(row.config_toml, new_campaign("a").config_toml);
    assert_eq!(
        row.config_json,
        json!({"seed": 7, "nsga": {"population": 4}})
    );
    assert_eq!(row.seed, 7);
    assert_eq!(row.status, CampaignStatus::Pending);
    assert!(is_iso_utc(&row.created_at), "{}", row.created_at);
    assert!(row.finished_at.is_none());

    store
        .set_campaign_status(c, CampaignStatus::Running)
        .await
        .expect("status");
    assert!(
        store
            .get_campaign(c)
            .await
            .expect("get")
            .finished_at
            .is_none()
    );
    store
        .set_campaign_status(c, CampaignStatus::Completed)
        .await
        .expect("status");
    let row = store.get_campaign(c).await.expect("get");
    assert_eq!(row.status, CampaignStatus::Completed);
    assert!(row.finished_at.as_deref().is_some_and(is_iso_utc));

    let all = store.list_campaigns().await.expect("list");
    assert_eq!(all.iter().map(|r| r.id).collect::<Vec<_>>(), vec![c, d]);

    let missing = store::CampaignId(9_999);
    assert!(matches!(
        store.get_campaign(missing).await,
        Err(Error::NotFound { .. })
    ));
    assert!(matches!(
        store
            .set_campaign_status(missing, CampaignStatus::Failed)
            .await,
        Err(Error::NotFound { .. })
    ));
    let mut big = new_campaign("big");
    big.seed = u64::MAX;
    assert!(matches!(
        store.create_campaign(&big).await,
        Err(Error::Invalid { .. })
    ));
}

async fn ingest_is_idempotent(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("a"))
        .await
        .expect("create");
    let inds: Vec<_> = (0..10).map(|i| individual(0, i)).collect();
    assert_eq!(
        store
            .insert_generation_individuals(c, 0, &inds)
            .await
            .expect("inds"),
        10
    );
    // Re-recording the generation (as on resume) adds nothing.
    assert_eq!(
        store
            .insert_generation_individuals(c, 0, &inds)
            .await
            .expect("inds"),
        0
    );
    assert_eq!(
        store.individuals_for_generation(c, 0).await.expect("read"),
        inds
    );

    let mut rows: Vec<EvaluationRow> = (0..9)
        .map(|i| ok_eval(key(c, 0, i), 1.0 + f64::from(i) / 3.0, None))
        .collect();
    rows.push(EvaluationRow {
        status: EvalStatus::Failed,
        error: Some("solver diverged".into()),
        objectives: None,
        lift_mean_n: None,
        lift_cycle_sd_n: None,
        power_mean_w: None,
        peak_torque_nm: None,
        peak_twist_rad: None,
        diagnostics: None,
        ..ok_eval(key(c, 0, 9), 0.0, None)
    });
    let r = store.ingest_evaluations(&rows).await.expect("ingest");
    assert_eq!((r.inserted, r.duplicates), (10, 0));

    // The same report again, with different numbers: a no-op, the first result stays.
    let mut again = rows.clone();
    for r in &mut again {
        r.lift_mean_n = r.lift_mean_n.map(|l| l + 100.0);
    }
    let r = store.ingest_evaluations(&again).await.expect("re-ingest");
    assert_eq!((r.inserted, r.duplicates), (0, 10));
    // Duplicates inside one batch count once.
    let c2 = store
        .create_campaign(&new_campaign("b"))
        .await
        .expect("create");
    store
        .insert_generation_individuals(c2, 0, &[individual(0, 0)])
        .await
        .expect("inds");
    let dup = ok_eval(key(c2, 0, 0), 3.0, None);
    let r = store
        .ingest_evaluations(&[dup.clone(), dup.clone()])
        .await
        .expect("ingest");
    assert_eq!((r.inserted, r.duplicates), (1, 1));

    let stored = store.evaluations_for_generation(c, 0).await.expect("read");
    assert_eq!(stored.len(), 10);
    for (s, r) in stored.iter().zip(&rows) {
        assert_eq!(&s.row, r, "stored row differs from the first report");
        assert!(is_iso_utc(&s.evaluated_at));
    }
}

async fn a_bad_batch_stores_nothing(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("a"))
        .await
        .expect("create");
    let inds: Vec<_> = (0..3).map(|i| individual(0, i)).collect();
    store
        .insert_generation_individuals(c, 0, &inds)
        .await
        .expect("inds");
    // Index 7 has no individual: the foreign key fails the whole batch.
    let batch = vec![
        ok_eval(key(c, 0, 0), 1.0, None),
        ok_eval(key(c, 0, 1), 1.0, None),
        ok_eval(key(c, 0, 7), 1.0, None),
    ];
    let err = store
        .ingest_evaluations(&batch)
        .await
        .expect_err("unknown key");
    assert!(matches!(err, Error::Database { .. }), "{err}");
    assert!(
        store
            .evaluations_for_generation(c, 0)
            .await
            .expect("read")
            .is_empty()
    );
    // A non-finite number is refused before touching the database.
    let mut nan = ok_eval(key(c, 0, 2), 1.0, None);
    nan.power_mean_w = Some(f64::NAN);
    let err = store
        .ingest_evaluations(&[ok_eval(key(c, 0, 0), 1.0, None), nan])
        .await
        .expect_err("NaN");
    assert!(err.to_string().contains("power_mean_w"), "{err}");
    // ok without objectives is refused too.
    let mut bad = ok_eval(key(c, 0, 0), 1.0, None);
    bad.objectives = None;
    assert!(matches!(
        store.ingest_evaluations(&[bad]).await,
        Err(Error::Invalid { .. })
    ));
    assert!(
        store
            .evaluations_for_generation(c, 0)
            .await
            .expect("read")
            .is_empty()
    );
}

async fn engine_state_survives_reopen(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = populate(&store).await;
    let (g, state) = store
        .latest_engine_state(c)
        .await
        .expect("state")
        .expect("a completed generation");
    assert_eq!((g, state), (1, json!({"generation": 1, "rng": [1, 2, 3]})));
    // A generation that is recorded but not completed is not resumed from.
    store
        .insert_generation_individuals(c, 2, &[individual(2, 0)])
        .await
        .expect("inds");
    store.close().await;

    let store = Store::open(url).await.expect("reopen");
    let (g, _) = store
        .latest_engine_state(c)
        .await
        .expect("state")
        .expect("some");
    assert_eq!(g, 1);
    assert_eq!(
        store.last_recorded_generation(c).await.expect("last"),
        Some(2)
    );
    // A summary without an engine state completes its generation, is not resumed from,
    // and, sent again for a generation that has one, keeps the stored state.
    let stateless = GenerationSummary {
        engine_state: None,
        hypervolume: Some(3.5),
        igd: None,
        front: vec![FrontMember {
            generation: 2,
            index: 0,
        }],
    };
    store
        .complete_generation(c, 2, &stateless)
        .await
        .expect("complete 2");
    let again = GenerationSummary {
        front: vec![
            FrontMember {
                generation: 0,
                index: 0,
            },
            FrontMember {
                generation: 1,
                index: 3,
            },
        ],
        hypervolume: Some(2.5),
        ..stateless
    };
    store
        .complete_generation(c, 1, &again)
        .await
        .expect("complete 1 again");
    assert_eq!(
        store.latest_engine_state(c).await.expect("state"),
        Some((1, json!({"generation": 1, "rng": [1, 2, 3]})))
    );
    let front = store.front(c, 1).await.expect("front");
    assert_eq!(
        front,
        vec![
            FrontMember {
                generation: 0,
                index: 0
            },
            FrontMember {
                generation: 1,
                index: 3
            }
        ]
    );
    // A front member from a later generation is refused.
    let err = store
        .complete_generation(
            c,
            0,
            &GenerationSummary {
                engine_state: Some(json!({})),
                hypervolume: None,
                igd: None,
                front: vec![FrontMember {
                    generation: 1,
                    index: 0,
                }],
            },
        )
        .await
        .expect_err("future member");
    assert!(matches!(err, Error::Invalid { .. }));
    let hv = store
        .query_read_only(
            "SELECT generation, hypervolume, front_size, evaluated_count, failed_count \
             FROM hypervolume_by_generation ORDER BY generation",
        )
        .await
        .expect("view");
    assert_eq!(
        hv.rows,
        vec![
            vec![
                Cell::Int(0),
                Cell::Real(1.5),
                Cell::Int(2),
                Cell::Int(4),
                Cell::Int(0)
            ],
            vec![
                Cell::Int(1),
                Cell::Real(2.5),
                Cell::Int(2),
                Cell::Int(4),
                Cell::Int(0)
            ],
            vec![
                Cell::Int(2),
                Cell::Real(3.5),
                Cell::Int(1),
                Cell::Int(0),
                Cell::Int(0)
            ],
        ]
    );
    let empty = store
        .create_campaign(&new_campaign("new"))
        .await
        .expect("create");
    assert!(
        store
            .latest_engine_state(empty)
            .await
            .expect("state")
            .is_none()
    );
    assert_eq!(
        store.last_recorded_generation(empty).await.expect("last"),
        None
    );
}

async fn evaluation_cache(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = populate(&store).await;
    let hit = store
        .cached_evaluation("sim-1", "h1-2")
        .await
        .expect("cache")
        .expect("a hit");
    assert_eq!(hit.row.key, key(c, 1, 2));
    assert_eq!(hit.row.lift_mean_n, Some(4.0));
    assert!(
        store
            .cached_evaluation("sim-2", "h1-2")
            .await
            .expect("cache")
            .is_none()
    );
    assert!(
        store
            .cached_evaluation("sim-1", "nope")
            .await
            .expect("cache")
            .is_none()
    );
    // A failed evaluation is not a cache entry.
    store
        .insert_generation_individuals(c, 2, &[individual(2, 0)])
        .await
        .expect("inds");
    let failed = EvaluationRow {
        status: EvalStatus::Failed,
        error: Some("boom".into()),
        objectives: None,
        lift_mean_n: None,
        ..ok_eval(key(c, 2, 0), 0.0, None)
    };
    store.ingest_evaluations(&[failed]).await.expect("ingest");
    assert!(
        store
            .cached_evaluation("sim-1", "h2-0")
            .await
            .expect("cache")
            .is_none()
    );
    // The whole-generation lookup agrees: hits by hash, misses and failures absent,
    // a hash asked twice answered once.
    let asked: Vec<String> = ["h1-2", "nope", "h2-0", "h1-2"]
        .iter()
        .map(|h| h.to_string())
        .collect();
    let hits = store
        .cached_evaluations("sim-1", &asked)
        .await
        .expect("cache batch");
    assert_eq!(hits.len(), 1, "{:?}", hits.keys());
    assert_eq!(hits["h1-2"].row.key, key(c, 1, 2));
    assert!(
        store
            .cached_evaluations("sim-2", &asked)
            .await
            .expect("cache batch")
            .is_empty()
    );
    assert!(
        store
            .cached_evaluations("sim-1", &[])
            .await
            .expect("cache batch")
            .is_empty()
    );
}

async fn workers_register_and_heartbeat(url: &str) {
    let store = Store::open(url).await.expect("open");
    let mut reg = WorkerRegistration {
        name: "node-1:42".into(),
        host: "node-1".into(),
        sim_version: "sim-1".into(),
        protocol_version: 1,
        threads: 4,
    };
    let w = store.upsert_worker(&reg).await.expect("register");
    reg.threads = 8;
    assert_eq!(store.upsert_worker(&reg).await.expect("re-register"), w);
    store.heartbeat(w).await.expect("heartbeat");
    let all = store.list_workers().await.expect("list");
    assert_eq!(all.len(), 1);
    assert_eq!(all[0].registration, reg);
    assert!(is_iso_utc(&all[0].last_heartbeat_at));
    assert!(all[0].last_heartbeat_at >= all[0].registered_at);
    assert!(matches!(
        store.heartbeat(store::WorkerId(w.0 + 100)).await,
        Err(Error::NotFound { .. })
    ));
    reg.threads = 0;
    assert!(store.upsert_worker(&reg).await.is_err());
    // Evaluations can name their worker.
    let c = store
        .create_campaign(&new_campaign("a"))
        .await
        .expect("create");
    store
        .insert_generation_individuals(c, 0, &[individual(0, 0)])
        .await
        .expect("inds");
    store
        .ingest_evaluations(&[ok_eval(key(c, 0, 0), 1.0, Some(w))])
        .await
        .expect("ingest");
    let e = store.evaluations_for_generation(c, 0).await.expect("read");
    assert_eq!(e[0].row.worker, Some(w));
}

async fn transfers_and_transfer_gap(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = populate(&store).await;
    let gap = store
        .query_read_only(
            "SELECT l_s_n, l_r_n, l_max_n, str, c_ms, emulated FROM transfer_gap \
             WHERE campaign_id = 1 ORDER BY transfer_id",
        )
        .await
        .expect("view");
    assert_eq!(c.0, 1);
    // STR = (L_R − L_S) / L_max with L_max = 4 N.
    let expected = [(1.0, 0.8, -0.05), (2.0, 2.2, 0.05), (4.0, 1.0, -0.75)];
    assert_eq!(gap.rows.len(), 3);
    for (row, (ls, lr, str_)) in gap.rows.iter().zip(expected) {
        let real = |c: &Cell| match c {
            Cell::Real(x) => *x,
            other => panic!("expected a real, got {other:?}"),
        };
        assert_eq!(real(&row[0]), ls);
        assert_eq!(real(&row[1]), lr);
        assert_eq!(real(&row[2]), 4.0);
        assert!((real(&row[3]) - str_).abs() < 1e-12, "{row:?}");
    }
    let emulated: Vec<bool> = gap
        .rows
        .iter()
        .map(|r| match &r[5] {
            Cell::Int(i) => *i == 1,
            Cell::Bool(b) => *b,
            other => panic!("emulated is {other:?}"),
        })
        .collect();
    assert_eq!(emulated, [false, false, true]);

    // Life cycle of one transfer.
    let t = store
        .create_transfer(&store::NewTransfer {
            source: None,
            design_wing: json!({"span_m": 0.12}),
            sim_lift_mean_n: 0.5,
            c_ms: None,
            rig: "rig-b".into(),
        })
        .await
        .expect("create");
    let row = store.get_transfer(t).await.expect("get");
    assert_eq!(row.status, TransferStatus::Queued);
    assert_eq!(row.steps, json!([]));
    assert!(row.result.is_none() && row.job.source.is_none());
    let steps = json!([{"step": "build", "done": true}]);
    store
        .update_transfer(t, TransferStatus::AwaitingOperator, Some(&steps), None)
        .await
        .expect("update");
    store
        .update_transfer(t, TransferStatus::Failed, None, Some("sensor saturated"))
        .await
        .expect("update");
    let row = store.get_transfer(t).await.expect("get");
    assert_eq!(row.status, TransferStatus::Failed);
    assert_eq!(row.steps, steps);
    assert_eq!(row.reason.as_deref(), Some("sensor saturated"));
    let measured = store.get_transfer(store::TransferId(3)).await.expect("get");
    let result = measured.result.expect("measured");
    assert!(result.emulated);
    assert_eq!(result.lift_mean_n, 1.0);
    assert_eq!(measured.job.source, Some(key(c, 1, 2)));
    assert!(measured.measured_at.as_deref().is_some_and(is_iso_utc));
    assert!(matches!(
        store.get_transfer(store::TransferId(99)).await,
        Err(Error::NotFound { .. })
    ));
}

async fn latest_front_view(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let r = store
        .query_read_only(
            "SELECT generation, member_generation, member_idx, lift_mean_n, power_mean_w, \
             blades, span_m, c_ms FROM latest_front ORDER BY member_generation, member_idx",
        )
        .await
        .expect("view");
    // Newest generation (1): members 0/0 (lift 1 N) and 1/3 (lift 5 N).
    assert_eq!(r.rows.len(), 2);
    assert_eq!(
        r.rows[0][..4],
        [Cell::Int(1), Cell::Int(0), Cell::Int(0), Cell::Real(1.0)]
    );
    assert_eq!(
        r.rows[1][..5],
        [
            Cell::Int(1),
            Cell::Int(1),
            Cell::Int(3),
            Cell::Real(5.0),
            Cell::Real(10.0)
        ]
    );
    let ind = individual(1, 3);
    assert_eq!(r.rows[1][5], Cell::Int(i64::from(ind.blades.expect("b"))));
    assert_eq!(r.rows[1][7], Cell::Real(ind.c_ms.expect("c_ms")));
}

async fn events_are_append_only(url: &str) {
    let store = Store::open(url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("a"))
        .await
        .expect("create");
    let e1 = store
        .log_event(
            Some(c),
            "alice/submitter",
            "campaign.submitted",
            &json!({"by": "test"}),
        )
        .await
        .expect("log");
    let e2 = store
        .log_event(None, "worker:node-1", "worker.registered", &json!({}))
        .await
        .expect("log");
    assert!(e2 > e1);
    let mine = store.events(Some(c)).await.expect("events");
    assert_eq!(mine.len(), 2);
    // Creating the campaign recorded its own event first.
    assert_eq!(
        (mine[0].kind.as_str(), mine[0].actor.as_str()),
        ("campaign.created", "coordinator")
    );
    assert_eq!(
        mine[0].detail,
        json!({"name": "a", "seed": 7, "sim_version": "sim-1"})
    );
    assert_eq!(mine[1].kind, "campaign.submitted");
    assert_eq!(mine[1].detail, json!({"by": "test"}));
    assert_eq!(store.events(None).await.expect("events").len(), 3);
    // Completing it records campaign.completed, once however often it is set.
    store
        .set_campaign_status(c, CampaignStatus::Running)
        .await
        .expect("running");
    for _ in 0..2 {
        store
            .set_campaign_status(c, CampaignStatus::Completed)
            .await
            .expect("completed");
    }
    let kinds: Vec<String> = store
        .events(Some(c))
        .await
        .expect("events")
        .into_iter()
        .map(|e| e.kind)
        .collect();
    assert_eq!(
        kinds,
        [
            "campaign.created",
            "campaign.submitted",
            "campaign.completed"
        ]
    );
    // Even a writer connection cannot rewrite history.
    let sql_update = "UPDATE events SET kind = 'x'";
    let sql_delete = "DELETE FROM events";
    for sql in [sql_update, sql_delete] {
        let r = if url.starts_with("postgres") {
            let pool = sqlx::PgPool::connect(url).await.expect("connect");
            sqlx::query(sql).execute(&pool).await.map(|_| ())
        } else {
            let pool = sqlx::SqlitePool::connect(url).await.expect("connect");
            sqlx::query(sql).execute(&pool).await.map(|_| ())
        };
        let err = r.expect_err("append-only");
        assert!(err.to_string().contains("append-only"), "{err}");
    }
    assert_eq!(store.events(None).await.expect("events").len(), 4);
}

async fn query_is_typed(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let ro = Store::open_read_only(url).await.expect("read-only");
    let r = ro
        .query_read_only(
            "SELECT campaign_id, name, seed, config_json, finished_at, 2.5 AS x \
             FROM campaigns",
        )
        .await
        .expect("query");
    assert_eq!(
        r.columns,
        [
            "campaign_id",
            "name",
            "seed",
            "config_json",
            "finished_at",
            "x"
        ]
    );
    assert_eq!(r.rows[0][0], Cell::Int(1));
    assert_eq!(r.rows[0][1], Cell::Text("demo".into()));
    assert_eq!(r.rows[0][2], Cell::Int(7));
    assert_eq!(
        r.rows[0][3],
        Cell::Json(json!({"seed": 7, "nsga": {"population": 4}}))
    );
    assert_eq!(r.rows[0][4], Cell::Null);
    assert_eq!(r.rows[0][5], Cell::Real(2.5));
    let empty = ro
        .query_read_only("SELECT name FROM campaigns WHERE campaign_id < 0")
        .await
        .expect("query");
    assert_eq!(empty.columns, ["name"]);
    assert!(empty.rows.is_empty());
    // A row limit reads only that many rows and says whether there were more.
    let series = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < 1000) \
                  SELECT i FROM n";
    let (first, more) = ro
        .query_read_only_rows(series, Some(3))
        .await
        .expect("limited");
    assert_eq!(first.columns, ["i"]);
    assert_eq!(first.rows, [[Cell::Int(1)], [Cell::Int(2)], [Cell::Int(3)]]);
    assert!(more);
    for (limit, rows, more) in [
        (Some(1000), 1000, false),
        (Some(999), 999, true),
        (None, 1000, false),
    ] {
        let (r, m) = ro
            .query_read_only_rows(series, limit)
            .await
            .expect("limited");
        assert_eq!((r.rows.len(), m), (rows, more), "limit {limit:?}");
    }
    let (none, more) = ro
        .query_read_only_rows("SELECT name FROM campaigns WHERE campaign_id < 0", Some(0))
        .await
        .expect("empty, limit 0");
    assert_eq!(
        (none.columns, none.rows.len(), more),
        (vec!["name".to_string()], 0, false)
    );
    let (zero, more) = ro
        .query_read_only_rows(series, Some(0))
        .await
        .expect("limit 0");
    assert_eq!((zero.rows.len(), more), (0, true));
    // The connection is fine after a result left unread.
    assert_eq!(counts(&ro).await.len(), 4);
}

async fn counts(store: &Store) -> Vec<Cell> {
    store
        .query_read_only(
            "SELECT (SELECT COUNT(*) FROM campaigns), (SELECT COUNT(*) FROM evaluations), \
             (SELECT COUNT(*) FROM transfers), (SELECT COUNT(*) FROM events)",
        )
        .await
        .expect("counts")
        .rows
        .remove(0)
}

async fn query_refuses_writes(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let before = counts(&store).await;
    let ro = Store::open_read_only(url).await.expect("read-only");
    let pg = url.starts_with("postgres");
    let attempts: Vec<&str> = vec![
        "DROP TABLE evaluations",
        "DELETE FROM campaigns",
        "  -- a comment first\n  delete from campaigns",
        "INSERT INTO events (actor, kind) VALUES ('me', 'x')",
        "PRAGMA query_only=OFF; DELETE FROM campaigns",
        "ATTACH DATABASE '/tmp/flapfarm-attack.db' AS x",
        "SELECT 1; DELETE FROM campaigns",
        "SELECT 1; COMMIT; DROP TABLE campaigns",
        "/* hidden */ UPDATE transfers SET lift_mean_n = 0",
        "CREATE TABLE t (x INTEGER)",
        "BEGIN; DROP TABLE campaigns",
        // These pass the statement check and are refused by the database itself.
        if pg {
            "WITH d AS (DELETE FROM transfers RETURNING *) SELECT * FROM d"
        } else {
            "WITH x AS (SELECT 1) DELETE FROM transfers"
        },
        "WITH x AS (SELECT 1) INSERT INTO events (actor, kind) SELECT 'me', 'x' FROM x",
        "WITH x AS (SELECT 1) UPDATE campaigns SET name = 'pwned'",
    ];
    for sql in attempts {
        for s in [&ro, &store] {
            let err = s.query_read_only(sql).await.expect_err(sql);
            let msg = err.to_string();
            assert!(
                msg.starts_with("the query path is read-only: "),
                "{sql:?} gave {msg:?}"
            );
            assert_eq!(
                tonic::Status::from(err).code(),
                tonic::Code::PermissionDenied,
                "{sql:?}"
            );
        }
    }
    if pg {
        // A function with side effects is refused inside the read-only transaction.
        let err = ro
            .query_read_only("SELECT nextval('campaigns_campaign_id_seq')")
            .await
            .expect_err("nextval");
        assert!(err.to_string().contains("read-only"), "{err}");
    }
    assert_eq!(counts(&store).await, before);
    assert!(!std::path::Path::new("/tmp/flapfarm-attack.db").exists());
    // The writer still writes after its connection served a refused query.
    store
        .create_campaign(&new_campaign("after"))
        .await
        .expect("write after");
}

async fn query_shows_syntax_errors(url: &str) {
    let store = Store::open(url).await.expect("open");
    let ro = Store::open_read_only(url).await.expect("read-only");
    let err = ro
        .query_read_only("SELECT campaign_id FROM campaigns WHERE WHERE")
        .await
        .expect_err("syntax error");
    let msg = err.to_string();
    assert!(msg.contains("syntax error"), "{msg}");
    assert_eq!(
        tonic::Status::from(err).code(),
        tonic::Code::InvalidArgument
    );
    let err = ro
        .query_read_only("SELECT nope FROM campaigns")
        .await
        .expect_err("unknown column");
    assert!(err.to_string().contains("nope"), "{err}");
    assert_eq!(
        tonic::Status::from(err).code(),
        tonic::Code::InvalidArgument
    );
    // Text that is not SQL at all is a syntax error too, not a refused write (the proto
    // promises INVALID_ARGUMENT for it).
    for (sql, words) in [
        ("SELEKT 1", "\"SELEKT\""),
        ("", "empty"),
        ("  -- only a comment", "empty"),
        ("SELECT 'unterminated", "unterminated quoted text"),
        ("SELECT 1 /* open", "unterminated /* comment"),
        ("(SELECT 1)", "a query starts with one of"),
    ] {
        let err = ro.query_read_only(sql).await.expect_err(sql);
        let msg = err.to_string();
        assert!(msg.contains(words), "{sql:?} gave {msg:?}");
        assert_eq!(
            tonic::Status::from(err).code(),
            tonic::Code::InvalidArgument,
            "{sql:?} gave {msg:?}"
        );
    }
    store.close().await;
}

/// Every ```sql block of docs/schema.md runs on a populated store.
async fn cookbook_queries_run(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let ro = Store::open_read_only(url).await.expect("read-only");
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/schema.md"))
        .expect("docs/schema.md");
    // ```sql runs on both backends; ```sql sqlite / ```sql postgres on one.
    let backend = if url.starts_with("postgres") {
        "postgres"
    } else {
        "sqlite"
    };
    let mut blocks = Vec::new();
    let mut current: Option<String> = None;
    let mut skipping = false;
    for line in doc.lines() {
        let l = line.trim_start();
        if skipping {
            skipping = !l.starts_with("```");
            continue;
        }
        match (&mut current, l) {
            (None, l) if l.starts_with("```sql") => {
                let tag = l["```sql".len()..].trim();
                if tag.is_empty() || tag == backend {
                    current = Some(String::new());
                } else {
                    skipping = true;
                }
            }
            (Some(_), l) if l.starts_with("```") => blocks.extend(current.take()),
            (Some(b), _) => {
                b.push_str(line);
                b.push('\n');
            }
            _ => {}
        }
    }
    assert!(
        blocks.len() >= 8,
        "the cookbook has {} queries",
        blocks.len()
    );
    for sql in &blocks {
        let r = ro
            .query_read_only(sql)
            .await
            .unwrap_or_else(|e| panic!("cookbook query failed: {e}\n{sql}"));
        assert!(
            !r.rows.is_empty(),
            "cookbook query returned no rows on the demo:\n{sql}"
        );
    }
}
