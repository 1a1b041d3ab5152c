//! Read methods behind `flapfarm report` and `flapfarm transfer`: a campaign's run
//! statistics, its final front through the `latest_front` view (with each member's
//! wing), its hypervolume curve through `hypervolume_by_generation`, and its transfers
//! through `transfer_gap` (with the design's wing, B and S). Every number comes from the
//! documented views, so a report shows exactly what `sqlite3`/`psql` would.

use serde::Serialize;
use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{CampaignId, TransferStatus};
use super::{Backend, Store, db_err, to_u32, with_pool};
use crate::error::Result;

/// How a campaign's run went, from `generations` and `evaluations`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignStats {
    /// Completed generations (the initial population is one).
    pub generations_completed: u32,
    /// `ok` evaluations stored.
    pub evaluations_ok: u64,
    /// `failed` evaluations stored.
    pub evaluations_failed: u64,
    /// Sum of the evaluations' simulation wall times, s (CPU time of the workers).
    pub simulation_time_s: f64,
    /// Seconds from the first generation's start to the last completion (includes any
    /// time the run was stopped before a resume); `None` before a generation completed.
    pub elapsed_s: Option<f64>,
    /// When the first generation was recorded, ISO-8601 UTC.
    pub first_started_at: Option<String>,
    /// When the last generation completed, ISO-8601 UTC.
    pub last_completed_at: Option<String>,
}

/// One row of the `latest_front` view, with the member's wing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LatestFrontRow {
    /// The generation whose front this is (the newest with a front).
    pub generation: u32,
    /// The member's generation of birth.
    pub member_generation: u32,
    /// The member's index there.
    pub member_idx: u32,
    /// Its genotype hash.
    pub genotype_hash: String,
    /// Objective values in the campaign's order (`None` if its evaluation is missing).
    pub objectives: Option<Vec<f64>>,
    /// Mean lift L_S, N.
    pub lift_mean_n: Option<f64>,
    /// Mean drive power, W.
    pub power_mean_w: Option<f64>,
    /// Peak drive torque, N·m.
    pub peak_torque_nm: Option<f64>,
    /// B.
    pub blades: Option<u32>,
    /// S, m.
    pub span_m: Option<f64>,
    /// C_MS.
    pub c_ms: Option<f64>,
    /// The expressed wing (not in the view; from `individuals`).
    #[serde(skip)]
    pub wing: Option<Value>,
    /// The genes (not in the view; from `individuals`).
    #[serde(skip)]
    pub genotype: Option<Vec<f64>>,
}

/// One row of the `hypervolume_by_generation` view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HypervolumeRow {
    /// Generation.
    pub generation: u32,
    /// Hypervolume of its front, objective units (`None` if not computed).
    pub hypervolume: Option<f64>,
    /// Members of its front.
    pub front_size: Option<u32>,
    /// `ok` evaluations of the generation.
    pub evaluated_count: u64,
    /// `failed` evaluations of the generation.
    pub failed_count: u64,
}

/// One row of the `transfer_gap` view, with what Table II needs besides.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransferGapRow {
    /// The transfer's id (`transfers.transfer_id`).
    pub transfer_id: i64,
    /// (generation, index) of the campaign design it was picked from; `None` for a
    /// hand design.
    pub source: Option<(u32, u32)>,
    /// Rig name.
    pub rig: String,
    /// Status.
    #[serde(serialize_with = "status_text")]
    pub status: TransferStatus,
    /// Whether measured on the emulated rig (`None` until measured).
    pub emulated: Option<bool>,
    /// L_S, N.
    pub l_s_n: f64,
    /// L_R, N (`None` until measured).
    pub l_r_n: Option<f64>,
    /// Standard deviation of L_R, N.
    pub l_r_sd_n: Option<f64>,
    /// L_max over the campaign's transfers, N.
    pub l_max_n: Option<f64>,
    /// STR = (L_R − L_S)/L_max.
    pub str_gap: Option<f64>,
    /// C_MS as stored with the transfer.
    pub c_ms: Option<f64>,
    /// Why it failed or was cancelled.
    pub reason: Option<String>,
    /// The label it was submitted with (`transfers.label`, set by a bench-agent).
    pub submitted_label: Option<String>,
    /// The wing that was built (`transfers.design_wing_json`).
    #[serde(skip)]
    pub design_wing: Value,
    /// B of the source individual (or of the design wing for a hand design).
    pub blades: Option<u32>,
    /// S of the source individual (or of the design wing), m.
    pub span_m: Option<f64>,
    /// The emulated rig's per-mechanism breakdown (`transfers.mechanisms_json`), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mechanisms: Option<Value>,
}

fn status_text<S: serde::Serializer>(s: &TransferStatus, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(s.as_str())
}

fn u64_of(v: i64) -> u64 {
    u64::try_from(v).unwrap_or(0)
}

impl Store {
    /// Run statistics of `campaign` (which must exist: see [`Store::get_campaign`]).
    pub async fn campaign_stats(&self, campaign: CampaignId) -> Result<CampaignStats> {
        let b = self.backend();
        let elapsed = match b {
            Backend::Sqlite => {
                "(julianday(MAX(completed_at)) - julianday(MIN(started_at))) * 86400.0"
            }
            Backend::Postgres => {
                "EXTRACT(EPOCH FROM (MAX(completed_at) - MIN(started_at)))::float8"
            }
        };
        let sql = format!(
            "SELECT \
             (SELECT COUNT(*) FROM generations WHERE campaign_id = $1 AND completed_at IS NOT NULL) AS done, \
             (SELECT COUNT(*) FROM evaluations WHERE campaign_id = $1 AND status = 'ok') AS ok, \
             (SELECT COUNT(*) FROM evaluations WHERE campaign_id = $1 AND status = 'failed') AS failed, \
             (SELECT COALESCE(SUM(wall_time_ms), 0.0) FROM evaluations WHERE campaign_id = $1) AS wall_ms, \
             (SELECT {elapsed} FROM generations WHERE campaign_id = $1 AND completed_at IS NOT NULL) AS elapsed_s, \
             (SELECT {} FROM generations WHERE campaign_id = $1 ORDER BY started_at LIMIT 1) AS first_at, \
             (SELECT {} FROM generations WHERE campaign_id = $1 AND completed_at IS NOT NULL \
              ORDER BY completed_at DESC LIMIT 1) AS last_at",
            b.ts_sql("started_at"),
            b.ts_sql("completed_at")
        );
        with_pool!(self, pool => {
            let r = sqlx::query(AssertSqlSafe(sql))
                .bind(campaign.0)
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("reading a campaign's statistics", e))?;
            let dec = |e| db_err("decoding a campaign's statistics", e);
            let wall_ms: f64 = r.try_get("wall_ms").map_err(dec)?;
            Ok(CampaignStats {
                generations_completed: to_u32("generations", r.try_get("done").map_err(dec)?)?,
                evaluations_ok: u64_of(r.try_get("ok").map_err(dec)?),
                evaluations_failed: u64_of(r.try_get("failed").map_err(dec)?),
                simulation_time_s: wall_ms / 1e3,
                elapsed_s: r.try_get("elapsed_s").map_err(dec)?,
                first_started_at: r.try_get("first_at").map_err(dec)?,
                last_completed_at: r.try_get("last_at").map_err(dec)?,
            })
        })
    }

    /// The `latest_front` view's rows of `campaign`, by (member_generation, member_idx),
    /// each with its expressed wing. Empty when no generation has completed.
    pub async fn latest_front_rows(&self, campaign: CampaignId) -> Result<Vec<LatestFrontRow>> {
        let sql = "SELECT lf.generation, lf.member_generation, lf.member_idx, lf.genotype_hash, \
                   lf.objectives_json, lf.lift_mean_n, lf.power_mean_w, lf.peak_torque_nm, \
                   lf.blades, lf.span_m, lf.c_ms, i.wing_json, i.genotype_json \
                   FROM latest_front lf JOIN individuals i ON i.campaign_id = lf.campaign_id \
                   AND i.generation = lf.member_generation AND i.idx = lf.member_idx \
                   WHERE lf.campaign_id = $1 ORDER BY lf.member_generation, lf.member_idx";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.0)
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading the latest front", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding the latest front", e);
                    let blades: Option<i64> = r.try_get("blades").map_err(dec)?;
                    Ok(LatestFrontRow {
                        generation: to_u32("latest_front.generation", r.try_get("generation").map_err(dec)?)?,
                        member_generation: to_u32(
                            "latest_front.member_generation",
                            r.try_get("member_generation").map_err(dec)?,
                        )?,
                        member_idx: to_u32("latest_front.member_idx", r.try_get("member_idx").map_err(dec)?)?,
                        genotype_hash: r.try_get("genotype_hash").map_err(dec)?,
                        objectives: r
                            .try_get::<Option<Json<Vec<f64>>>, _>("objectives_json")
                            .map_err(dec)?
                            .map(|j| j.0),
                        lift_mean_n: r.try_get("lift_mean_n").map_err(dec)?,
                        power_mean_w: r.try_get("power_mean_w").map_err(dec)?,
                        peak_torque_nm: r.try_get("peak_torque_nm").map_err(dec)?,
                        blades: blades.map(|b| to_u32("latest_front.blades", b)).transpose()?,
                        span_m: r.try_get("span_m").map_err(dec)?,
                        c_ms: r.try_get("c_ms").map_err(dec)?,
                        wing: r
                            .try_get::<Option<Json<Value>>, _>("wing_json")
                            .map_err(dec)?
                            .map(|j| j.0),
                        genotype: Some(
                            r.try_get::<Json<Vec<f64>>, _>("genotype_json")
                                .map_err(dec)?
                                .0,
                        ),
                    })
                })
                .collect()
        })
    }

    /// The `hypervolume_by_generation` view's rows of `campaign`, by generation.
    pub async fn hypervolume_rows(&self, campaign: CampaignId) -> Result<Vec<HypervolumeRow>> {
        let sql = "SELECT generation, hypervolume, front_size, evaluated_count, failed_count \
                   FROM hypervolume_by_generation WHERE campaign_id = $1 ORDER BY generation";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.0)
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading the hypervolume curve", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding the hypervolume curve", e);
                    let fs: Option<i64> = r.try_get("front_size").map_err(dec)?;
                    Ok(HypervolumeRow {
                        generation: to_u32("generation", r.try_get("generation").map_err(dec)?)?,
                        hypervolume: r.try_get("hypervolume").map_err(dec)?,
                        front_size: fs.map(|v| to_u32("front_size", v)).transpose()?,
                        evaluated_count: u64_of(r.try_get("evaluated_count").map_err(dec)?),
                        failed_count: u64_of(r.try_get("failed_count").map_err(dec)?),
                    })
                })
                .collect()
        })
    }

    /// The `transfer_gap` view's rows of `campaign` (every status), by transfer id, with
    /// the built wing and B, S of the source individual; `None` gives the transfers of
    /// no campaign (hand designs).
    pub async fn campaign_transfers(
        &self,
        campaign: Option<CampaignId>,
    ) -> Result<Vec<TransferGapRow>> {
        let sql = "SELECT g.transfer_id, g.generation, g.idx, g.rig, g.status, g.emulated, \
                   g.l_s_n, g.l_r_n, g.l_r_sd_n, g.l_max_n, g.str, g.c_ms, t.reason, t.label, \
                   t.design_wing_json, t.mechanisms_json, i.blades, i.span_m \
                   FROM transfer_gap g JOIN transfers t ON t.transfer_id = g.transfer_id \
                   LEFT JOIN individuals i ON i.campaign_id = g.campaign_id \
                   AND i.generation = g.generation AND i.idx = g.idx \
                   WHERE ($1 IS NULL AND g.campaign_id IS NULL) OR g.campaign_id = $1 \
                   ORDER BY g.transfer_id";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.map(|c| c.0))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading the campaign's transfers", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding a transfer", e);
                    let g: Option<i64> = r.try_get("generation").map_err(dec)?;
                    let i: Option<i64> = r.try_get("idx").map_err(dec)?;
                    let source = match (g, i) {
                        (Some(g), Some(i)) => Some((
                            to_u32("transfers.generation", g)?,
                            to_u32("transfers.idx", i)?,
                        )),
                        _ => None,
                    };
                    let status: String = r.try_get("status").map_err(dec)?;
                    let design_wing = r
                        .try_get::<Json<Value>, _>("design_wing_json")
                        .map_err(dec)?
                        .0;
                    let blades: Option<i64> = r.try_get("blades").map_err(dec)?;
                    let mut blades = blades.map(|b| to_u32("individuals.blades", b)).transpose()?;
                    let mut span_m: Option<f64> = r.try_get("span_m").map_err(dec)?;
                    if blades.is_none() || span_m.is_none() {
                        // A hand design: B and S of the wing that was built.
                        if let Ok(w) = serde_json::from_value::<wing::Wing>(design_wing.clone()) {
                            blades = blades.or(u32::try_from(w.blade_count()).ok());
                            span_m = span_m.or(Some(w.span_m()));
                        }
                    }
                    Ok(TransferGapRow {
                        transfer_id: r.try_get("transfer_id").map_err(dec)?,
                        source,
                        rig: r.try_get("rig").map_err(dec)?,
                        status: status.parse()?,
                        emulated: r.try_get("emulated").map_err(dec)?,
                        l_s_n: r.try_get("l_s_n").map_err(dec)?,
                        l_r_n: r.try_get("l_r_n").map_err(dec)?,
                        l_r_sd_n: r.try_get("l_r_sd_n").map_err(dec)?,
                        l_max_n: r.try_get("l_max_n").map_err(dec)?,
                        str_gap: r.try_get("str").map_err(dec)?,
                        c_ms: r.try_get("c_ms").map_err(dec)?,
                        reason: r.try_get("reason").map_err(dec)?,
                        submitted_label: r.try_get("label").map_err(dec)?,
                        design_wing,
                        blades,
                        span_m,
                        mechanisms: r
                            .try_get::<Option<Json<Value>>, _>("mechanisms_json")
                            .map_err(dec)?
                            .map(|j| j.0),
                    })
                })
                .collect()
        })
    }
}
