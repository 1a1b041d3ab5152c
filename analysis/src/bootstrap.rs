//! Bootstrap of the gap fit: how firmly do the transfers pin down the order, the curve
//! and (for a 2nd-order fit) its vertex?
//!
//! **Method** (case resampling): draw n transfers with replacement from the n analysed
//! ones (their C_MS and STR as computed with the whole set's normalisers, which stay
//! fixed), `resamples` times, from a SplitMix64 stream seeded with `seed` (the generator
//! is written out here, so the numbers depend on the seed only, not on a crate version).
//! For each resample:
//!
//! * the **order selection rule is re-run** (smallest AICc over `1..=max_order`, as in
//!   [`crate::fit::select_order`]): its shares are the order-selection uncertainty;
//! * the **order of the analysis is kept** (the chosen, or forced, order) and refitted:
//!   the pointwise 95 % percentile band of that fit over a C_MS grid, and for a 2nd-order
//!   fit the vertex's percentile interval (over the resamples whose refit has a maximum)
//!   and the share of resamples with a maximum inside the observed C_MS range.
//!
//! Keeping the order for the band and the vertex answers the question the figure asks
//! (how well is *this* curve determined?) — a band mixing lines and quartics would have
//! no vertex to speak of; the re-selected shares say separately how sure the order is.
//!
//! A resample is **degenerate** when it holds fewer distinct C_MS than the kept order + 2
//! (its fit would interpolate, no residual left) or the fit fails; degenerate resamples
//! are counted and skipped. In the re-selection an order is considered only when the
//! resample has at least order + 2 distinct C_MS, for the same reason (an interpolating
//! fit has RSS 0 and would win AICc by default).

use serde::Serialize;

use crate::fit::{self, PolyFit};

/// Options of the bootstrap (part of [`crate::GapOptions`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct BootstrapOptions {
    /// Number of resamples; 0 turns the bootstrap off. Default [`DEFAULT_RESAMPLES`].
    pub resamples: usize,
    /// Seed of the resampling stream. Default [`DEFAULT_SEED`].
    pub seed: u64,
}

/// Default number of resamples.
pub const DEFAULT_RESAMPLES: usize = 2000;
/// Default seed.
pub const DEFAULT_SEED: u64 = 1;
/// Points of the C_MS grid of the band (over the observed C_MS range).
pub const GRID_POINTS: usize = 101;
/// Level of the band and the intervals.
pub const LEVEL: f64 = 0.95;

impl Default for BootstrapOptions {
    fn default() -> Self {
        BootstrapOptions {
            resamples: DEFAULT_RESAMPLES,
            seed: DEFAULT_SEED,
        }
    }
}

/// How often the re-run order selection chose one order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OrderShare {
    /// The polynomial order.
    pub order: usize,
    /// Resamples (non-degenerate) that chose it.
    pub count: usize,
    /// `count` / non-degenerate resamples.
    pub share: f64,
}

/// The pointwise percentile band of the kept order's fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Band {
    /// The C_MS grid ([`GRID_POINTS`] points over the observed range).
    pub c_ms: Vec<f64>,
    /// The fit to all transfers at each grid point (the point estimate).
    pub fit: Vec<f64>,
    /// 2.5 % percentile of the resamples' fitted STR.
    pub lower: Vec<f64>,
    /// 97.5 % percentile of the resamples' fitted STR.
    pub upper: Vec<f64>,
}

impl Band {
    /// The largest width `upper − lower` and the C_MS where it occurs.
    pub fn widest(&self) -> (f64, f64) {
        self.c_ms
            .iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(c, (l, u))| (u - l, *c))
            .fold((f64::MIN, f64::NAN), |a, b| if b.0 > a.0 { b } else { a })
    }

    /// Width `upper − lower` at the grid point nearest `c_ms`.
    pub fn width_at(&self, c_ms: f64) -> f64 {
        let i = self
            .c_ms
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - c_ms).abs().total_cmp(&(b.1 - c_ms).abs()))
            .map_or(0, |(i, _)| i);
        self.upper[i] - self.lower[i]
    }
}

/// The bootstrap of a 2nd-order fit's vertex.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VertexBootstrap {
    /// Resamples whose 2nd-order refit has a maximum (negative quadratic coefficient).
    pub maximum_count: usize,
    /// `maximum_count` / non-degenerate resamples.
    pub maximum_share: f64,
    /// Resamples whose refit has a maximum inside the observed C_MS range.
    pub inside_count: usize,
    /// `inside_count` / non-degenerate resamples.
    pub inside_share: f64,
    /// 95 % percentile interval of the maximum's C_MS (over the resamples with one);
    /// `None` when no resample has a maximum.
    pub c_ms_ci: Option<(f64, f64)>,
    /// 95 % percentile interval of the fitted STR at the maximum.
    pub str_ci: Option<(f64, f64)>,
}

/// Every number of the bootstrap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bootstrap {
    /// Resamples drawn.
    pub resamples: usize,
    /// Seed of the resampling stream.
    pub seed: u64,
    /// Level of the band and intervals (0.95).
    pub level: f64,
    /// Resamples used (not degenerate).
    pub valid: usize,
    /// Degenerate resamples, skipped (see the module docs).
    pub degenerate: usize,
    /// The order kept for the band and the vertex (the analysis's fit order).
    pub order: usize,
    /// Shares of the orders the re-run AICc selection chose, ascending order; orders
    /// never chosen are listed with 0.
    pub order_shares: Vec<OrderShare>,
    /// The pointwise band of the kept order's fit.
    pub band: Band,
    /// The vertex bootstrap, when the kept order is 2.
    pub vertex: Option<VertexBootstrap>,
}

impl Bootstrap {
    /// The share of resamples choosing `order` (0 if never).
    pub fn share_of(&self, order: usize) -> f64 {
        self.order_shares
            .iter()
            .find(|s| s.order == order)
            .map_or(0.0, |s| s.share)
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014): small, fast, and fully specified here.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// An index in `0..n` by multiply-shift (Lemire); its bias is below n / 2⁶⁴.
    fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }
}

/// Percentile of sorted `v` at `p` ∈ [0, 1], linear between order statistics (the
/// "type 7" rule of R and numpy's default). `v` must be non-empty and sorted.
pub fn percentile(v: &[f64], p: f64) -> f64 {
    let h = (v.len() - 1) as f64 * p;
    let i = h.floor() as usize;
    let j = (i + 1).min(v.len() - 1);
    v[i] + (h - i as f64) * (v[j] - v[i])
}

fn interval(mut v: Vec<f64>) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let a = (1.0 - LEVEL) / 2.0;
    Some((percentile(&v, a), percentile(&v, 1.0 - a)))
}

fn distinct(x: &[f64]) -> usize {
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    s.dedup();
    s.len()
}

/// Bootstrap the fit of `(x, y)`: `order` is kept for band and vertex, the AICc rule
/// over `1..=max_order` is re-run for the shares, `fit` is the fit to all points (the
/// band's point estimate). `x` must be non-empty. Never fails: degenerate resamples are
/// counted.
pub fn run(
    x: &[f64],
    y: &[f64],
    fit_all: &PolyFit,
    max_order: usize,
    opts: &BootstrapOptions,
) -> Bootstrap {
    let order = fit_all.order;
    let n = x.len();
    let lo = x.iter().copied().fold(f64::MAX, f64::min);
    let hi = x.iter().copied().fold(f64::MIN, f64::max);
    let grid: Vec<f64> = (0..GRID_POINTS)
        .map(|k| lo + (hi - lo) * k as f64 / (GRID_POINTS - 1) as f64)
        .collect();
    let max_order = max_order.max(1);
    let mut rng = SplitMix64(opts.seed);
    let mut chosen_counts = vec![0usize; max_order.max(order) + 1];
    let mut curves: Vec<Vec<f64>> = (0..GRID_POINTS)
        .map(|_| Vec::with_capacity(opts.resamples))
        .collect();
    let (mut vx, mut vy) = (Vec::new(), Vec::new());
    let (mut inside, mut degenerate, mut valid) = (0usize, 0usize, 0usize);
    let (mut xs, mut ys) = (vec![0.0; n], vec![0.0; n]);
    for _ in 0..opts.resamples {
        for k in 0..n {
            let i = rng.below(n);
            xs[k] = x[i];
            ys[k] = y[i];
        }
        let d = distinct(&xs);
        let refit = if d < order + 2 {
            None
        } else {
            fit::fit(&xs, &ys, order).ok()
        };
        let Some(refit) = refit else {
            degenerate += 1;
            continue;
        };
        let candidates = (1..=max_order)
            .filter(|o| o + 2 <= d)
            .filter_map(|o| fit::fit(&xs, &ys, o).ok())
            .filter_map(|f| fit::aicc(&f).map(|a| (f.order, a)));
        let Some(sel) = fit::smallest_aicc(candidates) else {
            degenerate += 1;
            continue;
        };
        valid += 1;
        chosen_counts[sel] += 1;
        for (c, g) in curves.iter_mut().zip(&grid) {
            c.push(refit.eval(*g));
        }
        if let Some((cx, cy, true)) = refit.vertex() {
            vx.push(cx);
            vy.push(cy);
            if cx >= lo && cx <= hi {
                inside += 1;
            }
        }
    }
    let share = |c: usize| {
        if valid > 0 {
            c as f64 / valid as f64
        } else {
            0.0
        }
    };
    let order_shares = (1..chosen_counts.len())
        .filter(|o| *o <= max_order || chosen_counts[*o] > 0)
        .map(|o| OrderShare {
            order: o,
            count: chosen_counts[o],
            share: share(chosen_counts[o]),
        })
        .collect();
    let (lower, upper): (Vec<f64>, Vec<f64>) = curves
        .into_iter()
        .zip(&grid)
        .map(|(c, g)| interval(c).unwrap_or((fit_all.eval(*g), fit_all.eval(*g))))
        .unzip();
    let vertex = (order == 2).then(|| VertexBootstrap {
        maximum_count: vx.len(),
        maximum_share: share(vx.len()),
        inside_count: inside,
        inside_share: share(inside),
        c_ms_ci: interval(vx),
        str_ci: interval(vy),
    });
    Bootstrap {
        resamples: opts.resamples,
        seed: opts.seed,
        level: LEVEL,
        valid,
        degenerate,
        order,
        order_shares,
        band: Band {
            fit: grid.iter().map(|g| fit_all.eval(*g)).collect(),
            c_ms: grid,
            lower,
            upper,
        },
        vertex,
    }
}

#[cfg(test)]
mod tests {
    use super::{SplitMix64, percentile};

    #[test]
    fn splitmix_reference_values_and_uniform_indices() {
        // First outputs for seed 1234567 (the reference implementation's test vector).
        let mut r = SplitMix64(1_234_567);
        assert_eq!(r.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(r.next_u64(), 3_203_168_211_198_807_973);
        let mut counts = [0usize; 16];
        for _ in 0..16_000 {
            counts[r.below(16)] += 1;
        }
        assert!(counts.iter().all(|c| (800..1200).contains(c)), "{counts:?}");
    }

    #[test]
    fn percentile_interpolates_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 1.0), 4.0);
        assert!((percentile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((percentile(&v, 0.025) - 1.075).abs() < 1e-12);
    }
}
