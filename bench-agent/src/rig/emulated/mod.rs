//! The emulated rig: no hardware, a "reality" distinct from the worker's simulator (by
//! default its own physics, [`physics`]: unsteady blade-element strips, ribs on their
//! own springs, membrane camber, the solenoid actuator; or, with `reality =
//! "quasi_steady"`, the simulator plus documented corrections, [`reality`]), a
//! force/torque sensor with bias, drift and noise, a position sensor, a
//! drive with measured voltage and current, and fault injection for tests.
//!
//! Every [`Recording`] it produces has `emulated: true`, and its [`RigInfo`] says so: its
//! results must never be stored or shown as real.
//!
//! # Sensor and drive (per run, drawn from `(seed, build_seed, run index)`)
//!
//! * The sensor sits under the stroke axis with its z axis up, so `Fz` is lift. Channels
//!   the simulator does not provide are approximations: the horizontal force is the drive
//!   torque over the wing's r₂ radius, along the stroke tangent
//!   (`Fx = −(τ/r₂) sin φ`, `Fy = (τ/r₂) cos φ`), the moments are the lift at r₂ along the
//!   span (`Tx = r₂ sin φ L`, `Ty = −r₂ cos φ L`) and `Tz = τ`.
//! * Each channel gets a constant bias ~ N(0, `bias_sd`) (the mounted wing's weight and
//!   the gauge offsets), a linear drift with rate ~ N(0, `drift_sd_per_s`) (thermal drift
//!   of the gauges) and white noise ~ N(0, `noise_sd`) per sample. Defaults: force bias
//!   0.05 N, drift 2e-4 N/s, noise 3 mN (a Nano17's Fz resolution is 1/320 N); torque
//!   bias 5e-4 N·m, drift 2e-6 N·m/s, noise 1.6e-5 N·m.
//! * The position sensor reads the actual (lagged) stroke plus N(0, 0.2 mrad) noise.
//! * The drive is a torque motor with torque constant k_t and winding resistance R:
//!   `I = τ / k_t`, `V = R I + k_t φ̇` (back EMF), plus 1 mA and 5 mV noise. Defaults
//!   k_t = 0.05 N·m/A, R = 4 Ω. V·I is the electrical input, larger than the mechanical
//!   τφ̇ by the copper loss R I².
//!
//! # Time
//!
//! `time_scale` = 1 runs in real time (an operator watching), 0 as fast as possible
//! (tests), anything between scales the wall-clock time. The abort flag is polled every
//! 10 ms of rig time, so an abort stops the actuator within 10 ms × `time_scale`.
//!
//! # Faults (for tests), in seconds of rig time from the start of the run
//!
//! `sensor_drop_after_s` (no more samples: [`Error::SensorLost`] after the guard's
//! timeout), `saturate_after_s` (the sensor reports saturation:
//! [`Error::SensorSaturated`]), `garbage_after_s` (every sample is NaN:
//! [`Error::SensorGarbage`]), `force_spike_after_s` (Fz jumps by 1.2 × `max_force_n`:
//! [`Error::ForceLimit`]).

pub mod actuator;
pub mod physics;
pub mod reality;

use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

use super::safety::{Guard, GuardConfig};
use super::{AbortFlag, MeasurePlan, Recording, Rig, RigEvent, RigInfo, RigLimits};
use crate::error::{Error, Result};
pub use physics::{MechanismBreakdown, PhysicalRun, PhysicsModel};
use reality::normal;
pub use reality::{Reality, RealityModel};
use wing::Wing;
use wing::sim::EngineKind;

/// The emulated sensor's and drive's parameters (see the module docs for the defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// Per-channel bias sd, force channels, N.
    pub force_bias_sd_n: f64,
    /// Per-channel bias sd, torque channels, N·m.
    pub torque_bias_sd_nm: f64,
    /// Per-channel drift-rate sd, force channels, N/s.
    pub force_drift_sd_n_per_s: f64,
    /// Per-channel drift-rate sd, torque channels, N·m/s.
    pub torque_drift_sd_nm_per_s: f64,
    /// White-noise sd per sample, force channels, N.
    pub force_noise_sd_n: f64,
    /// White-noise sd per sample, torque channels, N·m.
    pub torque_noise_sd_nm: f64,
    /// Position-sensor noise sd, rad.
    pub position_noise_sd_rad: f64,
    /// Drive torque constant k_t, N·m/A, > 0.
    pub torque_constant_nm_per_a: f64,
    /// Drive winding resistance R, Ω, ≥ 0.
    pub resistance_ohm: f64,
    /// Current-measurement noise sd, A.
    pub current_noise_sd_a: f64,
    /// Voltage-measurement noise sd, V.
    pub voltage_noise_sd_v: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel {
            force_bias_sd_n: 0.05,
            torque_bias_sd_nm: 5e-4,
            force_drift_sd_n_per_s: 2e-4,
            torque_drift_sd_nm_per_s: 2e-6,
            force_noise_sd_n: 3e-3,
            torque_noise_sd_nm: 1.6e-5,
            position_noise_sd_rad: 2e-4,
            torque_constant_nm_per_a: 0.05,
            resistance_ohm: 4.0,
            current_noise_sd_a: 1e-3,
            voltage_noise_sd_v: 5e-3,
        }
    }
}

impl SensorModel {
    /// A noiseless, bias-free sensor (for tests of the model alone).
    pub fn ideal() -> Self {
        SensorModel {
            force_bias_sd_n: 0.0,
            torque_bias_sd_nm: 0.0,
            force_drift_sd_n_per_s: 0.0,
            torque_drift_sd_nm_per_s: 0.0,
            force_noise_sd_n: 0.0,
            torque_noise_sd_nm: 0.0,
            position_noise_sd_rad: 0.0,
            current_noise_sd_a: 0.0,
            voltage_noise_sd_v: 0.0,
            ..SensorModel::default()
        }
    }

    fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("force_bias_sd_n", self.force_bias_sd_n),
            ("torque_bias_sd_nm", self.torque_bias_sd_nm),
            ("force_drift_sd_n_per_s", self.force_drift_sd_n_per_s),
            ("torque_drift_sd_nm_per_s", self.torque_drift_sd_nm_per_s),
            ("force_noise_sd_n", self.force_noise_sd_n),
            ("torque_noise_sd_nm", self.torque_noise_sd_nm),
            ("position_noise_sd_rad", self.position_noise_sd_rad),
            ("resistance_ohm", self.resistance_ohm),
            ("current_noise_sd_a", self.current_noise_sd_a),
            ("voltage_noise_sd_v", self.voltage_noise_sd_v),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::config(
                    format!("rig.sensor.{name}"),
                    format!("{v} must be finite and >= 0"),
                ));
            }
        }
        let kt = self.torque_constant_nm_per_a;
        if !(kt.is_finite() && kt > 0.0) {
            return Err(Error::config(
                "rig.sensor.torque_constant_nm_per_a",
                format!("{kt} must be finite and > 0"),
            ));
        }
        Ok(())
    }
}

/// Fault injection (tests): rig time from the start of the run at which each starts.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    /// The sensor stops streaming.
    pub sensor_drop_after_s: Option<f64>,
    /// The sensor reports saturation.
    pub saturate_after_s: Option<f64>,
    /// Every sample is NaN.
    pub garbage_after_s: Option<f64>,
    /// Fz jumps by 1.2 × the rig's `max_force_n`.
    pub force_spike_after_s: Option<f64>,
}

/// Which reality the emulated rig measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RealityKind {
    /// The rig's own physics ([`physics`]): unsteady strips, ribs on springs, membrane
    /// camber, the solenoid actuator. The default.
    #[default]
    Physical,
    /// The simulator plus documented corrections ([`reality`]), parameters `[rig.model]`.
    QuasiSteady,
}

/// Configuration of the emulated rig (`kind = "emulated"` in the agent's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatedConfig {
    /// Seed of every random draw (with the plan's `build_seed` and the run index).
    /// Default 1.
    pub seed: u64,
    /// Force/torque sample rate, Hz, in [100, 100000]. Default 10000.
    pub sample_rate_hz: f64,
    /// Wall-clock seconds per rig second, in [0, 100]: 1 = real time, 0 = as fast as
    /// possible. Default 1.
    pub time_scale: f64,
    /// The simulator engine inside the reality model. Default chain.
    pub engine: EngineKind,
    /// Which reality: `"physical"` (default) or `"quasi_steady"`.
    pub reality: RealityKind,
    /// The physical reality's parameters (used when `reality = "physical"`).
    pub physics: PhysicsModel,
    /// The quasi-steady reality's corrections (used when `reality = "quasi_steady"`).
    pub model: RealityModel,
    /// The sensor and drive.
    pub sensor: SensorModel,
    /// The safety guard (timeout, ranges, garbage limits).
    pub guard: GuardConfig,
    /// Fault injection.
    pub faults: Faults,
}

impl Default for EmulatedConfig {
    fn default() -> Self {
        EmulatedConfig {
            seed: 1,
            sample_rate_hz: 10_000.0,
            time_scale: 1.0,
            engine: EngineKind::Chain,
            reality: RealityKind::Physical,
            physics: PhysicsModel::default(),
            model: RealityModel::default(),
            sensor: SensorModel::default(),
            guard: GuardConfig::default(),
            faults: Faults::default(),
        }
    }
}

impl EmulatedConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<()> {
        if !(self.sample_rate_hz.is_finite() && (100.0..=100_000.0).contains(&self.sample_rate_hz))
        {
            return Err(Error::config(
                "rig.sample_rate_hz",
                format!("{} Hz is outside [100, 100000]", self.sample_rate_hz),
            ));
        }
        if !(self.time_scale.is_finite() && (0.0..=100.0).contains(&self.time_scale)) {
            return Err(Error::config(
                "rig.time_scale",
                format!("{} is outside [0, 100]", self.time_scale),
            ));
        }
        self.model.validate()?;
        self.physics.validate()?;
        self.sensor.validate()?;
        self.guard.validate()?;
        for (name, v) in [
            ("sensor_drop_after_s", self.faults.sensor_drop_after_s),
            ("saturate_after_s", self.faults.saturate_after_s),
            ("garbage_after_s", self.faults.garbage_after_s),
            ("force_spike_after_s", self.faults.force_spike_after_s),
        ] {
            if let Some(t) = v
                && !(t.is_finite() && t >= 0.0)
            {
                return Err(Error::config(
                    format!("rig.faults.{name}"),
                    format!("{t} must be a finite time >= 0 s"),
                ));
            }
        }
        Ok(())
    }
}

/// SplitMix64's output function, to derive independent seeds.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn stream(parts: &[u64]) -> ChaCha12Rng {
    let mut h = 0x656D_756C_6174_6564; // "emulated"
    for p in parts {
        h = mix64(h ^ p);
    }
    ChaCha12Rng::seed_from_u64(h)
}

const PURPOSE_BUILD: u64 = 1;
const PURPOSE_RUN: u64 = 2;

/// The reality of one run.
enum Truth {
    Physical(Box<PhysicalRun>),
    QuasiSteady(Box<Reality>),
}

/// The emulated rig.
#[derive(Debug)]
pub struct EmulatedRig {
    cfg: EmulatedConfig,
    limits: RigLimits,
    runs: u64,
    actuator_running: bool,
    stops: u64,
}

impl EmulatedRig {
    /// A rig with `cfg`, enforcing `limits`.
    pub fn new(cfg: EmulatedConfig, limits: RigLimits) -> Result<Self> {
        cfg.validate()?;
        limits.validate()?;
        Ok(EmulatedRig {
            cfg,
            limits,
            runs: 0,
            actuator_running: false,
            stops: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EmulatedConfig {
        &self.cfg
    }

    /// How many times the actuator was told to stop (tests check an abort stopped it).
    pub fn actuator_stops(&self) -> u64 {
        self.stops
    }

    /// Is the (emulated) actuator moving? Only ever true inside [`Rig::measure`].
    pub fn actuator_running(&self) -> bool {
        self.actuator_running
    }

    /// The reality model this rig evaluates for `wing` under `plan` (the same build draw
    /// [`Rig::measure`] uses): for tests and for explaining a result.
    pub fn reality(&self, wing: &Wing, plan: &MeasurePlan) -> Result<Reality> {
        let mut rng = stream(&[self.cfg.seed, plan.build_seed, PURPOSE_BUILD]);
        Reality::evaluate(
            wing,
            &plan.stroke,
            &self.cfg.model,
            self.cfg.engine,
            &mut rng,
        )
    }

    /// The physical reality this rig evaluates for `wing` under `plan` (the same build
    /// draw [`Rig::measure`] uses when `reality = "physical"`), over the plan's stroke.
    pub fn physical(&self, wing: &Wing, plan: &MeasurePlan) -> Result<PhysicalRun> {
        let mut rng = stream(&[self.cfg.seed, plan.build_seed, PURPOSE_BUILD]);
        PhysicalRun::evaluate(
            wing,
            &plan.stroke,
            &self.cfg.physics,
            plan.settle_cycles,
            plan.cycles,
            plan.stroke_duration_s(),
            &mut rng,
        )
    }

    /// The mean lift of this build of `wing` (the plan's build draw) with each
    /// mechanism of the physical reality switched off in turn (see
    /// [`physics::mechanism_breakdown`]).
    pub fn mechanism_breakdown(
        &self,
        wing: &Wing,
        plan: &MeasurePlan,
    ) -> Result<MechanismBreakdown> {
        let mut rng = stream(&[self.cfg.seed, plan.build_seed, PURPOSE_BUILD]);
        let built = physics::build(wing, &self.cfg.physics, &mut rng);
        physics::mechanism_breakdown(
            &built,
            &plan.stroke,
            &self.cfg.physics,
            plan.settle_cycles,
            plan.cycles,
        )
    }

    fn run(
        &mut self,
        wing: &Wing,
        plan: &MeasurePlan,
        abort: &AbortFlag,
        progress: &mut dyn FnMut(RigEvent),
    ) -> Result<Recording> {
        self.limits.check(wing, plan)?;
        let truth = match self.cfg.reality {
            RealityKind::Physical => Truth::Physical(Box::new(self.physical(wing, plan)?)),
            RealityKind::QuasiSteady => Truth::QuasiSteady(Box::new(self.reality(wing, plan)?)),
        };
        let r2_m = match &truth {
            Truth::Physical(p) => p.r2_m,
            Truth::QuasiSteady(q) => q.r2_m,
        };
        let run_index = self.runs;
        self.runs += 1;
        let mut rng = stream(&[self.cfg.seed, plan.build_seed, PURPOSE_RUN, run_index]);
        let s = self.cfg.sensor;
        let sd_bias = [
            s.force_bias_sd_n,
            s.force_bias_sd_n,
            s.force_bias_sd_n,
            s.torque_bias_sd_nm,
            s.torque_bias_sd_nm,
            s.torque_bias_sd_nm,
        ];
        let sd_drift = [
            s.force_drift_sd_n_per_s,
            s.force_drift_sd_n_per_s,
            s.force_drift_sd_n_per_s,
            s.torque_drift_sd_nm_per_s,
            s.torque_drift_sd_nm_per_s,
            s.torque_drift_sd_nm_per_s,
        ];
        let sd_noise = [
            s.force_noise_sd_n,
            s.force_noise_sd_n,
            s.force_noise_sd_n,
            s.torque_noise_sd_nm,
            s.torque_noise_sd_nm,
            s.torque_noise_sd_nm,
        ];
        let bias: [f64; 6] = std::array::from_fn(|c| sd_bias[c] * normal(&mut rng));
        let drift: [f64; 6] = std::array::from_fn(|c| sd_drift[c] * normal(&mut rng));

        let fs = self.cfg.sample_rate_hz;
        let dt = 1.0 / fs;
        let period = plan.stroke.period_s();
        let tare_n = (plan.tare_s * fs).round() as usize;
        let settle_n = (f64::from(plan.settle_cycles) * period * fs).round() as usize;
        let stroke_n = (plan.stroke_duration_s() * fs).round() as usize;
        let total = tare_n + stroke_n + tare_n;
        let t_on = tare_n as f64 * dt;
        let t_off = (tare_n + stroke_n) as f64 * dt;
        let lag = self.cfg.model.actuator_lag_s;
        let start_error = match &truth {
            Truth::QuasiSteady(q) => -q.actual_stroke.angle_rad(0.0),
            Truth::Physical(_) => 0.0,
        };

        let mut rec = Recording {
            sample_rate_hz: fs,
            t_s: Vec::with_capacity(total),
            stroke_rad: Vec::with_capacity(total),
            ft: Vec::with_capacity(total),
            tare_samples: 0,
            settle_samples: 0,
            post_tare_samples: 0,
            cycles: plan.cycles,
            emulated: true,
            drive_current_a: Some(Vec::with_capacity(total)),
            drive_voltage_v: Some(Vec::with_capacity(total)),
        };
        let (mut n_tare, mut n_settle, mut n_post) = (0usize, 0usize, 0usize);
        let mut guard = Guard::new(self.cfg.guard, self.limits.max_force_n, 0.0);
        let f = self.cfg.faults;
        let after = |opt: Option<f64>, t: f64| opt.is_some_and(|t0| t >= t0);
        let block = ((0.01 * fs).round() as usize).max(1);
        let wall0 = Instant::now();
        let mut cycles_done = 0u32;
        progress(RigEvent::Taring);
        for i in 0..total {
            let t = i as f64 * dt;
            if i % block == 0 {
                if abort.is_aborted() {
                    return Err(Error::Aborted);
                }
                if self.cfg.time_scale > 0.0 {
                    let due = Duration::from_secs_f64(t * self.cfg.time_scale);
                    let now = wall0.elapsed();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                }
            }
            if i == tare_n {
                self.actuator_running = true;
                progress(RigEvent::Settling);
            }
            if i == tare_n + stroke_n {
                self.actuator_running = false;
                progress(RigEvent::Stopped);
            }
            let running = i >= tare_n && i < tare_n + stroke_n;
            if running {
                let measured_from = t_on + f64::from(plan.settle_cycles) * period;
                let done = ((t - measured_from) / period).floor();
                if done >= 1.0 && (done as u32) > cycles_done && cycles_done < plan.cycles {
                    cycles_done = (done as u32).min(plan.cycles);
                    progress(RigEvent::Cycle {
                        done: cycles_done,
                        of: plan.cycles,
                    });
                }
            }
            // The true state of the rig.
            let (lift, torque, phi, phi_dot) = if running {
                let u = t - t_on;
                match &truth {
                    Truth::Physical(p) => p.at(u),
                    Truth::QuasiSteady(reality) => {
                        let (l, tq) = reality.at(u);
                        let transient = if lag > 0.0 {
                            start_error * (-u / lag).exp()
                        } else {
                            0.0
                        };
                        (
                            l,
                            tq,
                            reality.actual_stroke.angle_rad(u) + transient,
                            reality.actual_stroke.rate_rad_per_s(u),
                        )
                    }
                }
            } else {
                (0.0, 0.0, 0.0, 0.0)
            };
            let load = super::loads::sensor_load(lift, torque, phi, r2_m);
            let mut ft: [f64; 6] = std::array::from_fn(|c| {
                load[c] + bias[c] + drift[c] * t + sd_noise[c] * normal(&mut rng)
            });
            let position = phi + s.position_noise_sd_rad * normal(&mut rng);
            let current = torque / s.torque_constant_nm_per_a;
            let voltage = s.resistance_ohm * current + s.torque_constant_nm_per_a * phi_dot;
            let current = current + s.current_noise_sd_a * normal(&mut rng);
            let voltage = voltage + s.voltage_noise_sd_v * normal(&mut rng);

            // Faults, then the guard.
            if after(f.sensor_drop_after_s, t) {
                guard.check_timeout(t)?;
                continue;
            }
            let mut saturated = false;
            if after(f.saturate_after_s, t) {
                ft[2] = self.cfg.guard.range[2];
                saturated = true;
            }
            if after(f.garbage_after_s, t) {
                ft = [f64::NAN; 6];
            }
            if after(f.force_spike_after_s, t) {
                ft[2] += 1.2 * self.limits.max_force_n;
            }
            if !guard.sample(t, &ft, saturated)? {
                guard.check_timeout(t)?;
                continue;
            }
            rec.t_s.push(t);
            rec.stroke_rad.push(position);
            rec.ft.push(ft);
            if let Some(v) = rec.drive_current_a.as_mut() {
                v.push(current);
            }
            if let Some(v) = rec.drive_voltage_v.as_mut() {
                v.push(voltage);
            }
            if t < t_on {
                n_tare += 1;
            } else if i < tare_n + settle_n {
                n_settle += 1;
            } else if t >= t_off {
                n_post += 1;
            }
        }
        rec.tare_samples = n_tare;
        rec.settle_samples = n_settle;
        rec.post_tare_samples = n_post;
        Ok(rec)
    }
}

impl Rig for EmulatedRig {
    fn info(&self) -> RigInfo {
        RigInfo {
            name: format!("emulated rig (seed {})", self.cfg.seed),
            emulated: true,
            sample_rate_hz: self.cfg.sample_rate_hz,
            limits: self.limits,
            sensor_range: self.cfg.guard.range,
            actuator_torque_nm: match self.cfg.reality {
                RealityKind::Physical => Some(self.cfg.physics.actuator.torque_limit_nm()),
                RealityKind::QuasiSteady => None,
            },
        }
    }

    fn mechanisms(&self, wing: &Wing, plan: &MeasurePlan) -> Result<Option<MechanismBreakdown>> {
        match self.cfg.reality {
            RealityKind::Physical => self.mechanism_breakdown(wing, plan).map(Some),
            RealityKind::QuasiSteady => Ok(None),
        }
    }

    fn measure(
        &mut self,
        wing: &Wing,
        plan: &MeasurePlan,
        abort: &AbortFlag,
        progress: &mut dyn FnMut(RigEvent),
    ) -> Result<Recording> {
        let out = self.run(wing, plan, abort, progress);
        if out.is_err() || self.actuator_running {
            self.stop_actuator()?;
        }
        out
    }

    fn stop_actuator(&mut self) -> Result<()> {
        self.actuator_running = false;
        self.stops += 1;
        Ok(())
    }
}
