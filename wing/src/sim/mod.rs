//! The simulation engines behind one trait, and what they report.
//!
//! # Layout
//!
//! * [`chain`] — the default: reduced coordinates for the serial blade chain, the root
//!   angle prescribed exactly, spatial-vector RNEA + composite-rigid-body mass matrix,
//!   implicit springs, dampers and added mass.
//! * [`rapier`] — the general reference on rapier3d multibody joints (kinematic stroke
//!   joint, implicit joint springs, aerodynamics as external forces; ~15× slower than
//!   chain). It agrees with chain within 3 % on mean lift and 5 % on power and peak torque
//!   where both are converged in dt (`tests/physics_rapier.rs`).
//! * [`stop`] — the skin's pitch end-stops ([`PitchStop`]), which keep soft ribs from
//!   tumbling at stroke reversal.
//! * [`profile`] — simulator profiles ([`SimProfile`]): scale factors fitted to a rig's
//!   transfers, applied to a run's inputs.
//! * [`record`] — the per-step recorder both engines feed, which turns the time history
//!   into a [`SimResult`] identically for both.
//!
//! # Model common to both engines
//!
//! z up, gravity −9.81 m/s² along z (a documented option). The root rotates about z by
//! the stroke φ(t). Blade i hangs from its inboard neighbour (blade 0 from the root) by a
//! twist DOF about the parent's span axis, then a bend DOF about the twisted frame's chord
//! axis (z of the blade frame); each is a spring-damper at rest angle 0 or rigid; twist
//! joints and each blade's pitch relative to the root are also held by the skin's
//! end-stops ([`stop`]; both engines). Blade frame: origin on the spar at the inboard
//! edge, x along the span, y the plate normal, z up (the chord hangs along −z from
//! `+x̂0·c` to `−(1−x̂0)c`). A blade is a thin flat rectangle of its mass: centre of mass
//! at mid-span, mid-chord; inertia about it I_xx = m c²/12, I_yy = m (L² + c²)/12,
//! I_zz = m L²/12.
//!
//! # Outputs (SI)
//!
//! * lift: the vertical force the wing exerts on the base, tared by the static weight
//!   (what a biased force sensor reads): Σ aerodynamic z force (added mass included)
//!   minus the rate of change of the wing's vertical momentum. Mean lift = mean over the
//!   measured cycles of each cycle's mean; its cycle-to-cycle sample sd.
//! * drive power: mean of max(τφ̇, 0) — the paper's solenoid cannot regenerate, so
//!   energy returned by the wing is not credited. The signed mean is in [`Diagnostics`].
//! * peak drive torque: max |τ| about z; peak twist: max over blades of the blade's pitch
//!   relative to the root (the sum of the twist angles from the root to it).

pub mod chain;
pub mod profile;
pub mod rapier;
pub mod record;
pub mod stop;

use serde::{Deserialize, Serialize};

use crate::aero::AeroParams;
use crate::error::{Error, Result};
use crate::model::Wing;
use crate::stroke::Stroke;
pub use profile::{ProfileChoice, SimProfile};
pub use stop::PitchStop;

/// Version of the simulator's physics; part of every evaluation's config hash. Bump it
/// whenever a change can move any result. 1.2.0: the chain engine's multiply-adds fused
/// (`f64::mul_add`), a rounding-level change (relative change of mean lift ≤ 3e-6 over
/// the shipped wings and 200 random genotypes), but a change of bits.
pub const SIM_VERSION: &str = "wing-sim/1.2.0";

/// Which engine evaluates a wing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EngineKind {
    /// Reduced-coordinate chain solver (fast, default).
    #[default]
    Chain,
    /// rapier3d multibody (reference).
    Rapier,
}

impl EngineKind {
    /// The serde / CLI name: `"chain"` or `"rapier"`.
    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Chain => "chain",
            EngineKind::Rapier => "rapier",
        }
    }
}

impl std::str::FromStr for EngineKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "chain" => Ok(EngineKind::Chain),
            "rapier" => Ok(EngineKind::Rapier),
            other => Err(Error::invalid(
                "engine",
                format!("unknown engine {other:?}; use \"chain\" or \"rapier\""),
            )),
        }
    }
}

/// Standard gravity, m/s² (acts along −z).
pub const DEFAULT_GRAVITY_M_PER_S2: f64 = 9.81;

/// How to run one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimOptions {
    /// The prescribed stroke. Default: 5 Hz sinusoid, ±40°.
    pub stroke: Stroke,
    /// Time step in s, in [1e-6, 0.01]; rounded so that a stroke period holds a whole
    /// number of steps (at least 8). Default 0.001.
    pub dt_s: f64,
    /// Cycles simulated and discarded before measuring, ≤ 10 000. Default 5.
    pub warmup_cycles: u32,
    /// Cycles measured, in [1, 10 000]. Default 5 (the paper averaged over 5 cycles).
    pub cycles: u32,
    /// Keep the per-step time series in the result. Default false.
    pub record_series: bool,
    /// Aerodynamic parameters. Default [`AeroParams::default`].
    pub aero: AeroParams,
    /// Gravity magnitude in m/s², acting along −z, in [0, 100]. Default 9.81.
    pub gravity_m_per_s2: f64,
    /// The skin's pitch end-stops (both engines). Default [`PitchStop::default`].
    pub pitch_stop: PitchStop,
    /// A simulator profile ([`profile`]): a stored profile's id (`profile = 3`) or its
    /// parameters. Default none: the unprofiled simulator, whose hash it leaves as is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<ProfileChoice>,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            stroke: Stroke::default(),
            dt_s: 1e-3,
            warmup_cycles: 5,
            cycles: 5,
            record_series: false,
            aero: AeroParams::default(),
            gravity_m_per_s2: DEFAULT_GRAVITY_M_PER_S2,
            pitch_stop: PitchStop::default(),
            profile: None,
        }
    }
}

impl SimOptions {
    /// Check every option; returns the number of steps per stroke period.
    pub fn validate(&self) -> Result<usize> {
        self.stroke.validate()?;
        self.aero.validate()?;
        self.pitch_stop.validate()?;
        if let Some(p) = &self.profile {
            p.validate()?;
        }
        if !(self.dt_s.is_finite() && (1e-6..=0.01).contains(&self.dt_s)) {
            return Err(Error::invalid(
                "dt_s",
                format!("{} is outside [1e-6, 0.01] s", self.dt_s),
            ));
        }
        if self.cycles == 0 || self.cycles > 10_000 || self.warmup_cycles > 10_000 {
            return Err(Error::invalid(
                "cycles",
                "measured cycles must be in [1, 10000] and warm-up cycles in [0, 10000]",
            ));
        }
        let g = self.gravity_m_per_s2;
        if !(g.is_finite() && (0.0..=100.0).contains(&g)) {
            return Err(Error::invalid(
                "gravity_m_per_s2",
                format!("{g} is outside [0, 100]"),
            ));
        }
        let steps = (self.stroke.period_s() / self.dt_s).round();
        if steps < 8.0 {
            return Err(Error::invalid(
                "dt_s",
                format!(
                    "{} s leaves fewer than 8 steps per {} s stroke period",
                    self.dt_s,
                    self.stroke.period_s()
                ),
            ));
        }
        let total = steps * f64::from(self.cycles + self.warmup_cycles);
        if total > 2e8 {
            return Err(Error::invalid(
                "dt_s",
                format!("{total} steps is more than the 2e8 allowed"),
            ));
        }
        Ok(steps as usize)
    }

    /// The time step actually used: the period divided by a whole number of steps.
    pub fn effective_dt_s(&self, steps_per_cycle: usize) -> f64 {
        self.stroke.period_s() / steps_per_cycle as f64
    }
}

/// Engine-specific figures of merit of one run.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Diagnostics {
    /// Steps integrated (warm-up included).
    pub steps: u64,
    /// Time step used, s.
    pub dt_s: f64,
    /// Signed mean drive power ⟨τφ̇⟩ over the measured cycles, W.
    pub mean_signed_power_w: f64,
    /// Largest |joint twist angle| (one joint), rad.
    pub peak_joint_twist_rad: f64,
    /// Largest |bend angle| (one joint), rad.
    pub peak_bend_rad: f64,
    /// Largest |stroke angle error| of the root against the prescribed stroke, rad
    /// (0 for the chain engine, where the root is prescribed exactly).
    pub peak_stroke_error_rad: f64,
    /// Number of elastic DOFs simulated.
    pub dofs: usize,
}

/// Per-step time series of the measured cycles (on request).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Series {
    /// Time, s.
    pub t_s: Vec<f64>,
    /// Stroke angle, rad.
    pub stroke_rad: Vec<f64>,
    /// Tared vertical force on the base (lift), N.
    pub lift_n: Vec<f64>,
    /// Drive torque about z, N·m.
    pub torque_nm: Vec<f64>,
    /// Drive power τφ̇, W.
    pub power_w: Vec<f64>,
    /// Pitch of the tip blade relative to the root (sum of twists), rad.
    pub tip_pitch_rad: Vec<f64>,
}

/// What one evaluation reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimResult {
    /// Mean over the measured cycles of each cycle's mean lift, N.
    pub mean_lift_n: f64,
    /// Sample standard deviation of the per-cycle mean lift, N (0 for one cycle).
    pub lift_cycle_sd_n: f64,
    /// Mean drive power ⟨max(τφ̇, 0)⟩, W.
    pub mean_power_w: f64,
    /// Peak |drive torque|, N·m.
    pub peak_torque_nm: f64,
    /// Peak |blade pitch relative to the root|, rad.
    pub peak_twist_rad: f64,
    /// Each measured cycle's mean lift, N.
    pub cycle_lift_n: Vec<f64>,
    /// The engine that produced this result.
    pub engine: EngineKind,
    /// [`SIM_VERSION`].
    pub sim_version: &'static str,
    /// Engine diagnostics.
    pub diagnostics: Diagnostics,
    /// The time series, when [`SimOptions::record_series`] was set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<Series>,
}

/// A simulation engine.
pub trait Engine {
    /// Simulate `wing` under `opts`. Deterministic; a non-finite state is
    /// [`Error::Unstable`].
    fn simulate(&self, wing: &Wing, opts: &SimOptions) -> Result<SimResult>;
}

/// Simulate with the engine named by `kind`.
pub fn simulate(kind: EngineKind, wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
    match kind {
        EngineKind::Chain => chain::ChainEngine.simulate(wing, opts),
        EngineKind::Rapier => rapier::RapierEngine.simulate(wing, opts),
    }
}

/// A stable hash (FNV-1a 64, hex) of the engine kind, the options and [`SIM_VERSION`]:
/// two evaluations with the same hash used the same simulator configuration.
pub fn config_hash(kind: EngineKind, opts: &SimOptions) -> String {
    let text = serde_json::to_string(&(SIM_VERSION, kind, opts))
        .expect("SimOptions serialises: plain numbers and enums");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The simulator-version tag of an evaluation: `SIM_VERSION + "+" + config_hash(kind,
/// opts)`. The coordinator records it per campaign and on every evaluation, a worker
/// runs a job only if it would produce the same tag, and the cache matches on it. Under a
/// profile the tag ends in `+profile-ID`, so it says which (the hash alone already
/// differs).
pub fn sim_version(kind: EngineKind, opts: &SimOptions) -> String {
    let hash = config_hash(kind, opts);
    match &opts.profile {
        None => format!("{SIM_VERSION}+{hash}"),
        Some(p) => format!("{SIM_VERSION}+{hash}+profile-{}", p.id()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_documented_values() {
        let o = SimOptions::default();
        assert_eq!(o.dt_s, 0.001);
        assert_eq!((o.warmup_cycles, o.cycles), (5, 5));
        assert_eq!(o.gravity_m_per_s2, 9.81);
        assert_eq!(o.validate().expect("valid"), 200);
        let parsed: SimOptions = serde_json::from_str("{}").expect("parse");
        assert_eq!(parsed, o);
        assert_eq!(EngineKind::default(), EngineKind::Chain);
    }

    #[test]
    fn hash_depends_on_engine_and_options() {
        let o = SimOptions::default();
        let a = config_hash(EngineKind::Chain, &o);
        assert_eq!(a, config_hash(EngineKind::Chain, &o));
        assert_ne!(a, config_hash(EngineKind::Rapier, &o));
        assert_eq!(
            sim_version(EngineKind::Chain, &o),
            format!("{SIM_VERSION}+{a}")
        );
        let o2 = SimOptions { dt_s: 5e-4, ..o };
        assert_ne!(a, config_hash(EngineKind::Chain, &o2));
        // A profile changes the hash and names itself in the tag; none leaves both as
        // they were (the serialised options carry no profile key).
        assert!(!serde_json::to_string(&o).expect("json").contains("profile"));
        let p = SimOptions {
            profile: Some(ProfileChoice::Resolved(SimProfile::from_values(
                7,
                [0.9, 1.0, 1.0],
            ))),
            ..o
        };
        assert_ne!(config_hash(EngineKind::Chain, &p), a);
        assert!(sim_version(EngineKind::Chain, &p).ends_with("+profile-7"));
        let same_numbers_other_id = SimOptions {
            profile: Some(ProfileChoice::Resolved(SimProfile::from_values(
                8,
                [0.9, 1.0, 1.0],
            ))),
            ..o
        };
        assert_ne!(
            config_hash(EngineKind::Chain, &p),
            config_hash(EngineKind::Chain, &same_numbers_other_id)
        );
        assert!("rapier".parse::<EngineKind>().is_ok());
        assert!("bullet".parse::<EngineKind>().is_err());
    }

    #[test]
    fn bad_options_are_refused() {
        let o = SimOptions::default();
        assert!(SimOptions { dt_s: 0.0, ..o }.validate().is_err());
        assert!(SimOptions { cycles: 0, ..o }.validate().is_err());
        assert!(SimOptions { dt_s: 0.01, ..o }.validate().is_ok());
        let slow = SimOptions {
            stroke: Stroke::Sinusoid {
                frequency_hz: 50.0,
                amplitude_rad: 0.5,
                phase_rad: 0.0,
            },
            dt_s: 0.01,
            ..o
        };
        assert!(slow.validate().is_err(), "2 steps per period");
    }
}
