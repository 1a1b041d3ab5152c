//! Reads behind the web dashboard, shaped so each answers in milliseconds on a store of
//! millions of evaluations: counts come from the per-generation tallies
//! (`generations.evaluated_count`, set when a generation completes) plus a count of the
//! one generation still running (a primary-key range), never a scan of `evaluations`;
//! lists are keyset-paged (`after` a key, at most `limit` rows).

use serde::Serialize;
use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{CampaignId, CampaignStatus};
use super::{Backend, Store, db_err, to_u32, with_pool};
use crate::error::{Error, Result};

/// A campaign with its progress, for the campaigns list and the live stream.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignOverview {
    /// Its id.
    pub id: i64,
    /// Its name.
    pub name: String,
    /// Status (`pending`, `running`, ...).
    pub status: String,
    /// Simulator version/config hash.
    pub sim_version: String,
    /// Seed.
    pub seed: u64,
    /// Submission time, ISO-8601 UTC.
    pub created_at: String,
    /// Last status change, ISO-8601 UTC.
    pub updated_at: String,
    /// When it finished, ISO-8601 UTC.
    pub finished_at: Option<String>,
    /// Generations completed (the initial population is one).
    pub generations_done: u32,
    /// Evaluations stored (ok and failed), the running generation's included.
    pub evaluations: u64,
    /// Failed evaluations of the completed generations.
    pub failed: u64,
    /// Hypervolume of the latest completed generation's front.
    pub hypervolume: Option<f64>,
    /// The generation being evaluated (the newest recorded, not completed), if any.
    pub running_generation: Option<u32>,
    /// Its population size.
    pub running_population: Option<u32>,
    /// Evaluations of it stored so far.
    pub running_evaluated: u64,
    /// The configuration, as JSON.
    pub config: Value,
}

/// One individual with its evaluation: what a design card shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DesignRow {
    /// Generation of birth.
    pub generation: u32,
    /// Index there.
    pub index: u32,
    /// The genes.
    pub genes: Vec<f64>,
    /// The genotype hash.
    pub genotype_hash: String,
    /// The expressed wing, JSON.
    pub wing: Option<Value>,
    /// B.
    pub blades: Option<u32>,
    /// S, m.
    pub span_m: Option<f64>,
    /// C_MS.
    pub c_ms: Option<f64>,
    /// `ok`, `failed`, or `None` while not evaluated.
    pub status: Option<String>,
    /// Why it failed.
    pub error: Option<String>,
    /// Objective values in the campaign's order.
    pub objectives: Option<Vec<f64>>,
    /// Mean lift, N.
    pub lift_mean_n: Option<f64>,
    /// Per-cycle sd of the lift, N.
    pub lift_cycle_sd_n: Option<f64>,
    /// Mean drive power, W.
    pub power_mean_w: Option<f64>,
    /// Peak drive torque, N·m.
    pub peak_torque_nm: Option<f64>,
    /// Peak twist, rad.
    pub peak_twist_rad: Option<f64>,
    /// Simulation wall time, ms.
    pub wall_time_ms: Option<f64>,
    /// The worker that evaluated it.
    pub worker_id: Option<i64>,
}

/// One evaluation of a page of them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvaluationBrief {
    /// Generation.
    pub generation: u32,
    /// Index.
    pub index: u32,
    /// `ok` or `failed`.
    pub status: String,
    /// Objective values.
    pub objectives: Option<Vec<f64>>,
    /// Why it failed.
    pub error: Option<String>,
    /// Worker.
    pub worker_id: Option<i64>,
    /// Wall time, ms.
    pub wall_time_ms: f64,
}

/// How many transfers there are and how many are measured: what tells a page that
/// new results arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct TransferCounts {
    /// Transfers of any status.
    pub total: u64,
    /// Transfers with a measured lift.
    pub measured: u64,
}

/// A worker's recent activity, from the evaluations of running generations.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkerActivity {
    /// The worker.
    pub worker_id: i64,
    /// Evaluations stored by it in the running generations.
    pub evaluations: u64,
    /// Of which failed.
    pub failed: u64,
    /// Sum of their wall times, ms.
    pub wall_time_ms: f64,
    /// Seconds from the start of the running generations to its last result in them:
    /// with `evaluations`, its rate since they started.
    pub active_s: f64,
}

impl WorkerActivity {
    /// Evaluations per second it stored since the running generations started.
    pub fn evaluations_per_s(&self) -> Option<f64> {
        (self.evaluations > 0 && self.active_s > 0.0)
            .then(|| self.evaluations as f64 / self.active_s)
    }
}

const OVERVIEW_SQL: &str = "SELECT c.campaign_id, c.name, c.status, c.sim_version, c.seed, \
    c.config_json, {created} AS created_at, {updated} AS updated_at, {finished} AS finished_at, \
    (SELECT COUNT(*) FROM generations g WHERE g.campaign_id = c.campaign_id \
        AND g.completed_at IS NOT NULL) AS done, \
    (SELECT CAST(COALESCE(SUM(g.evaluated_count + g.failed_count), 0) AS BIGINT) FROM generations g \
        WHERE g.campaign_id = c.campaign_id AND g.completed_at IS NOT NULL) AS evals, \
    (SELECT CAST(COALESCE(SUM(g.failed_count), 0) AS BIGINT) FROM generations g \
        WHERE g.campaign_id = c.campaign_id AND g.completed_at IS NOT NULL) AS failed, \
    (SELECT g.hypervolume FROM generations g WHERE g.campaign_id = c.campaign_id \
        AND g.completed_at IS NOT NULL ORDER BY g.generation DESC LIMIT 1) AS hv, \
    (SELECT g.generation FROM generations g WHERE g.campaign_id = c.campaign_id \
        AND g.completed_at IS NULL ORDER BY g.generation DESC LIMIT 1) AS running, \
    (SELECT g.population_size FROM generations g WHERE g.campaign_id = c.campaign_id \
        AND g.completed_at IS NULL ORDER BY g.generation DESC LIMIT 1) AS running_pop \
    FROM campaigns c";

impl Store {
    /// Every campaign with its progress, newest first, at most `limit`, ids below
    /// `before` when given (keyset paging).
    pub async fn campaign_overviews(
        &self,
        before: Option<i64>,
        limit: u32,
    ) -> Result<Vec<CampaignOverview>> {
        let sql = format!(
            "{} WHERE ($1 IS NULL OR c.campaign_id < $1) ORDER BY c.campaign_id DESC LIMIT $2",
            self.overview_select()
        );
        let mut out = with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .bind(before)
                .bind(i64::from(limit))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("listing campaigns with progress", e))?;
            rows.iter().map(overview_from_row).collect::<Result<Vec<_>>>()?
        });
        for c in &mut out {
            self.count_running(c).await?;
        }
        Ok(out)
    }

    /// One campaign with its progress, or [`Error::NotFound`].
    pub async fn campaign_overview(&self, id: CampaignId) -> Result<CampaignOverview> {
        let sql = format!("{} WHERE c.campaign_id = $1", self.overview_select());
        let row = with_pool!(self, pool => {
            let row = sqlx::query(AssertSqlSafe(sql))
                .bind(id.0)
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading a campaign's progress", e))?;
            row.map(|r| overview_from_row(&r)).transpose()?
        });
        let mut c = row.ok_or_else(|| Error::NotFound {
            what: format!("campaign {id}"),
        })?;
        self.count_running(&mut c).await?;
        Ok(c)
    }

    fn overview_select(&self) -> String {
        let b = self.backend();
        OVERVIEW_SQL
            .replace("{created}", &b.ts_sql("c.created_at"))
            .replace("{updated}", &b.ts_sql("c.updated_at"))
            .replace("{finished}", &b.ts_sql("c.finished_at"))
    }

    /// Add the running generation's stored evaluations (a primary-key range count).
    async fn count_running(&self, c: &mut CampaignOverview) -> Result<()> {
        let Some(g) = c.running_generation else {
            return Ok(());
        };
        let sql = "SELECT COUNT(*) FROM evaluations WHERE campaign_id = $1 AND generation = $2";
        let n: i64 = with_pool!(self, pool => {
            sqlx::query_scalar(sql)
                .bind(c.id)
                .bind(i64::from(g))
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("counting the running generation", e))?
        });
        c.running_evaluated = u64::try_from(n).unwrap_or(0);
        c.evaluations += c.running_evaluated;
        Ok(())
    }

    /// One individual of `campaign` with its evaluation, or [`Error::NotFound`].
    pub async fn design(
        &self,
        campaign: CampaignId,
        generation: u32,
        index: u32,
    ) -> Result<DesignRow> {
        let sql = "SELECT i.generation, i.idx, i.genotype_json, i.genotype_hash, i.wing_json, \
            i.blades, i.span_m, i.c_ms, e.status, e.error, e.objectives_json, e.lift_mean_n, \
            e.lift_cycle_sd_n, e.power_mean_w, e.peak_torque_nm, e.peak_twist_rad, \
            e.wall_time_ms, e.worker_id \
            FROM individuals i LEFT JOIN evaluations e ON e.campaign_id = i.campaign_id \
              AND e.generation = i.generation AND e.idx = i.idx \
            WHERE i.campaign_id = $1 AND i.generation = $2 AND i.idx = $3";
        let row = with_pool!(self, pool => {
            let row = sqlx::query(sql)
                .bind(campaign.0)
                .bind(i64::from(generation))
                .bind(i64::from(index))
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading a design", e))?;
            row.map(|r| design_from_row(&r)).transpose()?
        });
        row.ok_or_else(|| Error::NotFound {
            what: format!("design ({generation}, {index}) of campaign {campaign}"),
        })
    }

    /// Evaluations of `campaign` after the key `(generation, index)` (from the start
    /// with `None`), in key order, at most `limit`: the incremental feed.
    pub async fn evaluations_after(
        &self,
        campaign: CampaignId,
        after: Option<(u32, u32)>,
        limit: u32,
    ) -> Result<Vec<EvaluationBrief>> {
        let (g, i) = after.map_or((-1, -1), |(g, i)| (i64::from(g), i64::from(i)));
        let sql = "SELECT generation, idx, status, objectives_json, error, worker_id, wall_time_ms \
            FROM evaluations WHERE campaign_id = $1 \
              AND (generation > $2 OR (generation = $2 AND idx > $3)) \
            ORDER BY generation, idx LIMIT $4";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.0)
                .bind(g)
                .bind(i)
                .bind(i64::from(limit))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading evaluations", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding an evaluation", e);
                    Ok(EvaluationBrief {
                        generation: to_u32("evaluations.generation", r.try_get(0).map_err(dec)?)?,
                        index: to_u32("evaluations.idx", r.try_get(1).map_err(dec)?)?,
                        status: r.try_get(2).map_err(dec)?,
                        objectives: r
                            .try_get::<Option<Json<Vec<f64>>>, _>(3)
                            .map_err(dec)?
                            .map(|j| j.0),
                        error: r.try_get(4).map_err(dec)?,
                        worker_id: r.try_get(5).map_err(dec)?,
                        wall_time_ms: r.try_get(6).map_err(dec)?,
                    })
                })
                .collect()
        })
    }

    /// Transfers of `campaign` (`None`: of every campaign and none), and how many are
    /// measured.
    pub async fn transfer_counts(&self, campaign: Option<CampaignId>) -> Result<TransferCounts> {
        let sql = "SELECT COUNT(*) AS n, \
            CAST(COALESCE(SUM(CASE WHEN lift_mean_n IS NULL THEN 0 ELSE 1 END), 0) AS BIGINT) AS m \
            FROM transfers WHERE $1 IS NULL OR campaign_id = $1";
        with_pool!(self, pool => {
            let r = sqlx::query(sql)
                .bind(campaign.map(|c| c.0))
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("counting transfers", e))?;
            let dec = |e| db_err("decoding transfer counts", e);
            let n: i64 = r.try_get("n").map_err(dec)?;
            let m: i64 = r.try_get("m").map_err(dec)?;
            Ok(TransferCounts {
                total: u64::try_from(n).unwrap_or(0),
                measured: u64::try_from(m).unwrap_or(0),
            })
        })
    }

    /// Per worker, the evaluations of the generations now running (every campaign's
    /// newest uncompleted generation): what the farm is doing now.
    pub async fn worker_activity(&self) -> Result<Vec<WorkerActivity>> {
        let span = match self.backend() {
            Backend::Sqlite => {
                "(julianday(MAX(e.evaluated_at)) - julianday(MIN(g.started_at))) * 86400.0"
            }
            Backend::Postgres => {
                "EXTRACT(EPOCH FROM (MAX(e.evaluated_at) - MIN(g.started_at)))::float8"
            }
        };
        // The running generations are few; their evaluations a primary-key range each.
        // CROSS JOIN keeps SQLite from scanning every evaluation and probing generations
        // for each (it joins in the order written); PostgreSQL plans it as an inner join.
        let sql = format!(
            "SELECT e.worker_id, COUNT(*) AS n, \
            CAST(SUM(CASE WHEN e.status = 'failed' THEN 1 ELSE 0 END) AS BIGINT) AS failed, \
            COALESCE(SUM(e.wall_time_ms), 0.0) AS wall, \
            COALESCE({span}, 0.0) AS span \
            FROM generations g CROSS JOIN evaluations e \
            WHERE e.campaign_id = g.campaign_id AND e.generation = g.generation \
              AND g.completed_at IS NULL AND e.worker_id IS NOT NULL \
            GROUP BY e.worker_id ORDER BY e.worker_id"
        );
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading worker activity", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding worker activity", e);
                    let n: i64 = r.try_get("n").map_err(dec)?;
                    let failed: i64 = r.try_get("failed").map_err(dec)?;
                    Ok(WorkerActivity {
                        worker_id: r.try_get("worker_id").map_err(dec)?,
                        evaluations: u64::try_from(n).unwrap_or(0),
                        failed: u64::try_from(failed).unwrap_or(0),
                        wall_time_ms: r.try_get("wall").map_err(dec)?,
                        active_s: r.try_get("span").map_err(dec)?,
                    })
                })
                .collect()
        })
    }
}

fn overview_from_row<R>(r: &R) -> Result<CampaignOverview>
where
    R: Row,
    for<'a> &'a str: sqlx::ColumnIndex<R>,
    i64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    f64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    String: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Value>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Vec<f64>>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
{
    let dec = |e| db_err("decoding a campaign's progress", e);
    let status: String = r.try_get("status").map_err(dec)?;
    // Validates the stored text against the known statuses.
    let status: CampaignStatus = status.parse()?;
    let seed: i64 = r.try_get("seed").map_err(dec)?;
    let evals: i64 = r.try_get("evals").map_err(dec)?;
    let failed: i64 = r.try_get("failed").map_err(dec)?;
    let running: Option<i64> = r.try_get("running").map_err(dec)?;
    let running_pop: Option<i64> = r.try_get("running_pop").map_err(dec)?;
    Ok(CampaignOverview {
        id: r.try_get("campaign_id").map_err(dec)?,
        name: r.try_get("name").map_err(dec)?,
        status: status.as_str().to_string(),
        sim_version: r.try_get("sim_version").map_err(dec)?,
        seed: u64::try_from(seed).unwrap_or(0),
        created_at: r.try_get("created_at").map_err(dec)?,
        updated_at: r.try_get("updated_at").map_err(dec)?,
        finished_at: r.try_get("finished_at").map_err(dec)?,
        generations_done: to_u32("generations", r.try_get("done").map_err(dec)?)?,
        evaluations: u64::try_from(evals).unwrap_or(0),
        failed: u64::try_from(failed).unwrap_or(0),
        hypervolume: r.try_get("hv").map_err(dec)?,
        running_generation: running
            .map(|g| to_u32("generations.generation", g))
            .transpose()?,
        running_population: running_pop
            .map(|p| to_u32("generations.population_size", p))
            .transpose()?,
        running_evaluated: 0,
        config: r.try_get::<Json<Value>, _>("config_json").map_err(dec)?.0,
    })
}

fn design_from_row<R>(r: &R) -> Result<DesignRow>
where
    R: Row,
    for<'a> &'a str: sqlx::ColumnIndex<R>,
    i64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    f64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    String: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Value>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Vec<f64>>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
{
    let dec = |e| db_err("decoding a design", e);
    let blades: Option<i64> = r.try_get("blades").map_err(dec)?;
    Ok(DesignRow {
        generation: to_u32(
            "individuals.generation",
            r.try_get("generation").map_err(dec)?,
        )?,
        index: to_u32("individuals.idx", r.try_get("idx").map_err(dec)?)?,
        genes: r
            .try_get::<Json<Vec<f64>>, _>("genotype_json")
            .map_err(dec)?
            .0,
        genotype_hash: r.try_get("genotype_hash").map_err(dec)?,
        wing: r
            .try_get::<Option<Json<Value>>, _>("wing_json")
            .map_err(dec)?
            .map(|j| j.0),
        blades: blades
            .map(|b| to_u32("individuals.blades", b))
            .transpose()?,
        span_m: r.try_get("span_m").map_err(dec)?,
        c_ms: r.try_get("c_ms").map_err(dec)?,
        status: r.try_get("status").map_err(dec)?,
        error: r.try_get("error").map_err(dec)?,
        objectives: r
            .try_get::<Option<Json<Vec<f64>>>, _>("objectives_json")
            .map_err(dec)?
            .map(|j| j.0),
        lift_mean_n: r.try_get("lift_mean_n").map_err(dec)?,
        lift_cycle_sd_n: r.try_get("lift_cycle_sd_n").map_err(dec)?,
        power_mean_w: r.try_get("power_mean_w").map_err(dec)?,
        peak_torque_nm: r.try_get("peak_torque_nm").map_err(dec)?,
        peak_twist_rad: r.try_get("peak_twist_rad").map_err(dec)?,
        wall_time_ms: r.try_get("wall_time_ms").map_err(dec)?,
        worker_id: r.try_get("worker_id").map_err(dec)?,
    })
}
