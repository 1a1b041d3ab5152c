//! Evaluation ingest: results from many workers, written in batches.
//!
//! A batch is atomic: all of it is stored or none of it. Its rows go in as multi-row
//! `INSERT ... VALUES (...), (...)` statements on SQLite (up to
//! [`SQLITE_ROWS_PER_STATEMENT`] rows, under SQLite's bind-parameter limit; a batch that
//! fits in one is that one statement, with no explicit transaction) and as one
//! `INSERT ... SELECT FROM UNNEST($1::bigint[], ...)` per [`PG_ROWS_PER_STATEMENT`] rows on
//! PostgreSQL, in one transaction. Both end in `ON CONFLICT DO NOTHING` on the job key,
//! so a result reported twice (a retried RPC, a worker that was presumed lost) is a no-op
//! and counted as a duplicate, never a second row and never an error.

use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::sync::{Arc, OnceLock};

use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::JsonText;
use super::types::{
    CampaignId, EvalStatus, EvaluationRow, IngestReport, JobKey, StoredEvaluation, Trust, WorkerId,
};
use super::{Store, db_err, to_u32, with_pool};
use crate::error::Result;

/// Rows per multi-row `INSERT` on SQLite, a power of two: 16 binds each, 16,384 in all,
/// under SQLite's 32,766-bind limit.
pub const SQLITE_ROWS_PER_STATEMENT: usize = 1024;
/// Rows per `UNNEST` insert on PostgreSQL.
pub const PG_ROWS_PER_STATEMENT: usize = 10_000;

const COLUMNS: &str = "campaign_id, generation, idx, status, error, objectives_json, \
    lift_mean_n, lift_cycle_sd_n, power_mean_w, peak_torque_nm, peak_twist_rad, \
    diagnostics_json, worker_id, attempt, wall_time_ms, sim_version";
const N_COLUMNS: usize = 16;

/// The SQLite multi-row insert for `rows` rows.
fn sqlite_insert_sql(rows: usize) -> String {
    let mut sql = format!("INSERT INTO evaluations ({COLUMNS}) VALUES ");
    for r in 0..rows {
        if r > 0 {
            sql.push(',');
        }
        sql.push('(');
        for c in 0..N_COLUMNS {
            if c > 0 {
                sql.push(',');
            }
            // Anonymous `?` binds: SQLite looks up every named `$n` in a list, which
            // is quadratic in a statement with thousands of them.
            sql.push('?');
        }
        sql.push(')');
    }
    sql.push_str(" ON CONFLICT (campaign_id, generation, idx) DO NOTHING");
    sql
}

/// How a SQLite batch of `rows` rows is split: `(rows taken, statement size)` pairs, whole
/// statements of [`SQLITE_ROWS_PER_STATEMENT`] rows first, then the rest in one statement
/// of the next power of two, padded by repeating its last row. So only 11 statement texts
/// ever exist and every one stays in the connection's prepared-statement cache (a
/// statement per distinct row count would be prepared anew for most batches), and a batch of up to
/// [`SQLITE_ROWS_PER_STATEMENT`] rows — every Report of a wing campaign — is one
/// statement, which needs no explicit transaction: each round trip to the connection's
/// thread costs ~100 µs of wake-ups, and BEGIN, one statement per power of two and COMMIT
/// were ~5 of them per Report. A repeated row conflicts with its first copy, inserted just
/// before it in the same statement, so `ON CONFLICT DO NOTHING` skips it and it is not
/// counted as inserted.
fn sqlite_chunk_sizes(mut rows: usize) -> impl Iterator<Item = (usize, usize)> {
    std::iter::from_fn(move || {
        let take = rows.min(SQLITE_ROWS_PER_STATEMENT);
        if take == 0 {
            return None;
        }
        rows -= take;
        Some((take, take.next_power_of_two()))
    })
}

/// The SQL text for a statement of `rows` rows, a power of two up to
/// [`SQLITE_ROWS_PER_STATEMENT`] (see [`sqlite_chunk_sizes`]).
fn sqlite_chunk_sql(rows: usize) -> &'static str {
    static SQL: OnceLock<Vec<String>> = OnceLock::new();
    let all = SQL.get_or_init(|| {
        (0..=SQLITE_ROWS_PER_STATEMENT.ilog2())
            .map(|k| sqlite_insert_sql(1 << k))
            .collect()
    });
    assert!(
        rows.is_power_of_two() && rows <= SQLITE_ROWS_PER_STATEMENT,
        "a statement size from sqlite_chunk_sizes"
    );
    &all[rows.ilog2() as usize]
}

const PG_INSERT: &str = "INSERT INTO evaluations (campaign_id, generation, idx, status, error, \
    objectives_json, lift_mean_n, lift_cycle_sd_n, power_mean_w, peak_torque_nm, peak_twist_rad, \
    diagnostics_json, worker_id, attempt, wall_time_ms, sim_version) \
    SELECT c, g, i, s, err, obj::jsonb, l, lsd, p, t, tw, d::jsonb, w, a, wt, sv \
    FROM UNNEST($1::bigint[], $2::bigint[], $3::bigint[], $4::text[], $5::text[], $6::text[], \
    $7::float8[], $8::float8[], $9::float8[], $10::float8[], $11::float8[], $12::text[], \
    $13::bigint[], $14::bigint[], $15::float8[], $16::text[]) \
    AS u(c, g, i, s, err, obj, l, lsd, p, t, tw, d, w, a, wt, sv) \
    ON CONFLICT (campaign_id, generation, idx) DO NOTHING";

/// A row's text columns, ready to bind: the JSON serialised once, and every text as an
/// `Arc<str>`, which sqlx-sqlite 0.9 binds by moving the `Arc` in (a `&str` bind is
/// copied into a fresh `Arc<String>`, two allocations per value on the ingest path).
struct Encoded<'a> {
    row: &'a EvaluationRow,
    status: Arc<str>,
    objectives: Option<Arc<str>>,
    diagnostics: Option<Arc<str>>,
    sim_version: Arc<str>,
}

/// Shared `Arc<str>`s for the values that repeat across a batch (status, simulator
/// version), so each is allocated once per batch, not once per row.
#[derive(Default)]
struct Interner {
    ok: Option<Arc<str>>,
    failed: Option<Arc<str>>,
    sim_version: Option<Arc<str>>,
}

impl Interner {
    fn status(&mut self, status: EvalStatus) -> Arc<str> {
        let slot = match status {
            EvalStatus::Ok => &mut self.ok,
            EvalStatus::Failed => &mut self.failed,
        };
        slot.get_or_insert_with(|| Arc::from(status.as_str()))
            .clone()
    }

    fn sim_version(&mut self, v: &str) -> Arc<str> {
        match &self.sim_version {
            Some(a) if &**a == v => a.clone(),
            _ => {
                let a: Arc<str> = Arc::from(v);
                self.sim_version = Some(a.clone());
                a
            }
        }
    }
}

fn encode<'a>(row: &'a EvaluationRow, interner: &mut Interner) -> Encoded<'a> {
    Encoded {
        row,
        status: interner.status(row.status),
        // Serialising a `Vec<f64>` cannot fail; the diagnostics are text already.
        objectives: row
            .objectives
            .as_ref()
            .map(|o| Arc::from(serde_json::to_string(o).expect("a Vec<f64> always serialises"))),
        diagnostics: row.diagnostics.as_ref().map(JsonText::shared),
        sim_version: interner.sim_version(&row.sim_version),
    }
}

impl Store {
    /// Store a batch of evaluation results in one transaction. Rows whose job key is
    /// already stored (or repeated within the batch) are skipped and counted as
    /// duplicates. Every row is validated first; an invalid row, or an unknown job key
    /// (no such individual), fails the whole batch and stores nothing.
    pub async fn ingest_evaluations(&self, rows: &[EvaluationRow]) -> Result<IngestReport> {
        self.retrying("ingesting evaluations", || {
            self.ingest_evaluations_once(rows)
        })
        .await
    }

    /// One attempt of [`Store::ingest_evaluations`].
    async fn ingest_evaluations_once(&self, rows: &[EvaluationRow]) -> Result<IngestReport> {
        for r in rows {
            r.validate()?;
        }
        if rows.is_empty() {
            return Ok(IngestReport::default());
        }
        let mut interner = Interner::default();
        let encoded: Vec<Encoded<'_>> = rows.iter().map(|r| encode(r, &mut interner)).collect();
        let op = "ingesting evaluations";
        let inserted = match &self.pool {
            super::Pool::Sqlite(pool) => {
                let chunks: Vec<(usize, usize)> = sqlite_chunk_sizes(encoded.len()).collect();
                // One statement is atomic on its own; several share a transaction.
                let mut tx = if chunks.len() > 1 {
                    Some(pool.begin().await.map_err(|e| db_err(op, e))?)
                } else {
                    None
                };
                let mut inserted = 0;
                let mut rest = &encoded[..];
                for (take, size) in chunks {
                    let (chunk, tail) = rest.split_at(take);
                    rest = tail;
                    let padding = std::iter::repeat_n(&chunk[take - 1], size - take);
                    let mut q = sqlx::query(AssertSqlSafe(sqlite_chunk_sql(size)));
                    for e in chunk.iter().chain(padding) {
                        let r = e.row;
                        q = q
                            .bind(r.key.campaign.0)
                            .bind(i64::from(r.key.generation))
                            .bind(i64::from(r.key.index))
                            .bind(e.status.clone())
                            .bind(r.error.as_deref())
                            .bind(e.objectives.clone())
                            .bind(r.lift_mean_n)
                            .bind(r.lift_cycle_sd_n)
                            .bind(r.power_mean_w)
                            .bind(r.peak_torque_nm)
                            .bind(r.peak_twist_rad)
                            .bind(e.diagnostics.clone())
                            .bind(r.worker.map(|w| w.0))
                            .bind(i64::from(r.attempt))
                            .bind(r.wall_time_ms)
                            .bind(e.sim_version.clone());
                    }
                    let done = match tx.as_mut() {
                        Some(tx) => q.execute(&mut **tx).await,
                        None => q.execute(pool).await,
                    };
                    inserted += done.map_err(|e| db_err(op, e))?.rows_affected();
                }
                if let Some(tx) = tx {
                    tx.commit().await.map_err(|e| db_err(op, e))?;
                }
                inserted
            }
            super::Pool::Postgres(pool) => {
                let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
                let mut inserted = 0;
                for chunk in encoded.chunks(PG_ROWS_PER_STATEMENT) {
                    let col = |f: &dyn Fn(&Encoded<'_>) -> i64| -> Vec<i64> {
                        chunk.iter().map(f).collect()
                    };
                    let fcol = |f: &dyn Fn(&EvaluationRow) -> Option<f64>| -> Vec<Option<f64>> {
                        chunk.iter().map(|e| f(e.row)).collect()
                    };
                    let q = sqlx::query(PG_INSERT)
                        .bind(col(&|e| e.row.key.campaign.0))
                        .bind(col(&|e| i64::from(e.row.key.generation)))
                        .bind(col(&|e| i64::from(e.row.key.index)))
                        .bind(
                            chunk
                                .iter()
                                .map(|e| e.row.status.as_str())
                                .collect::<Vec<_>>(),
                        )
                        .bind(
                            chunk
                                .iter()
                                .map(|e| e.row.error.as_deref())
                                .collect::<Vec<_>>(),
                        )
                        .bind(
                            chunk
                                .iter()
                                .map(|e| e.objectives.as_deref())
                                .collect::<Vec<_>>(),
                        )
                        .bind(fcol(&|r| r.lift_mean_n))
                        .bind(fcol(&|r| r.lift_cycle_sd_n))
                        .bind(fcol(&|r| r.power_mean_w))
                        .bind(fcol(&|r| r.peak_torque_nm))
                        .bind(fcol(&|r| r.peak_twist_rad))
                        .bind(
                            chunk
                                .iter()
                                .map(|e| e.diagnostics.as_deref())
                                .collect::<Vec<_>>(),
                        )
                        .bind(
                            chunk
                                .iter()
                                .map(|e| e.row.worker.map(|w| w.0))
                                .collect::<Vec<_>>(),
                        )
                        .bind(col(&|e| i64::from(e.row.attempt)))
                        .bind(chunk.iter().map(|e| e.row.wall_time_ms).collect::<Vec<_>>())
                        .bind(
                            chunk
                                .iter()
                                .map(|e| e.row.sim_version.as_str())
                                .collect::<Vec<_>>(),
                        );
                    inserted += q
                        .execute(&mut *tx)
                        .await
                        .map_err(|e| db_err(op, e))?
                        .rows_affected();
                }
                tx.commit().await.map_err(|e| db_err(op, e))?;
                super::stats::after_ingest(pool, &self.stats, inserted);
                inserted
            }
        };
        Ok(IngestReport {
            inserted,
            duplicates: rows.len() as u64 - inserted,
        })
    }

    pub(crate) fn evaluation_select(&self, prefix: &str) -> String {
        let cols: Vec<String> = COLUMNS
            .split(',')
            .map(|c| format!("{prefix}{}", c.trim()))
            .collect();
        format!(
            "SELECT {}, {prefix}trust AS trust, {} AS evaluated_at",
            cols.join(", "),
            self.backend().ts_sql(&format!("{prefix}evaluated_at"))
        )
    }

    /// The evaluations stored for a generation, by index.
    pub async fn evaluations_for_generation(
        &self,
        campaign: CampaignId,
        generation: u32,
    ) -> Result<Vec<StoredEvaluation>> {
        self.retrying("reading evaluations", || {
            self.evaluations_for_generation_once(campaign, generation)
        })
        .await
    }

    /// One attempt of [`Store::evaluations_for_generation`].
    async fn evaluations_for_generation_once(
        &self,
        campaign: CampaignId,
        generation: u32,
    ) -> Result<Vec<StoredEvaluation>> {
        let sql = format!(
            "{} FROM evaluations WHERE campaign_id = $1 AND generation = $2 ORDER BY idx",
            self.evaluation_select("")
        );
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .bind(campaign.0)
                .bind(i64::from(generation))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading evaluations", e))?;
            rows.iter().map(evaluation_from_row).collect()
        })
    }

    /// The evaluation cache: an `ok` evaluation of a genotype with this hash by this
    /// simulator version, from any campaign (the earliest stored), or `None`.
    pub async fn cached_evaluation(
        &self,
        sim_version: &str,
        genotype_hash: &str,
    ) -> Result<Option<StoredEvaluation>> {
        let sql = format!(
            "{} FROM individuals i JOIN evaluations e ON e.campaign_id = i.campaign_id \
             AND e.generation = i.generation AND e.idx = i.idx \
             WHERE i.genotype_hash = $1 AND e.sim_version = $2 AND e.status = 'ok' \
             ORDER BY e.evaluated_at, e.campaign_id, e.generation, e.idx LIMIT 1",
            self.evaluation_select("e.")
        );
        with_pool!(self, pool => {
            let row = sqlx::query(AssertSqlSafe(sql))
                .bind(genotype_hash)
                .bind(sim_version)
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("looking up the evaluation cache", e))?;
            row.as_ref().map(evaluation_from_row).transpose()
        })
    }
}

impl Store {
    /// The evaluation cache for a whole generation at once: for each of `hashes`, an
    /// `ok` evaluation of an individual with that `genotype_hash` by this simulator
    /// version, from any campaign (the earliest stored). Hashes without one are absent.
    ///
    /// The lookup is driven from the keys: each hash is one probe of
    /// `individuals_by_genotype_hash`, each individual found one probe of the evaluations'
    /// primary key, so its cost is the number of hashes and matches, whatever the size of
    /// the store. The hashes go in as one bind, so the statement has two parameters
    /// whatever the generation's size (SQLite re-prepares it at every call, and an
    /// `IN ($2, ..., $501)` list would make that parse quadratic).
    pub async fn cached_evaluations(
        &self,
        sim_version: &str,
        hashes: &[String],
    ) -> Result<HashMap<String, StoredEvaluation>> {
        self.retrying("looking up the evaluation cache", || {
            self.cached_evaluations_once(sim_version, hashes)
        })
        .await
    }

    /// One attempt of [`Store::cached_evaluations`].
    async fn cached_evaluations_once(
        &self,
        sim_version: &str,
        hashes: &[String],
    ) -> Result<HashMap<String, StoredEvaluation>> {
        let mut out = HashMap::new();
        let mut keys: Vec<&str> = hashes.iter().map(String::as_str).collect();
        keys.sort_unstable();
        keys.dedup();
        if keys.is_empty() {
            return Ok(out);
        }
        let sql = self.cache_lookup_sql();
        let op = "looking up the evaluation cache";
        let rows = match &self.pool {
            super::Pool::Sqlite(pool) => {
                let list = serde_json::to_string(&keys).map_err(|e| {
                    crate::Error::invalid("genotype hashes", format!("cannot be encoded: {e}"))
                })?;
                let rows = sqlx::query(AssertSqlSafe(sql))
                    .bind(sim_version)
                    .bind(list)
                    .fetch_all(pool)
                    .await
                    .map_err(|e| db_err(op, e))?;
                cache_hits(&rows)?
            }
            super::Pool::Postgres(pool) => {
                let rows = sqlx::query(AssertSqlSafe(sql))
                    .bind(sim_version)
                    .bind(keys)
                    .fetch_all(pool)
                    .await
                    .map_err(|e| db_err(op, e))?;
                cache_hits(&rows)?
            }
        };
        // The earliest hit, unless a later one is trusted and it is not.
        for (key, hit) in rows {
            match out.entry(key) {
                Entry::Vacant(v) => {
                    v.insert(hit);
                }
                Entry::Occupied(mut o) if !o.get().is_trusted() && hit.is_trusted() => {
                    o.insert(hit);
                }
                Entry::Occupied(_) => {}
            }
        }
        Ok(out)
    }

    /// The SQL of [`Store::cached_evaluations`]: `$1` the simulator version, `$2` the
    /// hashes (a JSON array on SQLite, a `text[]` on PostgreSQL). Every match, earliest
    /// stored first, `cache_key` naming its hash.
    pub(crate) fn cache_lookup_sql(&self) -> String {
        let cols = self.evaluation_select("e.");
        match self.backend() {
            // CROSS JOIN fixes SQLite's join order: individuals first, found through the
            // genotype-hash index for each listed hash, then each one's evaluation by
            // primary key (never a scan of evaluations_by_sim_version, which holds every
            // evaluation of that simulator).
            super::Backend::Sqlite => format!(
                "{cols}, i.genotype_hash AS cache_key FROM individuals i CROSS JOIN evaluations e \
                 WHERE e.campaign_id = i.campaign_id AND e.generation = i.generation \
                 AND e.idx = i.idx AND e.sim_version = $1 AND e.status = 'ok' \
                 AND e.trust <> 'invalidated' AND i.genotype_hash IN (SELECT value FROM json_each($2)) \
                 ORDER BY e.evaluated_at, e.campaign_id, e.generation, e.idx"
            ),
            // Two LATERAL subqueries the planner may not flatten into joins (OFFSET 0,
            // LIMIT 1), so it runs them as written whatever its statistics say: per
            // hash, the individuals with it through the hash index; per individual,
            // its evaluation by primary key. Written as plain joins, a planner without
            // statistics (a fresh or bulk-loaded store) hash-joins a sequential scan of
            // every individual, or walks evaluations_by_sim_version, every evaluation
            // of that simulator.
            super::Backend::Postgres => format!(
                "{cols}, k.hash AS cache_key FROM unnest($2::text[]) AS k(hash) \
                 CROSS JOIN LATERAL (SELECT i.campaign_id, i.generation, i.idx \
                 FROM individuals i WHERE i.genotype_hash = k.hash OFFSET 0) i \
                 CROSS JOIN LATERAL (SELECT * FROM evaluations e \
                 WHERE e.campaign_id = i.campaign_id AND e.generation = i.generation \
                 AND e.idx = i.idx AND e.sim_version = $1 AND e.status = 'ok' \
                 AND e.trust <> 'invalidated' LIMIT 1) e \
                 ORDER BY e.evaluated_at, e.campaign_id, e.generation, e.idx"
            ),
        }
    }
}

impl Store {
    /// The plan the database chooses for [`Store::cached_evaluations`] with these
    /// arguments, one line per plan row (`EXPLAIN QUERY PLAN` on SQLite, `EXPLAIN` on
    /// PostgreSQL): what shows that the lookup is driven from its keys through indexes.
    pub async fn cache_lookup_plan(&self, sim_version: &str, hashes: &[String]) -> Result<String> {
        let op = "explaining the evaluation-cache lookup";
        let lines: Vec<String> = match &self.pool {
            super::Pool::Sqlite(pool) => {
                let sql = format!("EXPLAIN QUERY PLAN {}", self.cache_lookup_sql());
                let list = serde_json::to_string(hashes).map_err(|e| {
                    crate::Error::invalid("genotype hashes", format!("cannot be encoded: {e}"))
                })?;
                let rows = sqlx::query(AssertSqlSafe(sql))
                    .bind(sim_version)
                    .bind(list)
                    .fetch_all(pool)
                    .await
                    .map_err(|e| db_err(op, e))?;
                rows.iter()
                    .map(|r| r.try_get::<String, _>("detail"))
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|e| db_err(op, e))?
            }
            super::Pool::Postgres(pool) => {
                let sql = format!("EXPLAIN {}", self.cache_lookup_sql());
                sqlx::query_scalar(AssertSqlSafe(sql))
                    .bind(sim_version)
                    .bind(hashes)
                    .fetch_all(pool)
                    .await
                    .map_err(|e| db_err(op, e))?
            }
        };
        Ok(lines.join("\n"))
    }
}

/// Decode the rows of the cache lookup as (hash, evaluation) pairs.
fn cache_hits<R>(rows: &[R]) -> Result<Vec<(String, StoredEvaluation)>>
where
    R: Row,
    for<'a> &'a str: sqlx::ColumnIndex<R>,
    i64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    f64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    String: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Value>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
{
    rows.iter()
        .map(|r| {
            let key: String = r
                .try_get("cache_key")
                .map_err(|e| db_err("decoding a cache hit", e))?;
            Ok((key, evaluation_from_row(r)?))
        })
        .collect()
}

pub(crate) fn evaluation_from_row<R>(r: &R) -> Result<StoredEvaluation>
where
    R: Row,
    for<'a> &'a str: sqlx::ColumnIndex<R>,
    i64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    f64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    String: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Value>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
{
    let dec = |e| db_err("decoding an evaluation", e);
    let status: String = r.try_get("status").map_err(dec)?;
    let objectives: Option<Json<Vec<f64>>> = match r
        .try_get::<Option<Json<Value>>, _>("objectives_json")
        .map_err(dec)?
    {
        None => None,
        Some(Json(v)) => Some(Json(serde_json::from_value(v).map_err(|e| {
            crate::Error::invalid("evaluations.objectives_json", e.to_string())
        })?)),
    };
    let row = EvaluationRow {
        key: JobKey {
            campaign: CampaignId(r.try_get("campaign_id").map_err(dec)?),
            generation: to_u32(
                "evaluations.generation",
                r.try_get("generation").map_err(dec)?,
            )?,
            index: to_u32("evaluations.idx", r.try_get("idx").map_err(dec)?)?,
        },
        status: status.parse::<EvalStatus>()?,
        error: r.try_get("error").map_err(dec)?,
        objectives: objectives.map(|j| j.0),
        lift_mean_n: r.try_get("lift_mean_n").map_err(dec)?,
        lift_cycle_sd_n: r.try_get("lift_cycle_sd_n").map_err(dec)?,
        power_mean_w: r.try_get("power_mean_w").map_err(dec)?,
        peak_torque_nm: r.try_get("peak_torque_nm").map_err(dec)?,
        peak_twist_rad: r.try_get("peak_twist_rad").map_err(dec)?,
        diagnostics: r
            .try_get::<Option<Json<Value>>, _>("diagnostics_json")
            .map_err(dec)?
            .map(|j| JsonText::from(&j.0)),
        worker: r
            .try_get::<Option<i64>, _>("worker_id")
            .map_err(dec)?
            .map(WorkerId),
        attempt: to_u32("evaluations.attempt", r.try_get("attempt").map_err(dec)?)?,
        wall_time_ms: r.try_get("wall_time_ms").map_err(dec)?,
        sim_version: r.try_get("sim_version").map_err(dec)?,
    };
    let trust: String = r.try_get("trust").map_err(dec)?;
    Ok(StoredEvaluation {
        row,
        trust: trust.parse::<Trust>()?,
        evaluated_at: r.try_get("evaluated_at").map_err(dec)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_splits_into_few_cached_statement_sizes() {
        for n in [0, 1, 2, 3, 13, 50, 999, 1000, 1024, 1025, 2047, 5000] {
            let chunks: Vec<(usize, usize)> = sqlite_chunk_sizes(n).collect();
            assert_eq!(
                chunks.iter().map(|c| c.0).sum::<usize>(),
                n,
                "{n}: {chunks:?}"
            );
            // Whole statements, then at most one padded to the next power of two.
            assert_eq!(chunks.len(), n.div_ceil(SQLITE_ROWS_PER_STATEMENT));
            for (i, &(take, size)) in chunks.iter().enumerate() {
                assert!(size.is_power_of_two() && size >= take && size < 2 * take);
                if i + 1 < chunks.len() {
                    assert_eq!(take, SQLITE_ROWS_PER_STATEMENT, "{n}: {chunks:?}");
                }
                let sql = sqlite_chunk_sql(size);
                assert_eq!(sql.matches('?').count(), size * N_COLUMNS);
            }
        }
    }
}
