//! Read-side queries the farm's gRPC services answer from: a campaign's progress and a
//! front with its members' genes, objectives and wings; and the batched heartbeat
//! record of connected workers.

use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{CampaignId, WorkerId};
use super::{Store, db_err, to_u32, with_pool};
use crate::error::Result;

/// How far a stored campaign got.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CampaignProgressRow {
    /// Generations completed (the initial population is one).
    pub generations_done: u32,
    /// Evaluations stored.
    pub evaluations: u64,
    /// Hypervolume of the latest completed generation's front.
    pub hypervolume: Option<f64>,
}

/// A front member with what a client wants to see of it.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontDetail {
    /// Generation the individual was born in.
    pub generation: u32,
    /// Its index there.
    pub index: u32,
    /// Its genes.
    pub genes: Vec<f64>,
    /// Its objective values (absent if its evaluation failed).
    pub objectives: Option<Vec<f64>>,
    /// B of its wing.
    pub blades: Option<u32>,
    /// S of its wing, m.
    pub span_m: Option<f64>,
    /// C_MS of its wing.
    pub c_ms: Option<f64>,
    /// Its wing as JSON.
    pub wing: Option<Value>,
}

/// A stored front.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontRow {
    /// The generation after which it is the front.
    pub generation: u32,
    /// Its hypervolume.
    pub hypervolume: Option<f64>,
    /// Its members, by (generation, index).
    pub members: Vec<FrontDetail>,
}

impl Store {
    /// Generations completed, evaluations stored and the latest hypervolume.
    pub async fn campaign_progress(&self, campaign: CampaignId) -> Result<CampaignProgressRow> {
        self.retrying("reading a campaign's progress", || {
            self.campaign_progress_once(campaign)
        })
        .await
    }

    /// One attempt of [`Store::campaign_progress`].
    async fn campaign_progress_once(&self, campaign: CampaignId) -> Result<CampaignProgressRow> {
        let sql = "SELECT \
            (SELECT COUNT(*) FROM generations WHERE campaign_id = $1 AND completed_at IS NOT NULL) AS done, \
            (SELECT COUNT(*) FROM evaluations WHERE campaign_id = $1) AS evals, \
            (SELECT hypervolume FROM generations WHERE campaign_id = $1 AND completed_at IS NOT NULL \
             ORDER BY generation DESC LIMIT 1) AS hv";
        with_pool!(self, pool => {
            let r = sqlx::query(sql)
                .bind(campaign.0)
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("reading a campaign's progress", e))?;
            let dec = |e| db_err("decoding a campaign's progress", e);
            let done: i64 = r.try_get("done").map_err(dec)?;
            let evals: i64 = r.try_get("evals").map_err(dec)?;
            Ok(CampaignProgressRow {
                generations_done: to_u32("generations", done)?,
                evaluations: u64::try_from(evals).unwrap_or(0),
                hypervolume: r.try_get("hv").map_err(dec)?,
            })
        })
    }

    /// The front after `generation` (default: the latest completed generation), or
    /// `None` if that generation has not completed.
    pub async fn front_details(
        &self,
        campaign: CampaignId,
        generation: Option<u32>,
    ) -> Result<Option<FrontRow>> {
        self.retrying("reading a front", || {
            self.front_details_once(campaign, generation)
        })
        .await
    }

    /// One attempt of [`Store::front_details`].
    async fn front_details_once(
        &self,
        campaign: CampaignId,
        generation: Option<u32>,
    ) -> Result<Option<FrontRow>> {
        let head = "SELECT generation, hypervolume FROM generations \
                    WHERE campaign_id = $1 AND completed_at IS NOT NULL";
        let head = match generation {
            Some(_) => format!("{head} AND generation = $2"),
            None => format!("{head} ORDER BY generation DESC LIMIT 1"),
        };
        let members_sql = "SELECT f.member_generation, f.member_idx, i.genotype_json, \
            e.objectives_json, i.blades, i.span_m, i.c_ms, i.wing_json \
            FROM fronts f JOIN individuals i ON i.campaign_id = f.campaign_id \
              AND i.generation = f.member_generation AND i.idx = f.member_idx \
            LEFT JOIN evaluations e ON e.campaign_id = f.campaign_id \
              AND e.generation = f.member_generation AND e.idx = f.member_idx \
            WHERE f.campaign_id = $1 AND f.generation = $2 \
            ORDER BY f.member_generation, f.member_idx";
        let op = "reading a front";
        with_pool!(self, pool => {
            let mut q = sqlx::query(AssertSqlSafe(head)).bind(campaign.0);
            if let Some(g) = generation {
                q = q.bind(i64::from(g));
            }
            let Some(h) = q.fetch_optional(pool).await.map_err(|e| db_err(op, e))? else {
                return Ok(None);
            };
            let dec = |e| db_err("decoding a front", e);
            let g: i64 = h.try_get("generation").map_err(dec)?;
            let hv: Option<f64> = h.try_get("hypervolume").map_err(dec)?;
            let rows = sqlx::query(members_sql)
                .bind(campaign.0)
                .bind(g)
                .fetch_all(pool)
                .await
                .map_err(|e| db_err(op, e))?;
            let mut members = Vec::with_capacity(rows.len());
            for r in &rows {
                let genes: Json<Vec<f64>> = r.try_get("genotype_json").map_err(dec)?;
                let objectives: Option<Json<Vec<f64>>> =
                    r.try_get("objectives_json").map_err(dec)?;
                let blades: Option<i64> = r.try_get("blades").map_err(dec)?;
                members.push(FrontDetail {
                    generation: to_u32("fronts.member_generation", r.try_get(0).map_err(dec)?)?,
                    index: to_u32("fronts.member_idx", r.try_get(1).map_err(dec)?)?,
                    genes: genes.0,
                    objectives: objectives.map(|o| o.0),
                    blades: blades.and_then(|b| u32::try_from(b).ok()),
                    span_m: r.try_get("span_m").map_err(dec)?,
                    c_ms: r.try_get("c_ms").map_err(dec)?,
                    wing: r
                        .try_get::<Option<Json<Value>>, _>("wing_json")
                        .map_err(dec)?
                        .map(|j| j.0),
                });
            }
            Ok(Some(FrontRow {
                generation: to_u32("generations.generation", g)?,
                hypervolume: hv,
                members,
            }))
        })
    }

    /// Record a heartbeat of each of these workers, in one transaction.
    pub async fn heartbeat_many(&self, workers: &[WorkerId]) -> Result<()> {
        self.retrying("recording heartbeats", || self.heartbeat_many_once(workers))
            .await
    }

    /// One attempt of [`Store::heartbeat_many`].
    async fn heartbeat_many_once(&self, workers: &[WorkerId]) -> Result<()> {
        if workers.is_empty() {
            return Ok(());
        }
        let sql = format!(
            "UPDATE workers SET last_heartbeat_at = {} WHERE worker_id = $1",
            self.backend().now_sql()
        );
        let op = "recording heartbeats";
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            for w in workers {
                sqlx::query(AssertSqlSafe(sql.clone()))
                    .bind(w.0)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
            }
            tx.commit().await.map_err(|e| db_err(op, e))?;
            Ok(())
        })
    }
}
