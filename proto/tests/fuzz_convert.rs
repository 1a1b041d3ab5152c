//! Fuzz (proptest at scale) of the wire → domain conversions: arbitrary `v1::Wing`
//! messages — any floats (NaN, infinities, negatives, huge), any blade count, missing
//! springs — and arbitrary or mutated protobuf bytes decoded as every message a server
//! or worker receives. Nothing may panic; a conversion either fails with a message or
//! yields a wing that survives the round trip unchanged.
//!
//! `PROPTEST_CASES` scales every property (default here: 3000 each, well under a minute).

use flapfarm_proto::v1;
use proptest::prelude::*;
use prost::Message;

fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 0.0..0.6f64,
        2 => -1.0..1.0f64,
        1 => any::<f64>(),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(-0.0),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(f64::MAX),
    ]
}

fn dof() -> impl Strategy<Value = Option<v1::JointDof>> {
    prop_oneof![
        Just(None),
        Just(Some(v1::JointDof { spring: None })),
        (float(), float()).prop_map(|(k, c)| Some(v1::JointDof {
            spring: Some(v1::Spring {
                stiffness_nm_per_rad: k,
                damping_nms_per_rad: c,
            }),
        })),
    ]
}

fn blade() -> impl Strategy<Value = v1::Blade> {
    (float(), float(), float(), float(), dof(), dof()).prop_map(
        |(span_m, chord_m, mass_kg, pitch_axis_chords, twist, bend)| v1::Blade {
            span_m,
            chord_m,
            mass_kg,
            pitch_axis_chords,
            twist,
            bend,
        },
    )
}

fn wing() -> impl Strategy<Value = v1::Wing> {
    (".{0,40}", float(), prop::collection::vec(blade(), 0..12)).prop_map(
        |(label, root_offset_m, blades)| v1::Wing {
            label,
            root_offset_m,
            blades,
        },
    )
}

fn wing_job(w: v1::Wing, engine: String, options_json: String) -> v1::Job {
    v1::Job {
        key: Some(v1::JobKey {
            campaign_id: 1,
            generation: 0,
            index: 0,
        }),
        attempt: 1,
        sim_version: String::new(),
        task: Some(v1::job::Task::Wing(v1::WingTask {
            wing: Some(w),
            settings: Some(v1::SimSettings {
                engine,
                options_json,
            }),
        })),
    }
}

/// Decode `bytes` as every message a flapfarm process receives and convert what can be.
fn decode_everything(bytes: &[u8]) {
    if let Ok(job) = v1::Job::decode(bytes)
        && let Some(v1::job::Task::Wing(t)) = job.task
        && let Some(w) = t.wing
    {
        let _ = wing::Wing::try_from(w);
    }
    if let Ok(w) = v1::Wing::decode(bytes) {
        let _ = wing::Wing::try_from(w);
    }
    if let Ok(lease) = v1::LeaseResponse::decode(bytes) {
        for j in lease.jobs {
            if let Some(v1::job::Task::Wing(t)) = j.task
                && let Some(w) = t.wing
            {
                let _ = wing::Wing::try_from(w);
            }
        }
    }
    let _ = v1::ReportRequest::decode(bytes);
    let _ = v1::RegisterRequest::decode(bytes);
    let _ = v1::HeartbeatRequest::decode(bytes);
    let _ = v1::SubmitCampaignRequest::decode(bytes);
    let _ = v1::QueryRequest::decode(bytes);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn any_wire_wing_converts_or_is_refused_and_valid_ones_round_trip(w in wing()) {
        match wing::Wing::try_from(w) {
            Ok(domain) => {
                let back = wing::Wing::try_from(v1::Wing::from(&domain));
                prop_assert_eq!(back.expect("a valid wing stays valid"), domain);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        decode_everything(&bytes);
    }

    #[test]
    fn mutated_real_messages_never_panic(
        w in wing(),
        engine in prop_oneof![Just("chain".to_string()), Just("rapier".to_string()), ".{0,8}"],
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = wing_job(w, engine, "{}".into()).encode_to_vec();
        for (i, b) in edits {
            if !bytes.is_empty() {
                let at = i.index(bytes.len());
                bytes[at] = b;
            }
        }
        let keep = if bytes.is_empty() { 0 } else { cut.index(bytes.len() + 1) };
        decode_everything(&bytes[..keep]);
        decode_everything(&bytes);
    }
}
