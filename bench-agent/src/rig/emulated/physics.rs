//! The emulated rig's own physics ("physical reality", the default of
//! [`super::EmulatedRig`]): the as-built wing on the rig, integrated in time from rest,
//! sharing no aerodynamic code or coefficients with the `wing` crate's quasi-steady
//! simulator (it uses only the wing's geometry, masses and spring specifications).
//!
//! # Model
//!
//! * **Strips.** Each blade is cut into `strips_per_blade` spanwise strips (blade
//!   element). A strip at radius r with chord c hangs from the spar (pitch axis at the
//!   leading edge, the paper's construction) at pitch θ (0 = chord vertical, the wing at
//!   rest). Chord ĉ = (−sin θ, −cos θ), normal n̂ = (cos θ, −sin θ) in the (stroke
//!   tangent, vertical) plane.
//! * **Circulatory normal force** with unsteady memory. The quasi-steady input is the
//!   signed sine of the angle of attack at the ¾-chord point, sα = u_n/|V| (it contains
//!   the pitch rate: the ¾-chord point moves at r φ̇ x̂ − ¾ c θ̇ n̂). It is lagged by
//!   Wagner's indicial response in Jones' two-state form (Leishman, *Principles of
//!   Helicopter Aerodynamics*, 2006, ch. 8): φ(s) = 1 − 0.165 e^{−0.0455 s} −
//!   0.335 e^{−0.3 s}, s = distance travelled in semichords, as dxᵢ/ds = bᵢ (sα − xᵢ),
//!   sα_E = (1 − A₁ − A₂) sα + A₁x₁ + A₂x₂, integrated exactly for a held input (so it is
//!   unconditionally stable). The states persist through stroke reversal (where s barely
//!   advances), so the returning wing starts with the circulation of the previous
//!   half-stroke and the lift after reversal depends on pitch timing (wake memory).
//!   The normal-force coefficient is Polhamus' leading-edge suction analogy as used for
//!   revolving/flapping wings by Nabawy & Crowther (J. R. Soc. Interface 11, 2014):
//!   C_N = K_p sα_E |cos α| + K_v sα |sα|, with K_p the finite-span lift slope and
//!   K_v = π, plus the membrane camber term, then capped smoothly at the flat plate's
//!   normal-force coefficient, C_N ← C_N,max tanh(C_N / C_N,max), C_N,max = 1.98 (2-D flat
//!   plate normal to the flow, Hoerner, *Fluid-Dynamic Drag*, 1965): the dynamic-stall-like
//!   limit at large α. The potential part acts at ¼ chord, the vortex-lift and camber
//!   parts at ½ chord (thin-airfoil theory; the flat plate's centre of pressure at 90°).
//! * **Finite span** from lifting-line theory: K_p = 2π AR/(2 + √(AR² + 4)) (Helmholtz's
//!   low-aspect-ratio form, Kuethe & Chow), AR = (R − r_root)²/S of the single wing.
//! * **Added mass** (non-circulatory) per strip: m_a = ρπc²/4 per span at mid-chord,
//!   with the apparent rotary inertia πρc⁴/128 (flat plate). Both are computed from the
//!   *current* accelerations: the pitch equation carries the added inertia on its left
//!   side, and the stroke axis carries Σ m_a r² cos²θ in the actuator's inertia.
//! * **Membrane camber** (aluminised Mylar between ribs): a tensioned membrane under the
//!   strip's pressure difference Δp = ½ρ|V|²|C_N| sags into a parabola of depth
//!   h/c = Δp c/(8T) (uniform load on a string, the linear limit of Thwaites 1961 /
//!   Song et al. 2008), bounded by `max_camber`; thin-airfoil theory gives the parabolic
//!   arc a zero-lift angle −2h/c, so ΔC_N = 2 K_p (h/c) |cos α| in the sense of C_N.
//! * **Ribs.** Each blade's rib sits on its own torsional music-wire spring (stiffness
//!   from the wing file, i.e. the fabrication module's 15 mm wire, × a log-normal
//!   per-build tolerance), with viscous damping from the file, Coulomb friction at the
//!   joint, gravity on the hanging rib (a pendulum, restoring), the centrifugal pitching
//!   moment and the stroke-acceleration coupling of the rib's offset mass, and a pitch
//!   stop where the skin goes taut (a stiff one-sided spring beyond ±`pitch_stop_rad`).
//!   A rigid rib (no twist spring) is locked at its rest angle. Integration: semi-implicit
//!   Euler with the spring, damper, stop and added inertia implicit
//!   ((I + I_a + h c + h² k) θ̇ₙ₊₁ = (I + I_a) θ̇ₙ + h Q), Coulomb friction as an impulse
//!   that can stop but not reverse the rib.
//! * **Panel twist.** A strip's pitch is θ_rib + κ (θ_interp − θ_rib), θ_interp the
//!   linear interpolation between the neighbouring rib centres (the skin shears between
//!   ribs); its moments go back to the ribs with the same weights (virtual work), and the
//!   added inertia is row-sum lumped onto the ribs.
//! * **Induced inflow** (the wake the wing keeps meeting): a uniform downwash w over the
//!   swept sector A = Φ(R² − r₀²)/2 from the Rankine–Froude momentum balance with the
//!   apparent mass of the uniform inflow mode (Pitt & Peters 1981: (8/3)ρR³, scaled by
//!   Φ/2π): m dw/dt = L − 2ρA w|w|. It lowers every strip's angle of attack in both
//!   half-strokes; the lagged Jones states carry the previous half-stroke's circulation.
//! * **Actuator**: [`super::actuator`] (current-limited solenoid, plunger, crank, PD
//!   position loop with fixed gains) driving the stroke shaft with the wing's inertia and
//!   its aerodynamic load torque, so the achieved stroke depends on the wing. The
//!   commanded amplitude is ramped in over the first period (soft start).
//!
//! The sensor sees Σ strips F_z (circulatory + added mass) minus the ribs' m z̈ of their
//! centres of mass (mean zero); the drive torque channel is the actuator's shaft torque.
//! The spar is taken as rigid (its bending is in the stroke plane: no lift to first order).

// Index loops over strips and ribs read like the equations.
#![allow(clippy::needless_range_loop)]

use rand::RngExt;
use rand_chacha::ChaCha12Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use super::actuator::{Actuator, ActuatorModel};
use crate::error::{Error, Result};
use wing::Wing;
use wing::stroke::Stroke;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;
/// Jones' approximation of Wagner's function: A₁, b₁, A₂, b₂ (Leishman 2006, ch. 8).
pub const JONES: [f64; 4] = [0.165, 0.0455, 0.335, 0.3];

/// Parameters of the physical reality (`[rig.physics]`; the actuator is
/// `[rig.physics.actuator]`). Unit, default, range, source for each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsModel {
    /// σ_k: log-normal spread of every rib spring per build, in [0, 1]. Default 0.10
    /// (ASTM A228 G 79–83 GPa, ±2.5 %; wire diameter tolerance entering as d⁴; glued free
    /// length ±1 mm of 15 mm: this project's estimate).
    pub stiffness_tolerance: f64,
    /// σ_m: relative spread of every blade mass per build, in [0, 0.5]. Default 0.05
    /// (hand-cut Mylar and glue; this project's assumption).
    pub mass_tolerance: f64,
    /// σ of each rib's rest angle (glue alignment), rad, in [0, 0.2]. Default 0.02
    /// (≈ 1°, this project's assumption).
    pub rib_angle_tolerance_rad: f64,
    /// Fraction of a blade's mass that pitches with the rib (rib rod and skin; the rest
    /// is spar, on the axis), in [0, 1]. Default 0.6 (this project's assumption).
    pub pitching_mass_fraction: f64,
    /// Coulomb friction torque at each rib joint, N·m, in [0, 1e-3]. Default 2e-5 (this
    /// project's assumption: glue and wire hysteresis, ≈ 1 % of a stiff rib's moment).
    pub joint_coulomb_nm: f64,
    /// Log-normal spread of the joint friction per build, in [0, 1]. Default 0.3.
    pub joint_coulomb_tolerance: f64,
    /// Skin tension T, N/m, in [0.05, 100]. Default 2 (this project's assumption: hand
    /// laid 6 µm aluminised Mylar at ≈ 0.3 MPa).
    pub skin_tension_n_per_m: f64,
    /// Log-normal spread of the skin tension per build, in [0, 1]. Default 0.25.
    pub skin_tension_tolerance: f64,
    /// Largest membrane camber h/c, in [0, 0.2]. Default 0.08 (this project's assumption:
    /// the slack a hand-laid skin has between rigid rib rods).
    pub max_camber: f64,
    /// Skin coupling κ of the panel twist, in [0, 1]. Default 1 (the skin carries the twist
    /// linearly between rib centres; 0 = each strip at its own rib's pitch).
    pub panel_coupling: f64,
    /// |θ| at which the skin goes taut, rad, in (0, π/2). Default 1.222 (70°, this
    /// project's assumption for the skin's slack at the trailing edge).
    pub pitch_stop_rad: f64,
    /// Stop stiffness, N·m/rad, in [0, 100]. Default 0.05.
    pub pitch_stop_stiffness_nm_per_rad: f64,
    /// Air density ρ, kg/m³, in [0.5, 2]. Default 1.225 (ISA sea level).
    pub air_density_kg_per_m3: f64,
    /// Vortex-lift constant K_v of the Polhamus analogy, in [0, 5]. Default π (Polhamus
    /// 1966; Nabawy & Crowther 2014).
    pub vortex_lift_constant: f64,
    /// C_N,max, the normal-force cap, in [0.5, 4]. Default 1.98 (Hoerner 1965, 2-D flat
    /// plate).
    pub max_normal_force_coefficient: f64,
    /// Spanwise strips per blade, in [1, 16]. Default 4.
    pub strips_per_blade: u32,
    /// Time steps per stroke period, in [500, 40000]. Default 4000.
    pub steps_per_period: u32,
    /// The solenoid actuator and its loop.
    pub actuator: ActuatorModel,
}

impl Default for PhysicsModel {
    fn default() -> Self {
        PhysicsModel {
            stiffness_tolerance: 0.10,
            mass_tolerance: 0.05,
            rib_angle_tolerance_rad: 0.02,
            pitching_mass_fraction: 0.6,
            joint_coulomb_nm: 2e-5,
            joint_coulomb_tolerance: 0.3,
            skin_tension_n_per_m: 2.0,
            skin_tension_tolerance: 0.25,
            max_camber: 0.08,
            panel_coupling: 1.0,
            pitch_stop_rad: 1.222,
            pitch_stop_stiffness_nm_per_rad: 0.05,
            air_density_kg_per_m3: 1.225,
            vortex_lift_constant: PI,
            max_normal_force_coefficient: 1.98,
            strips_per_blade: 4,
            steps_per_period: 4000,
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

    /// Check the documented ranges.
    pub fn validate(&self) -> Result<()> {
        let r = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(Error::config(
                    format!("rig.physics.{name}"),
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
        r(
            "pitching_mass_fraction",
            self.pitching_mass_fraction,
            0.0,
            1.0,
        )?;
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
        r("max_camber", self.max_camber, 0.0, 0.2)?;
        r("panel_coupling", self.panel_coupling, 0.0, 1.0)?;
        r("pitch_stop_rad", self.pitch_stop_rad, 1e-3, PI / 2.0 - 1e-3)?;
        r(
            "pitch_stop_stiffness_nm_per_rad",
            self.pitch_stop_stiffness_nm_per_rad,
            0.0,
            100.0,
        )?;
        r(
            "air_density_kg_per_m3",
            self.air_density_kg_per_m3,
            0.5,
            2.0,
        )?;
        r("vortex_lift_constant", self.vortex_lift_constant, 0.0, 5.0)?;
        r(
            "max_normal_force_coefficient",
            self.max_normal_force_coefficient,
            0.5,
            4.0,
        )?;
        r(
            "strips_per_blade",
            f64::from(self.strips_per_blade),
            1.0,
            16.0,
        )?;
        r(
            "steps_per_period",
            f64::from(self.steps_per_period),
            500.0,
            40_000.0,
        )?;
        self.actuator.validate()
    }
}

/// Which mechanisms are on ([`MechanismBreakdown`] turns them off one at a time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Switches {
    /// Wagner/Jones lag of the circulation (off: quasi-steady circulation, φ ≡ 1).
    pub wake_memory: bool,
    /// Membrane camber (off: flat skin).
    pub camber: bool,
    /// Coulomb friction at the ribs and in the stroke bearing (off: none; viscous rib
    /// damping from the wing file stays).
    pub friction: bool,
    /// The solenoid and its loop (off: the stroke is exactly the commanded one).
    pub actuator: bool,
    /// Lifting-line lift slope (off: the 2-D slope 2π).
    pub finite_span: bool,
    /// The wake's induced inflow (momentum theory with apparent mass; off: still air).
    pub induced_inflow: bool,
}

impl Switches {
    /// Everything on (a measurement).
    pub const ALL: Switches = Switches {
        wake_memory: true,
        camber: true,
        friction: true,
        actuator: true,
        finite_span: true,
        induced_inflow: true,
    };
}

/// One rib of the as-built wing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rib {
    /// Radius of the rib (its blade's mid-span) from the stroke axis, m.
    pub r_m: f64,
    /// Chord, m.
    pub chord_m: f64,
    /// Span of its blade, m.
    pub span_m: f64,
    /// Blade mass, kg.
    pub mass_kg: f64,
    /// Spring, N·m/rad; `None` = rigid (locked at `rest_rad`).
    pub stiffness_nm_per_rad: Option<f64>,
    /// Viscous damping, N·m·s/rad.
    pub damping_nms_per_rad: f64,
    /// Rest angle, rad.
    pub rest_rad: f64,
    /// Coulomb friction torque, N·m.
    pub coulomb_nm: f64,
}

/// The as-built wing and rig: what this build of the design is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BuiltWing {
    /// Ribs, root to tip.
    pub ribs: Vec<Rib>,
    /// Root radius, m.
    pub root_m: f64,
    /// Tip radius, m.
    pub tip_m: f64,
    /// Skin tension, N/m.
    pub tension_n_per_m: f64,
    /// This rig's solenoid force constant, N/A.
    pub force_constant_n_per_a: f64,
}

/// One standard normal deviate (Box–Muller).
fn normal(rng: &mut ChaCha12Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// The as-built wing: `wing` with this build's tolerances drawn from `rng` (every draw
/// made whatever the tolerances, so the streams do not depend on them).
pub fn build(wing: &Wing, model: &PhysicsModel, rng: &mut ChaCha12Rng) -> BuiltWing {
    let radii = wing.blade_root_radii_m();
    let ribs = wing
        .blades
        .iter()
        .zip(&radii)
        .map(|(b, r0)| {
            let kf = (model.stiffness_tolerance * normal(rng)).exp();
            let mf = (1.0 + model.mass_tolerance * normal(rng)).clamp(0.5, 1.5);
            let rest = model.rib_angle_tolerance_rad * normal(rng);
            let cf = (model.joint_coulomb_tolerance * normal(rng)).exp();
            Rib {
                r_m: r0 + 0.5 * b.span_m,
                chord_m: b.chord_m,
                span_m: b.span_m,
                mass_kg: b.mass_kg * mf,
                stiffness_nm_per_rad: b.twist.map(|s| s.stiffness_nm_per_rad * kf),
                damping_nms_per_rad: b.twist.map(|s| s.damping_nms_per_rad).unwrap_or(0.0),
                rest_rad: rest,
                coulomb_nm: model.joint_coulomb_nm * cf,
            }
        })
        .collect();
    let tension = model.skin_tension_n_per_m * (model.skin_tension_tolerance * normal(rng)).exp();
    let kf = model.actuator.force_constant_n_per_a
        * (1.0 + model.actuator.force_constant_tolerance * normal(rng)).clamp(0.5, 1.5);
    BuiltWing {
        ribs,
        root_m: wing.root_offset_m,
        tip_m: wing.root_offset_m + wing.span_m(),
        tension_n_per_m: tension,
        force_constant_n_per_a: kf,
    }
}

/// Lift slope per radian of a finite wing of aspect ratio `ar` (Helmholtz's lifting
/// line form, 2π AR/(2 + √(AR² + 4))).
pub fn finite_lift_slope(ar: f64) -> f64 {
    TAU * ar / (2.0 + (ar * ar + 4.0).sqrt())
}

/// One strip's aerodynamic state: the two Jones states.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JonesState {
    /// x₁, x₂: lagged copies of the quasi-steady sα.
    pub x: [f64; 2],
}

impl JonesState {
    /// Advance by `ds` semichords with the held quasi-steady input `sa`; returns sα_E.
    pub fn advance(&mut self, sa: f64, ds: f64) -> f64 {
        let [a1, b1, a2, b2] = JONES;
        self.x[0] = sa + (self.x[0] - sa) * (-b1 * ds).exp();
        self.x[1] = sa + (self.x[1] - sa) * (-b2 * ds).exp();
        (1.0 - a1 - a2) * sa + a1 * self.x[0] + a2 * self.x[1]
    }
}

/// The strip's normal-force coefficient and where it acts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalForce {
    /// C_N (signed along n̂).
    pub cn: f64,
    /// Moment arm behind the leading edge of the resultant, in chords.
    pub x_cp: f64,
    /// Camber h/c used.
    pub camber: f64,
}

/// C_N of a strip from the lagged and instantaneous sα, |cos α|, the lift slope `kp`,
/// and the camber inputs (`camber_per_cn` = q c/(8T), 0 for none).
pub fn normal_force(
    model: &PhysicsModel,
    kp: f64,
    sa_e: f64,
    sa: f64,
    cos_a: f64,
    camber_per_cn: f64,
) -> NormalForce {
    let pot = kp * sa_e * cos_a;
    let vort = model.vortex_lift_constant * sa * sa.abs();
    let raw0 = pot + vort;
    let camber = (camber_per_cn * raw0.abs()).min(model.max_camber);
    let cam = 2.0 * kp * camber * cos_a * raw0.signum();
    let raw = raw0 + cam;
    let cmax = model.max_normal_force_coefficient;
    let cn = cmax * (raw / cmax).tanh();
    let x_cp = if raw.abs() > 1e-12 {
        (0.25 * pot + 0.5 * (vort + cam)) / raw
    } else {
        0.25
    };
    NormalForce {
        cn,
        x_cp: x_cp.clamp(0.0, 1.0),
        camber,
    }
}

#[derive(Debug, Clone)]
struct StripGeom {
    r: f64,
    dr: f64,
    c: f64,
    /// (rib, weight) pairs.
    w: Vec<(usize, f64)>,
}

fn strips(bw: &BuiltWing, per_blade: usize, kappa: f64) -> Vec<StripGeom> {
    let n = bw.ribs.len();
    let mut out = Vec::new();
    let mut r0 = bw.root_m;
    for (i, rib) in bw.ribs.iter().enumerate() {
        let dr = rib.span_m / per_blade as f64;
        for k in 0..per_blade {
            let r = r0 + (k as f64 + 0.5) * dr;
            // Linear interpolation between neighbouring rib centres.
            let mut w = vec![(i, 1.0)];
            let (j, f) = if r < rib.r_m && i > 0 {
                let rp = bw.ribs[i - 1].r_m;
                (i - 1, (rib.r_m - r) / (rib.r_m - rp))
            } else if r > rib.r_m && i + 1 < n {
                let rn = bw.ribs[i + 1].r_m;
                (i + 1, (r - rib.r_m) / (rn - rib.r_m))
            } else {
                (i, 0.0)
            };
            if j != i && f > 0.0 {
                w = vec![(i, 1.0 - kappa * f), (j, kappa * f)];
            }
            out.push(StripGeom {
                r,
                dr,
                c: rib.chord_m,
                w,
            });
        }
        r0 += rib.span_m;
    }
    out
}

/// A run's time series, at the integration step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Series {
    /// Time step, s.
    pub dt_s: f64,
    /// Stroke angle φ, rad.
    pub phi_rad: Vec<f64>,
    /// Stroke rate, rad/s.
    pub phi_dot_rad_per_s: Vec<f64>,
    /// Lift (vertical force on the sensor, weight tared), N.
    pub lift_n: Vec<f64>,
    /// Drive torque on the shaft, N·m.
    pub torque_nm: Vec<f64>,
    /// Mean |θ| of the ribs (diagnostic), rad.
    pub mean_pitch_rad: Vec<f64>,
    /// Fraction of controller samples at the current limit.
    pub saturation_fraction: f64,
}

impl Series {
    fn window(&self, from_s: f64, len_s: f64) -> (usize, usize) {
        let a = ((from_s / self.dt_s).round() as usize).min(self.lift_n.len());
        let b = (((from_s + len_s) / self.dt_s).round() as usize).min(self.lift_n.len());
        (a, b)
    }

    /// Mean lift over [from, from + len), N.
    pub fn mean_lift(&self, from_s: f64, len_s: f64) -> f64 {
        let (a, b) = self.window(from_s, len_s);
        if b <= a {
            return 0.0;
        }
        self.lift_n[a..b].iter().sum::<f64>() / (b - a) as f64
    }

    /// Half the peak-to-peak stroke over [from, from + len), rad.
    pub fn amplitude(&self, from_s: f64, len_s: f64) -> f64 {
        let (a, b) = self.window(from_s, len_s);
        let s = &self.phi_rad[a..b];
        let hi = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let lo = s.iter().cloned().fold(f64::INFINITY, f64::min);
        if b > a { 0.5 * (hi - lo) } else { 0.0 }
    }

    /// Largest |value| of lift, stroke and rib pitch (for stability checks).
    pub fn peak_abs(&self) -> (f64, f64, f64) {
        let m = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        (m(&self.lift_n), m(&self.phi_rad), m(&self.mean_pitch_rad))
    }
}

/// Simulate the built wing on the rig for `duration_s` from rest, following the
/// commanded `stroke`, with the mechanisms in `sw`.
pub fn simulate(
    bw: &BuiltWing,
    stroke: &Stroke,
    model: &PhysicsModel,
    sw: Switches,
    duration_s: f64,
) -> Result<Series> {
    model.validate()?;
    let period = match stroke {
        Stroke::Revolve { rate_rad_per_s } => TAU / rate_rad_per_s.abs().max(1e-6),
        _ => stroke.period_s(),
    };
    let h = period / f64::from(model.steps_per_period);
    let n_steps = (duration_s / h).ceil() as usize + 2;
    let rho = model.air_density_kg_per_m3;
    let area: f64 = bw.ribs.iter().map(|r| r.chord_m * r.span_m).sum();
    let span = bw.tip_m - bw.root_m;
    let ar = if area > 0.0 { span * span / area } else { 1.0 };
    let kp = if sw.finite_span {
        finite_lift_slope(ar)
    } else {
        TAU
    };
    let geo = strips(bw, model.strips_per_blade as usize, model.panel_coupling);
    let nr = bw.ribs.len();
    let ns = geo.len();
    let f = model.pitching_mass_fraction;
    // Per rib: pitching mass, its centre offset d = c/2, inertia about the spar m c²/3.
    let m_p: Vec<f64> = bw.ribs.iter().map(|r| f * r.mass_kg).collect();
    let i_rib: Vec<f64> = bw
        .ribs
        .iter()
        .zip(&m_p)
        .map(|(r, m)| m * r.chord_m * r.chord_m / 3.0)
        .collect();
    // Added mass per strip (mid-chord) and apparent inertia about the spar.
    let m_a: Vec<f64> = geo
        .iter()
        .map(|g| rho * PI * g.c * g.c / 4.0 * g.dr)
        .collect();
    let i_a: Vec<f64> = geo
        .iter()
        .zip(&m_a)
        .map(|(g, m)| m * g.c * g.c / 4.0 + PI * rho * g.c.powi(4) * g.dr / 128.0)
        .collect();
    let mut i_eff = i_rib.clone();
    for (j, g) in geo.iter().enumerate() {
        for &(i, w) in &g.w {
            i_eff[i] += w * i_a[j];
        }
    }
    // Stroke-axis inertia of the wing's own mass (blade mass at its rib radius, pitching
    // part at its rib radius too: the chordwise offset is second order).
    let i_wing: f64 = bw.ribs.iter().map(|r| r.mass_kg * r.r_m * r.r_m).sum();

    let mut act_model = model.actuator;
    if !sw.friction {
        act_model.bearing_coulomb_nm = 0.0;
    }
    // Soft start: the controller ramps the commanded amplitude over the first period
    // (smoothstep), as a rig's firmware does, so the start does not demand a step in
    // velocity.
    let ramp_s = period;
    let reference = |t: f64| {
        let (p, pd) = (stroke.angle_rad(t), stroke.rate_rad_per_s(t));
        if t >= ramp_s {
            return (p, pd);
        }
        let x = (t / ramp_s).max(0.0);
        let w = x * x * (3.0 - 2.0 * x);
        let wd = 6.0 * x * (1.0 - x) / ramp_s;
        (w * p, w * pd + wd * p)
    };
    // Induced inflow (downwash) of the wing's own wake, uniform over the swept sector
    // A = Φ (R² − r₀²)/2 (Φ the commanded peak-to-peak stroke): Rankine–Froude momentum
    // balance with the apparent mass of the uniform inflow mode (Pitt & Peters 1981,
    // (8/3) ρ R³, scaled by the sector's share Φ/2π): m dw/dt = L − 2ρA w|w|.
    let sweep = match stroke {
        Stroke::Revolve { .. } => TAU,
        _ => (2.0 * stroke_amplitude(stroke)).clamp(0.1, TAU),
    };
    let disc = 0.5 * sweep * (bw.tip_m.powi(2) - bw.root_m.powi(2));
    let m_inflow = 8.0 / 3.0 * rho * bw.tip_m.powi(3) * sweep / TAU;
    let mut w_i = 0.0f64;
    let use_actuator = sw.actuator && !matches!(stroke, Stroke::Revolve { .. });
    let mut act = Actuator::new(act_model, bw.force_constant_n_per_a, stroke.angle_rad(0.0));

    let mut theta: Vec<f64> = bw.ribs.iter().map(|r| r.rest_rad).collect();
    let mut theta_dot = vec![0.0; nr];
    let mut theta_ddot = vec![0.0; nr];
    let mut jones = vec![JonesState::default(); ns];
    let mut phi_dot = if use_actuator {
        0.0
    } else {
        stroke.rate_rad_per_s(0.0)
    };
    let mut out = Series {
        dt_s: h,
        phi_rad: Vec::with_capacity(n_steps),
        phi_dot_rad_per_s: Vec::with_capacity(n_steps),
        lift_n: Vec::with_capacity(n_steps),
        torque_nm: Vec::with_capacity(n_steps),
        mean_pitch_rad: Vec::with_capacity(n_steps),
        saturation_fraction: 0.0,
    };
    let mut q_strip = vec![0.0; ns];
    let mut fz_strip = vec![0.0; ns];
    let mut fx_strip = vec![0.0; ns];
    let mut th_s = vec![0.0; ns];
    let mut thdd_s = vec![0.0; ns];
    for step in 0..n_steps {
        let t = step as f64 * h;
        // 1. Strip kinematics and circulatory forces from the current state.
        let mut load = 0.0;
        let mut i_added_stroke = 0.0;
        let mut lift_circ = 0.0;
        for (j, g) in geo.iter().enumerate() {
            let (mut th, mut thd, mut thdd) = (0.0, 0.0, 0.0);
            for &(i, w) in &g.w {
                th += w * theta[i];
                thd += w * theta_dot[i];
                thdd += w * theta_ddot[i];
            }
            th_s[j] = th;
            thdd_s[j] = thdd;
            let (st, ct) = th.sin_cos();
            let v = g.r * phi_dot;
            // Air-relative flow at the ¾-chord point, normal and tangential.
            // The air moves down at w_i: relative flow (0, −w_i) adds w_i sin θ normal and
            // w_i cos θ along the chord.
            let u_n = -v * ct + 0.75 * g.c * thd + w_i * st;
            let u_t = v * st + w_i * ct;
            let speed = (u_n * u_n + u_t * u_t).sqrt();
            let floor = 1e-9;
            let sa = u_n / speed.max(floor);
            let cos_a = u_t.abs() / speed.max(floor);
            let ds = speed * h / (0.5 * g.c);
            let sa_e = if sw.wake_memory {
                jones[j].advance(sa, ds)
            } else {
                sa
            };
            let q = 0.5 * rho * speed * speed;
            let camber_per_cn = if sw.camber {
                q * g.c / (8.0 * bw.tension_n_per_m)
            } else {
                0.0
            };
            let nf = normal_force(model, kp, sa_e, sa, cos_a, camber_per_cn);
            let n = q * g.c * g.dr * nf.cn;
            // Generalised pitch force of a normal force at x_cp c: −x_cp c N.
            q_strip[j] = -nf.x_cp * g.c * n;
            fx_strip[j] = n * ct;
            fz_strip[j] = -n * st;
            lift_circ += fz_strip[j];
            // Added mass: the θ̈ part of the stroke load is explicit (last step's θ̈,
            // small); the φ̈ parts are implicit (inertias).
            load += g.r * fx_strip[j] + m_a[j] * 0.5 * g.c * thdd * ct * g.r;
            i_added_stroke += m_a[j] * g.r * g.r * ct * ct;
        }
        if sw.induced_inflow && disc > 0.0 {
            w_i += h * (lift_circ - 2.0 * rho * disc * w_i * w_i.abs()) / m_inflow;
        }
        // 2. The stroke: actuator with the wing's inertia and load.
        let (phi, phi_ddot, torque);
        if use_actuator {
            act.advance(t, h, i_wing + i_added_stroke, load, &reference);
            phi = act.state.phi;
            phi_dot = act.state.phi_dot;
            phi_ddot = act.state.phi_ddot;
            let l = act.model.crank_radius_m;
            torque = act.k_f * act.state.current_a * l * phi.cos();
        } else {
            let s = stroke.state(t + h);
            phi = s.angle_rad;
            phi_dot = s.rate_rad_per_s;
            phi_ddot = s.accel_rad_per_s2;
            torque = (i_wing + i_added_stroke) * phi_ddot - load;
        }
        // 3. Ribs, with the added mass's φ̈ coupling from the current φ̈.
        let mut qr = vec![0.0; nr];
        for (j, g) in geo.iter().enumerate() {
            let ct = th_s[j].cos();
            let q_nc = 0.5 * g.c * m_a[j] * g.r * phi_ddot * ct;
            for &(i, w) in &g.w {
                qr[i] += w * (q_strip[j] + q_nc);
            }
        }
        let mut lift = 0.0;
        for i in 0..nr {
            let rib = &bw.ribs[i];
            let (st, ct) = theta[i].sin_cos();
            let d = 0.5 * rib.chord_m;
            let Some(k) = rib.stiffness_nm_per_rad else {
                theta_dot[i] = 0.0;
                theta_ddot[i] = 0.0;
                continue;
            };
            // Inertial and gravity loads of the pitching mass.
            let q_in = m_p[i] * d * rib.r_m * phi_ddot * ct - m_p[i] * G * d * st
                + i_rib[i] * phi_dot * phi_dot * st * ct;
            let over = theta[i].abs() - model.pitch_stop_rad;
            let k_stop = if over > 0.0 {
                model.pitch_stop_stiffness_nm_per_rad
            } else {
                0.0
            };
            let q_spring = -k * (theta[i] - rib.rest_rad) - k_stop * over * theta[i].signum();
            let ie = i_eff[i];
            let c = rib.damping_nms_per_rad;
            let mut w = (ie * theta_dot[i] + h * (qr[i] + q_in + q_spring))
                / (ie + h * c + h * h * (k + k_stop));
            if sw.friction {
                let dw = h * rib.coulomb_nm / ie;
                w = w.signum() * (w.abs() - dw).max(0.0);
            }
            theta_ddot[i] = (w - theta_dot[i]) / h;
            theta_dot[i] = w;
            theta[i] += h * w;
            // The rib's centre of mass z = −d cos θ: the sensor sees −m z̈.
            let (st2, ct2) = theta[i].sin_cos();
            let zdd = d * (theta_ddot[i] * st2 + theta_dot[i] * theta_dot[i] * ct2);
            lift -= m_p[i] * zdd;
        }
        // Added-mass vertical force with the current accelerations.
        for (j, g) in geo.iter().enumerate() {
            let (st, ct) = th_s[j].sin_cos();
            let a_n = g.r * phi_ddot * ct - 0.5 * g.c * thdd_s[j];
            lift += fz_strip[j] + m_a[j] * a_n * st;
        }
        if !(lift.is_finite() && phi.is_finite() && theta.iter().all(|x| x.is_finite())) {
            return Err(Error::Wing(wing::Error::Unstable(format!(
                "emulated rig physics diverged at t = {t:.4} s"
            ))));
        }
        out.phi_rad.push(phi);
        out.phi_dot_rad_per_s.push(phi_dot);
        out.lift_n.push(lift);
        out.torque_nm.push(torque);
        out.mean_pitch_rad
            .push(theta.iter().map(|x| x.abs()).sum::<f64>() / nr.max(1) as f64);
    }
    out.saturation_fraction = act.saturation_fraction();
    Ok(out)
}

/// The commanded stroke amplitude, rad (0 for a revolving stroke).
pub fn stroke_amplitude(s: &Stroke) -> f64 {
    match *s {
        Stroke::Sinusoid { amplitude_rad, .. } | Stroke::Triangle { amplitude_rad, .. } => {
            amplitude_rad.abs()
        }
        Stroke::Revolve { .. } => 0.0,
    }
}

/// The mean lift with each mechanism switched off in turn, for one build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MechanismBreakdown {
    /// Everything on, N.
    pub all_n: f64,
    /// Without wake memory (quasi-steady circulation), N.
    pub no_wake_memory_n: f64,
    /// Without membrane camber, N.
    pub no_camber_n: f64,
    /// Without Coulomb friction (ribs and bearing), N.
    pub no_friction_n: f64,
    /// Without the actuator (the commanded stroke exactly), N.
    pub no_actuator_n: f64,
    /// Without the finite-span lift slope (2π), N.
    pub no_span_correction_n: f64,
    /// Without the wake's induced inflow, N.
    pub no_induced_inflow_n: f64,
    /// Commanded stroke amplitude, rad.
    pub commanded_amplitude_rad: f64,
    /// Achieved stroke amplitude (everything on), rad.
    pub achieved_amplitude_rad: f64,
    /// Fraction of controller samples at the current limit (everything on).
    pub saturation_fraction: f64,
}

/// Mean lift of `bw` on `stroke` after `settle_cycles`, over `cycles` cycles, with each
/// mechanism switched off in turn ([`MechanismBreakdown`]). Seven runs.
pub fn mechanism_breakdown(
    bw: &BuiltWing,
    stroke: &Stroke,
    model: &PhysicsModel,
    settle_cycles: u32,
    cycles: u32,
) -> Result<MechanismBreakdown> {
    let p = stroke.period_s();
    let from = f64::from(settle_cycles) * p;
    let len = f64::from(cycles) * p;
    let run = |sw: Switches| simulate(bw, stroke, model, sw, from + len);
    let all = run(Switches::ALL)?;
    let mean = |sw: Switches| -> Result<f64> { Ok(run(sw)?.mean_lift(from, len)) };
    let a = Switches::ALL;
    Ok(MechanismBreakdown {
        all_n: all.mean_lift(from, len),
        no_wake_memory_n: mean(Switches {
            wake_memory: false,
            ..a
        })?,
        no_camber_n: mean(Switches { camber: false, ..a })?,
        no_friction_n: mean(Switches {
            friction: false,
            ..a
        })?,
        no_actuator_n: mean(Switches {
            actuator: false,
            ..a
        })?,
        no_span_correction_n: mean(Switches {
            finite_span: false,
            ..a
        })?,
        no_induced_inflow_n: mean(Switches {
            induced_inflow: false,
            ..a
        })?,
        commanded_amplitude_rad: stroke_amplitude(stroke),
        achieved_amplitude_rad: all.amplitude(from, len),
        saturation_fraction: all.saturation_fraction,
    })
}

/// One run's physical reality: the build, its time series from the stroke's start, and
/// the lever arm used for the emulated moments.
#[derive(Debug, Clone)]
pub struct PhysicalRun {
    /// The as-built wing.
    pub built: BuiltWing,
    /// The time series (from the actuator's start).
    pub series: Series,
    /// Stroke period, s.
    pub period_s: f64,
    /// Settle cycles before the measured ones.
    pub settle_cycles: u32,
    /// Measured cycles.
    pub cycles: u32,
    /// r₂ (second-moment radius), m.
    pub r2_m: f64,
}

impl PhysicalRun {
    /// Simulate `wing` commanded with `stroke` for `duration_s`, drawing the build from
    /// `rng`.
    pub fn evaluate(
        wing: &Wing,
        stroke: &Stroke,
        model: &PhysicsModel,
        settle_cycles: u32,
        cycles: u32,
        duration_s: f64,
        rng: &mut ChaCha12Rng,
    ) -> Result<PhysicalRun> {
        model.validate()?;
        let built = build(wing, model, rng);
        let series = simulate(&built, stroke, model, Switches::ALL, duration_s)?;
        Ok(PhysicalRun {
            built,
            series,
            period_s: stroke.period_s(),
            settle_cycles,
            cycles,
            r2_m: wing.second_moment_radius_m(),
        })
    }

    /// Mean lift over the measured cycles (before sensor noise), N.
    pub fn expected_mean_lift_n(&self) -> f64 {
        self.series.mean_lift(
            f64::from(self.settle_cycles) * self.period_s,
            f64::from(self.cycles) * self.period_s,
        )
    }

    /// Achieved stroke amplitude over the measured cycles, rad.
    pub fn achieved_amplitude_rad(&self) -> f64 {
        self.series.amplitude(
            f64::from(self.settle_cycles) * self.period_s,
            f64::from(self.cycles) * self.period_s,
        )
    }

    /// (lift N, torque N·m, φ rad, φ̇ rad/s) at `t_s` since the stroke started (linear
    /// interpolation; held at the last sample beyond the end).
    pub fn at(&self, t_s: f64) -> (f64, f64, f64, f64) {
        let s = &self.series;
        let n = s.lift_n.len();
        let x = (t_s / s.dt_s).max(0.0);
        let i = (x.floor() as usize).min(n - 1);
        let j = (i + 1).min(n - 1);
        let f = (x - i as f64).clamp(0.0, 1.0);
        let lerp = |v: &[f64]| v[i] + f * (v[j] - v[i]);
        (
            lerp(&s.lift_n),
            lerp(&s.torque_nm),
            lerp(&s.phi_rad),
            lerp(&s.phi_dot_rad_per_s),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jones_step_matches_the_indicial_function() {
        let mut s = JonesState::default();
        let ds = 0.01;
        let mut x = 0.0;
        for k in 1..=2000 {
            let e = s.advance(1.0, ds);
            x += ds;
            if k % 100 == 0 {
                let phi = 1.0 - 0.165 * (-0.0455 * x).exp() - 0.335 * (-0.3 * x).exp();
                assert!((e - phi).abs() < 1e-9, "s = {x}: {e} vs {phi}");
            }
        }
    }

    #[test]
    fn helmholtz_slope_limits() {
        assert!((finite_lift_slope(1e6) - TAU).abs() < 1e-4);
        // Low-AR limit πAR/2 (slender-wing theory).
        let ar = 0.01;
        assert!((finite_lift_slope(ar) / (PI * ar / 2.0) - 1.0).abs() < 0.01);
    }

    #[test]
    fn normal_force_is_capped_and_odd() {
        let m = PhysicsModel::default();
        for k in 0..=90 {
            let a = (k as f64).to_radians();
            let n = normal_force(&m, 4.0, a.sin(), a.sin(), a.cos(), 0.1);
            let n2 = normal_force(&m, 4.0, -a.sin(), -a.sin(), a.cos(), 0.1);
            assert!(n.cn.abs() <= m.max_normal_force_coefficient + 1e-12);
            assert!((n.cn + n2.cn).abs() < 1e-12);
            assert!(n.camber <= m.max_camber);
        }
    }
}
