//! The reduced-coordinate chain engine: the fast default.
//!
//! The wing is a serial chain, so its configuration is the prescribed root angle φ(t)
//! plus the non-rigid twist/bend angles q (rigid DOFs are simply absent). Each step:
//!
//! 1. **Kinematics** in the world frame with spatial (Plücker) vectors about the world
//!    origin (Featherstone, *Rigid Body Dynamics Algorithms*, 2008): joint axes
//!    S_k = [a_k; o_k × a_k], body velocities V_b and velocity-product (bias)
//!    accelerations A_b, with the root's φ̈ left out.
//! 2. **Recursive Newton–Euler** for each blade's bias force (gravity, aerodynamics,
//!    gyroscopic and Coriolis terms, the velocity part of the added mass) and its
//!    spatial inertia about the origin. The added mass (π/4)ρc² of each blade is a
//!    rank-one inertia m u uᵀ, u = [p × n̂; n̂], at each of its two Gauss stations, so it
//!    enters the inertia and is treated implicitly: a membrane lighter than the air it
//!    moves is still stable.
//! 3. **Semi-implicit Euler** with implicit dampers and, per spring, θ-implicit springs:
//!    (M_qq + hC + θh²K) q̇⁺ = M_qq q̇ − h (G_q + M_qφ φ̈ + K q), q⁺ = q + h q̇⁺. θ = 1 for
//!    bend springs and twist springs too stiff for the step (h²k/I_blade ≥ 0.1), so
//!    stiff music-wire and spar springs do not force tiny steps; θ = 0 (symplectic
//!    Euler, no numerical damping) for soft twist springs, whose numerical damping would
//!    otherwise bias the pitching and so the lift. The aerodynamic damping along each
//!    blade's normal is made implicit the same way (an estimate D enters the blade's
//!    inertia as hD through the added-mass vectors; see `assemble`), so light blades
//!    with strong air damping stay stable at 1 ms. The step is solved for
//!    q̈ = (q̇⁺ − q̇)/h by the **articulated-body algorithm** (O(n), world coordinates):
//!    the joint-space terms hC + θh²K join each joint's articulated pivot D, G_q and
//!    M_qφ φ̈ come from the bias forces and the root's prescribed acceleration. M is
//!    never formed.
//!    The skin's pitch end-stops ([`super::stop`]) enter the same step, as stiff θ = 1
//!    springs on each twist joint (joint-space terms like the springs) and on each
//!    blade's pitch (a rank-one J Jᵀ term per engaged stop, coupling all twists inboard,
//!    solved exactly by Woodbury's identity on the same articulated factors).
//! 4. **Inverse dynamics at the root**: the spatial force through the root is the
//!    articulated relation f_root = Iᴬ S₀ φ̈ + pᴬ of the whole wing (equal to
//!    Σ_b (f_b + I_b a_b) with each blade's acceleration a_b = S₀φ̈ + Σ S_k q̈_k, which is
//!    summed instead while an accumulated-pitch stop is engaged); the drive torque is its
//!    z moment (τ = S₀ᵀ f_root = M_φ· [φ̈; q̈] + G_φ) and lift = W − (f_root)_z.
//!
//! The articulated-body solve is used rather than forming M (composite-rigid-body
//! algorithm) and factoring it because it is O(n) per step instead of O(n²) + O(n³),
//! with the same step up to rounding.
//!
//! Every buffer is allocated once per evaluation; the step loop does not allocate.
//! Aerodynamics is [`crate::aero::blade_load_with`] (the rapier engine's
//! [`crate::aero::blade_load`] with the stations' multiply-adds fused, like the rest of
//! the step; see [`ChainEngine`]'s `simulate`).

use super::record::{Recorder, Sample};
use super::stop::StopEngagement;
use super::{Engine, EngineKind, PitchStop, SimOptions, SimResult};
use crate::aero::{
    self, AeroParams, BladeKinematics, CoefficientTable, added_mass_per_span_kg_per_m, cross, dot,
};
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
    /// The aerodynamic coefficient table, fetched once per evaluation.
    table: &'static CoefficientTable,
    gravity: f64,
    /// Time step, s (for the implicit aerodynamic damping).
    dt_s: f64,
    dofs: Vec<Dof>,
    /// For blade b, the range of its own DOFs in `dofs`.
    own: Vec<(usize, usize)>,
    /// Body inertia about the centre of mass, diagonal in the blade frame.
    inertia_body: Vec<V3>,
    added_mass_per_station: Vec<f64>,
    // --- state carried between steps ---
    /// sin and cos of each DOF's angle, advanced by angle addition each step (see
    /// [`advance_sin_cos`]) instead of a `sin_cos` per joint per step.
    sin_cos_q: Vec<(f64, f64)>,
    // --- scratch, per step ---
    /// Joint axes; index 0 is the root, k + 1 the DOF k.
    axes: Vec<V6>,
    /// Spatial inertia of each blade about the origin (added mass and the implicit
    /// aerodynamic damping included).
    inertia: Vec<M6>,
    /// Bias force of each blade (velocity products, gravity, aerodynamics).
    force: Vec<V6>,
    /// Per DOF: the joint-space terms added to the articulated pivot (h·c + θh²k and
    /// engaged per-joint stops) and the generalised force (springs, dampers, stops) of
    /// the step's equation in q̈.
    extra: Vec<f64>,
    tau: Vec<f64>,
    /// Per DOF, from the articulated-body pass: U = Iᴬ S, 1/D and u = τ − Sᵀ pᴬ.
    art_u: Vec<V6>,
    art_inv_d: Vec<f64>,
    art_small_u: Vec<f64>,
    /// q̈ of the step.
    qdd: Vec<f64>,
    /// The whole wing's articulated inertia times S₀ (its column 2) and articulated
    /// bias force, as the root sees them.
    root_ia_s0: V6,
    root_pa: V6,
    /// Engaged accumulated-pitch stops: (end of the blade's DOFs, h²k + hc).
    stops: Vec<(usize, f64)>,
    /// Scratch of the stop correction: A⁻¹J per engaged stop (row-major, one row of
    /// length nq per stop), the small system and its right-hand side.
    stop_z: Vec<f64>,
    stop_sys: Vec<f64>,
    stop_rhs: Vec<f64>,
    stop_inv_d: Vec<f64>,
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
        r[0][2].mul_add(v[2], r[0][1].mul_add(v[1], r[0][0] * v[0])),
        r[1][2].mul_add(v[2], r[1][1].mul_add(v[1], r[1][0] * v[0])),
        r[2][2].mul_add(v[2], r[2][1].mul_add(v[1], r[2][0] * v[0])),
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
        row[1] = c.mul_add(y, s * z);
        row[2] = c.mul_add(z, -s * y);
    }
    o
}
/// r · Rz(q): rotate the frame about its own z axis, given (sin q, cos q).
#[inline]
fn rot_z(r: &M3, (s, c): (f64, f64)) -> M3 {
    let mut o = *r;
    for row in &mut o {
        let (x, y) = (row[0], row[1]);
        row[0] = c.mul_add(x, s * y);
        row[1] = c.mul_add(y, -s * x);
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
            *oi = m[i][j].mul_add(*vj, *oi);
        }
    }
    o
}
#[inline]
fn dot6(a: &V6, b: &V6) -> f64 {
    a[1].mul_add(b[1], a[0] * b[0])
        + a[3].mul_add(b[3], a[2] * b[2])
        + a[5].mul_add(b[5], a[4] * b[4])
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
            table: aero::coefficient_table(),
            gravity: opts.gravity_m_per_s2,
            dt_s,
            dofs,
            own,
            inertia_body,
            added_mass_per_station,
            sin_cos_q: vec![(0.0, 1.0); n - 1],
            axes: vec![[0.0; 6]; n],
            inertia: vec![[[0.0; 6]; 6]; nb],
            force: vec![[0.0; 6]; nb],
            extra: vec![0.0; n - 1],
            tau: vec![0.0; n - 1],
            art_u: vec![[0.0; 6]; n - 1],
            art_inv_d: vec![0.0; n - 1],
            art_small_u: vec![0.0; n - 1],
            qdd: vec![0.0; n - 1],
            root_ia_s0: [0.0; 6],
            root_pa: [0.0; 6],
            stops: Vec::with_capacity(nb),
            stop_z: vec![0.0; (n - 1) * nb],
            stop_sys: vec![0.0; nb * nb],
            stop_rhs: vec![0.0; nb],
            stop_inv_d: vec![0.0; nb],
            pitch: vec![0.0; nb],
        }
    }

    /// Kinematics, each blade's spatial inertia and bias force at state (φ, φ̇; q, q̇),
    /// with `(sin φ, cos φ)` given and the joints' sin/cos from `sin_cos_q`. Returns the
    /// wing's total weight, N.
    #[inline(always)] // into each instruction-set build of the step loop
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
                    vel[i] = axis[i].mul_add(qd[k], vel[i]);
                }
                let va = crm(&vel, &axis);
                for i in 0..6 {
                    acc[i] = va[i].mul_add(qd[k], acc[i]);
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
                    let e = ri[2].mul_add(rot[j][2], ri[1].mul_add(rot[j][1], ri[0] * rot[j][0]))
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
            // Gravity (0, 0, −mg) at the centre of mass: force and its moment com × g.
            let gz = -m * self.gravity;
            weight += m * self.gravity;
            f[0] -= com[1] * gz;
            f[1] += com[0] * gz;
            f[5] -= gz;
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
            let load = aero::blade_load_with::<true>(self.table, &self.aero, blade, &kin);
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
                f[i] = (m2 * uc[i]).mul_add(x, f[i]);
            }
            for i in 0..3 {
                f[i] = (md2 * e[i]).mul_add(y, f[i]);
            }
            // Blocks [[A, B], [Bᵀ, C]]: A = Ī + R diag(k_r, 0, w d²) Rᵀ + w p pᵀ,
            // B = [h]× + w p n̂ᵀ, C = m 1 + w n̂ n̂ᵀ, p = p_c × n̂.
            let hx = [[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]];
            let inertia = &mut self.inertia[b];
            for i in 0..3 {
                let (ri0, ri2) = (rot[i][0] * kr, rot[i][2] * wd2);
                let wp = wgt * pn[i];
                let wn = wgt * normal[i];
                for j in i..3 {
                    let a = wp.mul_add(
                        pn[j],
                        ri2.mul_add(rot[j][2], ri0.mul_add(rot[j][0], ibar[i][j])),
                    );
                    inertia[i][j] = a;
                    inertia[j][i] = a;
                    let cm = wn.mul_add(normal[j], if i == j { m } else { 0.0 });
                    inertia[i + 3][j + 3] = cm;
                    inertia[j + 3][i + 3] = cm;
                }
                for j in 0..3 {
                    let bij = wp.mul_add(normal[j], hx[i][j]);
                    inertia[i][j + 3] = bij;
                    inertia[j + 3][i] = bij;
                }
            }
            self.force[b] = f;
        }
        weight
    }

    /// The articulated-body pass (Featherstone 2008, ch. 7, in world coordinates, so
    /// with no frame transforms): from the tip inwards, U = Iᴬ S, D = Sᵀ U + extra,
    /// u = τ − Sᵀ pᴬ, then Iᴬ ← Iᴬ − U D⁻¹ Uᵀ and pᴬ ← pᴬ + U D⁻¹ u; crossing to the
    /// inboard blade adds its own inertia and bias force. The bias accelerations are
    /// already inside each blade's bias force, so there is no c term. O(n).
    #[inline(always)] // into each instruction-set build of the step loop
    fn articulate(&mut self) -> Result<()> {
        let mut ia: M6 = [[0.0; 6]; 6];
        let mut pa: V6 = [0.0; 6];
        for b in (0..self.blades.len()).rev() {
            for (row, add) in ia.iter_mut().zip(&self.inertia[b]) {
                for (x, y) in row.iter_mut().zip(add) {
                    *x += y;
                }
            }
            for (x, y) in pa.iter_mut().zip(&self.force[b]) {
                *x += y;
            }
            let (start, end) = self.own[b];
            for k in (start..end).rev() {
                let s = self.axes[k + 1];
                let u6 = m6v(&ia, &s);
                let d = dot6(&s, &u6) + self.extra[k];
                if !(d > 0.0 && d.is_finite()) {
                    return Err(Error::Unstable(
                        "the articulated inertia lost positive definiteness".into(),
                    ));
                }
                let inv = 1.0 / d;
                let u = self.tau[k] - dot6(&s, &pa);
                // Symmetric rank-one downdate: upper triangle, mirrored.
                for i in 0..6 {
                    let f = u6[i] * inv;
                    for j in i..6 {
                        let x = (-f).mul_add(u6[j], ia[i][j]);
                        ia[i][j] = x;
                        ia[j][i] = x;
                    }
                }
                let g = u * inv;
                for (x, ui) in pa.iter_mut().zip(&u6) {
                    *x = ui.mul_add(g, *x);
                }
                self.art_u[k] = u6;
                self.art_inv_d[k] = inv;
                self.art_small_u[k] = u;
            }
        }
        self.root_ia_s0 = [ia[0][2], ia[1][2], ia[2][2], ia[3][2], ia[4][2], ia[5][2]];
        self.root_pa = pa;
        Ok(())
    }

    /// The outward pass: with the root's spatial acceleration S₀ φ̈,
    /// q̈_k = D⁻¹ (u − Uᵀ a), a ← a + S q̈_k.
    #[inline(always)] // into each instruction-set build of the step loop
    fn accelerate(&mut self, phi_acc: f64) {
        let mut a: V6 = [0.0, 0.0, phi_acc, 0.0, 0.0, 0.0];
        for k in 0..self.dofs.len() {
            let x = (self.art_small_u[k] - dot6(&self.art_u[k], &a)) * self.art_inv_d[k];
            self.qdd[k] = x;
            let s = &self.axes[k + 1];
            for (ai, si) in a.iter_mut().zip(s) {
                *ai = si.mul_add(x, *ai);
            }
        }
    }

    /// The engaged accumulated-pitch stops add Σ d_s J_s J_sᵀ to the step's matrix A
    /// (J_s = 1 on the twist DOFs of blade s and every blade inboard). With q̈₀ = A⁻¹ τ
    /// from [`Self::accelerate`] and Z = A⁻¹ J by the same articulated factors (zero bias,
    /// fixed root), Woodbury's identity gives
    /// q̈ = q̈₀ − Z (D⁻¹ + Jᵀ Z)⁻¹ Jᵀ q̈₀: the same solution as the dense system.
    #[inline(always)] // into each instruction-set build of the step loop
    fn correct_for_stops(&mut self) -> Result<()> {
        let nq = self.dofs.len();
        let ns = self.stops.len();
        for si in 0..ns {
            let end = self.stops[si].0;
            // Inward: u = J − Sᵀ pᴬ, pᴬ ← pᴬ + U D⁻¹ u (no inertia or force terms).
            let mut pa: V6 = [0.0; 6];
            let z = &mut self.stop_z[si * nq..(si + 1) * nq];
            for k in (0..nq).rev() {
                let j = if k < end && self.dofs[k].twist {
                    1.0
                } else {
                    0.0
                };
                let u = j - dot6(&self.axes[k + 1], &pa);
                z[k] = u;
                let g = u * self.art_inv_d[k];
                for (x, ui) in pa.iter_mut().zip(&self.art_u[k]) {
                    *x += ui * g;
                }
            }
            // Outward from a fixed root.
            let mut a: V6 = [0.0; 6];
            for (k, zk) in z.iter_mut().enumerate() {
                let x = (*zk - dot6(&self.art_u[k], &a)) * self.art_inv_d[k];
                *zk = x;
                for (ai, si) in a.iter_mut().zip(&self.axes[k + 1]) {
                    *ai += si * x;
                }
            }
        }
        // Small system (D⁻¹ + Jᵀ Z) y = Jᵀ q̈₀ (upper triangle), then q̈ −= Z y.
        let jt = |end: usize, v: &[f64], dofs: &[Dof]| -> f64 {
            v[..end]
                .iter()
                .zip(dofs)
                .filter(|(_, d)| d.twist)
                .map(|(x, _)| x)
                .sum()
        };
        for si in 0..ns {
            let (end, d) = self.stops[si];
            self.stop_rhs[si] = jt(end, &self.qdd, &self.dofs);
            for ti in si..ns {
                let zt = &self.stop_z[ti * nq..(ti + 1) * nq];
                let mut g = jt(end, zt, &self.dofs);
                if ti == si {
                    g += 1.0 / d;
                }
                self.stop_sys[si * ns + ti] = g;
            }
        }
        factor(&mut self.stop_sys[..ns * ns], ns, &mut self.stop_inv_d)?;
        solve(
            &self.stop_sys[..ns * ns],
            ns,
            &self.stop_inv_d,
            &mut self.stop_rhs[..ns],
        );
        for ti in 0..ns {
            let y = self.stop_rhs[ti];
            for (x, z) in self
                .qdd
                .iter_mut()
                .zip(&self.stop_z[ti * nq..(ti + 1) * nq])
            {
                *x -= z * y;
            }
        }
        Ok(())
    }

    /// The spatial force the wing exerts through the root, f = Σ_b (f_b + I_b a_b), with
    /// a_b = S₀ φ̈ + Σ S_k q̈_k over the joints inboard of blade b.
    #[inline(always)] // into each instruction-set build of the step loop
    fn root_force(&self, phi_acc: f64) -> V6 {
        let mut a: V6 = [0.0, 0.0, phi_acc, 0.0, 0.0, 0.0];
        let mut f: V6 = [0.0; 6];
        for b in 0..self.blades.len() {
            let (start, end) = self.own[b];
            for k in start..end {
                let x = self.qdd[k];
                for (ai, si) in a.iter_mut().zip(&self.axes[k + 1]) {
                    *ai = si.mul_add(x, *ai);
                }
            }
            let ia = m6v(&self.inertia[b], &a);
            for ((fi, x), y) in f.iter_mut().zip(&ia).zip(&self.force[b]) {
                *fi += x + y;
            }
        }
        f
    }
}

/// (sin, cos) of a joint angle after it moved by `dq` to `q`: by angle addition with a
/// Taylor series of the increment when |dq| ≤ 0.1 rad (truncation below 3e-19, so the
/// result matches `q.sin_cos()` to rounding; the drift of a few ulp per step is far
/// below the integrator's error), otherwise `q.sin_cos()` afresh.
#[inline(always)]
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

/// Add the engaged pitch end-stops (see [`super::stop`]) to the step's equation in q̈,
/// implicitly: per twist joint on its own angle (its h²k + hc joins the joint's pivot
/// term, −(f + (h²k + hc) q̇/h) its generalised force), per blade on its pitch relative
/// to the root, i.e. on the sum of the twists of it and every blade inboard (Jacobian
/// J = 1 on those twist DOFs: the force term −(f + (h²k + hc) J·q̇/h)·J here, the matrix
/// term (h²k + hc) J Jᵀ by [`Chain::correct_for_stops`]).
#[inline(always)] // into each instruction-set build of the step loop
fn apply_pitch_stops(chain: &mut Chain<'_>, stop: &PitchStop, q: &[f64], qd: &[f64], h: f64) {
    chain.stops.clear();
    let nq = chain.dofs.len();
    for i in 0..nq {
        if !chain.dofs[i].twist {
            continue;
        }
        if let Some(StopEngagement { diag, force }) =
            stop.engage(q[i], qd[i], stop.joint_angle_rad, h)
        {
            chain.extra[i] += diag;
            chain.tau[i] -= force + diag * qd[i] / h;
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
        let Some(StopEngagement { diag, force }) =
            stop.engage(pitch, rate, stop.pitch_angle_rad, h)
        else {
            continue;
        };
        let r = force + diag * rate / h;
        for i in 0..end {
            if chain.dofs[i].twist {
                chain.tau[i] -= r;
            }
        }
        chain.stops.push((end, diag));
    }
}

impl Engine for ChainEngine {
    /// Runs the AVX2+FMA build of the step loop where the CPU has both (every x86-64
    /// since 2013), the baseline x86-64 (SSE2) build otherwise: the same source and the
    /// same operations in the same order. The step's multiply-adds are written as
    /// [`f64::mul_add`], which is correctly rounded (IEEE fused multiply-add) in both
    /// builds: one `vfmadd` instruction with FMA, a libm `fma` call without it (about
    /// 4× slower). Rust never fuses anything else on its own, so the results are
    /// bit-identical either way (tested below); the fused build is the faster one
    /// (BENCHMARKS.md, Simulator).
    fn simulate(&self, wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
        // A profile is applied to the inputs; the engine itself never sees one.
        let (wing, opts) = super::profile::applied(wing, opts)?;
        let (wing, opts) = (&*wing, &opts);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: `simulate_avx2` needs nothing beyond AVX2 and FMA, which this CPU
            // was just found to have.
            #[allow(unsafe_code)]
            return unsafe { simulate_avx2(wing, opts) };
        }
        simulate_chain(wing, opts)
    }
}

/// [`simulate_chain`] compiled for AVX2 and FMA (the callee is inlined into this body).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn simulate_avx2(wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
    simulate_chain(wing, opts)
}

/// The chain engine's evaluation (see the module docs), inlined into each instruction-set
/// build of [`ChainEngine::simulate`].
#[inline(always)]
fn simulate_chain(wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
    wing.validate()?;
    let steps_per_cycle = opts.validate()?;
    let h = opts.effective_dt_s(steps_per_cycle);
    let mut chain = Chain::new(wing, opts, h);
    let nq = chain.dofs.len();
    let mut q = vec![0.0; nq];
    let mut qd = vec![0.0; nq];
    let mut recorder = Recorder::for_options(opts, steps_per_cycle, h, nq);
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
    let implicit_per_h: Vec<f64> = implicit.iter().map(|e| e / h).collect();
    for step in 0..recorder.total_steps() {
        let t = step as f64 * h;
        let (st, sc_phi) = stroke_table[step % steps_per_cycle];
        let weight = chain.assemble(sc_phi, st.rate_rad_per_s, &q, &qd);
        let phi_acc = st.accel_rad_per_s2;
        // The step, in q̈ = (q̇⁺ − q̇)/h:
        // (M_qq + hC + θh²K) q̈ = −(G_q + M_qφ φ̈ + K q) − (C + θhK) q̇,
        // the same step as (M_qq + hC + θh²K) q̇⁺ = M_qq q̇ − h (G_q + M_qφ φ̈ + K q),
        // solved in O(n) by the articulated-body algorithm: the joint-space terms
        // hC + θh²K join each joint's pivot, G_q and M_qφ φ̈ come from the blades' bias
        // forces and the root's acceleration.
        for i in 0..nq {
            chain.extra[i] = implicit[i];
            chain.tau[i] = -(chain.dofs[i].stiffness * q[i]) - implicit_per_h[i] * qd[i];
        }
        apply_pitch_stops(&mut chain, &opts.pitch_stop, &q, &qd, h);
        chain.articulate()?;
        chain.accelerate(phi_acc);
        // Inverse dynamics at the root, and the base force, from ẍ = [φ̈; q̈]: the
        // drive torque is S₀ᵀ f_root, the vertical base force its z component. The
        // force through the root is Iᴬ S₀ φ̈ + pᴬ of the whole wing (the articulated
        // relation); with accumulated-pitch stops engaged, whose J Jᵀ term lies
        // outside the articulated factors, it is summed blade by blade instead.
        let f_root = if chain.stops.is_empty() {
            let (ias, pa) = (chain.root_ia_s0, chain.root_pa);
            std::array::from_fn(|i| ias[i] * phi_acc + pa[i])
        } else {
            chain.correct_for_stops()?;
            chain.root_force(phi_acc)
        };
        let torque = f_root[2];
        let root_fz = f_root[5];
        let mut max_twist: f64 = 0.0;
        let mut max_bend: f64 = 0.0;
        for i in 0..nq {
            qd[i] += h * chain.qdd[i];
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2+FMA build of the step loop must give the baseline build's results bit
    /// for bit: a campaign's evaluations may run on workers with and without them.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_and_baseline_builds_agree_bit_for_bit() {
        if !(std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            eprintln!("this CPU has no AVX2 and FMA: only the baseline build runs here");
            return;
        }
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/wings");
        // ev-l: 5 blades, every joint elastic; cd-b rides its pitch stops; min: 1 blade.
        for name in ["ev-l", "cd-b", "min"] {
            let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).expect("read");
            let wing = Wing::from_json(&text).expect("wing");
            let opts = SimOptions {
                warmup_cycles: 1,
                cycles: 2,
                record_series: true,
                ..SimOptions::default()
            };
            let base = simulate_chain(&wing, &opts).expect("baseline");
            // SAFETY: AVX2 and FMA were found above.
            #[allow(unsafe_code)]
            let avx2 = unsafe { simulate_avx2(&wing, &opts) }.expect("avx2");
            let bits = |r: &SimResult| -> Vec<u64> {
                let s = r.series.as_ref().expect("series");
                [
                    r.mean_lift_n,
                    r.mean_power_w,
                    r.peak_torque_nm,
                    r.peak_twist_rad,
                ]
                .iter()
                .chain(&s.lift_n)
                .chain(&s.torque_nm)
                .chain(&s.tip_pitch_rad)
                .map(|x| x.to_bits())
                .collect()
            };
            assert_eq!(bits(&base), bits(&avx2), "{name}");
        }
    }
}
