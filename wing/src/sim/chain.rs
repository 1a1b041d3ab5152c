//! The reduced-coordinate chain engine: the fast default.
//!
//! The wing is a serial chain, so its configuration is the prescribed root angle φ(t)
//! plus the non-rigid twist/bend angles q (rigid DOFs are simply absent). Each step:
//!
//! 1. **Kinematics** in the world frame with spatial (Plücker) vectors about the world
//!    origin (Featherstone, *Rigid Body Dynamics Algorithms*, 2008): joint axes
//!    S_k = [a_k; o_k × a_k], body velocities V_b and velocity-product (bias)
//!    accelerations A_b, with the root's φ̈ left out.
//! 2. **Recursive Newton–Euler** for the bias forces G (gravity, aerodynamics,
//!    gyroscopic and Coriolis terms, the velocity part of the added mass) and the
//!    **composite-rigid-body algorithm** for the mass matrix M over [φ, q], both O(n)
//!    and O(n²) with 6×6 composites. The added mass (π/4)ρc² of each blade is a
//!    rank-one inertia m u uᵀ, u = [p × n̂; n̂], at each of its two Gauss stations, so it
//!    enters M and is treated implicitly: a membrane lighter than the air it moves is
//!    still stable.
//! 3. **Semi-implicit Euler** with implicit dampers and, per spring, θ-implicit springs:
//!    (M_qq + hC + θh²K) q̇⁺ = M_qq q̇ − h (G_q + M_qφ φ̈ + K q), q⁺ = q + h q̇⁺. θ = 1 for
//!    bend springs and twist springs too stiff for the step (h²k/I_blade ≥ 0.1), so
//!    stiff music-wire and spar springs do not force tiny steps; θ = 0 (symplectic
//!    Euler, no numerical damping) for soft twist springs, whose numerical damping would
//!    otherwise bias the pitching and so the lift. The aerodynamic damping along each
//!    blade's normal is made implicit the same way (an estimate D enters the system
//!    matrix as hD through the added-mass vectors; see `assemble`), so light blades with
//!    strong air damping stay stable at 1 ms. The system is factored by Cholesky.
//!    The skin's pitch end-stops ([`super::stop`]) enter the same system matrix, as
//!    stiff θ = 1 springs on each twist joint and on each blade's pitch, while engaged.
//! 4. **Inverse dynamics at the root**: τ = M_φ· [φ̈; q̈] + G_φ, with q̈ = (q̇⁺ − q̇)/h; the
//!    tared base force comes from the same composite forces: lift = W − (f_root)_z, with
//!    f_root = f_bias + Σ_k (I^c S_k) ẍ_k.
//!
//! Every buffer is allocated once per evaluation; the step loop does not allocate.
//! Aerodynamics is [`crate::aero::blade_load`], shared with the rapier engine.

use super::record::{Recorder, Sample};
use super::{Engine, EngineKind, PitchStop, SimOptions, SimResult};
use crate::aero::{self, AeroParams, BladeKinematics, added_mass_per_span_kg_per_m, cross, dot};
use crate::error::{Error, Result};
use crate::model::{Blade, Wing};

/// The reduced-coordinate chain engine (see the module docs).
#[derive(Debug, Clone, Copy, Default)]
pub struct ChainEngine;

type V3 = [f64; 3];
type V6 = [f64; 6];
type M3 = [[f64; 3]; 3];
type M6 = [[f64; 6]; 6];

/// An elastic DOF of the chain.
#[derive(Debug, Clone, Copy)]
struct Dof {
    /// Blade it moves (and every blade outboard).
    blade: usize,
    /// True for twist (about the parent's span axis), false for bend (chord axis).
    twist: bool,
    stiffness: f64,
    damping: f64,
}

/// Everything precomputed from the wing, and the scratch space of one evaluation.
struct Chain<'a> {
    blades: &'a [Blade],
    root_offset_m: f64,
    aero: AeroParams,
    gravity: f64,
    /// Time step, s (for the implicit aerodynamic damping).
    dt_s: f64,
    dofs: Vec<Dof>,
    /// For blade b, the range of its own DOFs in `dofs`.
    own: Vec<(usize, usize)>,
    /// Body inertia about the centre of mass, diagonal in the blade frame.
    inertia_body: Vec<V3>,
    added_mass_per_station: Vec<f64>,
    // --- scratch, per step ---
    /// Joint axes; index 0 is the root, k + 1 the DOF k.
    axes: Vec<V6>,
    /// Spatial inertia of each blade about the origin (added mass included).
    inertia: Vec<M6>,
    /// Composite inertia of blade b and everything outboard.
    composite: Vec<M6>,
    /// Bias force of each blade, then its composite (outboard sum).
    force: Vec<V6>,
    /// I^c S_k per joint.
    ics: Vec<V6>,
    /// Mass matrix over [φ, q], row-major (n+1)².
    mass: Vec<f64>,
    /// Bias generalised force over [φ, q].
    bias: Vec<f64>,
    /// System matrix and right-hand side of the implicit step.
    sys: Vec<f64>,
    rhs: Vec<f64>,
    /// Per-blade pitch relative to the root (sum of twists).
    pitch: Vec<f64>,
}

#[inline]
fn add3(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
fn scale3(s: f64, a: V3) -> V3 {
    [s * a[0], s * a[1], s * a[2]]
}
#[inline]
fn mat_vec(r: &M3, v: V3) -> V3 {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}
#[inline]
fn col(r: &M3, j: usize) -> V3 {
    [r[0][j], r[1][j], r[2][j]]
}
/// r · Rx(q): rotate the frame about its own x axis.
#[inline]
fn rot_x(r: &M3, q: f64) -> M3 {
    let (s, c) = q.sin_cos();
    let mut o = *r;
    for row in &mut o {
        let (y, z) = (row[1], row[2]);
        row[1] = c * y + s * z;
        row[2] = -s * y + c * z;
    }
    o
}
/// r · Rz(q): rotate the frame about its own z axis.
#[inline]
fn rot_z(r: &M3, q: f64) -> M3 {
    let (s, c) = q.sin_cos();
    let mut o = *r;
    for row in &mut o {
        let (x, y) = (row[0], row[1]);
        row[0] = c * x + s * y;
        row[1] = -s * x + c * y;
    }
    o
}
#[inline]
fn split(v: &V6) -> (V3, V3) {
    ([v[0], v[1], v[2]], [v[3], v[4], v[5]])
}
#[inline]
fn join(a: V3, b: V3) -> V6 {
    [a[0], a[1], a[2], b[0], b[1], b[2]]
}
/// Spatial motion cross product V × S.
#[inline]
fn crm(v: &V6, s: &V6) -> V6 {
    let (w, v0) = split(v);
    let (a, b) = split(s);
    join(cross(w, a), add3(cross(w, b), cross(v0, a)))
}
/// Spatial force cross product V ×* F.
#[inline]
fn crf(v: &V6, f: &V6) -> V6 {
    let (w, v0) = split(v);
    let (n, f3) = split(f);
    join(add3(cross(w, n), cross(v0, f3)), cross(w, f3))
}
#[inline]
fn m6v(m: &M6, v: &V6) -> V6 {
    // Row sums accumulated column by column: six independent lanes (vectorises), not six
    // latency-bound dot products.
    let mut o = [0.0; 6];
    for (j, vj) in v.iter().enumerate() {
        for (i, oi) in o.iter_mut().enumerate() {
            *oi += m[i][j] * vj;
        }
    }
    o
}
#[inline]
fn dot6(a: &V6, b: &V6) -> f64 {
    (a[0] * b[0] + a[1] * b[1]) + (a[2] * b[2] + a[3] * b[3]) + (a[4] * b[4] + a[5] * b[5])
}

impl<'a> Chain<'a> {
    fn new(wing: &'a Wing, opts: &SimOptions, dt_s: f64) -> Self {
        let mut dofs = Vec::new();
        let mut own = Vec::with_capacity(wing.blades.len());
        for (b, blade) in wing.blades.iter().enumerate() {
            let start = dofs.len();
            for (spring, twist) in [(blade.twist, true), (blade.bend, false)] {
                if let Some(s) = spring {
                    dofs.push(Dof {
                        blade: b,
                        twist,
                        stiffness: s.stiffness_nm_per_rad,
                        damping: s.damping_nms_per_rad,
                    });
                }
            }
            own.push((start, dofs.len()));
        }
        let nb = wing.blades.len();
        let n = dofs.len() + 1;
        let inertia_body = wing
            .blades
            .iter()
            .map(|b| {
                let (m, l, c) = (b.mass_kg, b.span_m, b.chord_m);
                [
                    m * c * c / 12.0,
                    m * (l * l + c * c) / 12.0,
                    m * l * l / 12.0,
                ]
            })
            .collect();
        let added_mass_per_station = wing
            .blades
            .iter()
            .map(|b| added_mass_per_span_kg_per_m(&opts.aero, b.chord_m) * b.span_m / 2.0)
            .collect();
        Chain {
            blades: &wing.blades,
            root_offset_m: wing.root_offset_m,
            aero: opts.aero,
            gravity: opts.gravity_m_per_s2,
            dt_s,
            dofs,
            own,
            inertia_body,
            added_mass_per_station,
            axes: vec![[0.0; 6]; n],
            inertia: vec![[[0.0; 6]; 6]; nb],
            composite: vec![[[0.0; 6]; 6]; nb],
            force: vec![[0.0; 6]; nb],
            ics: vec![[0.0; 6]; n],
            mass: vec![0.0; n * n],
            bias: vec![0.0; n],
            sys: vec![0.0; (n - 1) * (n - 1)],
            rhs: vec![0.0; n - 1],
            pitch: vec![0.0; nb],
        }
    }

    /// Assemble M and G at state (φ, φ̇; q, q̇). Returns the wing's total weight, N.
    fn assemble(&mut self, phi: f64, phi_rate: f64, q: &[f64], qd: &[f64]) -> f64 {
        let (s, c) = phi.sin_cos();
        let mut rot: M3 = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        self.axes[0] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let mut vel: V6 = [0.0, 0.0, phi_rate, 0.0, 0.0, 0.0];
        let mut acc: V6 = [0.0; 6];
        let mut origin = scale3(self.root_offset_m, col(&rot, 0));
        let mut weight = 0.0;
        let mut pitch = 0.0;
        for b in 0..self.blades.len() {
            let blade = &self.blades[b];
            if b > 0 {
                origin = add3(origin, scale3(self.blades[b - 1].span_m, col(&rot, 0)));
            }
            let (start, end) = self.own[b];
            for k in start..end {
                let dof = self.dofs[k];
                let a = if dof.twist {
                    col(&rot, 0)
                } else {
                    col(&rot, 2)
                };
                let axis = join(a, cross(origin, a));
                self.axes[k + 1] = axis;
                if dof.twist {
                    rot = rot_x(&rot, q[k]);
                    pitch += q[k];
                } else {
                    rot = rot_z(&rot, q[k]);
                }
                for i in 0..6 {
                    vel[i] += axis[i] * qd[k];
                }
                let va = crm(&vel, &axis);
                for i in 0..6 {
                    acc[i] += va[i] * qd[k];
                }
            }
            self.pitch[b] = pitch;
            let (w, v0) = split(&vel);
            let (m, l, ch) = (blade.mass_kg, blade.span_m, blade.chord_m);
            let mid_chord = (blade.pitch_axis_chords - 0.5) * ch;
            let com = add3(origin, mat_vec(&rot, [l / 2.0, 0.0, mid_chord]));
            // Spatial inertia about the origin: [[Ī, [h]×], [[h]×ᵀ, m1]], with
            // Ī = R diag(I_body) Rᵀ + m(|c|² 1 − c cᵀ) and h = m c.
            let ib = self.inertia_body[b];
            let cc = dot(com, com);
            let mut ibar = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in i..3 {
                    let e = rot[i][0] * ib[0] * rot[j][0]
                        + rot[i][1] * ib[1] * rot[j][1]
                        + rot[i][2] * ib[2] * rot[j][2]
                        - m * com[i] * com[j];
                    ibar[i][j] = e;
                    ibar[j][i] = e;
                }
                ibar[i][i] += m * cc;
            }
            let h = scale3(m, com);
            let hx = [[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]];
            let inertia = &mut self.inertia[b];
            for i in 0..3 {
                for j in 0..3 {
                    inertia[i][j] = ibar[i][j];
                    inertia[i][j + 3] = hx[i][j];
                    inertia[i + 3][j] = hx[j][i];
                    inertia[i + 3][j + 3] = if i == j { m } else { 0.0 };
                }
            }
            // Bias force: I A + V ×* I V − f_ext, with I·[ω; v₀] = [Īω + h×v₀; m v₀ − h×ω].
            let apply = |x: &V6| -> V6 {
                let (xw, xv) = split(x);
                join(
                    add3(mat_vec(&ibar, xw), cross(h, xv)),
                    add3(scale3(m, xv), cross(xw, h)),
                )
            };
            let iv = apply(&vel);
            let ia = apply(&acc);
            let gyro = crf(&vel, &iv);
            let mut f = [0.0; 6];
            for i in 0..6 {
                f[i] = ia[i] + gyro[i];
            }
            let g = [0.0, 0.0, -m * self.gravity];
            weight += m * self.gravity;
            let gm = cross(com, g);
            for i in 0..3 {
                f[i] -= gm[i];
                f[i + 3] -= g[i];
            }
            let span_axis = col(&rot, 0);
            let normal = col(&rot, 1);
            let kin = BladeKinematics {
                origin_m: origin,
                span_axis,
                chord_axis: scale3(-1.0, col(&rot, 2)),
                normal,
                origin_velocity_m_per_s: add3(v0, cross(w, origin)),
                angular_velocity_rad_per_s: w,
            };
            let load = aero::blade_load(&self.aero, blade, &kin);
            for i in 0..3 {
                f[i] -= load.moment_origin_nm[i];
                f[i + 3] -= load.force_n[i];
            }
            // Added mass: a rank-one inertia m u uᵀ at each Gauss station (mid-chord),
            // u = [p × n̂; n̂]. The stations are p_c ± d ŝ about mid-span, so the pair sums
            // to 2m (u_c u_cᵀ + d² e eᵀ) with e = [ŝ × n̂; 0] = [−ĉ; 0]: one rank-one
            // update plus an angular-only term.
            //
            // The same vectors carry the aerodynamic normal damping D (an estimate, see
            // `AeroLoad::normal_damping_ns_per_m`) into the *system* matrix as h·D: the
            // step then solves (M + hD)(q̇⁺ − q̇) = h·Q, a linearly implicit Euler step that
            // is first-order consistent whatever D is, and stable for blades much lighter
            // than their aerodynamic damping. τ and lift read the same composites, so they
            // include the aerodynamic force at the new velocity.
            let ma = self.added_mass_per_station[b];
            let weight = 2.0 * ma + self.dt_s * load.normal_damping_ns_per_m;
            if weight > 0.0 {
                let d = l * (0.5 / 3f64.sqrt());
                let pc = add3(origin, mat_vec(&rot, [l / 2.0, 0.0, mid_chord]));
                let uc = join(cross(pc, normal), normal);
                let e = cross(span_axis, normal);
                let vpc = add3(v0, cross(w, pc));
                let x = dot6(&uc, &acc) + dot(normal, cross(w, vpc));
                let y =
                    dot(e, [acc[0], acc[1], acc[2]]) + dot(normal, cross(w, cross(w, span_axis)));
                let m2 = 2.0 * ma;
                for (i, row) in inertia.iter_mut().enumerate() {
                    f[i] += m2 * uc[i] * x;
                    let wu = weight * uc[i];
                    for (el, uj) in row.iter_mut().zip(&uc) {
                        *el += wu * uj;
                    }
                }
                let (md2, wd2) = (m2 * d * d, weight * d * d);
                for i in 0..3 {
                    f[i] += md2 * e[i] * y;
                    for j in 0..3 {
                        inertia[i][j] += wd2 * e[i] * e[j];
                    }
                }
            }
            // Rotational damping about the span, implicit through the system matrix.
            let kr = self.dt_s * load.pitch_damping_nms_per_rad;
            for i in 0..3 {
                for j in 0..3 {
                    inertia[i][j] += kr * span_axis[i] * span_axis[j];
                }
            }
            self.force[b] = f;
        }
        // Backward pass: composite inertias and forces.
        let nb = self.blades.len();
        for b in (0..nb).rev() {
            let mut ic = self.inertia[b];
            if b + 1 < nb {
                let next = self.composite[b + 1];
                let fnext = self.force[b + 1];
                for i in 0..6 {
                    self.force[b][i] += fnext[i];
                    for j in 0..6 {
                        ic[i][j] += next[i][j];
                    }
                }
            }
            self.composite[b] = ic;
        }
        let n = self.dofs.len() + 1;
        for k in 0..n {
            let blade = if k == 0 { 0 } else { self.dofs[k - 1].blade };
            self.ics[k] = m6v(&self.composite[blade], &self.axes[k]);
            self.bias[k] = dot6(&self.axes[k], &self.force[blade]);
            for j in 0..=k {
                let mjk = dot6(&self.axes[j], &self.ics[k]);
                self.mass[j * n + k] = mjk;
                self.mass[k * n + j] = mjk;
            }
        }
        weight
    }
}

/// In-place Cholesky factorisation (lower triangle) of the n×n row-major `a`.
fn cholesky(a: &mut [f64], n: usize) -> Result<()> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(Error::Unstable(
                "the mass matrix lost positive definiteness".into(),
            ));
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    Ok(())
}

/// Solve L Lᵀ x = b in place, with L from [`cholesky`].
fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// Add the engaged pitch end-stops (see [`super::stop`]) to the step's system matrix and
/// right-hand side, implicitly: per twist joint on its own angle, per blade on its pitch
/// relative to the root, i.e. on the sum of the twists of it and every blade inboard
/// (Jacobian J = 1 on those twist DOFs, so the update is (h²k + hc) J Jᵀ and −h·f·J).
fn apply_pitch_stops(chain: &mut Chain<'_>, stop: &PitchStop, q: &[f64], qd: &[f64], h: f64) {
    let nq = chain.dofs.len();
    for i in 0..nq {
        if !chain.dofs[i].twist {
            continue;
        }
        if let Some((diag, force)) = stop.engage(q[i], qd[i], stop.joint_angle_rad, h) {
            chain.sys[i * nq + i] += diag;
            chain.rhs[i] -= h * force;
        }
    }
    let mut pitch = 0.0;
    let mut rate = 0.0;
    for b in 0..chain.blades.len() {
        let (start, end) = chain.own[b];
        let mut has_twist = false;
        for k in start..end {
            if chain.dofs[k].twist {
                pitch += q[k];
                rate += qd[k];
                has_twist = true;
            }
        }
        if !has_twist {
            // Same pitch as the blade inboard: its stop (if any) already acts.
            continue;
        }
        let Some((diag, force)) = stop.engage(pitch, rate, stop.pitch_angle_rad, h) else {
            continue;
        };
        for i in 0..end {
            if !chain.dofs[i].twist {
                continue;
            }
            chain.rhs[i] -= h * force;
            for j in 0..end {
                if chain.dofs[j].twist {
                    chain.sys[i * nq + j] += diag;
                }
            }
        }
    }
}

impl Engine for ChainEngine {
    fn simulate(&self, wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
        wing.validate()?;
        let steps_per_cycle = opts.validate()?;
        let h = opts.effective_dt_s(steps_per_cycle);
        let mut chain = Chain::new(wing, opts, h);
        let nq = chain.dofs.len();
        let n = nq + 1;
        let mut q = vec![0.0; nq];
        let mut qd = vec![0.0; nq];
        let mut recorder = Recorder::new(
            steps_per_cycle,
            opts.warmup_cycles,
            opts.cycles,
            h,
            nq,
            opts.record_series,
        );
        // Per-DOF spring implicitness θ, fixed per evaluation: a twist spring whose blade
        // alone (pitch inertia about the spar, added mass included — the lightest inertia
        // that spring can see) has h²k/I < 0.1 is integrated symplectically (θ = 0: no
        // numerical damping of the pitching, which sets the lift); every other spring
        // backward (θ = 1: stable at any stiffness, its fast mode made quasi-static).
        let theta: Vec<f64> = chain
            .dofs
            .iter()
            .map(|d| {
                let bl = &wing.blades[d.blade];
                let (c, x0) = (bl.chord_m, bl.pitch_axis_chords);
                let arm = c * (0.5 - x0);
                let inertia = bl.mass_kg * c * c * (1.0 / 3.0 - x0 + x0 * x0)
                    + added_mass_per_span_kg_per_m(&opts.aero, c) * bl.span_m * arm * arm;
                if d.twist && h * h * d.stiffness < 0.1 * inertia {
                    0.0
                } else {
                    1.0
                }
            })
            .collect();
        for step in 0..recorder.total_steps() {
            let t = step as f64 * h;
            let st = opts.stroke.state(t);
            let weight = chain.assemble(st.angle_rad, st.rate_rad_per_s, &q, &qd);
            let phi_acc = st.accel_rad_per_s2;
            for i in 0..nq {
                let dof = chain.dofs[i];
                let mut mq = 0.0;
                let row = &chain.mass[(i + 1) * n + 1..(i + 2) * n];
                for ((dst, &mij), &qdj) in
                    chain.sys[i * nq..(i + 1) * nq].iter_mut().zip(row).zip(&qd)
                {
                    *dst = mij;
                    mq += mij * qdj;
                }
                chain.sys[i * nq + i] += h * dof.damping + h * h * theta[i] * dof.stiffness;
                chain.rhs[i] = mq
                    - h * (chain.bias[i + 1]
                        + chain.mass[(i + 1) * n] * phi_acc
                        + dof.stiffness * q[i]);
            }
            apply_pitch_stops(&mut chain, &opts.pitch_stop, &q, &qd, h);
            cholesky(&mut chain.sys, nq)?;
            cholesky_solve(&chain.sys, nq, &mut chain.rhs);
            // Inverse dynamics at the root, and the base force, from ẍ = [φ̈; q̈].
            let mut torque = chain.mass[0] * phi_acc + chain.bias[0];
            let mut root_fz = chain.force[0][5] + chain.ics[0][5] * phi_acc;
            let mut max_twist: f64 = 0.0;
            let mut max_bend: f64 = 0.0;
            for i in 0..nq {
                let qdd = (chain.rhs[i] - qd[i]) / h;
                torque += chain.mass[i + 1] * qdd;
                root_fz += chain.ics[i + 1][5] * qdd;
                qd[i] = chain.rhs[i];
                q[i] += h * qd[i];
                if chain.dofs[i].twist {
                    max_twist = max_twist.max(q[i].abs());
                } else {
                    max_bend = max_bend.max(q[i].abs());
                }
                if q[i].abs() > 1e3 {
                    return Err(Error::Unstable(format!(
                        "joint angle {} rad at t = {t:.4} s",
                        q[i]
                    )));
                }
            }
            let max_pitch = chain.pitch.iter().fold(0.0f64, |a, p| a.max(p.abs()));
            recorder.push(&Sample {
                t_s: t,
                stroke_rad: st.angle_rad,
                stroke_rate_rad_per_s: st.rate_rad_per_s,
                lift_n: weight - root_fz,
                torque_nm: torque,
                max_pitch_rad: max_pitch,
                tip_pitch_rad: chain.pitch.last().copied().unwrap_or(0.0),
                max_joint_twist_rad: max_twist,
                max_bend_rad: max_bend,
                stroke_error_rad: 0.0,
            })?;
        }
        Ok(recorder.finish(EngineKind::Chain))
    }
}
