//! The pure evaluation API: a wing task gives exactly what `wing::sim::simulate` gives,
//! and every kind of malformed task becomes a failure result instead of a crash.

use eval::task::{Task, WingTask};
use eval::wire::{SimVersionMemo, decode_wing_task, expected_sim_version};
use eval::wire::{encode_figures, evaluate_job as evaluate_task};
use eval::{JsonText, Outcome};
use flapfarm_proto::v1::{self, Job, JobKey, job_result};
use wing::sim::{EngineKind, SimOptions};

fn ev_a() -> wing::Wing {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/wings/ev-a.json"
    ))
    .expect("examples/wings/ev-a.json");
    wing::Wing::from_json(&text).expect("EV-A parses")
}

fn job(task: v1::job::Task) -> Job {
    Job {
        key: Some(JobKey {
            campaign_id: 1,
            generation: 2,
            index: 3,
        }),
        attempt: 4,
        sim_version: String::new(),
        task: Some(task),
    }
}

fn wing_task(w: &wing::Wing, engine: &str, options_json: String) -> v1::job::Task {
    v1::job::Task::Wing(v1::WingTask {
        wing: Some(v1::Wing::from(w)),
        settings: Some(v1::SimSettings {
            engine: engine.into(),
            options_json,
        }),
    })
}

fn failure(j: &Job) -> String {
    let r = evaluate_task(j);
    assert_eq!(r.key, j.key);
    assert_eq!(r.attempt, j.attempt);
    match r.outcome {
        Some(job_result::Outcome::Failure(why)) => why,
        other => panic!("expected a failure, got {other:?}"),
    }
}

#[test]
fn a_wing_task_gives_the_simulators_figures_bit_for_bit() {
    let w = ev_a();
    // Options that are not the defaults, with floats that need all their digits.
    let mut opts = SimOptions {
        warmup_cycles: 2,
        cycles: 3,
        gravity_m_per_s2: 9.806_65,
        ..SimOptions::default()
    };
    opts.dt_s = 1.0 / 1500.0;
    let direct = wing::sim::simulate(EngineKind::Chain, &w, &opts).expect("EV-A simulates");
    let j = job(wing_task(
        &w,
        "chain",
        serde_json::to_string(&opts).expect("serialise"),
    ));
    let r = evaluate_task(&j);
    assert_eq!((r.key, r.attempt), (j.key, 4));
    assert!(r.wall_time_ms > 0.0);
    let Some(job_result::Outcome::Wing(o)) = r.outcome else {
        panic!("not a wing outcome: {:?}", r.outcome);
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(o.mean_lift_n.to_bits(), direct.mean_lift_n.to_bits());
    assert_eq!(
        o.lift_cycle_sd_n.to_bits(),
        direct.lift_cycle_sd_n.to_bits()
    );
    assert_eq!(o.mean_power_w.to_bits(), direct.mean_power_w.to_bits());
    assert_eq!(o.peak_torque_nm.to_bits(), direct.peak_torque_nm.to_bits());
    assert_eq!(o.peak_twist_rad.to_bits(), direct.peak_twist_rad.to_bits());
    assert_eq!(bits(&o.cycle_lift_n), bits(&direct.cycle_lift_n));
    assert_eq!(o.cycle_lift_n.len(), 3);
    assert_eq!(
        o.diagnostics_json,
        JsonText::from(serde_json::to_value(&direct.diagnostics).expect("diagnostics")).as_str()
    );
    // The function an in-process run calls is the same code.
    let Outcome::Wing(same) = eval::evaluate(&Task::Wing(WingTask {
        engine: EngineKind::Chain,
        wing: w.clone(),
        options: opts,
    })) else {
        panic!("EV-A simulates");
    };
    assert_eq!(encode_figures(same), o);
    // And the job's expected version is the campaign's version string.
    assert_eq!(
        expected_sim_version(&j).expect("decodes"),
        format!(
            "{}+{}",
            wing::sim::SIM_VERSION,
            wing::sim::config_hash(EngineKind::Chain, &opts)
        )
    );
    let decoded = match &j.task {
        Some(v1::job::Task::Wing(t)) => decode_wing_task(t).expect("decodes"),
        _ => unreachable!(),
    };
    assert_eq!(decoded.options, opts);
    assert_eq!(decoded.wing, w);
}

/// The leaser's memo gives what `expected_sim_version` gives, for each new setting: a
/// change of options or engine is never answered from the previous job's version.
#[test]
fn the_sim_version_memo_follows_the_settings() {
    let w = ev_a();
    let mut memo = SimVersionMemo::default();
    let opts = SimOptions::default();
    let other = SimOptions {
        cycles: opts.cycles + 1,
        ..opts
    };
    let text = |o: &SimOptions| serde_json::to_string(o).expect("serialise");
    let jobs = [
        job(wing_task(&w, "chain", text(&opts))),
        job(wing_task(&w, "chain", text(&opts))),
        job(wing_task(&w, "chain", text(&other))),
        job(wing_task(&w, "rapier", text(&other))),
        job(wing_task(&w, "chain", text(&opts))),
    ];
    let mut seen = Vec::new();
    for j in &jobs {
        let v = memo.expected(j).expect("decodes");
        assert_eq!(v, expected_sim_version(j).expect("decodes"));
        seen.push(v);
    }
    assert_eq!(seen[0], seen[1]);
    assert_ne!(seen[1], seen[2]);
    assert_ne!(seen[2], seen[3]);
    assert_eq!(seen[4], seen[0]);
    // A test problem passes through.
    let p = job(v1::job::Task::TestProblem(v1::TestProblemTask {
        problem: "zdt1".into(),
        x: vec![0.5; 30],
        panic_below_x0: None,
    }));
    assert_eq!(memo.expected(&p).expect("known"), "test-problem/zdt1");
}

#[test]
fn a_test_problem_task_gives_its_objectives() {
    for p in nsga::TestProblem::ALL {
        let x: Vec<f64> = (0..p.n_vars())
            .map(|i| {
                let (lo, hi) = p.bounds(i);
                lo + (hi - lo) * (i as f64 + 0.5) / p.n_vars() as f64
            })
            .collect();
        let j = job(v1::job::Task::TestProblem(v1::TestProblemTask {
            problem: p.name().to_uppercase(),
            x: x.clone(),
            panic_below_x0: None,
        }));
        let r = evaluate_task(&j);
        let Some(job_result::Outcome::Objectives(o)) = r.outcome else {
            panic!("{}: {:?}", p.name(), r.outcome);
        };
        assert_eq!(o.values, p.objectives(&x));
        assert_eq!(o.values.len(), p.n_objs());
        assert_eq!(
            expected_sim_version(&j).expect("known"),
            format!("test-problem/{}", p.name())
        );
    }
}

#[test]
fn malformed_tasks_are_failures_naming_the_problem() {
    let w = ev_a();
    let ok_opts = serde_json::to_string(&SimOptions::default()).expect("serialise");
    let cases: Vec<(Job, &str)> = vec![
        (
            job(wing_task(&w, "chain", "not json".into())),
            "options_json",
        ),
        (
            job(wing_task(&w, "chain", "{\"warp_factor\": 9}".into())),
            "warp_factor",
        ),
        (
            job(wing_task(&w, "chain", "{\"dt_s\": 1.0}".into())),
            "dt_s",
        ),
        (job(wing_task(&w, "bullet", ok_opts.clone())), "bullet"),
        (
            job(v1::job::Task::Wing(v1::WingTask {
                wing: None,
                settings: None,
            })),
            "wing",
        ),
        (
            job(v1::job::Task::Wing(v1::WingTask {
                wing: Some(v1::Wing::from(&w)),
                settings: None,
            })),
            "settings",
        ),
        (
            {
                let mut bad = v1::Wing::from(&w);
                bad.blades[0].chord_m = f64::NAN;
                job(v1::job::Task::Wing(v1::WingTask {
                    wing: Some(bad),
                    settings: Some(v1::SimSettings {
                        engine: "chain".into(),
                        options_json: ok_opts.clone(),
                    }),
                }))
            },
            "chord",
        ),
        (
            job(v1::job::Task::TestProblem(v1::TestProblemTask {
                problem: "zdt1".into(),
                x: vec![0.5; 29],
                panic_below_x0: None,
            })),
            "30 variables",
        ),
        (
            job(v1::job::Task::TestProblem(v1::TestProblemTask {
                problem: "zdt1".into(),
                x: vec![],
                panic_below_x0: None,
            })),
            "30 variables",
        ),
        (
            job(v1::job::Task::TestProblem(v1::TestProblemTask {
                problem: "zdt1".into(),
                x: {
                    let mut x = vec![0.5; 30];
                    x[4] = f64::INFINITY;
                    x
                },
                panic_below_x0: None,
            })),
            "x[4]",
        ),
        (
            job(v1::job::Task::TestProblem(v1::TestProblemTask {
                problem: "rosenbrock".into(),
                x: vec![0.5; 30],
                panic_below_x0: None,
            })),
            "rosenbrock",
        ),
        (
            Job {
                task: None,
                ..job(v1::job::Task::TestProblem(Default::default()))
            },
            "task",
        ),
    ];
    for (j, hint) in &cases {
        let why = failure(j);
        assert!(
            why.contains(hint),
            "failure {why:?} does not mention {hint:?}"
        );
    }
}

#[test]
fn a_simulator_error_is_a_failure_not_a_crash() {
    // The rapier engine is not implemented yet and says so; whatever it says, the
    // worker must report it as a failure (and must not fall back to another engine).
    let w = ev_a();
    let opts = SimOptions::default();
    let direct = wing::sim::simulate(EngineKind::Rapier, &w, &opts);
    let j = job(wing_task(
        &w,
        "rapier",
        serde_json::to_string(&opts).expect("serialise"),
    ));
    let r = evaluate_task(&j);
    match (direct, r.outcome) {
        (Err(e), Some(job_result::Outcome::Failure(why))) => assert_eq!(why, e.to_string()),
        (Ok(d), Some(job_result::Outcome::Wing(o))) => {
            assert_eq!(o.mean_lift_n.to_bits(), d.mean_lift_n.to_bits());
        }
        (d, o) => panic!("farm and direct disagree: {d:?} vs {o:?}"),
    }
}
