//! The emulated rig's own wing physics: the as-built wing's ribs, skin, strips of
//! unsteady vortex aerodynamics with a lifting-line correction, and the solenoid
//! actuator, integrated together in time. See [`super::physical`] for the parameters and
//! `docs/rig.md` ("The emulated rig's physics") for the equations and sources.

// Index loops over panels, strips and ribs read like the equations.
#![allow(clippy::needless_range_loop, clippy::collapsible_if)]

use std::f64::consts::PI;

use super::actuator::Actuator;
use super::physical::PhysicsModel;
use super::vortex::{Section, SectionLoads, Strip, VortexSettings};
use wing::Wing;
use wing::stroke::Stroke;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// Which mechanisms are on (the [`super::physical::MechanismBreakdown`] turns them off one at a
/// time). All on for a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switches {
    /// Keep the wake across stroke reversals (off: each reversal deletes it).
    pub wake_memory: bool,
    /// Membrane camber and panel sag (off: the skin is flat between ribs).
    pub camber: bool,
    /// Joint friction at the ribs and in the stroke bearing.
    pub friction: bool,
    /// The solenoid and its loop (off: the stroke is exactly the commanded one).
    pub actuator: bool,
    /// Lifting-line induced velocity (off: pure strip theory).
    pub finite_span: bool,
}

impl Switches {
    /// Everything on.
    pub const ALL: Switches = Switches {
        wake_memory: true,
        camber: true,
        friction: true,
        actuator: true,
        finite_span: true,
    };
}

/// One rib of the as-built wing.
#[derive(Debug, Clone, PartialEq)]
pub struct Rib {
    /// Radius of the rib from the stroke axis (the blade's mid-span), m.
    pub r_m: f64,
    /// Chord, m.
    pub chord_m: f64,
    /// Blade span the rib carries, m.
    pub span_m: f64,
    /// Blade mass (rib, skin, spar share), kg.
    pub mass_kg: f64,
    /// Spring to the spar, N·m/rad; `None` = rigid (locked at its rest angle).
    pub stiffness_nm_per_rad: Option<f64>,
    /// Viscous damping of the joint, N·m·s/rad.
    pub damping_nms_per_rad: f64,
    /// Rest angle (glue alignment), rad.
    pub rest_rad: f64,
    /// Coulomb friction torque, N·m.
    pub coulomb_nm: f64,
}

/// The as-built wing: what this build of the design is.
#[derive(Debug, Clone, PartialEq)]
pub struct BuiltWing {
    /// Ribs, root to tip.
    pub ribs: Vec<Rib>,
    /// Root radius, m.
    pub root_m: f64,
    /// Tip radius, m.
    pub tip_m: f64,
    /// Blade boundaries (root, …, tip), m.
    pub edges_m: Vec<f64>,
    /// Skin pre-tension, N/m.
    pub tension_n_per_m: f64,
}

impl BuiltWing {
    /// The nominal build of `wing` (no tolerances) under `model`.
    pub fn nominal(wing: &Wing, model: &PhysicsModel) -> BuiltWing {
        let radii = wing.blade_root_radii_m();
        let ribs = wing
            .blades
            .iter()
            .zip(&radii)
            .map(|(b, r0)| Rib {
                r_m: r0 + 0.5 * b.span_m,
                chord_m: b.chord_m,
                span_m: b.span_m,
                mass_kg: b.mass_kg,
                stiffness_nm_per_rad: b
                    .twist
                    .map(|s| s.stiffness_nm_per_rad * model.wire_bending_ratio),
                damping_nms_per_rad: b.twist.map(|s| s.damping_nms_per_rad).unwrap_or(0.0),
                rest_rad: 0.0,
                coulomb_nm: model.joint_coulomb_nm,
            })
            .collect();
        let mut edges = radii.clone();
        edges.push(wing.root_offset_m + wing.span_m());
        BuiltWing {
            ribs,
            root_m: wing.root_offset_m,
            tip_m: wing.root_offset_m + wing.span_m(),
            edges_m: edges,
            tension_n_per_m: model.skin_tension_n_per_m,
        }
    }

    fn chord_at(&self, r: f64) -> f64 {
        for (k, rib) in self.ribs.iter().enumerate() {
            if r <= self.edges_m[k + 1] {
                return rib.chord_m;
            }
        }
        self.ribs.last().map(|r| r.chord_m).unwrap_or(0.0)
    }
}

/// The strips' geometry and how they hang on the ribs.
#[derive(Debug, Clone)]
struct StripGeom {
    r: f64,
    dr: f64,
    chord: f64,
    /// (rib index, weight) pairs: the strip's pitch is Σ w θ_rib (panel twist).
    weights: Vec<(usize, f64)>,
    /// Skin panel width S and position y across it (for the sag), m.
    panel_s: f64,
    panel_y: f64,
}

fn strips(w: &BuiltWing, n: usize) -> Vec<StripGeom> {
    let span = w.tip_m - w.root_m;
    let dr = span / n as f64;
    let nr = w.ribs.len();
    (0..n)
        .map(|i| {
            let r = w.root_m + (i as f64 + 0.5) * dr;
            let first = w.ribs[0].r_m;
            let last = w.ribs[nr - 1].r_m;
            let (weights, s, y) = if r <= first {
                (vec![(0, 1.0)], 2.0 * (first - w.root_m), first - r)
            } else if r >= last {
                (vec![(nr - 1, 1.0)], 2.0 * (w.tip_m - last), r - last)
            } else {
                let j = (0..nr - 1)
                    .find(|&j| r >= w.ribs[j].r_m && r <= w.ribs[j + 1].r_m)
                    .unwrap_or(0);
                let (a, b) = (w.ribs[j].r_m, w.ribs[j + 1].r_m);
                let f = (r - a) / (b - a);
                (vec![(j, 1.0 - f), (j + 1, f)], b - a, r - a)
            };
            StripGeom {
                r,
                dr,
                chord: w.chord_at(r),
                weights,
                panel_s: s.max(1e-6),
                panel_y: y.max(0.0),
            }
        })
        .collect()
}

/// Sag of the skin at chordwise distance `x` from the spar, per unit (p / 2N): the
/// one-mode solution of N ∇²w = −p on a panel of width S held by two ribs and the spar
/// (Song et al. 2008 for the membrane; the strip solution plus its first spar mode).
fn sag_shape(x: f64, y: f64, s: f64) -> (f64, f64) {
    let k = PI / s;
    let m = 8.0 * s * s / PI.powi(3) * (k * y).sin();
    let w = (y * (s - y) - m * (-k * x).exp()).max(0.0);
    let slope = if w > 0.0 { m * k * (-k * x).exp() } else { 0.0 };
    (w, slope)
}

/// A time series of one run of the physics (one sample per aerodynamic step).
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Time since the stroke started, s.
    pub t_s: Vec<f64>,
    /// Vertical force on the base (aerodynamic minus the wing's vertical momentum rate), N.
    pub lift_n: Vec<f64>,
    /// Torque the actuator applies to the stroke shaft, N·m.
    pub torque_nm: Vec<f64>,
    /// Stroke angle, rad.
    pub phi_rad: Vec<f64>,
    /// Stroke rate, rad/s.
    pub phi_dot: Vec<f64>,
    /// Coil current, A.
    pub current_a: Vec<f64>,
    /// Coil voltage, V.
    pub voltage_v: Vec<f64>,
    /// Largest |pitch| of any rib, rad.
    pub peak_pitch_rad: f64,
    /// Fraction of controller samples at the current limit.
    pub saturation_fraction: f64,
    /// Energy dissipated by joint friction (ribs and bearing) over the run, J.
    pub friction_energy_j: f64,
    /// Mean camber depth over the strips and time, relative to chord.
    pub mean_camber: f64,
    /// Time of the first measured sample, s.
    pub measure_from_s: f64,
}

impl Series {
    /// Indices of the samples in `[t0, t1)`.
    fn window(&self, t0: f64, t1: f64) -> std::ops::Range<usize> {
        let a = self.t_s.partition_point(|&t| t < t0);
        let b = self.t_s.partition_point(|&t| t < t1);
        a..b
    }

    /// Mean lift over `cycles` periods of `period_s` from `measure_from_s`, and the
    /// cycle-to-cycle sd, N.
    pub fn mean_lift(&self, period_s: f64, cycles: u32) -> (f64, f64) {
        let mut per = Vec::new();
        for k in 0..cycles {
            let t0 = self.measure_from_s + f64::from(k) * period_s;
            let r = self.window(t0, t0 + period_s);
            if !r.is_empty() {
                let n = r.len() as f64;
                per.push(self.lift_n[r].iter().sum::<f64>() / n);
            }
        }
        if per.is_empty() {
            return (0.0, 0.0);
        }
        let m = per.iter().sum::<f64>() / per.len() as f64;
        let var = if per.len() > 1 {
            per.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (per.len() - 1) as f64
        } else {
            0.0
        };
        (m, var.sqrt())
    }

    /// Half the peak-to-peak stroke over the measured window, rad.
    pub fn amplitude(&self, period_s: f64, cycles: u32) -> f64 {
        let t0 = self.measure_from_s;
        let r = self.window(t0, t0 + f64::from(cycles) * period_s);
        let v = &self.phi_rad[r];
        if v.is_empty() {
            return 0.0;
        }
        let hi = v.iter().cloned().fold(f64::MIN, f64::max);
        let lo = v.iter().cloned().fold(f64::MAX, f64::min);
        0.5 * (hi - lo)
    }

    /// Mean positive mechanical drive power τ φ̇ over the measured window, W.
    pub fn drive_power(&self, period_s: f64, cycles: u32) -> f64 {
        let t0 = self.measure_from_s;
        let r = self.window(t0, t0 + f64::from(cycles) * period_s);
        let n = r.len().max(1) as f64;
        r.map(|i| (self.torque_nm[i] * self.phi_dot[i]).max(0.0))
            .sum::<f64>()
            / n
    }
}

/// The aerodynamic model of the whole wing: one vortex strip per spanwise station and a
/// lifting-line correction across them. Public so tests can drive it with prescribed
/// kinematics.
#[derive(Debug, Clone)]
pub struct WingAero {
    /// Strip radii, m.
    pub r_m: Vec<f64>,
    /// Strip widths, m.
    pub dr_m: Vec<f64>,
    /// Strip chords, m.
    pub chord_m: Vec<f64>,
    strips: Vec<Strip>,
    gamma: Vec<f64>,
    w_ind: Vec<f64>,
    /// Apply the lifting-line correction.
    pub finite_span: bool,
}

/// What the caller prescribes for each strip at one step.
#[derive(Debug, Clone)]
pub struct StripMotion {
    /// Leading-edge X (arc length), m.
    pub x_m: f64,
    /// Leading-edge velocity along X, m/s.
    pub u_m_per_s: f64,
    /// Pitch, rad.
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
    /// Camber at vortex points, collocation points, and slope at collocation points.
    pub camber: (Vec<f64>, Vec<f64>, Vec<f64>),
}

impl WingAero {
    /// Strips at radii `r_m` with widths and chords.
    pub fn new(
        r_m: Vec<f64>,
        dr_m: Vec<f64>,
        chord_m: Vec<f64>,
        set: VortexSettings,
        finite_span: bool,
    ) -> WingAero {
        let n = r_m.len();
        WingAero {
            strips: (0..n).map(|_| Strip::new(set)).collect(),
            gamma: vec![0.0; n],
            w_ind: vec![0.0; n],
            r_m,
            dr_m,
            chord_m,
            finite_span,
        }
    }

    /// Lifting-line induced velocity magnitude at each strip from the last step's bound
    /// circulation: ŵ_i = −(1/4π) Σ_e ΔΓ_e / (r_i − r_e), trailing vortices at every strip
    /// edge, root and tip included (Prandtl; Katz & Plotkin §8.1).
    fn lifting_line(&mut self, speeds: &[f64]) {
        let n = self.r_m.len();
        let mut edges = Vec::with_capacity(n + 1);
        for i in 0..n {
            edges.push(self.r_m[i] - 0.5 * self.dr_m[i]);
        }
        edges.push(self.r_m[n - 1] + 0.5 * self.dr_m[n - 1]);
        for i in 0..n {
            let mut w = 0.0;
            for (e, &re) in edges.iter().enumerate() {
                let right = if e < n { self.gamma[e] } else { 0.0 };
                let left = if e > 0 { self.gamma[e - 1] } else { 0.0 };
                w += (right - left) / (self.r_m[i] - re);
            }
            let w = -w / (4.0 * PI);
            let cap = 0.5 * speeds[i].abs();
            let w = w.clamp(-cap, cap);
            self.w_ind[i] = 0.5 * self.w_ind[i] + 0.5 * w;
        }
    }

    /// One step of every strip. Returns the loads per unit span.
    pub fn step(
        &mut self,
        motion: &[StripMotion],
        dt: f64,
        half_stroke: u64,
        wake_vel: [f64; 2],
    ) -> Vec<SectionLoads> {
        let speeds: Vec<f64> = motion.iter().map(|m| m.u_m_per_s).collect();
        if self.finite_span {
            self.lifting_line(&speeds);
        }
        let mut out = Vec::with_capacity(motion.len());
        for (i, m) in motion.iter().enumerate() {
            // Fluid relative to the strip V = (−u, 0); the lifting direction of CCW
            // circulation is d̂ = (V_z, −V_x)/|V| = (0, sign u).
            let d = if m.u_m_per_s >= 0.0 { 1.0 } else { -1.0 };
            let induced = if self.finite_span {
                [0.0, self.w_ind[i] * d]
            } else {
                [0.0, 0.0]
            };
            let sec = Section {
                le: [m.x_m, 0.0],
                le_vel: [m.u_m_per_s, 0.0],
                pitch_rad: m.pitch_rad,
                pitch_rate: m.pitch_rate,
                chord_m: self.chord_m[i],
                camber_vortex_m: m.camber.0.clone(),
                camber_colloc_m: m.camber.1.clone(),
                camber_slope: m.camber.2.clone(),
                induced_vel: induced,
            };
            let l = self.strips[i].step(&sec, dt, half_stroke, wake_vel);
            self.gamma[i] = l.bound_gamma;
            out.push(l);
        }
        out
    }

    /// Total wake vortices held (for diagnostics).
    pub fn wake_len(&self) -> usize {
        self.strips.iter().map(|s| s.wake.len()).sum()
    }
}

/// Run the coupled physics of `built` on the commanded `stroke` for `periods` stroke
/// periods from rest. `k_f` is this rig's actuator force constant.
pub fn run(
    built: &BuiltWing,
    stroke: &Stroke,
    model: &PhysicsModel,
    k_f: f64,
    sw: Switches,
    periods: f64,
    measure_from_periods: f64,
) -> Series {
    let period = stroke.period_s();
    let steps = model.steps_per_period.max(8) as usize;
    let dt = period / steps as f64;
    let n_panels = model.panels.max(1) as usize;
    let geo = strips(built, model.strips.max(1) as usize);
    let rho = model.air_density_kg_per_m3;
    let set = VortexSettings {
        panels: n_panels,
        lesp_crit: model.lesp_crit,
        core_fraction: model.core_fraction,
        rho,
        wake_memory_s: model.wake_memory_periods * period,
        keep_across_reversal: sw.wake_memory,
    };
    let mut aero = WingAero::new(
        geo.iter().map(|g| g.r).collect(),
        geo.iter().map(|g| g.dr).collect(),
        geo.iter().map(|g| g.chord).collect(),
        set,
        sw.finite_span,
    );
    let nr = built.ribs.len();
    let mut theta: Vec<f64> = built.ribs.iter().map(|r| r.rest_rad).collect();
    let mut theta_dot = vec![0.0; nr];
    let mut theta_ddot = vec![0.0; nr];
    let mut m_aero = vec![0.0; nr];
    let stop = model.pitch_stop_rad;
    // Structural constants per rib.
    let i_s: Vec<f64> = built
        .ribs
        .iter()
        .map(|r| r.mass_kg * r.chord_m * r.chord_m / 3.0)
        .collect();
    let i_a: Vec<f64> = built
        .ribs
        .iter()
        .map(|r| rho * PI * r.chord_m.powi(4) * 9.0 / 128.0 * r.span_m)
        .collect();
    let s_stat: Vec<f64> = built
        .ribs
        .iter()
        .map(|r| r.mass_kg * r.r_m * r.chord_m / 2.0)
        .collect();
    // Skin coupling between neighbouring ribs: tension resisting relative twist,
    // k_c = N c̄³ / (3 s).
    let k_c: Vec<f64> = (0..nr.saturating_sub(1))
        .map(|j| {
            let c = 0.5 * (built.ribs[j].chord_m + built.ribs[j + 1].chord_m);
            let s = built.ribs[j + 1].r_m - built.ribs[j].r_m;
            built.tension_n_per_m * c.powi(3) / (3.0 * s.max(1e-6))
        })
        .collect();
    let mut act = Actuator::new(
        super::actuator::ActuatorModel {
            bearing_coulomb_nm: if sw.friction {
                model.actuator.bearing_coulomb_nm
            } else {
                0.0
            },
            ..model.actuator
        },
        k_f,
        stroke.angle_rad(0.0),
    );
    // Membrane state: the camber factor p/(2N) per strip (m⁻¹), relaxed.
    let mut camber_fac = vec![0.0; geo.len()];
    let mut last_normal = vec![0.0; geo.len()];
    let skin_mu = model.skin_areal_density_kg_per_m2;
    let area_sw = (stroke_amplitude(stroke)) * (built.tip_m.powi(2) - built.root_m.powi(2));
    let mut lift_avg = 0.0f64;
    let mut out = Series {
        measure_from_s: measure_from_periods * period,
        ..Series::default()
    };
    let total_steps = (periods * steps as f64).round() as usize;
    let mut half_stroke = 0u64;
    let mut last_rate_sign = 0.0f64;
    let mut pz_prev: Option<f64> = None;
    let mut load_prev = 0.0;
    let mut phi_ddot_prev = 0.0;
    let mut motion_pitch: Vec<f64> = vec![0.0; geo.len()];
    let mut rib_fric_energy = 0.0;
    let mut camber_sum = 0.0;
    let mut camber_n = 0usize;
    // The rig's firmware ramps the amplitude up over the first period (smoothstep), so
    // the plunger is not asked for the stroke's full rate from rest.
    let ramp = |t: f64| -> (f64, f64) {
        let x = (t / period).clamp(0.0, 1.0);
        (x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) / period)
    };
    let reference = |t: f64| {
        let (a, ad) = ramp(t);
        (
            a * stroke.angle_rad(t),
            a * stroke.rate_rad_per_s(t) + ad * stroke.angle_rad(t),
        )
    };
    let vpts = |k: usize, c: f64, n: usize| (k as f64 + 0.25) * c / n as f64;
    let cpts = |k: usize, c: f64, n: usize| (k as f64 + 0.75) * c / n as f64;
    for step in 0..total_steps {
        let t = step as f64 * dt;
        // 1. The stroke.
        let i_wing: f64 = built
            .ribs
            .iter()
            .zip(&theta)
            .map(|(r, th)| {
                r.mass_kg
                    * (r.r_m * r.r_m
                        + r.span_m * r.span_m / 12.0
                        + r.chord_m * r.chord_m / 3.0 * th.sin().powi(2))
            })
            .sum();
        // Added inertia of the air about the stroke axis, moved to the left-hand side
        // for stability (a big plate moves more air than it weighs); the aerodynamic
        // torque contains it, so it is added back with the last step's acceleration.
        let i_air: f64 = geo
            .iter()
            .zip(&motion_pitch)
            .map(|(g, th)| rho * PI * g.chord * g.chord / 4.0 * th.cos().powi(2) * g.r * g.r * g.dr)
            .sum();
        let phi_dot_before = act.state.phi_dot;
        let (phi, phi_dot, phi_ddot, drive) = if sw.actuator {
            act.advance(
                t,
                dt,
                i_wing + i_air,
                load_prev + i_air * phi_ddot_prev,
                &reference,
            );
            let s = act.state;
            let l = model.actuator.crank_radius_m;
            // The step's mean acceleration (what the aerodynamics sees).
            let acc = (s.phi_dot - phi_dot_before) / dt;
            (s.phi, s.phi_dot, acc, k_f * s.current_a * l * s.phi.cos())
        } else {
            let te = t + dt;
            let (p, pd) = reference(te);
            let acc = (pd - act.state.phi_dot) / dt;
            act.state.phi = p;
            act.state.phi_dot = pd;
            // Ideal drive: the torque that makes the wing follow exactly.
            let tq = (i_wing + i_air) * acc - load_prev - i_air * phi_ddot_prev;
            (p, pd, acc, tq)
        };
        phi_ddot_prev = phi_ddot;
        let tn = t + dt;
        let sign = phi_dot.signum();
        if last_rate_sign != 0.0 && sign != 0.0 && sign != last_rate_sign {
            half_stroke += 1;
        }
        if sign != 0.0 {
            last_rate_sign = sign;
        }
        // 2. Ribs (four sub-steps, aerodynamic moment held).
        let sub = 4;
        let h = dt / sub as f64;
        let theta_dot_before = theta_dot.clone();
        let theta_ddot_step = theta_ddot.clone();
        for _ in 0..sub {
            let th0 = theta.clone();
            for j in 0..nr {
                let rib = &built.ribs[j];
                let th = th0[j];
                let Some(k) = rib.stiffness_nm_per_rad else {
                    theta[j] = rib.rest_rad;
                    theta_dot[j] = 0.0;
                    theta_ddot[j] = 0.0;
                    continue;
                };
                let (sn, cs) = th.sin_cos();
                let mut m = m_aero[j] + i_a[j] * theta_ddot_step[j];
                m += s_stat[j] * cs * phi_ddot;
                m += i_s[j] * phi_dot * phi_dot * sn * cs;
                m -= rib.mass_kg * G * rib.chord_m / 2.0 * sn;
                m -= k * (th - rib.rest_rad);
                m -= rib.damping_nms_per_rad * theta_dot[j];
                let fr = if sw.friction {
                    rib.coulomb_nm * (theta_dot[j] / 0.05).tanh()
                } else {
                    0.0
                };
                m -= fr;
                rib_fric_energy += fr * theta_dot[j] * h;
                if j > 0 {
                    m -= k_c[j - 1] * (th - th0[j - 1]);
                }
                if j + 1 < nr {
                    m -= k_c[j] * (th - th0[j + 1]);
                }
                // The skin goes taut beyond the stop (as the project's simulator assumes
                // for the same skin; docs/physics.md "Pitch end-stops").
                if th.abs() > stop {
                    let pen = th - stop.copysign(th);
                    m -= model.pitch_stop_stiffness_nm_per_rad * pen;
                    if pen * theta_dot[j] > 0.0 {
                        m -= model.pitch_stop_damping_nms_per_rad * theta_dot[j];
                    }
                }
                let acc = m / (i_s[j] + i_a[j]);
                theta_ddot[j] = acc;
                theta_dot[j] += acc * h;
                theta[j] += theta_dot[j] * h;
            }
        }
        for j in 0..nr {
            theta_ddot[j] = (theta_dot[j] - theta_dot_before[j]) / dt;
        }
        // 3. Strips: pitch (panel twist), camber, motion.
        let mut motion = Vec::with_capacity(geo.len());
        for (i, g) in geo.iter().enumerate() {
            let th: f64 = g.weights.iter().map(|&(j, w)| w * theta[j]).sum();
            let thd: f64 = g.weights.iter().map(|&(j, w)| w * theta_dot[j]).sum();
            let c = g.chord;
            let mut cam = (
                vec![0.0; n_panels],
                vec![0.0; n_panels],
                vec![0.0; n_panels],
            );
            if sw.camber {
                // Quasi-static target p/(2N) with tension stiffening, relaxed at the
                // skin's first-mode time constant.
                let p = last_normal[i] / c;
                let s = g.panel_s;
                let mut n_t = built.tension_n_per_m.max(1e-6);
                for _ in 0..4 {
                    let w_mid = p.abs() * s * s / (8.0 * n_t);
                    n_t = built.tension_n_per_m.max(1e-6)
                        + model.skin_stiffness_n_per_m * (8.0 / 3.0) * (w_mid / s).powi(2);
                }
                let target = p / (2.0 * n_t);
                let mu = skin_mu + rho * s / PI;
                let f_m = (n_t / mu).sqrt() / (2.0 * s);
                let tau = 1.0 / (2.0 * PI * f_m);
                let beta = dt / (dt + tau);
                camber_fac[i] += beta * (target - camber_fac[i]);
                for k in 0..n_panels {
                    let (wv, _) = sag_shape(vpts(k, c, n_panels), g.panel_y, s);
                    let (wc, sl) = sag_shape(cpts(k, c, n_panels), g.panel_y, s);
                    // Bounded by a fifth of the chord (the skin is finite).
                    cam.0[k] = (camber_fac[i] * wv).clamp(-0.2 * c, 0.2 * c);
                    cam.1[k] = (camber_fac[i] * wc).clamp(-0.2 * c, 0.2 * c);
                    cam.2[k] = (camber_fac[i] * sl).clamp(-1.0, 1.0);
                }
                let depth = cam.1.iter().fold(0.0f64, |a, b| a.max(b.abs())) / c;
                camber_sum += depth;
                camber_n += 1;
            }
            motion_pitch[i] = th;
            motion.push(StripMotion {
                x_m: g.r * phi,
                u_m_per_s: g.r * phi_dot,
                pitch_rad: th,
                pitch_rate: thd,
                camber: cam,
            });
        }
        let w0 = (lift_avg.max(0.0) / (2.0 * rho * area_sw.max(1e-9))).sqrt();
        let loads = aero.step(&motion, dt, half_stroke, [0.0, -w0]);
        // 4. Aggregate.
        let mut lift_aero = 0.0;
        let mut tau_aero = 0.0;
        m_aero.iter_mut().for_each(|m| *m = 0.0);
        for (i, (g, l)) in geo.iter().zip(&loads).enumerate() {
            lift_aero += l.force[1] * g.dr;
            tau_aero += g.r * l.force[0] * g.dr;
            last_normal[i] = l.normal;
            for &(j, w) in &g.weights {
                m_aero[j] += w * l.moment_le * g.dr;
            }
        }
        // Wing's vertical momentum and the pitch-coupling torque on the shaft.
        let pz: f64 = built
            .ribs
            .iter()
            .zip(theta.iter().zip(&theta_dot))
            .map(|(r, (th, thd))| r.mass_kg * r.chord_m / 2.0 * th.sin() * thd)
            .sum();
        let f_inertial = pz_prev.map(|p| -(pz - p) / dt).unwrap_or(0.0);
        pz_prev = Some(pz);
        let i_dot: f64 = built
            .ribs
            .iter()
            .zip(theta.iter().zip(&theta_dot))
            .map(|(r, (th, thd))| {
                r.mass_kg * r.chord_m * r.chord_m / 3.0 * 2.0 * th.sin() * th.cos() * thd
            })
            .sum();
        let coupling: f64 = (0..nr)
            .map(|j| {
                s_stat[j] * (theta[j].cos() * theta_ddot[j] - theta[j].sin() * theta_dot[j].powi(2))
            })
            .sum();
        load_prev = tau_aero - i_dot * phi_dot + coupling;
        let lift = lift_aero + f_inertial;
        lift_avg += (dt / period) * (lift_aero - lift_avg);
        for th in &theta {
            out.peak_pitch_rad = out.peak_pitch_rad.max(th.abs());
        }
        out.t_s.push(tn);
        out.lift_n.push(lift);
        out.torque_nm.push(drive);
        out.phi_rad.push(phi);
        out.phi_dot.push(phi_dot);
        out.current_a.push(if sw.actuator {
            act.state.current_a
        } else {
            0.0
        });
        out.voltage_v.push(if sw.actuator {
            act.state.voltage_v
        } else {
            0.0
        });
    }
    out.saturation_fraction = act.saturation_fraction();
    out.friction_energy_j = rib_fric_energy + act.state.friction_energy_j;
    out.mean_camber = if camber_n > 0 {
        camber_sum / camber_n as f64
    } else {
        0.0
    };
    out
}

/// |amplitude| of a stroke, rad (π for a revolving one).
pub fn stroke_amplitude(s: &Stroke) -> f64 {
    match s {
        Stroke::Sinusoid { amplitude_rad, .. } | Stroke::Triangle { amplitude_rad, .. } => {
            amplitude_rad.abs()
        }
        Stroke::Revolve { .. } => PI,
    }
}
