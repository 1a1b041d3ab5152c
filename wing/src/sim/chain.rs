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
//!    strong air damping stay stable at 1 ms. The system is factored as Uᵀ D U (LDLᵀ, no square roots).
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
use crate::stroke::StrokeState;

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
    /// Blade whose composite each joint drives; index 0 is the root, k + 1 the DOF k.
    joint_blade: Vec<usize>,
    // --- state carried between steps ---
    /// sin and cos of each DOF's angle, advanced by angle addition each step (see
    /// [`advance_sin_cos`]) instead of a `sin_cos` per joint per step.
    sin_cos_q: Vec<(f64, f64)>,
    // --- scratch, per step ---
    /// Joint axes; index 0 is the root, k + 1 the DOF k.
    axes: Vec<V6>,
    /// Spatial inertia of each blade about the origin (added mass and the implicit
    /// aerodynamic damping included), then in place the composite of it and everything
    /// outboard.
    composite: Vec<M6>,
    /// Bias force of each blade, then its composite (outboard sum).
    force: Vec<V6>,
    /// I^c S_k per joint (index as `axes`).
    ics: Vec<V6>,
    /// Bias generalised force over [φ, q].
    bias: Vec<f64>,
    /// System matrix (upper triangle) and right-hand side of the implicit step.
    sys: Vec<f64>,
    rhs: Vec<f64>,
    /// Reciprocal of D in the Uᵀ D U factorisation of `sys`.
    inv_diag: Vec<f64>,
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
/// r · Rx(q): rotate the frame about its own x axis, given (sin q, cos q).
#[inline]
fn rot_x(r: &M3, (s, c): (f64, f64)) -> M3 {
    let mut o = *r;
    for row in &mut o {
        let (y, z) = (row[1], row[2]);
        row[1] = c * y + s * z;
        row[2] = -s * y + c * z;
    }
    o
}
/// r · Rz(q): rotate the frame about its own z axis, given (sin q, cos q).
#[inline]
fn rot_z(r: &M3, (s, c): (f64, f64)) -> M3 {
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
        let joint_blade = std::iter::once(0)
            .chain(dofs.iter().map(|d| d.blade))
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
            joint_blade,
            sin_cos_q: vec![(0.0, 1.0); n - 1],
            axes: vec![[0.0; 6]; n],
            composite: vec![[[0.0; 6]; 6]; nb],
            force: vec![[0.0; 6]; nb],
            ics: vec![[0.0; 6]; n],
            bias: vec![0.0; n],
            sys: vec![0.0; (n - 1) * (n - 1)],
            rhs: vec![0.0; n - 1],
            inv_diag: vec![0.0; n - 1],
            pitch: vec![0.0; nb],
        }
    }

    /// Assemble the composites, I^c S and the bias forces at state (φ, φ̇; q, q̇), with
    /// `(sin φ, cos φ)` given and the joints' sin/cos from `sin_cos_q`. Returns the wing's
    /// total weight, N.
    fn assemble(&mut self, (s, c): (f64, f64), phi_rate: f64, q: &[f64], qd: &[f64]) -> f64 {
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
                let sc = self.sin_cos_q[k];
                if dof.twist {
                    rot = rot_x(&rot, sc);
                    pitch += q[k];
                } else {
                    rot = rot_z(&rot, sc);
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
            // Centre of mass = mid-span, mid-chord (also where the added mass acts).
            let com = add3(
                origin,
                add3(
                    scale3(l / 2.0, col(&rot, 0)),
                    scale3(mid_chord, col(&rot, 2)),
                ),
            );
            // Spatial inertia about the origin: [[Ī, [h]×], [[h]×ᵀ, m1]], with
            // Ī = R diag(I_body) Rᵀ + m(|c|² 1 − c cᵀ) and h = m c.
            let ib = self.inertia_body[b];
            let cc = dot(com, com);
            let mut ibar = [[0.0; 3]; 3];
            for i in 0..3 {
                let ri = [rot[i][0] * ib[0], rot[i][1] * ib[1], rot[i][2] * ib[2]];
                for j in i..3 {
                    let e = ri[0] * rot[j][0] + ri[1] * rot[j][1] + ri[2] * rot[j][2]
                        - m * com[i] * com[j];
                    ibar[i][j] = e;
                    ibar[j][i] = e;
                }
                ibar[i][i] += m * cc;
            }
            let h = scale3(m, com);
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
            //
            // With ŝ × n̂ = −ĉ = z of the blade frame (column 2 of R), the angular term
            // w d² e eᵀ and the implicit rotational damping k_r ŝ ŝᵀ about the span are
            // R diag(k_r, 0, w d²) Rᵀ: they join the body-frame diagonal of Ī.
            let ma = self.added_mass_per_station[b];
            let wgt = 2.0 * ma + self.dt_s * load.normal_damping_ns_per_m;
            let kr = self.dt_s * load.pitch_damping_nms_per_rad;
            let d = l * (0.5 / 3f64.sqrt());
            let e = col(&rot, 2);
            let pn = cross(com, normal);
            let uc = join(pn, normal);
            let vpc = add3(v0, cross(w, com));
            let x = dot6(&uc, &acc) + dot(normal, cross(w, vpc));
            let y = dot(e, [acc[0], acc[1], acc[2]]) + dot(normal, cross(w, cross(w, span_axis)));
            let m2 = 2.0 * ma;
            let (md2, wd2) = (m2 * d * d, wgt * d * d);
            for i in 0..6 {
                f[i] += m2 * uc[i] * x;
            }
            for i in 0..3 {
                f[i] += md2 * e[i] * y;
            }
            // Blocks [[A, B], [Bᵀ, C]]: A = Ī + R diag(k_r, 0, w d²) Rᵀ + w p pᵀ,
            // B = [h]× + w p n̂ᵀ, C = m 1 + w n̂ n̂ᵀ, p = p_c × n̂.
            let hx = [[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]];
            let inertia = &mut self.composite[b];
            for i in 0..3 {
                let (ri0, ri2) = (rot[i][0] * kr, rot[i][2] * wd2);
                let wp = wgt * pn[i];
                let wn = wgt * normal[i];
                for j in i..3 {
                    let a = ibar[i][j] + ri0 * rot[j][0] + ri2 * rot[j][2] + wp * pn[j];
                    inertia[i][j] = a;
                    inertia[j][i] = a;
                    let cm = wn * normal[j] + if i == j { m } else { 0.0 };
                    inertia[i + 3][j + 3] = cm;
                    inertia[j + 3][i + 3] = cm;
                }
                for j in 0..3 {
                    let bij = hx[i][j] + wp * normal[j];
                    inertia[i][j + 3] = bij;
                    inertia[j + 3][i] = bij;
                }
            }
            self.force[b] = f;
        }
        // Backward pass: composite inertias and forces, in place.
        let nb = self.blades.len();
        for b in (0..nb.saturating_sub(1)).rev() {
            let (inner, outer) = self.composite.split_at_mut(b + 1);
            for (dst, src) in inner[b].iter_mut().zip(&outer[0]) {
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += s;
                }
            }
            let (inner, outer) = self.force.split_at_mut(b + 1);
            for (d, s) in inner[b].iter_mut().zip(&outer[0]) {
                *d += s;
            }
        }
        // I^c S per joint and the bias generalised forces. The root axis is e_z (angular),
        // so I^c S₀ is column 2 of the root composite.
        let c0 = &self.composite[0];
        self.ics[0] = [c0[0][2], c0[1][2], c0[2][2], c0[3][2], c0[4][2], c0[5][2]];
        self.bias[0] = self.force[0][2];
        for k in 1..self.axes.len() {
            let blade = self.joint_blade[k];
            self.ics[k] = m6v(&self.composite[blade], &self.axes[k]);
            self.bias[k] = dot6(&self.axes[k], &self.force[blade]);
        }
        weight
    }
}

/// (sin, cos) of a joint angle after it moved by `dq` to `q`: by angle addition with a
/// Taylor series of the increment when |dq| ≤ 0.1 rad (truncation below 3e-19, so the
/// result matches `q.sin_cos()` to rounding; the drift of a few ulp per step is far
/// below the integrator's error), otherwise `q.sin_cos()` afresh.
#[inline]
fn advance_sin_cos((s, c): (f64, f64), q: f64, dq: f64) -> (f64, f64) {
    if dq.abs() > 0.1 {
        return q.sin_cos();
    }
    let x2 = dq * dq;
    // sin: x − x³/3! + x⁵/5! − x⁷/7! + x⁹/9!; cos: 1 − x²/2! + … − x¹⁰/10! (Horner).
    let sd = dq
        * (1.0
            + x2 * (-1.0 / 6.0
                + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362_880.0)))));
    let cd = 1.0
        + x2 * (-0.5
            + x2 * (1.0 / 24.0
                + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40_320.0 + x2 * (-1.0 / 3_628_800.0)))));
    (s * cd + c * sd, c * cd - s * sd)
}

/// In-place LDLᵀ (here Uᵀ D U, U unit upper triangular) factorisation of the n×n
/// row-major symmetric `a`, of which only the upper triangle is read and overwritten by
/// U's strict upper part; the reciprocals of D go to `inv_diag`. Right-looking
/// (outer-product) order: after each pivot the trailing rows are updated by
/// independent, contiguous row operations. No square roots.
fn factor(a: &mut [f64], n: usize, inv_diag: &mut [f64]) -> Result<()> {
    for j in 0..n {
        let (head, tail) = a.split_at_mut((j + 1) * n);
        let row = &mut head[j * n..];
        let d = row[j];
        if !(d > 0.0 && d.is_finite()) {
            return Err(Error::Unstable(
                "the mass matrix lost positive definiteness".into(),
            ));
        }
        let inv = 1.0 / d;
        inv_diag[j] = inv;
        for (i, other) in (j + 1..n).zip(tail.chunks_exact_mut(n)) {
            let f = row[i] * inv;
            for (o, r) in other[i..].iter_mut().zip(&row[i..]) {
                *o -= f * r;
            }
        }
        for x in &mut row[j + 1..] {
            *x *= inv;
        }
    }
    Ok(())
}

/// Solve Uᵀ D U x = b in place, with U and D⁻¹ from [`factor`].
fn solve(u: &[f64], n: usize, inv_diag: &[f64], b: &mut [f64]) {
    // Uᵀ y = b, by rows of U (columns of Uᵀ): contiguous; then D⁻¹.
    for i in 0..n {
        let y = b[i];
        for (bk, uik) in b[i + 1..].iter_mut().zip(&u[i * n + i + 1..(i + 1) * n]) {
            *bk -= uik * y;
        }
        b[i] = y * inv_diag[i];
    }
    // U x = y.
    for i in (0..n).rev() {
        let mut s = b[i];
        for (bk, uik) in b[i + 1..].iter().zip(&u[i * n + i + 1..(i + 1) * n]) {
            s -= uik * bk;
        }
        b[i] = s;
    }
}

/// Add the engaged pitch end-stops (see [`super::stop`]) to the step's system matrix and
/// right-hand side, implicitly: per twist joint on its own angle, per blade on its pitch
/// relative to the root, i.e. on the sum of the twists of it and every blade inboard
/// (Jacobian J = 1 on those twist DOFs, so the update is (h²k + hc) J Jᵀ and
/// −(h·f + (h²k + hc)·J·q̇)·J, the step being solved for Δq̇; only the upper triangle of
/// the system matrix is written).
fn apply_pitch_stops(chain: &mut Chain<'_>, stop: &PitchStop, q: &[f64], qd: &[f64], h: f64) {
    let nq = chain.dofs.len();
    for i in 0..nq {
        if !chain.dofs[i].twist {
            continue;
        }
        if let Some((diag, force)) = stop.engage(q[i], qd[i], stop.joint_angle_rad, h) {
            chain.sys[i * nq + i] += diag;
            chain.rhs[i] -= h * force + diag * qd[i];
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
            chain.rhs[i] -= h * force + diag * rate;
            for j in i..end {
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
        // The stroke is periodic in steps (h divides the period exactly), so its state and
        // sin/cos are tabulated over one period. The angle itself is re-evaluated only
        // for a recorded series (a revolving stroke's angle grows from cycle to cycle).
        let stroke_table: Vec<(StrokeState, (f64, f64))> = (0..steps_per_cycle)
            .map(|i| {
                let st = opts.stroke.state(i as f64 * h);
                (st, st.angle_rad.sin_cos())
            })
            .collect();
        // Per-DOF diagonal of the implicit step: h·c + θ·h²·k.
        let implicit: Vec<f64> = chain
            .dofs
            .iter()
            .zip(&theta)
            .map(|(d, th)| h * d.damping + h * h * th * d.stiffness)
            .collect();
        for step in 0..recorder.total_steps() {
            let t = step as f64 * h;
            let (st, sc_phi) = stroke_table[step % steps_per_cycle];
            let weight = chain.assemble(sc_phi, st.rate_rad_per_s, &q, &qd);
            let phi_acc = st.accel_rad_per_s2;
            // The step in Δ = q̇⁺ − q̇:
            // (M_qq + hC + θh²K) Δ = −h (G_q + M_qφ φ̈ + K q) − (hC + θh²K) q̇,
            // the same step as (M_qq + hC + θh²K) q̇⁺ = M_qq q̇ − h (G_q + M_qφ φ̈ + K q).
            // M_jk = S_jᵀ I^c S_k (j ≤ k), upper triangle only; M_kφ = (I^c S_k)_z.
            for i in 0..nq {
                let dof = chain.dofs[i];
                let ai = chain.axes[i + 1];
                let row = &mut chain.sys[i * nq..(i + 1) * nq];
                for (dst, icsj) in row[i..].iter_mut().zip(&chain.ics[i + 1..]) {
                    *dst = dot6(&ai, icsj);
                }
                row[i] += implicit[i];
                chain.rhs[i] = -h
                    * (chain.bias[i + 1] + chain.ics[i + 1][2] * phi_acc + dof.stiffness * q[i])
                    - implicit[i] * qd[i];
            }
            apply_pitch_stops(&mut chain, &opts.pitch_stop, &q, &qd, h);
            factor(&mut chain.sys, nq, &mut chain.inv_diag)?;
            solve(&chain.sys, nq, &chain.inv_diag, &mut chain.rhs);
            // Inverse dynamics at the root, and the base force, from ẍ = [φ̈; q̈]
            // (M_φφ = (I^c S₀)_z, M_φk = (I^c S_k)_z).
            let mut torque = chain.ics[0][2] * phi_acc + chain.bias[0];
            let mut root_fz = chain.force[0][5] + chain.ics[0][5] * phi_acc;
            let mut max_twist: f64 = 0.0;
            let mut max_bend: f64 = 0.0;
            for i in 0..nq {
                let delta = chain.rhs[i];
                let qdd = delta / h;
                torque += chain.ics[i + 1][2] * qdd;
                root_fz += chain.ics[i + 1][5] * qdd;
                qd[i] += delta;
                let dq = h * qd[i];
                q[i] += dq;
                chain.sin_cos_q[i] = advance_sin_cos(chain.sin_cos_q[i], q[i], dq);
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
                stroke_rad: if opts.record_series {
                    opts.stroke.angle_rad(t)
                } else {
                    st.angle_rad
                },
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
