//! A campaign's view of evaluation: a genotype becomes a [`Task`] (for a wing campaign,
//! the genotype expressed into a fabricated wing), the [`Outcome`] of the one
//! [`crate::evaluate`] becomes an [`Evaluation`]: what the engine is told and what the
//! store records. The same mapping serves an in-process evaluation and a worker's
//! report, so both give the engine the same numbers.
//!
//! A genotype whose wing cannot be expressed, whose simulation fails (e.g. becomes
//! unstable) or panics is an [`nsga::Outcome::Failed`]: the engine treats it as
//! infeasible, the store keeps it with its reason, and the campaign goes on.

use std::time::Instant;

use flapfarm_proto::v1;
use wing::morphospace::Morphospace;
use wing::sim::{self, EngineKind, SimOptions};

use nsga::{Outcome as EngineOutcome, Problem, ProblemSpec, TestProblem, VarSpec};

use crate::bounds::{self, WingBounds};
use crate::config::{CampaignConfig, ProblemConfig, WingObjective, WingProblem};
use crate::external::ExternalProblem;
use crate::task::{TestTask, WingTask};
use crate::{Error, JsonText, Outcome, Result, Task, WingFigures};

/// What evaluating one genotype produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// What the engine is told.
    pub outcome: EngineOutcome,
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
    /// Engine diagnostics as JSON text (what the store's `diagnostics_json` gets).
    pub diagnostics: Option<JsonText>,
    /// Wall time of the evaluation, ms.
    pub wall_time_ms: f64,
}

/// The expressed design of a genotype, for the store's individuals table.
#[derive(Debug, Clone, PartialEq)]
pub struct Expressed {
    /// The wing (fabrication-snapped), as the simulator gets it.
    pub model: wing::model::Wing,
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
        /// `sim` as every job carries it (`SimSettings.options_json`), written once.
        options_json: String,
        /// The objectives in order.
        objectives: Vec<WingObjective>,
    },
    /// A test problem.
    Test {
        /// The problem.
        problem: TestProblem,
        /// Fault injection (see [`TestTask::panic_below_x0`]); `None` in real campaigns.
        panic_below_x0: Option<f64>,
    },
    /// An external problem, evaluated by the workers that serve it.
    External {
        /// The validated declaration.
        problem: ExternalProblem,
    },
}

impl Evaluator {
    /// The evaluator of a validated config.
    /// A profile still named by id is refused: the coordinator looks it up in the store
    /// first, so that every job carries the profile's parameters.
    pub fn new(config: &CampaignConfig) -> Result<Self> {
        if let ProblemConfig::Wing(w) = &config.problem
            && let Some(wing::sim::ProfileChoice::Stored(id)) = w.sim.profile
        {
            return Err(Error::invalid(
                "problem.sim.profile",
                format!(
                    "profile {id} has not been looked up in the store; run the campaign \
                     through a coordinator on the store that holds it"
                ),
            ));
        }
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
                options_json: serde_json::to_string(sim).map_err(|e| {
                    Error::invalid("problem.sim", format!("cannot be serialised: {e}"))
                })?,
                objectives: objectives.clone(),
            },
            ProblemConfig::Test {
                name,
                inject_panic_below_x0,
            } => Evaluator::Test {
                problem: name
                    .parse::<TestProblem>()
                    .map_err(|e| Error::invalid("problem.name", e.to_string()))?,
                panic_below_x0: *inject_panic_below_x0,
            },
            ProblemConfig::External(p) => Evaluator::External { problem: p.clone() },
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
            Evaluator::Test { problem, .. } => problem.spec(),
            Evaluator::External { problem } => problem.spec(),
        }
    }

    /// Objective names in order (with units for wings).
    pub fn objective_names(&self) -> Vec<String> {
        match self {
            Evaluator::Wing { objectives, .. } => {
                objectives.iter().map(|o| o.name().to_string()).collect()
            }
            Evaluator::Test { problem, .. } => (1..=problem.spec().objectives.len())
                .map(|i| format!("f{i}"))
                .collect(),
            Evaluator::External { problem } => {
                problem.objectives.iter().map(|o| o.name.clone()).collect()
            }
        }
    }

    /// Gene names in genotype order, as the problem names them: a wing morphospace's
    /// genotype names, an external problem's declared genes (`count` expanded), `x0`,
    /// `x1`, ... for a test problem.
    pub fn gene_names(&self) -> Vec<String> {
        match self {
            Evaluator::Wing { morphospace, .. } => {
                morphospace.genes().into_iter().map(|g| g.name).collect()
            }
            Evaluator::Test { problem, .. } => (0..problem.spec().vars.len())
                .map(|i| format!("x{i}"))
                .collect(),
            Evaluator::External { problem } => problem.gene_names(),
        }
    }

    /// The simulator version/config hash every evaluation of this campaign carries.
    pub fn sim_version(&self) -> String {
        match self {
            Evaluator::Wing { engine, sim, .. } => sim::sim_version(*engine, sim),
            Evaluator::Test { problem, .. } => problem.sim_version(),
            Evaluator::External { problem } => problem.sim_version(),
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
            model: wing,
        })
    }

    /// Evaluate one genotype in this process, through the same [`crate::evaluate`] a
    /// worker runs. Never panics on a bad design: failures are outcomes.
    pub fn evaluate(&self, genes: &[f64]) -> Evaluation {
        let start = Instant::now();
        let mut e = match self.domain_task(genes, None) {
            Err(reason) => Evaluation::failed(reason),
            Ok(task) => {
                let design = match &task {
                    Task::Wing(t) => Some(&t.wing),
                    Task::Test(_) => None,
                };
                self.from_outcome(&crate::evaluate(&task), design)
                    .unwrap_or_else(Evaluation::failed)
            }
        };
        e.wall_time_ms = start.elapsed().as_secs_f64() * 1e3;
        e
    }

    /// The task of a genotype (its wing expressed, unless `expressed` already is), or
    /// why it cannot be evaluated at all.
    pub fn domain_task(
        &self,
        genes: &[f64],
        expressed: Option<&wing::model::Wing>,
    ) -> std::result::Result<Task, String> {
        match self {
            Evaluator::Test {
                problem,
                panic_below_x0,
            } => Ok(Task::Test(TestTask {
                problem: *problem,
                x: genes.to_vec(),
                panic_below_x0: *panic_below_x0,
            })),
            Evaluator::External { problem } => Err(format!(
                "the external problem {} is evaluated by the workers that serve it, not in \
                 this process",
                problem.name
            )),
            Evaluator::Wing {
                morphospace,
                engine,
                sim,
                ..
            } => {
                let wing = match expressed {
                    Some(w) => w.clone(),
                    None => morphospace.express(genes).map_err(|e| e.to_string())?,
                };
                Ok(Task::Wing(WingTask {
                    engine: *engine,
                    wing,
                    options: *sim,
                }))
            }
        }
    }

    /// The evaluation an [`Outcome`] gives in this campaign, checked against the
    /// problem's bounds ([`crate::bounds`]): objectives read off a wing's figures, which
    /// must be finite and possible for `design` (the wing the job was for); a test
    /// problem's values checked for count, finiteness and declared ranges. A figure out
    /// of bounds is a failed evaluation naming the bound. `Err` names an outcome that
    /// cannot be judged at all: of the wrong kind for this campaign, or a wing's figures
    /// without the design (a worker's report is then refused, not stored).
    pub fn from_outcome(
        &self,
        outcome: &Outcome,
        design: Option<&wing::model::Wing>,
    ) -> std::result::Result<Evaluation, String> {
        match (outcome, self) {
            (Outcome::Failed(reason), _) => Ok(Evaluation::failed(reason.clone())),
            (Outcome::Objectives(values), Evaluator::Test { problem, .. }) => {
                let n = problem.spec().objectives.len();
                if values.len() != n {
                    return Err(format!(
                        "{} objective values reported, the problem has {n}",
                        values.len()
                    ));
                }
                Ok(if values.iter().any(|v| !v.is_finite()) {
                    Evaluation::failed("non-finite objective value")
                } else if let Err(why) = bounds::check_ranges(values, &problem.objective_ranges()) {
                    Evaluation::failed(out_of_bounds(&why))
                } else {
                    Evaluation::plain(EngineOutcome::Evaluated {
                        objectives: values.clone(),
                        violations: Vec::new(),
                    })
                })
            }
            (Outcome::Objectives(values), Evaluator::External { problem }) => {
                Ok(match problem.check(values)? {
                    Some(reason) => Evaluation::failed(reason),
                    None => Evaluation::plain(EngineOutcome::Evaluated {
                        objectives: values.clone(),
                        violations: Vec::new(),
                    }),
                })
            }
            (Outcome::Wing(_), Evaluator::External { .. }) => {
                Err("wing figures reported for an external-problem campaign".into())
            }
            (Outcome::Wing(f), Evaluator::Wing { sim, .. }) => {
                let design = design.ok_or("wing figures without the design they are for")?;
                Ok(if !f.is_finite() {
                    Evaluation::failed("the simulation produced non-finite figures")
                } else if let Err(why) = WingBounds::of(design, sim).check(f) {
                    Evaluation::failed(out_of_bounds(&why))
                } else {
                    self.objectives_of(f)
                })
            }
            (Outcome::Objectives(_), Evaluator::Wing { .. }) => {
                Err("objectives reported for a wing campaign (expected wing figures)".into())
            }
            (Outcome::Wing(_), Evaluator::Test { .. }) => {
                Err("wing figures reported for a test-problem campaign".into())
            }
        }
    }

    /// Check an evaluation stored earlier (the evaluation cache's hit) as a fresh result
    /// would be: a test problem's objectives within their declared ranges; a wing's
    /// figures present, within `design`'s bounds, and its objectives exactly the ones
    /// its figures give. `Err` says why it must not be reused.
    pub fn check_stored(
        &self,
        e: &Evaluation,
        design: Option<&wing::model::Wing>,
    ) -> std::result::Result<(), String> {
        let EngineOutcome::Evaluated { objectives, .. } = &e.outcome else {
            return Ok(());
        };
        match self {
            Evaluator::Test { problem, .. } => {
                if objectives.len() != problem.spec().objectives.len() {
                    return Err("the stored objective count is not the problem's".into());
                }
                bounds::check_ranges(objectives, &problem.objective_ranges())
            }
            Evaluator::Wing {
                sim,
                objectives: wanted,
                ..
            } => {
                let design = design.ok_or("a stored wing evaluation without its design")?;
                let f = e.figures().ok_or("the stored evaluation lacks figures")?;
                WingBounds::of(design, sim).check_scalars(&bounds::Scalars::of(&f))?;
                let implied: Vec<u64> = wanted.iter().map(|o| o.of(&f).to_bits()).collect();
                let stored: Vec<u64> = objectives.iter().map(|v| v.to_bits()).collect();
                if implied != stored {
                    return Err("the stored objectives are not the ones its figures give".into());
                }
                Ok(())
            }
            Evaluator::External { problem } => match problem.check(objectives)? {
                Some(reason) => Err(reason),
                None => Ok(()),
            },
        }
    }

    /// The evaluation of a wing campaign's design from its simulated figures.
    fn objectives_of(&self, f: &WingFigures) -> Evaluation {
        let Evaluator::Wing {
            objectives, engine, ..
        } = self
        else {
            return Evaluation::failed("wing figures reported for a test-problem campaign");
        };
        let values: Vec<f64> = objectives.iter().map(|o| o.of(f)).collect();
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Evaluation::failed(format!(
                "the simulation produced a non-finite objective ({bad})"
            ));
        }
        Evaluation {
            outcome: EngineOutcome::Evaluated {
                objectives: values,
                violations: Vec::new(),
            },
            lift_mean_n: Some(f.mean_lift_n),
            lift_cycle_sd_n: Some(f.lift_cycle_sd_n),
            power_mean_w: Some(f.mean_power_w),
            peak_torque_nm: Some(f.peak_torque_nm),
            peak_twist_rad: Some(f.peak_twist_rad),
            diagnostics: Some(diagnostics_json(engine.name(), f)),
            wall_time_ms: 0.0,
        }
    }

    /// What a worker must compute for a genotype, or why it cannot be evaluated at all
    /// (the wing cannot be expressed: a failed evaluation without simulating).
    pub fn task(&self, genes: &[f64]) -> std::result::Result<v1::job::Task, String> {
        self.task_for(genes, None)
    }

    /// [`task`](Self::task) with the genotype's wing already expressed (by
    /// [`express`](Self::express)), so it is not expressed twice.
    pub fn task_for(
        &self,
        genes: &[f64],
        expressed: Option<&wing::model::Wing>,
    ) -> std::result::Result<v1::job::Task, String> {
        match self {
            Evaluator::Test {
                problem,
                panic_below_x0,
            } => Ok(v1::job::Task::TestProblem(v1::TestProblemTask {
                problem: problem.name().to_string(),
                x: genes.to_vec(),
                panic_below_x0: *panic_below_x0,
            })),
            Evaluator::External { problem } => Ok(v1::job::Task::External(v1::ExternalTask {
                problem: problem.name.clone(),
                x: genes.to_vec(),
            })),
            Evaluator::Wing {
                morphospace,
                engine,
                options_json,
                ..
            } => {
                let owned;
                let wing = match expressed {
                    Some(w) => w,
                    None => {
                        owned = morphospace.express(genes).map_err(|e| e.to_string())?;
                        &owned
                    }
                };
                Ok(v1::job::Task::Wing(v1::WingTask {
                    wing: Some(v1::Wing::from(wing)),
                    settings: Some(v1::SimSettings {
                        engine: engine.name().to_string(),
                        options_json: options_json.clone(),
                    }),
                }))
            }
        }
    }

    /// The evaluation a worker reported for `design` (the job's wing; `None` for a test
    /// problem), checked against this campaign as [`from_outcome`](Self::from_outcome)
    /// does. `Err` names what is wrong with the report itself (it is then refused, not
    /// stored).
    pub fn from_result(
        &self,
        r: &v1::JobResult,
        design: Option<&wing::model::Wing>,
    ) -> std::result::Result<Evaluation, String> {
        let outcome = crate::wire::decode_outcome(r.outcome.as_ref())?;
        let mut e = self.from_outcome(&outcome, design)?;
        if !(r.wall_time_ms.is_finite() && r.wall_time_ms >= 0.0) {
            return Err(format!("wall_time_ms {} is not a duration", r.wall_time_ms));
        }
        e.wall_time_ms = r.wall_time_ms;
        Ok(e)
    }
}

/// The stored diagnostics of a simulated wing: what
/// `json!({"engine": .., "cycle_lift_n": .., "diagnostics": ..})` prints (the keys in
/// the sorted order a `Value` object keeps), written straight from the parts — the
/// engine's own diagnostics are canonical text already — instead of through a tree.
fn diagnostics_json(engine: &str, f: &WingFigures) -> JsonText {
    // Serialising a `Vec<f64>` or a `&str` cannot fail; a non-finite number prints
    // `null`, as its `Value` would.
    let cycles = serde_json::to_string(&f.cycle_lift_n).expect("a Vec<f64> always serialises");
    let engine = serde_json::to_string(engine).expect("a string always serialises");
    let inner = f.diagnostics.as_ref().map_or("null", JsonText::as_str);
    let mut text = String::with_capacity(48 + cycles.len() + inner.len() + engine.len());
    text.push_str("{\"cycle_lift_n\":");
    text.push_str(&cycles);
    text.push_str(",\"diagnostics\":");
    text.push_str(inner);
    text.push_str(",\"engine\":");
    text.push_str(&engine);
    text.push('}');
    JsonText::from_canonical(text)
}

/// How the reason of a failed evaluation for a result outside its bounds begins.
pub const OUT_OF_BOUNDS: &str = "result out of bounds: ";

/// The reason a failed evaluation records for a result outside its bounds.
fn out_of_bounds(why: &str) -> String {
    format!("{OUT_OF_BOUNDS}{why}")
}

impl Evaluation {
    /// Is `other` the same result, bit for bit: the same outcome (objectives compared
    /// by their bits, a failure by being one) and the same figures? Constraint values are
    /// not compared: the store keeps none, they follow from the figures. Wall time and diagnostics are not compared: they say how it ran, not what
    /// it found. Simulations are deterministic, so two honest workers agree exactly.
    pub fn same_result(&self, other: &Evaluation) -> bool {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
        let outcome = match (&self.outcome, &other.outcome) {
            (
                EngineOutcome::Evaluated { objectives: a, .. },
                EngineOutcome::Evaluated { objectives: b, .. },
            ) => bits(a) == bits(b),
            (EngineOutcome::Failed { .. }, EngineOutcome::Failed { .. }) => true,
            _ => false,
        };
        let figure = |a: Option<f64>, b: Option<f64>| a.map(f64::to_bits) == b.map(f64::to_bits);
        outcome
            && figure(self.lift_mean_n, other.lift_mean_n)
            && figure(self.lift_cycle_sd_n, other.lift_cycle_sd_n)
            && figure(self.power_mean_w, other.power_mean_w)
            && figure(self.peak_torque_nm, other.peak_torque_nm)
            && figure(self.peak_twist_rad, other.peak_twist_rad)
    }

    /// The scalar figures of a wing's evaluation, if it has them all.
    fn figures(&self) -> Option<WingFigures> {
        Some(WingFigures {
            mean_lift_n: self.lift_mean_n?,
            lift_cycle_sd_n: self.lift_cycle_sd_n?,
            mean_power_w: self.power_mean_w?,
            peak_torque_nm: self.peak_torque_nm?,
            peak_twist_rad: self.peak_twist_rad?,
            cycle_lift_n: Vec::new(),
            diagnostics: None,
        })
    }

    /// A failed evaluation with its reason and no figures.
    pub fn failed(reason: impl Into<String>) -> Self {
        Evaluation::plain(EngineOutcome::Failed {
            reason: reason.into(),
        })
    }

    fn plain(outcome: EngineOutcome) -> Self {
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

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{Value, json};

    fn figures(cycle_lift_n: Vec<f64>, diagnostics: Option<&str>) -> WingFigures {
        WingFigures {
            mean_lift_n: 1.0,
            lift_cycle_sd_n: 0.1,
            mean_power_w: 2.0,
            peak_torque_nm: 0.3,
            peak_twist_rad: 0.4,
            cycle_lift_n,
            diagnostics: diagnostics.map(|d| JsonText::parse(d).expect("valid")),
        }
    }

    /// The text is byte for byte what the `Value` tree it replaces printed.
    #[test]
    fn diagnostics_text_is_what_the_json_tree_printed() {
        let worker = r#"{"steps":2000,"dt_s":0.001,"peak_bend_rad":0.013685842892021342,"note":"a\"b","nested":{"z":[1,2e-9],"a":-0.0}}"#;
        for f in [
            figures(
                vec![0.0014321763906421391, -0.0, 5.799289796615131e-6, 1e21],
                Some(worker),
            ),
            figures(vec![], None),
            figures(vec![f64::NAN, 3.0], Some("[]")),
        ] {
            let tree = json!({
                "engine": "chain",
                "cycle_lift_n": f.cycle_lift_n,
                "diagnostics": f.diagnostics.as_ref().map_or(Value::Null, JsonText::to_value),
            });
            assert_eq!(diagnostics_json("chain", &f).as_str(), tree.to_string());
        }
    }
}
