//! The ATI Net F/T driver (RDT over UDP) against a Net F/T emulator on a loopback UDP
//! socket: calibrated samples, the request bytes, garbage datagrams counted, a status
//! word and a lost stream turning into the right errors through the safety guard.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use bench_agent::Error;
use bench_agent::rig::netft::emulator::{NetFtEmulator, StreamFaults};
use bench_agent::rig::netft::{NetFt, NetFtConfig, RdtRecord};
use bench_agent::rig::safety::{Guard, GuardConfig};
use bench_agent::rig::sensor::{ForceSensor, SensorRead, parse_rdt_request, rdt_request};

const CPF: f64 = 1_000_000.0; // counts per N (the Nano17's Net F/T default order)
const CPT: f64 = 1_000_000_000.0 / 1000.0; // counts per N·m

fn load(t: f64) -> [f64; 6] {
    [
        0.1,
        -0.2,
        0.5 + 0.1 * (10.0 * t).sin(),
        0.001,
        -0.002,
        0.003,
    ]
}

fn box_with(faults: StreamFaults) -> (NetFtEmulator, NetFt) {
    let emu = NetFtEmulator::spawn(1000.0, CPF, CPT, faults, Box::new(load)).unwrap();
    let cfg = NetFtConfig {
        addr: emu.addr().to_string(),
        counts_per_force: CPF,
        counts_per_torque: CPT,
        sample_rate_hz: 1000.0,
    };
    let drv = NetFt::open(&cfg).unwrap();
    (emu, drv)
}

/// Read samples through a guard until `n` valid ones or an error; garbage is counted.
fn run(
    drv: &mut NetFt,
    n: usize,
) -> (
    Vec<bench_agent::rig::sensor::SensorSample>,
    Guard,
    Result<(), Error>,
) {
    let t0 = Instant::now();
    let mut guard = Guard::new(GuardConfig::default(), 10.0, 0.0);
    let mut got = Vec::new();
    let res = (|| {
        while got.len() < n {
            let now = t0.elapsed().as_secs_f64();
            match drv.next(Duration::from_millis(5))? {
                SensorRead::Sample(s) => {
                    if guard.sample(now, &s.ft, s.saturated)? {
                        got.push(s);
                    }
                }
                SensorRead::Garbage(d) => guard.garbage(d)?,
                SensorRead::Nothing => guard.check_timeout(now)?,
            }
            // A stream that stops for good must end the test with SensorLost, not hang.
            assert!(t0.elapsed() < Duration::from_secs(20), "stream never ended");
        }
        Ok(())
    })();
    (got, guard, res)
}

#[test]
fn rdt_request_and_record_layout() {
    assert_eq!(rdt_request(0x0002, 0), [0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0]);
    assert_eq!(
        parse_rdt_request(&[0x12, 0x34, 0x00, 0x00, 0, 0, 0, 5]),
        Some((0, 5))
    );
    assert_eq!(parse_rdt_request(&[0x12, 0x35, 0, 2, 0, 0, 0, 0]), None);
    let r = RdtRecord {
        rdt_sequence: 1,
        ft_sequence: 0x0102_0304,
        status: 0x8000_0000,
        counts: [-1, 2, 3, 4, 5, 6],
    };
    let b = r.encode();
    assert_eq!(b.len(), 36);
    assert_eq!(&b[4..8], &[1, 2, 3, 4], "big-endian");
    assert_eq!(&b[12..16], &[0xFF; 4], "i32 -1");
    assert_eq!(RdtRecord::decode(&b), Some(r));
    assert_eq!(RdtRecord::decode(&b[..35]), None);
}

#[test]
fn streams_calibrated_samples_in_sequence() {
    let (emu, mut drv) = box_with(StreamFaults::default());
    drv.start().unwrap();
    let (got, guard, res) = run(&mut drv, 200);
    res.unwrap();
    assert_eq!(guard.garbage_count(), 0);
    assert!(
        got.windows(2).all(|w| w[1].index > w[0].index),
        "indices increase"
    );
    for s in &got {
        let t = (s.index - 1) as f64 / 1000.0; // the emulator's rdt_sequence starts at 1
        let want = load(t);
        for (c, (g, w)) in s.ft.iter().zip(&want).enumerate() {
            let tol = if c < 3 { 1.0 / CPF } else { 1.0 / CPT };
            assert!((g - w).abs() <= tol, "channel {c}: {g} vs {w}");
        }
        assert!(!s.saturated);
    }
    drv.stop().unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while emu.0.is_streaming() {
        assert!(Instant::now() < deadline, "stop request not seen");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(emu.stats().starts >= 1 && emu.stats().stops >= 1);
}

#[test]
fn garbage_datagrams_are_counted_and_a_flood_aborts() {
    let (emu, mut drv) = box_with(StreamFaults {
        garbage_every: Some(10),
        ..StreamFaults::default()
    });
    drv.start().unwrap();
    let (got, guard, res) = run(&mut drv, 100);
    res.unwrap();
    assert_eq!(got.len(), 100);
    assert!(
        guard.garbage_count() >= 9,
        "one garbage datagram per 10 records: {}",
        guard.garbage_count()
    );
    assert!(emu.stats().garbage_sent >= guard.garbage_count());

    // Garbage only: the guard's run-of-garbage limit aborts.
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let cfg = NetFtConfig {
        addr: sock.local_addr().unwrap().to_string(),
        counts_per_force: CPF,
        counts_per_torque: CPT,
        sample_rate_hz: 1000.0,
    };
    let mut drv = NetFt::open(&cfg).unwrap();
    drv.start().unwrap();
    let mut buf = [0u8; 16];
    let (_, from) = sock.recv_from(&mut buf).unwrap();
    for _ in 0..50 {
        sock.send_to(&[7u8; 20], from).unwrap();
    }
    let (_, _, res) = run(&mut drv, 1);
    let e = res.unwrap_err();
    assert!(matches!(e, Error::SensorGarbage { .. }), "{e}");
    assert!(e.to_string().contains("20-byte datagram"), "{e}");
}

#[test]
fn a_status_word_aborts_as_saturation() {
    let (_emu, mut drv) = box_with(StreamFaults {
        status_after_s: Some((0.05, 0x8001_0000)),
        ..StreamFaults::default()
    });
    drv.start().unwrap();
    let (got, _, res) = run(&mut drv, 100_000);
    let e = res.unwrap_err();
    assert!(matches!(e, Error::SensorSaturated { .. }), "{e}");
    assert!(e.to_string().contains("actuator stopped"));
    assert!(got.len() >= 40, "healthy samples came first: {}", got.len());
}

#[test]
fn a_lost_stream_aborts_with_sensor_lost() {
    let (_emu, mut drv) = box_with(StreamFaults {
        silent_after_s: Some(0.1),
        ..StreamFaults::default()
    });
    drv.start().unwrap();
    let (got, _, res) = run(&mut drv, 100_000);
    let e = res.unwrap_err();
    assert!(matches!(e, Error::SensorLost { .. }), "{e}");
    assert!(got.len() >= 50, "{}", got.len());

    // A box that never answers at all: lost too, not a hang.
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let cfg = NetFtConfig {
        addr: sock.local_addr().unwrap().to_string(),
        counts_per_force: CPF,
        counts_per_torque: CPT,
        sample_rate_hz: 1000.0,
    };
    let mut drv = NetFt::open(&cfg).unwrap();
    drv.start().unwrap();
    let (_, _, res) = run(&mut drv, 1);
    assert!(matches!(res.unwrap_err(), Error::SensorLost { .. }));
}

#[test]
fn bad_config_names_the_field() {
    let cfg = NetFtConfig {
        addr: "127.0.0.1:49152".into(),
        counts_per_force: 0.0,
        counts_per_torque: CPT,
        sample_rate_hz: 1000.0,
    };
    let e = NetFt::open(&cfg).unwrap_err();
    assert!(e.to_string().contains("counts_per_force"), "{e}");
    let cfg = NetFtConfig {
        addr: "not an address".into(),
        counts_per_force: CPF,
        counts_per_torque: CPT,
        sample_rate_hz: 1000.0,
    };
    assert!(
        NetFt::open(&cfg)
            .unwrap_err()
            .to_string()
            .contains("rig.sensor.addr")
    );
}
