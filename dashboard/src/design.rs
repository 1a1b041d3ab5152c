//! A design's card: its genes by name, B, S, C_MS, the simulated figures, the build
//! sheet (Markdown) and the 1:1 planform (the wing crate's build-sheet SVG), and its
//! lift and twist over the measured cycles, simulated on demand through the campaign's
//! own evaluation path (same engine, options and expression as its workers). The card
//! names the bench-agents a design can be submitted to ([`crate::bench::submit`]).

use axum::Json;
use axum::extract::{Path, State};
use axum::response::IntoResponse;
use serde::Serialize;
use store::{CampaignId, DesignRow};

use crate::AppState;
use crate::error::{Error, Result};

/// Most samples of a series sent to the page (it draws them as one polyline).
pub const MAX_SERIES_POINTS: usize = 1200;

/// A design card.
#[derive(Debug, Clone, Serialize)]
pub struct Card {
    /// The stored individual and its evaluation.
    #[serde(flatten)]
    pub design: DesignRow,
    /// Gene names, in order (empty for test problems).
    pub gene_names: Vec<String>,
    /// Objective names with units, in order.
    pub objective_names: Vec<String>,
    /// The build sheet as Markdown, if the wing can be built.
    pub build_sheet_md: Option<String>,
    /// Why there is no build sheet.
    pub build_sheet_error: Option<String>,
    /// The bench-agents it can be submitted to (`POST /api/bench/{index}/jobs`), by
    /// index; empty when the dashboard has none.
    pub bench_agents: Vec<String>,
}

/// `GET /api/campaigns/{id}/designs/{g}/{i}`.
pub async fn card(
    State(d): State<AppState>,
    Path((id, g, i)): Path<(i64, u32, u32)>,
) -> Result<Json<Card>> {
    let campaign =
        crate::campaigns::CampaignView::of(d.store.campaign_overview(CampaignId(id)).await?);
    let design = d.store.design(CampaignId(id), g, i).await?;
    let (build_sheet_md, build_sheet_error) = match sheet_of(&design) {
        Ok(s) => (Some(s.to_markdown()), None),
        Err(e) => (None, Some(e.to_string())),
    };
    Ok(Json(Card {
        design,
        gene_names: campaign.genes,
        objective_names: campaign.objectives,
        build_sheet_md,
        build_sheet_error,
        bench_agents: d.agents.iter().map(|a| a.url.clone()).collect(),
    }))
}

/// `GET /api/campaigns/{id}/designs/{g}/{i}/planform.svg`: the 1:1 build template.
pub async fn planform_svg(
    State(d): State<AppState>,
    Path((id, g, i)): Path<(i64, u32, u32)>,
) -> Result<impl IntoResponse> {
    let design = d.store.design(CampaignId(id), g, i).await?;
    let svg = sheet_of(&design)?.to_svg();
    Ok(([(http::header::CONTENT_TYPE, "image/svg+xml")], svg))
}

fn sheet_of(design: &DesignRow) -> Result<wing::fabrication::BuildSheet> {
    let w = wing_of(design)?;
    wing::fabrication::build_sheet(&w).map_err(|e| Error::bad("design", e.to_string()))
}

fn wing_of(design: &DesignRow) -> Result<wing::Wing> {
    let value = design.wing.clone().ok_or_else(|| {
        Error::bad(
            "design",
            format!(
                "design ({}, {}) has no wing (a test problem, or its genotype could not be expressed)",
                design.generation, design.index
            ),
        )
    })?;
    serde_json::from_value(value)
        .map_err(|e| Error::bad("design", format!("its stored wing does not parse: {e}")))
}

/// A design's time series over the measured cycles (at most [`MAX_SERIES_POINTS`]).
#[derive(Debug, Clone, Serialize)]
pub struct SeriesView {
    /// Time, s.
    pub t_s: Vec<f64>,
    /// Lift, N.
    pub lift_n: Vec<f64>,
    /// Tip pitch relative to the root (the wing's twist), rad.
    pub twist_rad: Vec<f64>,
    /// Stroke angle, rad.
    pub stroke_rad: Vec<f64>,
    /// Mean lift of this run, N (equals the stored figure: the simulations are
    /// bit-reproducible).
    pub mean_lift_n: f64,
}

/// `GET /api/campaigns/{id}/designs/{g}/{i}/series`: simulated now, on a blocking
/// thread so the server keeps answering meanwhile.
pub async fn series(
    State(d): State<AppState>,
    Path((id, g, i)): Path<(i64, u32, u32)>,
) -> Result<Json<SeriesView>> {
    let config = campaign_config(&d, CampaignId(id)).await?;
    let design = d.store.design(CampaignId(id), g, i).await?;
    tokio::task::spawn_blocking(move || simulate_series(&config, &design))
        .await
        .map_err(|e| Error::Simulation(e.to_string()))?
        .map(Json)
}

/// The stored configuration of campaign `id`.
pub async fn campaign_config(d: &AppState, id: CampaignId) -> Result<eval::CampaignConfig> {
    let campaign = d.store.get_campaign(id).await?;
    serde_json::from_value(campaign.config_json)
        .map_err(|e| Error::bad("campaign", format!("its config does not parse: {e}")))
}

/// The wing problem of campaign `id`; a test or external problem has no wings.
pub async fn wing_problem(d: &AppState, id: CampaignId) -> Result<eval::WingProblem> {
    match campaign_config(d, id).await?.problem {
        eval::ProblemConfig::Wing(w) => Ok(w),
        _ => Err(Error::bad(
            "campaign",
            format!("campaign {id} does not optimise wings: it has no design to build"),
        )),
    }
}

/// Simulate `design` as its campaign evaluates it, recording the series.
pub fn simulate_series(config: &eval::CampaignConfig, design: &DesignRow) -> Result<SeriesView> {
    let evaluator =
        eval::Evaluator::new(config).map_err(|e| Error::bad("campaign", e.to_string()))?;
    let task = evaluator
        .domain_task(&design.genes, None)
        .map_err(Error::Simulation)?;
    let eval::Task::Wing(mut task) = task else {
        return Err(Error::bad(
            "design",
            "a test-problem point has no wing to simulate",
        ));
    };
    task.options.record_series = true;
    let r = wing::sim::simulate(task.engine, &task.wing, &task.options)
        .map_err(|e| Error::Simulation(e.to_string()))?;
    let s = r
        .series
        .ok_or_else(|| Error::Simulation("the engine recorded no series".into()))?;
    let stride = s.t_s.len().div_ceil(MAX_SERIES_POINTS).max(1);
    let thin = |v: &[f64]| v.iter().step_by(stride).copied().collect::<Vec<_>>();
    Ok(SeriesView {
        t_s: thin(&s.t_s),
        lift_n: thin(&s.lift_n),
        twist_rad: thin(&s.tip_pitch_rad),
        stroke_rad: thin(&s.stroke_rad),
        mean_lift_n: r.mean_lift_n,
    })
}
