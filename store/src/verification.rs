//! Results that earn trust by recomputation: the `trust` of each evaluation, the
//! quarantined workers, and the audit trail of recomputed results.
//!
//! A worker's result is `unverified` until an independent computation (another worker,
//! or the coordinator) gives the same bits; then it is `verified`. A worker caught
//! reporting a result that differs is quarantined, in one transaction with the
//! invalidation of every result of it not verified: an invalidated row is never reused
//! by the evaluation cache, and the coordinator recomputes it
//! ([`Store::revise_evaluation`]), keeping what the worker had claimed in
//! `evaluation_revisions`.

use std::collections::HashMap;

use serde_json::{Value, json};
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{CampaignId, EvaluationRow, FrontMember, JobKey, WorkerId};
use super::{Store, db_err, to_u32, with_pool};
use crate::error::{Error, Result};

/// An invalidated evaluation with what it takes to recompute it.
#[derive(Debug, Clone, PartialEq)]
pub struct InvalidatedEvaluation {
    /// The row as the quarantined worker left it.
    pub row: EvaluationRow,
    /// The individual's genes.
    pub genes: Vec<f64>,
    /// The individual's genotype hash (the cache key).
    pub genotype_hash: String,
}

impl Store {
    /// Mark these evaluations verified (those still unverified; others are left alone).
    pub async fn mark_verified(&self, keys: &[JobKey]) -> Result<()> {
        if keys.is_empty() {
            return Ok(());
        }
        let op = "marking evaluations verified";
        let sql = "UPDATE evaluations SET trust = 'verified' \
                   WHERE campaign_id = $1 AND generation = $2 AND idx = $3 AND trust = 'unverified'";
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            for k in keys {
                sqlx::query(sql)
                    .bind(k.campaign.0)
                    .bind(i64::from(k.generation))
                    .bind(i64::from(k.index))
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
            }
            tx.commit().await.map_err(|e| db_err(op, e))
        })
    }

    /// Quarantine `worker`, caught by its result for `job`, and invalidate every result
    /// of it not verified, in one transaction. Returns how many were invalidated; `None`
    /// if the worker was quarantined already (nothing changes).
    pub async fn quarantine_worker(
        &self,
        worker: WorkerId,
        job: JobKey,
        reason: &str,
    ) -> Result<Option<u64>> {
        let op = "quarantining a worker";
        let insert = "INSERT INTO worker_quarantines \
                      (worker_id, campaign_id, generation, idx, reason, invalidated) \
                      VALUES ($1, $2, $3, $4, $5, 0) ON CONFLICT DO NOTHING";
        let invalidate = "UPDATE evaluations SET trust = 'invalidated' \
                          WHERE worker_id = $1 AND trust = 'unverified'";
        let count = "UPDATE worker_quarantines SET invalidated = $1 WHERE worker_id = $2";
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let new = sqlx::query(insert)
                .bind(worker.0)
                .bind(job.campaign.0)
                .bind(i64::from(job.generation))
                .bind(i64::from(job.index))
                .bind(reason)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?
                .rows_affected();
            if new == 0 {
                return Ok(None);
            }
            let n = sqlx::query(invalidate)
                .bind(worker.0)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?
                .rows_affected();
            sqlx::query(count)
                .bind(i64::try_from(n).unwrap_or(i64::MAX))
                .bind(worker.0)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            tx.commit().await.map_err(|e| db_err(op, e))?;
            Ok(Some(n))
        })
    }

    /// Invalidate every result of a quarantined worker not verified (rows of its that were
    /// still being written when it was quarantined); how many.
    pub async fn invalidate_quarantined_results(&self) -> Result<u64> {
        let sql = "UPDATE evaluations SET trust = 'invalidated' WHERE trust = 'unverified' \
                   AND worker_id IN (SELECT worker_id FROM worker_quarantines)";
        with_pool!(self, pool => sqlx::query(sql)
            .execute(pool)
            .await
            .map(|r| r.rows_affected()))
        .map_err(|e| db_err("invalidating the results of quarantined workers", e))
    }

    /// Every quarantined worker.
    pub async fn quarantined_workers(&self) -> Result<Vec<WorkerId>> {
        let sql = "SELECT worker_id FROM worker_quarantines ORDER BY worker_id";
        let ids: Vec<i64> = with_pool!(self, pool => sqlx::query_scalar(sql)
            .fetch_all(pool)
            .await)
        .map_err(|e| db_err("listing quarantined workers", e))?;
        Ok(ids.into_iter().map(WorkerId).collect())
    }

    /// Campaigns holding invalidated evaluations, oldest first.
    pub async fn campaigns_with_invalidated(&self) -> Result<Vec<CampaignId>> {
        let sql = "SELECT DISTINCT campaign_id FROM evaluations WHERE trust = 'invalidated' \
                   ORDER BY campaign_id";
        let ids: Vec<i64> = with_pool!(self, pool => sqlx::query_scalar(sql)
            .fetch_all(pool)
            .await)
        .map_err(|e| db_err("listing campaigns with invalidated evaluations", e))?;
        Ok(ids.into_iter().map(CampaignId).collect())
    }

    /// A campaign's invalidated evaluations, with their genes, by job key.
    pub async fn invalidated_evaluations(
        &self,
        campaign: CampaignId,
    ) -> Result<Vec<InvalidatedEvaluation>> {
        let sql = format!(
            "{}, i.genotype_json AS genotype_json, i.genotype_hash AS genotype_hash \
             FROM evaluations e JOIN individuals i ON i.campaign_id = e.campaign_id \
             AND i.generation = e.generation AND i.idx = e.idx \
             WHERE e.campaign_id = $1 AND e.trust = 'invalidated' \
             ORDER BY e.generation, e.idx",
            self.evaluation_select("e.")
        );
        let op = "reading invalidated evaluations";
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .bind(campaign.0)
                .fetch_all(pool)
                .await
                .map_err(|e| db_err(op, e))?;
            rows.iter()
                .map(|r| {
                    let genotype: Json<Value> =
                        r.try_get("genotype_json").map_err(|e| db_err(op, e))?;
                    let genes = genotype
                        .0
                        .as_array()
                        .and_then(|a| a.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
                        .ok_or_else(|| {
                            Error::invalid("individuals.genotype_json", "is not an array of numbers")
                        })?;
                    Ok(InvalidatedEvaluation {
                        row: super::ingest::evaluation_from_row(r)?.row,
                        genes,
                        genotype_hash: r.try_get("genotype_hash").map_err(|e| db_err(op, e))?,
                    })
                })
                .collect()
        })
    }

    /// Replace an invalidated evaluation by the coordinator's recomputation `new` (same
    /// job key), keeping the old row in `evaluation_revisions`; the row is then
    /// verified and has no worker. A row not invalidated (already revised) is left alone.
    pub async fn revise_evaluation(&self, old: &EvaluationRow, new: &EvaluationRow) -> Result<()> {
        if old.key != new.key {
            return Err(Error::invalid(
                "revision",
                format!("{} is revised by a result for {}", old.key, new.key),
            ));
        }
        new.validate()?;
        let changed = !same_figures(old, new);
        let op = "revising an evaluation";
        let audit = "INSERT INTO evaluation_revisions \
                     (campaign_id, generation, idx, worker_id, changed, before_json) \
                     VALUES ($1, $2, $3, $4, $5, $6)";
        let update = "UPDATE evaluations SET status = $1, error = $2, objectives_json = $3, \
                      lift_mean_n = $4, lift_cycle_sd_n = $5, power_mean_w = $6, \
                      peak_torque_nm = $7, peak_twist_rad = $8, diagnostics_json = $9, \
                      worker_id = NULL, wall_time_ms = $10, trust = 'verified' \
                      WHERE campaign_id = $11 AND generation = $12 AND idx = $13 \
                      AND trust = 'invalidated'";
        let k = new.key;
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let n = sqlx::query(update)
                .bind(new.status.as_str())
                .bind(new.error.as_deref())
                .bind(new.objectives.as_ref().map(Json))
                .bind(new.lift_mean_n)
                .bind(new.lift_cycle_sd_n)
                .bind(new.power_mean_w)
                .bind(new.peak_torque_nm)
                .bind(new.peak_twist_rad)
                .bind(new.diagnostics.as_ref().map(|d| Json(d.to_value())))
                .bind(new.wall_time_ms)
                .bind(k.campaign.0)
                .bind(i64::from(k.generation))
                .bind(i64::from(k.index))
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?
                .rows_affected();
            if n == 0 {
                return Ok(());
            }
            sqlx::query(audit)
                .bind(k.campaign.0)
                .bind(i64::from(k.generation))
                .bind(i64::from(k.index))
                .bind(old.worker.map(|w| w.0))
                .bind(changed)
                .bind(Json(row_json(old)))
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            tx.commit().await.map_err(|e| db_err(op, e))
        })
    }

    /// The first individual of a campaign with each of these genotype hashes, as a front
    /// member.
    pub async fn individual_keys(
        &self,
        campaign: CampaignId,
        hashes: &[String],
    ) -> Result<HashMap<String, FrontMember>> {
        let op = "looking up individuals by genotype";
        let sql = "SELECT generation, idx FROM individuals \
                   WHERE campaign_id = $1 AND genotype_hash = $2 \
                   ORDER BY generation, idx LIMIT 1";
        let mut out = HashMap::new();
        for h in hashes {
            let row: Option<(i64, i64)> = with_pool!(self, pool => sqlx::query_as(sql)
                .bind(campaign.0)
                .bind(h)
                .fetch_optional(pool)
                .await)
            .map_err(|e| db_err(op, e))?;
            if let Some((g, i)) = row {
                out.insert(
                    h.clone(),
                    FrontMember {
                        generation: to_u32("individuals.generation", g)?,
                        index: to_u32("individuals.idx", i)?,
                    },
                );
            }
        }
        Ok(out)
    }
}

/// Do two rows hold the same result, bit for bit (outcome, objectives, figures)?
fn same_figures(a: &EvaluationRow, b: &EvaluationRow) -> bool {
    let bits = |v: &Option<Vec<f64>>| {
        v.as_ref()
            .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>())
    };
    let f = |x: Option<f64>| x.map(f64::to_bits);
    a.status == b.status
        && bits(&a.objectives) == bits(&b.objectives)
        && f(a.lift_mean_n) == f(b.lift_mean_n)
        && f(a.lift_cycle_sd_n) == f(b.lift_cycle_sd_n)
        && f(a.power_mean_w) == f(b.power_mean_w)
        && f(a.peak_torque_nm) == f(b.peak_torque_nm)
        && f(a.peak_twist_rad) == f(b.peak_twist_rad)
}

/// A row's values as JSON, for the audit trail (non-finite numbers become null).
fn row_json(r: &EvaluationRow) -> Value {
    json!({
        "status": r.status.as_str(),
        "error": r.error,
        "objectives": r.objectives,
        "lift_mean_n": r.lift_mean_n,
        "lift_cycle_sd_n": r.lift_cycle_sd_n,
        "power_mean_w": r.power_mean_w,
        "peak_torque_nm": r.peak_torque_nm,
        "peak_twist_rad": r.peak_twist_rad,
        "worker_id": r.worker.map(|w| w.0),
        "attempt": r.attempt,
        "wall_time_ms": r.wall_time_ms,
    })
}
