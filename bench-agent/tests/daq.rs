//! The DAQ voltage path: an ATI `.cal` file with a synthetic matrix parsed (units
//! converted to N and N·m), volts → F/T checked against hand-computed products, the DAQ
//! bridge stream through the driver, and malformed calibration files refused.

use std::path::Path;
use std::time::{Duration, Instant};

use bench_agent::rig::daq::emulator::DaqEmulator;
use bench_agent::rig::daq::{Calibration, Daq, DaqConfig, decode_daq_packet, encode_daq_packet};
use bench_agent::rig::netft::emulator::StreamFaults;
use bench_agent::rig::sensor::{ForceSensor, SensorRead};

/// A synthetic calibration in the layout of ATI's files: forces in N, torques in N-mm.
/// Row r has 10·(r+1) on the diagonal and small cross-talk terms.
fn cal_xml() -> String {
    let mut rows = String::new();
    for (r, name) in ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"].iter().enumerate() {
        let vals: Vec<String> = (0..6)
            .map(|c| {
                if c == r {
                    format!("{:.3}", 10.0 * (r + 1) as f64)
                } else {
                    format!("{:.3}", 0.1 * (c as f64 - r as f64))
                }
            })
            .collect();
        let max = if r < 3 { "12" } else { "120" };
        rows.push_str(&format!(
            "    <UserAxis Name=\"{name}\" values=\"  {} \" max=\"{max}\"/>\n",
            vals.join("  ")
        ));
    }
    format!(
        r#"<?xml version="1.0" encoding="utf-8"?>
<!-- NOTE: To parse this file for your own software, use the "UserAxis" elements -->
<FTSensor Serial="FT99999" BodyStyle="Nano17" Family="DAQ" NumGages="6" CalFileVersion="1.1">
  <Calibration PartNumber="SI-12-0.12" CalDate="1/1/2026" ForceUnits="N" TorqueUnits="N-mm" DistUnits="mm" OutputMode="Ground Referenced Differential" OutputRange="20" HWTempComp="True" GainMultiplier="1" CableLossDetection="False" OutputBipolar="True">
    <Axis Name="Fx" values="9 9 9 9 9 9" max="12" scale="1"/>
{rows}    <BasicTransform Dx="0" Dy="0" Dz="0" Rx="0" Ry="0" Rz="0"/>
  </Calibration>
</FTSensor>
"#
    )
}

const VOLTS: [f64; 6] = [0.5, -0.25, 1.0, 0.2, -0.1, 0.05];

/// The expected load for [`VOLTS`], computed by hand from the matrix of [`cal_xml`]:
/// row r = 10(r+1)·v_r + Σ_{c≠r} 0.1(c − r)·v_c, torques × 1e-3 (N-mm → N·m).
fn expected() -> [f64; 6] {
    let v = VOLTS;
    let fx = 10.0 * v[0] + 0.1 * (v[1] + 2.0 * v[2] + 3.0 * v[3] + 4.0 * v[4] + 5.0 * v[5]);
    let fy = 20.0 * v[1] + 0.1 * (-v[0] + v[2] + 2.0 * v[3] + 3.0 * v[4] + 4.0 * v[5]);
    let fz = 30.0 * v[2] + 0.1 * (-2.0 * v[0] - v[1] + v[3] + 2.0 * v[4] + 3.0 * v[5]);
    let tx = 1e-3 * (40.0 * v[3] + 0.1 * (-3.0 * v[0] - 2.0 * v[1] - v[2] + v[4] + 2.0 * v[5]));
    let ty = 1e-3 * (50.0 * v[4] + 0.1 * (-4.0 * v[0] - 3.0 * v[1] - 2.0 * v[2] - v[3] + v[5]));
    let tz =
        1e-3 * (60.0 * v[5] + 0.1 * (-5.0 * v[0] - 4.0 * v[1] - 3.0 * v[2] - 2.0 * v[3] - v[4]));
    [fx, fy, fz, tx, ty, tz]
}

#[test]
fn the_cal_file_parses_and_volts_map_to_ft() {
    let cal = Calibration::parse(Path::new("FT99999.cal"), &cal_xml()).unwrap();
    assert_eq!(cal.serial.as_deref(), Some("FT99999"));
    assert_eq!(cal.matrix[2][2], 30.0, "UserAxis, not Axis");
    assert!(
        (cal.matrix[3][3] - 0.040).abs() < 1e-15,
        "N-mm converted to N·m"
    );
    let range = cal.range.unwrap();
    assert_eq!(range[2], 12.0);
    assert!((range[5] - 0.12).abs() < 1e-15);
    let ft = cal.apply(&VOLTS);
    let want = expected();
    for (c, (g, w)) in ft.iter().zip(&want).enumerate() {
        assert!((g - w).abs() < 1e-12, "channel {c}: {g} vs {w}");
    }
}

#[test]
fn malformed_cal_files_are_refused_with_the_reason() {
    let p = Path::new("bad.cal");
    let missing = cal_xml().replace("<UserAxis Name=\"Tz\"", "<Other Name=\"Tz\"");
    let e = Calibration::parse(p, &missing).unwrap_err();
    assert!(
        e.to_string().contains("Tz") && e.to_string().contains("bad.cal"),
        "{e}"
    );
    let short = cal_xml().replacen("10.000", "", 1);
    assert!(
        Calibration::parse(p, &short)
            .unwrap_err()
            .to_string()
            .contains("5 values")
    );
    let nan = cal_xml().replacen("10.000", "ten", 1);
    assert!(
        Calibration::parse(p, &nan)
            .unwrap_err()
            .to_string()
            .contains("\"ten\"")
    );
    let units = cal_xml().replace("ForceUnits=\"N\"", "ForceUnits=\"furlong\"");
    assert!(
        Calibration::parse(p, &units)
            .unwrap_err()
            .to_string()
            .contains("furlong")
    );
    assert!(Calibration::parse(p, "<notxml").is_err());
    assert!(
        Calibration::parse(p, "<Sensor/>")
            .unwrap_err()
            .to_string()
            .contains("FTSensor")
    );
    let e = Calibration::load(Path::new("/nonexistent/x.cal")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/x.cal"));
}

#[test]
fn bridge_datagrams_round_trip_and_malformed_ones_are_refused() {
    let v = [[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0], [-1.0; 6]];
    let b = encode_daq_packet(7, &v);
    assert_eq!(b.len(), 6 + 48);
    let (first, s) = decode_daq_packet(&b).unwrap();
    assert_eq!(first, 7);
    assert_eq!(s[0], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert!(decode_daq_packet(&b[..50]).is_err());
    assert!(
        decode_daq_packet(&[0, 0, 0, 1, 0, 0]).is_err(),
        "zero samples"
    );
}

#[test]
fn the_daq_stream_gives_calibrated_samples_and_flags_saturation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("FT99999.cal");
    std::fs::write(&path, cal_xml()).unwrap();
    let emu = DaqEmulator::spawn(
        2000.0,
        StreamFaults {
            status_after_s: Some((0.1, 1)),
            ..StreamFaults::default()
        },
        Box::new(|_| VOLTS),
    )
    .unwrap();
    let mut daq = Daq::open(&DaqConfig {
        addr: emu.addr().to_string(),
        calibration_path: path,
        sample_rate_hz: 2000.0,
        gauge_range_v: 10.0,
    })
    .unwrap();
    assert!(daq.describe().contains("FT99999"));
    daq.start().unwrap();
    let want = expected();
    let (mut good, mut saturated_at) = (0u64, None);
    let deadline = Instant::now() + Duration::from_secs(20);
    while saturated_at.is_none() {
        assert!(
            Instant::now() < deadline,
            "no saturation after {good} samples"
        );
        match daq.next(Duration::from_millis(5)).unwrap() {
            SensorRead::Sample(s) if s.saturated => saturated_at = Some(s.index),
            SensorRead::Sample(s) => {
                good += 1;
                for (c, (g, w)) in s.ft.iter().zip(&want).enumerate() {
                    // f32 volts on the wire: relative error ~1e-7.
                    assert!((g - w).abs() < 1e-5 * w.abs().max(1e-3), "channel {c}");
                }
            }
            SensorRead::Garbage(g) => panic!("garbage {g}"),
            SensorRead::Nothing => {}
        }
    }
    assert_eq!(saturated_at, Some(200), "11 V from t = 0.1 s at 2 kHz");
    assert!(good > 0 && good <= 200, "{good} healthy samples before it");
    daq.stop().unwrap();
}
