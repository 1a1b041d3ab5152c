//! The serial rig-controller protocol against the firmware emulator on a pseudo-terminal:
//! a round trip through the real driver, malformed frames in both directions rejected
//! and counted without a crash, and the firmware watchdog stopping the actuator when the
//! agent stops heartbeating.

use std::fs::File;
use std::io::{Read, Write};
use std::time::{Duration, Instant};

use bench_agent::Error;
use bench_agent::rig::serial::emulator::{EmulatorConfig, FirmwareEmulator};
use bench_agent::rig::serial::frame::{Decoder, cobs_encode, crc16, encode_frame};
use bench_agent::rig::serial::message::{ControllerState, FaultCode, Message, Waveform};
use bench_agent::rig::serial::port::open_raw;
use bench_agent::rig::serial::{Controller, ControllerEvent, SerialConfig};
use wing::stroke::Stroke;

fn emulator() -> FirmwareEmulator {
    FirmwareEmulator::spawn(EmulatorConfig::default()).expect("firmware emulator on a pty")
}

fn config(emu: &FirmwareEmulator) -> SerialConfig {
    SerialConfig {
        // A loaded, shared test machine: be patient for ACKs (nothing here is timed).
        timeout_ms: 3000,
        ..SerialConfig::new(emu.port().to_str().expect("utf-8 pty path"))
    }
}

/// Poll until `cond` holds on the emulator's state (bounded, so a broken emulator fails
/// the test instead of hanging it; no timing is asserted).
fn wait_until(
    emu: &FirmwareEmulator,
    what: &str,
    cond: impl Fn(&bench_agent::rig::serial::emulator::EmulatorState) -> bool,
) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !cond(&emu.state()) {
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {:?}",
            emu.state()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn round_trip_waveform_arm_start_stream_stop() {
    let emu = emulator();
    let mut c = Controller::open(&config(&emu)).expect("driver opens the pty");
    let st = c.status().unwrap();
    assert_eq!(st.state, ControllerState::Idle);
    assert_eq!(st.rx_bad_frames, 0);

    let stroke = Stroke::Sinusoid {
        frequency_hz: 10.0,
        amplitude_rad: 0.5,
        phase_rad: 0.0,
    };
    let wf = Waveform::from_stroke(&stroke).unwrap();
    c.set_waveform(wf).unwrap();
    assert_eq!(
        emu.state().waveform,
        Some(wf),
        "the firmware holds the waveform sent"
    );
    // START before ARM is refused by the firmware, and the driver says so.
    let e = c.start(0).unwrap_err();
    assert!(
        matches!(e, Error::Controller(_)) && e.to_string().contains("refused"),
        "{e}"
    );
    c.arm(250).unwrap();
    c.start(0).unwrap();
    assert_eq!(c.status().unwrap().state, ControllerState::Running);

    // Collect 0.3 s of positions (3 cycles at 10 Hz) while heartbeating.
    let mut angles = Vec::new();
    let mut times = Vec::new();
    let t_end = Instant::now() + Duration::from_millis(300);
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < t_end || angles.len() < 300 {
        assert!(
            Instant::now() < deadline,
            "only {} positions streamed",
            angles.len()
        );
        for e in c.poll().unwrap() {
            if let ControllerEvent::Position {
                t0_s,
                dt_s,
                angles_rad,
                ..
            } = e
            {
                for (k, a) in angles_rad.iter().enumerate() {
                    times.push(t0_s + k as f64 * dt_s);
                    angles.push(*a);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "controller time increases"
    );
    let (lo, hi) = angles
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &a| (l.min(a), h.max(a)));
    assert!(
        (hi - 0.5).abs() < 0.02 && (lo + 0.5).abs() < 0.02,
        "the streamed position follows ±0.5 rad: [{lo}, {hi}]"
    );
    assert!(emu.state().heartbeats > 0, "poll heartbeats");

    c.stop().unwrap();
    let st = c.status().unwrap();
    assert_eq!(st.state, ControllerState::Idle);
    assert_eq!(emu.state().watchdog_trips, 0);
    assert_eq!(c.bad_frames().total(), 0);
}

/// A raw host end on the pty, to send malformed bytes the driver never would.
fn raw_host(emu: &FirmwareEmulator) -> File {
    open_raw(emu.port(), 115_200).expect("open the pty slave")
}

fn read_messages(f: &mut File, want: impl Fn(&Message) -> bool) -> Message {
    let mut dec = Decoder::new();
    let mut buf = [0u8; 512];
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        assert!(
            Instant::now() < deadline,
            "no matching message from the firmware"
        );
        let n = f.read(&mut buf).unwrap();
        let mut found = None;
        dec.feed(&buf[..n], &mut |r| {
            if let Ok(p) = r
                && let Ok((_, m)) = Message::decode(p)
                && found.is_none()
                && want(&m)
            {
                found = Some(m);
            }
        });
        if let Some(m) = found {
            return m;
        }
    }
}

#[test]
fn malformed_frames_to_the_firmware_are_rejected_and_counted() {
    let emu = emulator();
    let mut host = raw_host(&emu);
    // bad CRC: a valid GET_STATUS with one CRC byte flipped
    let mut raw = Message::GetStatus.encode(1);
    let crc = crc16(&raw) ^ 0x0100;
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut bad_crc = cobs_encode(&raw);
    bad_crc.push(0);
    // bad COBS: a code byte pointing past the frame's end
    let bad_cobs = [0x09, 0x06, 0x01, 0x00];
    // unknown type 0x42, correctly framed
    let unknown = encode_frame(&[0x42, 2, 1, 2, 3]);
    // oversize: 400 non-zero bytes before a delimiter
    let mut oversize = vec![0x11u8; 400];
    oversize.push(0);
    // bad body: ARM with a 3-byte body
    let bad_body = encode_frame(&[0x02, 3, 1, 2, 3]);
    for f in [&bad_crc[..], &bad_cobs, &unknown, &oversize, &bad_body] {
        host.write_all(f).unwrap();
    }
    host.write_all(&encode_frame(&Message::GetStatus.encode(9)))
        .unwrap();
    let m = read_messages(&mut host, |m| matches!(m, Message::Status { .. }));
    let Message::Status {
        state,
        rx_bad_frames,
        ..
    } = m
    else {
        unreachable!()
    };
    assert_eq!(state, ControllerState::Idle, "still alive and idle");
    assert_eq!(rx_bad_frames, 5, "every malformed frame counted");
    let bad = emu.state().rx_bad;
    assert_eq!(
        (
            bad.bad_crc,
            bad.bad_cobs,
            bad.unknown_type,
            bad.oversize,
            bad.bad_body
        ),
        (1, 1, 1, 1, 1),
        "{bad:?}"
    );
}

#[test]
fn malformed_frames_from_the_firmware_are_rejected_and_counted_by_the_driver() {
    let emu = emulator();
    let mut c = Controller::open(&config(&emu)).unwrap();
    let mut bad_crc = encode_frame(
        &Message::Fault {
            code: FaultCode::Drive,
        }
        .encode(1),
    );
    bad_crc[3] ^= 0x20;
    emu.inject(&bad_crc).unwrap();
    emu.inject(&[0x07, 0x33, 0x00]).unwrap(); // bad COBS
    emu.inject(&encode_frame(&[0x99, 1, 0])).unwrap(); // unknown type
    let mut big = vec![0x55u8; 300];
    big.push(0);
    emu.inject(&big).unwrap(); // oversize
    // The driver keeps working, and the corrupted FAULT was not taken for a fault.
    let deadline = Instant::now() + Duration::from_secs(10);
    while c.bad_frames().total() < 4 {
        assert!(Instant::now() < deadline, "counts: {:?}", c.bad_frames());
        for e in c.poll().unwrap() {
            assert!(
                !matches!(e, ControllerEvent::Fault(_)),
                "a corrupt frame became {e:?}"
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let b = c.bad_frames();
    assert_eq!(
        (b.bad_crc, b.bad_cobs, b.unknown_type, b.oversize),
        (1, 1, 1, 1),
        "{b:?}"
    );
    assert_eq!(c.status().unwrap().state, ControllerState::Idle);
}

#[test]
fn the_watchdog_stops_the_actuator_when_the_agent_stops_heartbeating() {
    let emu = emulator();
    let mut c = Controller::open(&config(&emu)).unwrap();
    c.set_waveform(Waveform::from_stroke(&Stroke::default()).unwrap())
        .unwrap();
    c.arm(250).unwrap();
    c.start(0).unwrap();
    // Alive: heartbeats from poll keep it running for several watchdog periods.
    let alive_until = Instant::now() + Duration::from_millis(400);
    while Instant::now() < alive_until {
        c.poll().unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(
        emu.state().state,
        ControllerState::Running,
        "heartbeats keep it running"
    );
    assert_eq!(emu.state().watchdog_trips, 0);
    // The agent hangs: no more polls, so no heartbeat.
    wait_until(&emu, "the watchdog", |s| s.state == ControllerState::Fault);
    let s = emu.state();
    assert_eq!(s.fault, FaultCode::Watchdog);
    assert_eq!(s.watchdog_trips, 1);
    assert!(!s.actuator_powered());
    // The agent, back, sees the FAULT frame; the firmware refuses to restart until STOP.
    let events = c.poll().unwrap();
    assert!(
        events.contains(&ControllerEvent::Fault(FaultCode::Watchdog)),
        "the driver reports the watchdog fault: {events:?}"
    );
    assert!(c.start(0).is_err());
    c.stop().unwrap();
    assert_eq!(c.status().unwrap().state, ControllerState::Idle);

    // An agent shutting down cleanly: dropping the driver sends STOP.
    c.set_waveform(Waveform::from_stroke(&Stroke::default()).unwrap())
        .unwrap();
    c.arm(100).unwrap();
    c.start(0).unwrap();
    drop(c);
    wait_until(&emu, "the STOP sent on drop", |s| {
        s.state == ControllerState::Idle
    });
}

#[test]
fn config_is_validated_with_the_field_named() {
    let mut cfg = SerialConfig::new("/dev/null");
    cfg.heartbeat_ms = 5;
    let e = cfg.validate().unwrap_err();
    assert!(e.to_string().contains("heartbeat_ms"), "{e}");
    let mut cfg = SerialConfig::new("/dev/null");
    cfg.watchdog_ms = 60; // < 2 × heartbeat
    assert!(
        cfg.validate()
            .unwrap_err()
            .to_string()
            .contains("watchdog_ms")
    );
    let e = Controller::open(&SerialConfig::new("/nonexistent/ttyACM9")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/ttyACM9"), "{e}");
}

/// Set in the child process of [`a_killed_agent_process_is_stopped_by_the_watchdog`]: the
/// pty the child drives as the agent.
const CHILD_PORT_ENV: &str = "FLAPFARM_TEST_CHILD_AGENT_PORT";

/// Kills the child agent if the test fails before it does.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn a_killed_agent_process_is_stopped_by_the_watchdog() {
    if let Ok(port) = std::env::var(CHILD_PORT_ENV) {
        // The child: an agent running a stroke and heartbeating until it is killed
        // (bounded, so a parent that died first cannot leave it running).
        let mut c = Controller::open(&SerialConfig::new(port)).unwrap();
        c.set_waveform(Waveform::from_stroke(&Stroke::default()).unwrap())
            .unwrap();
        c.arm(250).unwrap();
        c.start(0).unwrap();
        let until = Instant::now() + Duration::from_secs(60);
        while Instant::now() < until {
            c.poll().unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
        return;
    }
    let emu = emulator();
    let child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "a_killed_agent_process_is_stopped_by_the_watchdog",
        ])
        .env(CHILD_PORT_ENV, emu.port())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    wait_until(&emu, "the child agent running the stroke", |s| {
        s.state == ControllerState::Running && s.heartbeats > 0
    });
    // SIGKILL: no destructor runs, no STOP is sent; only the watchdog can stop it.
    child.0.kill().unwrap();
    child.0.wait().unwrap();
    wait_until(&emu, "the watchdog", |s| s.state == ControllerState::Fault);
    let s = emu.state();
    assert_eq!(s.fault, FaultCode::Watchdog);
    assert_eq!(s.stops, 0, "no STOP came from the killed agent");
    assert!(!s.actuator_powered());
}
