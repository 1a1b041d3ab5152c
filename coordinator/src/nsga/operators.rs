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

/// The spread factor βq of bounded SBX for a child on the side whose bound gives `beta`.
fn betaq(beta: f64, eta: f64, u: f64) -> f64 {
    let alpha = 2.0 - beta.powf(-(eta + 1.0));
    if u <= 1.0 / alpha {
        (u * alpha).powf(1.0 / (eta + 1.0))
    } else {
        (1.0 / (2.0 - u * alpha)).powf(1.0 / (eta + 1.0))
    }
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
            let lo_child = 0.5 * ((y1 + y2) - betaq(b1, params.eta, u) * delta);
            let b2 = 1.0 + 2.0 * (v.hi - y2) / delta;
            let hi_child = 0.5 * ((y1 + y2) + betaq(b2, params.eta, u) * delta);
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

/// Polynomial mutation in place (integer genes rounded afterwards).
pub fn polynomial_mutation<R: Rng + ?Sized>(
    x: &mut [f64],
    vars: &[VarSpec],
    params: &PmParams,
    rng: &mut R,
) {
    if uniform(rng) > params.probability {
        return;
    }
    for (j, v) in vars.iter().enumerate() {
        if uniform(rng) >= params.var_probability || v.lo == v.hi {
            continue;
        }
        let width = v.hi - v.lo;
        let y = x[j];
        let d1 = (y - v.lo) / width;
        let d2 = (v.hi - y) / width;
        let pow = 1.0 / (params.eta + 1.0);
        let u = uniform(rng);
        let dq = if u <= 0.5 {
            let val = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1).powf(params.eta + 1.0);
            val.powf(pow) - 1.0
        } else {
            let val = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2).powf(params.eta + 1.0);
            1.0 - val.powf(pow)
        };
        x[j] = y + dq * width;
    }
    repair(x, vars);
}

/// Clamp every gene into its bounds and round integer genes (half away from zero, then
/// clamped again so a rounded end value never leaves the range).
pub fn repair(x: &mut [f64], vars: &[VarSpec]) {
    for (g, v) in x.iter_mut().zip(vars) {
        let mut y = if g.is_nan() {
            v.lo
        } else {
            g.clamp(v.lo, v.hi)
        };
        if v.integer {
            y = y.round().clamp(v.lo.ceil(), v.hi.floor());
        }
        *g = y;
    }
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
