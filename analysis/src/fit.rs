//! Polynomial least squares of STR against C_MS, and the choice of its order from the
//! data.
//!
//! The fit solves the Vandermonde system by Householder QR (nalgebra), which is better
//! conditioned than the normal equations. The order is chosen over `1..=max_order` by
//! the **smallest AICc** (Akaike's criterion with the small-sample correction, with
//! k = order plus 2 parameters: the coefficients and the residual variance); orders for
//! which AICc is undefined (n ≤ k + 1) are skipped. Leave-one-out cross-validation error is computed
//! for every candidate too and reported beside it, so a reader can see whether the two
//! criteria agree.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::error::{Error, Result};

/// A least-squares polynomial y ≈ Σ cᵢ xⁱ.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PolyFit {
    /// The polynomial order (degree).
    pub order: usize,
    /// Coefficients, constant term first: `coeffs[i]` multiplies xⁱ.
    pub coeffs: Vec<f64>,
    /// Number of points fitted.
    pub n: usize,
    /// Residual sum of squares.
    pub rss: f64,
    /// Coefficient of determination 1 − RSS/TSS (1 when TSS = 0 and RSS = 0).
    pub r2: f64,
    /// Root mean square residual, √(RSS/n).
    pub rmse: f64,
}

impl PolyFit {
    /// The polynomial's value at `x` (Horner).
    pub fn eval(&self, x: f64) -> f64 {
        self.coeffs.iter().rev().fold(0.0, |acc, c| acc * x + c)
    }

    /// The polynomial's first derivative at `x`.
    pub fn slope(&self, x: f64) -> f64 {
        self.coeffs
            .iter()
            .enumerate()
            .skip(1)
            .rev()
            .fold(0.0, |acc, (i, c)| acc * x + i as f64 * c)
    }

    /// The vertex of a 2nd-order fit: (x, y, whether it is a maximum). `None` for other
    /// orders or a degenerate (zero) quadratic coefficient.
    pub fn vertex(&self) -> Option<(f64, f64, bool)> {
        if self.order != 2 || self.coeffs[2] == 0.0 {
            return None;
        }
        let x = -self.coeffs[1] / (2.0 * self.coeffs[2]);
        Some((x, self.eval(x), self.coeffs[2] < 0.0))
    }
}

/// Fit a polynomial of `order` to `(x, y)` by least squares (QR). Needs at least
/// `order + 1` points with at least `order + 1` distinct x; errors otherwise, and on
/// non-finite data.
pub fn fit(x: &[f64], y: &[f64], order: usize) -> Result<PolyFit> {
    if x.len() != y.len() {
        return Err(Error::invalid("fit", "x and y differ in length"));
    }
    if x.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(Error::invalid("fit", "the data hold a non-finite value"));
    }
    let n = x.len();
    let p = order + 1;
    if n < p {
        return Err(Error::invalid(
            "fit",
            format!("an order-{order} polynomial needs at least {p} points, got {n}"),
        ));
    }
    let a = DMatrix::from_fn(n, p, |i, j| x[i].powi(j as i32));
    let b = DVector::from_column_slice(y);
    let qr = a.qr();
    let r = qr.r();
    let scale = r.diagonal().amax().max(f64::MIN_POSITIVE);
    if r.diagonal().iter().any(|d| d.abs() <= 1e-12 * scale) {
        return Err(Error::invalid(
            "fit",
            format!("an order-{order} polynomial needs at least {p} distinct x values"),
        ));
    }
    let qtb = qr.q().transpose() * &b;
    let coeffs = r
        .solve_upper_triangular(&qtb)
        .ok_or_else(|| Error::invalid("fit", "the least-squares system is singular"))?;
    let coeffs: Vec<f64> = coeffs.iter().copied().collect();
    let mut f = PolyFit {
        order,
        coeffs,
        n,
        rss: 0.0,
        r2: 0.0,
        rmse: 0.0,
    };
    let rss: f64 = x
        .iter()
        .zip(y)
        .map(|(xi, yi)| (yi - f.eval(*xi)).powi(2))
        .sum();
    let mean = y.iter().sum::<f64>() / n as f64;
    let tss: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    f.rss = rss;
    f.r2 = if tss > 0.0 {
        1.0 - rss / tss
    } else if rss == 0.0 {
        1.0
    } else {
        0.0
    };
    f.rmse = (rss / n as f64).sqrt();
    Ok(f)
}

/// One candidate order with its selection criteria.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// The fit of this order on all points.
    pub fit: PolyFit,
    /// AICc = n ln(RSS/n) + 2k + 2k(k+1)/(n−k−1), k = order + 2.
    pub aicc: f64,
    /// Leave-one-out cross-validation: mean squared error of predicting each point from
    /// the fit to the others; `None` when a leave-one-out fit is impossible.
    pub loo_mse: Option<f64>,
}

/// The candidates and the chosen order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OrderSelection {
    /// Every order for which AICc is defined, ascending.
    pub candidates: Vec<Candidate>,
    /// The chosen order: smallest AICc.
    pub chosen_order: usize,
    /// The order with the smallest leave-one-out error (reported, not used to choose).
    pub loo_best_order: Option<usize>,
}

impl OrderSelection {
    /// The chosen fit.
    pub fn chosen(&self) -> &PolyFit {
        &self
            .candidates
            .iter()
            .find(|c| c.fit.order == self.chosen_order)
            .expect("the chosen order is one of the candidates")
            .fit
    }
}

/// AICc of a fit (k = order + 2 parameters); `None` when n ≤ k + 1. A zero RSS is
/// floored at 1e-300 so an exact fit scores very well, not −∞.
pub fn aicc(f: &PolyFit) -> Option<f64> {
    let n = f.n as f64;
    let k = (f.order + 2) as f64;
    if n - k - 1.0 <= 0.0 {
        return None;
    }
    let rss = f.rss.max(1e-300);
    Some(n * (rss / n).ln() + 2.0 * k + 2.0 * k * (k + 1.0) / (n - k - 1.0))
}

/// Leave-one-out mean squared prediction error of an order-`order` fit.
pub fn loo_mse(x: &[f64], y: &[f64], order: usize) -> Option<f64> {
    let n = x.len();
    let mut sum = 0.0;
    for i in 0..n {
        let xs: Vec<f64> = (0..n).filter(|j| *j != i).map(|j| x[j]).collect();
        let ys: Vec<f64> = (0..n).filter(|j| *j != i).map(|j| y[j]).collect();
        let f = fit(&xs, &ys, order).ok()?;
        sum += (y[i] - f.eval(x[i])).powi(2);
    }
    Some(sum / n as f64)
}

/// Fit every order in `1..=max_order` for which AICc is defined and choose the one with
/// the smallest AICc. Errors when no order can be assessed (fewer than 5 points, or
/// fewer than order + 1 distinct x).
pub fn select_order(x: &[f64], y: &[f64], max_order: usize) -> Result<OrderSelection> {
    let mut candidates = Vec::new();
    for order in 1..=max_order.max(1) {
        let Ok(f) = fit(x, y, order) else { continue };
        let Some(a) = aicc(&f) else { continue };
        candidates.push(Candidate {
            loo_mse: loo_mse(x, y, order),
            aicc: a,
            fit: f,
        });
    }
    let chosen_order =
        smallest_aicc(candidates.iter().map(|c| (c.fit.order, c.aicc))).ok_or_else(|| {
            Error::invalid(
                "fit",
                format!(
                    "{} points are too few to choose a polynomial order: AICc of an \
                     order-1 fit needs at least 5 points with 2 distinct C_MS",
                    x.len()
                ),
            )
        })?;
    let loo_best_order = candidates
        .iter()
        .filter_map(|c| c.loo_mse.map(|l| (c.fit.order, l)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(o, _)| o);
    Ok(OrderSelection {
        candidates,
        chosen_order,
        loo_best_order,
    })
}

/// The rule of [`select_order`] on `(order, AICc)` pairs: the order with the smallest
/// AICc, the first (lowest order, as candidates come ascending) on a tie; `None` when
/// there is no candidate. The bootstrap re-runs exactly this rule.
pub fn smallest_aicc(candidates: impl Iterator<Item = (usize, f64)>) -> Option<usize> {
    candidates
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(o, _)| o)
}
