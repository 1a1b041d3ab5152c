//! Derived campaigns (`campaign_lineage`): an extension or a fork is a new campaign that
//! starts as a copy of its parent's generations `0..=G` — generations, individuals,
//! evaluations and fronts, with the engine state after G — so that resuming it is the
//! ordinary resume of a campaign, and every view (`latest_front`,
//! `hypervolume_by_generation`, the dashboard) reads it as a campaign of its own. The
//! copy and the lineage row are one transaction: a derived campaign is there whole or
//! not at all.

use serde_json::Value;
use sqlx::Row;
use sqlx::types::Json;

use super::types::{CampaignId, NewCampaign};
use super::{Store, db_err, to_u32, with_pool};
use crate::error::{Error, Result};

/// How a campaign was derived from its parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineageKind {
    /// More generations of a finished campaign.
    Extend,
    /// A new campaign seeded from one generation of another.
    Fork,
}

impl LineageKind {
    /// The stored name (`campaign_lineage.kind`).
    pub fn as_str(self) -> &'static str {
        match self {
            LineageKind::Extend => "extend",
            LineageKind::Fork => "fork",
        }
    }
}

impl std::str::FromStr for LineageKind {
    type Err = Error;

    fn from_str(s: &str) -> Result<LineageKind> {
        match s {
            "extend" => Ok(LineageKind::Extend),
            "fork" => Ok(LineageKind::Fork),
            other => Err(Error::invalid(
                "campaign_lineage.kind",
                format!("stored {other:?} is neither extend nor fork"),
            )),
        }
    }
}

/// Where a derived campaign came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lineage {
    /// The parent campaign.
    pub parent: CampaignId,
    /// The parent's last generation copied into the derived campaign.
    pub parent_generation: u32,
    /// Extension or fork.
    pub kind: LineageKind,
}

/// The copies of a parent's rows of generations `<= $3` into campaign `$1` (`$2` the
/// parent), in the order the foreign keys need.
const COPIES: [(&str, &str); 4] = [
    (
        "copying the parent's generations",
        "INSERT INTO generations (campaign_id, generation, population_size, evaluated_count, \
         failed_count, front_size, hypervolume, igd, engine_state_json, started_at, completed_at) \
         SELECT $1, generation, population_size, evaluated_count, failed_count, front_size, \
         hypervolume, igd, engine_state_json, started_at, completed_at \
         FROM generations WHERE campaign_id = $2 AND generation <= $3",
    ),
    (
        "copying the parent's individuals",
        "INSERT INTO individuals (campaign_id, generation, idx, genotype_json, genotype_hash, \
         wing_json, blades, span_m, c_ms) \
         SELECT $1, generation, idx, genotype_json, genotype_hash, wing_json, blades, span_m, c_ms \
         FROM individuals WHERE campaign_id = $2 AND generation <= $3",
    ),
    (
        "copying the parent's evaluations",
        "INSERT INTO evaluations (campaign_id, generation, idx, status, error, objectives_json, \
         lift_mean_n, lift_cycle_sd_n, power_mean_w, peak_torque_nm, peak_twist_rad, \
         diagnostics_json, worker_id, attempt, wall_time_ms, sim_version, evaluated_at) \
         SELECT $1, generation, idx, status, error, objectives_json, lift_mean_n, \
         lift_cycle_sd_n, power_mean_w, peak_torque_nm, peak_twist_rad, diagnostics_json, \
         worker_id, attempt, wall_time_ms, sim_version, evaluated_at \
         FROM evaluations WHERE campaign_id = $2 AND generation <= $3",
    ),
    (
        "copying the parent's fronts",
        "INSERT INTO fronts (campaign_id, generation, member_generation, member_idx) \
         SELECT $1, generation, member_generation, member_idx \
         FROM fronts WHERE campaign_id = $2 AND generation <= $3",
    ),
];

impl Store {
    /// Store `campaign` (status `pending`) as derived from `lineage`: a copy of the
    /// parent's generations `0..=lineage.parent_generation` (their engine states too, so
    /// that a fork of this one can replay any of them under the settings they were run
    /// with) with `engine_state` (the engine after the last copied generation, under the
    /// new campaign's settings) replacing the last one's as the state to resume from,
    /// and the lineage row; one transaction. Its id.
    pub async fn create_derived_campaign(
        &self,
        campaign: &NewCampaign,
        lineage: &Lineage,
        engine_state: &Value,
    ) -> Result<CampaignId> {
        let seed = i64::try_from(campaign.seed).map_err(|_| {
            Error::invalid("seed", format!("{} exceeds {}", campaign.seed, i64::MAX))
        })?;
        let op = "creating a derived campaign";
        let through = i64::from(lineage.parent_generation);
        let id: i64 = with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO campaigns (name, config_toml, config_json, seed, sim_version) \
                 VALUES ($1, $2, $3, $4, $5) RETURNING campaign_id",
            )
            .bind(&campaign.name)
            .bind(&campaign.config_toml)
            .bind(Json(&campaign.config_json))
            .bind(seed)
            .bind(&campaign.sim_version)
            .fetch_one(&mut *tx)
            .await
            .map_err(|e| db_err(op, e))?;
            for (what, sql) in COPIES {
                sqlx::query(sql)
                    .bind(id)
                    .bind(lineage.parent.0)
                    .bind(through)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(what, e))?;
            }
            let seeded = sqlx::query(
                "UPDATE generations SET engine_state_json = $1 \
                 WHERE campaign_id = $2 AND generation = $3 AND completed_at IS NOT NULL",
            )
            .bind(Json(engine_state))
            .bind(id)
            .bind(through)
            .execute(&mut *tx)
            .await
            .map_err(|e| db_err("storing the derived campaign's engine state", e))?;
            if seeded.rows_affected() == 0 {
                return Err(Error::invalid(
                    "parent_generation",
                    format!(
                        "campaign {} has not completed generation {}",
                        lineage.parent, lineage.parent_generation
                    ),
                ));
            }
            sqlx::query(
                "INSERT INTO campaign_lineage (campaign_id, parent_campaign_id, \
                 parent_generation, kind) VALUES ($1, $2, $3, $4)",
            )
            .bind(id)
            .bind(lineage.parent.0)
            .bind(through)
            .bind(lineage.kind.as_str())
            .execute(&mut *tx)
            .await
            .map_err(|e| db_err("recording the lineage", e))?;
            tx.commit().await.map_err(|e| db_err(op, e))?;
            id
        });
        Ok(CampaignId(id))
    }

    /// Where `campaign` was derived from; `None` for a submitted campaign.
    pub async fn campaign_lineage(&self, campaign: CampaignId) -> Result<Option<Lineage>> {
        self.retrying("reading a campaign's lineage", || {
            self.campaign_lineage_once(campaign)
        })
        .await
    }

    /// One attempt of [`Store::campaign_lineage`].
    async fn campaign_lineage_once(&self, campaign: CampaignId) -> Result<Option<Lineage>> {
        let sql = "SELECT parent_campaign_id, parent_generation, kind FROM campaign_lineage \
                   WHERE campaign_id = $1";
        with_pool!(self, pool => {
            let row = sqlx::query(sql)
                .bind(campaign.0)
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading a campaign's lineage", e))?;
            row.map(|r| {
                let dec = |e| db_err("decoding a campaign's lineage", e);
                let kind: String = r.try_get("kind").map_err(dec)?;
                Ok(Lineage {
                    parent: CampaignId(r.try_get("parent_campaign_id").map_err(dec)?),
                    parent_generation: to_u32(
                        "campaign_lineage.parent_generation",
                        r.try_get("parent_generation").map_err(dec)?,
                    )?,
                    kind: kind.parse()?,
                })
            })
            .transpose()
        })
    }

    /// The newest stored engine state of `campaign` closing a generation `<= generation`,
    /// and that generation; `None` if there is none.
    pub async fn engine_state_through(
        &self,
        campaign: CampaignId,
        generation: u32,
    ) -> Result<Option<(u32, Value)>> {
        let sql = "SELECT generation, engine_state_json FROM generations \
                   WHERE campaign_id = $1 AND generation <= $2 AND completed_at IS NOT NULL \
                   AND engine_state_json IS NOT NULL \
                   ORDER BY generation DESC LIMIT 1";
        with_pool!(self, pool => {
            let row = sqlx::query(sql)
                .bind(campaign.0)
                .bind(i64::from(generation))
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading an engine state", e))?;
            row.map(|r| {
                let dec = |e| db_err("decoding an engine state", e);
                let g = to_u32("generations.generation", r.try_get("generation").map_err(dec)?)?;
                let state: Json<Value> = r.try_get("engine_state_json").map_err(dec)?;
                Ok((g, state.0))
            })
            .transpose()
        })
    }

    /// Has `campaign` completed generation `generation`?
    pub async fn generation_completed(
        &self,
        campaign: CampaignId,
        generation: u32,
    ) -> Result<bool> {
        let sql = "SELECT COUNT(*) FROM generations WHERE campaign_id = $1 AND generation = $2 \
                   AND completed_at IS NOT NULL";
        let n: i64 = with_pool!(self, pool => sqlx::query_scalar(sql)
            .bind(campaign.0)
            .bind(i64::from(generation))
            .fetch_one(pool)
            .await)
        .map_err(|e| db_err("reading a generation", e))?;
        Ok(n > 0)
    }
}
