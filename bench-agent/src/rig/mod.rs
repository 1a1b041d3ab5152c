//! The force rig behind one trait: what a run needs ([`MeasurePlan`]), what the rig allows
//! ([`RigLimits`]), what a run produces ([`Recording`]), and the drivers.
//!
//! # Layout
//!
//! * [`emulated`] — an emulated rig needing no hardware: a "reality" model distinct from
//!   the worker's simulator, producing raw samples at the rig's rate. Everything it
//!   produces is labelled `emulated: true`.
//! * [`hardware`] — the real rig: the serial rig controller ([`serial`]) plus a
//!   force/torque sensor ([`netft`] over UDP, or [`daq`] voltages with the ATI matrix).
//! * [`loads`] — a design's predicted peak loads on the sensor and actuator, checked
//!   at submit, and the mounting geometry every rig's channels follow.
//! * [`safety`] — the per-sample guard every rig runs inside [`Rig::measure`]: force
//!   limit, saturation, garbage, sensor timeout.
//! * [`sensor`] — the [`sensor::ForceSensor`] trait the hardware rig reads, shared by the
//!   Net F/T and DAQ drivers.
//!
//! # A run
//!
//! [`Rig::measure`] is blocking (the agent calls it in `spawn_blocking`):
//!
//! 1. **tare** — `tare_s` with the actuator idle: the no-load window (bias);
//! 2. **settle** — `settle_cycles` stroke cycles, recorded but not measured;
//! 3. **measure** — `cycles` stroke cycles, then 1.25 periods more as a margin so the
//!    last cycle is complete whatever the stroke's phase and the tracking lag;
//! 4. **post-tare** — the actuator stopped, `tare_s` more with no load, so a slow bias
//!    drift can be removed by interpolating the bias between the two windows.
//!
//! On any error or abort the actuator is stopped before `measure` returns.

pub mod daq;
pub mod emulated;
pub mod hardware;
pub mod loads;
pub mod netft;
pub mod safety;
pub mod sensor;
pub mod serial;

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{Error, Result};
pub use emulated::EmulatedConfig;
pub use hardware::HardwareConfig;
use wing::Wing;
use wing::stroke::Stroke;

/// Names of the six force/torque channels, in [`Recording::ft`] order.
pub const FT_CHANNELS: [&str; 6] = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"];

/// What the rig allows, whatever a job asks. Checked at submit and again before a run
/// ([`RigLimits::check`]); the force limit is also enforced per sample during the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigLimits {
    /// Largest stroke amplitude, rad. Default 60° (1.0472): the paper's rig ran ±40°.
    pub max_amplitude_rad: f64,
    /// Largest stroke frequency, Hz. Default 10 (the paper ran 5 Hz; the solenoid's
    /// bandwidth and the wing's inertia loads grow as f²).
    pub max_frequency_hz: f64,
    /// Largest wing reach (root offset + span) that fits the rig's enclosure, m.
    /// Default 0.55 (the paper's largest transferred design is 526 mm).
    pub max_span_m: f64,
    /// Largest |Fx|, |Fy| or |Fz| accepted during a run, N; beyond it the run is aborted.
    /// Default 10 N (below a Nano17 SI-12-0.12's 12 N / 17 N ranges).
    pub max_force_n: f64,
    /// Largest number of measured cycles (settle cycles included). Default 1000.
    pub max_cycles: u32,
    /// Refuse, at submit, a design whose predicted drive torque exceeds the actuator's
    /// capacity (when the rig knows it). Default false: the job is accepted with a
    /// warning, since a saturating actuator loses amplitude and that is part of the
    /// gap the rig measures ([`loads`]).
    pub refuse_actuator_overload: bool,
}

impl Default for RigLimits {
    fn default() -> Self {
        RigLimits {
            max_amplitude_rad: 60.0 * PI / 180.0,
            max_frequency_hz: 10.0,
            max_span_m: 0.55,
            max_force_n: 10.0,
            max_cycles: 1000,
            refuse_actuator_overload: false,
        }
    }
}

impl RigLimits {
    /// Check the limits themselves (finite, positive).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("limits.max_amplitude_rad", self.max_amplitude_rad),
            ("limits.max_frequency_hz", self.max_frequency_hz),
            ("limits.max_span_m", self.max_span_m),
            ("limits.max_force_n", self.max_force_n),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::config(name, format!("{v} must be finite and > 0")));
            }
        }
        if self.max_amplitude_rad > PI {
            return Err(Error::config(
                "limits.max_amplitude_rad",
                format!("{} exceeds pi", self.max_amplitude_rad),
            ));
        }
        if self.max_cycles == 0 {
            return Err(Error::config("limits.max_cycles", "must be >= 1"));
        }
        Ok(())
    }

    /// Refuse a job beyond the rig: the wing and stroke must be valid, the stroke a
    /// sinusoid or a triangle within the amplitude and frequency limits (the rig cannot
    /// revolve), the wing must fit, the cycles must be within `max_cycles`, the plan's
    /// own fields sane. The error names the limit and says what was asked.
    pub fn check(&self, wing: &Wing, plan: &MeasurePlan) -> Result<()> {
        self.validate()?;
        wing.validate()?;
        plan.validate()?;
        let Some((a, f)) = amplitude_frequency(&plan.stroke) else {
            return Err(Error::Limit {
                limit: "max_amplitude_rad",
                reason: "a revolving stroke is unbounded in angle; the rig's actuator \
                         only oscillates (use a sinusoid or a triangle)"
                    .into(),
            });
        };
        if a > self.max_amplitude_rad {
            return Err(Error::Limit {
                limit: "max_amplitude_rad",
                reason: format!(
                    "stroke amplitude {a:.4} rad ({:.1}°) exceeds {:.4} rad ({:.1}°)",
                    a.to_degrees(),
                    self.max_amplitude_rad,
                    self.max_amplitude_rad.to_degrees()
                ),
            });
        }
        if f > self.max_frequency_hz {
            return Err(Error::Limit {
                limit: "max_frequency_hz",
                reason: format!(
                    "stroke frequency {f} Hz exceeds {} Hz",
                    self.max_frequency_hz
                ),
            });
        }
        let reach = wing.root_offset_m + wing.span_m();
        if reach > self.max_span_m {
            return Err(Error::Limit {
                limit: "max_span_m",
                reason: format!(
                    "wing reach (root offset + span) {reach:.4} m exceeds {} m",
                    self.max_span_m
                ),
            });
        }
        let cycles = u64::from(plan.cycles) + u64::from(plan.settle_cycles);
        if cycles > u64::from(self.max_cycles) {
            return Err(Error::Limit {
                limit: "max_cycles",
                reason: format!(
                    "{} measured + {} settle cycles = {cycles} exceeds {}",
                    plan.cycles, plan.settle_cycles, self.max_cycles
                ),
            });
        }
        Ok(())
    }
}

/// What one run does. Build with [`MeasurePlan::new`] or struct update from
/// [`MeasurePlan::default`] (fields may be added).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurePlan {
    /// The commanded stroke. Default: 5 Hz sinusoid, ±40°.
    pub stroke: Stroke,
    /// Measured cycles, ≥ 1. Default 5 (the paper's lift is the mean over 5 cycles).
    pub cycles: u32,
    /// Cycles run before measuring (start-up transient), recorded but not measured.
    /// Default 3.
    pub settle_cycles: u32,
    /// Length of each no-load window (before the run and after it), s, in [0.05, 60].
    /// Default 0.5.
    pub tare_s: f64,
    /// Identity of the physical build (the agent passes the job id): the emulated rig
    /// draws its manufacturing tolerances from it, so re-measuring the same build sees
    /// the same wing and a new job sees a new one. Ignored by real hardware. Default 0.
    pub build_seed: u64,
}

impl Default for MeasurePlan {
    fn default() -> Self {
        MeasurePlan {
            stroke: Stroke::default(),
            cycles: 5,
            settle_cycles: 3,
            tare_s: 0.5,
            build_seed: 0,
        }
    }
}

impl MeasurePlan {
    /// A plan with `stroke`, `cycles` and the defaults for the rest.
    pub fn new(stroke: Stroke, cycles: u32) -> Self {
        MeasurePlan {
            stroke,
            cycles,
            ..MeasurePlan::default()
        }
    }

    /// Check the plan's own fields (not the rig's limits; see [`RigLimits::check`]).
    pub fn validate(&self) -> Result<()> {
        self.stroke.validate()?;
        if self.cycles == 0 {
            return Err(Error::config("plan.cycles", "at least one measured cycle"));
        }
        if !(self.tare_s.is_finite() && (0.05..=60.0).contains(&self.tare_s)) {
            return Err(Error::config(
                "plan.tare_s",
                format!("{} s is outside [0.05, 60]", self.tare_s),
            ));
        }
        Ok(())
    }

    /// Duration of the stroke part (settle + measured + a 1.25-period margin), s.
    pub fn stroke_duration_s(&self) -> f64 {
        self.stroke.period_s() * (f64::from(self.settle_cycles) + f64::from(self.cycles) + 1.25)
    }
}

/// What a rig is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigInfo {
    /// Human-readable name, e.g. `emulated (seed 7)` or `controller /dev/ttyACM0 + net_ft 192.168.1.1`.
    pub name: String,
    /// True for the emulated rig: its results must never be shown as real.
    pub emulated: bool,
    /// Force/torque sample rate, Hz.
    pub sample_rate_hz: f64,
    /// The limits this rig enforces.
    pub limits: RigLimits,
    /// The sensor's calibrated range per channel (Fx, Fy, Fz in N; Tx, Ty, Tz in N·m).
    pub sensor_range: [f64; 6],
    /// The actuator's peak torque at the stroke shaft, N·m, when the rig knows it.
    pub actuator_torque_nm: Option<f64>,
}

/// Progress of a run, reported through the `progress` callback of [`Rig::measure`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigEvent {
    /// Recording the no-load window.
    Taring,
    /// Running the settle cycles.
    Settling,
    /// Measuring: `done` of `of` cycles complete.
    Cycle {
        /// Cycles complete.
        done: u32,
        /// Cycles planned.
        of: u32,
    },
    /// The actuator has stopped (end of the stroke part).
    Stopped,
}

/// Set from any thread; the rig polls it during [`Rig::measure`], stops the actuator and
/// returns [`Error::Aborted`].
#[derive(Debug, Clone, Default)]
pub struct AbortFlag(Arc<AtomicBool>);

impl AbortFlag {
    /// A new, clear flag.
    pub fn new() -> Self {
        AbortFlag::default()
    }
    /// Request the abort.
    pub fn abort(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// Has an abort been requested?
    pub fn is_aborted(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    /// Clear the flag (for reuse by the next run).
    pub fn reset(&self) {
        self.0.store(false, Ordering::SeqCst);
    }
}

/// The raw data of one run, at the force sensor's rate; every vector has one entry per
/// sample. Layout in time: `tare_samples` | settle | measured | margin | `post_tare_samples`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Sample times, s since the start of the run (tare window included).
    pub t_s: Vec<f64>,
    /// Measured stroke angle (the position sensor), rad.
    pub stroke_rad: Vec<f64>,
    /// Fx Fy Fz (N), Tx Ty Tz (N·m) in the sensor frame, already calibrated (not tared).
    pub ft: Vec<[f64; 6]>,
    /// The first `tare_samples` samples are the no-load window before the run.
    pub tare_samples: usize,
    /// Samples after the tare window recorded while settling; not measured.
    pub settle_samples: usize,
    /// The last `post_tare_samples` samples are a no-load window after the actuator
    /// stopped (0 if none); used to remove bias drift.
    pub post_tare_samples: usize,
    /// Measured cycles commanded (the reduction uses the first this many complete
    /// cycles after the settle part).
    pub cycles: u32,
    /// True when an emulated rig produced it.
    pub emulated: bool,
    /// Actuator drive current, A, when measured.
    pub drive_current_a: Option<Vec<f64>>,
    /// Actuator drive voltage, V, when measured.
    pub drive_voltage_v: Option<Vec<f64>>,
}

impl Recording {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// A force rig. Implementations: [`emulated::EmulatedRig`], [`hardware::HardwareRig`].
pub trait Rig: Send {
    /// What this rig is.
    fn info(&self) -> RigInfo;

    /// Run `plan` on the mounted `wing` and return the raw recording. Blocking (call it in
    /// `spawn_blocking`). Checks the limits first ([`RigLimits::check`]); records the tare
    /// window, the settle cycles and the measured cycles; reports progress. On ANY error
    /// or abort the actuator is stopped before returning.
    fn measure(
        &mut self,
        wing: &Wing,
        plan: &MeasurePlan,
        abort: &AbortFlag,
        progress: &mut dyn FnMut(RigEvent),
    ) -> Result<Recording>;

    /// Stop the actuator now (idempotent). The agent calls it at start-up for a job found
    /// running, and whenever in doubt.
    fn stop_actuator(&mut self) -> Result<()>;

    /// What each mechanism of the rig's reality contributed to a run of `plan` on `wing`,
    /// when the rig can tell: the emulated rig's own physics can, a real rig cannot
    /// (`None`, the default). Blocking, like [`Rig::measure`].
    fn mechanisms(
        &self,
        _wing: &Wing,
        _plan: &MeasurePlan,
    ) -> Result<Option<emulated::MechanismBreakdown>> {
        Ok(None)
    }
}

/// Which rig the agent drives. TOML/JSON tagged by `kind`:
/// `{ kind = "emulated", seed = 7 }` or `{ kind = "hardware", controller = {..}, sensor = {..} }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
// Built once per agent: the emulated variant's size (its physics parameters) is harmless.
#[allow(clippy::large_enum_variant)]
pub enum RigConfig {
    /// The emulated rig (no hardware).
    Emulated(EmulatedConfig),
    /// The real rig: serial controller + force/torque sensor.
    Hardware(HardwareConfig),
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig::Emulated(EmulatedConfig::default())
    }
}

impl RigConfig {
    /// True for the emulated rig.
    pub fn is_emulated(&self) -> bool {
        matches!(self, RigConfig::Emulated(_))
    }
}

/// Open the rig `cfg` describes, enforcing `limits` (validated here).
pub fn open_with_limits(cfg: &RigConfig, limits: RigLimits) -> Result<Box<dyn Rig>> {
    limits.validate()?;
    Ok(match cfg {
        RigConfig::Emulated(c) => Box::new(emulated::EmulatedRig::new(c.clone(), limits)?),
        RigConfig::Hardware(c) => Box::new(hardware::HardwareRig::open(c, limits)?),
    })
}

/// Open the rig `cfg` describes with the default [`RigLimits`].
pub fn open(cfg: &RigConfig) -> Result<Box<dyn Rig>> {
    open_with_limits(cfg, RigLimits::default())
}

/// A stroke's amplitude (rad, ≥ 0) and frequency (Hz); `None` for a revolving stroke.
pub(crate) fn amplitude_frequency(stroke: &Stroke) -> Option<(f64, f64)> {
    match *stroke {
        Stroke::Sinusoid {
            frequency_hz,
            amplitude_rad,
            ..
        }
        | Stroke::Triangle {
            frequency_hz,
            amplitude_rad,
            ..
        } => Some((amplitude_rad.abs(), frequency_hz)),
        Stroke::Revolve { .. } => None,
    }
}
