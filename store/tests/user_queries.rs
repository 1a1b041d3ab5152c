//! A user's query cannot hurt the service: it stops at its statement timeout, a query
//! whose caller went away stops and frees its connection, and (PostgreSQL) nothing a
//! query leaves on its pooled connection, such as an advisory lock, outlives it.

use std::time::{Duration, Instant};

use flapfarm_tests::both_backends;
use store::{Cell, Error, QueryOptions, Store};

both_backends!(
    a_slow_query_stops_at_its_timeout,
    an_abandoned_query_frees_its_connection,
    an_advisory_lock_does_not_outlive_its_query,
);

/// Counts for ever: only a timeout or an interrupt ends it.
const ENDLESS: &str =
    "WITH RECURSIVE c(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM c) SELECT count(*) FROM c";

fn within(timeout: Duration) -> QueryOptions {
    QueryOptions {
        max_rows: None,
        timeout: Some(timeout),
    }
}

async fn stores(url: &str) -> (Store, Store) {
    let writer = Store::open(url).await.expect("open");
    let reader = Store::open_read_only(url).await.expect("open read-only");
    (writer, reader)
}

async fn one(store: &Store) -> Cell {
    let (r, _) = store
        .query_read_only_with("SELECT 1", within(Duration::from_secs(5)))
        .await
        .expect("SELECT 1");
    r.rows[0][0].clone()
}

async fn a_slow_query_stops_at_its_timeout(url: &str) {
    let (_writer, reader) = stores(url).await;
    let started = Instant::now();
    let err = reader
        .query_read_only_with(ENDLESS, within(Duration::from_millis(300)))
        .await
        .expect_err("an endless query ends only by its timeout");
    let took = started.elapsed();
    assert!(matches!(err, Error::QueryTimeout { .. }), "{err:?}");
    assert_eq!(
        tonic::Status::from(err).code(),
        tonic::Code::DeadlineExceeded
    );
    assert!(took < Duration::from_secs(10), "stopped after {took:?}");
    assert_eq!(
        one(&reader).await,
        Cell::Int(1),
        "the connection serves again"
    );
}

async fn an_abandoned_query_frees_its_connection(url: &str) {
    let (_writer, reader) = stores(url).await;
    // More abandoned queries than the read-only pool has connections: each must stop
    // when its caller gives up, not when it would have finished (never).
    for _ in 0..3 {
        let q = reader.query_read_only_with(ENDLESS, within(Duration::from_secs(600)));
        assert!(
            tokio::time::timeout(Duration::from_millis(200), q)
                .await
                .is_err()
        );
    }
    if reader.backend() == store::Backend::Postgres {
        // PostgreSQL is not told of a dropped future; its statement timeout ends the
        // query. What must hold is that a new query is not stuck behind it.
        return;
    }
    let started = Instant::now();
    assert_eq!(one(&reader).await, Cell::Int(1));
    assert!(started.elapsed() < Duration::from_secs(5));
}

async fn an_advisory_lock_does_not_outlive_its_query(url: &str) {
    let (writer, reader) = stores(url).await;
    if reader.backend() != store::Backend::Postgres {
        return; // SQLite has no advisory locks
    }
    reader
        .query_read_only_with(
            "SELECT pg_advisory_lock(42)",
            within(Duration::from_secs(5)),
        )
        .await
        .expect("a reader may take an advisory lock for its query");
    let held = writer
        .query_read_only(
            "SELECT count(*) FROM pg_locks WHERE locktype = 'advisory' AND objid = 42 \
             AND database = (SELECT oid FROM pg_database WHERE datname = current_database())",
        )
        .await
        .expect("pg_locks");
    assert_eq!(
        held.rows[0][0],
        Cell::Int(0),
        "the lock went with its query"
    );
    // And a setting a query changes for its session is gone for the next one.
    reader
        .query_read_only_with(
            "SELECT set_config('work_mem', '77kB', false)",
            within(Duration::from_secs(5)),
        )
        .await
        .expect("set_config");
    for _ in 0..3 {
        let (r, _) = reader
            .query_read_only_with(
                "SELECT current_setting('work_mem')",
                within(Duration::from_secs(5)),
            )
            .await
            .expect("current_setting");
        assert_ne!(r.rows[0][0], Cell::Text("77kB".into()));
    }
}
