//! A stored campaign as the analysis sees it: its parsed config (objectives,
//! morphospace normalisers, simulator settings), its final front as selection
//! candidates, the transfer selection, and hand designs (wing JSONs) simulated with the
//! campaign's own simulator settings so their L_S compares with the front's.
//!
//! Shared by `flapfarm transfer`, `flapfarm report` and the transfers step of
//! `flapfarm run`.

use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};
use eval::{CampaignConfig, ProblemConfig, WingProblem};
use store::{CampaignId, CampaignRow, LatestFrontRow, Store};

use super::select::{self, Candidate, Selection};

pub use wing::metrics::{G0_M_PER_S2, grams_of_newtons};

/// A stored campaign with its config parsed.
#[derive(Debug, Clone)]
pub struct StoredCampaign {
    /// The `campaigns` row.
    pub row: CampaignRow,
    /// Its config, parsed from `config_toml`.
    pub config: CampaignConfig,
}

impl StoredCampaign {
    /// Read campaign `id` and parse its config. [`Error::NotFound`] when absent.
    pub async fn load(store: &Store, id: CampaignId) -> Result<Self> {
        let row = store.get_campaign(id).await?;
        let config = CampaignConfig::from_toml(&row.config_toml).map_err(|e| {
            Error::invalid(
                format!("campaign {id}'s stored config"),
                format!("does not parse with this flapfarm: {e}"),
            )
        })?;
        Ok(StoredCampaign { row, config })
    }

    /// The wing problem, or an error saying the campaign optimises a test problem.
    pub fn wing(&self) -> Result<&WingProblem> {
        match &self.config.problem {
            ProblemConfig::Wing(w) => Ok(w),
            ProblemConfig::Test { name, .. } => Err(Error::Precondition {
                reason: format!(
                    "campaign {} optimises the test problem {name}, not wings: it has no designs to transfer",
                    self.row.id
                ),
            }),
            ProblemConfig::External(p) => Err(Error::Precondition {
                reason: format!(
                    "campaign {} optimises the external problem {}, not wings: it has no designs to transfer",
                    self.row.id, p.name
                ),
            }),
        }
    }
}

/// Selection candidates from the `latest_front` rows: members without C_MS or lift
/// (a failed evaluation) are left out, and counted in the second value.
pub fn candidates(front: &[LatestFrontRow]) -> (Vec<Candidate>, usize) {
    let mut skipped = 0;
    let c = front
        .iter()
        .filter_map(|r| match (r.c_ms, r.lift_mean_n) {
            (Some(c_ms), Some(lift_n)) if c_ms.is_finite() && lift_n.is_finite() => {
                Some(Candidate {
                    generation: r.member_generation,
                    index: r.member_idx,
                    blades: r.blades,
                    span_m: r.span_m,
                    c_ms,
                    lift_n,
                })
            }
            _ => {
                skipped += 1;
                None
            }
        })
        .collect();
    (c, skipped)
}

/// The transfer selection of a stored campaign's final front.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignSelection {
    /// The campaign.
    pub campaign_id: i64,
    /// The generation whose front was used.
    pub front_generation: Option<u32>,
    /// Front members left out for a missing lift or C_MS.
    pub skipped_members: usize,
    /// The selection.
    #[serde(flatten)]
    pub selection: Selection,
}

/// Select `k` designs of campaign `id`'s final front; the front rows are returned too
/// (each pick's wing is in them).
pub async fn selection(
    store: &Store,
    id: CampaignId,
    k: usize,
) -> Result<(CampaignSelection, Vec<LatestFrontRow>)> {
    let front = store.latest_front_rows(id).await?;
    if front.is_empty() {
        return Err(Error::Precondition {
            reason: format!(
                "campaign {id} has no completed generation yet: there is no front to select from"
            ),
        });
    }
    let (cands, skipped) = candidates(&front);
    let selection = select::select(&cands, k)?;
    Ok((
        CampaignSelection {
            campaign_id: id.0,
            front_generation: front.first().map(|r| r.generation),
            skipped_members: skipped,
            selection,
        },
        front,
    ))
}

/// A hand-made design to transfer beside the evolved ones.
#[derive(Debug, Clone, Serialize)]
pub struct HandDesign {
    /// Its label (the wing's own, else the file name in upper case).
    pub label: String,
    /// The wing.
    #[serde(skip)]
    pub wing: wing::Wing,
    /// B.
    pub blades: usize,
    /// S, m.
    pub span_m: f64,
    /// C_MS with the campaign's morphospace normalisers.
    pub c_ms: f64,
    /// L_S simulated with the campaign's engine and simulation options, N.
    pub lift_n: f64,
}

/// Read the wing JSON at `path` and simulate it with `problem`'s engine and options.
pub fn hand_design(path: &Path, problem: &WingProblem) -> Result<HandDesign> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        Error::invalid(
            "hand design",
            format!("cannot read {}: {e}", path.display()),
        )
    })?;
    let mut w = wing::Wing::from_json(&text)
        .map_err(|e| Error::invalid(format!("hand design {}", path.display()), e.to_string()))?;
    if w.label.trim().is_empty() {
        w.label = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_uppercase())
            .unwrap_or_else(|| "HAND".to_string());
    }
    let c_ms = wing::metrics::wing_c_ms(
        &w,
        problem.morphospace.b_max,
        problem.morphospace.span_max_m,
    )?;
    let r = wing::sim::simulate(problem.engine, &w, &problem.sim)
        .map_err(|e| Error::invalid(format!("hand design {}", path.display()), e.to_string()))?;
    Ok(HandDesign {
        label: w.label.clone(),
        blades: w.blade_count(),
        span_m: w.span_m(),
        c_ms,
        lift_n: r.mean_lift_n,
        wing: w,
    })
}
