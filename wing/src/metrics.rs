//! The paper's sim2real metrics, with their normalisers as explicit parameters.
//!
//! * Morphological simulation complexity `C_MS(m) = ½ (B(m)/B_max + S(m)/S_max)` (paper
//!   eq. "morphSimComplex_defn_fw"): B is the number of blades, S the total span.
//! * Simulation-to-reality disparity `STR(m) = (L_R(m) − L_S(m)) / L_max` (eq.
//!   "str_defn_fw"): signed, positive when reality beats simulation; L_max is the largest
//!   simulated lift of all designs considered.
//!
//! # Which normalisers did the paper use?
//!
//! Checked against every row of its transfer table (`examples/transfers/
//! paper_table2.csv`, 16 designs, C_MS to two decimals): **B_max = 6 and
//! S_max = 526 mm** reproduce the C_MS column exactly, and no other pair does (B_max = 5
//! or 7 fail for every S_max, and with B_max = 6 only S_max = 526 mm fits, searched on a
//! 0.5 mm grid over 400–700 mm). So S_max is the largest span *among the transferred
//! designs* (EV-M), while B_max is the morphospace's largest blade count — no transferred
//! design has 6 blades. [`PAPER_B_MAX`] and [`PAPER_S_MAX_M`] are these values, and the
//! defaults of [`crate::morphospace::Morphospace`] match them.

use crate::error::{Error, Result};
use crate::model::Wing;

/// Standard gravity (CGPM 1901), m/s²: the paper and flapfarm express lift in
/// grams-force, 1 gf = 9.80665 mN.
pub const G0_M_PER_S2: f64 = 9.80665;

/// Newtons to grams-force.
pub fn grams_of_newtons(n: f64) -> f64 {
    n * 1000.0 / G0_M_PER_S2
}

/// The paper's B_max: the morphospace's largest blade count.
pub const PAPER_B_MAX: usize = 6;
/// The paper's S_max in metres: the largest span of the transferred designs (EV-M).
pub const PAPER_S_MAX_M: f64 = 0.526;

/// `C_MS = ½ (B/B_max + S/S_max)`. `b` blades, span `s_m` metres; normalisers `b_max`
/// (blades, > 0) and `s_max_m` (metres, finite and > 0). Errors on a non-positive
/// normaliser or a non-finite or negative span. The result is not clamped: a design
/// beyond the normalisers has C_MS > 1.
pub fn c_ms(b: usize, s_m: f64, b_max: usize, s_max_m: f64) -> Result<f64> {
    if b_max == 0 {
        return Err(Error::invalid("b_max", "the blade normaliser must be > 0"));
    }
    positive("s_max_m", s_max_m)?;
    if !(s_m.is_finite() && s_m >= 0.0) {
        return Err(Error::invalid(
            "s_m",
            format!("{s_m} must be a finite span >= 0"),
        ));
    }
    Ok(0.5 * (b as f64 / b_max as f64 + s_m / s_max_m))
}

/// [`c_ms`] of a wing.
pub fn wing_c_ms(wing: &Wing, b_max: usize, s_max_m: f64) -> Result<f64> {
    c_ms(wing.blade_count(), wing.span_m(), b_max, s_max_m)
}

/// `STR = (L_R − L_S) / L_max`: real lift `l_real`, simulated lift `l_sim`, normaliser
/// `l_max` (all in the same unit, e.g. N or grams-force). Errors on a non-positive or
/// non-finite normaliser or a non-finite lift.
pub fn str_gap(l_real: f64, l_sim: f64, l_max: f64) -> Result<f64> {
    positive("l_max", l_max)?;
    for (name, v) in [("l_real", l_real), ("l_sim", l_sim)] {
        if !v.is_finite() {
            return Err(Error::invalid(name, format!("{v} must be a finite lift")));
        }
    }
    Ok((l_real - l_sim) / l_max)
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("normaliser {v} must be a finite number > 0"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_values_and_errors() {
        assert_eq!(c_ms(6, 0.526, 6, 0.526).expect("valid"), 1.0);
        assert_eq!(c_ms(3, 0.25, 6, 0.5).expect("valid"), 0.5);
        assert!(c_ms(1, 0.1, 0, 0.5).is_err());
        assert!(c_ms(1, 0.1, 6, 0.0).is_err());
        assert!(c_ms(1, 0.1, 6, -1.0).is_err());
        assert!(c_ms(1, f64::NAN, 6, 0.5).is_err());
        assert_eq!(str_gap(2.0, 3.0, 4.0).expect("valid"), -0.25);
        assert!(str_gap(2.0, 3.0, 0.0).is_err());
        assert!(str_gap(2.0, f64::INFINITY, 1.0).is_err());
    }
}
