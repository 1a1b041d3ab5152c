//! A synchronous driver: run a [`Problem`] in-process through the ask/tell [`Engine`],
//! with per-generation hypervolume and IGD, for the CLI, the tests and the benchmarks.

use serde::Serialize;

use super::engine::{Engine, Individual};
use super::indicators::{hypervolume, igd};
use super::problems::Problem;
use super::{Config, Key, Outcome, Sense};
use crate::Result;

/// What to measure during a run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Hypervolume reference point in the problem's senses; `None` takes the problem's
    /// own ([`Problem::reference_point`]), and no hypervolume if it has none.
    pub reference_point: Option<Vec<f64>>,
    /// Compute hypervolume and IGD after every generation (otherwise only at the end).
    pub per_generation: bool,
}

/// Indicators after one completed generation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerationStats {
    /// The generation (0 = initial population).
    pub generation: u64,
    /// Evaluations so far, this generation included.
    pub evaluations: u64,
    /// Hypervolume of the feasible non-dominated set, if a reference point is known.
    pub hypervolume: Option<f64>,
    /// IGD against the problem's reference front, if it has one.
    pub igd: Option<f64>,
}

/// The outcome of [`run`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResult {
    /// The final population's feasible non-dominated set.
    pub front: Vec<Individual>,
    /// Evaluations made (population × generations, the initial population counted).
    pub evaluations: u64,
    /// Hypervolume of `front`, if a reference point is known.
    pub hypervolume: Option<f64>,
    /// IGD of `front`, if the problem has a reference front.
    pub igd: Option<f64>,
    /// Indicators per generation (only the last one unless `per_generation`).
    pub history: Vec<GenerationStats>,
}

/// Run `problem` with `config` and `seed` to the end, indicators per generation.
pub fn run(problem: &dyn Problem, config: Config, seed: u64) -> Result<RunResult> {
    run_with(
        problem,
        config,
        seed,
        &RunOptions {
            reference_point: None,
            per_generation: true,
        },
    )
}

/// [`run`] with explicit [`RunOptions`].
pub fn run_with(
    problem: &dyn Problem,
    config: Config,
    seed: u64,
    options: &RunOptions,
) -> Result<RunResult> {
    let spec = problem.spec();
    let senses = spec.objectives.clone();
    let mut engine = Engine::new(spec, config, seed)?;
    let reference = options
        .reference_point
        .clone()
        .or_else(|| problem.reference_point());
    let reference_front = problem.reference_front();
    let indicators = |engine: &Engine| -> Result<(Option<f64>, Option<f64>)> {
        let pts: Vec<Vec<f64>> = engine
            .front()
            .iter()
            .filter_map(|i| i.objectives.clone())
            .collect();
        let hv = match &reference {
            Some(r) if !pts.is_empty() => {
                let min_pts: Vec<Vec<f64>> = pts.iter().map(|p| minimised(p, &senses)).collect();
                Some(hypervolume(&min_pts, &minimised(r, &senses))?)
            }
            Some(_) => Some(0.0),
            None => None,
        };
        let d = match &reference_front {
            Some(f) if !pts.is_empty() => Some(igd(&pts, f)?),
            _ => None,
        };
        Ok((hv, d))
    };
    let mut history = Vec::new();
    while !engine.is_finished() {
        // Evaluate the generation from the borrowed genotypes, then tell (no copy of the
        // batch as `ask` would make).
        let generation = engine.generation();
        let outcomes: Vec<Outcome> = engine
            .batch_genes()
            .iter()
            .map(|genes| problem.evaluate(genes))
            .collect();
        for (i, outcome) in outcomes.into_iter().enumerate() {
            engine.tell(Key::new(generation, i as u32), outcome)?;
        }
        if options.per_generation || engine.is_finished() {
            let (hv, d) = indicators(&engine)?;
            history.push(GenerationStats {
                generation,
                evaluations: engine.evaluations(),
                hypervolume: hv,
                igd: d,
            });
        }
    }
    let (hypervolume, igd) = indicators(&engine)?;
    Ok(RunResult {
        front: engine.front().into_iter().cloned().collect(),
        evaluations: engine.evaluations(),
        hypervolume,
        igd,
        history,
    })
}

fn minimised(p: &[f64], senses: &[Sense]) -> Vec<f64> {
    p.iter()
        .zip(senses)
        .map(|(v, s)| match s {
            Sense::Minimize => *v,
            Sense::Maximize => -*v,
        })
        .collect()
}
