//! EXPERIMENTAL, NOT YET WIRED INTO [`super::EmulatedRig`] (its coupled run still
//! diverges for several wings; see docs/rig.md). A physical "reality" for the emulated
//! rig: its own physics of the as-built wing on the rig
//! ([`super::physics`], [`super::vortex`], [`super::actuator`]), sharing no
//! aerodynamic code with the `wing` crate's quasi-steady simulator (it uses only the
//! wing's geometry, masses and spring specifications).
//!
//! A run simulates the whole stroke from rest (settle cycles, measured cycles and the
//! margin), as a time series the rig samples at its own rate before adding the
//! sensor's bias, drift and noise ([`super`]). Every parameter is in [`PhysicsModel`]
//! with its unit, default, range and source; `docs/rig.md` ("The emulated rig's
//! physics") gives the equations.

// Index loops over panels, strips and ribs read like the equations.
#![allow(clippy::needless_range_loop, clippy::collapsible_if)]

use rand::RngExt;
use rand_chacha::ChaCha12Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

use super::actuator::ActuatorModel;
use super::physics::{self, BuiltWing, Series, Switches};
use crate::error::{Error, Result};
use wing::Wing;
use wing::stroke::Stroke;

/// Parameters of the emulated rig's physics (`[rig.model]`; the actuator is
/// `[rig.model.actuator]`). Each field: unit, default, range, source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsModel {
    /// σ_k: log-normal spread of every rib spring per build, in [0, 1]. Default 0.10
    /// (music wire G ±2 % and diameter ±0.005 mm on 0.2–0.6 mm wire, entering as d⁴;
    /// plus the glued free length ±1 mm of 15: this project's estimate).
    pub stiffness_tolerance: f64,
    /// σ_m: relative spread of every blade mass per build, in [0, 0.5]. Default 0.05
    /// (hand-cut Mylar and glue; this project's assumption).
    pub mass_tolerance: f64,
    /// σ of each rib's rest angle (glue alignment), rad, in [0, 0.2]. Default 0.035 (2°,
    /// this project's assumption).
    pub rib_angle_tolerance_rad: f64,
    /// Rib spring bending/torsion ratio E/(2G): the wire running chordwise from the spar
    /// is loaded in bending (docs/physics.md), in [0.5, 2]. Default 1.224 (music wire,
    /// ASTM A228: E = 200 GPa, G = 81.7 GPa).
    pub wire_bending_ratio: f64,
    /// Coulomb friction torque at each rib joint (glue and wire hysteresis), N·m, in
    /// [0, 1e-3]. Default 2e-5 (this project's assumption: ≈ 8 % of the softest gauge's
    /// moment at 0.3 rad).
    pub joint_coulomb_nm: f64,
    /// Log-normal spread of the joint friction per build, in [0, 1]. Default 0.3.
    pub joint_coulomb_tolerance: f64,
    /// Skin pre-tension N₀, N/m, in [0.05, 100]. Default 2 (this project's assumption for
    /// hand-laid 6 µm aluminised Mylar: 0.3 MPa).
    pub skin_tension_n_per_m: f64,
    /// Log-normal spread of the skin tension per build, in [0, 1]. Default 0.25.
    pub skin_tension_tolerance: f64,
    /// Skin membrane stiffness E·t, N/m, in [0, 1e6]. Default 2.7e4 (Mylar E ≈ 4.5 GPa,
    /// DuPont datasheet; t = 6 µm).
    pub skin_stiffness_n_per_m: f64,
    /// Skin areal density, kg/m², in [0, 1]. Default 0.0085 (docs/physics.md).
    pub skin_areal_density_kg_per_m2: f64,
    /// Pitch angle at which the skin goes taut, rad, in (0, π/2). Default 1.222 (70°,
    /// the same physical stop as the project's simulator, docs/physics.md).
    pub pitch_stop_rad: f64,
    /// Stop stiffness, N·m/rad, in [0, 1000]. Default 0.1.
    pub pitch_stop_stiffness_nm_per_rad: f64,
    /// Stop damping, N·m·s/rad, in [0, 1]. Default 0.01.
    pub pitch_stop_damping_nms_per_rad: f64,
    /// Air density, kg/m³, in [0.5, 2]. Default 1.225 (ISA sea level).
    pub air_density_kg_per_m3: f64,
    /// Critical leading-edge suction parameter, in [0.01, 10]. Default 0.18 (Ramesh et
    /// al. 2014 report 0.11–0.25 for thin sections at Re 10³–10⁵).
    pub lesp_crit: f64,
    /// Initial vortex core radius, panel lengths, in [0.01, 2]. Default 0.5 (this
    /// project's choice: half the discretisation, which keeps the return stroke through
    /// the wake regular).
    pub core_fraction: f64,
    /// How long shed vorticity is kept, stroke periods, in [0.05, 10]. Default 1.5 (this
    /// project's assumption: by then it has sunk ≥ 1 chord and broken down in 3-D).
    pub wake_memory_periods: f64,
    /// Spanwise strips, in [1, 64]. Default 12.
    pub strips: u32,
    /// Chordwise panels per strip, in [2, 32]. Default 8.
    pub panels: u32,
    /// Aerodynamic steps per stroke period, in [20, 2000]. Default 160.
    pub steps_per_period: u32,
    /// The solenoid actuator and its loop.
    pub actuator: ActuatorModel,
}

impl Default for PhysicsModel {
    fn default() -> Self {
        PhysicsModel {
            stiffness_tolerance: 0.10,
            mass_tolerance: 0.05,
            rib_angle_tolerance_rad: 0.035,
            wire_bending_ratio: 1.224,
            joint_coulomb_nm: 2e-5,
            joint_coulomb_tolerance: 0.3,
            skin_tension_n_per_m: 2.0,
            skin_tension_tolerance: 0.25,
            skin_stiffness_n_per_m: 2.7e4,
            skin_areal_density_kg_per_m2: 0.0085,
            pitch_stop_rad: 1.222,
            pitch_stop_stiffness_nm_per_rad: 0.1,
            pitch_stop_damping_nms_per_rad: 0.01,
            air_density_kg_per_m3: 1.225,
            lesp_crit: 0.18,
            core_fraction: 0.5,
            wake_memory_periods: 1.5,
            strips: 12,
            panels: 8,
            steps_per_period: 160,
            actuator: ActuatorModel::default(),
        }
    }
}

impl PhysicsModel {
    /// No per-build or per-rig variation (the nominal build on the nominal rig).
    pub fn nominal() -> Self {
        PhysicsModel {
            stiffness_tolerance: 0.0,
            mass_tolerance: 0.0,
            rib_angle_tolerance_rad: 0.0,
            joint_coulomb_tolerance: 0.0,
            skin_tension_tolerance: 0.0,
            actuator: ActuatorModel {
                force_constant_tolerance: 0.0,
                ..ActuatorModel::default()
            },
            ..PhysicsModel::default()
        }
    }

    /// Coarse numerics (6 strips, 6 panels, 80 steps per period) for fast tests.
    pub fn coarse(self) -> Self {
        PhysicsModel {
            strips: 6,
            panels: 6,
            steps_per_period: 80,
            ..self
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
        r(
            "rib_angle_tolerance_rad",
            self.rib_angle_tolerance_rad,
            0.0,
            0.2,
        )?;
        r("wire_bending_ratio", self.wire_bending_ratio, 0.5, 2.0)?;
        r("joint_coulomb_nm", self.joint_coulomb_nm, 0.0, 1e-3)?;
        r(
            "joint_coulomb_tolerance",
            self.joint_coulomb_tolerance,
            0.0,
            1.0,
        )?;
        r(
            "skin_tension_n_per_m",
            self.skin_tension_n_per_m,
            0.05,
            100.0,
        )?;
        r(
            "skin_tension_tolerance",
            self.skin_tension_tolerance,
            0.0,
            1.0,
        )?;
        r(
            "skin_stiffness_n_per_m",
            self.skin_stiffness_n_per_m,
            0.0,
            1e6,
        )?;
        r(
            "skin_areal_density_kg_per_m2",
            self.skin_areal_density_kg_per_m2,
            0.0,
            1.0,
        )?;
        r("pitch_stop_rad", self.pitch_stop_rad, 1e-3, 1.57)?;
        r(
            "pitch_stop_stiffness_nm_per_rad",
            self.pitch_stop_stiffness_nm_per_rad,
            0.0,
            1000.0,
        )?;
        r(
            "pitch_stop_damping_nms_per_rad",
            self.pitch_stop_damping_nms_per_rad,
            0.0,
            1.0,
        )?;
        r(
            "air_density_kg_per_m3",
            self.air_density_kg_per_m3,
            0.5,
            2.0,
        )?;
        r("lesp_crit", self.lesp_crit, 0.01, 10.0)?;
        r("core_fraction", self.core_fraction, 0.01, 2.0)?;
        r("wake_memory_periods", self.wake_memory_periods, 0.05, 10.0)?;
        r("strips", f64::from(self.strips), 1.0, 64.0)?;
        r("panels", f64::from(self.panels), 2.0, 32.0)?;
        r(
            "steps_per_period",
            f64::from(self.steps_per_period),
            20.0,
            2000.0,
        )?;
        self.actuator.validate()
    }
}

/// One standard normal deviate (Box–Muller).
fn normal(rng: &mut ChaCha12Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// What one build's tolerances drew, per rib (multiplying factors and offsets).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BuildDraw {
    /// Rib-spring stiffness factor per rib.
    pub twist_stiffness: Vec<f64>,
    /// Mass factor per blade.
    pub mass: Vec<f64>,
    /// Rest-angle offset per rib, rad.
    pub rest_angle_rad: Vec<f64>,
    /// Joint-friction factor per rib.
    pub friction: Vec<f64>,
    /// Skin-tension factor (one skin per wing).
    pub tension: f64,
}

/// The as-built wing: `wing` with the tolerances drawn from `rng`.
pub fn build(wing: &Wing, model: &PhysicsModel, rng: &mut ChaCha12Rng) -> (BuiltWing, BuildDraw) {
    let mut w = BuiltWing::nominal(wing, model);
    let mut draw = BuildDraw {
        twist_stiffness: Vec::new(),
        mass: Vec::new(),
        rest_angle_rad: Vec::new(),
        friction: Vec::new(),
        tension: 1.0,
    };
    for rib in &mut w.ribs {
        // Always draw all four so the streams do not depend on which ribs are rigid.
        let k = (model.stiffness_tolerance * normal(rng)).exp();
        let m = (1.0 + model.mass_tolerance * normal(rng)).clamp(0.5, 1.5);
        let a = model.rib_angle_tolerance_rad * normal(rng);
        let f = (model.joint_coulomb_tolerance * normal(rng)).exp();
        if let Some(s) = &mut rib.stiffness_nm_per_rad {
            *s *= k;
        }
        rib.mass_kg *= m;
        rib.rest_rad = a;
        rib.coulomb_nm *= f;
        draw.twist_stiffness.push(k);
        draw.mass.push(m);
        draw.rest_angle_rad.push(a);
        draw.friction.push(f);
    }
    draw.tension = (model.skin_tension_tolerance * normal(rng)).exp();
    w.tension_n_per_m *= draw.tension;
    (w, draw)
}

/// This rig's actuator force constant, drawn from the rig's seed (N/A).
pub fn rig_force_constant(model: &PhysicsModel, rng: &mut ChaCha12Rng) -> f64 {
    let a = model.actuator;
    a.force_constant_n_per_a * (1.0 + a.force_constant_tolerance * normal(rng)).clamp(0.5, 1.5)
}

/// One run's reality: the time series of the rig's true state from the stroke start.
#[derive(Debug, Clone)]
pub struct PhysicalReality {
    /// The as-built wing.
    pub built: BuiltWing,
    /// What the tolerances drew.
    pub draw: BuildDraw,
    /// The commanded stroke.
    pub commanded: Stroke,
    /// This rig's actuator force constant, N/A.
    pub force_constant_n_per_a: f64,
    /// The physics' time series.
    pub series: Series,
    /// Stroke period, s.
    pub period_s: f64,
    /// Measured cycles the series was run for.
    pub cycles: u32,
    /// Radius of the lift's centre (second moment of area radius), m: the lever arm of
    /// the emulated Tx, Ty and of the horizontal force from the torque.
    pub r2_m: f64,
}

/// The rig's true state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigState {
    /// Vertical force on the base, N.
    pub lift_n: f64,
    /// Drive torque on the stroke shaft, N·m.
    pub torque_nm: f64,
    /// Stroke angle, rad.
    pub phi_rad: f64,
    /// Stroke rate, rad/s.
    pub phi_dot: f64,
    /// Coil current, A.
    pub current_a: f64,
    /// Coil voltage, V.
    pub voltage_v: f64,
}

fn r2_of(wing: &Wing) -> f64 {
    let area = wing.area_m2();
    if area > 0.0 {
        let mut m2 = 0.0;
        for (b, r0) in wing.blades.iter().zip(wing.blade_root_radii_m()) {
            let r1 = r0 + b.span_m;
            m2 += b.chord_m * (r1.powi(3) - r0.powi(3)) / 3.0;
        }
        (m2 / area).sqrt()
    } else {
        1.0
    }
}

impl PhysicalReality {
    /// Run the physics for `wing` commanded with `stroke` for `settle_cycles` +
    /// `cycles` + 1.5 periods, the build drawn from `build_rng`, the rig's actuator with
    /// force constant `k_f`, the mechanisms `sw`.
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate_with(
        wing: &Wing,
        stroke: &Stroke,
        model: &PhysicsModel,
        k_f: f64,
        build_rng: &mut ChaCha12Rng,
        settle_cycles: u32,
        cycles: u32,
        sw: Switches,
    ) -> Result<PhysicalReality> {
        model.validate()?;
        wing.validate()?;
        stroke.validate()?;
        if matches!(stroke, Stroke::Revolve { .. }) {
            return Err(Error::Wing(wing::Error::invalid(
                "stroke",
                "the rig's actuator oscillates; a revolving stroke cannot be run",
            )));
        }
        let (built, draw) = build(wing, model, build_rng);
        let periods = f64::from(settle_cycles) + f64::from(cycles) + 1.5;
        let series = physics::run(
            &built,
            stroke,
            model,
            k_f,
            sw,
            periods,
            f64::from(settle_cycles),
        );
        if series.lift_n.iter().any(|x| !x.is_finite()) {
            return Err(Error::Wing(wing::Error::Unstable(
                "the emulated rig's physics diverged".into(),
            )));
        }
        Ok(PhysicalReality {
            built,
            draw,
            commanded: *stroke,
            force_constant_n_per_a: k_f,
            series,
            period_s: stroke.period_s(),
            cycles,
            r2_m: r2_of(wing),
        })
    }

    /// Mean lift over the measured cycles (before sensor noise), N.
    pub fn expected_mean_lift_n(&self) -> f64 {
        self.series.mean_lift(self.period_s, self.cycles).0
    }

    /// The achieved stroke amplitude over the measured cycles, rad.
    pub fn achieved_amplitude_rad(&self) -> f64 {
        self.series.amplitude(self.period_s, self.cycles)
    }

    /// The true state at `t_s` since the stroke started (linear interpolation; the last
    /// period repeats beyond the end).
    pub fn at(&self, t_s: f64) -> RigState {
        let s = &self.series;
        let n = s.t_s.len();
        if n == 0 {
            return RigState {
                lift_n: 0.0,
                torque_nm: 0.0,
                phi_rad: 0.0,
                phi_dot: 0.0,
                current_a: 0.0,
                voltage_v: 0.0,
            };
        }
        let end = s.t_s[n - 1];
        let mut t = t_s;
        while t > end {
            t -= self.period_s;
        }
        let dt = if n > 1 { s.t_s[1] - s.t_s[0] } else { 1.0 };
        let t0 = s.t_s[0] - dt; // the state at t = 0 is rest at the commanded start
        let (i, f) = if t <= s.t_s[0] {
            (None, ((t - t0) / dt).clamp(0.0, 1.0))
        } else {
            let x = (t - s.t_s[0]) / dt;
            let i = (x.floor() as usize).min(n - 2.min(n - 1));
            (Some(i), (x - i as f64).clamp(0.0, 1.0))
        };
        let lerp = |v: &Vec<f64>, start: f64| match i {
            None => start + f * (v[0] - start),
            Some(i) => {
                let j = (i + 1).min(n - 1);
                v[i] + f * (v[j] - v[i])
            }
        };
        RigState {
            lift_n: lerp(&s.lift_n, 0.0),
            torque_nm: lerp(&s.torque_nm, 0.0),
            phi_rad: lerp(&s.phi_rad, self.commanded.angle_rad(0.0)),
            phi_dot: lerp(&s.phi_dot, 0.0),
            current_a: lerp(&s.current_a, 0.0),
            voltage_v: lerp(&s.voltage_v, 0.0),
        }
    }
}

/// What each mechanism of the emulated rig contributes to one design's lift: the full
/// model, then the same build on the same rig with one mechanism turned off at a time.
/// Lifts are mean lift per cycle over the measured cycles, N (emulated, never real).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MechanismBreakdown {
    /// The design's label.
    pub label: String,
    /// Always true: these are the emulated rig's figures.
    pub emulated: bool,
    /// Full model, N.
    pub lift_n: f64,
    /// Cycle-to-cycle sd of the full model's lift, N.
    pub lift_sd_n: f64,
    /// Without wake memory (each stroke reversal deletes the shed wake), N.
    pub lift_no_wake_memory_n: f64,
    /// Without membrane camber (flat skin between ribs; panel twist kept), N.
    pub lift_no_camber_n: f64,
    /// Without joint and bearing friction, N.
    pub lift_no_friction_n: f64,
    /// With an ideal actuator (the stroke exactly as commanded), N.
    pub lift_ideal_actuator_n: f64,
    /// Without the lifting-line (finite-span) correction, N.
    pub lift_no_finite_span_n: f64,
    /// Commanded stroke amplitude, rad.
    pub commanded_amplitude_rad: f64,
    /// Achieved stroke amplitude, rad.
    pub achieved_amplitude_rad: f64,
    /// Fraction of controller samples at the current limit.
    pub saturation_fraction: f64,
    /// Mean positive drive power, W.
    pub drive_power_w: f64,
    /// Mean power lost to joint and bearing friction, W.
    pub friction_power_w: f64,
    /// Largest rib pitch, rad.
    pub peak_pitch_rad: f64,
    /// Mean (over strips and time) of the deepest camber, chords.
    pub mean_camber_chords: f64,
}

/// Evaluate `wing` on the emulated rig with each mechanism in turn switched off (six
/// runs of the physics; seconds of CPU). The build is drawn from `build_rng` once and
/// reused for every variant.
pub fn mechanism_breakdown(
    wing: &Wing,
    stroke: &Stroke,
    model: &PhysicsModel,
    k_f: f64,
    build_rng: &ChaCha12Rng,
    settle_cycles: u32,
    cycles: u32,
) -> Result<MechanismBreakdown> {
    let run = |sw: Switches| {
        let mut rng = build_rng.clone();
        PhysicalReality::evaluate_with(
            wing,
            stroke,
            model,
            k_f,
            &mut rng,
            settle_cycles,
            cycles,
            sw,
        )
    };
    let full = run(Switches::ALL)?;
    let period = full.period_s;
    let lift = |sw: Switches| -> Result<f64> { Ok(run(sw)?.expected_mean_lift_n()) };
    let (l, sd) = full.series.mean_lift(period, cycles);
    let total_time = f64::from(settle_cycles + cycles) * period + 1.5 * period;
    Ok(MechanismBreakdown {
        label: wing.label.clone(),
        emulated: true,
        lift_n: l,
        lift_sd_n: sd,
        lift_no_wake_memory_n: lift(Switches {
            wake_memory: false,
            ..Switches::ALL
        })?,
        lift_no_camber_n: lift(Switches {
            camber: false,
            ..Switches::ALL
        })?,
        lift_no_friction_n: lift(Switches {
            friction: false,
            ..Switches::ALL
        })?,
        lift_ideal_actuator_n: lift(Switches {
            actuator: false,
            ..Switches::ALL
        })?,
        lift_no_finite_span_n: lift(Switches {
            finite_span: false,
            ..Switches::ALL
        })?,
        commanded_amplitude_rad: physics::stroke_amplitude(stroke),
        achieved_amplitude_rad: full.achieved_amplitude_rad(),
        saturation_fraction: full.series.saturation_fraction,
        drive_power_w: full.series.drive_power(period, cycles),
        friction_power_w: full.series.friction_energy_j / total_time,
        peak_pitch_rad: full.series.peak_pitch_rad,
        mean_camber_chords: full.series.mean_camber,
    })
}
