//! Pitch end-stops: what keeps a soft rib from flipping over at stroke reversal.
//!
//! A rib's music-wire spring alone can be far too soft to hold the blade against the
//! inertial moment at reversal (m·r·φ̈·c/2 with φ̈ ≈ 690 rad/s² for 5 Hz ±40°): in the
//! bare spring model about half of the default morphospace pitched past 90° and tumbled.
//! A real wing does not: the aluminised-Mylar skin is glued to the spar and to every rib,
//! so once a rib has pitched far enough the skin panel between it and its neighbour (or
//! the spar) goes taut and resists any further pitch far more stiffly than the wire.
//! Joint stops of this kind are standard in passive-pitching models and builds: Whitney &
//! Wood (2010) model the flexure hinge's passive rotation with a stiffening limit, and
//! RoboBee-type wings use hard stops on the pitch hinge.
//!
//! The model is a **one-sided, damped, stiff spring** beyond ±θ_stop, applied
//!
//! * on every twist joint (the panel between two neighbouring ribs), at
//!   [`PitchStop::joint_angle_rad`], and
//! * on every blade's accumulated pitch relative to the root (the skin running from the
//!   spar to that rib), at [`PitchStop::pitch_angle_rad`].
//!
//! It is treated implicitly in the chain engine (its stiffness and damping enter the step's
//! system matrix, like a θ = 1 spring), so a stop thousands of times stiffer than the rib
//! does not force a small time step. A stop engages when the joint (or pitch) is beyond the
//! angle or would cross it within the step; its damping acts only while it is compressed
//! further (so it does not pull the blade back onto the stop as it leaves).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Parameters of the pitch end-stops (see the module docs). Part of
/// [`super::SimOptions`], so part of every evaluation's config hash.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PitchStop {
    /// Twist of one joint (rib relative to its inboard neighbour) at which the skin panel
    /// between them goes taut, rad, in (0, π/2]. Default 0.785 (45°).
    pub joint_angle_rad: f64,
    /// Pitch of a blade relative to the root (the sum of the twists inboard of it) at
    /// which the skin from the spar goes taut, rad, in (0, π/2). Default 1.222 (70°),
    /// which leaves room for the stop's compression below the 90° plausibility bound.
    pub pitch_angle_rad: f64,
    /// Stiffness of the taut skin beyond either stop, N·m/rad, in [0, 1000]; 0 disables
    /// both stops. Default 0.1 (≈ a 0.6 mm music wire, 5–125 × the morphospace's rib
    /// springs): a 0.01 N·m moment, above a typical blade's reversal moment, compresses
    /// it by 0.1 rad. Stiffer stops (0.5, 2) hold the angle more tightly but ring at
    /// ω·dt ≳ 1 and made mean lift converge worse in dt (BENCHMARKS.md, Simulator).
    pub stiffness_nm_per_rad: f64,
    /// Damping of the stop while it is being compressed, N·m·s/rad, in [0, 1]. Default
    /// 0.01: over-critical for every blade of the morphospace (ζ = 1 would need a pitch
    /// inertia of c²/4k = 2.5e-4 kg·m²), so a rib meets the taut skin without rebound,
    /// a near-inelastic stop.
    pub damping_nms_per_rad: f64,
}

/// An engaged stop's linearised terms for one step ([`PitchStop::engage`]): add `diag`
/// to the system matrix along the coordinate and subtract `h · force` from the
/// right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopEngagement {
    /// h²k + h·c, with c the damping while the stop is being compressed, else 0.
    pub diag: f64,
    /// k·(angle − ±limit): the stop's generalised force at the start of the step, N·m.
    pub force: f64,
}

impl Default for PitchStop {
    fn default() -> Self {
        PitchStop {
            joint_angle_rad: 0.785,
            pitch_angle_rad: 1.222,
            stiffness_nm_per_rad: 0.1,
            damping_nms_per_rad: 1e-2,
        }
    }
}

impl PitchStop {
    /// Check every parameter against its documented range.
    pub fn validate(&self) -> Result<()> {
        let half_pi = std::f64::consts::FRAC_PI_2;
        let j = self.joint_angle_rad;
        if !(j.is_finite() && j > 0.0 && j <= half_pi) {
            return Err(Error::invalid(
                "pitch_stop.joint_angle_rad",
                format!("{j} is outside (0, π/2]"),
            ));
        }
        let p = self.pitch_angle_rad;
        if !(p.is_finite() && p > 0.0 && p < half_pi) {
            return Err(Error::invalid(
                "pitch_stop.pitch_angle_rad",
                format!("{p} is outside (0, π/2)"),
            ));
        }
        let k = self.stiffness_nm_per_rad;
        if !(k.is_finite() && (0.0..=1000.0).contains(&k)) {
            return Err(Error::invalid(
                "pitch_stop.stiffness_nm_per_rad",
                format!("{k} is outside [0, 1000]"),
            ));
        }
        let c = self.damping_nms_per_rad;
        if !(c.is_finite() && (0.0..=1.0).contains(&c)) {
            return Err(Error::invalid(
                "pitch_stop.damping_nms_per_rad",
                format!("{c} is outside [0, 1]"),
            ));
        }
        Ok(())
    }

    /// The stop's linearised terms for a coordinate at `angle_rad` moving at
    /// `rate_rad_per_s` against a stop at ±`limit_rad`, for a step of `h_s`.
    ///
    /// Returns `None` when the stop is not engaged (neither beyond the limit now nor
    /// crossing it within the step), otherwise its [`StopEngagement`].
    #[inline]
    pub fn engage(
        &self,
        angle_rad: f64,
        rate_rad_per_s: f64,
        limit_rad: f64,
        h_s: f64,
    ) -> Option<StopEngagement> {
        let k = self.stiffness_nm_per_rad;
        if k <= 0.0 {
            return None;
        }
        let predicted = angle_rad + h_s * rate_rad_per_s;
        let side = if predicted > limit_rad || angle_rad > limit_rad {
            1.0
        } else if predicted < -limit_rad || angle_rad < -limit_rad {
            -1.0
        } else {
            return None;
        };
        let compressing = rate_rad_per_s * side > 0.0;
        let c = if compressing {
            self.damping_nms_per_rad
        } else {
            0.0
        };
        Some(StopEngagement {
            diag: h_s * h_s * k + h_s * c,
            force: k * (angle_rad - side * limit_rad),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_parses_from_empty() {
        let s = PitchStop::default();
        assert!(s.validate().is_ok());
        let parsed: PitchStop = serde_json::from_str("{}").expect("parse");
        assert_eq!(parsed, s);
        assert!(s.pitch_angle_rad < std::f64::consts::FRAC_PI_2);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let s = PitchStop::default();
        for bad in [
            PitchStop {
                joint_angle_rad: 0.0,
                ..s
            },
            PitchStop {
                pitch_angle_rad: 2.0,
                ..s
            },
            PitchStop {
                stiffness_nm_per_rad: -1.0,
                ..s
            },
            PitchStop {
                damping_nms_per_rad: f64::NAN,
                ..s
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn engages_one_sided_with_the_right_sign() {
        let s = PitchStop::default();
        let h = 1e-3;
        assert!(s.engage(0.5, 10.0, 1.0, h).is_none(), "free inside");
        // Crossing within the step engages; force is the spring at the current angle.
        let StopEngagement { diag: d, force: f } = s.engage(0.995, 10.0, 1.0, h).expect("crossing");
        assert!((f - 0.1 * (0.995 - 1.0)).abs() < 1e-15);
        assert!((d - (h * h * 0.1 + h * 1e-2)).abs() < 1e-18);
        // Beyond the negative stop, pushing outward: force is negative·negative.
        let f = s.engage(-1.1, -1.0, 1.0, h).expect("beyond").force;
        assert!(f < 0.0 && (f + 0.01).abs() < 1e-12);
        // Leaving the stop: no damping.
        let d = s.engage(1.1, -1.0, 1.0, h).expect("beyond").diag;
        assert!((d - h * h * 0.1).abs() < 1e-18);
        let off = PitchStop {
            stiffness_nm_per_rad: 0.0,
            ..s
        };
        assert!(off.engage(3.0, 0.0, 1.0, h).is_none());
    }
}
