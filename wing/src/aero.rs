//! Quasi-steady blade-element aerodynamics (Sane & Dickinson 2002), shared by every engine.
//!
//! Each blade is a flat rectangular plate with its spar (pitch axis) at `x̂0` chords behind
//! the leading edge. Per spanwise element at distance `s` along the spar the model takes
//! the air velocity relative to the spar point, drops its spanwise component (U), and
//! forms, with α the angle between U and the chord line folded into [0, 90°]:
//!
//! * **translational lift and drag**, ½ρc|U|²C_L(α) perpendicular to U and ½ρc|U|²C_D(α)
//!   along U, with the robofly fits (Sane & Dickinson 2001/2002, α in degrees)
//!   C_L = 0.225 + 1.58 sin(2.13α − 7.20°), C_D = 1.92 − 1.55 cos(2.04α − 9.82°). The
//!   lift points to the side the flow pushes the plate (geometry gives the sign); at
//!   exactly α = 0° or 90° that side is undefined and the lift is zero (the fit's
//!   C_L(90°) = 0.101 is a curve-fit artefact; by symmetry a plate broadside to the flow
//!   makes no lift). This is what makes a rigid vertical plate (CD-A) lift-free.
//! * **rotational circulation**, F_rot = C_rot ρ ω_p c² |U| normal to the plate, with
//!   C_rot = π(0.75 − x̂0) (x̂0 from the edge facing the flow, so 1 − x̂0 when the flow
//!   arrives from the trailing edge) and ω_p the blade's angular velocity about its own span. We take
//!   **ρ**, not ½ρ (Sane & Dickinson 2002 eq. 7 write ρ; Whitney & Wood 2010 also use ρ).
//!   Its sign is that of the Kutta–Joukowski force ρ U × Γ with Γ along ω_p (pitching up
//!   adds to the lift).
//! * **added mass**, dF_a = −(π/4)ρc²(n̂·a) dr normal to the plate, a the acceleration of
//!   the mid-chord point. It is proportional to acceleration, so it is not computed here:
//!   an engine treats it as a (rank-one) inertia, see [`added_mass_per_span_kg_per_m`].
//! * **centre of pressure** x_cp/c = 0.82 α/π + 0.05 (α in rad) behind the edge that
//!   faces the flow (the spar-side leading edge in normal flapping). Translational and
//!   rotational forces act there; this offset from the spar is what twists a passive wing.
//!
//! * **rotational damping** (purdue-biorobotics/flappy, after Whitney & Wood 2010):
//!   M_rd = −C_rd ρ |ω_p| ω_p c⁴ L / 8 about the span, C_rd = 5: the drag of a plate
//!   spinning about its spar. Quasi-steady translational terms vanish when the blade
//!   tumbles at stroke reversal; without this term a very soft rib can autorotate.
//!
//! Left out on purpose, as in the paper: wake capture.
//!
//! **Spanwise integration**: two-point Gauss–Legendre per blade. The air velocity is linear
//! along a rigid blade, so for a blade at constant α the integrand |U|²·(lever arm) is at
//! most cubic in s and the two-point rule is exact (it reproduces the r̂₂ moment of a
//! revolving rectangle exactly); where α varies along a blade it is an O(L⁴) rule.
//! The same two points carry the added mass (half each), so its first and second
//! spanwise moments are exact.
//!
//! All vectors are world-frame `[f64; 3]`, SI units.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::error::{Error, Result};
use crate::model::Blade;

/// Default air density, kg/m³ (ISA sea level, 15 °C).
pub const DEFAULT_AIR_DENSITY_KG_PER_M3: f64 = 1.225;

/// Aerodynamic model parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AeroParams {
    /// Air density ρ in kg/m³, in [0, 10]; 0 turns aerodynamics off. Default 1.225.
    pub air_density_kg_per_m3: f64,
    /// Include the rotational-circulation force. Default true.
    pub rotational: bool,
    /// Include the added-mass force. Default true.
    pub added_mass: bool,
    /// Rotational damping coefficient C_rd (dimensionless), in [0, 50]; 0 turns the term
    /// off. Default 5 (flappy).
    pub rotational_damping_coefficient: f64,
}

impl Default for AeroParams {
    fn default() -> Self {
        AeroParams {
            air_density_kg_per_m3: DEFAULT_AIR_DENSITY_KG_PER_M3,
            rotational: true,
            added_mass: true,
            rotational_damping_coefficient: 5.0,
        }
    }
}

impl AeroParams {
    /// Check the documented ranges.
    pub fn validate(&self) -> Result<()> {
        let r = self.air_density_kg_per_m3;
        let crd = self.rotational_damping_coefficient;
        if !(crd.is_finite() && (0.0..=50.0).contains(&crd)) {
            return Err(Error::invalid(
                "aero.rotational_damping_coefficient",
                format!("{crd} is outside [0, 50]"),
            ));
        }
        if r.is_finite() && (0.0..=10.0).contains(&r) {
            Ok(())
        } else {
            Err(Error::invalid(
                "aero.air_density_kg_per_m3",
                format!("{r} is outside [0, 10]"),
            ))
        }
    }
}

/// Translational lift coefficient (robofly fit) at α in radians, folded into [0, π/2].
pub fn lift_coefficient(alpha_rad: f64) -> f64 {
    let a = alpha_rad.to_degrees();
    0.225 + 1.58 * (2.13 * a - 7.20).to_radians().sin()
}

/// Translational drag coefficient (robofly fit) at α in radians, folded into [0, π/2].
pub fn drag_coefficient(alpha_rad: f64) -> f64 {
    let a = alpha_rad.to_degrees();
    1.92 - 1.55 * (2.04 * a - 9.82).to_radians().cos()
}

/// Chordwise centre of pressure from the edge facing the flow, in chords: 0.82 α/π + 0.05.
pub fn centre_of_pressure_chords(alpha_rad: f64) -> f64 {
    0.82 * alpha_rad / PI + 0.05
}

/// Rotational-circulation coefficient C_rot = π(0.75 − x̂0) for a pitch axis at x̂0 chords.
pub fn rotational_coefficient(pitch_axis_chords: f64) -> f64 {
    PI * (0.75 - pitch_axis_chords)
}

/// Added mass per unit span of a flat plate of chord `chord_m`: (π/4)ρc², kg/m.
pub fn added_mass_per_span_kg_per_m(params: &AeroParams, chord_m: f64) -> f64 {
    if params.added_mass {
        PI / 4.0 * params.air_density_kg_per_m3 * chord_m * chord_m
    } else {
        0.0
    }
}

/// Intervals of each coefficient table (see [`coefficients_tabulated`]).
const TABLE_INTERVALS: usize = 1024;

/// C_L, C_D and x_cp/c tabulated against t = tan α on [0, 1] (α ≤ 45°) and against
/// t = cot α on [0, 1] (α ≥ 45°): both are smooth in t, so linear interpolation is
/// accurate to ~1e-6 everywhere, and a lookup needs no atan2, sin or cos.
///
/// Built once per process ([`coefficient_table`]); an engine fetches the reference once
/// per evaluation and looks up with the inlined [`CoefficientTable::lookup`] (fixed-size
/// rows, so no bounds checks and no lazy-initialisation check per station).
pub struct CoefficientTable {
    below_45: Box<[[f64; 3]; TABLE_INTERVALS + 1]>,
    above_45: Box<[[f64; 3]; TABLE_INTERVALS + 1]>,
}

static TABLE: std::sync::LazyLock<CoefficientTable> = std::sync::LazyLock::new(|| {
    let build = |alpha_of_t: &dyn Fn(f64) -> f64| {
        Box::new(std::array::from_fn(|i| {
            let a = alpha_of_t(i as f64 / TABLE_INTERVALS as f64);
            [
                lift_coefficient(a),
                drag_coefficient(a),
                centre_of_pressure_chords(a),
            ]
        }))
    };
    CoefficientTable {
        below_45: build(&|t: f64| t.atan()),
        above_45: build(&|t: f64| PI / 2.0 - t.atan()),
    }
});

/// The process's coefficient table (built on first use).
pub fn coefficient_table() -> &'static CoefficientTable {
    &TABLE
}

impl CoefficientTable {
    /// `[C_L, C_D, x_cp/c]` at the angle of attack α = atan2(`normal_speed`,
    /// `chord_speed`) (both ≥ 0, not both 0), by linear interpolation. Matches the
    /// analytic fits to better than 1e-5.
    #[inline(always)] // into each instruction-set build of the chain step loop
    pub fn lookup(&self, normal_speed: f64, chord_speed: f64) -> [f64; 3] {
        let (t, table) = if normal_speed <= chord_speed {
            (normal_speed / chord_speed, &*self.below_45)
        } else {
            (chord_speed / normal_speed, &*self.above_45)
        };
        let x = t * TABLE_INTERVALS as f64;
        // t ∈ [0, 1], so x ∈ [0, 1024]; the saturating cast maps NaN to 0 (as `as usize`
        // did) and the `min` keeps i + 1 in range, which lets the compiler drop the
        // bounds checks.
        let i = ((x as u32) as usize).min(TABLE_INTERVALS - 1);
        let f = x - i as f64;
        let (a, b) = (table[i], table[i + 1]);
        [
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
        ]
    }
}

/// `[C_L, C_D, x_cp/c]` at the angle of attack α = atan2(`normal_speed`, `chord_speed`)
/// (both ≥ 0, not both 0): [`CoefficientTable::lookup`] on the process's table.
#[inline]
pub fn coefficients_tabulated(normal_speed: f64, chord_speed: f64) -> [f64; 3] {
    TABLE.lookup(normal_speed, chord_speed)
}

/// The two Gauss–Legendre stations along a blade of span `span_m`, metres from its
/// inboard edge, each carrying weight `span_m / 2`.
pub fn gauss_stations_m(span_m: f64) -> [f64; 2] {
    let d = 0.5 / 3f64.sqrt();
    [span_m * (0.5 - d), span_m * (0.5 + d)]
}

/// The pose and velocity of one blade, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BladeKinematics {
    /// Spar point at the blade's inboard edge, m.
    pub origin_m: [f64; 3],
    /// Unit span axis (along the spar, outboard).
    pub span_axis: [f64; 3],
    /// Unit chord axis, from leading to trailing edge (−z of the blade at rest).
    pub chord_axis: [f64; 3],
    /// Unit plate normal, `span_axis × chord_axis`.
    pub normal: [f64; 3],
    /// Velocity of the spar point at the inboard edge, m/s.
    pub origin_velocity_m_per_s: [f64; 3],
    /// Angular velocity, rad/s.
    pub angular_velocity_rad_per_s: [f64; 3],
}

/// The aerodynamic load on a blade (without added mass).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AeroLoad {
    /// Resultant force, N.
    pub force_n: [f64; 3],
    /// Moment of the force about the world origin, N·m.
    pub moment_origin_nm: [f64; 3],
    /// An estimate of −∂f_n/∂v_n, the aerodynamic damping of the blade's motion along its
    /// normal, N·s/m: Σ ½ρc·w·|U|·(2 C_D(α) + 3.4 cos²α) over the stations (drag's
    /// quadratic law, plus the lift-curve slope dC_L/dα ≈ 3.4 /rad near α = 0). Engines
    /// use it only to make the aerodynamic damping implicit; the force itself is exact.
    pub normal_damping_ns_per_m: f64,
    /// −∂M_rd/∂ω_p of the rotational damping, N·m·s/rad (for the same implicit use).
    pub pitch_damping_nms_per_rad: f64,
}

#[inline]
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Translational + rotational force on one blade, integrated over its span with the
/// two-point Gauss rule (see the module docs).
///
/// Evaluated in the blade's own (span ŝ, chord ĉ, normal n̂) frame: the air speeds are
/// linear in the station's distance s along the span, u(s) = u(0) + s·u′, and a force
/// f_c ĉ + f_n n̂ at s ŝ + d ĉ from the origin has the moment s f_c n̂ − s f_n ĉ + d f_n ŝ
/// about it (n̂ = ŝ × ĉ), so the stations only accumulate scalars and the world-frame
/// force and moment are formed once per blade.
pub fn blade_load(params: &AeroParams, blade: &Blade, kin: &BladeKinematics) -> AeroLoad {
    blade_load_with::<false>(coefficient_table(), params, blade, kin)
}

/// `a·b + c`: fused (one rounding, [`f64::mul_add`]) when `FUSED`, otherwise the plain
/// product and sum, so the unfused build is exactly the expression it replaces.
#[inline(always)]
fn madd<const FUSED: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FUSED { a.mul_add(b, c) } else { a * b + c }
}

/// [`blade_load`] with the coefficient table given (an engine fetches it once per
/// evaluation). `FUSED` makes the stations' multiply-adds fused: the chain engine's
/// choice (its step loop is built with FMA); [`blade_load`] is the unfused one, which the
/// rapier engine calls from a baseline build.
#[inline(always)] // into each instruction-set build of the chain step loop
pub fn blade_load_with<const FUSED: bool>(
    table: &CoefficientTable,
    params: &AeroParams,
    blade: &Blade,
    kin: &BladeKinematics,
) -> AeroLoad {
    let rho = params.air_density_kg_per_m3;
    let mut load = AeroLoad::default();
    if rho == 0.0 {
        return load;
    }
    let c = blade.chord_m;
    let x0 = blade.pitch_axis_chords;
    let w = blade.span_m / 2.0;
    let omega = kin.angular_velocity_rad_per_s;
    let (span, chord, normal) = (kin.span_axis, kin.chord_axis, kin.normal);
    let pitch_rate = dot(omega, span);
    let c2 = c * c;
    let krd = params.rotational_damping_coefficient * rho * (c2 * c2) * blade.span_m / 8.0;
    let m_rd = -krd * pitch_rate.abs() * pitch_rate;
    load.pitch_damping_nms_per_rad = 2.0 * krd * pitch_rate.abs();
    // Air speeds along the chord and the normal at the origin, and their rates along s.
    let v0 = kin.origin_velocity_m_per_s;
    let dv = cross(omega, span);
    let (uc0, un0) = (-dot(v0, chord), -dot(v0, normal));
    let (duc, dun) = (-dot(dv, chord), -dot(dv, normal));
    let q = 0.5 * rho * c * w;
    // C_rot for the flow arriving from the leading edge (uc ≥ 0) and from the trailing
    // edge (uc < 0): with the flow from the trailing edge that edge leads, the pitch axis
    // sits 1 − x̂0 behind it, so C_rot = π(0.75 − (1 − x̂0)). Without this the
    // reversed-flow rotational force would feed pitching instead of damping it.
    let (c_rot_fwd, c_rot_rev) = if params.rotational {
        (rotational_coefficient(x0), rotational_coefficient(1.0 - x0))
    } else {
        (0.0, 0.0)
    };
    let krot_base = -rho * c2 * w * pitch_rate;
    // Σ f_c, Σ f_n; Σ s f_c, Σ s f_n, Σ d f_n.
    let (mut fc_sum, mut fn_sum) = (0.0, 0.0);
    let (mut m_n, mut m_c, mut m_s) = (0.0, 0.0, m_rd);
    for s in gauss_stations_m(blade.span_m) {
        // Air relative to the plate, in the plate's (chord, normal) plane.
        let uc = madd::<FUSED>(s, duc, uc0);
        let un = madd::<FUSED>(s, dun, un0);
        let u2 = madd::<FUSED>(uc, uc, un * un);
        if u2 < 1e-24 {
            continue;
        }
        let u = u2.sqrt();
        let [cl, cd, xcp] = table.lookup(un.abs(), uc.abs());
        // 3.4 cos²α = 3.4 uc²/|U|².
        load.normal_damping_ns_per_m += q * u * (2.0 * cd + 3.4 * uc * uc / u2);
        // Drag along the air velocity; lift perpendicular (see module docs for the sign).
        let kd = q * cd * u;
        let kl = q * cl * u * sgn(un * uc);
        let forward = uc >= 0.0;
        let c_rot = if forward { c_rot_fwd } else { c_rot_rev };
        let krot = krot_base * c_rot * u * sgn(uc);
        let f_c = madd::<FUSED>(kd, uc, -(kl * un));
        let f_n = madd::<FUSED>(kd, un, kl * uc) + krot;
        // Centre of pressure, measured from the edge facing the flow.
        let d = if forward {
            (xcp - x0) * c
        } else {
            (1.0 - x0 - xcp) * c
        };
        fc_sum += f_c;
        fn_sum += f_n;
        m_n = madd::<FUSED>(s, f_c, m_n);
        m_c = madd::<FUSED>(s, f_n, m_c);
        m_s = madd::<FUSED>(d, f_n, m_s);
    }
    let f = [
        fc_sum * chord[0] + fn_sum * normal[0],
        fc_sum * chord[1] + fn_sum * normal[1],
        fc_sum * chord[2] + fn_sum * normal[2],
    ];
    let mo = cross(kin.origin_m, f);
    for k in 0..3 {
        load.force_n[k] = f[k];
        load.moment_origin_nm[k] = mo[k] + m_n * normal[k] - m_c * chord[k] + m_s * span[k];
    }
    load
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_at_the_check_angles() {
        // Check values of the Sane & Dickinson (2001/2002) robofly fits (α in degrees, C_L,
        // C_D); `docs/physics.md` tabulates them.
        let checks = [
            (0.0, 0.027, 0.393),
            (20.0, 1.140, 0.591),
            (30.0, 1.546, 0.953),
            (45.0, 1.8046, 1.7037),
            (60.0, 1.585, 2.515),
            (90.0, 0.101, 3.461),
        ];
        for (a, cl, cd) in checks {
            let r = f64::to_radians(a);
            assert!((lift_coefficient(r) - cl).abs() < 1.5e-3, "C_L({a})");
            assert!((drag_coefficient(r) - cd).abs() < 1.5e-3, "C_D({a})");
        }
        // Rotational coefficient π(0.75 − x̂0) (Sane & Dickinson 2002): π/2 for x̂0 = 0.25.
        assert!((rotational_coefficient(0.25) - PI / 2.0).abs() < 1e-12);
        assert!((rotational_coefficient(0.0) - 2.356).abs() < 1e-3);
        assert!((centre_of_pressure_chords(PI / 2.0) - 0.46).abs() < 1e-12);
    }

    #[test]
    fn tabulated_coefficients_match_the_fits() {
        for i in 0..=9000 {
            let alpha = (i as f64 / 9000.0) * PI / 2.0;
            let (n, c) = alpha.sin_cos();
            let [cl, cd, xcp] = coefficients_tabulated(n.abs(), c.abs());
            assert!(
                (cl - lift_coefficient(alpha)).abs() < 1e-5,
                "C_L at {alpha}"
            );
            assert!(
                (cd - drag_coefficient(alpha)).abs() < 1e-5,
                "C_D at {alpha}"
            );
            assert!((xcp - centre_of_pressure_chords(alpha)).abs() < 1e-6);
        }
    }

    #[test]
    fn documented_defaults_are_the_real_ones() {
        let p = AeroParams::default();
        assert_eq!(p.air_density_kg_per_m3, 1.225);
        assert!(p.rotational && p.added_mass);
        assert_eq!(p.rotational_damping_coefficient, 5.0);
        let parsed: AeroParams = serde_json::from_str("{}").expect("parse");
        assert_eq!(parsed, p);
        assert!(
            AeroParams {
                air_density_kg_per_m3: -1.0,
                ..p
            }
            .validate()
            .is_err()
        );
    }

    fn plate_kin(vel: [f64; 3]) -> BladeKinematics {
        BladeKinematics {
            origin_m: [0.0; 3],
            span_axis: [1.0, 0.0, 0.0],
            chord_axis: [0.0, 0.0, -1.0],
            normal: [0.0, 1.0, 0.0],
            origin_velocity_m_per_s: vel,
            angular_velocity_rad_per_s: [0.0; 3],
        }
    }

    fn blade() -> Blade {
        Blade {
            span_m: 0.1,
            chord_m: 0.05,
            mass_kg: 1e-3,
            pitch_axis_chords: 0.0,
            twist: None,
            bend: None,
        }
    }

    #[test]
    fn broadside_plate_has_drag_only_and_it_opposes_motion() {
        let l = blade_load(
            &AeroParams::default(),
            &blade(),
            &plate_kin([0.0, 2.0, 0.0]),
        );
        let expect = 0.5 * 1.225 * 0.05 * 0.1 * 4.0 * drag_coefficient(PI / 2.0);
        assert!((l.force_n[1] + expect).abs() < 1e-12 * expect.max(1.0));
        assert_eq!(l.force_n[2], 0.0, "no lift broadside");
    }

    #[test]
    fn translating_plate_at_angle_lifts_up() {
        // Chord tilted so the trailing edge trails: moving +y with the TE swept to -y.
        let th: f64 = -0.6;
        let mut k = plate_kin([0.0, 3.0, 0.0]);
        k.chord_axis = [0.0, th.sin(), -th.cos()];
        k.normal = cross(k.span_axis, k.chord_axis);
        let l = blade_load(&AeroParams::default(), &blade(), &k);
        let alpha = PI / 2.0 - th.abs();
        let q = 0.5 * 1.225 * 0.05 * 0.1 * 9.0;
        // Tabulated coefficients: within 1e-5 of the fits.
        assert!((l.force_n[2] - q * lift_coefficient(alpha)).abs() < 1e-5 * q);
        assert!((l.force_n[1] + q * drag_coefficient(alpha)).abs() < 1e-5 * q);
    }
}
