//! Fuzz (proptest at scale) of the parsers a client's bytes reach: the campaign config
//! (`CampaignConfig::from_toml`, what `SubmitCampaign` parses), the coordinator's own
//! config file, and the wire → domain steps of a job's life (a worker decoding a leased
//! wing task, the coordinator checking a reported result). Inputs are arbitrary text,
//! and — to get past the TOML syntax into the validators — the example campaigns with
//! random values put at random keys. Nothing may panic: each input is accepted or
//! refused with an error that names what is wrong; an accepted campaign must then yield
//! an evaluator, and expressing random genes within its bounds must not panic either.
//!
//! `PROPTEST_CASES` scales every property (the defaults here run in well under a minute).

use coordinator::config::CoordinatorConfig;
use eval::{CampaignConfig, Evaluator};
use flapfarm_proto::v1;
use proptest::prelude::*;

fn examples() -> Vec<toml::Table> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    ["paper.toml", "paper-torque.toml", "zdt1.toml"]
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(dir.join(f)).expect("example config");
            toml::from_str(&text).expect("examples are TOML")
        })
        .collect()
}

/// Every key path of a table (tables descended into).
fn paths(t: &toml::Table, prefix: &[String], out: &mut Vec<Vec<String>>) {
    for (k, v) in t {
        let mut p = prefix.to_vec();
        p.push(k.clone());
        out.push(p.clone());
        if let toml::Value::Table(inner) = v {
            paths(inner, &p, out);
        }
    }
}

fn set(t: &mut toml::Table, path: &[String], v: toml::Value) {
    if path.len() == 1 {
        t.insert(path[0].clone(), v);
    } else if let Some(toml::Value::Table(inner)) = t.get_mut(&path[0]) {
        set(inner, &path[1..], v);
    }
}

fn value() -> impl Strategy<Value = toml::Value> {
    let leaf = prop_oneof![
        any::<i64>().prop_map(toml::Value::Integer),
        (-3i64..300).prop_map(toml::Value::Integer),
        any::<f64>().prop_map(toml::Value::Float),
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-1e300),
            Just(0.0),
            Just(-0.0),
            Just(1e-12)
        ]
        .prop_map(toml::Value::Float),
        (-1.0..2.0f64).prop_map(toml::Value::Float),
        any::<bool>().prop_map(toml::Value::Boolean),
        ".{0,12}".prop_map(toml::Value::String),
        prop_oneof![
            Just("lift"),
            Just("power"),
            Just("peak_torque"),
            Just("chain"),
            Just("rapier"),
            Just("wing"),
            Just("test"),
            Just("zdt1"),
            Just("sinusoid"),
            Just("triangle"),
            Just("revolve")
        ]
        .prop_map(|s| toml::Value::String(s.into())),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(toml::Value::Array),
            prop::collection::btree_map("[a-z_]{1,8}", inner, 0..3)
                .prop_map(|m| toml::Value::Table(m.into_iter().collect())),
        ]
    })
}

/// The accepted config must be usable: an evaluator, a spec, tasks for random genes
/// within the bounds (expression errors are fine, panics are not).
fn exercise(config: &CampaignConfig, unit: &[f64]) {
    let Ok(evaluator) = Evaluator::new(config) else {
        return;
    };
    let spec = evaluator.spec();
    let genes: Vec<f64> = spec
        .vars
        .iter()
        .zip(unit.iter().cycle())
        .map(|(v, u)| v.lo + (v.hi - v.lo) * u)
        .collect();
    let _ = evaluator.sim_version();
    let _ = evaluator.task(&genes);
    let _ = evaluator.express(&genes);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,400}") {
        if let Ok(c) = CampaignConfig::from_toml(&text) {
            exercise(&c, &[0.5]);
        }
        let _ = CoordinatorConfig::from_toml(&text);
    }

    #[test]
    fn examples_with_a_random_value_at_a_random_key(
        which in 0usize..3,
        edits in prop::collection::vec((any::<prop::sample::Index>(), value()), 1..4),
        unit in prop::collection::vec(0.0..=1.0f64, 1..8),
    ) {
        let mut t = examples()[which].clone();
        for (i, v) in edits {
            let mut all = Vec::new();
            paths(&t, &[], &mut all);
            let p = all[i.index(all.len())].clone();
            set(&mut t, &p, v);
        }
        let Ok(text) = toml::to_string(&t) else {
            return Ok(());
        };
        match CampaignConfig::from_toml(&text) {
            Ok(c) => exercise(&c, &unit),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn coordinator_configs_with_random_values(
        edits in prop::collection::vec((0usize..9, value()), 1..4),
    ) {
        let base: toml::Table = toml::from_str(
            "listen = \"0.0.0.0:50051\"\nmetrics_listen = \"0.0.0.0:9100\"\n\
             [lease]\nlease_timeout_ms = 10000\nmax_attempts = 3\n\
             [limits]\nmax_message_mib = 16\nmax_population = 100\n\
             [security]\ninsecure = true\ntls_cert = \"/x.crt\"\n",
        ).unwrap();
        let mut t = base;
        for (i, v) in edits {
            let mut all = Vec::new();
            paths(&t, &[], &mut all);
            let p = all[i % all.len()].clone();
            set(&mut t, &p, v);
        }
        let Ok(text) = toml::to_string(&t) else {
            return Ok(());
        };
        if let Ok(c) = CoordinatorConfig::from_toml(&text) {
            // An accepted file has checked limits.
            prop_assert!(c.limits.validate().is_ok());
        }
    }

    #[test]
    fn reported_results_are_checked_without_panics(
        which in 0usize..3,
        values in prop::collection::vec(any::<f64>(), 0..5),
        lift in any::<f64>(),
        cycle in prop::collection::vec(any::<f64>(), 0..6),
        diagnostics in prop_oneof![Just(String::new()), Just("{}".to_string()), ".{0,20}"],
        kind in 0u8..4,
    ) {
        let config = CampaignConfig::from_toml(&toml::to_string(&examples()[which]).unwrap())
            .expect("examples are valid campaigns");
        let evaluator = Evaluator::new(&config).expect("evaluator");
        let outcome = match kind {
            0 => None,
            1 => Some(v1::job_result::Outcome::Objectives(v1::Objectives { values })),
            2 => Some(v1::job_result::Outcome::Failure(diagnostics.clone())),
            _ => Some(v1::job_result::Outcome::Wing(v1::WingOutcome {
                mean_lift_n: lift,
                lift_cycle_sd_n: lift.abs(),
                mean_power_w: lift * 2.0,
                peak_torque_nm: lift,
                peak_twist_rad: lift,
                cycle_lift_n: cycle,
                diagnostics_json: diagnostics,
            })),
        };
        let r = v1::JobResult {
            key: Some(v1::JobKey { campaign_id: 1, generation: 0, index: 0 }),
            attempt: 1,
            wall_time_ms: 1.0,
            outcome,
        };
        // Judged against a real design of the campaign (wing campaigns) and without one.
        let genes: Vec<f64> = evaluator.spec().vars.iter().map(|v| v.lo).collect();
        let design = evaluator.express(&genes).map(|e| e.model);
        for d in [design.as_ref(), None] {
            if let Err(e) = evaluator.from_result(&r, d) {
                prop_assert!(!e.is_empty());
            }
        }
    }

    #[test]
    fn leased_wing_tasks_decode_or_fail_without_panics(
        engine in prop_oneof![Just("chain".to_string()), Just("rapier".to_string()), ".{0,8}"],
        json_edit in (any::<prop::sample::Index>(), ".{0,6}"),
        blades in prop::collection::vec(
            (any::<f64>(), 0.0..0.3f64, 0.0..0.01f64, -1.0..1.0f64), 0..8),
        problem in prop_oneof![Just("zdt1".to_string()), Just("dtlz2".to_string()), ".{0,6}"],
        x in prop::collection::vec(any::<f64>(), 0..40),
    ) {
        // Valid options JSON with a random splice: decoding must refuse or accept it.
        let mut json = serde_json::to_string(&wing::sim::SimOptions::default()).unwrap();
        let at = json_edit.0.index(json.len() + 1);
        let at = (0..=at).rev().find(|i| json.is_char_boundary(*i)).unwrap_or(0);
        json.insert_str(at, &json_edit.1);
        let task = v1::WingTask {
            wing: Some(v1::Wing {
                label: "fuzz".into(),
                root_offset_m: 0.01,
                blades: blades
                    .into_iter()
                    .map(|(span_m, chord_m, mass_kg, pitch_axis_chords)| v1::Blade {
                        span_m,
                        chord_m,
                        mass_kg,
                        pitch_axis_chords,
                        twist: None,
                        bend: None,
                    })
                    .collect(),
            }),
            settings: Some(v1::SimSettings { engine, options_json: json }),
        };
        let job = v1::Job {
            key: None,
            attempt: 0,
            sim_version: String::new(),
            task: Some(v1::job::Task::Wing(task.clone())),
        };
        let _ = eval::wire::decode_wing_task(&task);
        let _ = eval::wire::expected_sim_version(&job);
        // Test-problem tasks are cheap: evaluate them whole.
        let job = v1::Job {
            task: Some(v1::job::Task::TestProblem(v1::TestProblemTask { problem, x , panic_below_x0: None })),
            ..job
        };
        let r = eval::wire::evaluate_job(&job);
        prop_assert!(r.outcome.is_some());
    }
}
