//! Campaign reads: the list with progress, one campaign, its hypervolume curve (from a
//! generation on, for incremental updates), its front, and the evaluation feed.

use axum::Json;
use axum::extract::{Path, Query, State};
use serde::{Deserialize, Serialize};
use store::{CampaignId, CampaignOverview, EvaluationBrief, HypervolumeRow};

use crate::AppState;
use crate::error::{Error, Result};

/// Largest page of campaigns or evaluations one call returns.
pub const MAX_PAGE: u32 = 1000;

/// A campaign as the pages show it: its overview and what its config says.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignView {
    /// Progress and metadata.
    #[serde(flatten)]
    pub overview: CampaignOverview,
    /// `wing` or the test problem's name.
    pub problem: String,
    /// Objective names with units, in order.
    pub objectives: Vec<String>,
    /// Whether each objective is maximised (else minimised).
    pub maximise: Vec<bool>,
    /// Population size configured.
    pub population_size: usize,
    /// Generations configured.
    pub generations: u64,
    /// Gene names, in genotype order.
    pub genes: Vec<String>,
}

impl CampaignView {
    /// Read the config of `overview` for the fields the pages need; a config this
    /// binary cannot parse still shows, without objective names.
    pub fn of(overview: CampaignOverview) -> CampaignView {
        let config: Option<eval::CampaignConfig> =
            serde_json::from_value(overview.config.clone()).ok();
        let evaluator = config.as_ref().and_then(|c| eval::Evaluator::new(c).ok());
        let problem = match config.as_ref().map(|c| &c.problem) {
            Some(eval::ProblemConfig::Wing(_)) => "wing".to_string(),
            Some(eval::ProblemConfig::Test { name, .. }) => name.clone(),
            Some(eval::ProblemConfig::External(p)) => format!("external/{}", p.name),
            None => "unknown".to_string(),
        };
        let genes = evaluator
            .as_ref()
            .map(eval::Evaluator::gene_names)
            .unwrap_or_default();
        let maximise = evaluator
            .as_ref()
            .map(|e| {
                e.spec()
                    .objectives
                    .iter()
                    .map(|s| *s == nsga::Sense::Maximize)
                    .collect()
            })
            .unwrap_or_default();
        CampaignView {
            problem,
            objectives: evaluator
                .as_ref()
                .map(|e| e.objective_names())
                .unwrap_or_default(),
            maximise,
            population_size: config.as_ref().map_or(0, |c| c.nsga.population_size),
            generations: config.as_ref().map_or(0, |c| c.nsga.generations),
            genes,
            overview,
        }
    }
}

/// `?before=ID&limit=N` of the campaigns list.
#[derive(Debug, Deserialize)]
pub struct ListParams {
    /// Only campaigns with a smaller id (the next page).
    pub before: Option<i64>,
    /// At most this many (default 100, at most [`MAX_PAGE`]).
    pub limit: Option<u32>,
}

/// `GET /api/campaigns`: newest first, with progress.
pub async fn list(
    State(d): State<AppState>,
    Query(p): Query<ListParams>,
) -> Result<Json<serde_json::Value>> {
    let limit = page_limit(p.limit, 100)?;
    let rows = d.store.campaign_overviews(p.before, limit).await?;
    let next_before = (rows.len() == limit as usize)
        .then(|| rows.last().map(|c| c.id))
        .flatten();
    let campaigns: Vec<CampaignView> = rows.into_iter().map(CampaignView::of).collect();
    Ok(Json(serde_json::json!({
        "campaigns": campaigns,
        "next_before": next_before,
    })))
}

/// `GET /api/campaigns/{id}`.
pub async fn one(State(d): State<AppState>, Path(id): Path<i64>) -> Result<Json<CampaignView>> {
    let o = d.store.campaign_overview(CampaignId(id)).await?;
    Ok(Json(CampaignView::of(o)))
}

/// `?after=G` of the hypervolume curve.
#[derive(Debug, Deserialize)]
pub struct AfterGeneration {
    /// Only generations after this one.
    pub after: Option<u32>,
}

/// `GET /api/campaigns/{id}/hypervolume?after=G`: completed generations after `G`.
pub async fn hypervolume(
    State(d): State<AppState>,
    Path(id): Path<i64>,
    Query(p): Query<AfterGeneration>,
) -> Result<Json<Vec<HypervolumeRow>>> {
    let id = CampaignId(id);
    d.store.get_campaign(id).await?;
    let rows = d.store.hypervolume_rows(id).await?;
    let rows = rows
        .into_iter()
        .filter(|r| p.after.is_none_or(|a| r.generation > a))
        .collect();
    Ok(Json(rows))
}

/// A front member as the scatter draws it.
#[derive(Debug, Clone, Serialize)]
pub struct FrontPoint {
    /// Generation of birth.
    pub generation: u32,
    /// Index there.
    pub index: u32,
    /// Objective values (campaign order).
    pub objectives: Option<Vec<f64>>,
    /// Genes (for parallel coordinates).
    pub genes: Vec<f64>,
    /// B.
    pub blades: Option<u32>,
    /// S, m.
    pub span_m: Option<f64>,
    /// C_MS.
    pub c_ms: Option<f64>,
}

/// `?generation=G` of a front.
#[derive(Debug, Deserialize)]
pub struct FrontParams {
    /// The front after this generation (default: the latest completed).
    pub generation: Option<u32>,
}

/// `GET /api/campaigns/{id}/front`: the front after a generation (default the latest).
pub async fn front(
    State(d): State<AppState>,
    Path(id): Path<i64>,
    Query(p): Query<FrontParams>,
) -> Result<Json<serde_json::Value>> {
    let id = CampaignId(id);
    d.store.get_campaign(id).await?;
    let Some(front) = d.store.front_details(id, p.generation).await? else {
        return Ok(Json(
            serde_json::json!({ "generation": null, "members": [] }),
        ));
    };
    let members: Vec<FrontPoint> = front
        .members
        .into_iter()
        .map(|m| FrontPoint {
            generation: m.generation,
            index: m.index,
            objectives: m.objectives,
            genes: m.genes,
            blades: m.blades,
            span_m: m.span_m,
            c_ms: m.c_ms,
        })
        .collect();
    Ok(Json(serde_json::json!({
        "generation": front.generation,
        "hypervolume": front.hypervolume,
        "members": members,
    })))
}

/// `?after=G:I&limit=N` of the evaluation feed.
#[derive(Debug, Deserialize)]
pub struct FeedParams {
    /// The last key the caller has, `generation:index`.
    pub after: Option<String>,
    /// At most this many (default 200, at most [`MAX_PAGE`]).
    pub limit: Option<u32>,
}

/// `GET /api/campaigns/{id}/evaluations?after=G:I`: the next evaluations in key order,
/// and the key to ask after next.
pub async fn evaluations(
    State(d): State<AppState>,
    Path(id): Path<i64>,
    Query(p): Query<FeedParams>,
) -> Result<Json<serde_json::Value>> {
    let after = p.after.as_deref().map(parse_key).transpose()?;
    let limit = page_limit(p.limit, 200)?;
    let rows: Vec<EvaluationBrief> = d
        .store
        .evaluations_after(CampaignId(id), after, limit)
        .await?;
    let next = rows
        .last()
        .map(|e| format!("{}:{}", e.generation, e.index))
        .or(p.after);
    Ok(Json(
        serde_json::json!({ "evaluations": rows, "next_after": next }),
    ))
}

/// Parse `generation:index`.
pub fn parse_key(s: &str) -> Result<(u32, u32)> {
    let bad = || {
        Error::bad(
            "after",
            format!("{s:?} is not GENERATION:INDEX (two whole numbers)"),
        )
    };
    let (g, i) = s.split_once(':').ok_or_else(bad)?;
    Ok((g.parse().map_err(|_| bad())?, i.parse().map_err(|_| bad())?))
}

/// A page size: `default` when absent, 1 to [`MAX_PAGE`].
pub fn page_limit(limit: Option<u32>, default: u32) -> Result<u32> {
    match limit {
        None => Ok(default),
        Some(n) if (1..=MAX_PAGE).contains(&n) => Ok(n),
        Some(n) => Err(Error::bad(
            "limit",
            format!("{n} is outside 1..={MAX_PAGE}"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_limits_are_checked() {
        assert_eq!(parse_key("3:17").unwrap(), (3, 17));
        assert!(parse_key("3").is_err());
        assert!(parse_key("a:1").is_err());
        assert!(parse_key("-1:1").is_err());
        assert_eq!(page_limit(None, 200).unwrap(), 200);
        assert!(page_limit(Some(0), 200).is_err());
        assert!(page_limit(Some(MAX_PAGE + 1), 200).is_err());
    }
}
