//! Variation and mating selection: simulated binary crossover (SBX), polynomial mutation
//! (PM), the binary tournament, and the integer repair.
//!
//! SBX and PM follow pymoo 0.6.2 in their semantics, so quality compares like with like;
//! the tournament is Deb et al. 2002's by default (pymoo's is an option):
//! - **SBX** (Deb & Agrawal 1995, bounded form): with probability `probability` a mating
//!   recombines; then each variable recombines with probability `var_probability` (pymoo:
//!   0.5), unless the parents are within 1e-14 of each other there; the two children are
//!   swapped per variable with probability `swap_probability` (pymoo: 0.5). Larger `eta`
//!   puts children closer to their parents.
//! - **PM** (Deb & Goyal 1996, bounded form): an individual is mutated with probability
//!   `probability` (pymoo: 0.9), then each variable with probability `var_probability`
//!   (pymoo: 1/n). Larger `eta` gives smaller steps.
//! - **Binary tournament**: the smaller violation wins if either is infeasible; then
//!   the lower rank ([`TournamentKind::Rank`], Deb 2002, the default) or domination
//!   ([`TournamentKind::Dominance`], pymoo); then the larger crowding distance.
//! - Results are clamped into the bounds; integer genes are then rounded to the nearest
//!   integer (pymoo-style rounding repair: variation acts on the continuous relaxation,
//!   the stored and evaluated gene is an integer). Every integer in `[lo, hi]` is
//!   reachable (the end values from half-width intervals).

use rand::{Rng, RngExt};

use super::VarSpec;

/// SBX parameters (see the module docs; defaults in [`super::Config`]).
#[derive(Debug, Clone, Copy)]
pub struct SbxParams {
    /// Probability that a mating recombines at all.
    pub probability: f64,
    /// Distribution index η (> 0).
    pub eta: f64,
    /// Per-variable recombination probability.
    pub var_probability: f64,
    /// Per-variable probability of swapping the two children's values.
    pub swap_probability: f64,
}

/// PM parameters (see the module docs; defaults in [`super::Config`]).
#[derive(Debug, Clone, Copy)]
pub struct PmParams {
    /// Probability that an individual is mutated at all.
    pub probability: f64,
    /// Distribution index η (> 0).
    pub eta: f64,
    /// Per-variable mutation probability.
    pub var_probability: f64,
}

fn uniform<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    rng.random::<f64>()
}

/// The two powers SBX and PM take for a fixed distribution index η: `x^(η+1)` and
/// `x^(1/(η+1))`, prepared once per operator call instead of once per variable.
///
/// The defaults (SBX η = 15, PM η = 20) make `η+1` an integer, and SBX's 16 a power of
/// two, so the general `powf` (the costliest call of a cheap problem's run) is replaced
/// where an exact identity allows it:
/// - `x^(η+1)` with an integer `n = η+1 ≤ 64` is binary exponentiation (at most 11
///   multiplications; each squaring doubles the relative error, so it stays within
///   about `n` ulp: 16 ulp at SBX's 16, 1.4e-14 relative at 64);
/// - `x^(1/(η+1))` with `η+1 = 2^s`, `s ≤ 6`, is `s` nested square roots (each correctly
///   rounded, so within an ulp or two);
/// - anything else is `powf`, as before.
///
/// The values are those of the same formulas (Deb & Agrawal 1995; Deb & Goyal 1996), only
/// rounded differently in the last bits, so a run's results change bit-wise but not in
/// distribution. Negative or NaN inputs behave as with `powf` for an integer exponent
/// (`(-x)^n` keeps its sign by parity; a root of a negative number is NaN).
#[derive(Debug, Clone, Copy)]
struct PowerLaw {
    /// `η + 1`.
    exponent: f64,
    /// `1 / (η + 1)`.
    inverse: f64,
    /// `η + 1` when it is an integer in `1..=64`.
    integer: Option<u32>,
    /// `s` when `η + 1 = 2^s` with `1 ≤ s ≤ 6`.
    sqrt_steps: Option<u32>,
}

impl PowerLaw {
    fn new(eta: f64) -> PowerLaw {
        let exponent = eta + 1.0;
        let integer = (exponent.fract() == 0.0 && (1.0..=64.0).contains(&exponent))
            .then_some(exponent as u32);
        let sqrt_steps = integer
            .filter(|n| n.is_power_of_two() && *n >= 2)
            .map(u32::trailing_zeros);
        PowerLaw {
            exponent,
            inverse: 1.0 / exponent,
            integer,
            sqrt_steps,
        }
    }

    /// `x^(η+1)`.
    #[inline]
    fn pow(&self, x: f64) -> f64 {
        match self.integer {
            Some(n) => powu(x, n),
            None => x.powf(self.exponent),
        }
    }

    /// `(a^(1/(η+1)), b^(1/(η+1)))`, the two square-root chains interleaved so they
    /// overlap in the pipeline (SBX needs one root per child).
    #[inline]
    fn root2(&self, a: f64, b: f64) -> (f64, f64) {
        match self.sqrt_steps {
            Some(s) => {
                let (mut a, mut b) = (a, b);
                for _ in 0..s {
                    a = a.sqrt();
                    b = b.sqrt();
                }
                (a, b)
            }
            None => (a.powf(self.inverse), b.powf(self.inverse)),
        }
    }

    /// `x^(1/(η+1))`.
    #[inline]
    fn root(&self, x: f64) -> f64 {
        match self.sqrt_steps {
            Some(s) => {
                let mut y = x;
                for _ in 0..s {
                    y = y.sqrt();
                }
                y
            }
            None => x.powf(self.inverse),
        }
    }
}

/// `x^n` by binary exponentiation (square-and-multiply, least significant bit first):
/// written out rather than `f64::powi`, whose precision the standard library leaves to
/// the platform, so a run is the same function of its seed everywhere.
#[inline]
fn powu(x: f64, mut n: u32) -> f64 {
    let mut base = x;
    let mut acc = 1.0;
    while n > 0 {
        if n & 1 == 1 {
            acc *= base;
        }
        n >>= 1;
        if n > 0 {
            base *= base;
        }
    }
    acc
}

/// What bounded SBX raises to the power `1/(η+1)` to get the spread factor βq of the
/// child on the side whose bound gives `beta` (`beta ≥ 1`):
/// `u·α` if `u ≤ 1/α`, else `1/(2 − u·α)`, with `α = 2 − beta^-(η+1)`.
#[inline]
fn betaq_base(beta: f64, law: &PowerLaw, u: f64) -> f64 {
    // beta^-(η+1) as 1 / beta^(η+1): beta ≥ 1, so an overflow gives 0, the right limit.
    let alpha = 2.0 - 1.0 / law.pow(beta);
    // `u <= 1/alpha` tested as `u·α <= 1` (α ∈ [1, 2), so the same test, one division
    // fewer).
    let ua = u * alpha;
    if ua <= 1.0 { ua } else { 1.0 / (2.0 - ua) }
}

/// Simulated binary crossover of two parents; returns two children inside the bounds
/// (integer genes rounded).
pub fn sbx<R: Rng + ?Sized>(
    p1: &[f64],
    p2: &[f64],
    vars: &[VarSpec],
    params: &SbxParams,
    rng: &mut R,
) -> (Vec<f64>, Vec<f64>) {
    let mut c1 = p1.to_vec();
    let mut c2 = p2.to_vec();
    let law = PowerLaw::new(params.eta);
    if uniform(rng) < params.probability {
        for (j, v) in vars.iter().enumerate() {
            if uniform(rng) >= params.var_probability {
                continue;
            }
            let (x1, x2) = (p1[j], p2[j]);
            if (x1 - x2).abs() <= 1e-14 || v.lo == v.hi {
                continue;
            }
            let (y1, y2) = if x1 < x2 { (x1, x2) } else { (x2, x1) };
            let delta = y2 - y1;
            let u = uniform(rng);
            let b1 = 1.0 + 2.0 * (y1 - v.lo) / delta;
            let b2 = 1.0 + 2.0 * (v.hi - y2) / delta;
            let (q1, q2) = law.root2(betaq_base(b1, &law, u), betaq_base(b2, &law, u));
            let lo_child = 0.5 * ((y1 + y2) - q1 * delta);
            let hi_child = 0.5 * ((y1 + y2) + q2 * delta);
            let (mut a, mut b) = if x1 < x2 {
                (lo_child, hi_child)
            } else {
                (hi_child, lo_child)
            };
            if uniform(rng) < params.swap_probability {
                std::mem::swap(&mut a, &mut b);
            }
            c1[j] = a;
            c2[j] = b;
        }
    }
    repair(&mut c1, vars);
    repair(&mut c2, vars);
    (c1, c2)
}

/// Polynomial mutation in place. Each mutated gene is then clamped into its bounds and,
/// if integer, rounded ([`repair`] of that gene); genes left alone are left as given (the
/// engine passes SBX's children, already repaired).
pub fn polynomial_mutation<R: Rng + ?Sized>(
    x: &mut [f64],
    vars: &[VarSpec],
    params: &PmParams,
    rng: &mut R,
) {
    if uniform(rng) > params.probability {
        return;
    }
    let law = PowerLaw::new(params.eta);
    for (j, v) in vars.iter().enumerate() {
        if uniform(rng) >= params.var_probability || v.lo == v.hi {
            continue;
        }
        let width = v.hi - v.lo;
        let y = x[j];
        let d1 = (y - v.lo) / width;
        let d2 = (v.hi - y) / width;
        let u = uniform(rng);
        let dq = if u <= 0.5 {
            let val = 2.0 * u + (1.0 - 2.0 * u) * law.pow(1.0 - d1);
            law.root(val) - 1.0
        } else {
            let val = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * law.pow(1.0 - d2);
            1.0 - law.root(val)
        };
        x[j] = repair_one(y + dq * width, v);
    }
}

/// Clamp every gene into its bounds and round integer genes (half away from zero, then
/// clamped again so a rounded end value never leaves the range).
pub fn repair(x: &mut [f64], vars: &[VarSpec]) {
    for (g, v) in x.iter_mut().zip(vars) {
        *g = repair_one(*g, v);
    }
}

/// [`repair`] of one gene: NaN goes to the lower bound.
#[inline]
fn repair_one(g: f64, v: &VarSpec) -> f64 {
    let mut y = if g.is_nan() {
        v.lo
    } else {
        g.clamp(v.lo, v.hi)
    };
    if v.integer {
        y = y.round().clamp(v.lo.ceil(), v.hi.floor());
    }
    y
}

/// A uniformly random genotype (integer genes uniform over their integers).
pub fn sample<R: Rng + ?Sized>(vars: &[VarSpec], rng: &mut R) -> Vec<f64> {
    vars.iter()
        .map(|v| {
            if v.integer {
                let lo = v.lo.ceil() as i64;
                let hi = v.hi.floor() as i64;
                rng.random_range(lo..=hi) as f64
            } else {
                v.lo + uniform(rng) * (v.hi - v.lo)
            }
        })
        .collect()
}

/// What the binary tournament needs to know about a candidate.
#[derive(Debug, Clone, Copy)]
pub struct Contender<'a> {
    /// Minimised objectives (ignored when infeasible).
    pub objectives: &'a [f64],
    /// Total constraint violation (≤ 0 is feasible).
    pub violation: f64,
    /// Crowding distance in its front.
    pub crowding: f64,
    /// Non-dominated rank in the population (0 = first front).
    pub rank: u32,
}

/// How a binary tournament between two feasible candidates is decided before crowding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TournamentKind {
    /// Deb et al. 2002's crowded-comparison operator: lower rank wins, then crowding.
    #[default]
    Rank,
    /// pymoo's `comp_by_dom_and_crowding`: a dominating candidate wins, then crowding.
    Dominance,
}

/// The NSGA-II binary tournament: if either is infeasible the smaller violation wins;
/// otherwise the lower rank ([`TournamentKind::Rank`]) or a dominating candidate
/// ([`TournamentKind::Dominance`]) wins; otherwise the larger crowding distance;
/// remaining ties are broken at random. Returns `true` if `a` wins.
pub fn tournament_a_wins<R: Rng + ?Sized>(
    a: &Contender,
    b: &Contender,
    kind: TournamentKind,
    rng: &mut R,
) -> bool {
    use super::sort::dominates;
    if a.violation > 0.0 || b.violation > 0.0 {
        if a.violation != b.violation {
            return a.violation < b.violation;
        }
    } else if kind == TournamentKind::Rank && a.rank != b.rank {
        return a.rank < b.rank;
    } else if kind == TournamentKind::Dominance && dominates(a.objectives, b.objectives) {
        return true;
    } else if kind == TournamentKind::Dominance && dominates(b.objectives, a.objectives) {
        return false;
    } else if a.crowding != b.crowding {
        return a.crowding > b.crowding;
    }
    rng.random_bool(0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative error of `got` against `want` in units of `want`'s ulp.
    fn ulps(got: f64, want: f64) -> f64 {
        if got == want {
            return 0.0;
        }
        let ulp = f64::from_bits(want.abs().to_bits() + 1) - want.abs();
        (got - want).abs() / ulp
    }

    #[test]
    fn power_law_agrees_with_powf() {
        // SBX's default (16 = 2^4, square roots), PM's (21, binary exponentiation), and
        // exponents that fall back to powf (non-integer, above 64).
        for eta in [15.0, 20.0, 1.0, 2.0, 0.5, 7.3, 63.0, 100.0] {
            let law = PowerLaw::new(eta);
            // Binary exponentiation's error bound (see `PowerLaw`), powf's within 1 ulp.
            let tol = eta + 3.0;
            for i in 0..=1000 {
                let x = i as f64 / 1000.0;
                let beta = 1.0 + 50.0 * x;
                assert!(
                    ulps(law.pow(x), x.powf(eta + 1.0)) <= tol,
                    "pow eta {eta} x {x}"
                );
                assert!(
                    ulps(law.pow(beta), beta.powf(eta + 1.0)) <= tol,
                    "pow eta {eta} beta {beta}"
                );
                let want = x.powf(1.0 / (eta + 1.0));
                assert!(ulps(law.root(x), want) <= 2.0, "root eta {eta} x {x}");
                let (r1, r2) = law.root2(x, 1.0 - x);
                assert_eq!(r1, law.root(x));
                assert_eq!(r2, law.root(1.0 - x));
            }
        }
        // Which path each takes.
        assert_eq!(PowerLaw::new(15.0).sqrt_steps, Some(4));
        assert_eq!(PowerLaw::new(20.0).integer, Some(21));
        assert_eq!(PowerLaw::new(20.0).sqrt_steps, None);
        assert_eq!(PowerLaw::new(0.5).integer, None);
        assert_eq!(PowerLaw::new(100.0).integer, None);
        // Limits: a huge beta gives beta^-(eta+1) = 0 (alpha = 2), roots of 0 are 0, and a
        // negative base keeps powf's semantics.
        assert_eq!(1.0 / PowerLaw::new(15.0).pow(1e30), 0.0);
        assert_eq!(PowerLaw::new(15.0).root(0.0), 0.0);
        assert!(PowerLaw::new(15.0).root(-0.5).is_nan());
        assert_eq!(PowerLaw::new(20.0).pow(-0.5), (-0.5f64).powf(21.0));
    }
}
