//! Wire ↔ domain conversions for the wing types. A missing or invalid field is a
//! [`ConvertError`] naming it; servers turn it into `INVALID_ARGUMENT`.

use thiserror::Error;

use crate::v1;

/// A wire message that cannot become a domain value.
#[derive(Debug, Error)]
pub enum ConvertError {
    /// A required field was absent.
    #[error("missing field {0}")]
    Missing(&'static str),
    /// The domain type rejected a value.
    #[error(transparent)]
    Invalid(#[from] wing::Error),
}

impl From<wing::Spring> for v1::Spring {
    fn from(s: wing::Spring) -> Self {
        v1::Spring {
            stiffness_nm_per_rad: s.stiffness_nm_per_rad,
            damping_nms_per_rad: s.damping_nms_per_rad,
        }
    }
}

impl From<v1::Spring> for wing::Spring {
    fn from(s: v1::Spring) -> Self {
        wing::Spring {
            stiffness_nm_per_rad: s.stiffness_nm_per_rad,
            damping_nms_per_rad: s.damping_nms_per_rad,
        }
    }
}

fn dof_to_wire(d: wing::JointDof) -> Option<v1::JointDof> {
    Some(v1::JointDof {
        spring: d.map(v1::Spring::from),
    })
}

fn dof_from_wire(d: Option<v1::JointDof>) -> wing::JointDof {
    d.and_then(|d| d.spring).map(wing::Spring::from)
}

impl From<&wing::Blade> for v1::Blade {
    fn from(b: &wing::Blade) -> Self {
        v1::Blade {
            span_m: b.span_m,
            chord_m: b.chord_m,
            mass_kg: b.mass_kg,
            pitch_axis_chords: b.pitch_axis_chords,
            twist: dof_to_wire(b.twist),
            bend: dof_to_wire(b.bend),
        }
    }
}

impl From<v1::Blade> for wing::Blade {
    fn from(b: v1::Blade) -> Self {
        wing::Blade {
            span_m: b.span_m,
            chord_m: b.chord_m,
            mass_kg: b.mass_kg,
            pitch_axis_chords: b.pitch_axis_chords,
            twist: dof_from_wire(b.twist),
            bend: dof_from_wire(b.bend),
        }
    }
}

impl From<&wing::Wing> for v1::Wing {
    fn from(w: &wing::Wing) -> Self {
        v1::Wing {
            label: w.label.clone(),
            root_offset_m: w.root_offset_m,
            blades: w.blades.iter().map(v1::Blade::from).collect(),
        }
    }
}

impl TryFrom<v1::Wing> for wing::Wing {
    type Error = ConvertError;

    fn try_from(w: v1::Wing) -> Result<Self, Self::Error> {
        let wing = wing::Wing {
            label: w.label,
            root_offset_m: w.root_offset_m,
            blades: w.blades.into_iter().map(wing::Blade::from).collect(),
        };
        wing.validate()?;
        Ok(wing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wing_round_trips_and_bad_wire_is_refused() {
        let w = wing::Wing {
            label: "x".into(),
            root_offset_m: 0.01,
            blades: vec![wing::Blade {
                span_m: 0.1,
                chord_m: 0.05,
                mass_kg: 0.001,
                pitch_axis_chords: 0.0,
                twist: Some(wing::Spring {
                    stiffness_nm_per_rad: 0.01,
                    damping_nms_per_rad: 1e-5,
                }),
                bend: None,
            }],
        };
        let wire = v1::Wing::from(&w);
        assert_eq!(wing::Wing::try_from(wire.clone()).expect("valid"), w);
        let mut bad = wire;
        bad.blades[0].chord_m = f64::NAN;
        assert!(wing::Wing::try_from(bad).is_err());
    }
}
