//! Wire ↔ domain conversions for the bench and transfer services: the stroke a job asks
//! for ([`v1::StrokeSpec`], degrees on the wire, defaults for unset fields) and the wing
//! crate's [`Stroke`] (radians). Written once here so the bench-agent and the
//! coordinator read a stroke the same way.

use wing::stroke::{DEFAULT_AMPLITUDE_RAD, DEFAULT_FREQUENCY_HZ, DEFAULT_SMOOTHING, Stroke};

use crate::convert::ConvertError;
use crate::v1;

/// The stroke a [`v1::StrokeSpec`] asks for: unset spec = the paper's 5 Hz ±40°
/// sinusoid; within a spec, an unset kind is a sinusoid and a zero frequency or
/// amplitude takes the default. A negative, non-finite or out-of-range value is a
/// [`ConvertError`] naming the field.
pub fn stroke_from_spec(spec: Option<&v1::StrokeSpec>) -> Result<Stroke, ConvertError> {
    let Some(spec) = spec else {
        return Ok(Stroke::default());
    };
    let frequency_hz = match spec.frequency_hz {
        0.0 => DEFAULT_FREQUENCY_HZ,
        f if f.is_finite() && f > 0.0 => f,
        f => {
            return Err(wing::Error::invalid(
                "stroke.frequency_hz",
                format!("{f} must be a finite frequency > 0 Hz (0 = the default 5 Hz)"),
            )
            .into());
        }
    };
    let amplitude_rad = match spec.amplitude_deg {
        0.0 => DEFAULT_AMPLITUDE_RAD,
        a if a.is_finite() && a > 0.0 => a.to_radians(),
        a => {
            return Err(wing::Error::invalid(
                "stroke.amplitude_deg",
                format!("{a} must be a finite amplitude > 0 degrees (0 = the default 40)"),
            )
            .into());
        }
    };
    let kind = v1::StrokeKind::try_from(spec.kind).map_err(|_| {
        wing::Error::invalid(
            "stroke.kind",
            format!(
                "{} is not a StrokeKind (1 = sinusoid, 2 = triangle)",
                spec.kind
            ),
        )
    })?;
    let stroke = match kind {
        v1::StrokeKind::Unspecified | v1::StrokeKind::Sinusoid => Stroke::Sinusoid {
            frequency_hz,
            amplitude_rad,
            phase_rad: 0.0,
        },
        v1::StrokeKind::Triangle => Stroke::Triangle {
            frequency_hz,
            amplitude_rad,
            phase_rad: 0.0,
            smoothing: DEFAULT_SMOOTHING,
        },
    };
    stroke.validate()?;
    Ok(stroke)
}

/// The wire form of a stroke, with every field filled in; `None` for a stroke the rig
/// cannot drive (a constant-rate revolve).
pub fn stroke_to_spec(stroke: &Stroke) -> Option<v1::StrokeSpec> {
    match *stroke {
        Stroke::Sinusoid {
            frequency_hz,
            amplitude_rad,
            ..
        } => Some(v1::StrokeSpec {
            kind: v1::StrokeKind::Sinusoid.into(),
            frequency_hz,
            amplitude_deg: amplitude_rad.to_degrees(),
        }),
        Stroke::Triangle {
            frequency_hz,
            amplitude_rad,
            ..
        } => Some(v1::StrokeSpec {
            kind: v1::StrokeKind::Triangle.into(),
            frequency_hz,
            amplitude_deg: amplitude_rad.to_degrees(),
        }),
        Stroke::Revolve { .. } => None,
    }
}

/// How the rig measures a design simulated with `sim`: the same stroke (so L_R and L_S
/// are comparable) and `cycles`, else the simulated cycles. A revolving stroke cannot be
/// driven by a flapping rig: a [`ConvertError`] naming `problem.sim.stroke`.
pub fn measure_plan(
    sim: &wing::sim::SimOptions,
    cycles: Option<u32>,
) -> Result<(v1::StrokeSpec, u32), ConvertError> {
    let stroke = stroke_to_spec(&sim.stroke).ok_or_else(|| {
        wing::Error::invalid(
            "problem.sim.stroke",
            "the campaign's stroke (a revolve) cannot be driven by a flapping rig",
        )
    })?;
    Ok((stroke, cycles.unwrap_or(sim.cycles)))
}

/// The bench job of design (`generation`, `index`) of `campaign`, by reference (the agent
/// reads its wing, C_MS and L_S from the coordinator's store), measured as `plan` says
/// ([`measure_plan`]), under its [`client_key`]: however many submitters pick it, and
/// however often, the agent builds it once. An empty `label` takes the agent's default.
pub fn campaign_job(
    campaign: i64,
    generation: u32,
    index: u32,
    label: &str,
    plan: (v1::StrokeSpec, u32),
) -> v1::SubmitJobRequest {
    v1::SubmitJobRequest {
        design: Some(v1::submit_job_request::Design::Campaign(
            v1::CampaignDesign {
                campaign_id: campaign,
                generation,
                index,
            },
        )),
        sim_lift_n: None,
        label: label.to_string(),
        stroke: Some(plan.0),
        cycles: plan.1,
        client_key: client_key(campaign, generation, index),
    }
}

/// The bench job's idempotency key of an evolved design (every submitter uses it, so a
/// design is built once however many times it is picked): `campaign-C/gG/iI`, stable per (campaign,
/// generation, index).
pub fn client_key(campaign: i64, generation: u32, index: u32) -> String {
    format!("campaign-{campaign}/g{generation}/i{index}")
}

/// The client key of a hand design: `campaign-C/hand/LABEL/HASH`, stable per (campaign,
/// label, wing JSON).
pub fn hand_client_key(campaign: i64, label: &str, wing_json: &str) -> String {
    // FNV-1a 64 of the wing JSON: a changed wing is a new job.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in wing_json.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("campaign-{campaign}/hand/{label}/{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unset_spec_and_zero_fields_are_the_paper_stroke() {
        assert_eq!(stroke_from_spec(None).expect("default"), Stroke::default());
        let zero = v1::StrokeSpec::default();
        assert_eq!(
            stroke_from_spec(Some(&zero)).expect("zero"),
            Stroke::default()
        );
    }

    #[test]
    fn degrees_become_radians_and_round_trip() {
        let spec = v1::StrokeSpec {
            kind: v1::StrokeKind::Triangle.into(),
            frequency_hz: 4.0,
            amplitude_deg: 30.0,
        };
        let s = stroke_from_spec(Some(&spec)).expect("valid");
        match s {
            Stroke::Triangle {
                frequency_hz,
                amplitude_rad,
                ..
            } => {
                assert_eq!(frequency_hz, 4.0);
                assert!((amplitude_rad - 30f64.to_radians()).abs() < 1e-15);
            }
            other => panic!("expected a triangle, got {other:?}"),
        }
        let back = stroke_to_spec(&s).expect("drivable");
        assert_eq!(back.kind, spec.kind);
        assert!((back.amplitude_deg - 30.0).abs() < 1e-12);
    }

    #[test]
    fn a_campaign_job_is_keyed_by_its_design_and_measured_on_its_stroke() {
        let sim = wing::sim::SimOptions::default();
        let plan = measure_plan(&sim, None).expect("a sinusoid is drivable");
        assert_eq!(plan.1, sim.cycles);
        let job = campaign_job(3, 12, 4, "", plan);
        assert_eq!(job.client_key, "campaign-3/g12/i4");
        assert_eq!(job.cycles, sim.cycles);
        assert!(matches!(
            job.design,
            Some(v1::submit_job_request::Design::Campaign(
                v1::CampaignDesign {
                    campaign_id: 3,
                    generation: 12,
                    index: 4
                }
            ))
        ));
        assert_eq!(measure_plan(&sim, Some(9)).expect("drivable").1, 9);
        let revolve = wing::sim::SimOptions {
            stroke: Stroke::Revolve {
                rate_rad_per_s: 1.0,
            },
            ..sim
        };
        let e = measure_plan(&revolve, None)
            .expect_err("a revolve")
            .to_string();
        assert!(e.contains("problem.sim.stroke"), "{e}");
    }

    #[test]
    fn bad_fields_are_named() {
        for (spec, field) in [
            (
                v1::StrokeSpec {
                    frequency_hz: -1.0,
                    ..Default::default()
                },
                "stroke.frequency_hz",
            ),
            (
                v1::StrokeSpec {
                    amplitude_deg: f64::NAN,
                    ..Default::default()
                },
                "stroke.amplitude_deg",
            ),
            (
                v1::StrokeSpec {
                    kind: 17,
                    ..Default::default()
                },
                "stroke.kind",
            ),
            (
                v1::StrokeSpec {
                    amplitude_deg: 400.0,
                    ..Default::default()
                },
                "stroke.amplitude_rad",
            ),
        ] {
            let e = stroke_from_spec(Some(&spec))
                .expect_err("invalid")
                .to_string();
            assert!(e.contains(field), "{e:?} should name {field}");
        }
    }
}
