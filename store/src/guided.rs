//! Rounds of transferability-guided campaigns (`guided_rounds`, `guided_picks`): what
//! each round picked for the rig and why, the bench job of each pick and its outcome, and
//! the surrogate fitted after the round (JSON, enough to rebuild it exactly).
//!
//! A round is written in steps that a coordinator killed between any two can resume
//! from: the picks (one transaction with the round), then each pick's job as it is
//! submitted, then each outcome, then the fitted surrogate, which closes the round.

use serde_json::Value;
use sqlx::Row;
use sqlx::types::Json;

use super::types::{CampaignId, finite};
use super::{Store, db_err, with_pool};
use crate::error::{Error, Result};

/// What happened to a pick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickStatus {
    /// Chosen, not yet submitted.
    Picked,
    /// A bench job exists for it.
    Submitted,
    /// The rig measured it (a result).
    Measured,
    /// The job failed (not a result).
    Failed,
    /// The job was cancelled or interrupted (not a result).
    Cancelled,
    /// The agent refused the design at submit (no job, not a result).
    Refused,
}

impl PickStatus {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            PickStatus::Picked => "picked",
            PickStatus::Submitted => "submitted",
            PickStatus::Measured => "measured",
            PickStatus::Failed => "failed",
            PickStatus::Cancelled => "cancelled",
            PickStatus::Refused => "refused",
        }
    }

    fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "picked" => PickStatus::Picked,
            "submitted" => PickStatus::Submitted,
            "measured" => PickStatus::Measured,
            "failed" => PickStatus::Failed,
            "cancelled" => PickStatus::Cancelled,
            "refused" => PickStatus::Refused,
            other => {
                return Err(Error::Internal {
                    reason: format!("a stored guided pick has the unknown status {other:?}"),
                });
            }
        })
    }
}

/// A pick to store with its round.
#[derive(Debug, Clone, PartialEq)]
pub struct NewGuidedPick {
    /// The design's generation and index in the campaign.
    pub generation: u32,
    /// Its index.
    pub index: u32,
    /// Label on the build sheet and the job.
    pub label: String,
    /// The bench job's idempotency key.
    pub client_key: String,
    /// The surrogate's descriptors of the design (JSON).
    pub descriptor: Value,
    /// L_S, N.
    pub sim_lift_n: f64,
    /// Predicted L_R and its sd, N.
    pub predicted_real_lift_n: f64,
    /// Its sd, N.
    pub predicted_sd_n: f64,
    /// Build hours.
    pub cost_h: f64,
    /// Pick score, N/h.
    pub score: f64,
    /// Why, one sentence.
    pub why: String,
}

/// A stored pick.
#[derive(Debug, Clone, PartialEq)]
pub struct GuidedPick {
    /// Its place in the round.
    pub pick: u32,
    /// As picked.
    pub new: NewGuidedPick,
    /// Where it is.
    pub status: PickStatus,
    /// The agent and job, once submitted.
    pub job: Option<(String, i64)>,
    /// Why it failed or was refused.
    pub reason: Option<String>,
    /// The stored transfer, once measured.
    pub transfer_id: Option<i64>,
    /// L_R, N, once measured.
    pub real_lift_n: Option<f64>,
}

/// A stored round.
#[derive(Debug, Clone, PartialEq)]
pub struct GuidedRound {
    /// The campaign.
    pub campaign: CampaignId,
    /// Its number, from 0.
    pub round: u32,
    /// The generation it followed.
    pub after_generation: u32,
    /// The simulator profile the campaign ran on, if any.
    pub profile_id: Option<i64>,
    /// The surrogate fitted after it (closes the round).
    pub surrogate: Option<Value>,
    /// Its predictions (JSON), stored with the surrogate.
    pub predictions: Option<Value>,
    /// Leave-one-out RMSE of L_R of the surrogate, N.
    pub loo_rmse_n: Option<f64>,
    /// The picks, in order.
    pub picks: Vec<GuidedPick>,
}

impl Store {
    /// Store round `round` of `campaign` with its picks, in one transaction. Storing a
    /// round that exists is [`Error::Conflict`] (a round's picks never change).
    pub async fn create_guided_round(
        &self,
        campaign: CampaignId,
        round: u32,
        after_generation: u32,
        profile_id: Option<i64>,
        picks: &[NewGuidedPick],
    ) -> Result<()> {
        for p in picks {
            for (n, v) in [
                ("sim_lift_n", p.sim_lift_n),
                ("predicted_real_lift_n", p.predicted_real_lift_n),
                ("predicted_sd_n", p.predicted_sd_n),
                ("cost_h", p.cost_h),
                ("score", p.score),
            ] {
                finite(&format!("guided pick {}/{} {n}", p.generation, p.index), v)?;
            }
        }
        let op = "storing a guided round";
        let round_sql = "INSERT INTO guided_rounds (campaign_id, round, after_generation, profile_id) \
                         VALUES ($1, $2, $3, $4)";
        let pick_sql = "INSERT INTO guided_picks (campaign_id, round, pick, generation, idx, label, \
                        client_key, descriptor_json, sim_lift_n, predicted_real_lift_n, \
                        predicted_sd_n, cost_h, score, why) \
                        VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)";
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            sqlx::query(round_sql)
                .bind(campaign.0)
                .bind(i64::from(round))
                .bind(i64::from(after_generation))
                .bind(profile_id)
                .execute(&mut *tx)
                .await
                .map_err(|e| conflict_or(op, e, campaign, round))?;
            for (i, p) in picks.iter().enumerate() {
                sqlx::query(pick_sql)
                    .bind(campaign.0)
                    .bind(i64::from(round))
                    .bind(i as i64)
                    .bind(i64::from(p.generation))
                    .bind(i64::from(p.index))
                    .bind(&p.label)
                    .bind(&p.client_key)
                    .bind(Json(&p.descriptor))
                    .bind(p.sim_lift_n)
                    .bind(p.predicted_real_lift_n)
                    .bind(p.predicted_sd_n)
                    .bind(p.cost_h)
                    .bind(p.score)
                    .bind(&p.why)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
            }
            tx.commit().await.map_err(|e| db_err(op, e))
        })
    }

    /// Record that pick `pick` of a round was submitted as `job_id` on `agent_id`, or
    /// refused (`job` `None`, with the agent's `reason`).
    pub async fn set_guided_pick_job(
        &self,
        campaign: CampaignId,
        round: u32,
        pick: u32,
        job: Option<(&str, i64)>,
        reason: Option<&str>,
    ) -> Result<()> {
        self.retrying("recording a guided pick's job", || {
            self.set_guided_pick_job_once(campaign, round, pick, job, reason)
        })
        .await
    }

    /// One attempt of [`Store::set_guided_pick_job`].
    async fn set_guided_pick_job_once(
        &self,
        campaign: CampaignId,
        round: u32,
        pick: u32,
        job: Option<(&str, i64)>,
        reason: Option<&str>,
    ) -> Result<()> {
        let status = if job.is_some() {
            PickStatus::Submitted
        } else {
            PickStatus::Refused
        };
        let sql = format!(
            "UPDATE guided_picks SET status = $1, agent_id = $2, job_id = $3, reason = $4, \
             updated_at = {} WHERE campaign_id = $5 AND round = $6 AND pick = $7",
            self.backend().now_sql()
        );
        let n = with_pool!(self, pool => sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(status.as_str())
            .bind(job.map(|j| j.0.to_string()))
            .bind(job.map(|j| j.1))
            .bind(reason.map(str::to_string))
            .bind(campaign.0)
            .bind(i64::from(round))
            .bind(i64::from(pick))
            .execute(pool)
            .await
            .map(|r| r.rows_affected()))
        .map_err(|e| db_err("recording a guided pick's job", e))?;
        found(n, campaign, round, pick)
    }

    /// Record a pick's outcome: measured (with its transfer and L_R) or not a result.
    pub async fn set_guided_pick_outcome(
        &self,
        campaign: CampaignId,
        round: u32,
        pick: u32,
        status: PickStatus,
        measured: Option<(i64, f64)>,
        reason: Option<&str>,
    ) -> Result<()> {
        self.retrying("recording a guided pick's outcome", || {
            self.set_guided_pick_outcome_once(campaign, round, pick, status, measured, reason)
        })
        .await
    }

    /// One attempt of [`Store::set_guided_pick_outcome`].
    async fn set_guided_pick_outcome_once(
        &self,
        campaign: CampaignId,
        round: u32,
        pick: u32,
        status: PickStatus,
        measured: Option<(i64, f64)>,
        reason: Option<&str>,
    ) -> Result<()> {
        if (status == PickStatus::Measured) != measured.is_some() {
            return Err(Error::invalid(
                "guided pick outcome",
                "a measured pick has a transfer and L_R, and only a measured one",
            ));
        }
        if let Some((_, l)) = measured {
            finite("guided pick real_lift_n", l)?;
        }
        let sql = format!(
            "UPDATE guided_picks SET status = $1, transfer_id = $2, real_lift_n = $3, \
             reason = $4, updated_at = {} WHERE campaign_id = $5 AND round = $6 AND pick = $7",
            self.backend().now_sql()
        );
        let n = with_pool!(self, pool => sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(status.as_str())
            .bind(measured.map(|m| m.0))
            .bind(measured.map(|m| m.1))
            .bind(reason.map(str::to_string))
            .bind(campaign.0)
            .bind(i64::from(round))
            .bind(i64::from(pick))
            .execute(pool)
            .await
            .map(|r| r.rows_affected()))
        .map_err(|e| db_err("recording a guided pick's outcome", e))?;
        found(n, campaign, round, pick)
    }

    /// Close a round with the surrogate fitted after it.
    pub async fn set_guided_round_fitted(
        &self,
        campaign: CampaignId,
        round: u32,
        surrogate: &Value,
        predictions: &Value,
        loo_rmse_n: Option<f64>,
    ) -> Result<()> {
        self.retrying("closing a guided round", || {
            self.set_guided_round_fitted_once(campaign, round, surrogate, predictions, loo_rmse_n)
        })
        .await
    }

    /// One attempt of [`Store::set_guided_round_fitted`].
    async fn set_guided_round_fitted_once(
        &self,
        campaign: CampaignId,
        round: u32,
        surrogate: &Value,
        predictions: &Value,
        loo_rmse_n: Option<f64>,
    ) -> Result<()> {
        let sql = format!(
            "UPDATE guided_rounds SET status = 'fitted', surrogate_json = $1, \
             predictions_json = $2, loo_rmse_n = $3, fitted_at = {} \
             WHERE campaign_id = $4 AND round = $5 AND status = 'picked'",
            self.backend().now_sql()
        );
        let n = with_pool!(self, pool => sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(Json(surrogate))
            .bind(Json(predictions))
            .bind(loo_rmse_n.filter(|v| v.is_finite()))
            .bind(campaign.0)
            .bind(i64::from(round))
            .execute(pool)
            .await
            .map(|r| r.rows_affected()))
        .map_err(|e| db_err("storing a round's surrogate", e))?;
        if n == 0 {
            return Err(Error::NotFound {
                what: format!("open guided round {round} of campaign {campaign}"),
            });
        }
        Ok(())
    }

    /// Every round of `campaign` with its picks, in order.
    pub async fn guided_rounds(&self, campaign: CampaignId) -> Result<Vec<GuidedRound>> {
        self.retrying("reading a campaign's guided rounds", || {
            self.guided_rounds_once(campaign)
        })
        .await
    }

    /// One attempt of [`Store::guided_rounds`].
    async fn guided_rounds_once(&self, campaign: CampaignId) -> Result<Vec<GuidedRound>> {
        let rounds_sql = "SELECT round, after_generation, profile_id, surrogate_json, \
                          predictions_json, loo_rmse_n FROM guided_rounds \
                          WHERE campaign_id = $1 ORDER BY round";
        let picks_sql = "SELECT round, pick, generation, idx, label, client_key, descriptor_json, \
                         sim_lift_n, predicted_real_lift_n, predicted_sd_n, cost_h, score, why, \
                         status, agent_id, job_id, reason, transfer_id, real_lift_n \
                         FROM guided_picks WHERE campaign_id = $1 ORDER BY round, pick";
        with_pool!(self, pool => {
            let op = "reading guided rounds";
            let rows = sqlx::query(rounds_sql).bind(campaign.0).fetch_all(pool).await
                .map_err(|e| db_err(op, e))?;
            let mut rounds = Vec::with_capacity(rows.len());
            for r in &rows {
                let dec = |e| db_err("decoding a guided round", e);
                rounds.push(GuidedRound {
                    campaign,
                    round: u32_of(r.try_get("round").map_err(dec)?)?,
                    after_generation: u32_of(r.try_get("after_generation").map_err(dec)?)?,
                    profile_id: r.try_get("profile_id").map_err(dec)?,
                    surrogate: r.try_get::<Option<Json<Value>>, _>("surrogate_json").map_err(dec)?.map(|j| j.0),
                    predictions: r.try_get::<Option<Json<Value>>, _>("predictions_json").map_err(dec)?.map(|j| j.0),
                    loo_rmse_n: r.try_get("loo_rmse_n").map_err(dec)?,
                    picks: Vec::new(),
                });
            }
            let rows = sqlx::query(picks_sql).bind(campaign.0).fetch_all(pool).await
                .map_err(|e| db_err(op, e))?;
            for r in &rows {
                let dec = |e| db_err("decoding a guided pick", e);
                let round = u32_of(r.try_get("round").map_err(dec)?)?;
                let agent: Option<String> = r.try_get("agent_id").map_err(dec)?;
                let job: Option<i64> = r.try_get("job_id").map_err(dec)?;
                let pick = GuidedPick {
                    pick: u32_of(r.try_get("pick").map_err(dec)?)?,
                    new: NewGuidedPick {
                        generation: u32_of(r.try_get("generation").map_err(dec)?)?,
                        index: u32_of(r.try_get("idx").map_err(dec)?)?,
                        label: r.try_get("label").map_err(dec)?,
                        client_key: r.try_get("client_key").map_err(dec)?,
                        descriptor: r.try_get::<Json<Value>, _>("descriptor_json").map_err(dec)?.0,
                        sim_lift_n: r.try_get("sim_lift_n").map_err(dec)?,
                        predicted_real_lift_n: r.try_get("predicted_real_lift_n").map_err(dec)?,
                        predicted_sd_n: r.try_get("predicted_sd_n").map_err(dec)?,
                        cost_h: r.try_get("cost_h").map_err(dec)?,
                        score: r.try_get("score").map_err(dec)?,
                        why: r.try_get("why").map_err(dec)?,
                    },
                    status: PickStatus::parse(&r.try_get::<String, _>("status").map_err(dec)?)?,
                    job: agent.zip(job),
                    reason: r.try_get("reason").map_err(dec)?,
                    transfer_id: r.try_get("transfer_id").map_err(dec)?,
                    real_lift_n: r.try_get("real_lift_n").map_err(dec)?,
                };
                match rounds.iter_mut().find(|g| g.round == round) {
                    Some(g) => g.picks.push(pick),
                    None => return Err(Error::Internal { reason: format!("a guided pick of the missing round {round}") }),
                }
            }
            Ok(rounds)
        })
    }
}

/// An update that touched no row names the pick.
fn found(rows: u64, campaign: CampaignId, round: u32, pick: u32) -> Result<()> {
    if rows == 0 {
        return Err(Error::NotFound {
            what: format!("guided pick {pick} of round {round} of campaign {campaign}"),
        });
    }
    Ok(())
}

fn u32_of(v: i64) -> Result<u32> {
    u32::try_from(v).map_err(|_| Error::Internal {
        reason: format!("{v} is not a round, pick, generation or index"),
    })
}

fn conflict_or(op: &str, e: sqlx::Error, campaign: CampaignId, round: u32) -> Error {
    match &e {
        sqlx::Error::Database(d) if d.is_unique_violation() => Error::Precondition {
            reason: format!("guided round {round} of campaign {campaign} is already stored"),
        },
        _ => db_err(op, e),
    }
}
