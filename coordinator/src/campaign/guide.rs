//! A guided campaign's constraint: the transferability surrogates fitted after its rounds,
//! applied to the search the same way live and on replay.
//!
//! The surrogate fitted after the round that follows generation `g` (the `transferability`
//! crate's [`Surrogate`]) constrains every design told from generation `g + 1` on, and
//! re-constrains the population right after generation `g` ends
//! ([`nsga::Engine::reconstrain`]), so the next generation is bred from designs ranked by
//! what the rig has taught. The schedule is read back from the store
//! (`guided_rounds.surrogate_json`) when a campaign is opened, so a resumed campaign
//! replays its generations under exactly the constraints they ran with. A guided
//! campaign's problem has one constraint more than its evaluator declares: this one (0
//! before the first round).

use std::collections::BTreeMap;
use std::sync::Arc;

use eval::{CampaignConfig, Evaluator, ProblemConfig, WingObjective};
use store::GuidedRound;
use transferability::surrogate::{Descriptor, Snapshot, Surrogate};

use crate::{Error, Result};

/// The surrogates of a guided campaign, by the generation each followed.
#[derive(Debug, Clone)]
pub struct Guide {
    /// Index of the lift objective in the objectives (L_S of a design).
    lift_index: usize,
    /// Fitted surrogates: after generation → (round, surrogate).
    fitted: BTreeMap<u32, (u32, Arc<Surrogate>)>,
}

impl Guide {
    /// The guide of `config` with the fitted rounds of `rounds`; `None` for a campaign
    /// without `[transferability]`.
    pub fn load(config: &CampaignConfig, rounds: &[GuidedRound]) -> Result<Option<Guide>> {
        if config.transferability.is_none() {
            return Ok(None);
        }
        let lift_index = lift_index(config)?;
        let mut fitted = BTreeMap::new();
        for r in rounds {
            let Some(json) = &r.surrogate else { continue };
            let snap: Snapshot = serde_json::from_value(json.clone()).map_err(|e| {
                Error::invalid(
                    "guided_rounds.surrogate_json",
                    format!("round {} cannot be read back: {e}", r.round),
                )
            })?;
            let s = Surrogate::from_snapshot(&snap).map_err(|e| {
                Error::invalid(
                    "guided_rounds.surrogate_json",
                    format!("round {}: {e}", r.round),
                )
            })?;
            fitted.insert(r.after_generation, (r.round, Arc::new(s)));
        }
        Ok(Some(Guide { lift_index, fitted }))
    }

    /// The surrogate that constrains designs of `generation` (fitted after an earlier one).
    pub fn surrogate_for(&self, generation: u64) -> Option<&Arc<Surrogate>> {
        let g = u32::try_from(generation).ok()?;
        self.fitted.range(..g).next_back().map(|(_, (_, s))| s)
    }

    /// The newest surrogate, if any round was fitted.
    pub fn latest(&self) -> Option<&Arc<Surrogate>> {
        self.fitted.values().next_back().map(|(_, s)| s)
    }

    /// The surrogate fitted right after generation `g`, if any.
    pub fn fitted_after(&self, g: u32) -> Option<&Arc<Surrogate>> {
        self.fitted.get(&g).map(|(_, s)| s)
    }

    /// Whether round `round` is fitted.
    pub fn is_fitted(&self, round: u32) -> bool {
        self.fitted.values().any(|(r, _)| *r == round)
    }

    /// Add the surrogate fitted after generation `g` in round `round`.
    pub fn install(&mut self, g: u32, round: u32, s: Surrogate) {
        self.fitted.insert(g, (round, Arc::new(s)));
    }

    /// L_S of a design from its objectives (as reported, N).
    pub fn sim_lift(&self, objectives: &[f64]) -> f64 {
        objectives.get(self.lift_index).copied().unwrap_or(0.0)
    }
}

/// Index of `lift` in a wing campaign's objectives; a guided campaign needs it.
fn lift_index(config: &CampaignConfig) -> Result<usize> {
    let ProblemConfig::Wing(w) = &config.problem else {
        return Err(Error::invalid(
            "transferability",
            "only a wing campaign can be guided by rig rounds",
        ));
    };
    w.objectives
        .iter()
        .position(|o| *o == WingObjective::Lift)
        .ok_or_else(|| {
            Error::invalid(
                "transferability",
                "a guided campaign needs \"lift\" among its objectives: the rig measures lift",
            )
        })
}

/// The surrogate's descriptors of a design of `evaluator`'s morphospace with simulated
/// lift `sim_lift_n`; `None` if the genotype cannot be expressed.
pub fn descriptor(evaluator: &Evaluator, genes: &[f64], sim_lift_n: f64) -> Option<Descriptor> {
    let e = evaluator.express(genes)?;
    let area = e.model.area_m2();
    Some(Descriptor {
        blades: e.blades,
        span_m: e.span_m,
        c_ms: e.c_ms,
        aspect_ratio: if area > 0.0 {
            e.span_m * e.span_m / area
        } else {
            0.0
        },
        sim_lift_n,
    })
}

/// The constraint violation of a design under `surrogate` (0 if it cannot be expressed:
/// its evaluation failed anyway).
pub fn violation(
    surrogate: Option<&Arc<Surrogate>>,
    evaluator: &Evaluator,
    genes: &[f64],
    sim_lift_n: f64,
) -> f64 {
    match (surrogate, descriptor(evaluator, genes, sim_lift_n)) {
        (Some(s), Some(d)) => s.violation(&d),
        _ => 0.0,
    }
}
