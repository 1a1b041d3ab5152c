//! The shapes drawn around the points of STR vs C_MS (paper Fig. 4):
//!
//! * the **neighbour bound region**: transfers sorted by C_MS (equal C_MS merged into
//!   one station); at each station i the upper bound is the largest STR of stations
//!   i−1, i, i+1 and the lower bound the smallest. Joining the upper bounds left to
//!   right and the lower bounds right to left gives a closed polygon that, by
//!   construction, contains every transfer: "connecting the upper and lower bound of STR
//!   between adjacent transferred wings" (paper, Results);
//! * the **linear-decay prediction**: the straight line through the minimal design
//!   (smallest C_MS) whose slope is the least-squares slope of the other transfers
//!   constrained to pass through it, slope = Σ(xᵢ−x₀)(yᵢ−y₀)/Σ(xᵢ−x₀)²;
//! * the **zone where reality beats simulation**: the C_MS intervals, within the range
//!   of the data, where the chosen fit is above zero.

use serde::Serialize;

use crate::error::{Error, Result};

use super::fit::PolyFit;

/// The neighbour bound region.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeighbourRegion {
    /// Stations (C_MS) in ascending order.
    pub c_ms: Vec<f64>,
    /// Upper STR bound at each station.
    pub upper: Vec<f64>,
    /// Lower STR bound at each station.
    pub lower: Vec<f64>,
}

impl NeighbourRegion {
    /// Build the region from points `(c_ms, str)`. Errors on an empty set.
    pub fn from_points(points: &[(f64, f64)]) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::invalid("region", "no points"));
        }
        let mut pts = points.to_vec();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Stations: equal C_MS merged, keeping the STR range at that C_MS.
        let mut st: Vec<(f64, f64, f64)> = Vec::new();
        for (x, y) in pts {
            match st.last_mut() {
                Some(last) if (x - last.0).abs() <= 1e-12 => {
                    last.1 = last.1.min(y);
                    last.2 = last.2.max(y);
                }
                _ => st.push((x, y, y)),
            }
        }
        let m = st.len();
        let mut r = NeighbourRegion {
            c_ms: Vec::with_capacity(m),
            upper: Vec::with_capacity(m),
            lower: Vec::with_capacity(m),
        };
        for i in 0..m {
            let lo = i.saturating_sub(1);
            let hi = (i + 1).min(m - 1);
            r.c_ms.push(st[i].0);
            r.lower
                .push(st[lo..=hi].iter().map(|s| s.1).fold(f64::MAX, f64::min));
            r.upper
                .push(st[lo..=hi].iter().map(|s| s.2).fold(f64::MIN, f64::max));
        }
        Ok(r)
    }

    /// The closed polygon: upper bounds left to right, then lower bounds right to left.
    pub fn polygon(&self) -> Vec<(f64, f64)> {
        let mut p: Vec<(f64, f64)> = self.c_ms.iter().copied().zip(self.upper.clone()).collect();
        p.extend(self.c_ms.iter().copied().zip(self.lower.clone()).rev());
        p
    }

    /// Whether `(x, y)` lies inside or on the boundary of the region (within `tol`).
    pub fn contains(&self, x: f64, y: f64, tol: f64) -> bool {
        let n = self.c_ms.len();
        if x < self.c_ms[0] - tol || x > self.c_ms[n - 1] + tol {
            return false;
        }
        let interp = |v: &[f64]| -> f64 {
            if n == 1 || x <= self.c_ms[0] {
                return v[0];
            }
            for i in 1..n {
                if x <= self.c_ms[i] {
                    let t = (x - self.c_ms[i - 1]) / (self.c_ms[i] - self.c_ms[i - 1]);
                    return v[i - 1] + t * (v[i] - v[i - 1]);
                }
            }
            v[n - 1]
        };
        let (lo, hi) = (interp(&self.lower), interp(&self.upper));
        y >= lo - tol && y <= hi + tol
    }
}

/// The paper's monotonic (linear) decay prediction anchored at the minimal design.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinearPrediction {
    /// Label of the anchor (the transfer with the smallest C_MS).
    pub anchor_label: String,
    /// The anchor's C_MS.
    pub anchor_c_ms: f64,
    /// The anchor's STR.
    pub anchor_str: f64,
    /// Slope dSTR/dC_MS.
    pub slope: f64,
}

impl LinearPrediction {
    /// Fit the line through the point of smallest C_MS in `points` (label, c_ms, str).
    /// Errors when no other point has a different C_MS.
    pub fn fit(points: &[(String, f64, f64)]) -> Result<Self> {
        let anchor = points
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or_else(|| Error::invalid("linear prediction", "no points"))?;
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (_, x, y) in points {
            let dx = x - anchor.1;
            sxy += dx * (y - anchor.2);
            sxx += dx * dx;
        }
        if sxx <= 0.0 {
            return Err(Error::invalid(
                "linear prediction",
                "needs a transfer with a C_MS different from the minimal design's",
            ));
        }
        Ok(LinearPrediction {
            anchor_label: anchor.0.clone(),
            anchor_c_ms: anchor.1,
            anchor_str: anchor.2,
            slope: sxy / sxx,
        })
    }

    /// The predicted STR at `c_ms`.
    pub fn eval(&self, c_ms: f64) -> f64 {
        self.anchor_str + self.slope * (c_ms - self.anchor_c_ms)
    }
}

/// A closed C_MS interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// The C_MS intervals within `[lo, hi]` where `fit` > 0 (reality beats simulation),
/// the sign changes found on a 4000-step grid and refined by bisection.
pub fn positive_zone(fit: &PolyFit, lo: f64, hi: f64) -> Vec<Interval> {
    const STEPS: usize = 4000;
    let mut out = Vec::new();
    if lo.is_nan() || hi.is_nan() || hi <= lo {
        return out;
    }
    let root = |mut a: f64, mut b: f64| {
        for _ in 0..80 {
            let m = 0.5 * (a + b);
            if (fit.eval(a) > 0.0) == (fit.eval(m) > 0.0) {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    };
    let mut start = (fit.eval(lo) > 0.0).then_some(lo);
    let mut prev = lo;
    for k in 1..=STEPS {
        let x = lo + (hi - lo) * k as f64 / STEPS as f64;
        let (p0, p1) = (fit.eval(prev) > 0.0, fit.eval(x) > 0.0);
        if p0 != p1 {
            let r = root(prev, x);
            if p1 {
                start = Some(r);
            } else if let Some(s) = start.take() {
                out.push(Interval { lo: s, hi: r });
            }
        }
        prev = x;
    }
    if let Some(s) = start {
        out.push(Interval { lo: s, hi });
    }
    out
}
