//! The wing (phenotype) format: what the simulator simulates, what the rig measures and
//! what the operator builds.
//!
//! A [`Wing`] is a serial chain of flat rectangular [`Blade`]s from root to tip. Each
//! blade is joined to its inboard neighbour (the first blade to the actuated root) by an
//! elastic joint with two rotational degrees of freedom, each a torsional
//! spring-damper or locked:
//!
//! * **twist** — rotation about the span axis (the spar); this is the passive pitching
//!   that makes lift. For the first blade it is the root pitch spring.
//! * **bend** — rotation about the chord axis, i.e. out of the wing plane, which for a
//!   vertical wing flapping horizontally is a lead/lag bending in the stroke direction.
//!
//! The spar runs along the leading edge offset by `pitch_axis_chords` (x̂0) chords; the
//! blade's centre of mass is at mid-chord, so gravity makes the chord hang vertically at
//! rest. The format is written as JSON by hand (see `examples/wings/`) or produced by
//! [`crate::morphospace`] from a genotype.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A torsional spring-damper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spring {
    /// Stiffness in N·m/rad; finite and > 0.
    pub stiffness_nm_per_rad: f64,
    /// Viscous damping in N·m·s/rad; finite and >= 0. Default 0.
    #[serde(default)]
    pub damping_nms_per_rad: f64,
}

/// One rotational degree of freedom of a blade joint: elastic (a spring) or rigid.
///
/// In JSON: `null` or absent is rigid; `{"stiffness_nm_per_rad": ..}` is elastic.
pub type JointDof = Option<Spring>;

/// One flat blade element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Blade {
    /// Spanwise extent of this blade in metres; > 0.
    pub span_m: f64,
    /// Chord in metres; > 0.
    pub chord_m: f64,
    /// Mass in kilograms (membrane, rib and its share of the spar); > 0.
    pub mass_kg: f64,
    /// Pitch-axis (spar) position behind the leading edge, in chords (x̂0), in `[0, 1)`.
    /// Default 0 (spar on the leading edge, as the paper's ribbed wings are built).
    #[serde(default)]
    pub pitch_axis_chords: f64,
    /// Twist joint about the span axis, to the inboard neighbour (root pitch for blade 0).
    /// `None` = rigid.
    #[serde(default)]
    pub twist: JointDof,
    /// Bend joint about the chord axis, to the inboard neighbour. `None` = rigid.
    #[serde(default)]
    pub bend: JointDof,
}

/// A wing: a chain of blades from root to tip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wing {
    /// Free-form label, e.g. `"CD-B"`. Default empty.
    #[serde(default)]
    pub label: String,
    /// Distance from the stroke (z) axis to the root of the first blade, metres; >= 0.
    /// Default 0.
    #[serde(default)]
    pub root_offset_m: f64,
    /// Blades from root to tip; at least one.
    pub blades: Vec<Blade>,
}

/// Largest number of blades any engine accepts.
pub const MAX_BLADES: usize = 64;
/// Largest total span accepted, metres (a sanity bound far beyond any rig).
pub const MAX_SPAN_M: f64 = 2.0;

impl Wing {
    /// Number of blades, B(m).
    pub fn blade_count(&self) -> usize {
        self.blades.len()
    }

    /// Total span S(m) in metres: the sum of the blades' spans (root offset excluded).
    pub fn span_m(&self) -> f64 {
        self.blades.iter().map(|b| b.span_m).sum()
    }

    /// Planform area in m²: Σ span·chord.
    pub fn area_m2(&self) -> f64 {
        self.blades.iter().map(|b| b.span_m * b.chord_m).sum()
    }

    /// Second-moment radius r₂ = √(∫ c r² dr / ∫ c dr) of the planform about the stroke
    /// axis, metres (Ellington 1984's r̂₂·R): the radius at which the whole area would
    /// give the same translational force, so the lever arm of the lift's moment about
    /// the axis. 0 for a wing of no area.
    pub fn second_moment_radius_m(&self) -> f64 {
        let area = self.area_m2();
        if area <= 0.0 {
            return 0.0;
        }
        let m2: f64 = self
            .blades
            .iter()
            .zip(self.blade_root_radii_m())
            .map(|(b, r0)| {
                let r1 = r0 + b.span_m;
                b.chord_m * (r1.powi(3) - r0.powi(3)) / 3.0
            })
            .sum();
        (m2 / area).sqrt()
    }

    /// Total mass in kg.
    pub fn mass_kg(&self) -> f64 {
        self.blades.iter().map(|b| b.mass_kg).sum()
    }

    /// Radius of each blade's inboard edge from the stroke axis, metres.
    pub fn blade_root_radii_m(&self) -> Vec<f64> {
        let mut r = self.root_offset_m;
        self.blades
            .iter()
            .map(|b| {
                let here = r;
                r += b.span_m;
                here
            })
            .collect()
    }

    /// Parse a wing from JSON and validate it.
    pub fn from_json(text: &str) -> Result<Self> {
        let wing: Wing = serde_json::from_str(text)?;
        wing.validate()?;
        Ok(wing)
    }

    /// Check every field against its documented range. A wing that passes can be
    /// simulated by every engine without producing NaN from its parameters alone.
    pub fn validate(&self) -> Result<()> {
        if self.blades.is_empty() {
            return Err(Error::invalid("blades", "a wing needs at least one blade"));
        }
        if self.blades.len() > MAX_BLADES {
            return Err(Error::invalid(
                "blades",
                format!("{} blades; at most {MAX_BLADES}", self.blades.len()),
            ));
        }
        positive_or_zero(|| "root_offset_m".into(), self.root_offset_m)?;
        // Field names are formatted only for an error: a wing is validated on every
        // expression, and most are valid.
        for (i, b) in self.blades.iter().enumerate() {
            let f = |name: &'static str| move || format!("blades[{i}].{name}");
            positive(f("span_m"), b.span_m)?;
            positive(f("chord_m"), b.chord_m)?;
            positive(f("mass_kg"), b.mass_kg)?;
            if !(b.pitch_axis_chords.is_finite() && (0.0..1.0).contains(&b.pitch_axis_chords)) {
                return Err(Error::invalid(
                    f("pitch_axis_chords")(),
                    format!("{} is outside [0, 1)", b.pitch_axis_chords),
                ));
            }
            for (name, dof) in [("twist", &b.twist), ("bend", &b.bend)] {
                if let Some(s) = dof {
                    positive(
                        || format!("blades[{i}].{name}.stiffness_nm_per_rad"),
                        s.stiffness_nm_per_rad,
                    )?;
                    positive_or_zero(
                        || format!("blades[{i}].{name}.damping_nms_per_rad"),
                        s.damping_nms_per_rad,
                    )?;
                }
            }
        }
        let span = self.span_m();
        if span > MAX_SPAN_M {
            return Err(Error::invalid(
                "blades",
                format!("total span {span:.3} m exceeds {MAX_SPAN_M} m"),
            ));
        }
        Ok(())
    }
}

/// `v` is finite and > 0, or an error naming `field()`.
fn positive(field: impl FnOnce() -> String, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field(),
            format!("{v} must be a finite number > 0"),
        ))
    }
}

/// `v` is finite and >= 0, or an error naming `field()`.
fn positive_or_zero(field: impl FnOnce() -> String, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field(),
            format!("{v} must be a finite number >= 0"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blade() -> Blade {
        Blade {
            span_m: 0.05,
            chord_m: 0.06,
            mass_kg: 0.0005,
            pitch_axis_chords: 0.0,
            twist: Some(Spring {
                stiffness_nm_per_rad: 0.01,
                damping_nms_per_rad: 0.0,
            }),
            bend: None,
        }
    }

    #[test]
    fn json_round_trip_and_rigid_is_null() {
        let w = Wing {
            label: "t".into(),
            root_offset_m: 0.0,
            blades: vec![
                blade(),
                Blade {
                    twist: None,
                    ..blade()
                },
            ],
        };
        let text = serde_json::to_string(&w).expect("serialise");
        let back = Wing::from_json(&text).expect("parse");
        assert_eq!(back, w);
        assert!(text.contains("\"twist\":null"));
    }

    #[test]
    fn invalid_fields_are_named() {
        let mut w = Wing {
            label: String::new(),
            root_offset_m: 0.0,
            blades: vec![blade()],
        };
        w.blades[0].chord_m = -1.0;
        let e = w.validate().expect_err("negative chord").to_string();
        assert!(e.contains("blades[0].chord_m"), "{e}");
        // Names are formatted only on failure, with the blade and the joint in them.
        w.blades[0].chord_m = 0.06;
        w.blades.push(blade());
        w.blades[1].bend = Some(Spring {
            stiffness_nm_per_rad: f64::NAN,
            damping_nms_per_rad: 0.0,
        });
        let e = w.validate().expect_err("NaN bend stiffness").to_string();
        assert!(e.contains("blades[1].bend.stiffness_nm_per_rad"), "{e}");
        w.blades[1].bend = None;
        w.root_offset_m = -0.01;
        let e = w.validate().expect_err("negative offset").to_string();
        assert!(e.contains("root_offset_m"), "{e}");
        w.blades.clear();
        assert!(w.validate().is_err());
        assert!(
            Wing::from_json(
                r#"{"blades":[{"span_m":0.1,"chord_m":0.1,"mass_kg":0.001,"colour":1}]}"#
            )
            .is_err()
        );
    }
}
