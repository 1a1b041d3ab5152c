//! Evaluating one genotype of a campaign: for a wing campaign, express it into a
//! fabricated wing, simulate it and read the objectives off the result; for a test
//! problem, call the function. The result carries both what the engine is told and what
//! the store records.
//!
//! A genotype whose wing cannot be expressed or whose simulation fails (e.g. becomes
//! unstable) is an [`Outcome::Failed`]: the engine treats it as infeasible, the store
//! keeps it with its reason, and the campaign goes on.

use std::time::Instant;

use serde_json::{Value, json};
use wing::morphospace::Morphospace;
use wing::sim::{self, EngineKind, SimOptions};

use super::config::{CampaignConfig, ProblemConfig, WingObjective, WingProblem};
use crate::nsga::{Outcome, Problem, ProblemSpec, TestProblem, VarSpec};
use crate::{Error, Result};

/// What evaluating one genotype produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// What the engine is told.
    pub outcome: Outcome,
    /// Mean lift over the measured cycles, N (wing campaigns).
    pub lift_mean_n: Option<f64>,
    /// Cycle-to-cycle sd of lift, N.
    pub lift_cycle_sd_n: Option<f64>,
    /// Mean drive power, W.
    pub power_mean_w: Option<f64>,
    /// Peak drive torque, N·m.
    pub peak_torque_nm: Option<f64>,
    /// Peak twist, rad.
    pub peak_twist_rad: Option<f64>,
    /// Engine diagnostics as JSON.
    pub diagnostics: Option<Value>,
    /// Wall time of the evaluation, ms.
    pub wall_time_ms: f64,
}

/// The expressed design of a genotype, for the store's individuals table.
#[derive(Debug, Clone, PartialEq)]
pub struct Expressed {
    /// The wing as JSON.
    pub wing: Value,
    /// Number of blades B.
    pub blades: usize,
    /// Total span S, m.
    pub span_m: f64,
    /// C_MS with the morphospace's B_max and S_max.
    pub c_ms: f64,
}

/// Evaluates genotypes of one campaign. Cheap to share between threads.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one value per campaign: boxing buys nothing
pub enum Evaluator {
    /// A wing campaign.
    Wing {
        /// The morphospace genes are expressed in.
        morphospace: Morphospace,
        /// The engine.
        engine: EngineKind,
        /// The simulation options.
        sim: SimOptions,
        /// The objectives in order.
        objectives: Vec<WingObjective>,
    },
    /// A test problem.
    Test(TestProblem),
}

impl Evaluator {
    /// The evaluator of a validated config.
    pub fn new(config: &CampaignConfig) -> Result<Self> {
        Ok(match &config.problem {
            ProblemConfig::Wing(WingProblem {
                morphospace,
                engine,
                sim,
                objectives,
                ..
            }) => Evaluator::Wing {
                morphospace: morphospace.clone(),
                engine: *engine,
                sim: *sim,
                objectives: objectives.clone(),
            },
            ProblemConfig::Test { name } => Evaluator::Test(
                name.parse::<TestProblem>()
                    .map_err(|e| Error::invalid("problem.name", e.to_string()))?,
            ),
        })
    }

    /// Variables and objectives for the engine.
    pub fn spec(&self) -> ProblemSpec {
        match self {
            Evaluator::Wing {
                morphospace,
                objectives,
                ..
            } => ProblemSpec {
                vars: morphospace
                    .genes()
                    .into_iter()
                    .map(|g| VarSpec {
                        lo: g.lo,
                        hi: g.hi,
                        integer: g.integer,
                    })
                    .collect(),
                objectives: objectives.iter().map(|o| o.sense()).collect(),
                constraints: 0,
            },
            Evaluator::Test(p) => p.spec(),
        }
    }

    /// Objective names in order (with units for wings).
    pub fn objective_names(&self) -> Vec<String> {
        match self {
            Evaluator::Wing { objectives, .. } => {
                objectives.iter().map(|o| o.name().to_string()).collect()
            }
            Evaluator::Test(p) => (1..=p.spec().objectives.len())
                .map(|i| format!("f{i}"))
                .collect(),
        }
    }

    /// The simulator version/config hash every evaluation of this campaign carries.
    pub fn sim_version(&self) -> String {
        match self {
            Evaluator::Wing { engine, sim, .. } => {
                format!("{}+{}", sim::SIM_VERSION, sim::config_hash(*engine, sim))
            }
            Evaluator::Test(p) => format!("test-problem/{}", p.name()),
        }
    }

    /// Express a genotype for the store (wing campaigns; `None` for test problems or a
    /// genotype that cannot be expressed — its evaluation then fails with the reason).
    pub fn express(&self, genes: &[f64]) -> Option<Expressed> {
        let Evaluator::Wing { morphospace, .. } = self else {
            return None;
        };
        let wing = morphospace.express(genes).ok()?;
        let c_ms =
            wing::metrics::wing_c_ms(&wing, morphospace.b_max, morphospace.span_max_m).ok()?;
        Some(Expressed {
            blades: wing.blade_count(),
            span_m: wing.span_m(),
            c_ms,
            wing: serde_json::to_value(&wing).ok()?,
        })
    }

    /// Evaluate one genotype. Never panics on a bad design: failures are outcomes.
    pub fn evaluate(&self, genes: &[f64]) -> Evaluation {
        let start = Instant::now();
        let mut e = match self {
            Evaluator::Test(p) => Evaluation::plain(p.evaluate(genes)),
            Evaluator::Wing {
                morphospace,
                engine,
                sim,
                objectives,
            } => match morphospace
                .express(genes)
                .and_then(|wing| sim::simulate(*engine, &wing, sim))
            {
                Err(err) => Evaluation::plain(Outcome::Failed {
                    reason: err.to_string(),
                }),
                Ok(r) => Evaluation {
                    outcome: Outcome::Evaluated {
                        objectives: objectives.iter().map(|o| o.value(&r)).collect(),
                        violations: Vec::new(),
                    },
                    lift_mean_n: Some(r.mean_lift_n),
                    lift_cycle_sd_n: Some(r.lift_cycle_sd_n),
                    power_mean_w: Some(r.mean_power_w),
                    peak_torque_nm: Some(r.peak_torque_nm),
                    peak_twist_rad: Some(r.peak_twist_rad),
                    diagnostics: serde_json::to_value(&r.diagnostics).ok().map(|d| {
                        json!({ "engine": r.engine.name(), "cycle_lift_n": r.cycle_lift_n, "diagnostics": d })
                    }),
                    wall_time_ms: 0.0,
                },
            },
        };
        e.wall_time_ms = start.elapsed().as_secs_f64() * 1e3;
        e
    }
}

impl Evaluation {
    fn plain(outcome: Outcome) -> Self {
        Evaluation {
            outcome,
            lift_mean_n: None,
            lift_cycle_sd_n: None,
            power_mean_w: None,
            peak_torque_nm: None,
            peak_twist_rad: None,
            diagnostics: None,
            wall_time_ms: 0.0,
        }
    }
}
