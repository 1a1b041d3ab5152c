//! The agent's job database: jobs, their events, results and the outbox (each
//! result's delivery record), in the agent's own SQLite file (`state_db`), schema in
//! `bench-agent/migrations/`. Every state change is one transaction that updates the
//! job only if it is still in the state the caller saw, and appends a `job_events` row;
//! a measured result, its outbox row and the MEASURED state are one transaction, so a
//! crash leaves either all of them or none.
//!
//! One connection (SQLite has one writer anyway), WAL journal, foreign keys on,
//! `synchronous = FULL` (a result acknowledged to nobody yet must survive power loss).

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow,
    SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use wing::metrics::grams_of_newtons;

use crate::error::Error;
use crate::jobs::JobState;

/// The agent's migrations, embedded at build time.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

/// Milliseconds since the Unix epoch, now.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

fn db(op: &'static str) -> impl FnOnce(sqlx::Error) -> Error {
    move |cause| Error::Database { op, cause }
}

/// A campaign design reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DesignRef {
    /// Campaign id in the coordinator's store.
    pub campaign_id: i64,
    /// Generation.
    pub generation: u32,
    /// Index within the generation.
    pub index: u32,
}

/// A job to insert.
#[derive(Debug, Clone, PartialEq)]
pub struct NewJob {
    /// Idempotency key, if any.
    pub client_key: Option<String>,
    /// The campaign design, if any.
    pub design: Option<DesignRef>,
    /// Operator label.
    pub label: String,
    /// The wing, JSON.
    pub wing_json: String,
    /// The stroke, the wing crate's JSON.
    pub stroke_json: String,
    /// Cycles to measure.
    pub cycles: u32,
    /// L_S, N.
    pub sim_lift_n: f64,
    /// `campaign`, `given` or `simulated`.
    pub sim_lift_source: &'static str,
    /// C_MS.
    pub c_ms: f64,
    /// What the submit check noticed but allowed (kept in the `submitted` event).
    pub warnings: Vec<String>,
}

/// A measured result (the `results` table).
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// L_R, N.
    pub lift_mean_n: f64,
    /// Per-cycle sd, N.
    pub lift_sd_n: f64,
    /// Per-cycle mean lift, N.
    pub per_cycle_lift_n: Vec<f64>,
    /// Drive power, W, if measured.
    pub drive_power_mean_w: Option<f64>,
    /// Cycles.
    pub cycles: u32,
    /// Tare bias (N, N·m).
    pub bias_ft: [f64; 6],
    /// Archive path.
    pub artefact_path: String,
    /// Archive SHA-256, hex.
    pub artefact_sha256: String,
    /// Archive size, bytes.
    pub artefact_bytes: u64,
    /// Emulated rig.
    pub emulated: bool,
    /// What each mechanism of the emulated rig's physics contributed (`None` for a real
    /// rig).
    pub mechanisms: Option<crate::rig::emulated::MechanismBreakdown>,
    /// Rig name.
    pub rig: String,
    /// When measured, ms since epoch.
    pub measured_unix_ms: i64,
}

/// A result's durable delivery record (the `outbox` table): what [`crate::delivery`]
/// sends and how far it got.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutboxRow {
    /// The job.
    pub job_id: i64,
    /// Attempts so far.
    pub attempts: u32,
    /// Next attempt not before, ms since epoch.
    pub next_attempt_unix_ms: i64,
    /// The last error, if any.
    pub last_error: Option<String>,
    /// When acknowledged, if it was.
    pub delivered_unix_ms: Option<i64>,
    /// The coordinator's transfer id, once acknowledged.
    pub transfer_id: Option<i64>,
}

/// A job read back.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRow {
    /// Identity.
    pub id: i64,
    /// Idempotency key.
    pub client_key: Option<String>,
    /// State.
    pub state: JobState,
    /// Why it failed / was cancelled / interrupted.
    pub reason: Option<String>,
    /// Campaign design.
    pub design: Option<DesignRef>,
    /// Operator label.
    pub label: String,
    /// Wing JSON.
    pub wing_json: String,
    /// Stroke JSON.
    pub stroke_json: String,
    /// Cycles.
    pub cycles: u32,
    /// L_S, N.
    pub sim_lift_n: f64,
    /// Where L_S came from.
    pub sim_lift_source: String,
    /// C_MS.
    pub c_ms: f64,
    /// Operator confirmed MOUNTED.
    pub mounted: bool,
    /// Submission time, ms.
    pub created_unix_ms: i64,
    /// Last change, ms.
    pub updated_unix_ms: i64,
    /// The result, once measured.
    pub result: Option<ResultRow>,
    /// Delivery state, once measured.
    pub outbox: Option<OutboxRow>,
}

impl JobRow {
    /// The stored wing. It was validated at submission, so a failure is the job
    /// database's fault, not the caller's.
    pub fn wing(&self) -> Result<wing::Wing, Error> {
        wing::Wing::from_json(&self.wing_json)
            .map_err(|e| Error::internal(format!("job {}'s stored wing_json: {e}", self.id)))
    }

    /// The stored stroke (the wing crate's JSON); as [`JobRow::wing`].
    pub fn stroke(&self) -> Result<wing::stroke::Stroke, Error> {
        serde_json::from_str(&self.stroke_json)
            .map_err(|e| Error::internal(format!("job {}'s stored stroke_json: {e}", self.id)))
    }
}

/// One `job_events` row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EventRow {
    /// When, ms.
    pub at_unix_ms: i64,
    /// State after it.
    pub state: JobState,
    /// Kind.
    pub kind: String,
    /// Actor.
    pub actor: String,
    /// Detail.
    pub detail: String,
}

/// A state change to apply.
#[derive(Debug, Clone)]
pub struct Transition<'a> {
    /// States the job may be in for the change to apply.
    pub from: &'a [JobState],
    /// The new state.
    pub to: JobState,
    /// Event kind, e.g. `built`.
    pub kind: &'a str,
    /// Who.
    pub actor: &'a str,
    /// Event detail.
    pub detail: &'a str,
    /// New `reason` (`None` clears it).
    pub reason: Option<&'a str>,
    /// New `mounted` flag, if it changes.
    pub mounted: Option<bool>,
}

const JOB_COLUMNS: &str = "j.job_id, j.client_key, j.state, j.reason, j.campaign_id, \
    j.generation, j.idx, j.label, j.wing_json, j.stroke_json, j.cycles, j.sim_lift_n, \
    j.sim_lift_source, j.c_ms, j.mounted, j.created_unix_ms, j.updated_unix_ms, \
    r.lift_mean_n, r.lift_sd_n, r.per_cycle_lift_json, r.drive_power_mean_w, \
    r.cycles AS r_cycles, r.bias_ft_json, r.artefact_path, r.artefact_sha256, \
    r.artefact_bytes, r.emulated, r.rig, r.measured_unix_ms, r.mechanisms_json, o.attempts, \
    o.next_attempt_unix_ms, o.last_error, o.delivered_unix_ms, o.transfer_id, \
    o.job_id AS o_job_id";

const JOB_FROM: &str = "FROM jobs j LEFT JOIN results r ON r.job_id = j.job_id \
    LEFT JOIN outbox o ON o.job_id = j.job_id";

fn u32_col(r: &SqliteRow, col: &str) -> Result<u32, Error> {
    let v: i64 = r.try_get(col).map_err(db("decoding a job"))?;
    u32::try_from(v).map_err(|_| Error::internal(format!("stored {col} = {v} is out of range")))
}

/// A state read back from the database; one it does not know is the database's fault.
fn stored_state(text: &str) -> Result<JobState, Error> {
    text.parse()
        .map_err(|_| Error::internal(format!("stored job state {text:?} is not a job state")))
}

fn decode_job(r: &SqliteRow) -> Result<JobRow, Error> {
    let get_i64 = |c: &str| -> Result<i64, Error> { r.try_get(c).map_err(db("decoding a job")) };
    let campaign: Option<i64> = r.try_get("campaign_id").map_err(db("decoding a job"))?;
    let design = match campaign {
        Some(campaign_id) => Some(DesignRef {
            campaign_id,
            generation: u32_col(r, "generation")?,
            index: u32_col(r, "idx")?,
        }),
        None => None,
    };
    let state: String = r.try_get("state").map_err(db("decoding a job"))?;
    let lift: Option<f64> = r.try_get("lift_mean_n").map_err(db("decoding a result"))?;
    let result = match lift {
        None => None,
        Some(lift_mean_n) => {
            let per_cycle: String = r
                .try_get("per_cycle_lift_json")
                .map_err(db("decoding a result"))?;
            let bias: String = r.try_get("bias_ft_json").map_err(db("decoding a result"))?;
            let bytes: i64 = r
                .try_get("artefact_bytes")
                .map_err(db("decoding a result"))?;
            Some(ResultRow {
                lift_mean_n,
                lift_sd_n: r.try_get("lift_sd_n").map_err(db("decoding a result"))?,
                per_cycle_lift_n: serde_json::from_str(&per_cycle).map_err(|e| {
                    Error::internal(format!("stored results.per_cycle_lift_json: {e}"))
                })?,
                drive_power_mean_w: r
                    .try_get("drive_power_mean_w")
                    .map_err(db("decoding a result"))?,
                cycles: u32_col(r, "r_cycles")?,
                bias_ft: serde_json::from_str(&bias)
                    .map_err(|e| Error::internal(format!("stored results.bias_ft_json: {e}")))?,
                artefact_path: r
                    .try_get("artefact_path")
                    .map_err(db("decoding a result"))?,
                artefact_sha256: r
                    .try_get("artefact_sha256")
                    .map_err(db("decoding a result"))?,
                artefact_bytes: u64::try_from(bytes).unwrap_or(0),
                emulated: r.try_get("emulated").map_err(db("decoding a result"))?,
                rig: r.try_get("rig").map_err(db("decoding a result"))?,
                measured_unix_ms: r
                    .try_get("measured_unix_ms")
                    .map_err(db("decoding a result"))?,
                mechanisms: r
                    .try_get::<Option<String>, _>("mechanisms_json")
                    .map_err(db("decoding a result"))?
                    .map(|text| serde_json::from_str(&text))
                    .transpose()
                    .map_err(|e| Error::internal(format!("stored results.mechanisms_json: {e}")))?,
            })
        }
    };
    let o_job: Option<i64> = r.try_get("o_job_id").map_err(db("decoding the outbox"))?;
    let outbox = match o_job {
        None => None,
        Some(job_id) => Some(OutboxRow {
            job_id,
            attempts: u32_col(r, "attempts")?,
            next_attempt_unix_ms: get_i64("next_attempt_unix_ms")?,
            last_error: r.try_get("last_error").map_err(db("decoding the outbox"))?,
            delivered_unix_ms: r
                .try_get("delivered_unix_ms")
                .map_err(db("decoding the outbox"))?,
            transfer_id: r
                .try_get("transfer_id")
                .map_err(db("decoding the outbox"))?,
        }),
    };
    Ok(JobRow {
        id: get_i64("job_id")?,
        client_key: r.try_get("client_key").map_err(db("decoding a job"))?,
        state: stored_state(&state)?,
        reason: r.try_get("reason").map_err(db("decoding a job"))?,
        design,
        label: r.try_get("label").map_err(db("decoding a job"))?,
        wing_json: r.try_get("wing_json").map_err(db("decoding a job"))?,
        stroke_json: r.try_get("stroke_json").map_err(db("decoding a job"))?,
        cycles: u32_col(r, "cycles")?,
        sim_lift_n: r.try_get("sim_lift_n").map_err(db("decoding a job"))?,
        sim_lift_source: r.try_get("sim_lift_source").map_err(db("decoding a job"))?,
        c_ms: r.try_get("c_ms").map_err(db("decoding a job"))?,
        mounted: r.try_get("mounted").map_err(db("decoding a job"))?,
        created_unix_ms: get_i64("created_unix_ms")?,
        updated_unix_ms: get_i64("updated_unix_ms")?,
        result,
        outbox,
    })
}

async fn insert_event(
    tx: &mut Transaction<'_, Sqlite>,
    job_id: i64,
    state: JobState,
    kind: &str,
    actor: &str,
    detail: &str,
) -> Result<(), Error> {
    sqlx::query(
        "INSERT INTO job_events (job_id, at_unix_ms, state, kind, actor, detail) \
         VALUES ($1, $2, $3, $4, $5, $6)",
    )
    .bind(job_id)
    .bind(now_ms())
    .bind(state.as_str())
    .bind(kind)
    .bind(actor)
    .bind(detail)
    .execute(&mut **tx)
    .await
    .map_err(db("recording a job event"))?;
    Ok(())
}

/// The job database: a handle on the agent's SQLite file. Cheap to clone.
#[derive(Debug, Clone)]
pub struct JobDb {
    pool: SqlitePool,
}

impl JobDb {
    /// Open (creating if absent) the state file at `path` and apply the migrations.
    pub async fn open(path: &Path) -> Result<JobDb, Error> {
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(|source| {
                Error::io(
                    format!("create the directory of the state db {}", path.display()),
                    source,
                )
            })?;
        }
        let opts = SqliteConnectOptions::from_str("sqlite:")
            .map_err(db("opening the state db"))?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(opts)
            .await
            .map_err(|cause| Error::StateDb {
                path: path.display().to_string(),
                cause,
            })?;
        MIGRATOR.run(&pool).await?;
        Ok(JobDb { pool })
    }

    /// Insert a job (QUEUED) with its `submitted` event. With a `client_key` already
    /// used, nothing is written and the existing job is returned with `false`.
    pub async fn insert(&self, j: &NewJob, actor: &str) -> Result<(JobRow, bool), Error> {
        if let Some(key) = &j.client_key
            && let Some(existing) = self.by_client_key(key).await?
        {
            return Ok((existing, false));
        }
        let now = now_ms();
        let mut tx = self.pool.begin().await.map_err(db("submitting a job"))?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO jobs (client_key, state, campaign_id, generation, idx, label, \
             wing_json, stroke_json, cycles, sim_lift_n, sim_lift_source, c_ms, \
             created_unix_ms, updated_unix_ms) \
             VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $12) \
             RETURNING job_id",
        )
        .bind(&j.client_key)
        .bind(j.design.map(|d| d.campaign_id))
        .bind(j.design.map(|d| i64::from(d.generation)))
        .bind(j.design.map(|d| i64::from(d.index)))
        .bind(&j.label)
        .bind(&j.wing_json)
        .bind(&j.stroke_json)
        .bind(i64::from(j.cycles))
        .bind(j.sim_lift_n)
        .bind(j.sim_lift_source)
        .bind(j.c_ms)
        .bind(now)
        .fetch_one(&mut *tx)
        .await
        .map_err(db("submitting a job"))?;
        let mut detail = format!(
            "L_S = {:.3} g ({:.6} N, {}), {} cycles",
            grams_of_newtons(j.sim_lift_n),
            j.sim_lift_n,
            j.sim_lift_source,
            j.cycles
        );
        for w in &j.warnings {
            detail.push_str("; warning: ");
            detail.push_str(w);
        }
        insert_event(&mut tx, id, JobState::Queued, "submitted", actor, &detail).await?;
        tx.commit().await.map_err(db("submitting a job"))?;
        Ok((self.get(id).await?, true))
    }

    /// The job with this client key, if any.
    pub async fn by_client_key(&self, key: &str) -> Result<Option<JobRow>, Error> {
        let sql = format!("SELECT {JOB_COLUMNS} {JOB_FROM} WHERE j.client_key = $1");
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(key)
            .fetch_optional(&self.pool)
            .await
            .map_err(db("reading a job"))?;
        row.as_ref().map(decode_job).transpose()
    }

    /// One job, or NOT_FOUND.
    pub async fn get(&self, id: i64) -> Result<JobRow, Error> {
        let sql = format!("SELECT {JOB_COLUMNS} {JOB_FROM} WHERE j.job_id = $1");
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(id)
            .fetch_optional(&self.pool)
            .await
            .map_err(db("reading a job"))?;
        match row {
            Some(r) => decode_job(&r),
            None => Err(Error::NotFound {
                what: format!("job {id}"),
            }),
        }
    }

    /// Jobs in `states` (all if empty), newest first, at most `limit`.
    pub async fn list(&self, states: &[JobState], limit: u32) -> Result<Vec<JobRow>, Error> {
        let filter = if states.is_empty() {
            String::new()
        } else {
            let names: Vec<String> = states.iter().map(|s| format!("'{}'", s.as_str())).collect();
            format!("WHERE j.state IN ({})", names.join(", "))
        };
        let sql = format!(
            "SELECT {JOB_COLUMNS} {JOB_FROM} {filter} ORDER BY j.job_id DESC LIMIT {limit}"
        );
        let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
            .fetch_all(&self.pool)
            .await
            .map_err(db("listing jobs"))?;
        rows.iter().map(decode_job).collect()
    }

    /// A job's history, oldest first.
    pub async fn events(&self, id: i64) -> Result<Vec<EventRow>, Error> {
        let rows = sqlx::query(
            "SELECT at_unix_ms, state, kind, actor, detail FROM job_events \
             WHERE job_id = $1 ORDER BY event_id",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await
        .map_err(db("reading job events"))?;
        rows.iter()
            .map(|r| {
                let state: String = r.try_get("state").map_err(db("decoding an event"))?;
                Ok(EventRow {
                    at_unix_ms: r.try_get("at_unix_ms").map_err(db("decoding an event"))?,
                    state: stored_state(&state)?,
                    kind: r.try_get("kind").map_err(db("decoding an event"))?,
                    actor: r.try_get("actor").map_err(db("decoding an event"))?,
                    detail: r.try_get("detail").map_err(db("decoding an event"))?,
                })
            })
            .collect()
    }

    /// Apply `t` to job `id` if it is in one of `t.from`; FAILED_PRECONDITION naming
    /// the state it is in otherwise (NOT_FOUND if there is no such job).
    pub async fn transition(&self, id: i64, t: &Transition<'_>) -> Result<JobRow, Error> {
        let mut tx = self.pool.begin().await.map_err(db("changing a job"))?;
        let current: Option<String> =
            sqlx::query_scalar("SELECT state FROM jobs WHERE job_id = $1")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await
                .map_err(db("changing a job"))?;
        let Some(current) = current else {
            return Err(Error::NotFound {
                what: format!("job {id}"),
            });
        };
        let current = stored_state(&current)?;
        if !t.from.contains(&current) {
            return Err(Error::State {
                reason: format!("job {id} is {current}, not {}", list_states(t.from)),
            });
        }
        sqlx::query(
            "UPDATE jobs SET state = $1, reason = $2, mounted = COALESCE($3, mounted), \
             updated_unix_ms = $4 WHERE job_id = $5",
        )
        .bind(t.to.as_str())
        .bind(t.reason)
        .bind(t.mounted)
        .bind(now_ms())
        .bind(id)
        .execute(&mut *tx)
        .await
        .map_err(db("changing a job"))?;
        insert_event(&mut tx, id, t.to, t.kind, t.actor, t.detail).await?;
        tx.commit().await.map_err(db("changing a job"))?;
        self.get(id).await
    }

    /// Record an event without changing the state.
    pub async fn note(&self, id: i64, kind: &str, actor: &str, detail: &str) -> Result<(), Error> {
        let job = self.get(id).await?;
        let mut tx = self
            .pool
            .begin()
            .await
            .map_err(db("recording a job event"))?;
        insert_event(&mut tx, id, job.state, kind, actor, detail).await?;
        tx.commit().await.map_err(db("recording a job event"))?;
        Ok(())
    }

    /// The job holding the rig (AWAITING_BUILD, AWAITING_MOUNT, RUNNING), if any.
    pub async fn active(&self) -> Result<Option<JobRow>, Error> {
        let mut jobs = self
            .list(
                &[
                    JobState::AwaitingBuild,
                    JobState::AwaitingMount,
                    JobState::Running,
                ],
                1,
            )
            .await?;
        Ok(jobs.pop())
    }

    /// The oldest QUEUED job, if any.
    pub async fn next_queued(&self) -> Result<Option<JobRow>, Error> {
        let sql = format!(
            "SELECT {JOB_COLUMNS} {JOB_FROM} WHERE j.state = 'queued' ORDER BY j.job_id LIMIT 1"
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .fetch_optional(&self.pool)
            .await
            .map_err(db("reading the next queued job"))?;
        row.as_ref().map(decode_job).transpose()
    }

    /// Number of jobs in `state`.
    pub async fn count(&self, state: JobState) -> Result<u32, Error> {
        let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE state = $1")
            .bind(state.as_str())
            .fetch_one(&self.pool)
            .await
            .map_err(db("counting jobs"))?;
        Ok(u32::try_from(n).unwrap_or(u32::MAX))
    }

    /// At start: every job found RUNNING becomes INTERRUPTED (one transaction, one event
    /// each). Returns their ids.
    pub async fn interrupt_running(&self, reason: &str) -> Result<Vec<i64>, Error> {
        let mut tx = self.pool.begin().await.map_err(db("recovering jobs"))?;
        let ids: Vec<i64> =
            sqlx::query_scalar("SELECT job_id FROM jobs WHERE state = 'running' ORDER BY job_id")
                .fetch_all(&mut *tx)
                .await
                .map_err(db("recovering jobs"))?;
        for &id in &ids {
            sqlx::query(
                "UPDATE jobs SET state = 'interrupted', reason = $1, updated_unix_ms = $2 \
                 WHERE job_id = $3",
            )
            .bind(reason)
            .bind(now_ms())
            .bind(id)
            .execute(&mut *tx)
            .await
            .map_err(db("recovering jobs"))?;
            insert_event(
                &mut tx,
                id,
                JobState::Interrupted,
                "interrupted",
                "agent",
                reason,
            )
            .await?;
        }
        tx.commit().await.map_err(db("recovering jobs"))?;
        Ok(ids)
    }

    /// RUNNING → MEASURED with the result and its outbox row, in one transaction.
    pub async fn record_measured(&self, id: i64, r: &ResultRow) -> Result<JobRow, Error> {
        let json_err = |e: serde_json::Error| Error::internal(format!("encoding a result: {e}"));
        let per_cycle = serde_json::to_string(&r.per_cycle_lift_n).map_err(json_err)?;
        let bias = serde_json::to_string(&r.bias_ft).map_err(json_err)?;
        let mechanisms = r
            .mechanisms
            .as_ref()
            .map(serde_json::to_string)
            .transpose()
            .map_err(json_err)?;
        let mut tx = self.pool.begin().await.map_err(db("storing a result"))?;
        let done = sqlx::query(
            "UPDATE jobs SET state = 'measured', reason = NULL, updated_unix_ms = $1 \
             WHERE job_id = $2 AND state = 'running'",
        )
        .bind(now_ms())
        .bind(id)
        .execute(&mut *tx)
        .await
        .map_err(db("storing a result"))?
        .rows_affected();
        if done == 0 {
            return Err(Error::State {
                reason: format!("job {id} is no longer RUNNING; its measurement is not stored"),
            });
        }
        sqlx::query(
            "INSERT INTO results (job_id, lift_mean_n, lift_sd_n, per_cycle_lift_json, \
             drive_power_mean_w, cycles, bias_ft_json, artefact_path, artefact_sha256, \
             artefact_bytes, emulated, rig, measured_unix_ms, mechanisms_json) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
        )
        .bind(id)
        .bind(r.lift_mean_n)
        .bind(r.lift_sd_n)
        .bind(per_cycle)
        .bind(r.drive_power_mean_w)
        .bind(i64::from(r.cycles))
        .bind(bias)
        .bind(&r.artefact_path)
        .bind(&r.artefact_sha256)
        .bind(i64::try_from(r.artefact_bytes).unwrap_or(i64::MAX))
        .bind(r.emulated)
        .bind(&r.rig)
        .bind(r.measured_unix_ms)
        .bind(mechanisms)
        .execute(&mut *tx)
        .await
        .map_err(db("storing a result"))?;
        sqlx::query("INSERT INTO outbox (job_id, next_attempt_unix_ms) VALUES ($1, $2)")
            .bind(id)
            .bind(now_ms())
            .execute(&mut *tx)
            .await
            .map_err(db("queueing a result for delivery"))?;
        let detail = format!(
            "L_R = {:.3} ± {:.3} g ({:.6} ± {:.6} N) over {} cycles{}; archive {} (sha256 {})",
            grams_of_newtons(r.lift_mean_n),
            grams_of_newtons(r.lift_sd_n),
            r.lift_mean_n,
            r.lift_sd_n,
            r.cycles,
            if r.emulated { " (EMULATED rig)" } else { "" },
            r.artefact_path,
            r.artefact_sha256
        );
        insert_event(&mut tx, id, JobState::Measured, "measured", "rig", &detail).await?;
        tx.commit().await.map_err(db("storing a result"))?;
        self.get(id).await
    }

    /// Results not yet acknowledged whose next attempt is due at `now`, oldest first.
    pub async fn due_deliveries(&self, now: i64) -> Result<Vec<i64>, Error> {
        sqlx::query_scalar(
            "SELECT job_id FROM outbox WHERE delivered_unix_ms IS NULL \
             AND next_attempt_unix_ms <= $1 ORDER BY job_id",
        )
        .bind(now)
        .fetch_all(&self.pool)
        .await
        .map_err(db("reading the outbox"))
    }

    /// The earliest next attempt of any undelivered result, if any.
    pub async fn next_delivery_at(&self) -> Result<Option<i64>, Error> {
        sqlx::query_scalar(
            "SELECT MIN(next_attempt_unix_ms) FROM outbox WHERE delivered_unix_ms IS NULL",
        )
        .fetch_one(&self.pool)
        .await
        .map_err(db("reading the outbox"))
    }

    /// Undelivered results and the most recent delivery error.
    pub async fn outbox_summary(&self) -> Result<(u32, Option<String>), Error> {
        let n: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM outbox WHERE delivered_unix_ms IS NULL")
                .fetch_one(&self.pool)
                .await
                .map_err(db("reading the outbox"))?;
        let err: Option<String> = sqlx::query_scalar(
            "SELECT last_error FROM outbox WHERE delivered_unix_ms IS NULL \
             AND last_error IS NOT NULL ORDER BY next_attempt_unix_ms DESC LIMIT 1",
        )
        .fetch_optional(&self.pool)
        .await
        .map_err(db("reading the outbox"))?
        .flatten();
        Ok((u32::try_from(n).unwrap_or(u32::MAX), err))
    }

    /// The coordinator acknowledged job `id` as `transfer_id`: outbox delivered and
    /// MEASURED → REPORTED, one transaction. A second call is a no-op.
    pub async fn delivered(&self, id: i64, transfer_id: i64, created: bool) -> Result<(), Error> {
        let mut tx = self
            .pool
            .begin()
            .await
            .map_err(db("recording a delivery"))?;
        let done = sqlx::query(
            "UPDATE outbox SET delivered_unix_ms = $1, transfer_id = $2, last_error = NULL, \
             attempts = attempts + 1 WHERE job_id = $3 AND delivered_unix_ms IS NULL",
        )
        .bind(now_ms())
        .bind(transfer_id)
        .bind(id)
        .execute(&mut *tx)
        .await
        .map_err(db("recording a delivery"))?
        .rows_affected();
        if done == 0 {
            return Ok(());
        }
        sqlx::query(
            "UPDATE jobs SET state = 'reported', updated_unix_ms = $1 \
             WHERE job_id = $2 AND state = 'measured'",
        )
        .bind(now_ms())
        .bind(id)
        .execute(&mut *tx)
        .await
        .map_err(db("recording a delivery"))?;
        let detail = format!(
            "coordinator transfer {transfer_id}{}",
            if created {
                ""
            } else {
                " (already stored: a redelivery)"
            }
        );
        insert_event(
            &mut tx,
            id,
            JobState::Reported,
            "reported",
            "agent",
            &detail,
        )
        .await?;
        tx.commit().await.map_err(db("recording a delivery"))?;
        Ok(())
    }

    /// A delivery attempt of job `id` failed; try again at `next_at`.
    pub async fn delivery_failed(&self, id: i64, error: &str, next_at: i64) -> Result<(), Error> {
        sqlx::query(
            "UPDATE outbox SET attempts = attempts + 1, last_error = $1, \
             next_attempt_unix_ms = $2 WHERE job_id = $3 AND delivered_unix_ms IS NULL",
        )
        .bind(error)
        .bind(next_at)
        .bind(id)
        .execute(&self.pool)
        .await
        .map_err(db("recording a failed delivery"))?;
        Ok(())
    }

    /// Failed delivery attempts ever recorded (every attempt counts in `attempts`; the
    /// last attempt of a delivered result is its success). Survives restarts.
    pub async fn delivery_failures(&self) -> Result<u64, Error> {
        let n: i64 = sqlx::query_scalar(
            "SELECT COALESCE(SUM(attempts), 0) - COUNT(delivered_unix_ms) FROM outbox",
        )
        .fetch_one(&self.pool)
        .await
        .map_err(db("reading the outbox"))?;
        Ok(u64::try_from(n).unwrap_or(0))
    }

    /// Close the pool (checkpointing the WAL).
    pub async fn close(&self) {
        self.pool.close().await;
    }
}

fn list_states(states: &[JobState]) -> String {
    let names: Vec<String> = states.iter().map(|s| s.to_string()).collect();
    names.join(" or ")
}
