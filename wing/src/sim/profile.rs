//! Simulator profiles: a small declared set of scale factors, fitted to a rig's measured
//! transfers, that move the simulator towards what that rig measures.
//!
//! A profile is applied to the inputs of a simulation, never inside an engine's step
//! loop: the same engines, the same bits for an unprofiled run, and a profile that is a
//! plain, inspectable transformation of (wing, options).
//!
//! # The parameters and why these three
//!
//! Each is a dimensionless multiplier; 1 (the default) is the unprofiled simulator.
//!
//! | parameter | multiplies | range | why it is a gap a profile should absorb |
//! | --- | --- | --- | --- |
//! | `stroke_gain` | the commanded stroke amplitude (a revolving stroke's rate) | [0.5, 1.5] | a rig's actuator does not track the command exactly: a current-limited solenoid loses amplitude under aerodynamic load. The measured stroke angle, archived with every transfer, observes this factor directly |
//! | `aero_force_scale` | every quasi-steady aerodynamic load (the air density ρ: translational, rotational, added mass, rotational damping) | [0.2, 5] | the quasi-steady blade element leaves out finite-span tip loss, induced inflow, unsteady circulation build-up and wake capture; their net effect on a wing's mean lift is, to first order, a common factor on the force |
//! | `twist_stiffness_scale` | every twist (rib) spring's stiffness; its damping by √scale, keeping the damping ratio | [0.1, 10] | the rib is built from music wire whose modulus and diameter vary by supplier, and the simulator models the wire in torsion where the build loads it partly in bending (≈ 1.22× stiffer). Pitch amplitude, hence lift, depends on it differently for soft and stiff wings, which is what makes it identifiable from a set of designs |
//!
//! Left out on purpose: more aerodynamic coefficients (a lift-curve shape, a
//! centre-of-pressure shift, a wake-capture gain and phase). With the 10–20 transfers a
//! rig campaign measures, each extra parameter is poorly determined by mean lift and
//! mostly buys variance in the leave-one-out predictions.
//!
//! # In a campaign
//!
//! `[problem.sim] profile = ID` names a profile stored by `flapfarm calibrate`; the
//! coordinator replaces the id by the stored parameters ([`ProfileChoice::Resolved`])
//! before anything is simulated, so a worker gets numbers and needs no store. The
//! resolved profile (its id included) is part of the options, hence of
//! [`super::config_hash`] and [`super::sim_version`]: evaluations under different profiles
//! never share a cache entry, and an unprofiled run hashes exactly as before.

use serde::{Deserialize, Serialize};
use std::borrow::Cow;

use super::SimOptions;
use crate::error::{Error, Result};
use crate::model::Wing;
use crate::stroke::Stroke;

/// The scale factors of one profile, with the store id that names it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimProfile {
    /// The profile's id in the store (`sim_profiles.profile_id`); 0 for a profile that
    /// is not stored (a test's hidden reality, a calibration's trial point).
    pub id: u64,
    /// Stroke amplitude gain, in [0.5, 1.5]. Default 1.
    #[serde(default = "one")]
    pub stroke_gain: f64,
    /// Aerodynamic force scale (on ρ), in [0.2, 5]. Default 1.
    #[serde(default = "one")]
    pub aero_force_scale: f64,
    /// Twist-spring stiffness scale, in [0.1, 10]. Default 1.
    #[serde(default = "one")]
    pub twist_stiffness_scale: f64,
}

fn one() -> f64 {
    1.0
}

/// The profile parameters' names, in the order of [`SimProfile::values`].
pub const PARAMETER_NAMES: [&str; 3] = ["stroke_gain", "aero_force_scale", "twist_stiffness_scale"];

/// The parameters' allowed ranges, in the order of [`PARAMETER_NAMES`].
pub const PARAMETER_RANGES: [(f64, f64); 3] = [(0.5, 1.5), (0.2, 5.0), (0.1, 10.0)];

impl Default for SimProfile {
    fn default() -> Self {
        SimProfile::identity()
    }
}

impl SimProfile {
    /// The unprofiled simulator: every factor 1, id 0.
    pub fn identity() -> Self {
        SimProfile {
            id: 0,
            stroke_gain: 1.0,
            aero_force_scale: 1.0,
            twist_stiffness_scale: 1.0,
        }
    }

    /// A profile from its values in the order of [`PARAMETER_NAMES`].
    pub fn from_values(id: u64, v: [f64; 3]) -> Self {
        SimProfile {
            id,
            stroke_gain: v[0],
            aero_force_scale: v[1],
            twist_stiffness_scale: v[2],
        }
    }

    /// The values in the order of [`PARAMETER_NAMES`].
    pub fn values(&self) -> [f64; 3] {
        [
            self.stroke_gain,
            self.aero_force_scale,
            self.twist_stiffness_scale,
        ]
    }

    /// Check every factor against its range.
    pub fn validate(&self) -> Result<()> {
        for ((name, (lo, hi)), v) in PARAMETER_NAMES
            .iter()
            .zip(PARAMETER_RANGES)
            .zip(self.values())
        {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(Error::invalid(
                    format!("profile.{name}"),
                    format!("{v} is outside [{lo}, {hi}]"),
                ));
            }
        }
        Ok(())
    }

    /// The wing and options the engines simulate under this profile: the stroke's
    /// amplitude, the air density and the twist springs scaled. The returned options
    /// carry no profile.
    pub fn apply<'w>(
        &self,
        wing: &'w Wing,
        opts: &SimOptions,
    ) -> Result<(Cow<'w, Wing>, SimOptions)> {
        self.validate()?;
        let mut o = *opts;
        o.profile = None;
        o.stroke = scaled_stroke(&opts.stroke, self.stroke_gain);
        o.aero.air_density_kg_per_m3 *= self.aero_force_scale;
        if self.twist_stiffness_scale == 1.0 {
            return Ok((Cow::Borrowed(wing), o));
        }
        let mut w = wing.clone();
        let damping_factor = self.twist_stiffness_scale.sqrt();
        for spring in w.blades.iter_mut().filter_map(|b| b.twist.as_mut()) {
            spring.stiffness_nm_per_rad *= self.twist_stiffness_scale;
            spring.damping_nms_per_rad *= damping_factor;
        }
        Ok((Cow::Owned(w), o))
    }
}

/// The stroke with its amplitude (a revolving stroke: its rate) multiplied by `gain`.
fn scaled_stroke(stroke: &Stroke, gain: f64) -> Stroke {
    let mut s = *stroke;
    match &mut s {
        Stroke::Sinusoid { amplitude_rad, .. } | Stroke::Triangle { amplitude_rad, .. } => {
            *amplitude_rad *= gain
        }
        Stroke::Revolve { rate_rad_per_s } => *rate_rad_per_s *= gain,
    }
    s
}

/// `[problem.sim] profile`: a stored profile's id, still to be looked up, or its
/// parameters. In TOML and JSON an integer is [`ProfileChoice::Stored`], a table
/// [`ProfileChoice::Resolved`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ProfileChoice {
    /// The id of a stored profile (`flapfarm calibrate` prints it), to be resolved from
    /// the store before simulating.
    Stored(u64),
    /// The profile's parameters.
    Resolved(SimProfile),
}

impl ProfileChoice {
    /// The stored profile's id this choice names (0 for an unstored one).
    pub fn id(&self) -> u64 {
        match self {
            ProfileChoice::Stored(id) => *id,
            ProfileChoice::Resolved(p) => p.id,
        }
    }

    /// The parameters, or an error saying the profile was never looked up.
    pub fn resolved(&self) -> Result<&SimProfile> {
        match self {
            ProfileChoice::Resolved(p) => Ok(p),
            ProfileChoice::Stored(id) => Err(Error::invalid(
                "profile",
                format!(
                    "profile {id} has not been looked up in the store; a campaign's coordinator \
                     or `flapfarm sim --profile` does that"
                ),
            )),
        }
    }

    /// Check a resolved profile's ranges; a stored id is checked when it is looked up.
    pub fn validate(&self) -> Result<()> {
        match self {
            ProfileChoice::Stored(0) => Err(Error::invalid(
                "profile",
                "0 is not a stored profile id (ids start at 1)",
            )),
            ProfileChoice::Stored(_) => Ok(()),
            ProfileChoice::Resolved(p) => p.validate(),
        }
    }
}

/// The (wing, options) an engine simulates: `opts` unchanged when it has no profile,
/// otherwise [`SimProfile::apply`]. A profile that was never resolved is an error.
pub fn applied<'w>(wing: &'w Wing, opts: &SimOptions) -> Result<(Cow<'w, Wing>, SimOptions)> {
    match &opts.profile {
        None => Ok((Cow::Borrowed(wing), *opts)),
        Some(choice) => choice.resolved()?.apply(wing, opts),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Blade, Spring};

    fn wing() -> Wing {
        let blade = Blade {
            span_m: 0.05,
            chord_m: 0.04,
            mass_kg: 2e-4,
            pitch_axis_chords: 0.0,
            twist: Some(Spring {
                stiffness_nm_per_rad: 0.004,
                damping_nms_per_rad: 1e-6,
            }),
            bend: None,
        };
        Wing {
            label: "t".into(),
            root_offset_m: 0.0,
            blades: vec![blade.clone(), blade],
        }
    }

    #[test]
    fn identity_changes_nothing_and_defaults_are_one() {
        let o = SimOptions::default();
        let w = wing();
        let (w2, o2) = SimProfile::identity().apply(&w, &o).expect("apply");
        assert_eq!((&*w2, o2), (&w, o));
        let parsed: SimProfile = serde_json::from_str(r#"{"id": 4}"#).expect("parse");
        assert_eq!(
            parsed,
            SimProfile {
                id: 4,
                ..SimProfile::identity()
            }
        );
    }

    #[test]
    fn apply_scales_stroke_density_and_twist_springs() {
        let o = SimOptions::default();
        let p = SimProfile::from_values(2, [0.9, 0.8, 4.0]);
        let original = wing();
        let (w, o2) = p.apply(&original, &o).expect("apply");
        let Stroke::Sinusoid { amplitude_rad, .. } = o2.stroke else {
            panic!("sinusoid")
        };
        assert!((amplitude_rad - 0.9 * 0.6981317007977318).abs() < 1e-15);
        assert!((o2.aero.air_density_kg_per_m3 - 0.8 * 1.225).abs() < 1e-15);
        let s = w.blades[1].twist.expect("spring");
        assert!((s.stiffness_nm_per_rad - 0.016).abs() < 1e-15);
        assert!((s.damping_nms_per_rad - 2e-6).abs() < 1e-18);
        assert_eq!(o2.profile, None);
    }

    #[test]
    fn choices_parse_from_an_id_or_a_table_and_are_checked() {
        let c: ProfileChoice = serde_json::from_str("3").expect("id");
        assert_eq!(c, ProfileChoice::Stored(3));
        assert!(c.resolved().is_err());
        let c: ProfileChoice =
            serde_json::from_str(r#"{"id": 3, "stroke_gain": 0.95}"#).expect("table");
        assert_eq!(c.resolved().expect("resolved").stroke_gain, 0.95);
        assert!(ProfileChoice::Stored(0).validate().is_err());
        let bad = ProfileChoice::Resolved(SimProfile::from_values(1, [2.0, 1.0, 1.0]));
        let e = bad.validate().expect_err("out of range").to_string();
        assert!(e.contains("profile.stroke_gain"), "{e}");
    }
}
