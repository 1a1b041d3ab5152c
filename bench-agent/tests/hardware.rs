//! The hardware rig end to end through the real drivers: the serial controller driver on
//! a pty to the firmware emulator, the Net F/T driver on loopback UDP to the box
//! emulator, whose load follows the emulated actuator's stroke rate. A measurement
//! through `open_with_limits` and `signal::reduce` recovers the known lift; a sensor lost
//! mid-run and a controller fault mid-run abort with their reason and leave the actuator
//! stopped.

use std::time::Duration;

use bench_agent::Error;
use bench_agent::rig::daq::DaqConfig;
use bench_agent::rig::daq::emulator::DaqEmulator;
use bench_agent::rig::hardware::{HardwareConfig, HardwareRig, SensorConfig};
use bench_agent::rig::netft::NetFtConfig;
use bench_agent::rig::netft::emulator::{NetFtEmulator, StreamFaults};
use bench_agent::rig::safety::GuardConfig;
use bench_agent::rig::serial::SerialConfig;
use bench_agent::rig::serial::emulator::{EmulatorConfig, FirmwareEmulator};
use bench_agent::rig::serial::frame::encode_frame;
use bench_agent::rig::serial::message::{ControllerState, FaultCode, Message};
use bench_agent::rig::{
    AbortFlag, MeasurePlan, Rig, RigConfig, RigEvent, RigLimits, open_with_limits,
};
use bench_agent::signal::{ReduceConfig, reduce};
use wing::Wing;
use wing::stroke::Stroke;

/// Lift coefficient of the synthetic load: Fz = bias + K φ̇², N per (rad/s)².
const K: f64 = 2e-4;
const BIAS_N: f64 = 0.05;
const CPF: f64 = 1e6;
const CPT: f64 = 1e6;

fn wing() -> Wing {
    let path = format!("{}/../examples/wings/cd-b.json", env!("CARGO_MANIFEST_DIR"));
    Wing::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

struct Bench {
    fw: FirmwareEmulator,
    _box: NetFtEmulator,
    cfg: RigConfig,
}

fn bench(faults: StreamFaults) -> Bench {
    let fw = FirmwareEmulator::spawn(EmulatorConfig::default()).unwrap();
    let probe = fw.probe();
    let load = Box::new(move |_t: f64| {
        let r = probe.state().commanded_rate_rad_per_s;
        [0.01, -0.02, BIAS_N + K * r * r, 1e-3, 0.0, 2e-3]
    });
    let bx = NetFtEmulator::spawn(1000.0, CPF, CPT, faults, load).unwrap();
    let cfg = RigConfig::Hardware(HardwareConfig {
        controller: SerialConfig {
            timeout_ms: 3000,
            ..SerialConfig::new(fw.port().to_str().unwrap())
        },
        sensor: SensorConfig::NetFt(NetFtConfig {
            addr: bx.addr().to_string(),
            counts_per_force: CPF,
            counts_per_torque: CPT,
            sample_rate_hz: 1000.0,
        }),
        // A shared, loaded test machine: allow scheduling hiccups.
        guard: GuardConfig {
            timeout_s: 0.5,
            ..GuardConfig::default()
        },
    });
    Bench { fw, _box: bx, cfg }
}

fn plan() -> MeasurePlan {
    MeasurePlan {
        stroke: Stroke::default(), // 5 Hz, ±40°
        cycles: 3,
        settle_cycles: 1,
        tare_s: 0.2,
        build_seed: 0,
    }
}

#[test]
fn a_measurement_through_the_real_drivers_recovers_the_known_lift() {
    let b = bench(StreamFaults::default());
    let mut rig = open_with_limits(&b.cfg, RigLimits::default()).unwrap();
    let info = rig.info();
    assert!(!info.emulated, "the hardware rig is real: {}", info.name);
    assert_eq!(info.sample_rate_hz, 1000.0);
    let mut events = Vec::new();
    let p = plan();
    let rec = rig
        .measure(&wing(), &p, &AbortFlag::new(), &mut |e| events.push(e))
        .unwrap();
    assert!(!rec.emulated);
    assert_eq!(rec.tare_samples, 200);
    assert_eq!(rec.post_tare_samples, 200);
    assert_eq!(rec.len(), 200 + (5.25 * 200.0) as usize + 200);
    assert_eq!(events.first(), Some(&RigEvent::Taring));
    assert!(
        events.contains(&RigEvent::Cycle { done: 3, of: 3 }),
        "{events:?}"
    );
    assert!(events.contains(&RigEvent::Stopped));

    let m = reduce(&rec, &p.stroke, &ReduceConfig::default()).unwrap();
    // Known answer: mean of K (Aω cos ωt)² over whole cycles = K (Aω)² / 2.
    let want = known_lift_n();
    let a = 40f64.to_radians();
    assert_eq!(m.cycles, 3);
    assert!(
        (m.lift_mean_n - want).abs() < LIFT_TOLERANCE * want,
        "lift {} N, known {want} N",
        m.lift_mean_n
    );
    assert!(
        (m.bias_ft[2] - BIAS_N).abs() < 2.0 / CPF,
        "tare found the bias"
    );
    assert!((m.frequency_hz - 5.0).abs() < 0.1, "{}", m.frequency_hz);
    assert!(
        (m.stroke_amplitude_rad - a).abs() < 0.02,
        "measured amplitude {} vs {a}",
        m.stroke_amplitude_rad
    );
    let s = b.fw.state();
    assert_eq!(s.state, ControllerState::Idle, "stopped after the run");
    assert_eq!(s.watchdog_trips, 0);
    assert_eq!(s.rx_bad.total(), 0);
}

#[test]
fn a_sensor_lost_mid_run_aborts_and_stops_the_actuator() {
    let b = bench(StreamFaults {
        silent_after_s: Some(0.5),
        ..StreamFaults::default()
    });
    let mut rig = open_with_limits(&b.cfg, RigLimits::default()).unwrap();
    let e = rig
        .measure(&wing(), &plan(), &AbortFlag::new(), &mut |_| {})
        .unwrap_err();
    assert!(matches!(e, Error::SensorLost { .. }), "{e}");
    let s = b.fw.state();
    assert!(!s.actuator_powered(), "actuator stopped: {:?}", s.state);
    assert!(s.stops >= 2, "STOP before the run and after the abort");
}

#[test]
fn a_jump_in_the_sensor_sequence_beyond_the_timeout_aborts() {
    let b = bench(StreamFaults {
        seq_jump: Some((0.4, 2000)), // 2 s of samples "lost" at once; timeout 0.5 s
        ..StreamFaults::default()
    });
    let mut rig = open_with_limits(&b.cfg, RigLimits::default()).unwrap();
    let e = rig
        .measure(&wing(), &plan(), &AbortFlag::new(), &mut |_| {})
        .unwrap_err();
    assert!(
        matches!(e, Error::SensorLost { silent_s, .. } if silent_s > 1.9),
        "{e}"
    );
    assert!(!b.fw.state().actuator_powered());
}

#[test]
fn a_controller_fault_mid_run_aborts_with_its_reason() {
    let b = bench(StreamFaults::default());
    let mut rig = open_with_limits(&b.cfg, RigLimits::default()).unwrap();
    let probe = b.fw.probe();
    std::thread::scope(|s| {
        s.spawn(|| {
            // Once the stroke runs, the firmware reports a drive fault.
            while probe.state().state != ControllerState::Running {
                std::thread::sleep(Duration::from_millis(5));
            }
            b.fw.inject(&encode_frame(
                &Message::Fault {
                    code: FaultCode::Drive,
                }
                .encode(200),
            ))
            .unwrap();
        });
        let e = rig
            .measure(&wing(), &plan(), &AbortFlag::new(), &mut |_| {})
            .unwrap_err();
        assert!(matches!(e, Error::Controller(_)), "{e}");
        assert!(e.to_string().contains("over-current"), "{e}");
    });
    assert!(!b.fw.state().actuator_powered());
}

#[test]
fn a_job_beyond_the_limits_never_moves_the_actuator() {
    let b = bench(StreamFaults::default());
    let mut rig = open_with_limits(&b.cfg, RigLimits::default()).unwrap();
    let p = MeasurePlan {
        stroke: Stroke::Sinusoid {
            frequency_hz: 5.0,
            amplitude_rad: 1.5,
            phase_rad: 0.0,
        },
        ..plan()
    };
    let e = rig
        .measure(&wing(), &p, &AbortFlag::new(), &mut |_| {})
        .unwrap_err();
    assert!(
        matches!(
            e,
            Error::Limit {
                limit: "max_amplitude_rad",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        b.fw.state().waveform.is_none(),
        "nothing was sent to the firmware"
    );
}

#[test]
fn an_absent_controller_is_a_clear_error() {
    let cfg = RigConfig::Hardware(HardwareConfig {
        controller: SerialConfig::new("/nonexistent/ttyACM0"),
        sensor: SensorConfig::NetFt(NetFtConfig {
            addr: "127.0.0.1:9".into(),
            counts_per_force: CPF,
            counts_per_torque: CPT,
            sample_rate_hz: 1000.0,
        }),
        guard: GuardConfig::default(),
    });
    let Err(e) = open_with_limits(&cfg, RigLimits::default()) else {
        panic!("a rig opened on a device that does not exist");
    };
    assert!(e.to_string().contains("/nonexistent/ttyACM0"), "{e}");
}

/// Relative tolerance on a recovered lift. The emulators couple the sensor's load to
/// the firmware's *current* commanded rate, on two threads with their own clocks: when
/// a loaded machine stalls the sensor thread, it catches up with a burst of samples that
/// all carry the rate of the moment it woke (seen: 5 % low on a 2-core CI host running
/// clippy beside the tests). These tests held 3 % on every unstalled run; a units or
/// calibration mistake is a factor, far outside either.
const LIFT_TOLERANCE: f64 = 0.08;

/// The known lift of [`K`] for the default stroke, N.
fn known_lift_n() -> f64 {
    let (a, w) = (40f64.to_radians(), 2.0 * std::f64::consts::PI * 5.0);
    K * (a * w).powi(2) / 2.0
}

#[test]
fn lost_sensor_packets_are_bridged_counted_and_the_lift_still_recovered() {
    let b = bench(StreamFaults {
        drop_every: Some(50),
        ..StreamFaults::default()
    });
    let RigConfig::Hardware(hw) = &b.cfg else {
        unreachable!()
    };
    let mut rig = HardwareRig::open(hw, RigLimits::default()).unwrap();
    let p = plan();
    let rec = rig
        .measure(&wing(), &p, &AbortFlag::new(), &mut |_| {})
        .unwrap();
    assert!(
        rig.last_run_lost_samples() >= 20,
        "one record in 50 of ~1450 lost: {}",
        rig.last_run_lost_samples()
    );
    let m = reduce(&rec, &p.stroke, &ReduceConfig::default()).unwrap();
    let want = known_lift_n();
    assert!(
        (m.lift_mean_n - want).abs() < LIFT_TOLERANCE * want,
        "{} vs {want}",
        m.lift_mean_n
    );
}

#[test]
fn the_hardware_rig_with_a_daq_sensor_recovers_the_known_lift() {
    // A diagonal calibration, 2 N/V on forces, 0.1 N·m/V on torques (N-mm in the file).
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("FT00001.cal");
    let mut rows = String::new();
    for (r, name) in ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"].iter().enumerate() {
        let g = if r < 3 { 2.0 } else { 100.0 };
        let vals: Vec<String> = (0..6)
            .map(|c| if c == r { format!("{g}") } else { "0".into() })
            .collect();
        rows.push_str(&format!(
            "<UserAxis Name=\"{name}\" values=\"{}\"/>\n",
            vals.join(" ")
        ));
    }
    std::fs::write(
        &cal,
        format!(
            "<FTSensor Serial=\"FT00001\"><Calibration ForceUnits=\"N\" TorqueUnits=\"N-mm\">\n{rows}</Calibration></FTSensor>"
        ),
    )
    .unwrap();
    let fw = FirmwareEmulator::spawn(EmulatorConfig::default()).unwrap();
    let probe = fw.probe();
    // Gauge volts for the load Fz = BIAS + K φ̇²: v = F / 2 on the force gauges.
    let daq = DaqEmulator::spawn(
        2000.0,
        StreamFaults::default(),
        Box::new(move |_| {
            let r = probe.state().commanded_rate_rad_per_s;
            [0.0, 0.0, (BIAS_N + K * r * r) / 2.0, 0.0, 0.0, 0.0]
        }),
    )
    .unwrap();
    let cfg = RigConfig::Hardware(HardwareConfig {
        controller: SerialConfig::new(fw.port().to_str().unwrap()),
        sensor: SensorConfig::Daq(DaqConfig {
            addr: daq.addr().to_string(),
            calibration_path: cal,
            sample_rate_hz: 2000.0,
            gauge_range_v: 10.0,
        }),
        guard: GuardConfig {
            timeout_s: 0.5,
            ..GuardConfig::default()
        },
    });
    let mut rig = open_with_limits(&cfg, RigLimits::default()).unwrap();
    assert!(rig.info().name.contains("FT00001"), "{}", rig.info().name);
    let p = plan();
    let rec = rig
        .measure(&wing(), &p, &AbortFlag::new(), &mut |_| {})
        .unwrap();
    assert_eq!(rec.sample_rate_hz, 2000.0);
    let m = reduce(&rec, &p.stroke, &ReduceConfig::default()).unwrap();
    let want = known_lift_n();
    assert!(
        (m.lift_mean_n - want).abs() < LIFT_TOLERANCE * want,
        "{} vs {want}",
        m.lift_mean_n
    );
    assert!(
        (m.bias_ft[2] - BIAS_N).abs() < 1e-6,
        "bias {}",
        m.bias_ft[2]
    );
    assert!(!fw.state().actuator_powered());
}
