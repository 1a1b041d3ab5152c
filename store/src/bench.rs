//! Workers (registration, heartbeats), transfers (bench jobs and their measured
//! results) and the append-only event log.

use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{
    CampaignId, DeliveredTransfer, EventRow, JobKey, NewTransfer, TransferId, TransferListRow,
    TransferResult, TransferRow, TransferStatus, WorkerId, WorkerRegistration, WorkerRow, finite,
    finite_opt,
};
use super::{Store, db_err, to_u32, with_pool};
use crate::error::{Error, Result};

impl Store {
    /// Register a worker by name, or refresh its registration (and heartbeat) if the
    /// name is known; returns its stable id.
    pub async fn upsert_worker(&self, w: &WorkerRegistration) -> Result<WorkerId> {
        self.retrying("registering a worker", || self.upsert_worker_once(w))
            .await
    }

    /// One attempt of [`Store::upsert_worker`].
    async fn upsert_worker_once(&self, w: &WorkerRegistration) -> Result<WorkerId> {
        if w.threads == 0 {
            return Err(Error::invalid(
                "threads",
                "a worker offers at least 1 thread",
            ));
        }
        let now = self.backend().now_sql();
        let sql = format!(
            "INSERT INTO workers (name, host, sim_version, protocol_version, threads) \
             VALUES ($1, $2, $3, $4, $5) ON CONFLICT (name) DO UPDATE SET host = excluded.host, \
             sim_version = excluded.sim_version, protocol_version = excluded.protocol_version, \
             threads = excluded.threads, last_heartbeat_at = {now} RETURNING worker_id"
        );
        let id: i64 = with_pool!(self, pool => sqlx::query_scalar(AssertSqlSafe(sql))
            .bind(&w.name)
            .bind(&w.host)
            .bind(&w.sim_version)
            .bind(i64::from(w.protocol_version))
            .bind(i64::from(w.threads))
            .fetch_one(pool)
            .await)
        .map_err(|e| db_err("registering a worker", e))?;
        Ok(WorkerId(id))
    }

    /// Record a heartbeat of a registered worker.
    pub async fn heartbeat(&self, worker: WorkerId) -> Result<()> {
        let sql = format!(
            "UPDATE workers SET last_heartbeat_at = {} WHERE worker_id = $1",
            self.backend().now_sql()
        );
        let done = with_pool!(self, pool => sqlx::query(AssertSqlSafe(sql))
            .bind(worker.0)
            .execute(pool)
            .await
            .map(|d| d.rows_affected()))
        .map_err(|e| db_err("recording a heartbeat", e))?;
        if done == 0 {
            return Err(Error::NotFound {
                what: format!("worker {worker}"),
            });
        }
        Ok(())
    }

    /// Every registered worker, by id.
    pub async fn list_workers(&self) -> Result<Vec<WorkerRow>> {
        let b = self.backend();
        let sql = format!(
            "SELECT worker_id, name, host, sim_version, protocol_version, threads, \
             {} AS registered_at, {} AS last_heartbeat_at FROM workers ORDER BY worker_id",
            b.ts_sql("registered_at"),
            b.ts_sql("last_heartbeat_at")
        );
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("listing workers", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding a worker", e);
                    Ok(WorkerRow {
                        id: WorkerId(r.try_get("worker_id").map_err(dec)?),
                        registration: WorkerRegistration {
                            name: r.try_get("name").map_err(dec)?,
                            host: r.try_get("host").map_err(dec)?,
                            sim_version: r.try_get("sim_version").map_err(dec)?,
                            protocol_version: to_u32(
                                "workers.protocol_version",
                                r.try_get("protocol_version").map_err(dec)?,
                            )?,
                            threads: to_u32("workers.threads", r.try_get("threads").map_err(dec)?)?,
                        },
                        registered_at: r.try_get("registered_at").map_err(dec)?,
                        last_heartbeat_at: r.try_get("last_heartbeat_at").map_err(dec)?,
                    })
                })
                .collect()
        })
    }

    /// Submit a bench job (status `queued`); returns its id.
    pub async fn create_transfer(&self, t: &NewTransfer) -> Result<TransferId> {
        finite("sim_lift_mean_n", t.sim_lift_mean_n)?;
        finite_opt("c_ms", t.c_ms)?;
        let sql = "INSERT INTO transfers (campaign_id, generation, idx, design_wing_json, \
                   sim_lift_mean_n, c_ms, rig) VALUES ($1, $2, $3, $4, $5, $6, $7) \
                   RETURNING transfer_id";
        let id: i64 = with_pool!(self, pool => sqlx::query_scalar(sql)
            .bind(t.source.map(|k| k.campaign.0))
            .bind(t.source.map(|k| i64::from(k.generation)))
            .bind(t.source.map(|k| i64::from(k.index)))
            .bind(Json(&t.design_wing))
            .bind(t.sim_lift_mean_n)
            .bind(t.c_ms)
            .bind(&t.rig)
            .fetch_one(pool)
            .await)
        .map_err(|e| db_err("creating a transfer", e))?;
        Ok(TransferId(id))
    }

    /// Move a transfer to `status`, replacing its operator steps if given and setting
    /// `reason` (why it failed or was cancelled; `None` clears it).
    pub async fn update_transfer(
        &self,
        id: TransferId,
        status: TransferStatus,
        steps: Option<&Value>,
        reason: Option<&str>,
    ) -> Result<()> {
        let sql = format!(
            "UPDATE transfers SET status = $1, steps_json = COALESCE($2, steps_json), \
             reason = $3, updated_at = {} WHERE transfer_id = $4",
            self.backend().now_sql()
        );
        let done = with_pool!(self, pool => sqlx::query(AssertSqlSafe(sql))
            .bind(status.as_str())
            .bind(steps.map(Json))
            .bind(reason)
            .bind(id.0)
            .execute(pool)
            .await
            .map(|d| d.rows_affected()))
        .map_err(|e| db_err("updating a transfer", e))?;
        if done == 0 {
            return Err(Error::NotFound {
                what: format!("transfer {id}"),
            });
        }
        Ok(())
    }

    /// Store a transfer's measured result and mark it `measured`.
    pub async fn record_transfer_result(&self, id: TransferId, r: &TransferResult) -> Result<()> {
        finite("lift_mean_n", r.lift_mean_n)?;
        finite("lift_sd_n", r.lift_sd_n)?;
        let now = self.backend().now_sql();
        let sql = format!(
            "UPDATE transfers SET status = 'measured', lift_mean_n = $1, lift_sd_n = $2, \
             artefact_path = $3, artefact_sha256 = $4, emulated = $5, reason = NULL, \
             updated_at = {now}, measured_at = {now} WHERE transfer_id = $6"
        );
        let done = with_pool!(self, pool => sqlx::query(AssertSqlSafe(sql))
            .bind(r.lift_mean_n)
            .bind(r.lift_sd_n)
            .bind(&r.artefact_path)
            .bind(&r.artefact_sha256)
            .bind(r.emulated)
            .bind(id.0)
            .execute(pool)
            .await
            .map(|d| d.rows_affected()))
        .map_err(|e| db_err("recording a transfer result", e))?;
        if done == 0 {
            return Err(Error::NotFound {
                what: format!("transfer {id}"),
            });
        }
        Ok(())
    }

    /// One transfer, or [`Error::NotFound`].
    pub async fn get_transfer(&self, id: TransferId) -> Result<TransferRow> {
        let b = self.backend();
        let sql = format!(
            "SELECT transfer_id, campaign_id, generation, idx, design_wing_json, sim_lift_mean_n, \
             c_ms, rig, status, steps_json, lift_mean_n, lift_sd_n, artefact_path, \
             artefact_sha256, emulated, reason, {} AS created_at, {} AS updated_at, \
             {} AS measured_at FROM transfers WHERE transfer_id = $1",
            b.ts_sql("created_at"),
            b.ts_sql("updated_at"),
            b.ts_sql("measured_at")
        );
        let row = with_pool!(self, pool => {
            let row = sqlx::query(AssertSqlSafe(sql))
                .bind(id.0)
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading a transfer", e))?;
            match row {
                None => None,
                Some(r) => {
                    let dec = |e| db_err("decoding a transfer", e);
                    let campaign: Option<i64> = r.try_get("campaign_id").map_err(dec)?;
                    let generation: Option<i64> = r.try_get("generation").map_err(dec)?;
                    let index: Option<i64> = r.try_get("idx").map_err(dec)?;
                    let source = match (campaign, generation, index) {
                        (Some(c), Some(g), Some(i)) => Some(JobKey {
                            campaign: CampaignId(c),
                            generation: to_u32("transfers.generation", g)?,
                            index: to_u32("transfers.idx", i)?,
                        }),
                        _ => None,
                    };
                    let lift: Option<f64> = r.try_get("lift_mean_n").map_err(dec)?;
                    let sd: Option<f64> = r.try_get("lift_sd_n").map_err(dec)?;
                    let path: Option<String> = r.try_get("artefact_path").map_err(dec)?;
                    let sha: Option<String> = r.try_get("artefact_sha256").map_err(dec)?;
                    let emulated: Option<bool> = r.try_get("emulated").map_err(dec)?;
                    let result = match (lift, sd, path, sha, emulated) {
                        (Some(lift_mean_n), Some(lift_sd_n), Some(artefact_path), Some(artefact_sha256), Some(emulated)) => {
                            Some(TransferResult { lift_mean_n, lift_sd_n, artefact_path, artefact_sha256, emulated })
                        }
                        _ => None,
                    };
                    let status: String = r.try_get("status").map_err(dec)?;
                    Some(TransferRow {
                        id: TransferId(r.try_get("transfer_id").map_err(dec)?),
                        job: NewTransfer {
                            source,
                            design_wing: r.try_get::<Json<Value>, _>("design_wing_json").map_err(dec)?.0,
                            sim_lift_mean_n: r.try_get("sim_lift_mean_n").map_err(dec)?,
                            c_ms: r.try_get("c_ms").map_err(dec)?,
                            rig: r.try_get("rig").map_err(dec)?,
                        },
                        status: status.parse()?,
                        steps: r.try_get::<Json<Value>, _>("steps_json").map_err(dec)?.0,
                        result,
                        reason: r.try_get("reason").map_err(dec)?,
                        created_at: r.try_get("created_at").map_err(dec)?,
                        updated_at: r.try_get("updated_at").map_err(dec)?,
                        measured_at: r.try_get("measured_at").map_err(dec)?,
                    })
                }
            }
        });
        row.ok_or_else(|| Error::NotFound {
            what: format!("transfer {id}"),
        })
    }

    /// Store a measured transfer delivered by a bench-agent, exactly once per
    /// (`agent_id`, `agent_job_id`): returns the transfer's id and whether this call
    /// created it (`false` = a redelivery, nothing written). A campaign design must be
    /// in the store ([`Error::NotFound`] otherwise); its stored C_MS is used.
    pub async fn record_delivered_transfer(
        &self,
        t: &DeliveredTransfer,
    ) -> Result<(TransferId, bool)> {
        if t.agent_id.is_empty() || t.agent_id.len() > 200 {
            return Err(Error::invalid("agent_id", "must be 1 to 200 bytes long"));
        }
        if t.agent_job_id <= 0 {
            return Err(Error::invalid(
                "job_id",
                format!("{} is not a job id (> 0)", t.agent_job_id),
            ));
        }
        if t.cycles == 0 {
            return Err(Error::invalid(
                "result.cycles",
                "at least 1 cycle is measured",
            ));
        }
        finite("sim_lift_n", t.sim_lift_mean_n)?;
        finite_opt("c_ms", t.c_ms)?;
        finite("result.lift_mean_n", t.result.lift_mean_n)?;
        finite("result.lift_sd_n", t.result.lift_sd_n)?;
        finite_opt("result.drive_power_mean_w", t.drive_power_mean_w)?;
        for (i, v) in t.per_cycle_lift_n.iter().enumerate() {
            finite(&format!("result.per_cycle_lift_n[{i}]"), *v)?;
        }
        if t.result.artefact_path.is_empty() || t.result.artefact_sha256.is_empty() {
            return Err(Error::invalid(
                "result.artefact_path",
                "a measured transfer names its raw-data archive and its SHA-256",
            ));
        }
        if let Some(existing) = self.check_redelivery(t).await? {
            return Ok((existing, false));
        }
        let mut c_ms = t.c_ms;
        if let Some(k) = t.source {
            let sql = "SELECT c_ms FROM individuals WHERE campaign_id = $1 AND generation = $2 \
                       AND idx = $3";
            let found: Option<Option<f64>> = with_pool!(self, pool => sqlx::query_scalar(sql)
                .bind(k.campaign.0)
                .bind(i64::from(k.generation))
                .bind(i64::from(k.index))
                .fetch_optional(pool)
                .await)
            .map_err(|e| db_err("looking up a transfer's design", e))?;
            match found {
                None => {
                    return Err(Error::NotFound {
                        what: format!("campaign design {k} (campaign/generation/index)"),
                    });
                }
                Some(stored) => c_ms = stored.or(c_ms),
            }
        }
        let now = self.backend().now_sql();
        let sql = format!(
            "INSERT INTO transfers (campaign_id, generation, idx, design_wing_json, \
             sim_lift_mean_n, c_ms, rig, status, lift_mean_n, lift_sd_n, artefact_path, \
             artefact_sha256, emulated, agent_id, agent_job_id, label, stroke_json, cycles, \
             per_cycle_lift_json, drive_power_mean_w, mechanisms_json, measured_at, updated_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, 'measured', $8, $9, $10, $11, $12, $13, $14, \
             $15, $16, $17, $18, $19, $20, {now}, {now}) \
             ON CONFLICT (agent_id, agent_job_id) DO NOTHING RETURNING transfer_id"
        );
        let inserted: Option<i64> = with_pool!(self, pool => sqlx::query_scalar(AssertSqlSafe(sql))
            .bind(t.source.map(|k| k.campaign.0))
            .bind(t.source.map(|k| i64::from(k.generation)))
            .bind(t.source.map(|k| i64::from(k.index)))
            .bind(Json(&t.design_wing))
            .bind(t.sim_lift_mean_n)
            .bind(c_ms)
            .bind(&t.rig)
            .bind(t.result.lift_mean_n)
            .bind(t.result.lift_sd_n)
            .bind(&t.result.artefact_path)
            .bind(&t.result.artefact_sha256)
            .bind(t.result.emulated)
            .bind(&t.agent_id)
            .bind(t.agent_job_id)
            .bind(&t.label)
            .bind(Json(&t.stroke))
            .bind(i64::from(t.cycles))
            .bind(Json(&t.per_cycle_lift_n))
            .bind(t.drive_power_mean_w)
            .bind(t.mechanisms.as_ref().map(Json))
            .fetch_optional(pool)
            .await)
        .map_err(|e| db_err("recording a delivered transfer", e))?;
        match inserted {
            Some(id) => Ok((TransferId(id), true)),
            // A concurrent delivery of the same key won the insert.
            None => self
                .check_redelivery(t)
                .await?
                .map(|id| (id, false))
                .ok_or_else(|| Error::Precondition {
                    reason: format!(
                        "transfer ({}, {}) was neither inserted nor found",
                        t.agent_id, t.agent_job_id
                    ),
                }),
        }
    }

    /// The transfer already stored for `t`'s (agent_id, job_id), if any. A stored row
    /// with a different raw-data archive is not a redelivery but a different
    /// measurement under a reused key (e.g. an agent whose state file was reset):
    /// refused rather than silently answered with the old row.
    async fn check_redelivery(&self, t: &DeliveredTransfer) -> Result<Option<TransferId>> {
        let sql = "SELECT transfer_id, artefact_sha256 FROM transfers \
                   WHERE agent_id = $1 AND agent_job_id = $2";
        let row: Option<(i64, Option<String>)> = with_pool!(self, pool => sqlx::query_as(sql)
            .bind(&t.agent_id)
            .bind(t.agent_job_id)
            .fetch_optional(pool)
            .await)
        .map_err(|e| db_err("looking up a delivered transfer", e))?;
        match row {
            None => Ok(None),
            Some((id, sha)) if sha.as_deref() == Some(t.result.artefact_sha256.as_str()) => {
                Ok(Some(TransferId(id)))
            }
            Some((id, sha)) => Err(Error::Precondition {
                reason: format!(
                    "transfer {id} is already stored for agent {:?} job {} with archive sha256 {}, \
                     not {}: a different measurement under the same key (was the agent's state \
                     file reset? give it a new agent_id)",
                    t.agent_id,
                    t.agent_job_id,
                    sha.unwrap_or_default(),
                    t.result.artefact_sha256
                ),
            }),
        }
    }

    /// The transfer delivered by `agent_id` for its job `agent_job_id`, if stored.
    pub async fn delivered_transfer_id(
        &self,
        agent_id: &str,
        agent_job_id: i64,
    ) -> Result<Option<TransferId>> {
        let sql = "SELECT transfer_id FROM transfers WHERE agent_id = $1 AND agent_job_id = $2";
        let id: Option<i64> = with_pool!(self, pool => sqlx::query_scalar(sql)
            .bind(agent_id)
            .bind(agent_job_id)
            .fetch_optional(pool)
            .await)
        .map_err(|e| db_err("looking up a delivered transfer", e))?;
        Ok(id.map(TransferId))
    }

    /// Transfers (of one campaign, or all with `None`), oldest first, at most `limit`,
    /// with STR as the `transfer_gap` view computes it.
    pub async fn list_transfers(
        &self,
        campaign: Option<CampaignId>,
        limit: u32,
    ) -> Result<Vec<TransferListRow>> {
        let sql = format!(
            "SELECT t.transfer_id, t.agent_id, t.agent_job_id, t.campaign_id, t.generation, \
             t.idx, t.rig, t.status, t.emulated, t.sim_lift_mean_n, t.lift_mean_n, t.lift_sd_n, \
             t.c_ms, g.str, t.artefact_path, t.artefact_sha256, t.label, {} AS measured_at \
             FROM transfers t JOIN transfer_gap g ON g.transfer_id = t.transfer_id \
             WHERE ($1 IS NULL OR t.campaign_id = $1) ORDER BY t.transfer_id LIMIT $2",
            self.backend().ts_sql("t.measured_at")
        );
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .bind(campaign.map(|c| c.0))
                .bind(i64::from(limit))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("listing transfers", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding a transfer", e);
                    let campaign: Option<i64> = r.try_get("campaign_id").map_err(dec)?;
                    let generation: Option<i64> = r.try_get("generation").map_err(dec)?;
                    let index: Option<i64> = r.try_get("idx").map_err(dec)?;
                    let source = match (campaign, generation, index) {
                        (Some(c), Some(g), Some(i)) => Some(JobKey {
                            campaign: CampaignId(c),
                            generation: to_u32("transfers.generation", g)?,
                            index: to_u32("transfers.idx", i)?,
                        }),
                        _ => None,
                    };
                    let status: String = r.try_get("status").map_err(dec)?;
                    Ok(TransferListRow {
                        id: TransferId(r.try_get("transfer_id").map_err(dec)?),
                        agent_id: r.try_get("agent_id").map_err(dec)?,
                        agent_job_id: r.try_get("agent_job_id").map_err(dec)?,
                        source,
                        campaign: campaign.map(CampaignId),
                        rig: r.try_get("rig").map_err(dec)?,
                        status: status.parse()?,
                        emulated: r.try_get("emulated").map_err(dec)?,
                        sim_lift_mean_n: r.try_get("sim_lift_mean_n").map_err(dec)?,
                        lift_mean_n: r.try_get("lift_mean_n").map_err(dec)?,
                        lift_sd_n: r.try_get("lift_sd_n").map_err(dec)?,
                        c_ms: r.try_get("c_ms").map_err(dec)?,
                        str_gap: r.try_get("str").map_err(dec)?,
                        artefact_path: r.try_get("artefact_path").map_err(dec)?,
                        artefact_sha256: r.try_get("artefact_sha256").map_err(dec)?,
                        label: r.try_get("label").map_err(dec)?,
                        measured_at: r.try_get("measured_at").map_err(dec)?,
                    })
                })
                .collect()
        })
    }

    /// Append an event to the log; returns its id. Events are never updated or deleted
    /// (triggers refuse it).
    pub async fn log_event(
        &self,
        campaign: Option<CampaignId>,
        actor: &str,
        kind: &str,
        detail: &Value,
    ) -> Result<i64> {
        self.retrying("logging an event", || {
            self.log_event_once(campaign, actor, kind, detail)
        })
        .await
    }

    /// One attempt of [`Store::log_event`].
    async fn log_event_once(
        &self,
        campaign: Option<CampaignId>,
        actor: &str,
        kind: &str,
        detail: &Value,
    ) -> Result<i64> {
        let sql = "INSERT INTO events (campaign_id, actor, kind, detail_json) \
                   VALUES ($1, $2, $3, $4) RETURNING event_id";
        with_pool!(self, pool => sqlx::query_scalar(sql)
            .bind(campaign.map(|c| c.0))
            .bind(actor)
            .bind(kind)
            .bind(Json(detail))
            .fetch_one(pool)
            .await)
        .map_err(|e| db_err("logging an event", e))
    }

    /// The events of a campaign (or all events with `None`), oldest first.
    pub async fn events(&self, campaign: Option<CampaignId>) -> Result<Vec<EventRow>> {
        self.retrying("reading events", || self.events_once(campaign))
            .await
    }

    /// One attempt of [`Store::events`].
    async fn events_once(&self, campaign: Option<CampaignId>) -> Result<Vec<EventRow>> {
        let sql = format!(
            "SELECT event_id, {} AS at, campaign_id, actor, kind, detail_json FROM events \
             WHERE ($1 IS NULL OR campaign_id = $1) ORDER BY event_id",
            self.backend().ts_sql("at")
        );
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .bind(campaign.map(|c| c.0))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading events", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding an event", e);
                    Ok(EventRow {
                        id: r.try_get("event_id").map_err(dec)?,
                        at: r.try_get("at").map_err(dec)?,
                        campaign: r.try_get::<Option<i64>, _>("campaign_id").map_err(dec)?.map(CampaignId),
                        actor: r.try_get("actor").map_err(dec)?,
                        kind: r.try_get("kind").map_err(dec)?,
                        detail: r.try_get::<Json<Value>, _>("detail_json").map_err(dec)?.0,
                    })
                })
                .collect()
        })
    }
}
