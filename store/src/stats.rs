//! Planner statistics kept current on PostgreSQL.
//!
//! PostgreSQL plans a query from the statistics `ANALYZE` gathered. A table that was
//! never analysed (a new store, or one bulk-loaded faster than autovacuum wakes up) is
//! planned from guesses: joins on it come out as scans of the whole table, and cost
//! estimates in the millions make PostgreSQL JIT-compile a query it runs in a
//! millisecond. The evaluation-cache lookup is written so that its plan cannot change
//! (see the `ingest` module); for everything else, and for honest estimates, the store
//! analyses `individuals` and `evaluations` itself:
//!
//! * at open, when the rows changed since the last analyse (`pg_stat_user_tables`, the
//!   counter autovacuum reads) are more than [`STALE_FRACTION`] of the table (and at
//!   least [`MIN_ROWS`]);
//! * after ingest, once this process has stored that many rows since its last analyse.
//!
//! `ANALYZE` samples a fixed number of rows whatever the table's size (30,000 at the
//! default statistics target), so its cost stays flat as the store grows; it runs in the
//! background, one at a time, never in the way of an ingest. SQLite needs none of this:
//! its lookups name their join order (see the `ingest` module) and use its indexes
//! without statistics.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use sqlx::postgres::PgPool;

use super::db_err;
use crate::error::Result;

/// Rows changed since the last analyse, as a fraction of the table's rows, above which
/// the statistics count as stale. Autovacuum's default is 0.1 too.
pub const STALE_FRACTION: f64 = 0.1;

/// Fewer changed rows than this never trigger an analyse (a small table is planned well
/// without statistics, and analysing it at every batch would be waste).
pub const MIN_ROWS: u64 = 5_000;

/// The tables whose statistics drive the evaluation-cache lookup.
const TABLES: &str = "individuals, evaluations";

/// What this process knows about the freshness of the statistics, shared by the
/// clones of a store.
#[derive(Debug, Default)]
pub(crate) struct PlannerStats {
    /// Rows stored by this process since the last analyse it ran or checked.
    rows_since: AtomicU64,
    /// Rows in `evaluations` at the last analyse (the table's `reltuples`).
    rows_at_last: AtomicU64,
    /// An analyse is running.
    running: AtomicBool,
}

impl PlannerStats {
    /// The threshold of changed rows for a table of `rows` rows.
    fn threshold(rows: u64) -> u64 {
        MIN_ROWS.max((rows as f64 * STALE_FRACTION) as u64)
    }

    /// Record `rows` newly stored rows; true when that makes the statistics stale and no
    /// analyse is already running (the caller then runs one).
    fn note_rows(&self, rows: u64) -> bool {
        let since = self.rows_since.fetch_add(rows, Ordering::Relaxed) + rows;
        since >= Self::threshold(self.rows_at_last.load(Ordering::Relaxed))
            && !self.running.swap(true, Ordering::AcqRel)
    }
}

/// Rows changed since the last analyse and rows in the table, summed over [`TABLES`].
async fn staleness(pool: &PgPool) -> Result<(u64, u64)> {
    let (changed, rows): (i64, f64) = sqlx::query_as(
        "SELECT COALESCE(SUM(s.n_mod_since_analyze), 0)::bigint, \
                COALESCE(SUM(GREATEST(c.reltuples, 0)), 0)::float8 \
         FROM pg_stat_user_tables s JOIN pg_class c ON c.oid = s.relid \
         WHERE s.schemaname = current_schema() AND s.relname IN ('individuals', 'evaluations')",
    )
    .fetch_one(pool)
    .await
    .map_err(|e| db_err("reading the planner statistics' age", e))?;
    Ok((changed.max(0) as u64, rows as u64))
}

/// `ANALYZE` the lookup tables, then record the table's size.
async fn analyze(pool: &PgPool, stats: &PlannerStats) -> Result<()> {
    let started = std::time::Instant::now();
    sqlx::query(sqlx::AssertSqlSafe(format!("ANALYZE {TABLES}")))
        .execute(pool)
        .await
        .map_err(|e| db_err("analysing the store's tables", e))?;
    let (_, rows) = staleness(pool).await?;
    // The two tables hold about as many rows each: half the sum is one table's size.
    stats.rows_at_last.store(rows / 2, Ordering::Relaxed);
    stats.rows_since.store(0, Ordering::Relaxed);
    tracing::debug!(
        rows = rows / 2,
        seconds = started.elapsed().as_secs_f64(),
        "analysed the store's tables"
    );
    Ok(())
}

/// At open: analyse now if the statistics are missing or stale.
pub(crate) async fn refresh_if_stale(pool: &PgPool, stats: &PlannerStats) -> Result<()> {
    let (changed, rows) = staleness(pool).await?;
    if changed >= PlannerStats::threshold(rows / 2) {
        analyze(pool, stats).await
    } else {
        stats.rows_at_last.store(rows / 2, Ordering::Relaxed);
        Ok(())
    }
}

/// After an ingest of `rows` rows: start a background analyse if they made the
/// statistics stale. An analyse that fails is logged; the next ingest tries again.
pub(crate) fn after_ingest(pool: &PgPool, stats: &Arc<PlannerStats>, rows: u64) {
    if !stats.note_rows(rows) {
        return;
    }
    let pool = pool.clone();
    let stats = Arc::clone(stats);
    tokio::spawn(async move {
        if let Err(e) = analyze(&pool, &stats).await {
            tracing::warn!(error = %e, "cannot analyse the store's tables; the next ingest retries");
        }
        stats.running.store(false, Ordering::Release);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_after_a_tenth_of_the_table_and_one_analyse_at_a_time() {
        let s = PlannerStats::default();
        s.rows_at_last.store(1_000_000, Ordering::Relaxed);
        assert!(!s.note_rows(99_999));
        assert!(s.note_rows(1), "100,000 rows is a tenth of a million");
        assert!(!s.note_rows(1_000_000), "one analyse is already running");
        s.running.store(false, Ordering::Release);
        assert!(s.note_rows(0), "still stale once the running one has ended");
    }

    #[test]
    fn a_small_table_waits_for_min_rows() {
        let s = PlannerStats::default();
        assert!(!s.note_rows(MIN_ROWS - 1));
        assert!(s.note_rows(1));
    }
}
