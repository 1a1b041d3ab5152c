//! # Result bounds: what a result may be before it is believed
//!
//! A worker's report is a claim. Before it is stored (and so before the evaluation cache
//! can hand it to another campaign) it is checked against what is physically possible
//! for the design it claims to be about, and against the problem's declared ranges. A
//! result outside them is not a design but a fault (or a lie): it becomes a failed
//! evaluation whose reason names the bound, so the engine treats the design as
//! infeasible and the cache never reuses it.
//!
//! # The wing bounds
//!
//! With ω̂ and α̂ the stroke's peak rate and acceleration (sampled over one period),
//! blade i spanning radii [r₀ᵢ, r₁ᵢ] from the stroke axis with chord cᵢ, span Lᵢ and mass
//! mᵢ, ρ the air density and g gravity:
//!
//! * **translational force** of a rigid blade revolving at ω̂ with the largest resultant
//!   coefficient of the robofly fits, C_F = max_α √(C_L² + C_D²) ≤ [`RESULTANT_CF_MAX`]:
//!   F_tᵢ = ½ρ C_F ω̂² cᵢ (r₁ᵢ³ − r₀ᵢ³)/3;
//! * **added-mass force** at the blade tip's acceleration: F_aᵢ = (π/4)ρcᵢ²Lᵢ (α̂ + ω̂²) r₁ᵢ;
//! * **inertial force** of the wing's own mass: F_m = Σmᵢ (g + (α̂ + ω̂²) r₁ᵢ).
//!
//! `|mean lift|`, every cycle's lift and the lift's cycle sd are at most
//! [`FORCE_MARGIN`] × (Σ F_tᵢ + F_aᵢ + F_m). The peak drive torque is at most
//! [`FORCE_MARGIN`] × Σ (r₁ᵢ (F_tᵢ + F_aᵢ) + mᵢ (r₁ᵢ + cᵢ)² α̂), the moments of the same
//! forces plus the rigid wing's inertia about the stroke axis. The margin covers what
//! the rigid-wing figures leave out: elastic blades moving faster than the root drives
//! them, rotational circulation and damping at reversal, joint springs. Over random
//! designs of the default morphospace the simulated figures stay below a tenth of these
//! bounds (the test `simulated_designs_sit_well_inside_their_bounds`), while a lie of the
//! kind that poisons fronts (10³⁰⁰ N) is hundreds of orders beyond them.
//!
//! Two bounds are exact inequalities, without margin:
//! * mean drive power ⟨max(τφ̇, 0)⟩ ≥ 0, and ≤ peak torque × ω̂ (each step's positive
//!   power is at most |τ| |φ̇|);
//! * peak torque and peak twist are magnitudes, ≥ 0; the mean lift is the mean of the
//!   cycles' lifts (when they are reported).

use std::f64::consts::{PI, TAU};

use wing::model::Wing;
use wing::sim::SimOptions;

use crate::WingFigures;

/// An upper bound of the robofly fits' resultant coefficient √(C_L² + C_D²) over every
/// angle of attack (the fits peak at ≈ 3.47, broadside).
pub const RESULTANT_CF_MAX: f64 = 3.6;

/// How far beyond the rigid-wing estimate a simulated force or torque may be before it
/// is refused as impossible.
pub const FORCE_MARGIN: f64 = 10.0;

/// Samples of the stroke over one period for its peak rate and acceleration.
const STROKE_SAMPLES: usize = 4096;

/// Relative slack of the exact inequalities, for rounding.
const ROUNDING: f64 = 1e-9;

/// What one design's simulated figures may be (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WingBounds {
    /// Largest |lift| (mean, per cycle, or cycle sd), N.
    pub lift_abs_max_n: f64,
    /// Largest peak drive torque, N·m.
    pub torque_max_nm: f64,
    /// Peak stroke rate ω̂, rad/s.
    pub rate_max_rad_per_s: f64,
}

impl WingBounds {
    /// The bounds of `wing` driven by `options`' stroke in `options`' air.
    pub fn of(wing: &Wing, options: &SimOptions) -> WingBounds {
        let (w, a) = stroke_peaks(options);
        let rho = options.aero.air_density_kg_per_m3;
        let g = options.gravity_m_per_s2;
        let mut force = 0.0;
        let mut torque = 0.0;
        for (blade, r0) in wing.blades.iter().zip(wing.blade_root_radii_m()) {
            let r1 = r0 + blade.span_m;
            let translational =
                0.5 * rho * RESULTANT_CF_MAX * w * w * blade.chord_m * (r1.powi(3) - r0.powi(3))
                    / 3.0;
            let added = PI / 4.0 * rho * blade.chord_m.powi(2) * blade.span_m * (a + w * w) * r1;
            let inertial = blade.mass_kg * (g + (a + w * w) * r1);
            force += translational + added + inertial;
            torque +=
                r1 * (translational + added) + blade.mass_kg * (r1 + blade.chord_m).powi(2) * a;
        }
        WingBounds {
            lift_abs_max_n: FORCE_MARGIN * force,
            torque_max_nm: FORCE_MARGIN * torque,
            rate_max_rad_per_s: w,
        }
    }

    /// Check a design's figures; `Err` names the first bound violated.
    pub fn check(&self, f: &WingFigures) -> Result<(), String> {
        self.check_scalars(&Scalars::of(f))?;
        self.check_cycles(f.mean_lift_n, &f.cycle_lift_n)
    }

    /// Check the scalar figures (all a stored evaluation keeps); `Err` names the first
    /// bound violated.
    pub fn check_scalars(&self, s: &Scalars) -> Result<(), String> {
        let lift = self.lift_abs_max_n;
        let torque = self.torque_max_nm;
        finite("mean_lift_n", s.mean_lift_n)?;
        at_most("|mean_lift_n|", s.mean_lift_n.abs(), lift, "N")?;
        non_negative("lift_cycle_sd_n", s.lift_cycle_sd_n, "N")?;
        at_most("lift_cycle_sd_n", s.lift_cycle_sd_n, lift, "N")?;
        non_negative("peak_torque_nm", s.peak_torque_nm, "N·m")?;
        at_most("peak_torque_nm", s.peak_torque_nm, torque, "N·m")?;
        non_negative("mean_power_w", s.mean_power_w, "W")?;
        let power = s.peak_torque_nm * self.rate_max_rad_per_s;
        at_most(
            "mean_power_w (peak torque × peak stroke rate)",
            s.mean_power_w,
            power * (1.0 + ROUNDING),
            "W",
        )?;
        non_negative("peak_twist_rad", s.peak_twist_rad, "rad")
    }

    fn check_cycles(&self, mean: f64, cycles: &[f64]) -> Result<(), String> {
        for (i, c) in cycles.iter().enumerate() {
            finite(&format!("cycle_lift_n[{i}]"), *c)?;
            at_most(
                &format!("|cycle_lift_n[{i}]|"),
                c.abs(),
                self.lift_abs_max_n,
                "N",
            )?;
        }
        if cycles.is_empty() {
            return Ok(());
        }
        let of_cycles = cycles.iter().sum::<f64>() / cycles.len() as f64;
        let slack = ROUNDING * self.lift_abs_max_n;
        if (of_cycles - mean).abs() > slack {
            return Err(format!(
                "mean_lift_n {} N is not the mean of the cycles' lifts ({} N)",
                num(mean),
                num(of_cycles)
            ));
        }
        Ok(())
    }
}

/// The scalar figures of a simulated wing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scalars {
    /// Mean lift, N.
    pub mean_lift_n: f64,
    /// Cycle-to-cycle sd of lift, N.
    pub lift_cycle_sd_n: f64,
    /// Mean drive power, W.
    pub mean_power_w: f64,
    /// Peak drive torque, N·m.
    pub peak_torque_nm: f64,
    /// Peak twist, rad.
    pub peak_twist_rad: f64,
}

impl Scalars {
    /// The scalars of a wing's figures.
    pub fn of(f: &WingFigures) -> Scalars {
        Scalars {
            mean_lift_n: f.mean_lift_n,
            lift_cycle_sd_n: f.lift_cycle_sd_n,
            mean_power_w: f.mean_power_w,
            peak_torque_nm: f.peak_torque_nm,
            peak_twist_rad: f.peak_twist_rad,
        }
    }
}

/// Check objective values against declared `(lo, hi)` ranges; `Err` names the first
/// value outside its range.
pub fn check_ranges(values: &[f64], ranges: &[(f64, f64)]) -> Result<(), String> {
    for (i, (v, (lo, hi))) in values.iter().zip(ranges).enumerate() {
        if !(lo <= v && v <= hi) {
            return Err(format!(
                "objective f{} = {} is outside its declared range [{lo}, {hi}]",
                i + 1,
                num(*v)
            ));
        }
    }
    Ok(())
}

/// Peak |rate| and |acceleration| of the stroke, sampled over one period.
fn stroke_peaks(options: &SimOptions) -> (f64, f64) {
    let stroke = options.stroke;
    let period = stroke.period_s();
    let mut rate: f64 = 0.0;
    let mut accel: f64 = 0.0;
    for k in 0..STROKE_SAMPLES {
        let s = stroke.state(period * k as f64 / STROKE_SAMPLES as f64);
        rate = rate.max(s.rate_rad_per_s.abs());
        accel = accel.max(s.accel_rad_per_s2.abs());
    }
    // A sinusoid's peaks are known exactly; sampling can only miss them from below.
    if let wing::stroke::Stroke::Sinusoid {
        frequency_hz,
        amplitude_rad,
        ..
    } = stroke
    {
        let w = TAU * frequency_hz;
        rate = rate.max(amplitude_rad.abs() * w);
        accel = accel.max(amplitude_rad.abs() * w * w);
    }
    (rate, accel)
}

/// A reported number as a reason shows it: short whatever its magnitude (a plain
/// `{}` of 1e300 is 301 digits).
fn num(v: f64) -> String {
    if v == 0.0 || (1e-4..1e6).contains(&v.abs()) || !v.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn finite(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(format!("{name} = {} is not a finite number", num(v)))
    }
}

fn non_negative(name: &str, v: f64, unit: &str) -> Result<(), String> {
    finite(name, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(format!(
            "{name} = {} {unit} is below its bound 0 {unit}",
            num(v)
        ))
    }
}

fn at_most(name: &str, v: f64, bound: f64, unit: &str) -> Result<(), String> {
    if v <= bound {
        Ok(())
    } else {
        Err(format!(
            "{name} = {} {unit} exceeds this design's bound {bound:.4e} {unit}",
            num(v)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figures() -> WingFigures {
        WingFigures {
            mean_lift_n: 0.01,
            lift_cycle_sd_n: 0.001,
            mean_power_w: 0.05,
            peak_torque_nm: 0.02,
            peak_twist_rad: 0.3,
            cycle_lift_n: vec![0.009, 0.011],
            diagnostics: None,
        }
    }

    fn bounds() -> WingBounds {
        WingBounds {
            lift_abs_max_n: 1.0,
            torque_max_nm: 0.5,
            rate_max_rad_per_s: 20.0,
        }
    }

    #[test]
    fn the_resultant_coefficient_bound_holds_at_every_angle() {
        let peak = (0..=9000)
            .map(|k| (k as f64 / 100.0).to_radians())
            .map(|a| wing::aero::lift_coefficient(a).hypot(wing::aero::drag_coefficient(a)))
            .fold(0.0, f64::max);
        assert!(peak <= RESULTANT_CF_MAX && peak > 3.4, "{peak}");
    }

    /// A change to honest figures.
    type Edit = fn(&mut WingFigures);

    #[test]
    fn each_violation_names_its_bound() {
        let b = bounds();
        assert_eq!(b.check(&figures()), Ok(()));
        let cases: [(Edit, &str); 7] = [
            (
                |f| f.mean_power_w = -5.0,
                "mean_power_w = -5 W is below its bound 0 W",
            ),
            (|f| f.mean_lift_n = 1e300, "|mean_lift_n| = 1e300 N exceeds"),
            (
                |f| f.peak_torque_nm = -1.0,
                "peak_torque_nm = -1 N·m is below",
            ),
            (
                |f| f.peak_torque_nm = 0.6,
                "peak_torque_nm = 0.6 N·m exceeds this design's bound 5.0000e-1",
            ),
            (
                |f| f.mean_power_w = 0.5,
                "mean_power_w (peak torque × peak stroke rate) = 0.5 W exceeds",
            ),
            (
                |f| f.cycle_lift_n[1] = 2.0,
                "|cycle_lift_n[1]| = 2 N exceeds",
            ),
            (
                |f| f.cycle_lift_n[1] = 0.02,
                "is not the mean of the cycles' lifts",
            ),
        ];
        for (edit, want) in cases {
            let mut f = figures();
            edit(&mut f);
            let got = b.check(&f).expect_err(want);
            assert!(got.contains(want), "{got:?} should contain {want:?}");
        }
    }

    #[test]
    fn objectives_outside_their_declared_ranges_are_named() {
        assert_eq!(
            check_ranges(&[0.5, 3.0], &[(0.0, 1.0), (0.0, 10.0)]),
            Ok(())
        );
        assert_eq!(
            check_ranges(&[0.5, -3.0], &[(0.0, 1.0), (0.0, 10.0)]),
            Err("objective f2 = -3 is outside its declared range [0, 10]".into())
        );
    }

    #[test]
    fn stroke_peaks_are_the_sinusoids() {
        let (w, a) = stroke_peaks(&SimOptions::default());
        let expected =
            TAU * wing::stroke::DEFAULT_FREQUENCY_HZ * wing::stroke::DEFAULT_AMPLITUDE_RAD;
        assert!((w - expected).abs() < 1e-9 * expected, "{w}");
        let accel = expected * TAU * wing::stroke::DEFAULT_FREQUENCY_HZ;
        assert!((a - accel).abs() < 1e-9 * accel, "{a}");
    }
}
