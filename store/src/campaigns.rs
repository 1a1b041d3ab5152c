//! Campaigns, generations, individuals, fronts and the engine state that lets a campaign
//! resume after a restart. Each write that touches several rows is one transaction.

use serde_json::Value;
use sqlx::types::Json;
use sqlx::{AssertSqlSafe, Row};

use super::types::{
    CampaignId, CampaignRow, CampaignStatus, FailureKind, FrontMember, GenerationSummary,
    IndividualRow, NewCampaign, finite_opt,
};
use super::{Store, db_err, to_u32, with_pool};
use crate::error::{Error, Result};

/// One event of a campaign's lifecycle (`$1` campaign, `$2` actor, `$3` kind, `$4`
/// detail), written in the transaction of the change it records.
const EVENT_INSERT: &str =
    "INSERT INTO events (campaign_id, actor, kind, detail_json) VALUES ($1, $2, $3, $4)";

/// The actor of lifecycle events the store records itself (as the coordinator's own
/// `campaign.failed` has it).
const LIFECYCLE_ACTOR: &str = "coordinator";

impl Store {
    /// Store a new campaign (status `pending`) and return its id; the same transaction
    /// records its `campaign.created` event, so no campaign exists without one.
    pub async fn create_campaign(&self, c: &NewCampaign) -> Result<CampaignId> {
        let seed = i64::try_from(c.seed)
            .map_err(|_| Error::invalid("seed", format!("{} exceeds {}", c.seed, i64::MAX)))?;
        let op = "creating a campaign";
        let sql = "INSERT INTO campaigns (name, config_toml, config_json, seed, sim_version) \
                   VALUES ($1, $2, $3, $4, $5) RETURNING campaign_id";
        let detail = Json(serde_json::json!({
            "name": c.name,
            "seed": c.seed,
            "sim_version": c.sim_version,
        }));
        let id: i64 = with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let id: i64 = sqlx::query_scalar(sql)
                .bind(&c.name)
                .bind(&c.config_toml)
                .bind(Json(&c.config_json))
                .bind(seed)
                .bind(&c.sim_version)
                .fetch_one(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            sqlx::query(EVENT_INSERT)
                .bind(id)
                .bind(LIFECYCLE_ACTOR)
                .bind("campaign.created")
                .bind(&detail)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            tx.commit().await.map_err(|e| db_err(op, e))?;
            id
        });
        Ok(CampaignId(id))
    }

    /// Change a campaign's status; a terminal status (completed, failed, cancelled) also
    /// sets `finished_at`. Becoming `completed` records the `campaign.completed` event in
    /// the same transaction (once: a completed campaign set completed again records
    /// nothing). The events of failing and cancelling carry what only their callers know
    /// (the error, the caller) and are recorded by them.
    pub async fn set_campaign_status(&self, id: CampaignId, status: CampaignStatus) -> Result<()> {
        self.retrying("setting a campaign's status", || {
            self.set_campaign_status_once(id, status)
        })
        .await
    }

    /// One attempt of [`Store::set_campaign_status`].
    async fn set_campaign_status_once(&self, id: CampaignId, status: CampaignStatus) -> Result<()> {
        let op = "setting a campaign's status";
        let now = self.backend().now_sql();
        let terminal = matches!(
            status,
            CampaignStatus::Completed | CampaignStatus::Failed | CampaignStatus::Cancelled
        );
        let sql = format!(
            "UPDATE campaigns SET status = $1, updated_at = {now}, failure_kind = NULL, \
             finished_at = CASE WHEN $2 THEN {now} ELSE NULL END WHERE campaign_id = $3"
        );
        let completes = "SELECT status FROM campaigns WHERE campaign_id = $1";
        let done = with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let before: Option<String> = sqlx::query_scalar(completes)
                .bind(id.0)
                .fetch_optional(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            let done = sqlx::query(AssertSqlSafe(sql))
                .bind(status.as_str())
                .bind(terminal)
                .bind(id.0)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?
                .rows_affected();
            let completed = CampaignStatus::Completed.as_str();
            if status == CampaignStatus::Completed
                && before.as_deref().is_some_and(|b| b != completed)
            {
                sqlx::query(EVENT_INSERT)
                    .bind(id.0)
                    .bind(LIFECYCLE_ACTOR)
                    .bind("campaign.completed")
                    .bind(Json(serde_json::json!({})))
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
            }
            tx.commit().await.map_err(|e| db_err(op, e))?;
            done
        });
        if done == 0 {
            return Err(Error::NotFound {
                what: format!("campaign {id}"),
            });
        }
        Ok(())
    }

    /// Mark a campaign failed for `reason`, of `kind`, and record its `campaign.failed`
    /// event (`error`, `kind`), in one transaction.
    pub async fn fail_campaign(
        &self,
        id: CampaignId,
        kind: FailureKind,
        reason: &str,
    ) -> Result<()> {
        self.retrying("marking a campaign failed", || {
            self.fail_campaign_once(id, kind, reason)
        })
        .await
    }

    /// One attempt of [`Store::fail_campaign`].
    async fn fail_campaign_once(
        &self,
        id: CampaignId,
        kind: FailureKind,
        reason: &str,
    ) -> Result<()> {
        let op = "marking a campaign failed";
        let now = self.backend().now_sql();
        let sql = format!(
            "UPDATE campaigns SET status = 'failed', failure_kind = $1, updated_at = {now}, \
             finished_at = {now} WHERE campaign_id = $2"
        );
        let detail = Json(serde_json::json!({ "error": reason, "kind": kind.as_str() }));
        let done = with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let done = sqlx::query(AssertSqlSafe(sql))
                .bind(kind.as_str())
                .bind(id.0)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?
                .rows_affected();
            sqlx::query(EVENT_INSERT)
                .bind(id.0)
                .bind(LIFECYCLE_ACTOR)
                .bind("campaign.failed")
                .bind(&detail)
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            tx.commit().await.map_err(|e| db_err(op, e))?;
            done
        });
        if done == 0 {
            return Err(Error::NotFound {
                what: format!("campaign {id}"),
            });
        }
        Ok(())
    }

    fn campaign_select(&self) -> String {
        let b = self.backend();
        format!(
            "SELECT campaign_id, name, config_toml, config_json, seed, sim_version, status, \
             {} AS created_at, {} AS updated_at, {} AS finished_at, failure_kind FROM campaigns",
            b.ts_sql("created_at"),
            b.ts_sql("updated_at"),
            b.ts_sql("finished_at")
        )
    }

    /// One campaign, or [`Error::NotFound`].
    pub async fn get_campaign(&self, id: CampaignId) -> Result<CampaignRow> {
        self.retrying("reading a campaign", || self.get_campaign_once(id))
            .await
    }

    /// One attempt of [`Store::get_campaign`].
    async fn get_campaign_once(&self, id: CampaignId) -> Result<CampaignRow> {
        let sql = format!("{} WHERE campaign_id = $1", self.campaign_select());
        let row = with_pool!(self, pool => {
            let row = sqlx::query(AssertSqlSafe(sql))
                .bind(id.0)
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading a campaign", e))?;
            row.map(|r| campaign_from_row(&r)).transpose()?
        });
        row.ok_or_else(|| Error::NotFound {
            what: format!("campaign {id}"),
        })
    }

    /// Every campaign, oldest first.
    pub async fn list_campaigns(&self) -> Result<Vec<CampaignRow>> {
        self.retrying("listing campaigns", || self.list_campaigns_once())
            .await
    }

    /// One attempt of [`Store::list_campaigns`].
    async fn list_campaigns_once(&self) -> Result<Vec<CampaignRow>> {
        let sql = format!("{} ORDER BY campaign_id", self.campaign_select());
        with_pool!(self, pool => {
            let rows = sqlx::query(AssertSqlSafe(sql))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("listing campaigns", e))?;
            rows.iter().map(campaign_from_row).collect()
        })
    }

    /// Record generation `generation` of `campaign` (its population size) and its
    /// individuals, in one transaction. Idempotent: individuals already stored under the
    /// same key are left alone (as on a resume). Returns how many were newly stored.
    pub async fn insert_generation_individuals(
        &self,
        campaign: CampaignId,
        generation: u32,
        individuals: &[IndividualRow],
    ) -> Result<u64> {
        self.retrying("storing a generation's individuals", || {
            self.insert_generation_individuals_once(campaign, generation, individuals)
        })
        .await
    }

    /// One attempt of [`Store::insert_generation_individuals`].
    async fn insert_generation_individuals_once(
        &self,
        campaign: CampaignId,
        generation: u32,
        individuals: &[IndividualRow],
    ) -> Result<u64> {
        for ind in individuals {
            let f = |n: &str| format!("individual {campaign}/{generation}/{} {n}", ind.index);
            finite_opt(&f("span_m"), ind.span_m)?;
            finite_opt(&f("c_ms"), ind.c_ms)?;
        }
        let op = "recording a generation's individuals";
        let gen_sql = "INSERT INTO generations (campaign_id, generation, population_size) \
                       VALUES ($1, $2, $3) ON CONFLICT (campaign_id, generation) DO NOTHING";
        // JSON columns serialised once, here.
        let encoded: Vec<(String, Option<String>)> = individuals
            .iter()
            .map(|i| {
                (
                    i.genotype.to_string(),
                    i.wing.as_ref().map(|w| w.to_string()),
                )
            })
            .collect();
        match &self.pool {
            super::Pool::Sqlite(pool) => {
                let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
                sqlx::query(gen_sql)
                    .bind(campaign.0)
                    .bind(i64::from(generation))
                    .bind(individuals.len() as i64)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
                let mut inserted = 0;
                // Multi-row statements (9 binds a row, under SQLite's 32,766-bind limit):
                // one round trip to the database thread per 1000 individuals, not per row.
                for (chunk, enc) in individuals.chunks(1000).zip(encoded.chunks(1000)) {
                    let mut sql = String::from(
                        "INSERT INTO individuals (campaign_id, generation, idx, genotype_json, \
                         genotype_hash, wing_json, blades, span_m, c_ms) VALUES ",
                    );
                    for r in 0..chunk.len() {
                        if r > 0 {
                            sql.push(',');
                        }
                        sql.push_str("(?,?,?,?,?,?,?,?,?)");
                    }
                    sql.push_str(" ON CONFLICT (campaign_id, generation, idx) DO NOTHING");
                    let mut q = sqlx::query(AssertSqlSafe(sql));
                    for (ind, (genotype, wing)) in chunk.iter().zip(enc) {
                        q = q
                            .bind(campaign.0)
                            .bind(i64::from(generation))
                            .bind(i64::from(ind.index))
                            .bind(genotype.as_str())
                            .bind(&ind.genotype_hash)
                            .bind(wing.as_deref())
                            .bind(ind.blades.map(i64::from))
                            .bind(ind.span_m)
                            .bind(ind.c_ms);
                    }
                    inserted += q
                        .execute(&mut *tx)
                        .await
                        .map_err(|e| db_err(op, e))?
                        .rows_affected();
                }
                tx.commit().await.map_err(|e| db_err(op, e))?;
                Ok(inserted)
            }
            super::Pool::Postgres(pool) => {
                let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
                sqlx::query(gen_sql)
                    .bind(campaign.0)
                    .bind(i64::from(generation))
                    .bind(individuals.len() as i64)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
                let ind_sql = "INSERT INTO individuals (campaign_id, generation, idx, genotype_json, \
                    genotype_hash, wing_json, blades, span_m, c_ms) \
                    SELECT $1, $2, i, g::jsonb, h, w::jsonb, b, s, c \
                    FROM UNNEST($3::bigint[], $4::text[], $5::text[], $6::text[], $7::bigint[], \
                    $8::float8[], $9::float8[]) AS u(i, g, h, w, b, s, c) \
                    ON CONFLICT (campaign_id, generation, idx) DO NOTHING";
                let done = sqlx::query(ind_sql)
                    .bind(campaign.0)
                    .bind(i64::from(generation))
                    .bind(
                        individuals
                            .iter()
                            .map(|i| i64::from(i.index))
                            .collect::<Vec<_>>(),
                    )
                    .bind(encoded.iter().map(|e| e.0.as_str()).collect::<Vec<_>>())
                    .bind(
                        individuals
                            .iter()
                            .map(|i| i.genotype_hash.as_str())
                            .collect::<Vec<_>>(),
                    )
                    .bind(encoded.iter().map(|e| e.1.as_deref()).collect::<Vec<_>>())
                    .bind(
                        individuals
                            .iter()
                            .map(|i| i.blades.map(i64::from))
                            .collect::<Vec<_>>(),
                    )
                    .bind(individuals.iter().map(|i| i.span_m).collect::<Vec<_>>())
                    .bind(individuals.iter().map(|i| i.c_ms).collect::<Vec<_>>())
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| db_err(op, e))?;
                tx.commit().await.map_err(|e| db_err(op, e))?;
                Ok(done.rows_affected())
            }
        }
    }

    /// The individuals of a generation, by index.
    pub async fn individuals_for_generation(
        &self,
        campaign: CampaignId,
        generation: u32,
    ) -> Result<Vec<IndividualRow>> {
        self.retrying("reading a generation's individuals", || {
            self.individuals_for_generation_once(campaign, generation)
        })
        .await
    }

    /// One attempt of [`Store::individuals_for_generation`].
    async fn individuals_for_generation_once(
        &self,
        campaign: CampaignId,
        generation: u32,
    ) -> Result<Vec<IndividualRow>> {
        let sql = "SELECT idx, genotype_json, genotype_hash, wing_json, blades, span_m, c_ms \
                   FROM individuals WHERE campaign_id = $1 AND generation = $2 ORDER BY idx";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.0)
                .bind(i64::from(generation))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading individuals", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding an individual", e);
                    Ok(IndividualRow {
                        index: to_u32("individuals.idx", r.try_get("idx").map_err(dec)?)?,
                        genotype: r.try_get::<Json<Value>, _>("genotype_json").map_err(dec)?.0,
                        genotype_hash: r.try_get("genotype_hash").map_err(dec)?,
                        wing: r
                            .try_get::<Option<Json<Value>>, _>("wing_json")
                            .map_err(dec)?
                            .map(|j| j.0),
                        blades: r
                            .try_get::<Option<i64>, _>("blades")
                            .map_err(dec)?
                            .map(|b| to_u32("individuals.blades", b))
                            .transpose()?,
                        span_m: r.try_get("span_m").map_err(dec)?,
                        c_ms: r.try_get("c_ms").map_err(dec)?,
                    })
                })
                .collect()
        })
    }

    /// Close generation `generation`: store the engine state (for resume; if it has
    /// one), hypervolume, IGD, the front's members and the evaluation counts, in one
    /// transaction. Calling it again for the same generation replaces what it stored,
    /// except a stored engine state, which a summary without one leaves alone.
    pub async fn complete_generation(
        &self,
        campaign: CampaignId,
        generation: u32,
        summary: &GenerationSummary,
    ) -> Result<()> {
        self.retrying("completing a generation", || {
            self.complete_generation_once(campaign, generation, summary)
        })
        .await
    }

    /// One attempt of [`Store::complete_generation`].
    async fn complete_generation_once(
        &self,
        campaign: CampaignId,
        generation: u32,
        summary: &GenerationSummary,
    ) -> Result<()> {
        finite_opt("hypervolume", summary.hypervolume)?;
        finite_opt("igd", summary.igd)?;
        if let Some(m) = summary.front.iter().find(|m| m.generation > generation) {
            return Err(Error::invalid(
                "front",
                format!(
                    "member {}/{} is from a generation after {generation}",
                    m.generation, m.index
                ),
            ));
        }
        let op = "completing a generation";
        let now = self.backend().now_sql();
        let update = format!(
            "UPDATE generations SET engine_state_json = COALESCE($1, engine_state_json), \
             hypervolume = $2, igd = $3, front_size = $4, completed_at = {now}, \
             evaluated_count = (SELECT COUNT(*) FROM evaluations e WHERE e.campaign_id = $5 \
                 AND e.generation = $6 AND e.status = 'ok'), \
             failed_count = (SELECT COUNT(*) FROM evaluations e WHERE e.campaign_id = $5 \
                 AND e.generation = $6 AND e.status = 'failed') \
             WHERE campaign_id = $5 AND generation = $6"
        );
        let insert = "INSERT INTO fronts (campaign_id, generation, member_generation, member_idx) \
                      VALUES ";
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
            let done = sqlx::query(AssertSqlSafe(update))
                .bind(summary.engine_state.as_ref().map(Json))
                .bind(summary.hypervolume)
                .bind(summary.igd)
                .bind(summary.front.len() as i64)
                .bind(campaign.0)
                .bind(i64::from(generation))
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            if done.rows_affected() == 0 {
                return Err(Error::NotFound {
                    what: format!("generation {campaign}/{generation}"),
                });
            }
            sqlx::query("DELETE FROM fronts WHERE campaign_id = $1 AND generation = $2")
                .bind(campaign.0)
                .bind(i64::from(generation))
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
            // One multi-row statement per 1000 members (4 binds a row, far under both
            // backends' bind limits), not a round trip per member.
            for chunk in summary.front.chunks(1000) {
                let mut sql = String::from(insert);
                for r in 0..chunk.len() {
                    if r > 0 {
                        sql.push(',');
                    }
                    let b = 4 * r;
                    sql.push_str(&format!("(${}, ${}, ${}, ${})", b + 1, b + 2, b + 3, b + 4));
                }
                sql.push_str(" ON CONFLICT DO NOTHING");
                let mut q = sqlx::query(AssertSqlSafe(sql));
                for m in chunk {
                    q = q
                        .bind(campaign.0)
                        .bind(i64::from(generation))
                        .bind(i64::from(m.generation))
                        .bind(i64::from(m.index));
                }
                q.execute(&mut *tx).await.map_err(|e| db_err(op, e))?;
            }
            tx.commit().await.map_err(|e| db_err(op, e))?;
            Ok(())
        })
    }

    /// The newest stored engine state and the generation it closed, to resume from;
    /// `None` if no completed generation has one.
    pub async fn latest_engine_state(&self, campaign: CampaignId) -> Result<Option<(u32, Value)>> {
        self.retrying("reading the engine state", || {
            self.latest_engine_state_once(campaign)
        })
        .await
    }

    /// One attempt of [`Store::latest_engine_state`].
    async fn latest_engine_state_once(&self, campaign: CampaignId) -> Result<Option<(u32, Value)>> {
        let sql = "SELECT generation, engine_state_json FROM generations \
                   WHERE campaign_id = $1 AND completed_at IS NOT NULL \
                   AND engine_state_json IS NOT NULL \
                   ORDER BY generation DESC LIMIT 1";
        with_pool!(self, pool => {
            let row = sqlx::query(sql)
                .bind(campaign.0)
                .fetch_optional(pool)
                .await
                .map_err(|e| db_err("reading the engine state", e))?;
            match row {
                None => Ok(None),
                Some(r) => {
                    let dec = |e| db_err("decoding the engine state", e);
                    let g = to_u32("generations.generation", r.try_get("generation").map_err(dec)?)?;
                    let state: Json<Value> = r.try_get("engine_state_json").map_err(dec)?;
                    Ok(Some((g, state.0)))
                }
            }
        })
    }

    /// The newest generation of `campaign` with its individuals recorded, completed or
    /// not; `None` before generation 0 is recorded.
    pub async fn last_recorded_generation(&self, campaign: CampaignId) -> Result<Option<u32>> {
        self.retrying("reading the last recorded generation", || {
            self.last_recorded_generation_once(campaign)
        })
        .await
    }

    /// One attempt of [`Store::last_recorded_generation`].
    async fn last_recorded_generation_once(&self, campaign: CampaignId) -> Result<Option<u32>> {
        let sql = "SELECT MAX(generation) AS g FROM generations WHERE campaign_id = $1";
        with_pool!(self, pool => {
            let r = sqlx::query(sql)
                .bind(campaign.0)
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("reading the last recorded generation", e))?;
            let g: Option<i64> = r
                .try_get("g")
                .map_err(|e| db_err("decoding the last recorded generation", e))?;
            g.map(|g| to_u32("generations.generation", g)).transpose()
        })
    }

    /// The front members stored for a generation, sorted.
    pub async fn front(&self, campaign: CampaignId, generation: u32) -> Result<Vec<FrontMember>> {
        let sql = "SELECT member_generation, member_idx FROM fronts \
                   WHERE campaign_id = $1 AND generation = $2 \
                   ORDER BY member_generation, member_idx";
        with_pool!(self, pool => {
            let rows = sqlx::query(sql)
                .bind(campaign.0)
                .bind(i64::from(generation))
                .fetch_all(pool)
                .await
                .map_err(|e| db_err("reading a front", e))?;
            rows.iter()
                .map(|r| {
                    let dec = |e| db_err("decoding a front", e);
                    Ok(FrontMember {
                        generation: to_u32("fronts.member_generation", r.try_get(0).map_err(dec)?)?,
                        index: to_u32("fronts.member_idx", r.try_get(1).map_err(dec)?)?,
                    })
                })
                .collect()
        })
    }
}

fn campaign_from_row<R>(r: &R) -> Result<CampaignRow>
where
    R: Row,
    for<'a> &'a str: sqlx::ColumnIndex<R>,
    i64: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    String: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
    Json<Value>: for<'a> sqlx::Decode<'a, R::Database> + sqlx::Type<R::Database>,
{
    let dec = |e| db_err("decoding a campaign", e);
    let seed: i64 = r.try_get("seed").map_err(dec)?;
    let status: String = r.try_get("status").map_err(dec)?;
    Ok(CampaignRow {
        id: CampaignId(r.try_get("campaign_id").map_err(dec)?),
        name: r.try_get("name").map_err(dec)?,
        config_toml: r.try_get("config_toml").map_err(dec)?,
        config_json: r.try_get::<Json<Value>, _>("config_json").map_err(dec)?.0,
        seed: u64::try_from(seed)
            .map_err(|_| Error::invalid("campaigns.seed", format!("stored {seed} is negative")))?,
        sim_version: r.try_get("sim_version").map_err(dec)?,
        status: status.parse()?,
        created_at: r.try_get("created_at").map_err(dec)?,
        updated_at: r.try_get("updated_at").map_err(dec)?,
        finished_at: r.try_get::<Option<String>, _>("finished_at").map_err(dec)?,
        failure_kind: r
            .try_get::<Option<String>, _>("failure_kind")
            .map_err(dec)?
            .map(|k| k.parse())
            .transpose()?,
    })
}
