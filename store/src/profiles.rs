//! Simulator profiles (`sim_profiles`) and the measured transfers a calibration reads.
//!
//! A profile is immutable once stored; storing one under a name that exists makes the
//! next version of that name, chosen in the insert itself, so two calibrations racing on
//! one name get distinct versions (the unique key refuses a duplicate; the caller may
//! retry).

use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{CampaignId, finite};
use super::{Store, db_err, with_pool};
use crate::error::{Error, Result};

/// A profile to store (the version is assigned by the store).
#[derive(Debug, Clone, PartialEq)]
pub struct NewProfile {
    /// Its name, 1 to 100 characters.
    pub name: String,
    /// The unprofiled simulator's version tag the fit was made with.
    pub base_sim_version: String,
    /// The engine (`chain`, `rapier`).
    pub engine: String,
    /// The factors, in the order stroke gain, aero force scale, twist stiffness scale.
    pub values: [f64; 3],
    /// Their sds.
    pub sds: [f64; 3],
    /// Covariance of the log factors (JSON 3×3).
    pub covariance_log: Value,
    /// The lift noise scale the profile leaves, N.
    pub lift_sd_n: f64,
    /// L_R RMSE of the unprofiled simulator on the fitted transfers, N.
    pub rmse_unprofiled_n: f64,
    /// L_R RMSE of the leave-one-out predictions, N.
    pub rmse_loo_n: Option<f64>,
    /// The transfer ids fitted on.
    pub transfers: Vec<i64>,
    /// The leave-one-out table (JSON array).
    pub loo: Value,
    /// The method, one sentence.
    pub method: String,
}

/// A stored profile.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileRow {
    /// Its id (what `[problem.sim] profile = ID` names).
    pub id: i64,
    /// Its version within its name, from 1.
    pub version: i64,
    /// As stored.
    pub profile: NewProfile,
    /// When stored, ISO-8601 UTC.
    pub created_at: String,
}

/// A measured transfer with what a calibration needs.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredTransfer {
    /// Its id.
    pub transfer_id: i64,
    /// Its campaign (`None`: a hand design).
    pub campaign: Option<CampaignId>,
    /// Its label (as submitted), if any.
    pub label: Option<String>,
    /// The wing as built (JSON).
    pub design_wing: Value,
    /// The commanded stroke (JSON), when the agent reported it.
    pub stroke: Option<Value>,
    /// Measured cycles, when reported.
    pub cycles: Option<u32>,
    /// Measured mean lift, N.
    pub lift_mean_n: f64,
    /// Its cycle-to-cycle sd, N.
    pub lift_sd_n: Option<f64>,
    /// The archived recording's path on the agent's host, and its SHA-256.
    pub artefact: Option<(String, String)>,
    /// Whether the emulated rig measured it.
    pub emulated: Option<bool>,
}

const PROFILE_COLUMNS: &str = "profile_id, name, version, base_sim_version, engine, \
    stroke_gain, stroke_gain_sd, aero_force_scale, aero_force_scale_sd, \
    twist_stiffness_scale, twist_stiffness_scale_sd, covariance_log_json, lift_sd_n, \
    rmse_unprofiled_n, rmse_loo_n, transfers_json, loo_json, method";

impl Store {
    /// Store a profile as the next version of its name; returns the stored row.
    pub async fn create_profile(&self, p: &NewProfile) -> Result<ProfileRow> {
        check_profile(p)?;
        let sql = "INSERT INTO sim_profiles (name, version, base_sim_version, engine, stroke_gain, \
         stroke_gain_sd, aero_force_scale, aero_force_scale_sd, twist_stiffness_scale, \
         twist_stiffness_scale_sd, covariance_log_json, lift_sd_n, rmse_unprofiled_n, \
         rmse_loo_n, transfers_json, loo_json, method) \
         SELECT $1, COALESCE(MAX(version), 0) + 1, $2, $3, $4, $5, $6, $7, $8, $9, $10, \
         $11, $12, $13, $14, $15, $16 FROM sim_profiles WHERE name = $1 \
         RETURNING profile_id";
        let id: i64 = with_pool!(self, pool => sqlx::query_scalar(sql)
            .bind(&p.name)
            .bind(&p.base_sim_version)
            .bind(&p.engine)
            .bind(p.values[0])
            .bind(p.sds[0])
            .bind(p.values[1])
            .bind(p.sds[1])
            .bind(p.values[2])
            .bind(p.sds[2])
            .bind(Json(&p.covariance_log))
            .bind(p.lift_sd_n)
            .bind(p.rmse_unprofiled_n)
            .bind(p.rmse_loo_n)
            .bind(Json(&p.transfers))
            .bind(Json(&p.loo))
            .bind(&p.method)
            .fetch_one(pool)
            .await)
        .map_err(|e| db_err("storing a simulator profile", e))?;
        self.get_profile(id).await
    }

    /// One profile by id, or [`Error::NotFound`].
    pub async fn get_profile(&self, id: i64) -> Result<ProfileRow> {
        self.profiles_where(Some(id), None)
            .await?
            .pop()
            .ok_or_else(|| Error::NotFound {
                what: format!("simulator profile {id}"),
            })
    }

    /// The latest version of the profile `name`, or [`Error::NotFound`].
    pub async fn latest_profile(&self, name: &str) -> Result<ProfileRow> {
        self.profiles_where(None, Some(name))
            .await?
            .pop()
            .ok_or_else(|| Error::NotFound {
                what: format!("simulator profile named {name:?}"),
            })
    }

    /// Every profile, by id.
    pub async fn list_profiles(&self) -> Result<Vec<ProfileRow>> {
        self.profiles_where(None, None).await
    }

    /// Profiles with id `id` and name `name` (each `None`: any), by id.
    async fn profiles_where(&self, id: Option<i64>, name: Option<&str>) -> Result<Vec<ProfileRow>> {
        let sql = format!(
            "SELECT {PROFILE_COLUMNS}, {} AS created_at FROM sim_profiles \
             WHERE ($1 IS NULL OR profile_id = $1) AND ($2 IS NULL OR name = $2) \
             ORDER BY profile_id",
            self.backend().ts_sql("created_at")
        );
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .bind(id)
                .bind(name)
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading simulator profiles", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding a simulator profile", e);
                    let f = |c: &str| r.try_get::<f64, _>(c).map_err(dec);
                    Ok(ProfileRow {
                        id: r.try_get("profile_id").map_err(dec)?,
                        version: r.try_get("version").map_err(dec)?,
                        created_at: r.try_get("created_at").map_err(dec)?,
                        profile: NewProfile {
                            name: r.try_get("name").map_err(dec)?,
                            base_sim_version: r.try_get("base_sim_version").map_err(dec)?,
                            engine: r.try_get("engine").map_err(dec)?,
                            values: [f("stroke_gain")?, f("aero_force_scale")?, f("twist_stiffness_scale")?],
                            sds: [f("stroke_gain_sd")?, f("aero_force_scale_sd")?, f("twist_stiffness_scale_sd")?],
                            covariance_log: r.try_get::<Json<Value>, _>("covariance_log_json").map_err(dec)?.0,
                            lift_sd_n: f("lift_sd_n")?,
                            rmse_unprofiled_n: f("rmse_unprofiled_n")?,
                            rmse_loo_n: r.try_get("rmse_loo_n").map_err(dec)?,
                            transfers: r.try_get::<Json<Vec<i64>>, _>("transfers_json").map_err(dec)?.0,
                            loo: r.try_get::<Json<Value>, _>("loo_json").map_err(dec)?.0,
                            method: r.try_get("method").map_err(dec)?,
                        },
                    })
                })
                .collect()
        })
    }

    /// The measured transfers of `campaign` and, with `with_hand`, of the hand designs
    /// (transfers of no campaign), by transfer id. Failed, cancelled and unmeasured jobs
    /// are not results and are not returned.
    pub async fn measured_transfers(
        &self,
        campaign: Option<CampaignId>,
        with_hand: bool,
    ) -> Result<Vec<MeasuredTransfer>> {
        let sql = "SELECT transfer_id, campaign_id, label, design_wing_json, stroke_json, cycles, \
                   lift_mean_n, lift_sd_n, artefact_path, artefact_sha256, emulated \
                   FROM transfers WHERE status = 'measured' AND lift_mean_n IS NOT NULL \
                   AND (($1 IS NOT NULL AND campaign_id = $1) OR ($2 AND campaign_id IS NULL)) \
                   ORDER BY transfer_id";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.map(|c| c.0))
                .bind(with_hand)
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading measured transfers", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding a measured transfer", e);
                    let cycles: Option<i64> = r.try_get("cycles").map_err(dec)?;
                    let path: Option<String> = r.try_get("artefact_path").map_err(dec)?;
                    let sha: Option<String> = r.try_get("artefact_sha256").map_err(dec)?;
                    let campaign: Option<i64> = r.try_get("campaign_id").map_err(dec)?;
                    Ok(MeasuredTransfer {
                        transfer_id: r.try_get("transfer_id").map_err(dec)?,
                        campaign: campaign.map(CampaignId),
                        label: r.try_get("label").map_err(dec)?,
                        design_wing: r.try_get::<Json<Value>, _>("design_wing_json").map_err(dec)?.0,
                        stroke: r
                            .try_get::<Option<Json<Value>>, _>("stroke_json")
                            .map_err(dec)?
                            .map(|j| j.0),
                        cycles: cycles.and_then(|c| u32::try_from(c).ok()),
                        lift_mean_n: r.try_get("lift_mean_n").map_err(dec)?,
                        lift_sd_n: r.try_get("lift_sd_n").map_err(dec)?,
                        artefact: path.zip(sha),
                        emulated: r.try_get("emulated").map_err(dec)?,
                    })
                })
                .collect()
        })
    }
}

fn check_profile(p: &NewProfile) -> Result<()> {
    let name = p.name.trim();
    if name.is_empty() || p.name.chars().count() > 100 || name != p.name {
        return Err(Error::invalid(
            "profile name",
            format!(
                "{:?} must be 1 to 100 characters without surrounding spaces",
                p.name
            ),
        ));
    }
    for (i, (v, sd)) in p.values.iter().zip(&p.sds).enumerate() {
        finite(&format!("profile value {i}"), *v)?;
        finite(&format!("profile sd {i}"), *sd)?;
        if *v <= 0.0 || *sd < 0.0 {
            return Err(Error::invalid(
                format!("profile value {i}"),
                format!("a factor must be positive and its sd non-negative, got {v} ± {sd}"),
            ));
        }
    }
    finite("lift_sd_n", p.lift_sd_n)?;
    finite("rmse_unprofiled_n", p.rmse_unprofiled_n)?;
    if let Some(r) = p.rmse_loo_n {
        finite("rmse_loo_n", r)?;
    }
    if p.transfers.is_empty() {
        return Err(Error::invalid(
            "profile transfers",
            "a profile is fitted on at least one transfer",
        ));
    }
    Ok(())
}
