//! # NSGA-II: the search engine of every campaign
//!
//! NSGA-II as in Deb et al. 2002 (fast non-dominated sorting, crowding distance,
//! constrained domination, binary tournament, SBX and polynomial mutation), behind an
//! ask/tell interface by generation so the scheduler can fan a generation out to a farm
//! of workers, and a campaign can stop and resume from a stored [`EngineState`]. No I/O.
//!
//! # Layout
//! | module | what it is for |
//! | --- | --- |
//! | [`engine`] | [`Engine`]: ask/tell, environmental selection, failed evaluations, resumable state |
//! | [`config`] | [`Config`]: settings with pymoo 0.6.2's defaults, validation |
//! | [`operators`] | SBX, polynomial mutation, integer repair, binary tournament |
//! | [`sort`] | non-dominated sorting (O(N log N) sweeps for 2 and 3 objectives) |
//! | [`crowding`] | crowding distance |
//! | [`indicators`] | exact hypervolume (2-3 objectives), IGD |
//! | [`problems`] | the [`Problem`] trait and the built-in test problems ZDT1-4, 6, DTLZ2 |
//! | [`driver`] | [`run`]: a synchronous in-process loop with per-generation indicators |
//! | [`rng`] | random streams derived from (seed, generation) |
//!
//! # Choices beyond pymoo's NSGA-II (both within Deb's algorithm)
//! - Mating selection compares feasible candidates by rank, then crowding: Deb et al.
//!   2002's crowded-comparison operator (pymoo compares by domination instead;
//!   [`Config::tournament`] selects either).
//! - The last front that does not fit is truncated one member at a time, updating the
//!   neighbours' crowding distances after each removal (pymoo's `pcd`), instead of in one
//!   shot; see [`crowding::truncate_by_crowding`].
//!
//! # Conventions
//! - Objectives are reported in their own [`Sense`]; the engine minimises `-f` for a
//!   maximised `f` internally.
//! - Integer genes ([`VarSpec::integer`]) are varied in the continuous relaxation and
//!   rounded right after variation (rounding repair), so every genotype the engine hands
//!   out, stores and evaluates holds integers there.
//! - Constraint violations follow pymoo: a value `g ≤ 0` is satisfied, the total
//!   violation is the sum of the positive parts.

use serde::{Deserialize, Serialize};

pub mod config;
pub mod crowding;
pub mod driver;
pub mod engine;
mod error;
pub mod indicators;
pub mod operators;
pub mod problems;
pub mod rng;
pub mod sort;
mod test_problems;

pub use config::Config;
pub use driver::{GenerationStats, RunOptions, RunResult, run, run_with};
pub use engine::{Batch, Engine, EngineState, FAILED_VIOLATION, Individual, Told};
pub use error::{Error, Result};
pub use problems::{Problem, TestProblem};

/// One decision variable: its bounds and whether it takes integer values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VarSpec {
    /// Lower bound (inclusive).
    pub lo: f64,
    /// Upper bound (inclusive), ≥ `lo`.
    pub hi: f64,
    /// Integer gene (e.g. the blade count): only integers in `[lo, hi]` are produced.
    pub integer: bool,
}

/// Whether an objective is to be minimised or maximised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sense {
    /// Smaller is better.
    Minimize,
    /// Larger is better (e.g. mean lift).
    Maximize,
}

/// What the engine needs to know about a problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemSpec {
    /// The decision variables, in genotype order.
    pub vars: Vec<VarSpec>,
    /// The objectives, in the order outcomes report them.
    pub objectives: Vec<Sense>,
    /// Number of constraint values each outcome reports (`g ≤ 0` satisfied).
    pub constraints: usize,
}

impl ProblemSpec {
    /// Check bounds (finite, `lo ≤ hi`, an integer in range for integer genes) and that
    /// there are variables and objectives.
    pub fn validate(&self) -> Result<()> {
        if self.vars.is_empty() {
            return Err(Error::invalid("vars", "needs at least one variable"));
        }
        if self.objectives.is_empty() {
            return Err(Error::invalid("objectives", "needs at least one objective"));
        }
        for (i, v) in self.vars.iter().enumerate() {
            if !(v.lo.is_finite() && v.hi.is_finite() && v.lo <= v.hi) {
                return Err(Error::invalid(
                    format!("vars[{i}]"),
                    format!(
                        "bounds must be finite with lo <= hi, got [{}, {}]",
                        v.lo, v.hi
                    ),
                ));
            }
            if v.integer && v.lo.ceil() > v.hi.floor() {
                return Err(Error::invalid(
                    format!("vars[{i}]"),
                    format!("integer gene needs an integer in [{}, {}]", v.lo, v.hi),
                ));
            }
        }
        Ok(())
    }
}

/// The key of one evaluation: its generation and its index in that generation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Key {
    /// The generation (0 = initial population).
    pub generation: u64,
    /// Index within the generation, `0..population_size`.
    pub index: u32,
}

impl Key {
    /// The key `(generation, index)`.
    pub fn new(generation: u64, index: u32) -> Key {
        Key { generation, index }
    }
}

/// The result of evaluating one design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The design was evaluated.
    Evaluated {
        /// One value per objective, in the problem's senses.
        objectives: Vec<f64>,
        /// One value per constraint, `≤ 0` satisfied (empty for unconstrained problems).
        violations: Vec<f64>,
    },
    /// The evaluation failed (e.g. the simulator crashed): treated as infeasible with
    /// violation [`FAILED_VIOLATION`], see [`engine`].
    Failed {
        /// Why, for the log.
        reason: String,
    },
}
