//! Two-dimensional unsteady discrete-vortex model of one spanwise strip of the wing.
//!
//! The strip is a chordwise section at radius r, unrolled along its stroke arc: `X` is
//! the arc length r·φ, `Z` is up. The section is the membrane's chord line from the spar
//! (leading edge, at `(rφ, 0)`) to the trailing edge, discretised into `N` lumped-vortex
//! panels (Katz & Plotkin 2001, *Low-Speed Aerodynamics*, §11.1 and §13.8): on each panel
//! a point vortex at its quarter point and a collocation point at its three-quarter
//! point, where the flow may not cross the (cambered) section. This places the
//! trailing-edge Kutta condition implicitly.
//!
//! * **Trailing-edge shedding** every step: a new wake vortex whose strength closes
//!   Kelvin's theorem (total circulation stays zero), placed 0.3 of the step's travel
//!   behind the edge (Katz & Plotkin §13.8).
//! * **Leading-edge shedding** when the leading-edge suction parameter
//!   A₀ (Ramesh et al. 2014, *J. Fluid Mech.* 751, the LDVM) would exceed its critical
//!   value: then a leading-edge vortex is shed with the strength that holds A₀ at
//!   ±LESP_crit. A₀ is read from the leading panel's vortex, normalised by the same
//!   panel's value for a flat plate in steady attached flow (A₀ = sin α there).
//! * **The wake persists**: shed vortices stay in the strip's plane for
//!   `wake_memory_periods` and keep inducing velocity on the section, so on the return
//!   stroke the wing meets the vorticity it shed before the reversal (wake capture,
//!   Dickinson, Lehmann & Sane 1999). The wake is *prescribed*: vortices stay where they
//!   were shed in the still-air frame and sink with the rig's mean induced velocity
//!   (actuator-disc momentum theory), a standard simplification of a free wake (Katz &
//!   Plotkin §13.9). Cores are Scully/Vatistas (n = 1) and grow as a Lamb–Oseen vortex,
//!   r_c² = r_c0² + 4·1.2564·ν·age.
//! * **Loads** per panel from the unsteady Bernoulli equation across the vortex sheet:
//!   F_k = −ρ [V_τ,k Γ_k + Δ_k ∂/∂t Σ_{j≤k} Γ_j] n̂_k (Katz & Plotkin eq. 13.37 in this
//!   module's sign convention: Γ counter-clockwise in the (X, Z) plane, n̂ the chord
//!   tangent turned +90°). The force is normal to the section: a sharp leading edge
//!   carries no suction (Polhamus's analogy; Dickinson et al. 1999 measured flapping-wing
//!   forces normal to the wing). Added mass is in the ∂Γ/∂t term.
//!
//! Nothing here is shared with the `wing` crate's quasi-steady model.

// Index loops over panels, strips and ribs read like the equations.
#![allow(clippy::needless_range_loop, clippy::collapsible_if)]

/// Kinematic viscosity of air, m²/s (ISA sea level).
pub const NU_AIR_M2_PER_S: f64 = 1.46e-5;

/// One free (wake) point vortex.
#[derive(Debug, Clone, Copy)]
pub struct WakeVortex {
    /// Position (X, Z), m.
    pub x: [f64; 2],
    /// Circulation, counter-clockwise positive, m²/s.
    pub gamma: f64,
    /// Time since shed, s.
    pub age_s: f64,
    /// Core radius at shedding, m.
    pub core0_m: f64,
    /// Shed after the stroke reversal with this index (for the no-memory switch).
    pub half_stroke: u64,
}

/// The section's geometry at one instant (everything the solver needs).
#[derive(Debug, Clone)]
pub struct Section {
    /// Leading-edge (spar) position, m.
    pub le: [f64; 2],
    /// Leading-edge velocity, m/s.
    pub le_vel: [f64; 2],
    /// Pitch θ, rad: 0 = chord hanging straight down; positive turns the trailing edge
    /// towards −X.
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
    /// Chord, m.
    pub chord_m: f64,
    /// Camber: deflection along n̂ at each panel's vortex and collocation point, m.
    pub camber_vortex_m: Vec<f64>,
    /// Camber at the collocation points, m.
    pub camber_colloc_m: Vec<f64>,
    /// Camber slope dw/ds at the collocation points.
    pub camber_slope: Vec<f64>,
    /// A uniform extra fluid velocity at the section (the lifting line's induced
    /// velocity), m/s.
    pub induced_vel: [f64; 2],
}

/// Loads on the section from one solve, per unit span.
#[derive(Debug, Clone, Copy, Default)]
pub struct SectionLoads {
    /// Force on the section, (X, Z), N/m.
    pub force: [f64; 2],
    /// Normal force along n̂, N/m.
    pub normal: f64,
    /// Pitching moment about the spar, positive increasing θ, N·m/m.
    pub moment_le: f64,
    /// Bound circulation Σ Γ_k, m²/s.
    pub bound_gamma: f64,
    /// Leading-edge suction parameter A₀ after the solve.
    pub a0: f64,
    /// Whether a leading-edge vortex was shed this step.
    pub le_shed: bool,
}

/// Solver settings.
#[derive(Debug, Clone, Copy)]
pub struct VortexSettings {
    /// Panels per section.
    pub panels: usize,
    /// Critical leading-edge suction parameter; `f64::INFINITY` disables LE shedding.
    pub lesp_crit: f64,
    /// Initial core radius as a fraction of the panel length.
    pub core_fraction: f64,
    /// Air density, kg/m³.
    pub rho: f64,
    /// How long a wake vortex is kept, s.
    pub wake_memory_s: f64,
    /// Keep the wake across stroke reversals (false: a reversal deletes it).
    pub keep_across_reversal: bool,
}

/// One strip's vortex state.
#[derive(Debug, Clone)]
pub struct Strip {
    set: VortexSettings,
    /// Bound vortex strengths (previous step), m²/s.
    pub bound: Vec<f64>,
    /// Wake vortices.
    pub wake: Vec<WakeVortex>,
    prev_cum: Vec<f64>,
    started: bool,
    /// Leading-panel Γ₁ for a flat plate in steady attached flow at unit U c sin α.
    kappa: f64,
}

fn induced(p: [f64; 2], q: [f64; 2], gamma: f64, core: f64) -> [f64; 2] {
    let dx = p[0] - q[0];
    let dz = p[1] - q[1];
    let r2 = dx * dx + dz * dz + core * core;
    if r2 <= 1e-300 {
        return [0.0, 0.0];
    }
    let k = gamma / (2.0 * std::f64::consts::PI * r2);
    [-k * dz, k * dx]
}

/// Solve `a x = b` in place by Gaussian elimination with partial pivoting (n ≤ ~30).
pub fn solve_dense(a: &mut [Vec<f64>], b: &mut [f64]) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            if f != 0.0 {
                for k in col..n {
                    a[row][k] -= f * a[col][k];
                }
                b[row] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let mut s = b[row];
        for k in row + 1..n {
            s -= a[row][k] * x[k];
        }
        x[row] = s / a[row][row];
    }
    Some(x)
}

/// Unit chord tangent (LE → TE) and normal for pitch θ.
pub fn frame(pitch: f64) -> ([f64; 2], [f64; 2]) {
    let (s, c) = pitch.sin_cos();
    ([-s, -c], [c, -s])
}

impl Strip {
    /// A strip at rest with no wake.
    pub fn new(set: VortexSettings) -> Strip {
        let n = set.panels.max(1);
        let kappa = steady_leading_fraction(n);
        Strip {
            set,
            bound: vec![0.0; n],
            wake: Vec::new(),
            prev_cum: vec![0.0; n],
            started: false,
            kappa,
        }
    }

    /// The settings.
    pub fn settings(&self) -> &VortexSettings {
        &self.set
    }

    /// Delete the wake shed before half-stroke `current` (the no-memory switch) and
    /// vortices older than the memory.
    pub fn prune(&mut self, current: u64) {
        let keep = self.set.keep_across_reversal;
        let mem = self.set.wake_memory_s;
        self.wake
            .retain(|v| v.age_s <= mem && (keep || v.half_stroke >= current));
    }

    fn core(&self, v: &WakeVortex) -> f64 {
        (v.core0_m * v.core0_m + 4.0 * 1.2564 * NU_AIR_M2_PER_S * v.age_s).sqrt()
    }

    /// Fluid velocity induced by the wake at `p`.
    pub fn wake_velocity(&self, p: [f64; 2]) -> [f64; 2] {
        let mut u = [0.0, 0.0];
        for v in &self.wake {
            let d = induced(p, v.x, v.gamma, self.core(v));
            u[0] += d[0];
            u[1] += d[1];
        }
        u
    }

    /// One time step: solve the section's circulation for `sec`, shed, compute loads,
    /// then convect the wake by `wake_vel` (the prescribed sinking) for `dt`.
    pub fn step(
        &mut self,
        sec: &Section,
        dt: f64,
        half_stroke: u64,
        wake_vel: [f64; 2],
    ) -> SectionLoads {
        let n = self.set.panels.max(1);
        let c = sec.chord_m;
        let d = c / n as f64;
        let (t, nn) = frame(sec.pitch_rad);
        let dt_dth = [-nn[0], -nn[1]]; // d t̂ / dθ
        let pt = |s: f64, w: f64| -> [f64; 2] {
            [
                sec.le[0] + s * t[0] + w * nn[0],
                sec.le[1] + s * t[1] + w * nn[1],
            ]
        };
        let vel_body = |s: f64| -> [f64; 2] {
            [
                sec.le_vel[0] + s * sec.pitch_rate * dt_dth[0],
                sec.le_vel[1] + s * sec.pitch_rate * dt_dth[1],
            ]
        };
        let vort: Vec<[f64; 2]> = (0..n)
            .map(|k| pt((k as f64 + 0.25) * d, sec.camber_vortex_m[k]))
            .collect();
        let coll: Vec<[f64; 2]> = (0..n)
            .map(|k| pt((k as f64 + 0.75) * d, sec.camber_colloc_m[k]))
            .collect();
        let normals: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let sl = sec.camber_slope[k];
                let tx = t[0] + sl * nn[0];
                let tz = t[1] + sl * nn[1];
                let m = (tx * tx + tz * tz).sqrt();
                // normal = tangent turned +90°
                [-tz / m, tx / m]
            })
            .collect();
        // Nascent vortices: behind each edge along its path relative to the air, plus half a
        // panel off the edge along the chord line.
        let te_s = c;
        let te = pt(te_s, *sec.camber_colloc_m.last().unwrap_or(&0.0));
        let vte = vel_body(te_s);
        let te_new = [
            te[0] - 0.3 * vte[0] * dt + 0.5 * d * t[0],
            te[1] - 0.3 * vte[1] * dt + 0.5 * d * t[1],
        ];
        let le_new = [
            sec.le[0] - 0.3 * sec.le_vel[0] * dt - 0.5 * d * t[0],
            sec.le[1] - 0.3 * sec.le_vel[1] * dt - 0.5 * d * t[1],
        ];
        let core0 = self.set.core_fraction * d;
        // Kelvin: what the bound circulation gains is shed (old wake vortices that were
        // dropped from memory keep their circulation out in the far field).
        let bound_prev: f64 = self.bound.iter().sum();
        // Right-hand side: body normal velocity minus (wake + induced) normal velocity.
        let rhs: Vec<f64> = (0..n)
            .map(|i| {
                let s = (i as f64 + 0.75) * d;
                let vb = vel_body(s);
                let uw = self.wake_velocity(coll[i]);
                let uf = [uw[0] + sec.induced_vel[0], uw[1] + sec.induced_vel[1]];
                (vb[0] - uf[0]) * normals[i][0] + (vb[1] - uf[1]) * normals[i][1]
            })
            .collect();
        let infl = |p: [f64; 2], q: [f64; 2], nrm: [f64; 2], core: f64| -> f64 {
            let u = induced(p, q, 1.0, core);
            u[0] * nrm[0] + u[1] * nrm[1]
        };
        // Solve with TE shedding only; add the LE vortex if A₀ exceeds the limit.
        let u_ref = {
            let v = sec.le_vel;
            (v[0] * v[0] + v[1] * v[1]).sqrt().max(1e-6)
        };
        let solve = |le: Option<f64>| -> Option<(Vec<f64>, f64, f64)> {
            let m = n + 1 + usize::from(le.is_some());
            let mut a = vec![vec![0.0; m]; m];
            let mut b = vec![0.0; m];
            for i in 0..n {
                for k in 0..n {
                    a[i][k] = infl(coll[i], vort[k], normals[i], 0.0);
                }
                a[i][n] = infl(coll[i], te_new, normals[i], core0);
                if le.is_some() {
                    a[i][n + 1] = infl(coll[i], le_new, normals[i], core0);
                }
                b[i] = rhs[i];
            }
            for k in 0..m {
                a[n][k] = 1.0;
            }
            b[n] = bound_prev;
            if let Some(g1) = le {
                a[n + 1][0] = 1.0;
                b[n + 1] = g1;
            }
            let x = solve_dense(&mut a, &mut b)?;
            let g_te = x[n];
            let g_le = if le.is_some() { x[n + 1] } else { 0.0 };
            Some((x[..n].to_vec(), g_te, g_le))
        };
        let crit = self.set.lesp_crit;
        let mut sol = solve(None);
        let mut le_shed = false;
        let scale = self.kappa * u_ref * c;
        if let Some((g, _, _)) = &sol {
            let a0 = g[0] / scale;
            if crit.is_finite() && a0.abs() > crit {
                if let Some(s2) = solve(Some(crit.copysign(a0) * scale)) {
                    sol = Some(s2);
                    le_shed = true;
                }
            }
        }
        let (g, g_te, g_le) = sol.unwrap_or_else(|| (vec![0.0; n], 0.0, 0.0));
        // Loads.
        let mut cum = 0.0;
        let mut out = SectionLoads::default();
        for k in 0..n {
            cum += g[k];
            let dcum = if self.started {
                (cum - self.prev_cum[k]) / dt
            } else {
                0.0
            };
            self.prev_cum[k] = cum;
            let s = (k as f64 + 0.25) * d;
            let vb = vel_body(s);
            let uw = self.wake_velocity(vort[k]);
            let rel = [
                uw[0] + sec.induced_vel[0] - vb[0],
                uw[1] + sec.induced_vel[1] - vb[1],
            ];
            let nk = normals[k];
            let tk = [nk[1], -nk[0]]; // tangent LE→TE
            let vt = rel[0] * tk[0] + rel[1] * tk[1];
            let fnorm = -self.set.rho * (vt * g[k] + d * dcum);
            out.force[0] += fnorm * nk[0];
            out.force[1] += fnorm * nk[1];
            out.normal += fnorm;
            out.moment_le += -s * fnorm;
        }
        self.started = true;
        out.bound_gamma = g.iter().sum();
        out.a0 = g[0] / scale;
        out.le_shed = le_shed;
        self.bound = g;
        // Shed, age and convect.
        self.wake.push(WakeVortex {
            x: te_new,
            gamma: g_te,
            age_s: 0.0,
            core0_m: core0,
            half_stroke,
        });
        if le_shed {
            self.wake.push(WakeVortex {
                x: le_new,
                gamma: g_le,
                age_s: 0.0,
                core0_m: core0,
                half_stroke,
            });
        }
        for v in &mut self.wake {
            v.x[0] += wake_vel[0] * dt;
            v.x[1] += wake_vel[1] * dt;
            v.age_s += dt;
        }
        self.prune(half_stroke);
        out
    }
}

/// Γ₁ / (U c sin α) for a flat plate of `n` lumped-vortex panels in steady attached flow
/// with the trailing-edge Kutta condition and no wake (Katz & Plotkin §11.1.1).
pub fn steady_leading_fraction(n: usize) -> f64 {
    let (g, _) = steady_flat_plate(n, 1.0);
    g[0]
}

/// Steady flat plate (chord 1, U = 1, small angle α in rad): bound strengths and total
/// circulation from the lumped-vortex method; the exact total is π sin α.
pub fn steady_flat_plate(n: usize, sin_alpha: f64) -> (Vec<f64>, f64) {
    let d = 1.0 / n as f64;
    let mut a = vec![vec![0.0; n]; n];
    let mut b = vec![0.0; n];
    for i in 0..n {
        let xc = (i as f64 + 0.75) * d;
        for (k, aik) in a[i].iter_mut().enumerate() {
            let xv = (k as f64 + 0.25) * d;
            // Plate along +x, free stream U = 1 along +x at angle α: normal velocity
            // from a CCW vortex at xv seen at xc is Γ/(2π (xc − xv)) in +z.
            *aik = 1.0 / (2.0 * std::f64::consts::PI * (xc - xv));
        }
        // Free stream normal component U sin α upward through the plate; the vortices
        // must cancel it: Σ a Γ = −sin α → CW circulation; report CW-positive.
        b[i] = sin_alpha;
    }
    let g = solve_dense(&mut a, &mut b).unwrap_or_else(|| vec![0.0; n]);
    let total = g.iter().sum();
    (g, total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn lumped_vortex_flat_plate_gives_the_thin_aerofoil_circulation() {
        // Katz & Plotkin: the lumped-vortex method gives Γ = π U c sin α exactly for a
        // flat plate with any number of equal panels.
        for n in [1, 4, 10] {
            let (_, total) = steady_flat_plate(n, 0.1);
            assert!((total - PI * 0.1).abs() < 1e-9, "n {n}: {total}");
        }
    }

    #[test]
    fn dense_solver_solves() {
        let mut a = vec![vec![2.0, 1.0], vec![1.0, 3.0]];
        let mut b = vec![3.0, 5.0];
        let x = solve_dense(&mut a, &mut b).unwrap();
        assert!((x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12);
    }

    fn flat(n: usize, pitch: f64, x: f64, u: f64) -> Section {
        Section {
            le: [x, 0.0],
            le_vel: [u, 0.0],
            pitch_rad: pitch,
            pitch_rate: 0.0,
            chord_m: 0.05,
            camber_vortex_m: vec![0.0; n],
            camber_colloc_m: vec![0.0; n],
            camber_slope: vec![0.0; n],
            induced_vel: [0.0, 0.0],
        }
    }

    fn settings(n: usize, lesp: f64) -> VortexSettings {
        VortexSettings {
            panels: n,
            lesp_crit: lesp,
            core_fraction: 0.25,
            rho: 1.225,
            wake_memory_s: 10.0,
            keep_across_reversal: true,
        }
    }

    #[test]
    fn impulsively_started_plate_follows_wagner() {
        // 2-D flat plate at α = 5° started impulsively at U. The circulatory normal force
        // over ρUΓ∞cos α follows Wagner's function, approximated by R. T. Jones as
        // Φ(s) = 1 − 0.165 e^(−0.0455 s) − 0.335 e^(−0.3 s), s in semichords travelled
        // (Katz & Plotkin §13.8; Bisplinghoff, Ashley & Halfman 1955).
        let n = 8;
        let alpha = 5f64.to_radians();
        // θ such that the angle of attack is α for motion along +X: θ = 90° − α.
        let pitch = PI / 2.0 - alpha;
        let u = 2.0;
        let c = 0.05;
        let dt = 0.05 * c / u;
        let mut s = Strip::new(settings(n, f64::INFINITY));
        let rho = 1.225;
        let steady = rho * u * PI * c * u * alpha.sin() * alpha.cos();
        let mut x = 0.0;
        let mut at = Vec::new();
        for k in 0..1700 {
            let l = s.step(&flat(n, pitch, x, u), dt, 0, [0.0, 0.0]);
            x += u * dt;
            let travel = (k as f64 + 0.5) * u * dt / (c / 2.0);
            // The plate moves +X: the normal force is along −n̂ = (−cos θ, sin θ).
            at.push((travel, -l.normal / steady));
        }
        let wagner = |s: f64| 1.0 - 0.165 * (-0.0455 * s).exp() - 0.335 * (-0.3 * s).exp();
        // Not checked before 5 semichords: with the nascent vortex half a panel behind the
        // edge the first semichords run high (0.75 against Wagner's 0.67 at s = 2).
        for tr in [80.0, 40.0, 10.0, 5.0] {
            let r = at
                .iter()
                .min_by(|a, b| (a.0 - tr).abs().total_cmp(&(b.0 - tr).abs()))
                .unwrap()
                .1;
            let w = wagner(tr);
            assert!(
                (r - w).abs() < 0.06,
                "s = {tr} semichords: {r} vs Wagner {w}"
            );
        }
    }
}
