//! The built-in test problems (ZDT1-4, ZDT6; DTLZ2): cheap analytic functions that run
//! through the same farm path as a wing campaign, so the farm itself can be measured
//! and tested without physics.
//!
//! Definitions as in Zitzler, Deb & Thiele 2000 (ZDT) and Deb et al. 2002 (DTLZ), with
//! pymoo's sizes: ZDT1-3 have 30 variables, ZDT4 and ZDT6 have 10, DTLZ2 has 12 variables
//! and 3 objectives. All objectives are minimised.
//!
//! This module holds the functions; [`crate::problems`] adds the engine's view (spec,
//! sampled reference front, hypervolume reference point).

use std::f64::consts::PI;
use std::str::FromStr;

use crate::Error;

/// The built-in test problems.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TestProblem {
    /// ZDT1: convex front f2 = 1 − √f1, 30 variables.
    Zdt1,
    /// ZDT2: concave front f2 = 1 − f1², 30 variables.
    Zdt2,
    /// ZDT3: disconnected front, 30 variables.
    Zdt3,
    /// ZDT4: ZDT1's front behind 21⁹ local fronts (Rastrigin), 10 variables.
    Zdt4,
    /// ZDT6: non-uniform, concave front, 10 variables.
    Zdt6,
    /// DTLZ2: the unit-sphere octant, 12 variables, 3 objectives.
    Dtlz2,
}

impl TestProblem {
    /// Every built-in problem.
    pub const ALL: [TestProblem; 6] = [
        TestProblem::Zdt1,
        TestProblem::Zdt2,
        TestProblem::Zdt3,
        TestProblem::Zdt4,
        TestProblem::Zdt6,
        TestProblem::Dtlz2,
    ];

    /// The lower-case name used on the command line, in configs and on the wire.
    pub fn name(self) -> &'static str {
        match self {
            TestProblem::Zdt1 => "zdt1",
            TestProblem::Zdt2 => "zdt2",
            TestProblem::Zdt3 => "zdt3",
            TestProblem::Zdt4 => "zdt4",
            TestProblem::Zdt6 => "zdt6",
            TestProblem::Dtlz2 => "dtlz2",
        }
    }

    /// Number of decision variables.
    pub fn n_vars(self) -> usize {
        match self {
            TestProblem::Zdt1 | TestProblem::Zdt2 | TestProblem::Zdt3 => 30,
            TestProblem::Zdt4 | TestProblem::Zdt6 => 10,
            TestProblem::Dtlz2 => 12,
        }
    }

    /// Number of objectives (all minimised).
    pub fn n_objs(self) -> usize {
        if self == TestProblem::Dtlz2 { 3 } else { 2 }
    }

    /// Bounds `(lo, hi)` of variable `i` (inclusive): [0, 1], except ZDT4's
    /// variables 1.. which are in [−5, 5].
    pub fn bounds(self, i: usize) -> (f64, f64) {
        if self == TestProblem::Zdt4 && i > 0 {
            (-5.0, 5.0)
        } else {
            (0.0, 1.0)
        }
    }

    /// The declared range `(lo, hi)` of each objective over the whole decision space:
    /// what any correct evaluation of any point within [`bounds`](Self::bounds) gives,
    /// so a reported value outside it is wrong, not a design. Derived from the
    /// definitions: ZDT's f1 ∈ [0, 1] and g ∈ [1, 10] (ZDT4: g ∈ [1, 1 + 9·35]), with
    /// h ∈ [0, 1] (ZDT3: h ∈ [−1, 1], since √r ≥ r on [0, 1]); DTLZ2's
    /// fᵢ ∈ [0, 1 + g] with g ≤ 10 · 0.5².
    pub fn objective_ranges(self) -> Vec<(f64, f64)> {
        match self {
            TestProblem::Zdt1 | TestProblem::Zdt2 | TestProblem::Zdt6 => {
                vec![(0.0, 1.0), (0.0, 10.0)]
            }
            TestProblem::Zdt3 => vec![(0.0, 1.0), (-10.0, 10.0)],
            TestProblem::Zdt4 => vec![(0.0, 1.0), (0.0, 1.0 + 9.0 * 35.0)],
            TestProblem::Dtlz2 => vec![(0.0, 3.5); 3],
        }
    }

    /// The simulator-version string a campaign of this problem carries
    /// (`test-problem/<name>`), which a job's `sim_version` must equal.
    pub fn sim_version(self) -> String {
        format!("test-problem/{}", self.name())
    }

    /// The objective vector of `x`, checked: `x` must have [`n_vars`](Self::n_vars)
    /// finite entries, else [`Error::Invalid`] naming the problem of the input.
    pub fn try_objectives(self, x: &[f64]) -> Result<Vec<f64>, Error> {
        if x.len() != self.n_vars() {
            return Err(Error::invalid(
                "x",
                format!(
                    "{} takes {} variables, got {}",
                    self.name(),
                    self.n_vars(),
                    x.len()
                ),
            ));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                format!("x[{i}]"),
                format!("{} is not a finite number", x[i]),
            ));
        }
        Ok(self.objectives(x))
    }

    /// The objective vector of `x` (no allocation beyond the result). `x` must have
    /// [`n_vars`](Self::n_vars) entries (at least 3); a shorter `x` panics: use
    /// [`try_objectives`](Self::try_objectives) on untrusted input.
    pub fn objectives(self, x: &[f64]) -> Vec<f64> {
        let n = x.len() as f64;
        let tail = || x[1..].iter();
        match self {
            TestProblem::Zdt1 | TestProblem::Zdt2 | TestProblem::Zdt3 => {
                let f1 = x[0];
                let g = 1.0 + 9.0 / (n - 1.0) * tail().sum::<f64>();
                let r = f1 / g;
                let h = match self {
                    TestProblem::Zdt1 => 1.0 - r.sqrt(),
                    TestProblem::Zdt2 => 1.0 - r * r,
                    _ => 1.0 - r.sqrt() - r * (10.0 * PI * f1).sin(),
                };
                vec![f1, g * h]
            }
            TestProblem::Zdt4 => {
                let f1 = x[0];
                let g = 1.0
                    + 10.0 * (n - 1.0)
                    + tail()
                        .map(|v| v * v - 10.0 * (4.0 * PI * v).cos())
                        .sum::<f64>();
                vec![f1, g * (1.0 - (f1 / g).sqrt())]
            }
            TestProblem::Zdt6 => {
                let f1 = 1.0 - (-4.0 * x[0]).exp() * (6.0 * PI * x[0]).sin().powi(6);
                let g = 1.0 + 9.0 * (tail().sum::<f64>() / (n - 1.0)).powf(0.25);
                let r = f1 / g;
                vec![f1, g * (1.0 - r * r)]
            }
            TestProblem::Dtlz2 => {
                let g: f64 = x[2..].iter().map(|v| (v - 0.5) * (v - 0.5)).sum();
                let (a, b) = (x[0] * PI / 2.0, x[1] * PI / 2.0);
                vec![
                    (1.0 + g) * a.cos() * b.cos(),
                    (1.0 + g) * a.cos() * b.sin(),
                    (1.0 + g) * a.sin(),
                ]
            }
        }
    }
}

impl FromStr for TestProblem {
    type Err = Error;

    /// Case-insensitive name; an unknown name is [`Error::Invalid`] on `problem`,
    /// listing the known ones.
    fn from_str(s: &str) -> Result<Self, Error> {
        TestProblem::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                let names: Vec<&str> = TestProblem::ALL.iter().map(|p| p.name()).collect();
                Error::invalid(
                    "problem",
                    format!(
                        "unknown problem {s:?}; expected one of {}",
                        names.join(", ")
                    ),
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random points, the corners and the centre of each decision space evaluate
    /// inside the declared objective ranges.
    #[test]
    fn every_point_evaluates_within_the_declared_ranges() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for p in TestProblem::ALL {
            let ranges = p.objective_ranges();
            assert_eq!(ranges.len(), p.n_objs(), "{}", p.name());
            let n = p.n_vars();
            let at = |t: &dyn Fn(usize) -> f64| -> Vec<f64> {
                (0..n)
                    .map(|i| {
                        let (lo, hi) = p.bounds(i);
                        lo + t(i) * (hi - lo)
                    })
                    .collect()
            };
            let mut points = vec![at(&|_| 0.0), at(&|_| 1.0), at(&|_| 0.5)];
            for _ in 0..2000 {
                let u: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
                points.push(at(&|i| u[i]));
            }
            for x in &points {
                for (f, (lo, hi)) in p.objectives(x).iter().zip(&ranges) {
                    assert!(lo <= f && f <= hi, "{}: {f} outside [{lo}, {hi}]", p.name());
                }
            }
        }
    }

    #[test]
    fn optimal_points_lie_on_the_analytic_fronts() {
        // ZDT1: x = (a, 0, ..., 0) gives (a, 1 - sqrt a).
        let mut x = vec![0.0; 30];
        x[0] = 0.25;
        assert_eq!(TestProblem::Zdt1.objectives(&x), vec![0.25, 0.5]);
        // ZDT4: the optimum has x_i = 0 for i > 0 (g = 1).
        let mut x = vec![0.0; 10];
        x[0] = 0.64;
        let f = TestProblem::Zdt4.objectives(&x);
        assert!((f[1] - 0.2).abs() < 1e-12);
        // DTLZ2: x_i = 0.5 for i >= 2 puts the point on the unit sphere.
        let mut x = vec![0.5; 12];
        x[0] = 0.3;
        x[1] = 0.8;
        let f = TestProblem::Dtlz2.objectives(&x);
        assert!((f.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn names_round_trip_and_unknown_is_an_error() {
        for p in TestProblem::ALL {
            assert_eq!(p.name().parse::<TestProblem>().unwrap(), p);
            assert_eq!(p.name().to_uppercase().parse::<TestProblem>().unwrap(), p);
        }
        let e = "zdt5".parse::<TestProblem>().unwrap_err().to_string();
        assert!(e.contains("zdt5") && e.contains("dtlz2"), "{e}");
    }

    #[test]
    fn checked_objectives_refuse_bad_input() {
        assert!(TestProblem::Zdt1.try_objectives(&[0.5; 29]).is_err());
        assert!(TestProblem::Zdt1.try_objectives(&[]).is_err());
        let mut x = vec![0.5; 30];
        x[3] = f64::NAN;
        let e = TestProblem::Zdt1
            .try_objectives(&x)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x[3]"), "{e}");
        x[3] = 0.5;
        assert_eq!(
            TestProblem::Zdt1.try_objectives(&x).unwrap(),
            TestProblem::Zdt1.objectives(&x)
        );
        assert_eq!(TestProblem::Zdt4.bounds(0), (0.0, 1.0));
        assert_eq!(TestProblem::Zdt4.bounds(3), (-5.0, 5.0));
    }
}
