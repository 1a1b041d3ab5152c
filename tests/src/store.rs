//! Asking the store, through the read-only `flapfarm query` path.
//!
//! The tests judge the farm by what it stored: [`job_counts`] counts individuals,
//! evaluations, distinct job keys, non-`ok` evaluations and keys without an evaluation
//! for one campaign; [`front`] reads the newest stored front (genes from
//! `individuals.genotype_json`, objectives from `evaluations.objectives_json`) so it
//! can be compared with `GetFront` and with an in-process run. JSON numbers are written
//! and read with serde_json's round-trip float formatting, so they come back bit for bit.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

use crate::rpc::FrontBits;
use crate::{Error, Result, binary};

/// Run one read-only SQL statement against `db`; the rows as JSON objects.
pub fn query(db: &str, sql: &str) -> Result<Vec<Value>> {
    let out = Command::new(binary("flapfarm"))
        .args(["query", "--format", "json", "--db", db, sql])
        .output()
        .map_err(|source| Error::Io {
            what: "run flapfarm query".into(),
            source,
        })?;
    if !out.status.success() {
        return Err(Error::Query(format!(
            "{sql}: exit {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    match serde_json::from_slice(&out.stdout) {
        Ok(Value::Array(rows)) => Ok(rows),
        Ok(other) => Err(Error::Query(format!("{sql}: not an array: {other}"))),
        Err(e) => Err(Error::Query(format!("{sql}: unreadable JSON: {e}"))),
    }
}

/// The one integer of a one-row, one-column query (e.g. a `COUNT(*)`).
pub fn scalar(db: &str, sql: &str) -> Result<i64> {
    let rows = query(db, sql)?;
    rows.first()
        .and_then(Value::as_object)
        .and_then(|o| o.values().next())
        .and_then(Value::as_i64)
        .ok_or_else(|| Error::Query(format!("{sql}: no integer in {rows:?}")))
}

/// What the store holds for one campaign, counted per job key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JobCounts {
    /// Rows in `individuals` (job keys created).
    pub individuals: i64,
    /// Rows in `evaluations`.
    pub evaluations: i64,
    /// Distinct (generation, idx) among the evaluations.
    pub distinct_keys: i64,
    /// Evaluations whose status is not `ok`.
    pub not_ok: i64,
    /// Individuals with no evaluation.
    pub missing: i64,
    /// Evaluations with no individual.
    pub orphans: i64,
    /// Generations completed.
    pub generations_done: i64,
    /// Sum of `generations.population_size`.
    pub population_sum: i64,
}

impl JobCounts {
    /// True when every job key has exactly one `ok` evaluation and there are `expected`
    /// of them.
    pub fn exactly_once(&self, expected: i64) -> bool {
        self.individuals == expected
            && self.evaluations == expected
            && self.distinct_keys == expected
            && self.population_sum == expected
            && self.not_ok == 0
            && self.missing == 0
            && self.orphans == 0
    }
}

/// Count what the store holds for campaign `id`.
pub fn job_counts(db: &str, id: i64) -> Result<JobCounts> {
    let sql = format!(
        "SELECT \
         (SELECT COUNT(*) FROM individuals WHERE campaign_id = {id}) AS individuals, \
         (SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id}) AS evaluations, \
         (SELECT COUNT(*) FROM (SELECT DISTINCT generation, idx FROM evaluations \
            WHERE campaign_id = {id}) d) AS distinct_keys, \
         (SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND status <> 'ok') \
            AS not_ok, \
         (SELECT COUNT(*) FROM individuals i WHERE i.campaign_id = {id} AND NOT EXISTS \
            (SELECT 1 FROM evaluations e WHERE e.campaign_id = i.campaign_id \
             AND e.generation = i.generation AND e.idx = i.idx)) AS missing, \
         (SELECT COUNT(*) FROM evaluations e WHERE e.campaign_id = {id} AND NOT EXISTS \
            (SELECT 1 FROM individuals i WHERE e.campaign_id = i.campaign_id \
             AND e.generation = i.generation AND e.idx = i.idx)) AS orphans, \
         (SELECT COUNT(*) FROM generations WHERE campaign_id = {id} \
            AND completed_at IS NOT NULL) AS generations_done, \
         (SELECT CAST(COALESCE(SUM(population_size), 0) AS BIGINT) FROM generations \
            WHERE campaign_id = {id}) AS population_sum"
    );
    let rows = query(db, &sql)?;
    let row = rows
        .first()
        .ok_or_else(|| Error::Query("job counts: no row".into()))?;
    let get = |k: &str| row.get(k).and_then(Value::as_i64).unwrap_or(-1);
    Ok(JobCounts {
        individuals: get("individuals"),
        evaluations: get("evaluations"),
        distinct_keys: get("distinct_keys"),
        not_ok: get("not_ok"),
        missing: get("missing"),
        orphans: get("orphans"),
        generations_done: get("generations_done"),
        population_sum: get("population_sum"),
    })
}

/// The newest stored front of campaign `id`, as bit patterns.
pub fn front(db: &str, id: i64) -> Result<FrontBits> {
    let sql = format!(
        "SELECT f.member_generation AS g, f.member_idx AS i, \
                ind.genotype_json AS genes, e.objectives_json AS objectives \
         FROM fronts f \
         JOIN individuals ind ON ind.campaign_id = f.campaign_id \
           AND ind.generation = f.member_generation AND ind.idx = f.member_idx \
         LEFT JOIN evaluations e ON e.campaign_id = f.campaign_id \
           AND e.generation = f.member_generation AND e.idx = f.member_idx \
         WHERE f.campaign_id = {id} \
           AND f.generation = (SELECT MAX(generation) FROM fronts WHERE campaign_id = {id}) \
         ORDER BY g, i"
    );
    let rows = query(db, &sql)?;
    let floats = |v: &Value| -> Vec<f64> {
        // The query path embeds *_json columns as JSON; accept a JSON string too.
        let parsed;
        let v = match v {
            Value::String(s) => {
                parsed = serde_json::from_str::<Value>(s).unwrap_or(Value::Null);
                &parsed
            }
            v => v,
        };
        v.as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default()
    };
    let members = rows.iter().map(|r| {
        let g = r.get("g").and_then(Value::as_u64).unwrap_or(u64::MAX) as u32;
        let i = r.get("i").and_then(Value::as_u64).unwrap_or(u64::MAX) as u32;
        (
            g,
            i,
            floats(r.get("genes").unwrap_or(&Value::Null)),
            floats(r.get("objectives").unwrap_or(&Value::Null)),
        )
    });
    Ok(FrontBits::new(members))
}

/// The id of the only campaign in `db` (for stores written by `flapfarm run`).
pub fn only_campaign(db: &str) -> Result<i64> {
    let rows = query(db, "SELECT campaign_id FROM campaigns ORDER BY campaign_id")?;
    match rows.as_slice() {
        [one] => one
            .get("campaign_id")
            .and_then(Value::as_i64)
            .ok_or_else(|| Error::Query("campaign_id is not an integer".into())),
        _ => Err(Error::Query(format!(
            "expected one campaign in {db}, found {}",
            rows.len()
        ))),
    }
}

/// `path` as the `--db` argument.
pub fn db_arg(path: &Path) -> String {
    path.display().to_string()
}
