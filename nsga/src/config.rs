//! NSGA-II settings: a serde value with pymoo 0.6.2's defaults, validated once.

use serde::{Deserialize, Serialize};

use super::operators::{PmParams, SbxParams, TournamentKind};
use crate::{Error, Result};

/// NSGA-II settings. Every field's default is pymoo 0.6.2's `NSGA2()` default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Population size N (also the number of offspring per generation), ≥ 4.
    /// Default: 100.
    pub population_size: usize,
    /// Number of generations, counting the initial population as generation 0, so a
    /// run evaluates `population_size * generations` designs; ≥ 1. Default: 250.
    pub generations: u64,
    /// How feasible candidates are compared in the binary tournament before crowding:
    /// `rank` (Deb et al. 2002) or `dominance` (pymoo). Default: `rank`.
    pub tournament: TournamentKind,
    /// Probability that a mating applies SBX at all, in [0, 1]. Default: 0.9.
    pub crossover_probability: f64,
    /// SBX distribution index η_c, > 0 (larger: children nearer their parents).
    /// Default: 15.
    pub crossover_eta: f64,
    /// Per-variable SBX probability, in [0, 1]. Default: 0.5.
    pub crossover_var_probability: f64,
    /// Per-variable probability of swapping the two children's values, in [0, 1].
    /// Default: 0.5.
    pub crossover_swap_probability: f64,
    /// Probability that an offspring is mutated at all, in [0, 1]. Default: 0.9.
    pub mutation_probability: f64,
    /// PM distribution index η_m, > 0 (larger: smaller steps). Default: 20.
    pub mutation_eta: f64,
    /// Per-variable PM probability in [0, 1]; `None` means `min(0.5, 1/n)` for n
    /// variables. Default: `None`.
    pub mutation_var_probability: Option<f64>,
    /// Regenerate offspring identical to a population member or to another offspring
    /// (up to 100 rounds per generation), as pymoo does. Default: true.
    pub eliminate_duplicates: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            population_size: 100,
            generations: 250,
            tournament: TournamentKind::Rank,
            crossover_probability: 0.9,
            crossover_eta: 15.0,
            crossover_var_probability: 0.5,
            crossover_swap_probability: 0.5,
            mutation_probability: 0.9,
            mutation_eta: 20.0,
            mutation_var_probability: None,
            eliminate_duplicates: true,
        }
    }
}

fn probability(field: &str, p: f64) -> Result<()> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(Error::invalid(field, format!("must be in [0, 1], got {p}")))
    }
}

fn eta(field: &str, e: f64) -> Result<()> {
    if e.is_finite() && e > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("must be finite and > 0, got {e}"),
        ))
    }
}

impl Config {
    /// Check every field's range; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if self.population_size < 4 {
            return Err(Error::invalid(
                "population_size",
                format!("must be at least 4, got {}", self.population_size),
            ));
        }
        if self.population_size > 1_000_000 {
            return Err(Error::invalid(
                "population_size",
                format!("must be at most 1000000, got {}", self.population_size),
            ));
        }
        if self.generations == 0 {
            return Err(Error::invalid("generations", "must be at least 1, got 0"));
        }
        probability("crossover_probability", self.crossover_probability)?;
        eta("crossover_eta", self.crossover_eta)?;
        probability("crossover_var_probability", self.crossover_var_probability)?;
        probability(
            "crossover_swap_probability",
            self.crossover_swap_probability,
        )?;
        probability("mutation_probability", self.mutation_probability)?;
        eta("mutation_eta", self.mutation_eta)?;
        if let Some(p) = self.mutation_var_probability {
            probability("mutation_var_probability", p)?;
        }
        Ok(())
    }

    /// The SBX parameters.
    pub fn sbx(&self) -> SbxParams {
        SbxParams {
            probability: self.crossover_probability,
            eta: self.crossover_eta,
            var_probability: self.crossover_var_probability,
            swap_probability: self.crossover_swap_probability,
        }
    }

    /// The PM parameters for a problem with `n_vars` variables.
    pub fn pm(&self, n_vars: usize) -> PmParams {
        PmParams {
            probability: self.mutation_probability,
            eta: self.mutation_eta,
            var_probability: self
                .mutation_var_probability
                .unwrap_or_else(|| (1.0 / n_vars.max(1) as f64).min(0.5)),
        }
    }
}
