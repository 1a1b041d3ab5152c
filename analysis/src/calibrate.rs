//! Calibration: fit a simulator profile ([`wing::sim::SimProfile`]) to measured transfers,
//! with its uncertainty and leave-one-design-out predictions of the real lift.
//!
//! # Data
//!
//! One [`Observation`] per measured transfer: the wing as built (as submitted), the
//! options it was measured under (the commanded stroke and cycles), the measured mean
//! lift L_R and, when the archived recording could be read, the measured stroke
//! amplitude (the first harmonic of the position sensor's angle over the measured
//! cycles, [`stroke_amplitude_rad`]).
//!
//! # Model and method
//!
//! The parameters θ are the logarithms of the profile's three factors (so they stay
//! positive and a factor of 2 either way is symmetric). Residuals, each divided by its
//! group's noise scale:
//!
//! * lift: L_R,i − L_S,i(θ), L_S,i simulated under the profile (σ_L);
//! * stroke amplitude: A_meas,i − g · A_cmd,i (σ_A), which pins the stroke gain g the
//!   lift alone cannot tell from the force scale (lift grows with both);
//! * a weak prior θ_j ~ N(0, 1) (a factor e either way), which keeps a parameter the
//!   data do not determine at the unprofiled value instead of wandering.
//!
//! The fit is Levenberg–Marquardt on this penalised least squares problem, with forward
//! differences (a 1 % step of each factor) for the Jacobian; the noise scales are
//! estimated from the residuals and the fit repeated once with them. The uncertainty is
//! a **Laplace approximation** around that optimum: θ ~ N(θ̂, (JᵀJ)⁻¹) with J the
//! whitened Jacobian at θ̂. Why Laplace: every evaluation of the likelihood is a
//! simulation per design, and a Laplace posterior costs one Jacobian (4 simulations per
//! design) where a bootstrap or a sampler costs hundreds of fits; with three parameters
//! and a residual that is smooth in them the Gaussian is an adequate summary, and the
//! leave-one-out table below checks it out of sample. A factor is reported as
//! exp(θ̂) ± exp(θ̂)·sd(θ) (the delta method) with the 95 % interval exp(θ̂ ± 1.96 sd).
//!
//! **Leave one design out**: for each design, the profile is refitted without it
//! (warm-started at θ̂) and its L_R predicted, with the predictive sd
//! √(g Σ₋ᵢ gᵀ + σ_L²) (g the design's lift gradient). The same table gives the
//! unprofiled simulator's error, so "before and after calibration" is one comparison
//! on the same designs.

use serde::Serialize;
use std::thread;
use wing::Wing;
use wing::sim::{EngineKind, ProfileChoice, SimOptions, SimProfile, profile};
use wing::stroke::Stroke;

use crate::{Error, Result};

/// One measured transfer, as the calibration uses it.
#[derive(Debug, Clone)]
pub struct Observation {
    /// The store's transfer id.
    pub transfer_id: i64,
    /// A label for tables (the design's name or its source).
    pub label: String,
    /// The wing as built.
    pub wing: Wing,
    /// The simulation options of the measurement: its commanded stroke and cycles,
    /// no profile.
    pub options: SimOptions,
    /// Measured mean lift L_R, N.
    pub lift_mean_n: f64,
    /// Measured stroke amplitude, rad, when the recording was read.
    pub stroke_amplitude_rad: Option<f64>,
}

/// Settings of [`calibrate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// The simulation engine. Default chain.
    pub engine: EngineKind,
    /// Levenberg–Marquardt iterations per fit, at most. Default 25.
    pub max_iterations: usize,
    /// Iterations of each leave-one-out refit (warm-started). Default 6.
    pub loo_iterations: usize,
    /// Compute the leave-one-out table. Default true.
    pub leave_one_out: bool,
    /// Threads for the simulations; 0 = every core. Default 0.
    pub threads: usize,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            engine: EngineKind::Chain,
            max_iterations: 25,
            loo_iterations: 6,
            leave_one_out: true,
            threads: 0,
        }
    }
}

/// Prior sd of each log factor.
const PRIOR_SD: f64 = 1.0;
/// Forward-difference step in log factor (1 %).
const STEP: f64 = 0.01;
/// Floors of the noise scales: 0.1 mN and 0.1 mrad.
const MIN_LIFT_SD_N: f64 = 1e-4;
const MIN_AMPLITUDE_SD_RAD: f64 = 1e-4;
/// The fewest designs a calibration accepts.
pub const MIN_OBSERVATIONS: usize = 3;

/// One fitted factor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// Point estimate exp(θ̂).
    pub value: f64,
    /// Its sd by the delta method, exp(θ̂)·sd(θ).
    pub sd: f64,
    /// 95 % interval exp(θ̂ ± 1.96 sd(θ)).
    pub interval_95: [f64; 2],
}

/// A design's row of the leave-one-out table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LooRow {
    /// The transfer.
    pub transfer_id: i64,
    /// Its label.
    pub label: String,
    /// Measured L_R, N.
    pub l_r_n: f64,
    /// The unprofiled simulator's L_S, N.
    pub l_s_n: f64,
    /// L_S under the profile fitted on every design, N.
    pub l_s_fit_n: f64,
    /// L_S under the profile fitted without this design, N.
    pub l_s_loo_n: f64,
    /// Predictive sd of that prediction, N.
    pub l_s_loo_sd_n: f64,
}

/// What a calibration found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// The factors, in the order of [`profile::PARAMETER_NAMES`].
    pub estimates: [Estimate; 3],
    /// Covariance of the log factors (Laplace).
    pub covariance_log: [[f64; 3]; 3],
    /// Estimated lift noise scale σ_L, N (what the profile does not explain).
    pub lift_sd_n: f64,
    /// Estimated stroke-amplitude noise scale σ_A, rad; `None` without recordings.
    pub amplitude_sd_rad: Option<f64>,
    /// Transfers fitted, in input order.
    pub transfers: Vec<i64>,
    /// Designs with a measured stroke amplitude.
    pub with_amplitude: usize,
    /// Levenberg–Marquardt iterations of the final fit.
    pub iterations: usize,
    /// The leave-one-out table (empty when not asked).
    pub loo: Vec<LooRow>,
    /// Root-mean-square error of L_R of the unprofiled simulator, N.
    pub rmse_unprofiled_n: f64,
    /// Root-mean-square error of L_R of the leave-one-out predictions, N.
    pub rmse_loo_n: Option<f64>,
    /// The method, in one sentence.
    pub method: String,
}

impl Calibration {
    /// The fitted profile with the store id `id`.
    pub fn profile(&self, id: u64) -> SimProfile {
        SimProfile::from_values(id, self.estimates.map(|e| e.value))
    }
}

/// The first-harmonic amplitude of `angle_rad` sampled at `t_s`, at `frequency_hz`,
/// over a window of whole periods (the caller chooses it): 2/N · |Σ φ e^(−iωt)|.
pub fn stroke_amplitude_rad(t_s: &[f64], angle_rad: &[f64], frequency_hz: f64) -> Option<f64> {
    if t_s.len() != angle_rad.len()
        || t_s.len() < 8
        || !(frequency_hz.is_finite() && frequency_hz > 0.0)
    {
        return None;
    }
    let w = std::f64::consts::TAU * frequency_hz;
    let (mut c, mut s) = (0.0, 0.0);
    for (t, a) in t_s.iter().zip(angle_rad) {
        c += a * (w * t).cos();
        s += a * (w * t).sin();
    }
    let amp = 2.0 / t_s.len() as f64 * c.hypot(s);
    amp.is_finite().then_some(amp)
}

/// The commanded amplitude of a stroke (a revolving stroke has none).
pub fn commanded_amplitude_rad(stroke: &Stroke) -> Option<f64> {
    match *stroke {
        Stroke::Sinusoid { amplitude_rad, .. } | Stroke::Triangle { amplitude_rad, .. } => {
            Some(amplitude_rad.abs())
        }
        Stroke::Revolve { .. } => None,
    }
}

/// Fit a profile to `obs` (see the module docs).
pub fn calibrate(obs: &[Observation], opts: &CalibrationOptions) -> Result<Calibration> {
    check_observations(obs)?;
    let problem = Problem::new(obs, opts);
    let unprofiled = problem.lifts(&[0.0; 3], None)?;
    let mut noise = problem.initial_noise(&unprofiled);
    let mut theta = [0.0; 3];
    let mut iterations = 0;
    for _pass in 0..2 {
        let fit = problem.fit(theta, &noise, opts.max_iterations, None)?;
        theta = fit.theta;
        iterations = fit.iterations;
        noise = problem.noise_at(&theta, &fit.lifts);
    }
    let fit = problem.fit(theta, &noise, 0, None)?;
    let covariance = laplace_covariance(&fit.jacobian)?;
    let loo = if opts.leave_one_out {
        problem.leave_one_out(&fit, &noise, &unprofiled)?
    } else {
        Vec::new()
    };
    let rmse = |pred: &mut dyn Iterator<Item = f64>| {
        let (mut s, mut n) = (0.0, 0);
        for (p, o) in pred.zip(obs) {
            s += (p - o.lift_mean_n).powi(2);
            n += 1;
        }
        (s / n as f64).sqrt()
    };
    let rmse_unprofiled_n = rmse(&mut unprofiled.iter().copied());
    let rmse_loo_n = (!loo.is_empty()).then(|| rmse(&mut loo.iter().map(|r| r.l_s_loo_n)));
    Ok(Calibration {
        estimates: std::array::from_fn(|j| estimate(fit.theta[j], covariance[j][j])),
        covariance_log: covariance,
        lift_sd_n: noise.lift_sd_n,
        amplitude_sd_rad: problem.with_amplitude().then_some(noise.amplitude_sd_rad),
        transfers: obs.iter().map(|o| o.transfer_id).collect(),
        with_amplitude: obs
            .iter()
            .filter(|o| o.stroke_amplitude_rad.is_some())
            .count(),
        iterations,
        loo,
        rmse_unprofiled_n,
        rmse_loo_n,
        method: "Levenberg-Marquardt on log factors (weak N(0,1) prior), Laplace \
                 approximation of the posterior, leave-one-design-out refits"
            .to_string(),
    })
}

fn check_observations(obs: &[Observation]) -> Result<()> {
    if obs.len() < MIN_OBSERVATIONS {
        return Err(Error::Precondition {
            reason: format!(
                "a calibration needs at least {MIN_OBSERVATIONS} measured transfers, got {}",
                obs.len()
            ),
        });
    }
    for o in obs {
        if !o.lift_mean_n.is_finite() {
            return Err(Error::invalid(
                format!("transfer {}", o.transfer_id),
                "its measured lift is not a finite number",
            ));
        }
        if o.options.profile.is_some() {
            return Err(Error::invalid(
                format!("transfer {}", o.transfer_id),
                "observations are simulated without a profile; the calibration adds one",
            ));
        }
        if let Some(a) = o.stroke_amplitude_rad
            && !(a.is_finite() && a > 0.0)
        {
            return Err(Error::invalid(
                format!("transfer {}", o.transfer_id),
                format!("measured stroke amplitude {a} is not a positive number"),
            ));
        }
    }
    Ok(())
}

fn estimate(theta: f64, var: f64) -> Estimate {
    let sd = var.max(0.0).sqrt();
    Estimate {
        value: theta.exp(),
        sd: theta.exp() * sd,
        interval_95: [(theta - 1.96 * sd).exp(), (theta + 1.96 * sd).exp()],
    }
}

/// One row of a Jacobian: the derivatives by the three log factors.
type Row3 = [f64; 3];

/// The noise scales the residuals are divided by.
#[derive(Debug, Clone, Copy)]
struct Noise {
    lift_sd_n: f64,
    amplitude_sd_rad: f64,
}

/// A fit's optimum and what was computed there.
struct Fit {
    theta: [f64; 3],
    lifts: Vec<f64>,
    /// Whitened Jacobian of every residual (prior rows included), rows × 3.
    jacobian: Vec<[f64; 3]>,
    iterations: usize,
}

/// The observations and how to simulate them.
struct Problem<'a> {
    obs: &'a [Observation],
    engine: EngineKind,
    threads: usize,
    loo_iterations: usize,
    bounds: [(f64, f64); 3],
}

impl<'a> Problem<'a> {
    fn new(obs: &'a [Observation], opts: &CalibrationOptions) -> Self {
        let threads = if opts.threads == 0 {
            thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            opts.threads
        };
        Problem {
            obs,
            engine: opts.engine,
            threads,
            loo_iterations: opts.loo_iterations,
            bounds: profile::PARAMETER_RANGES.map(|(lo, hi)| (lo.ln(), hi.ln())),
        }
    }

    fn with_amplitude(&self) -> bool {
        self.obs.iter().any(|o| o.stroke_amplitude_rad.is_some())
    }

    /// Simulated mean lift of every design (but `skip`) under the factors exp(θ).
    fn lifts(&self, theta: &[f64; 3], skip: Option<usize>) -> Result<Vec<f64>> {
        let profile = SimProfile::from_values(0, theta.map(f64::exp));
        let simulate = |o: &Observation| -> Result<f64> {
            let options = SimOptions {
                profile: Some(ProfileChoice::Resolved(profile)),
                ..o.options
            };
            // The farm's evaluations are panic-guarded; so are the calibration's.
            let run = || wing::sim::simulate(self.engine, &o.wing, &options);
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(run))
                .unwrap_or_else(|_| Err(wing::Error::Unstable("the simulation panicked".into())))
                .map(|r| r.mean_lift_n)
                .map_err(|e| Error::Precondition {
                    reason: format!(
                        "transfer {} ({}) cannot be simulated under stroke gain {:.3}, force \
                         scale {:.3}, twist stiffness scale {:.3}: {e}",
                        o.transfer_id,
                        o.label,
                        profile.stroke_gain,
                        profile.aero_force_scale,
                        profile.twist_stiffness_scale
                    ),
                })
        };
        let chosen: Vec<&Observation> = self
            .obs
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != skip)
            .map(|(_, o)| o)
            .collect();
        par_map(&chosen, self.threads, |o| simulate(o))
            .into_iter()
            .collect()
    }

    fn initial_noise(&self, unprofiled: &[f64]) -> Noise {
        let spread = self
            .obs
            .iter()
            .zip(unprofiled)
            .map(|(o, s)| (o.lift_mean_n - s).abs())
            .fold(0.0, f64::max);
        Noise {
            lift_sd_n: (0.1 * spread).max(MIN_LIFT_SD_N),
            amplitude_sd_rad: 0.01,
        }
    }

    /// Noise scales re-estimated from the residuals at θ (RSS over the degrees of
    /// freedom of each group).
    fn noise_at(&self, theta: &[f64; 3], lifts: &[f64]) -> Noise {
        let n = self.obs.len() as f64;
        let rss: f64 = self
            .obs
            .iter()
            .zip(lifts)
            .map(|(o, s)| (o.lift_mean_n - s).powi(2))
            .sum();
        let g = theta[0].exp();
        let amps: Vec<f64> = self
            .obs
            .iter()
            .filter_map(|o| {
                Some(o.stroke_amplitude_rad? - g * commanded_amplitude_rad(&o.options.stroke)?)
            })
            .collect();
        let amp_rss: f64 = amps.iter().map(|r| r * r).sum();
        Noise {
            lift_sd_n: (rss / (n - 2.0).max(1.0)).sqrt().max(MIN_LIFT_SD_N),
            amplitude_sd_rad: (amp_rss / (amps.len() as f64 - 1.0).max(1.0))
                .sqrt()
                .max(MIN_AMPLITUDE_SD_RAD),
        }
    }

    /// The observations used when `skip` is left out.
    fn used(&self, skip: Option<usize>) -> impl Iterator<Item = &Observation> {
        self.obs
            .iter()
            .enumerate()
            .filter(move |(i, _)| Some(*i) != skip)
            .map(|(_, o)| o)
    }

    /// Whitened residuals at θ given the designs' simulated lifts.
    fn residuals(
        &self,
        theta: &[f64; 3],
        lifts: &[f64],
        noise: &Noise,
        skip: Option<usize>,
    ) -> Vec<f64> {
        let used: Vec<&Observation> = self.used(skip).collect();
        let mut r: Vec<f64> = used
            .iter()
            .zip(lifts)
            .map(|(o, s)| (o.lift_mean_n - s) / noise.lift_sd_n)
            .collect();
        let g = theta[0].exp();
        r.extend(used.iter().filter_map(|o| {
            let a = o.stroke_amplitude_rad?;
            let cmd = commanded_amplitude_rad(&o.options.stroke)?;
            Some((a - g * cmd) / noise.amplitude_sd_rad)
        }));
        r.extend(theta.iter().map(|t| t / PRIOR_SD));
        r
    }

    /// Whitened Jacobian (of the residuals) and the lift gradients at θ.
    fn jacobian(
        &self,
        theta: &[f64; 3],
        lifts: &[f64],
        noise: &Noise,
        skip: Option<usize>,
    ) -> Result<(Vec<Row3>, Vec<Row3>)> {
        let base = self.residuals(theta, lifts, noise, skip);
        let mut jac = vec![[0.0; 3]; base.len()];
        let mut grads = vec![[0.0; 3]; lifts.len()];
        for j in 0..3 {
            let mut t = *theta;
            // Step inwards at the upper bound so the trial stays in range.
            let h = if t[j] + STEP > self.bounds[j].1 {
                -STEP
            } else {
                STEP
            };
            t[j] += h;
            let l = self.lifts(&t, skip)?;
            let r = self.residuals(&t, &l, noise, skip);
            for (row, (a, b)) in jac.iter_mut().zip(r.iter().zip(&base)) {
                row[j] = (a - b) / h;
            }
            for (g, (a, b)) in grads.iter_mut().zip(l.iter().zip(lifts)) {
                g[j] = (a - b) / h;
            }
        }
        Ok((jac, grads))
    }

    /// Levenberg–Marquardt from `theta`, at most `max_iterations` steps; always returns
    /// the Jacobian at the point it ends on.
    fn fit(
        &self,
        mut theta: [f64; 3],
        noise: &Noise,
        max_iterations: usize,
        skip: Option<usize>,
    ) -> Result<Fit> {
        let mut lifts = self.lifts(&theta, skip)?;
        let cost = |t: &[f64; 3], l: &[f64]| -> f64 {
            self.residuals(t, l, noise, skip)
                .iter()
                .map(|r| r * r)
                .sum()
        };
        let mut c = cost(&theta, &lifts);
        let mut lambda = 1e-2;
        let mut iterations = 0;
        let (mut jac, _) = self.jacobian(&theta, &lifts, noise, skip)?;
        while iterations < max_iterations {
            iterations += 1;
            let r = self.residuals(&theta, &lifts, noise, skip);
            let Some(delta) = lm_step(&jac, &r, lambda) else {
                break;
            };
            let trial = std::array::from_fn(|j| {
                (theta[j] + delta[j]).clamp(self.bounds[j].0, self.bounds[j].1)
            });
            // A profile a design cannot be simulated under is a rejected step.
            let accepted = match self.lifts(&trial, skip) {
                Ok(l) => {
                    let ct = cost(&trial, &l);
                    (ct < c).then_some((l, ct))
                }
                Err(_) => None,
            };
            match accepted {
                Some((l, ct)) => {
                    let small = delta.iter().all(|d| d.abs() < 1e-4) || (c - ct) < 1e-10 * c;
                    theta = trial;
                    lifts = l;
                    c = ct;
                    lambda = (lambda / 3.0).max(1e-9);
                    (jac, _) = self.jacobian(&theta, &lifts, noise, skip)?;
                    if small {
                        break;
                    }
                }
                None => {
                    lambda *= 4.0;
                    if lambda > 1e8 {
                        break;
                    }
                }
            }
        }
        Ok(Fit {
            theta,
            lifts,
            jacobian: jac,
            iterations,
        })
    }

    fn leave_one_out(&self, full: &Fit, noise: &Noise, unprofiled: &[f64]) -> Result<Vec<LooRow>> {
        let mut rows = Vec::with_capacity(self.obs.len());
        for (i, o) in self.obs.iter().enumerate() {
            let fit = self.fit(full.theta, noise, self.loo_iterations, Some(i))?;
            let cov = laplace_covariance(&fit.jacobian)?;
            let single = Problem {
                obs: std::slice::from_ref(o),
                ..*self
            };
            let l = single.lifts(&fit.theta, None)?[0];
            let (_, g) = single.jacobian(&fit.theta, &[l], noise, None)?;
            let var = quad(&g[0], &cov) + noise.lift_sd_n.powi(2);
            rows.push(LooRow {
                transfer_id: o.transfer_id,
                label: o.label.clone(),
                l_r_n: o.lift_mean_n,
                l_s_n: unprofiled[i],
                l_s_fit_n: full.lifts[i],
                l_s_loo_n: l,
                l_s_loo_sd_n: var.sqrt(),
            });
        }
        Ok(rows)
    }
}

/// The Levenberg–Marquardt step: (JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr.
fn lm_step(jac: &[[f64; 3]], r: &[f64], lambda: f64) -> Option<[f64; 3]> {
    let (jtj, jtr) = normal_equations(jac, r);
    let mut a = jtj;
    for (k, row) in a.iter_mut().enumerate() {
        row[k] += lambda * jtj[k][k].max(1e-12);
    }
    let m = nalgebra::Matrix3::from_fn(|i, j| a[i][j]);
    let b = nalgebra::Vector3::from_fn(|i, _| -jtr[i]);
    let x = m.lu().solve(&b)?;
    x.iter().all(|v| v.is_finite()).then(|| [x[0], x[1], x[2]])
}

fn normal_equations(jac: &[[f64; 3]], r: &[f64]) -> ([[f64; 3]; 3], [f64; 3]) {
    let mut jtj = [[0.0; 3]; 3];
    let mut jtr = [0.0; 3];
    for (row, ri) in jac.iter().zip(r) {
        for i in 0..3 {
            jtr[i] += row[i] * ri;
            for j in 0..3 {
                jtj[i][j] += row[i] * row[j];
            }
        }
    }
    (jtj, jtr)
}

/// (JᵀJ)⁻¹ of a whitened Jacobian: the Laplace covariance of θ.
fn laplace_covariance(jac: &[[f64; 3]]) -> Result<[[f64; 3]; 3]> {
    let (jtj, _) = normal_equations(jac, &vec![0.0; jac.len()]);
    let m = nalgebra::Matrix3::from_fn(|i, j| jtj[i][j]);
    let inv = m.try_inverse().ok_or_else(|| Error::Precondition {
        reason: "the calibration's Hessian is singular: the transfers do not determine the \
                 profile"
            .to_string(),
    })?;
    Ok(std::array::from_fn(|i| {
        std::array::from_fn(|j| inv[(i, j)])
    }))
}

fn quad(g: &[f64; 3], cov: &[[f64; 3]; 3]) -> f64 {
    (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| g[i] * cov[i][j] * g[j])
        .sum()
}

/// `f` over `items` on up to `threads` threads, results in input order.
fn par_map<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let chunk = items.len().div_ceil(threads.max(1)).max(1);
    thread::scope(|s| {
        let handles: Vec<_> = items
            .chunks(chunk)
            .map(|c| s.spawn(|| c.iter().map(&f).collect::<Vec<R>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a calibration thread panicked"))
            .collect()
    })
}
