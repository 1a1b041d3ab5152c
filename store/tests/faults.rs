//! Faults: each gives a clear error, and nothing already stored is lost or corrupted.
//! Unreachable databases, a schema newer than the binary, a read-only or full SQLite
//! file, and a process killed with SIGKILL in the middle of its batches. Transient
//! faults (a busy file, a dropped connection, a serialisation failure) are told from the
//! rest, and retried until the retry budget is spent.

use flapfarm_tests::both_backends;
use flapfarm_tests::testdb as store_support;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use store::Error;
use store::{Cell, EvaluationRow, OpenOptions, Store};
use store_support::{individual, key, new_campaign, ok_eval, populate};

both_backends!(
    newer_schema_is_refused,
    an_older_schema_is_refused_by_a_reader
);

async fn count(store: &Store, sql: &str) -> i64 {
    match store.query_read_only(sql).await.expect("count").rows[0][0] {
        Cell::Int(n) => n,
        ref other => panic!("count is {other:?}"),
    }
}

async fn newer_schema_is_refused(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let binary = store.binary_schema_version();
    let future = 29_991_231_000_000_i64;
    let insert = "INSERT INTO _sqlx_migrations \
                  (version, description, success, checksum, execution_time) \
                  VALUES ($1, 'from the future', TRUE, $2, 0)";
    let checksum = vec![0u8; 48];
    if url.starts_with("postgres") {
        let pool = sqlx::PgPool::connect(url).await.expect("connect");
        sqlx::query(insert)
            .bind(future)
            .bind(checksum)
            .execute(&pool)
            .await
            .expect("fake a newer migration");
        pool.close().await;
    } else {
        let pool = sqlx::SqlitePool::connect(url).await.expect("connect");
        sqlx::query(insert)
            .bind(future)
            .bind(checksum)
            .execute(&pool)
            .await
            .expect("fake a newer migration");
        pool.close().await;
    }
    store.close().await;
    let err = Store::open(url).await.expect_err("a newer schema");
    let msg = err.to_string();
    assert!(matches!(err, Error::SchemaTooNew { .. }), "{msg}");
    assert!(
        msg.contains(&future.to_string()) && msg.contains(&binary.to_string()),
        "{msg}"
    );
    // Nothing was touched: the data is all there.
    let ro = Store::open_read_only(url).await.expect("read-only");
    assert_eq!(count(&ro, "SELECT COUNT(*) FROM evaluations").await, 8);
    assert_eq!(count(&ro, "SELECT COUNT(*) FROM transfers").await, 3);
}

/// A reader cannot migrate, so it refuses a store whose newest migration is missing, in
/// one sentence; with the migration back in place it opens the store, nothing lost.
async fn an_older_schema_is_refused_by_a_reader(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let binary = store.binary_schema_version();
    store.close().await;
    // Hide the newest migration, as in a store written by the previous flapfarm.
    set_version(url, binary, -binary).await;
    let err = Store::open_read_only(url)
        .await
        .expect_err("an older schema");
    let msg = err.to_string();
    assert!(matches!(err, Error::SchemaTooOld { .. }), "{msg}");
    assert!(
        msg.contains(&binary.to_string()) && msg.contains("flapfarm run"),
        "{msg}"
    );
    set_version(url, -binary, binary).await;
    let ro = Store::open_read_only(url)
        .await
        .expect("read-only once current");
    assert_eq!(count(&ro, "SELECT COUNT(*) FROM evaluations").await, 8);
}

/// Renumber one recorded migration.
async fn set_version(url: &str, from: i64, to: i64) {
    let sql = "UPDATE _sqlx_migrations SET version = $1 WHERE version = $2";
    if url.starts_with("postgres") {
        let pool = sqlx::PgPool::connect(url).await.expect("connect");
        sqlx::query(sql)
            .bind(to)
            .bind(from)
            .execute(&pool)
            .await
            .expect("renumber");
        pool.close().await;
    } else {
        let pool = sqlx::SqlitePool::connect(url).await.expect("connect");
        sqlx::query(sql)
            .bind(to)
            .bind(from)
            .execute(&pool)
            .await
            .expect("renumber");
        pool.close().await;
    }
}

#[tokio::test]
async fn unreachable_postgres_is_a_clear_error() {
    let opts = OpenOptions {
        timeout_s: 2.0,
        ..OpenOptions::default()
    };
    let t0 = Instant::now();
    let err = Store::open_with("postgres://postgres:secret@127.0.0.1:1/test", &opts)
        .await
        .expect_err("nothing listens on port 1");
    let msg = err.to_string();
    assert!(matches!(err, Error::StoreOpen { .. }), "{msg}");
    assert!(
        msg.starts_with("cannot open the store at postgres://postgres:***@127.0.0.1:1/test"),
        "{msg}"
    );
    assert!(!msg.contains("secret"), "the password leaked: {msg}");
    assert!(t0.elapsed() < Duration::from_secs(30));
    let err = Store::open("postgres://[bad").await.expect_err("bad URL");
    assert!(matches!(err, Error::StoreOpen { .. }), "{err}");
}

#[tokio::test]
async fn unreachable_sqlite_is_a_clear_error() {
    let err = Store::open("/nonexistent-dir/flapfarm/store.db")
        .await
        .expect_err("no such directory");
    assert!(matches!(err, Error::StoreOpen { .. }), "{err}");
    assert!(
        err.to_string()
            .contains("/nonexistent-dir/flapfarm/store.db"),
        "{err}"
    );
    let db = store_support::sqlite();
    let err = Store::open_read_only(&db.url)
        .await
        .expect_err("read-only never creates");
    assert!(matches!(err, Error::NotFound { .. }), "{err}");
    assert!(!db.path().exists());
}

#[tokio::test]
async fn read_only_sqlite_is_refused_for_writing_and_still_readable() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.expect("open");
    populate(&store).await;
    store.close().await;
    // A read-only open mode: the writer refuses up front, not at its first write.
    let err = Store::open(&format!("{}?mode=ro", db.url))
        .await
        .expect_err("read-only file");
    assert!(matches!(err, Error::StoreReadOnly { .. }), "{err}");
    assert!(err.to_string().contains("read-only"), "{err}");

    // File permissions, where the OS enforces them (not for root).
    use std::os::unix::fs::PermissionsExt;
    let path = db.path();
    let dir = path.parent().expect("a parent").to_path_buf();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o444)).expect("chmod");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o555)).expect("chmod");
    let enforced = std::fs::OpenOptions::new().write(true).open(&path).is_err();
    if enforced {
        let err = Store::open(&db.url).await.expect_err("read-only file");
        assert!(
            matches!(err, Error::StoreReadOnly { .. } | Error::StoreOpen { .. }),
            "{err}"
        );
    } else {
        eprintln!("running as root: file permissions are not enforced, checked mode=ro only");
    }
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let store = Store::open(&db.url).await.expect("writable again");
    assert_eq!(count(&store, "SELECT COUNT(*) FROM evaluations").await, 8);
    assert_eq!(store.integrity_check().await.expect("check"), "ok");
}

fn batch(c: store::CampaignId, generation: u32, n: u32) -> Vec<EvaluationRow> {
    (0..n)
        .map(|i| {
            let mut r = ok_eval(key(c, generation, i), 1.0 + f64::from(i), None);
            r.diagnostics = Some(serde_json::json!({"padding": "x".repeat(200)}).into());
            r
        })
        .collect()
}

/// A second connection that holds SQLite's write lock until dropped or released.
async fn hold_write_lock(url: &str) -> sqlx::SqliteConnection {
    use sqlx::Connection;
    let mut c = sqlx::SqliteConnection::connect(url).await.expect("connect");
    sqlx::raw_sql("BEGIN IMMEDIATE")
        .execute(&mut c)
        .await
        .expect("take the write lock");
    c
}

#[tokio::test]
async fn a_busy_sqlite_file_is_retried_until_it_is_free_and_then_given_up_on() {
    let db = store_support::sqlite();
    let setup = Store::open(&db.url).await.expect("open");
    let c = setup.create_campaign(&new_campaign("busy")).await.unwrap();
    let inds: Vec<_> = (0..4).map(|i| individual(0, i)).collect();
    setup
        .insert_generation_individuals(c, 0, &inds)
        .await
        .unwrap();
    setup.close().await;
    let evaluations = "SELECT count(*) FROM evaluations";

    // A 0.1 s busy timeout: every attempt under the lock fails at once, BUSY.
    let patient = OpenOptions {
        timeout_s: 0.1,
        retry_budget_s: 60.0,
        ..OpenOptions::default()
    };
    let store = Store::open_with(&db.url, &patient).await.expect("open");
    let mut lock = hold_write_lock(&db.url).await;
    let writer = store.clone();
    let rows = batch(c, 0, 2);
    let ingest = tokio::spawn(async move { writer.ingest_evaluations(&rows).await });
    // Long enough for attempts to fail on the lock (not an assertion of speed).
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert!(!ingest.is_finished(), "the write did not wait for the lock");
    sqlx::raw_sql("ROLLBACK").execute(&mut lock).await.unwrap();
    let report = ingest.await.unwrap().expect("stored once the file is free");
    assert_eq!(report.inserted, 2);
    assert_eq!(count(&store, evaluations).await, 2);

    // A zero budget gives up at the first busy answer: UNAVAILABLE, nothing stored.
    let impatient = OpenOptions {
        timeout_s: 0.1,
        retry_budget_s: 0.0,
        ..OpenOptions::default()
    };
    let store = Store::open_with(&db.url, &impatient).await.expect("open");
    let lock = hold_write_lock(&db.url).await;
    let err = store
        .ingest_evaluations(&batch(c, 0, 4))
        .await
        .expect_err("the file is locked");
    assert!(
        matches!(err, Error::Unavailable { attempts: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("ingesting evaluations"), "{err}");
    assert_eq!(tonic::Status::from(err).code(), tonic::Code::Unavailable);
    drop(lock);
    assert_eq!(count(&store, evaluations).await, 2);
}

#[tokio::test]
async fn full_sqlite_fails_the_batch_and_keeps_the_rest() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("full"))
        .await
        .expect("create");
    let pages = count(&store, "SELECT page_count FROM pragma_page_count()").await;
    store.close().await;
    // Room for a little more than the schema.
    let opts = OpenOptions {
        sqlite_max_page_count: Some(u64::try_from(pages).expect("positive") + 60),
        ..OpenOptions::default()
    };
    let store = Store::open_with(&db.url, &opts).await.expect("open capped");
    let mut committed = 0;
    let mut error = None;
    for g in 0..1000u32 {
        let inds: Vec<_> = (0..50).map(|i| individual(g, i)).collect();
        if let Err(e) = store.insert_generation_individuals(c, g, &inds).await {
            error = Some(e);
            break;
        }
        match store.ingest_evaluations(&batch(c, g, 50)).await {
            Ok(r) => {
                assert_eq!(r.inserted, 50);
                committed += 1;
            }
            Err(e) => {
                error = Some(e);
                break;
            }
        }
    }
    let err = error.expect("the page limit is reached");
    assert!(matches!(err, Error::StoreFull { .. }), "{err}");
    assert!(err.to_string().contains("full"), "{err}");
    assert!(committed > 0, "at least one batch fits");
    store.close().await;

    let store = Store::open(&db.url).await.expect("reopen uncapped");
    assert_eq!(store.integrity_check().await.expect("check"), "ok");
    assert_eq!(
        count(&store, "SELECT COUNT(*) FROM evaluations").await,
        50 * committed
    );
    // Every generation has all of its evaluations or none.
    let partial = count(
        &store,
        "SELECT COUNT(*) FROM (SELECT generation, COUNT(*) AS n FROM evaluations \
         GROUP BY generation HAVING COUNT(*) <> 50) AS x",
    )
    .await;
    assert_eq!(partial, 0);
    // And the store works again once there is room.
    let g = u32::try_from(committed).expect("small");
    let inds: Vec<_> = (0..50).map(|i| individual(g, i)).collect();
    store
        .insert_generation_individuals(c, g, &inds)
        .await
        .expect("room again");
    let r = store
        .ingest_evaluations(&batch(c, g, 50))
        .await
        .expect("room again");
    assert_eq!(r.inserted, 50);
}

const CHILD_ENV: &str = "FLAPFARM_KILL_TEST_DB";
const BATCH: i64 = 400;

/// Not a test: the child process of `sigkill_mid_batch_loses_nothing`. It ingests
/// generation after generation of `BATCH` evaluations, one transaction each, and prints
/// `committed <g>` after each commit, until it is killed.
#[test]
#[ignore = "run only as the child of sigkill_mid_batch_loses_nothing"]
fn sigkill_child() {
    let Ok(url) = std::env::var(CHILD_ENV) else {
        panic!("{CHILD_ENV} is not set: this is the child of sigkill_mid_batch_loses_nothing");
    };
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let store = Store::open(&url).await.expect("child open");
        let c = match store.list_campaigns().await.expect("list").first() {
            Some(c) => c.id,
            None => store
                .create_campaign(&new_campaign("kill"))
                .await
                .expect("create"),
        };
        let mut g = match store
            .query_read_only("SELECT COALESCE(MAX(generation) + 1, 0) FROM evaluations")
            .await
            .expect("next generation")
            .rows[0][0]
        {
            Cell::Int(n) => u32::try_from(n).expect("small"),
            ref other => panic!("{other:?}"),
        };
        loop {
            let inds: Vec<_> = (0..BATCH as u32).map(|i| individual(g, i)).collect();
            store
                .insert_generation_individuals(c, g, &inds)
                .await
                .expect("individuals");
            store
                .ingest_evaluations(&batch(c, g, BATCH as u32))
                .await
                .expect("ingest");
            println!("committed {g}");
            g += 1;
        }
    });
}

#[tokio::test]
async fn sigkill_mid_batch_loses_nothing() {
    let db = store_support::sqlite();
    let exe = std::env::current_exe().expect("the test binary");
    let mut acknowledged = Vec::new();
    for round in 0..3u64 {
        let mut child = Command::new(&exe)
            .args([
                "--exact",
                "sigkill_child",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, &db.url)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn the child");
        let stdout = child.stdout.take().expect("piped stdout");
        let mut lines = BufReader::new(stdout).lines();
        // Wait for a few commits, then a little more so the kill lands mid-batch.
        let mut seen = 0;
        while seen < 2 + round {
            match lines.next() {
                Some(Ok(l)) if l.starts_with("committed ") => {
                    acknowledged.push(l["committed ".len()..].parse::<i64>().expect("a number"));
                    seen += 1;
                }
                Some(Ok(_)) => {}
                _ => panic!("the child stopped before committing"),
            }
        }
        std::thread::sleep(Duration::from_millis(7 * (round + 1)));
        child.kill().expect("SIGKILL");
        let status = child.wait().expect("reap");
        assert!(!status.success());
        // Lines printed before the kill are commits too.
        for l in lines.map_while(|l| l.ok()) {
            if let Some(n) = l.strip_prefix("committed ") {
                acknowledged.push(n.parse().expect("a number"));
            }
        }
    }
    let store = Store::open(&db.url).await.expect("reopen after SIGKILL");
    assert_eq!(store.integrity_check().await.expect("check"), "ok");
    // Every acknowledged batch is complete...
    for g in &acknowledged {
        let n = count(
            &store,
            &format!("SELECT COUNT(*) FROM evaluations WHERE generation = {g}"),
        )
        .await;
        assert_eq!(n, BATCH, "generation {g} was acknowledged but has {n} rows");
    }
    // ...and no generation holds part of a batch.
    let partial = count(
        &store,
        &format!(
            "SELECT COUNT(*) FROM (SELECT generation FROM evaluations GROUP BY generation \
             HAVING COUNT(*) <> {BATCH}) AS x"
        ),
    )
    .await;
    assert_eq!(partial, 0);
    let inds_partial = count(
        &store,
        &format!(
            "SELECT COUNT(*) FROM (SELECT generation FROM individuals GROUP BY generation \
             HAVING COUNT(*) <> {BATCH}) AS x"
        ),
    )
    .await;
    assert_eq!(inds_partial, 0);
    assert!(acknowledged.len() >= 9, "{acknowledged:?}");
}

#[test]
fn connection_faults_are_transient_and_the_rest_is_not() {
    let db = |cause| Error::Database {
        op: "testing".into(),
        cause,
    };
    let reset = std::io::Error::from(std::io::ErrorKind::ConnectionReset);
    assert!(db(sqlx::Error::Io(reset)).is_transient());
    assert!(db(sqlx::Error::PoolTimedOut).is_transient());
    assert!(!db(sqlx::Error::PoolClosed).is_transient());
    assert!(!db(sqlx::Error::RowNotFound).is_transient());
    assert!(!Error::invalid("x", "y").is_transient());
}

#[tokio::test]
#[cfg_attr(
    not(pg_tests),
    ignore = "needs PostgreSQL: build and run with DATABASE_URL set"
)]
async fn postgres_errors_are_transient_by_their_sqlstate() {
    use sqlx::Connection;
    let db = store_support::postgres().await;
    let mut c = sqlx::PgConnection::connect(&db.url).await.unwrap();
    let fault = |cause| Error::Database {
        op: "testing".into(),
        cause,
    };
    for (code, transient) in [
        ("40001", true),
        ("40P01", true),
        ("57P01", true),
        ("57P03", true),
        ("08006", true),
        ("53300", true),
        ("23505", false),
        ("42501", false),
        ("22012", false),
    ] {
        let raise = format!("DO $$ BEGIN RAISE EXCEPTION 'test' USING ERRCODE = '{code}'; END $$");
        let e = sqlx::raw_sql(sqlx::AssertSqlSafe(raise))
            .execute(&mut c)
            .await
            .expect_err("raised");
        let e = fault(e);
        assert_eq!(e.is_transient(), transient, "{code}: {e}");
    }

    // A session terminated under its running statement.
    let mut victim = sqlx::PgConnection::connect(&db.url).await.unwrap();
    let pid: i32 = sqlx::query_scalar("SELECT pg_backend_pid()")
        .fetch_one(&mut victim)
        .await
        .unwrap();
    let sleeper = tokio::spawn(async move {
        sqlx::query("SELECT pg_sleep(60)")
            .execute(&mut victim)
            .await
            .map(drop)
    });
    loop {
        let running: bool = sqlx::query_scalar(
            "SELECT EXISTS (SELECT 1 FROM pg_stat_activity WHERE pid = $1 \
             AND state = 'active' AND query LIKE '%pg_sleep%')",
        )
        .bind(pid)
        .fetch_one(&mut c)
        .await
        .unwrap();
        if running {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    sqlx::query("SELECT pg_terminate_backend($1)")
        .bind(pid)
        .execute(&mut c)
        .await
        .unwrap();
    let e = fault(sleeper.await.unwrap().expect_err("terminated"));
    assert!(e.is_transient(), "{e}");
}
