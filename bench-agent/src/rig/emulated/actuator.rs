//! The rig's stroke actuator: a linear solenoid with a magnetic plunger (the paper's
//! rig, after Kok et al. 2016) driving the wing's stroke shaft through a crank (scotch
//! yoke, x = ℓ sin φ), under closed-loop PID position control of the plunger (the
//! paper: a Keyence IL100 laser on the plunger, an Arduino Due closing the loop).
//!
//! Electrical: L di/dt = V − R i − k_f ẋ (back EMF), force F = k_f i. The driver is a
//! current-regulating amplifier: V = clamp(R i_cmd + K_c (i_cmd − i), ±V_s) with the
//! current command clamped to ±I_max. The controller, sampled at `control_rate_hz`,
//! asks for i_cmd = (K_p e + K_i ∫e + K_d ė)/k_f on the plunger error e = x_ref − x,
//! with gains placed for a reference load `reference_mass_kg` (a bandwidth of
//! `bandwidth_hz`, damping ratio 0.7): a fixed-gain loop, as a real rig has, so a
//! heavier or more heavily loaded wing tracks worse, and one whose load needs more than
//! F_max saturates and loses amplitude.
//!
//! Mechanical: (I_w + I_hub + m_p ℓ² cos²φ) φ̈ = F ℓ cos φ + m_p ℓ² sin φ cos φ φ̇²
//! + τ_load − τ_fric, with τ_fric Coulomb + viscous in the shaft bearing.

// Index loops over panels, strips and ribs read like the equations.
#![allow(clippy::needless_range_loop, clippy::collapsible_if)]

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The actuator's parameters. Defaults are this project's assumptions for a small
/// moving-magnet linear solenoid of the class the paper's rig describes (the paper gives
/// no datasheet values); each is range-checked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorModel {
    /// Force constant k_f, N/A, in [0.1, 100]. Default 4.
    pub force_constant_n_per_a: f64,
    /// Current limit of the driver I_max, A, in [0.01, 50]. Default 2.2 (F_max = 8.8 N,
    /// 0.106 N·m through the crank: set so the shaft torque stays inside the Nano17's
    /// Tz range of 0.12 N·m with the magnet's tolerance; this project's assumption).
    pub current_limit_a: f64,
    /// Coil resistance R, Ω, in [0.1, 100]. Default 3.
    pub resistance_ohm: f64,
    /// Coil inductance L, H, in [1e-5, 0.1]. Default 1.5e-3.
    pub inductance_h: f64,
    /// Supply voltage V_s, V, in [1, 100]. Default 24.
    pub supply_v: f64,
    /// Current-loop gain K_c, V/A, in [0, 1000]. Default 30.
    pub current_loop_gain_v_per_a: f64,
    /// Plunger mass m_p, kg, in [1e-4, 1]. Default 0.015.
    pub plunger_mass_kg: f64,
    /// Crank radius ℓ, m, in [1e-3, 0.1]. Default 0.012 (±40° needs ±7.7 mm of plunger).
    pub crank_radius_m: f64,
    /// Hub and linkage inertia about the stroke axis, kg·m², in [0, 1e-2]. Default 2e-6.
    pub hub_inertia_kg_m2: f64,
    /// Closed-loop position bandwidth at the reference load, Hz, in [1, 500]. Default 40.
    pub bandwidth_hz: f64,
    /// Reference load the gains are placed for, kg at the plunger, in [1e-3, 10].
    /// Default 0.25: gains tuned, as an operator would, on a mid-size mounted wing: the
    /// plunger (2.2e-6 kg·m² through the crank), the hub (2e-6) and a CD-B-class wing
    /// with its added mass (≈ 1.5e-5 + 1.8e-5 kg·m²), ≈ 3.6e-5 kg·m² / ℓ² (this
    /// project's assumption; the paper reports accurate position control).
    pub reference_mass_kg: f64,
    /// Integral action, as a fraction of the bandwidth, in [0, 1]. Default 0 (PD: with
    /// integral action a fixed-gain loop goes unstable for wings much heavier than the
    /// reference load, Routh: m < 1.4 m_ref / fraction).
    pub integral_fraction: f64,
    /// Control-loop rate, Hz, in [500, 100000]. Default 5000.
    pub control_rate_hz: f64,
    /// Coulomb friction torque of the stroke-shaft bearing, N·m, in [0, 0.1]. Default 2e-4.
    pub bearing_coulomb_nm: f64,
    /// Viscous friction of the stroke shaft, N·m·s/rad, in [0, 0.1]. Default 1e-5.
    pub bearing_viscous_nms: f64,
    /// Per-rig relative spread of k_f (magnet strength), in [0, 0.5]. Default 0.05.
    pub force_constant_tolerance: f64,
}

impl Default for ActuatorModel {
    fn default() -> Self {
        ActuatorModel {
            force_constant_n_per_a: 4.0,
            current_limit_a: 2.2,
            resistance_ohm: 3.0,
            inductance_h: 1.5e-3,
            supply_v: 24.0,
            current_loop_gain_v_per_a: 30.0,
            plunger_mass_kg: 0.015,
            crank_radius_m: 0.012,
            hub_inertia_kg_m2: 2e-6,
            bandwidth_hz: 40.0,
            reference_mass_kg: 0.25,
            integral_fraction: 0.0,
            control_rate_hz: 5000.0,
            bearing_coulomb_nm: 2e-4,
            bearing_viscous_nms: 1e-5,
            force_constant_tolerance: 0.05,
        }
    }
}

impl ActuatorModel {
    /// Check the documented ranges.
    pub fn validate(&self) -> Result<()> {
        let r = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(Error::config(
                    format!("rig.actuator.{name}"),
                    format!("{v} is outside [{lo}, {hi}]"),
                ))
            }
        };
        r(
            "force_constant_n_per_a",
            self.force_constant_n_per_a,
            0.1,
            100.0,
        )?;
        r("current_limit_a", self.current_limit_a, 0.01, 50.0)?;
        r("resistance_ohm", self.resistance_ohm, 0.1, 100.0)?;
        r("inductance_h", self.inductance_h, 1e-5, 0.1)?;
        r("supply_v", self.supply_v, 1.0, 100.0)?;
        r(
            "current_loop_gain_v_per_a",
            self.current_loop_gain_v_per_a,
            0.0,
            1000.0,
        )?;
        r("plunger_mass_kg", self.plunger_mass_kg, 1e-4, 1.0)?;
        r("crank_radius_m", self.crank_radius_m, 1e-3, 0.1)?;
        r("hub_inertia_kg_m2", self.hub_inertia_kg_m2, 0.0, 1e-2)?;
        r("bandwidth_hz", self.bandwidth_hz, 1.0, 500.0)?;
        r("reference_mass_kg", self.reference_mass_kg, 1e-3, 10.0)?;
        r("integral_fraction", self.integral_fraction, 0.0, 1.0)?;
        r("control_rate_hz", self.control_rate_hz, 500.0, 100_000.0)?;
        r("bearing_coulomb_nm", self.bearing_coulomb_nm, 0.0, 0.1)?;
        r("bearing_viscous_nms", self.bearing_viscous_nms, 0.0, 0.1)?;
        r(
            "force_constant_tolerance",
            self.force_constant_tolerance,
            0.0,
            0.5,
        )
    }

    /// Largest plunger force, N.
    pub fn force_limit_n(&self) -> f64 {
        self.force_constant_n_per_a * self.current_limit_a
    }

    /// The nominal peak torque at the stroke shaft, F_max·ℓ (at φ = 0, where the crank
    /// transmits the whole plunger force), N·m.
    pub fn torque_limit_nm(&self) -> f64 {
        self.force_limit_n() * self.crank_radius_m
    }
}

/// The actuator's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorState {
    /// Stroke angle φ, rad.
    pub phi: f64,
    /// Stroke rate, rad/s.
    pub phi_dot: f64,
    /// Stroke acceleration (last sub-step), rad/s².
    pub phi_ddot: f64,
    /// Coil current, A.
    pub current_a: f64,
    /// Coil voltage, V.
    pub voltage_v: f64,
    /// Integral of the position error, m·s.
    pub integral: f64,
    /// Current command held from the last controller sample, A.
    pub i_cmd: f64,
    /// Time to the next controller sample, s.
    pub to_sample_s: f64,
    /// Fraction of sub-steps with the current command at its limit (running count).
    pub saturated_steps: u64,
    /// Sub-steps taken.
    pub steps: u64,
    /// Energy dissipated by the bearing friction, J.
    pub friction_energy_j: f64,
}

/// The actuator with one rig's drawn force constant.
#[derive(Debug, Clone)]
pub struct Actuator {
    /// Parameters.
    pub model: ActuatorModel,
    /// This rig's force constant, N/A.
    pub k_f: f64,
    /// State.
    pub state: ActuatorState,
    kp: f64,
    ki: f64,
    kd: f64,
}

impl Actuator {
    /// An actuator at rest at φ = `phi0`, with this rig's force constant `k_f`.
    pub fn new(model: ActuatorModel, k_f: f64, phi0: f64) -> Actuator {
        let w = std::f64::consts::TAU * model.bandwidth_hz;
        let m = model.reference_mass_kg;
        let kp = m * w * w;
        let kd = 2.0 * 0.7 * m * w;
        let ki = kp * model.integral_fraction * w;
        Actuator {
            model,
            k_f,
            state: ActuatorState {
                phi: phi0,
                phi_dot: 0.0,
                phi_ddot: 0.0,
                current_a: 0.0,
                voltage_v: 0.0,
                integral: 0.0,
                i_cmd: 0.0,
                to_sample_s: 0.0,
                saturated_steps: 0,
                steps: 0,
                friction_energy_j: 0.0,
            },
            kp,
            ki,
            kd,
        }
    }

    /// Advance by `dt` following the reference φ_ref(t) (`reference(t) -> (φ, φ̇)`) from
    /// time `t0`, with the wing's inertia about the stroke axis `inertia` and the load
    /// torque `load_nm` (aerodynamic and pitch-coupling torque on the shaft, held over
    /// the step). Sub-steps at a quarter of the electrical time constant or the control
    /// period, whichever is shorter.
    pub fn advance(
        &mut self,
        t0: f64,
        dt: f64,
        inertia: f64,
        load_nm: f64,
        reference: &dyn Fn(f64) -> (f64, f64),
    ) {
        let m = self.model;
        let ts = 1.0 / m.control_rate_hz;
        let tau_e = m.inductance_h / (m.resistance_ohm + m.current_loop_gain_v_per_a);
        let h_max = (0.25 * tau_e).min(ts).max(1e-6);
        let n = (dt / h_max).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let l = m.crank_radius_m;
        let s = &mut self.state;
        for k in 0..n {
            let t = t0 + k as f64 * h;
            s.to_sample_s -= h;
            if s.to_sample_s <= 0.0 {
                s.to_sample_s += ts;
                let (pr, pr_dot) = reference(t);
                let x = l * s.phi.sin();
                let xd = l * s.phi.cos() * s.phi_dot;
                let xr = l * pr.sin();
                let xrd = l * pr.cos() * pr_dot;
                let e = xr - x;
                let f = self.kp * e + self.ki * s.integral + self.kd * (xrd - xd);
                let raw = f / self.k_f;
                let lim = m.current_limit_a;
                s.i_cmd = raw.clamp(-lim, lim);
                if raw.abs() > lim {
                    s.saturated_steps += 1;
                } else {
                    // Anti-windup: integrate only while unsaturated.
                    s.integral += e * ts;
                }
                s.steps += 1;
            }
            let xd = l * s.phi.cos() * s.phi_dot;
            let v = (m.resistance_ohm * s.i_cmd
                + m.current_loop_gain_v_per_a * (s.i_cmd - s.current_a))
                .clamp(-m.supply_v, m.supply_v);
            // Exponential integrator for the stiff electrical loop (exact for a held
            // command and back EMF).
            let g = m.resistance_ohm + m.current_loop_gain_v_per_a;
            let i_inf = if v.abs() < m.supply_v {
                let drive = m.resistance_ohm * s.i_cmd + m.current_loop_gain_v_per_a * s.i_cmd;
                (drive - self.k_f * xd) / g
            } else {
                (v - self.k_f * xd) / m.resistance_ohm
            };
            let rate = if v.abs() < m.supply_v {
                g / m.inductance_h
            } else {
                m.resistance_ohm / m.inductance_h
            };
            s.current_a = i_inf + (s.current_a - i_inf) * (-rate * h).exp();
            s.voltage_v = v;
            let force = self.k_f * s.current_a;
            let (sp, cp) = s.phi.sin_cos();
            let i_eff = inertia + m.hub_inertia_kg_m2 + m.plunger_mass_kg * l * l * cp * cp;
            let fric = m.bearing_coulomb_nm * (s.phi_dot / 0.05).tanh()
                + m.bearing_viscous_nms * s.phi_dot;
            let acc = (force * l * cp
                + m.plunger_mass_kg * l * l * sp * cp * s.phi_dot.powi(2)
                + load_nm
                - fric)
                / i_eff;
            s.phi_dot += acc * h;
            s.phi += s.phi_dot * h;
            s.phi_ddot = acc;
            s.friction_energy_j += fric * s.phi_dot * h;
        }
    }

    /// Fraction of controller samples so far with the current command at its limit.
    pub fn saturation_fraction(&self) -> f64 {
        if self.state.steps == 0 {
            0.0
        } else {
            self.state.saturated_steps as f64 / self.state.steps as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn amplitude(model: ActuatorModel, inertia: f64, damping: f64) -> (f64, f64) {
        let a = 0.698;
        let f = 5.0;
        let reference = move |t: f64| (a * (TAU * f * t).sin(), a * TAU * f * (TAU * f * t).cos());
        let mut act = Actuator::new(model, model.force_constant_n_per_a, 0.0);
        let dt = 1e-3;
        let mut peak: f64 = 0.0;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let load = -damping * act.state.phi_dot.abs() * act.state.phi_dot;
            act.advance(t, dt, inertia, load, &reference);
            if t > 1.0 {
                peak = peak.max(act.state.phi.abs());
            }
        }
        (peak / a, act.saturation_fraction())
    }

    #[test]
    fn below_the_force_limit_the_stroke_tracks_and_above_it_amplitude_falls() {
        let m = ActuatorModel {
            bearing_coulomb_nm: 0.0,
            ..ActuatorModel::default()
        };
        // A light wing (5e-6 kg m², light quadratic damping): tracks within 5 %.
        let (g, sat) = amplitude(m, 5e-6, 1e-5);
        assert!((g - 1.0).abs() < 0.05, "light load tracks: gain {g}");
        assert!(sat < 0.01, "light load does not saturate: {sat}");
        // A drag load whose peak torque needs more than F_max ℓ: saturation, lost amplitude.
        let tau_max = m.force_limit_n() * m.crank_radius_m;
        let w = 0.698 * TAU * 5.0;
        // Peak drag 5 × the torque limit (a bang-bang drive's fundamental is 4/π of the
        // limit, so the stroke must shrink to ≈ √(1.27/5) ≈ 0.5 of the command).
        let heavy = 5.0 * tau_max / (w * w);
        let (g2, sat2) = amplitude(m, 5e-6, heavy);
        assert!(sat2 > 0.1, "heavy load saturates: {sat2}");
        assert!(g2 < 0.8, "heavy load loses amplitude: gain {g2}");
        // Just below the limit (peak drag 0.5 × limit): still tracks within 10 %.
        let (g3, _) = amplitude(m, 5e-6, 0.5 * tau_max / (w * w));
        assert!(g3 > 0.9, "half the limit tracks: {g3}");
    }
}
