//! Gaussian-process regression with a constant mean and an anisotropic squared-exponential
//! kernel (Rasmussen and Williams 2006, *Gaussian Processes for Machine Learning*, ch. 2
//! and 5), sized for what a rig produces: tens of observations, a handful of features.
//!
//! `k(a, b) = σ_f² exp(−½ Σ_i (a_i − b_i)² / ℓ_i²)`, observations `y = f(x) + ε`,
//! `ε ~ N(0, σ_n²)`. The hyperparameters (ℓ per feature, σ_f, σ_n) maximise the log
//! marginal likelihood over a fixed grid, one coordinate at a time ([`Gp::fit`]); a grid
//! rather than gradient ascent because with ~16 points the likelihood surface is flat and
//! multi-modal, and a grid is deterministic: the same data give the same surrogate bit
//! for bit, which a resumed campaign relies on. The mean is the sample mean (the prior
//! mean when there is no observation). Leave-one-out predictions use the closed form of
//! eq. 5.12 (no refits).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Length-scale grid, in feature units (features are scaled to about [0, 1]); the
/// smallest is a tenth of the range so that a single point cannot carve a spike.
const LENGTH_GRID: [f64; 6] = [0.1, 0.2, 0.35, 0.6, 1.0, 2.0];
/// Signal sd grid, as multiples of the data's sd (or the prior sd).
const SIGNAL_GRID: [f64; 4] = [0.5, 1.0, 2.0, 4.0];
/// Noise sd grid, as fractions of the signal scale (added in quadrature to the
/// measurement sd floor).
const NOISE_GRID: [f64; 5] = [0.01, 0.03, 0.1, 0.3, 1.0];
/// Coordinate sweeps of the grid search.
const SWEEPS: usize = 3;

/// The GP's hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hyper {
    /// The constant mean (target units).
    pub mean: f64,
    /// Length scale per feature (feature units).
    pub length_scales: Vec<f64>,
    /// Signal sd σ_f (target units).
    pub signal_sd: f64,
    /// Observation noise sd σ_n (target units), measurement floor included.
    pub noise_sd: f64,
}

/// A prediction: mean and sd of the latent function (no observation noise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// Posterior mean.
    pub mean: f64,
    /// Posterior sd of f(x).
    pub sd: f64,
}

/// A fitted GP: its hyperparameters and training data, with the factorised kernel.
#[derive(Debug, Clone)]
pub struct Gp {
    hyper: Hyper,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    /// Lower Cholesky factor of K + σ_n² I (`None` with no observation).
    chol: Option<DMatrix<f64>>,
    /// (K + σ_n² I)⁻¹ (y − m).
    alpha: DVector<f64>,
}

impl Gp {
    /// A GP with given hyperparameters on `x` (rows of equal length) and `y`.
    pub fn with_hyper(x: Vec<Vec<f64>>, y: Vec<f64>, hyper: Hyper) -> Result<Gp> {
        check(&x, &y, hyper.length_scales.len())?;
        let n = y.len();
        if n == 0 {
            return Ok(Gp {
                hyper,
                x,
                y,
                chol: None,
                alpha: DVector::zeros(0),
            });
        }
        let k = kernel_matrix(&x, &hyper);
        let chol = cholesky(k).ok_or(Error::NotPositiveDefinite(n))?;
        let r = DVector::from_iterator(n, y.iter().map(|v| v - hyper.mean));
        let alpha = solve_lower_t(&chol, &solve_lower(&chol, &r));
        Ok(Gp {
            hyper,
            x,
            y,
            chol: Some(chol),
            alpha,
        })
    }

    /// Fit the hyperparameters to `x`, `y` by the grid search of the module docs.
    /// `prior_mean` and `prior_sd` stand in for the data's mean and spread when there are
    /// fewer than two observations (and a quarter of `prior_sd` is the least spread
    /// assumed with more); `noise_floor_sd` is the measurement sd every
    /// observation has at least.
    pub fn fit(
        x: Vec<Vec<f64>>,
        y: Vec<f64>,
        dims: usize,
        prior_mean: f64,
        prior_sd: f64,
        noise_floor_sd: f64,
    ) -> Result<Gp> {
        check(&x, &y, dims)?;
        if !(prior_sd.is_finite() && prior_sd > 0.0) {
            return Err(Error::invalid(
                "prior_sd",
                format!("{prior_sd} must be > 0"),
            ));
        }
        let n = y.len();
        let (mean, scale) = if n >= 2 {
            let m = y.iter().sum::<f64>() / n as f64;
            let var = y.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
            // A quarter of the prior sd at least: a few similar designs cannot tell how
            // much the gap varies elsewhere, and an overconfident surrogate stops looking.
            (m, var.sqrt().max(0.25 * prior_sd))
        } else {
            (y.first().copied().unwrap_or(prior_mean), prior_sd)
        };
        let floor = noise_floor_sd.max(0.0);
        let mut hyper = Hyper {
            mean,
            length_scales: vec![0.35; dims],
            signal_sd: scale,
            noise_sd: (floor.powi(2) + (0.1 * scale).powi(2)).sqrt(),
        };
        if n < 2 {
            return Gp::with_hyper(x, y, hyper);
        }
        let mut best = log_ml(&x, &y, &hyper).unwrap_or(f64::NEG_INFINITY);
        let try_hyper = |h: Hyper, best: &mut f64, hyper: &mut Hyper| {
            if let Some(l) = log_ml(&x, &y, &h)
                && l > *best
            {
                *best = l;
                *hyper = h;
            }
        };
        for _ in 0..SWEEPS {
            for d in 0..dims {
                for l in LENGTH_GRID {
                    let mut h = hyper.clone();
                    h.length_scales[d] = l;
                    try_hyper(h, &mut best, &mut hyper);
                }
            }
            for s in SIGNAL_GRID {
                let mut h = hyper.clone();
                h.signal_sd = s * scale;
                try_hyper(h, &mut best, &mut hyper);
            }
            for f in NOISE_GRID {
                let mut h = hyper.clone();
                h.noise_sd = (floor.powi(2) + (f * scale).powi(2)).sqrt();
                try_hyper(h, &mut best, &mut hyper);
            }
        }
        Gp::with_hyper(x, y, hyper)
    }

    /// The hyperparameters.
    pub fn hyper(&self) -> &Hyper {
        &self.hyper
    }

    /// Training inputs.
    pub fn x(&self) -> &[Vec<f64>] {
        &self.x
    }

    /// Training targets.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Posterior mean and sd of f at `z`.
    pub fn predict(&self, z: &[f64]) -> Prediction {
        let h = &self.hyper;
        let Some(chol) = &self.chol else {
            return Prediction {
                mean: h.mean,
                sd: h.signal_sd,
            };
        };
        let ks = DVector::from_iterator(self.x.len(), self.x.iter().map(|xi| k(xi, z, h)));
        let mean = h.mean + ks.dot(&self.alpha);
        let v = solve_lower(chol, &ks);
        let var = (h.signal_sd.powi(2) - v.dot(&v)).max(0.0);
        Prediction {
            mean,
            sd: var.sqrt(),
        }
    }

    /// The same GP with one more (pretend) observation, hyperparameters unchanged: the
    /// "kriging believer" step of batch selection.
    pub fn with_observation(&self, z: Vec<f64>, y: f64) -> Result<Gp> {
        let mut x = self.x.clone();
        let mut ys = self.y.clone();
        x.push(z);
        ys.push(y);
        Gp::with_hyper(x, ys, self.hyper.clone())
    }

    /// Leave-one-out predictive mean and sd (observation noise included) of every
    /// training point (Rasmussen and Williams eq. 5.12).
    pub fn leave_one_out(&self) -> Vec<Prediction> {
        let Some(chol) = &self.chol else {
            return Vec::new();
        };
        let n = self.y.len();
        let inv = solve_lower_t_mat(chol, &solve_lower_mat(chol, &DMatrix::identity(n, n)));
        (0..n)
            .map(|i| {
                let kii = inv[(i, i)];
                Prediction {
                    mean: self.y[i] - self.alpha[i] / kii,
                    sd: (1.0 / kii).sqrt(),
                }
            })
            .collect()
    }
}

/// Rows of `x` all have `dims` finite features, `y` is finite and as long.
fn check(x: &[Vec<f64>], y: &[f64], dims: usize) -> Result<()> {
    if x.len() != y.len() {
        return Err(Error::invalid(
            "observations",
            format!("{} inputs but {} targets", x.len(), y.len()),
        ));
    }
    if let Some(row) = x.iter().find(|r| r.len() != dims) {
        return Err(Error::invalid(
            "observations",
            format!("an input has {} features, expected {dims}", row.len()),
        ));
    }
    if x.iter().flatten().chain(y).any(|v| !v.is_finite()) {
        return Err(Error::invalid("observations", "a value is not finite"));
    }
    Ok(())
}

fn k(a: &[f64], b: &[f64], h: &Hyper) -> f64 {
    let r2: f64 = a
        .iter()
        .zip(b)
        .zip(&h.length_scales)
        .map(|((p, q), l)| ((p - q) / l).powi(2))
        .sum();
    h.signal_sd.powi(2) * (-0.5 * r2).exp()
}

fn kernel_matrix(x: &[Vec<f64>], h: &Hyper) -> DMatrix<f64> {
    let n = x.len();
    let mut m = DMatrix::from_fn(n, n, |i, j| k(&x[i], &x[j], h));
    for i in 0..n {
        m[(i, i)] += h.noise_sd.powi(2);
    }
    m
}

/// Lower Cholesky factor, with growing jitter if the matrix is numerically singular.
fn cholesky(m: DMatrix<f64>) -> Option<DMatrix<f64>> {
    let scale = m.diagonal().max().max(f64::MIN_POSITIVE);
    for jitter in [0.0, 1e-10, 1e-8, 1e-6] {
        let mut a = m.clone();
        for i in 0..a.nrows() {
            a[(i, i)] += jitter * scale;
        }
        if let Some(c) = a.cholesky() {
            return Some(c.l());
        }
    }
    None
}

fn solve_lower(l: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    l.solve_lower_triangular(b).unwrap_or_else(|| b.clone())
}

fn solve_lower_mat(l: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    l.solve_lower_triangular(b).unwrap_or_else(|| b.clone())
}

fn solve_lower_t(l: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    l.tr_solve_lower_triangular(b).unwrap_or_else(|| b.clone())
}

fn solve_lower_t_mat(l: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    l.tr_solve_lower_triangular(b).unwrap_or_else(|| b.clone())
}

/// Log marginal likelihood of `y` under `h` (eq. 2.30); `None` if K is not factorisable.
fn log_ml(x: &[Vec<f64>], y: &[f64], h: &Hyper) -> Option<f64> {
    let n = y.len();
    let l = cholesky(kernel_matrix(x, h))?;
    let r = DVector::from_iterator(n, y.iter().map(|v| v - h.mean));
    let a = solve_lower(&l, &r);
    let log_det: f64 = (0..n).map(|i| l[(i, i)].ln()).sum();
    Some(-0.5 * a.dot(&a) - log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hyper(l: f64, s: f64, n: f64) -> Hyper {
        Hyper {
            mean: 0.0,
            length_scales: vec![l],
            signal_sd: s,
            noise_sd: n,
        }
    }

    #[test]
    fn with_no_data_the_prediction_is_the_prior() {
        let gp = Gp::with_hyper(vec![], vec![], hyper(0.3, 2.0, 0.1)).unwrap();
        let p = gp.predict(&[0.5]);
        assert_eq!((p.mean, p.sd), (0.0, 2.0));
    }

    #[test]
    fn one_observation_matches_the_closed_form() {
        // One point: mean = k/(σf²+σn²)·y, var = σf² − k²/(σf²+σn²).
        let (s, n, l) = (1.5_f64, 0.2_f64, 0.4_f64);
        let gp = Gp::with_hyper(vec![vec![0.0]], vec![1.0], hyper(l, s, n)).unwrap();
        let z = 0.3;
        let kz = s * s * (-0.5 * (z / l).powi(2)).exp();
        let d = s * s + n * n;
        let p = gp.predict(&[z]);
        assert!((p.mean - kz / d).abs() < 1e-12);
        assert!((p.sd.powi(2) - (s * s - kz * kz / d)).abs() < 1e-12);
    }

    #[test]
    fn far_from_the_data_the_prediction_returns_to_the_prior() {
        let gp = Gp::with_hyper(
            vec![vec![0.0], vec![0.1]],
            vec![1.0, 1.2],
            hyper(0.1, 1.0, 0.05),
        )
        .unwrap();
        let p = gp.predict(&[50.0]);
        assert!(p.mean.abs() < 1e-12 && (p.sd - 1.0).abs() < 1e-12);
    }

    #[test]
    fn leave_one_out_equals_refitting_without_the_point() {
        let x: Vec<Vec<f64>> = (0..6).map(|i| vec![f64::from(i) * 0.17]).collect();
        let y: Vec<f64> = x.iter().map(|r| (3.0 * r[0]).sin()).collect();
        let h = hyper(0.3, 1.0, 0.05);
        let gp = Gp::with_hyper(x.clone(), y.clone(), h.clone()).unwrap();
        for (i, loo) in gp.leave_one_out().iter().enumerate() {
            let (mut xs, mut ys) = (x.clone(), y.clone());
            let xi = xs.remove(i);
            ys.remove(i);
            let p = Gp::with_hyper(xs, ys, h.clone()).unwrap().predict(&xi);
            assert!(
                (loo.mean - p.mean).abs() < 1e-9,
                "{i}: {} vs {}",
                loo.mean,
                p.mean
            );
            let sd = (p.sd.powi(2) + 0.05f64.powi(2)).sqrt();
            assert!((loo.sd - sd).abs() < 1e-9);
        }
    }

    #[test]
    fn the_fit_recovers_a_smooth_function_and_is_deterministic() {
        // The second feature is constant: it cannot matter, whatever its length scale.
        let x: Vec<Vec<f64>> = (0..12).map(|i| vec![f64::from(i) / 11.0, 0.5]).collect();
        let y: Vec<f64> = x.iter().map(|r| (2.0 * r[0]).sin()).collect();
        let a = Gp::fit(x.clone(), y.clone(), 2, 0.0, 1.0, 0.0).unwrap();
        let b = Gp::fit(x, y, 2, 0.0, 1.0, 0.0).unwrap();
        assert_eq!(a.hyper(), b.hyper());
        let p = a.predict(&[0.45, 0.5]);
        assert!((p.mean - 0.9f64.sin()).abs() < 0.05, "{p:?}");
    }

    #[test]
    fn bad_input_is_an_error_naming_it() {
        let e = Gp::with_hyper(vec![vec![f64::NAN]], vec![1.0], hyper(1.0, 1.0, 0.1));
        assert!(matches!(e, Err(Error::Invalid { .. })));
        let e = Gp::with_hyper(vec![vec![1.0]], vec![], hyper(1.0, 1.0, 0.1));
        assert!(matches!(e, Err(Error::Invalid { .. })));
    }
}
