//! The emulated rig: reproducible per seed, distinct per build, labelled emulated, its lift
//! a bounded and explainable distance from the simulator's, and every safety abort
//! (sensor lost, saturated, garbage, force limit, operator abort, limits) stopping the
//! actuator with a clear error.

use bench_agent::Error;
use bench_agent::rig::emulated::{
    EmulatedConfig, EmulatedRig, Faults, RealityKind, RealityModel, SensorModel,
};
use bench_agent::rig::{AbortFlag, MeasurePlan, Rig, RigConfig, RigEvent, RigLimits};
use bench_agent::signal::{ReduceConfig, reduce};
use std::time::{Duration, Instant};
use wing::Wing;
use wing::sim::{EngineKind, SimOptions};

fn wing(name: &str) -> Wing {
    let path = format!(
        "{}/../examples/wings/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    Wing::from_json(&std::fs::read_to_string(&path).expect("example wing")).expect("valid wing")
}

fn fast(seed: u64) -> EmulatedConfig {
    EmulatedConfig {
        seed,
        time_scale: 0.0,
        ..EmulatedConfig::default()
    }
}

fn rig(cfg: EmulatedConfig) -> EmulatedRig {
    EmulatedRig::new(cfg, RigLimits::default()).expect("rig")
}

fn measure(
    rig: &mut EmulatedRig,
    w: &Wing,
    plan: &MeasurePlan,
) -> bench_agent::Result<bench_agent::rig::Recording> {
    rig.measure(w, plan, &AbortFlag::new(), &mut |_| {})
}

fn sim_lift(w: &Wing, plan: &MeasurePlan) -> f64 {
    let opts = SimOptions {
        stroke: plan.stroke,
        ..SimOptions::default()
    };
    wing::sim::simulate(EngineKind::Chain, w, &opts)
        .unwrap()
        .mean_lift_n
}

#[test]
fn results_are_labelled_emulated_and_reproducible_per_seed() {
    let w = wing("cd-b");
    let plan = MeasurePlan {
        build_seed: 42,
        ..MeasurePlan::default()
    };
    let mut a = rig(fast(7));
    let mut b = rig(fast(7));
    let ra = measure(&mut a, &w, &plan).unwrap();
    let rb = measure(&mut b, &w, &plan).unwrap();
    assert!(ra.emulated && a.info().emulated);
    assert_eq!(
        ra, rb,
        "same seed, same build, same run index: identical raw data"
    );
    let m = reduce(&ra, &plan.stroke, &ReduceConfig::default()).unwrap();
    assert!(m.emulated);
    assert_eq!(m.cycles, 5);
    // The layout the reduction relies on.
    assert_eq!(ra.tare_samples, 5000);
    assert_eq!(ra.post_tare_samples, 5000);
    assert_eq!(ra.settle_samples, 6000);
    assert_eq!(ra.len(), 5000 + (9.25 * 2000.0) as usize + 5000);

    // Re-measuring the same build: same wing, new sensor noise.
    let ra2 = measure(&mut a, &w, &plan).unwrap();
    assert_ne!(ra.ft, ra2.ft);
    let m2 = reduce(&ra2, &plan.stroke, &ReduceConfig::default()).unwrap();
    assert!(
        (m.lift_mean_n - m2.lift_mean_n).abs() < 0.02 * m.lift_mean_n.abs() + 2e-4,
        "remeasure of one build: {} vs {}",
        m.lift_mean_n,
        m2.lift_mean_n
    );

    // Another build (another job) or another seed: another wing.
    let other = MeasurePlan {
        build_seed: 43,
        ..plan
    };
    let da = a.reality(&w, &plan).unwrap().draw;
    let db = a.reality(&w, &other).unwrap().draw;
    let dc = rig(fast(8)).reality(&w, &plan).unwrap().draw;
    assert_ne!(da, db);
    assert_ne!(da, dc);
    assert_eq!(da, b.reality(&w, &plan).unwrap().draw);
}

#[test]
fn lift_is_a_bounded_explainable_distance_from_the_simulator() {
    let w = wing("cd-b");
    let plan = MeasurePlan::default();
    let l_s = sim_lift(&w, &plan);
    assert!(l_s > 1e-3, "CD-B lifts in simulation: {l_s}");

    // Every effect off and an ideal sensor: the rig measures the simulator's lift.
    // (The quasi-steady reality, selected explicitly: the default is the physical one,
    // tested in tests/emulated_physics.rs.)
    let none = EmulatedConfig {
        reality: RealityKind::QuasiSteady,
        model: RealityModel::none(),
        sensor: SensorModel::ideal(),
        ..fast(3)
    };
    let rec = measure(&mut rig(none), &w, &plan).unwrap();
    let m = reduce(&rec, &plan.stroke, &ReduceConfig::default()).unwrap();
    assert!(
        (m.lift_mean_n - l_s).abs() < 0.01 * l_s,
        "no effects: {} vs simulated {l_s}",
        m.lift_mean_n
    );

    // Only tip loss and wake capture: L_R = η L_S + wake mean.
    let deterministic = EmulatedConfig {
        reality: RealityKind::QuasiSteady,
        model: RealityModel {
            stiffness_tolerance: 0.0,
            mass_tolerance: 0.0,
            actuator_lag_s: 0.0,
            ..RealityModel::default()
        },
        ..fast(3)
    };
    let r = rig(deterministic.clone());
    let reality = r.reality(&w, &plan).unwrap();
    assert!(reality.tip_loss_factor > 0.7 && reality.tip_loss_factor < 0.99);
    assert!(reality.wake_capture_mean_n > 0.0);
    // With no tolerances and no lag the reality model simulates the commanded wing and
    // stroke (its own time step and cycle count, so within a percent of L_S).
    let l_qs = reality.sim.mean_lift_n;
    assert!(
        (l_qs - l_s).abs() < 0.01 * l_s,
        "reality's L_qs {l_qs} vs L_S {l_s}"
    );
    let expected = reality.tip_loss_factor * l_qs + reality.wake_capture_mean_n;
    assert!((reality.expected_mean_lift_n() - expected).abs() < 1e-12);
    let rec = measure(&mut rig(deterministic), &w, &plan).unwrap();
    let m = reduce(&rec, &plan.stroke, &ReduceConfig::default()).unwrap();
    assert!(
        (m.lift_mean_n - expected).abs() < 0.02 * l_s,
        "tip loss + wake capture: {} vs η L_S + wake = {expected}",
        m.lift_mean_n
    );

    // Everything on (tolerances, lag, noise, bias, drift): matches its own explanation,
    // and stays within a bounded distance of the simulator over many builds.
    for build_seed in 0..6 {
        let plan = MeasurePlan {
            build_seed,
            ..MeasurePlan::default()
        };
        let mut r = rig(EmulatedConfig {
            reality: RealityKind::QuasiSteady,
            ..fast(5)
        });
        let expected = r.reality(&w, &plan).unwrap().expected_mean_lift_n();
        let rec = measure(&mut r, &w, &plan).unwrap();
        let m = reduce(&rec, &plan.stroke, &ReduceConfig::default()).unwrap();
        assert!(
            (m.lift_mean_n - expected).abs() < 0.03 * l_s + 5e-4,
            "build {build_seed}: measured {} vs explained {expected}",
            m.lift_mean_n
        );
        let gap = (m.lift_mean_n - l_s) / l_s;
        assert!(gap.abs() < 0.5, "build {build_seed}: L_R/L_S − 1 = {gap}");
        assert!(m.drive_power_mean_w.unwrap() > 0.0);
    }
}

#[test]
fn a_rigid_plate_lifts_nothing_on_the_emulated_rig_either() {
    let w = wing("cd-a");
    let plan = MeasurePlan::default();
    let rec = measure(&mut rig(fast(2)), &w, &plan).unwrap();
    let m = reduce(&rec, &plan.stroke, &ReduceConfig::default()).unwrap();
    let cd_b = sim_lift(&wing("cd-b"), &plan);
    assert!(
        m.lift_mean_n.abs() < 0.05 * cd_b,
        "CD-A {} N vs CD-B's simulated {cd_b} N",
        m.lift_mean_n
    );
}

fn fault_run(faults: Faults) -> (Error, EmulatedRig, Vec<RigEvent>) {
    let mut r = rig(EmulatedConfig { faults, ..fast(1) });
    let mut events = Vec::new();
    let e = r
        .measure(
            &wing("cd-b"),
            &MeasurePlan::default(),
            &AbortFlag::new(),
            &mut |ev| events.push(ev),
        )
        .unwrap_err();
    assert!(!r.actuator_running(), "actuator stopped after {e}");
    assert!(r.actuator_stops() >= 1, "stop issued after {e}");
    (e, r, events)
}

#[test]
fn sensor_loss_mid_run_aborts_and_stops_the_actuator() {
    let (e, _, events) = fault_run(Faults {
        sensor_drop_after_s: Some(1.0),
        ..Faults::default()
    });
    match e {
        Error::SensorLost {
            at_s, timeout_s, ..
        } => {
            assert!((at_s - 1.1).abs() < 2e-3, "declared at {at_s}");
            assert_eq!(timeout_s, 0.1);
        }
        other => panic!("expected SensorLost, got {other}"),
    }
    assert!(events.contains(&RigEvent::Settling));
    assert!(
        !events.contains(&RigEvent::Stopped),
        "the run never finished"
    );
}

#[test]
fn saturation_garbage_and_force_limit_abort_with_their_reason() {
    let (e, ..) = fault_run(Faults {
        saturate_after_s: Some(0.8),
        ..Faults::default()
    });
    assert!(matches!(e, Error::SensorSaturated { .. }), "{e}");
    assert!(e.to_string().contains("saturated"), "{e}");

    let (e, ..) = fault_run(Faults {
        garbage_after_s: Some(0.8),
        ..Faults::default()
    });
    match &e {
        Error::SensorGarbage { count, .. } => assert_eq!(*count, 20),
        other => panic!("expected SensorGarbage, got {other}"),
    }

    let (e, ..) = fault_run(Faults {
        force_spike_after_s: Some(0.9),
        ..Faults::default()
    });
    match &e {
        Error::ForceLimit { max_n, at_s, .. } => {
            assert_eq!(*max_n, 10.0);
            assert!((at_s - 0.9).abs() < 1e-3);
        }
        other => panic!("expected ForceLimit, got {other}"),
    }
    assert!(e.is_safety_abort());
}

/// How far the run got is read from its own progress, not from a clock: the operator
/// (another thread) aborts when the first measured cycle is reported, and the rig, which
/// polls the flag every 10 ms of rig time, must stop before it reports a second one a
/// stroke period later.
#[test]
fn abort_from_another_thread_stops_a_real_time_run() {
    let mut r = rig(EmulatedConfig {
        time_scale: 1.0,
        ..EmulatedConfig::default()
    });
    let plan = MeasurePlan::default();
    let abort = AbortFlag::new();
    let operator_abort = abort.clone();
    let (events_tx, events_rx) = std::sync::mpsc::channel::<RigEvent>();
    let (aborted_tx, aborted_rx) = std::sync::mpsc::channel::<()>();
    let operator = std::thread::spawn(move || {
        for ev in events_rx {
            if matches!(ev, RigEvent::Cycle { done: 1, .. }) {
                operator_abort.abort();
                let _ = aborted_tx.send(());
                return;
            }
        }
    });
    let mut events = Vec::new();
    let t0 = Instant::now();
    let e = r
        .measure(&wing("cd-b"), &plan, &abort, &mut |ev| {
            events.push(ev);
            let sent = events_tx.send(ev).is_ok();
            if sent && matches!(ev, RigEvent::Cycle { done: 1, .. }) {
                // Hold the rig until the flag is set, so the sample at which the abort
                // takes effect depends on the rig's polling, not on thread scheduling.
                let _ = aborted_rx.recv();
            }
        })
        .unwrap_err();
    let took = t0.elapsed();
    drop(events_tx);
    operator.join().unwrap();
    assert!(matches!(e, Error::Aborted), "{e}");
    assert_eq!(
        events.last(),
        Some(&RigEvent::Cycle {
            done: 1,
            of: plan.cycles
        }),
        "the run stopped within the stroke period in which the abort came: {events:?}"
    );
    assert!(!r.actuator_running());
    // Real time: the first measured cycle ends this much rig time into the run, and
    // the rig paces itself to the wall clock every 10 ms of rig time. A slow machine
    // only makes the run longer.
    let first_cycle_end_s =
        plan.tare_s + f64::from(plan.settle_cycles + 1) * plan.stroke.period_s();
    assert!(
        took >= Duration::from_secs_f64(first_cycle_end_s - 0.01),
        "ran in real time: {took:?} for {first_cycle_end_s} s of rig time"
    );
}

#[test]
fn jobs_beyond_the_limits_are_refused_before_anything_moves() {
    let mut r = rig(fast(1));
    let w = wing("cd-b");
    let too_wide = MeasurePlan::new(
        wing::stroke::Stroke::Sinusoid {
            frequency_hz: 5.0,
            amplitude_rad: 1.5,
            phase_rad: 0.0,
        },
        5,
    );
    let mut events = Vec::new();
    let e = r
        .measure(&w, &too_wide, &AbortFlag::new(), &mut |ev| events.push(ev))
        .unwrap_err();
    match &e {
        Error::Limit { limit, reason } => {
            assert_eq!(*limit, "max_amplitude_rad");
            assert!(reason.contains("1.5000 rad"), "{reason}");
        }
        other => panic!("expected Limit, got {other}"),
    }
    assert!(events.is_empty(), "nothing moved: {events:?}");

    let small = RigLimits {
        max_span_m: 0.1,
        ..RigLimits::default()
    };
    let e = small.check(&w, &MeasurePlan::default()).unwrap_err();
    assert!(e.to_string().contains("max_span_m"), "{e}");
    let e = RigLimits::default()
        .check(&w, &MeasurePlan::new(wing::stroke::Stroke::default(), 2000))
        .unwrap_err();
    assert!(e.to_string().contains("max_cycles"), "{e}");
    let fast_stroke = MeasurePlan::new(
        wing::stroke::Stroke::Sinusoid {
            frequency_hz: 30.0,
            amplitude_rad: 0.5,
            phase_rad: 0.0,
        },
        5,
    );
    let e = RigLimits::default().check(&w, &fast_stroke).unwrap_err();
    assert!(e.to_string().contains("max_frequency_hz"), "{e}");
}

#[test]
fn the_config_parses_from_toml_like_json_and_rejects_unknown_fields() {
    let cfg: RigConfig =
        serde_json::from_str(r#"{"kind":"emulated","seed":9,"time_scale":0}"#).unwrap();
    assert!(cfg.is_emulated());
    let r = bench_agent::rig::open(&cfg).unwrap();
    assert!(r.info().emulated);
    assert!(serde_json::from_str::<RigConfig>(r#"{"kind":"emulated","colour":1}"#).is_err());
    let bad: RigConfig = serde_json::from_str(r#"{"kind":"emulated","sample_rate_hz":5}"#).unwrap();
    let e = bench_agent::rig::open(&bad)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("sample_rate_hz"), "{e}");
}
