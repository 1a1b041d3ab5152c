//! The problem interface and the built-in test problems (ZDT1-4, 6; DTLZ2), which run
//! through the same engine as the wing campaign, with no wing involved.
//!
//! Definitions as in Zitzler, Deb & Thiele 2000 and Deb et al. 2002 (DTLZ), with pymoo's
//! sizes: ZDT1-3 have 30 variables, ZDT4 and ZDT6 have 10, DTLZ2 has 12 variables and
//! 3 objectives. All objectives are minimised. Each comes with its analytic Pareto
//! front, sampled, for IGD, and the reference point 1.1 in every objective for
//! hypervolume.

use super::sort::non_dominated_ranks;
use super::{Outcome, ProblemSpec, Sense, VarSpec};
use std::f64::consts::PI;

/// Something the engine can optimise in-process.
pub trait Problem {
    /// Variables, objectives and constraint count.
    fn spec(&self) -> ProblemSpec;
    /// Evaluate one genotype (its length is `spec().vars.len()`).
    fn evaluate(&self, genes: &[f64]) -> Outcome;
    /// Points of the true Pareto front in the problem's senses, if known (for IGD).
    fn reference_front(&self) -> Option<Vec<Vec<f64>>> {
        None
    }
    /// The hypervolume reference point in the problem's senses, if there is a usual one.
    fn reference_point(&self) -> Option<Vec<f64>> {
        None
    }
}

pub use crate::test_problems::TestProblem;

impl Problem for TestProblem {
    fn spec(&self) -> ProblemSpec {
        let vars = (0..self.n_vars())
            .map(|i| {
                let (lo, hi) = self.bounds(i);
                VarSpec {
                    lo,
                    hi,
                    integer: false,
                }
            })
            .collect();
        ProblemSpec {
            vars,
            objectives: vec![Sense::Minimize; self.n_objs()],
            constraints: 0,
        }
    }

    fn evaluate(&self, genes: &[f64]) -> Outcome {
        Outcome::Evaluated {
            objectives: self.objectives(genes),
            violations: Vec::new(),
        }
    }

    fn reference_front(&self) -> Option<Vec<Vec<f64>>> {
        const N: usize = 500;
        let line = |lo: f64, hi: f64, h: &dyn Fn(f64) -> f64| -> Vec<Vec<f64>> {
            (0..N)
                .map(|i| {
                    let f1 = lo + (hi - lo) * i as f64 / (N - 1) as f64;
                    vec![f1, h(f1)]
                })
                .collect()
        };
        Some(match self {
            TestProblem::Zdt1 | TestProblem::Zdt4 => line(0.0, 1.0, &|f| 1.0 - f.sqrt()),
            TestProblem::Zdt2 => line(0.0, 1.0, &|f| 1.0 - f * f),
            TestProblem::Zdt6 => line(0.280_775_319_1, 1.0, &|f| 1.0 - f * f),
            TestProblem::Zdt3 => {
                // The g = 1 curve, sampled densely and kept where it is non-dominated
                // (five pieces).
                let dense: Vec<Vec<f64>> = (0..20 * N)
                    .map(|i| {
                        let f = i as f64 / (20 * N - 1) as f64;
                        vec![f, 1.0 - f.sqrt() - f * (10.0 * PI * f).sin()]
                    })
                    .collect();
                let flat: Vec<f64> = dense.iter().flatten().copied().collect();
                let ranks = non_dominated_ranks(&flat, 2);
                dense
                    .into_iter()
                    .zip(ranks)
                    .filter(|(_, r)| *r == 0)
                    .map(|(p, _)| p)
                    .collect()
            }
            TestProblem::Dtlz2 => {
                // Das-Dennis directions (20 partitions, 231 points) projected on the sphere.
                let p = 20;
                let mut pts = Vec::new();
                for i in 0..=p {
                    for j in 0..=p - i {
                        let w = [i as f64, j as f64, (p - i - j) as f64];
                        let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt();
                        pts.push(w.iter().map(|v| v / norm).collect());
                    }
                }
                pts
            }
        })
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![1.1; self.n_objs()])
    }
}

// The problems' definitions are tested where they live, in `crate::test_problems`.
