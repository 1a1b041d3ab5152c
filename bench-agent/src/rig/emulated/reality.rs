//! The emulated rig's "reality": the wing crate's quasi-steady simulator plus the effects
//! it leaves out, each documented with its source or assumption, each seeded.
//!
//! The model is evaluated once per run, for one steady stroke period, as a periodic
//! table of lift and drive torque against stroke phase; the rig then samples that table
//! at its own rate and adds the sensor's bias, drift and noise ([`super`]).
//!
//! | effect | model | default | source / assumption |
//! | --- | --- | --- | --- |
//! | manufacturing tolerance | each blade's twist and bend stiffness × e^(σ_k N(0,1)), its mass × (1 + σ_m N(0,1)), drawn once per build from `(seed, build_seed)` | σ_k = 0.10, σ_m = 0.05 | music wire (ASTM A228) shear modulus G, 79–83 GPa across suppliers' data sheets (`wing::fabrication::MUSIC_WIRE_SHEAR_MODULUS_PA`), and the supplier's wire diameter tolerance, which enters the stiffness as d⁴; σ_k = 0.10 is an assumption covering both; hand-cut Mylar and glue ±5 % (assumption) |
//! | actuator tracking lag | first-order lag τ of the closed loop on the commanded stroke: amplitude × 1/√(1+(ωτ)²), phase − atan(ωτ) at the stroke's fundamental (exact for a sinusoid; a triangle keeps its shape); the position record also carries the start-up transient e^(−t/τ) | τ = 2 ms | an assumption for a solenoid closed-loop on a laser sensor (bandwidth ≈ 80 Hz) |
//! | finite-span tip loss | the quasi-steady lift × η, η = ∫F c r² dr / ∫c r² dr with the Prandtl-like factor F(r) = (2/π) arccos(exp(−k (R − r)/c_tip)) | k = 1.5 | Prandtl's tip-loss function with the tip chord standing for the wake spacing; lift per span ∝ c r² for a revolving blade |
//! | wake capture | after each stroke reversal a lift pulse g · L_rms · exp(−½((t − t_rev − δ)/σ)²) | g = 0.3, δ = 0.04 T, σ = 0.03 T | Dickinson, Lehmann & Sane 1999 (Science 284): a force peak just after reversal as the wing meets its own wake; g, δ, σ are assumptions. L_rms is the rms of the quasi-steady lift, so a wing that makes no lift (a rigid vertical plate) gains none |
//!
//! So the emulated mean lift is `η · L_qs + wake_capture_mean_n` for the perturbed build
//! and lagged stroke ([`Reality::expected_mean_lift_n`]), a bounded and explainable
//! distance from the simulator's `L_S`.

use rand::RngExt;
use rand_chacha::ChaCha12Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result};
use wing::Wing;
use wing::sim::{EngineKind, SimOptions, SimResult};
use wing::stroke::Stroke;

/// Parameters of the reality model (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealityModel {
    /// σ_k: log-normal relative spread of every spring stiffness per build, in [0, 1].
    /// Default 0.10.
    pub stiffness_tolerance: f64,
    /// σ_m: relative spread of every blade mass per build, in [0, 0.5]. Default 0.05.
    pub mass_tolerance: f64,
    /// τ: first-order tracking lag of the actuator loop, s, in [0, 0.1]. Default 0.002.
    pub actuator_lag_s: f64,
    /// k of the tip-loss factor, in [0, 100]; 0 turns tip loss off. Default 1.5.
    pub tip_loss_decay: f64,
    /// g: wake-capture pulse height as a fraction of the rms quasi-steady lift, in [0, 2];
    /// 0 turns it off. Default 0.3.
    pub wake_capture_gain: f64,
    /// δ: delay of the pulse peak after reversal, fraction of a period, in [0, 0.5].
    /// Default 0.04.
    pub wake_capture_delay_periods: f64,
    /// σ: pulse width, fraction of a period, in (0, 0.25]. Default 0.03.
    pub wake_capture_width_periods: f64,
}

impl Default for RealityModel {
    fn default() -> Self {
        RealityModel {
            stiffness_tolerance: 0.10,
            mass_tolerance: 0.05,
            actuator_lag_s: 0.002,
            tip_loss_decay: 1.5,
            wake_capture_gain: 0.3,
            wake_capture_delay_periods: 0.04,
            wake_capture_width_periods: 0.03,
        }
    }
}

impl RealityModel {
    /// The model with every effect turned off: the emulated lift is then the
    /// simulator's (plus the sensor's noise, which is configured separately).
    pub fn none() -> Self {
        RealityModel {
            stiffness_tolerance: 0.0,
            mass_tolerance: 0.0,
            actuator_lag_s: 0.0,
            tip_loss_decay: 0.0,
            wake_capture_gain: 0.0,
            ..RealityModel::default()
        }
    }

    /// Check the documented ranges.
    pub fn validate(&self) -> Result<()> {
        let r = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(Error::config(
                    format!("rig.model.{name}"),
                    format!("{v} is outside [{lo}, {hi}]"),
                ))
            }
        };
        r("stiffness_tolerance", self.stiffness_tolerance, 0.0, 1.0)?;
        r("mass_tolerance", self.mass_tolerance, 0.0, 0.5)?;
        r("actuator_lag_s", self.actuator_lag_s, 0.0, 0.1)?;
        r("tip_loss_decay", self.tip_loss_decay, 0.0, 100.0)?;
        r("wake_capture_gain", self.wake_capture_gain, 0.0, 2.0)?;
        r(
            "wake_capture_delay_periods",
            self.wake_capture_delay_periods,
            0.0,
            0.5,
        )?;
        r(
            "wake_capture_width_periods",
            self.wake_capture_width_periods,
            1e-3,
            0.25,
        )
    }
}

/// One standard normal deviate (Box–Muller).
pub(crate) fn normal(rng: &mut ChaCha12Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// What one build's tolerances drew, per blade (multiplying factors).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BuildDraw {
    /// Twist-spring stiffness factor per blade.
    pub twist_stiffness: Vec<f64>,
    /// Bend-spring stiffness factor per blade.
    pub bend_stiffness: Vec<f64>,
    /// Mass factor per blade.
    pub mass: Vec<f64>,
}

/// The as-built wing: `wing` with the tolerances drawn from `rng`.
pub fn build(wing: &Wing, model: &RealityModel, rng: &mut ChaCha12Rng) -> (Wing, BuildDraw) {
    let mut w = wing.clone();
    let mut draw = BuildDraw {
        twist_stiffness: Vec::new(),
        bend_stiffness: Vec::new(),
        mass: Vec::new(),
    };
    for b in &mut w.blades {
        // Always draw all three so the streams do not depend on which joints are rigid.
        let kt = (model.stiffness_tolerance * normal(rng)).exp();
        let kb = (model.stiffness_tolerance * normal(rng)).exp();
        let m = (1.0 + model.mass_tolerance * normal(rng)).clamp(0.5, 1.5);
        if let Some(s) = &mut b.twist {
            s.stiffness_nm_per_rad *= kt;
        }
        if let Some(s) = &mut b.bend {
            s.stiffness_nm_per_rad *= kb;
        }
        b.mass_kg *= m;
        draw.twist_stiffness.push(kt);
        draw.bend_stiffness.push(kb);
        draw.mass.push(m);
    }
    (w, draw)
}

/// The stroke the wing actually follows: `commanded` through a first-order lag `lag_s`
/// (steady state at the fundamental; see the module table). Returns the stroke and the
/// lag's phase in rad.
pub fn lagged(commanded: &Stroke, lag_s: f64) -> (Stroke, f64) {
    let mut s = *commanded;
    let w = TAU / commanded.period_s();
    let phase = (w * lag_s).atan();
    let gain = 1.0 / (1.0 + (w * lag_s).powi(2)).sqrt();
    match &mut s {
        Stroke::Sinusoid {
            amplitude_rad,
            phase_rad,
            ..
        }
        | Stroke::Triangle {
            amplitude_rad,
            phase_rad,
            ..
        } => {
            *amplitude_rad *= gain;
            *phase_rad -= phase;
        }
        Stroke::Revolve { .. } => {}
    }
    (s, phase)
}

/// The tip-loss factor η of `wing` (1 when `decay` = 0).
pub fn tip_loss_factor(wing: &Wing, decay: f64) -> f64 {
    if decay <= 0.0 || wing.blades.is_empty() {
        return 1.0;
    }
    let tip_r = wing.root_offset_m + wing.span_m();
    let c_tip = wing.blades.last().map(|b| b.chord_m).unwrap_or(1.0);
    let (mut num, mut den) = (0.0, 0.0);
    for (b, r0) in wing.blades.iter().zip(wing.blade_root_radii_m()) {
        let k = 64;
        let dr = b.span_m / k as f64;
        for j in 0..k {
            let r = r0 + (j as f64 + 0.5) * dr;
            let w = b.chord_m * r * r * dr;
            let f = (2.0 / PI) * (-decay * (tip_r - r) / c_tip).exp().acos();
            num += f * w;
            den += w;
        }
    }
    if den > 0.0 { num / den } else { 1.0 }
}

/// One run's reality, as a periodic table over one steady stroke period.
#[derive(Debug, Clone)]
pub struct Reality {
    /// The as-built wing (tolerances applied).
    pub built: Wing,
    /// What the tolerances drew.
    pub draw: BuildDraw,
    /// The stroke actually followed (lagged).
    pub actual_stroke: Stroke,
    /// The simulator's result for the as-built wing on the actual stroke.
    pub sim: SimResult,
    /// Tip-loss factor η applied to the quasi-steady lift.
    pub tip_loss_factor: f64,
    /// Mean lift the wake-capture pulses add, N.
    pub wake_capture_mean_n: f64,
    /// Stroke period, s.
    pub period_s: f64,
    /// Lift (the `+z` force on the base, tared by the static weight) over one period at
    /// phase `k / len` of the period, N.
    pub lift_n: Vec<f64>,
    /// Drive torque about z over one period, N·m.
    pub torque_nm: Vec<f64>,
    /// Radius of the lift's centre (second moment of area radius), m: the lever arm of
    /// the emulated Tx, Ty and of the horizontal force from the torque.
    pub r2_m: f64,
}

impl Reality {
    /// Evaluate the model for `wing` commanded with `stroke`, drawing the build from
    /// `build_rng`, simulating with `engine`.
    pub fn evaluate(
        wing: &Wing,
        stroke: &Stroke,
        model: &RealityModel,
        engine: EngineKind,
        build_rng: &mut ChaCha12Rng,
    ) -> Result<Reality> {
        model.validate()?;
        let (built, draw) = build(wing, model, build_rng);
        let (actual_stroke, _) = lagged(stroke, model.actuator_lag_s);
        let period_s = stroke.period_s();
        let steps = 400usize;
        let opts = SimOptions {
            stroke: actual_stroke,
            dt_s: (period_s / steps as f64).clamp(1e-6, 0.01),
            warmup_cycles: 5,
            cycles: 1,
            record_series: true,
            ..SimOptions::default()
        };
        let sim = wing::sim::simulate(engine, &built, &opts)?;
        let series = sim.series.as_ref().ok_or_else(|| {
            Error::Wing(wing::Error::Unstable(
                "the simulator returned no time series".into(),
            ))
        })?;
        let n = series.lift_n.len().max(1);
        let eta = tip_loss_factor(&built, model.tip_loss_decay);
        let rms = (series.lift_n.iter().map(|l| l * l).sum::<f64>() / n as f64).sqrt();
        // Reversal phases: where the stroke rate changes sign within the period.
        let mut reversals = Vec::new();
        for k in 0..n {
            let u0 = k as f64 / n as f64 * period_s;
            let u1 = (k + 1) as f64 / n as f64 * period_s;
            let (r0, r1) = (
                actual_stroke.rate_rad_per_s(u0),
                actual_stroke.rate_rad_per_s(u1),
            );
            if r0 != 0.0 && r0.signum() != r1.signum() {
                reversals.push(u0 + (u1 - u0) * r0 / (r0 - r1));
            }
        }
        let (delay, width) = (
            model.wake_capture_delay_periods * period_s,
            model.wake_capture_width_periods * period_s,
        );
        let pulse = |u: f64| -> f64 {
            let mut sum = 0.0;
            for &tr in &reversals {
                for wrap in [-1.0, 0.0, 1.0] {
                    let d = (u - tr - delay - wrap * period_s) / width;
                    sum += (-0.5 * d * d).exp();
                }
            }
            model.wake_capture_gain * rms * sum
        };
        let mut lift_n = Vec::with_capacity(n);
        let mut wake_sum = 0.0;
        for (k, l) in series.lift_n.iter().enumerate() {
            let u = k as f64 / n as f64 * period_s;
            let p = pulse(u);
            wake_sum += p;
            lift_n.push(eta * l + p);
        }
        let r2_m = built.second_moment_radius_m();
        Ok(Reality {
            built,
            draw,
            actual_stroke,
            tip_loss_factor: eta,
            wake_capture_mean_n: wake_sum / n as f64,
            period_s,
            lift_n,
            torque_nm: series.torque_nm.clone(),
            r2_m,
            sim,
        })
    }

    /// `η · L_qs + wake_capture_mean_n`: the mean lift the emulated rig should measure
    /// (before sensor noise), N.
    pub fn expected_mean_lift_n(&self) -> f64 {
        self.tip_loss_factor * self.sim.mean_lift_n + self.wake_capture_mean_n
    }

    /// Lift and drive torque at `t_s` since the stroke started (periodic, linear
    /// interpolation in the table).
    pub fn at(&self, t_s: f64) -> (f64, f64) {
        let n = self.lift_n.len();
        let x = (t_s / self.period_s).rem_euclid(1.0) * n as f64;
        let i = (x.floor() as usize).min(n - 1);
        let j = (i + 1) % n;
        let f = x - i as f64;
        (
            self.lift_n[i] + f * (self.lift_n[j] - self.lift_n[i]),
            self.torque_nm[i] + f * (self.torque_nm[j] - self.torque_nm[i]),
        )
    }
}
