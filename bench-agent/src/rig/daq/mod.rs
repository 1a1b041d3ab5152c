//! DAQ gauge voltages with the ATI calibration matrix.
//!
//! A Nano17 behind a DAQ gives six strain-gauge voltages; the load is
//! `FT = C · (v − v_bias)` with `C` the sensor's 6×6 calibration matrix from its ATI
//! `.cal` XML file, the file ATI ships with each DAQ sensor and reads with its ATI DAQ
//! F/T C library (the format as this parser reads it: `docs/rig.md`, "ATI calibration
//! file"). The bias is removed later by the tare window of the reduction (the map is
//! linear, so taring F/T is taring volts).
//!
//! * [`Calibration`] parses the `.cal` file with `roxmltree`: the six `<UserAxis
//!   Name="Fx" values="…" max="…"/>` rows (ATI's note in the file: build the matrix
//!   from the `UserAxis` elements; the `Axis` ones are internal), in the units of the
//!   `<Calibration ForceUnits=… TorqueUnits=…>` attributes, converted to N and N·m.
//! * [`Daq`] reads the *DAQ bridge* stream: the small process on the DAQ host that
//!   samples the six channels and sends them over UDP (`docs/rig-protocol.md`,
//!   "DAQ bridge"): the same 8-byte request as RDT to start and stop, then datagrams of
//!   `u32 first_index, u16 n, n × 6 × f32 volts`, big-endian. A voltage at or beyond
//!   `gauge_range_v` marks the sample saturated.

pub mod emulator;

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::FT_CHANNELS;
use super::netft::{connect_udp, recv_within, resolve};
use super::sensor::{
    CMD_START_REALTIME, CMD_STOP, ForceSensor, SensorRead, SensorSample, SeqUnwrap, rdt_request,
};
use crate::error::{Error, Result};

/// A DAQ voltage stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaqConfig {
    /// `host:port` of the DAQ bridge streaming the six gauge voltages.
    pub addr: String,
    /// The sensor's ATI `.cal` file.
    pub calibration_path: PathBuf,
    /// Per-channel sample rate of the bridge, Hz, in [1, 100000]. Default 10000
    /// (a USB-6003's 100 kS/s aggregate shared by six channels allows ≈ 16.7 kS/s).
    #[serde(default = "default_rate")]
    pub sample_rate_hz: f64,
    /// The DAQ's input range, V: |v| ≥ this is saturation. Default 10.
    #[serde(default = "default_range")]
    pub gauge_range_v: f64,
}

fn default_rate() -> f64 {
    10_000.0
}
fn default_range() -> f64 {
    10.0
}

impl DaqConfig {
    /// Check the fields (the calibration file is read by [`Daq::open`]).
    pub fn validate(&self) -> Result<()> {
        if !(self.sample_rate_hz.is_finite() && (1.0..=100_000.0).contains(&self.sample_rate_hz)) {
            return Err(Error::config(
                "rig.sensor.sample_rate_hz",
                format!("{} Hz is outside [1, 100000]", self.sample_rate_hz),
            ));
        }
        if !(self.gauge_range_v.is_finite() && self.gauge_range_v > 0.0) {
            return Err(Error::config(
                "rig.sensor.gauge_range_v",
                format!("{} must be finite and > 0", self.gauge_range_v),
            ));
        }
        Ok(())
    }
}

/// A sensor's calibration: `ft = matrix · volts`, in N and N·m.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The sensor's serial number (`FTSensor Serial`), if given.
    pub serial: Option<String>,
    /// Rows Fx..Tz, columns gauges 0..5, in N/V and N·m/V.
    pub matrix: [[f64; 6]; 6],
    /// Rated range per axis (`max`), N and N·m, when given.
    pub range: Option<[f64; 6]>,
}

fn force_factor(unit: &str) -> Option<f64> {
    Some(match unit.trim() {
        "N" => 1.0,
        "kN" => 1e3,
        "mN" => 1e-3,
        "lbf" | "lb" => 4.448_221_615_260_5,
        "kgf" => 9.806_65,
        _ => return None,
    })
}

fn torque_factor(unit: &str) -> Option<f64> {
    Some(match unit.trim() {
        "N-m" | "Nm" | "N·m" => 1.0,
        "N-mm" | "Nmm" => 1e-3,
        "kN-m" => 1e3,
        "lbf-in" | "lb-in" => 0.112_984_829_027_616_7,
        "lbf-ft" | "lb-ft" => 1.355_817_948_331_400_4,
        _ => return None,
    })
}

impl Calibration {
    /// Parse the text of an ATI `.cal` file (`path` only names it in errors).
    pub fn parse(path: &Path, xml: &str) -> Result<Calibration> {
        let err = |reason: String| Error::Calibration {
            path: path.display().to_string(),
            reason,
        };
        let doc = roxmltree::Document::parse(xml).map_err(|e| err(format!("not XML: {e}")))?;
        let root = doc.root_element();
        if !root.has_tag_name("FTSensor") {
            return Err(err(format!(
                "root element is <{}>, an ATI calibration file's is <FTSensor>",
                root.tag_name().name()
            )));
        }
        let cal = root
            .children()
            .find(|n| n.has_tag_name("Calibration"))
            .ok_or_else(|| err("no <Calibration> element".into()))?;
        let fu = cal.attribute("ForceUnits").unwrap_or("N");
        let tu = cal.attribute("TorqueUnits").unwrap_or("N-m");
        let ff = force_factor(fu).ok_or_else(|| err(format!("unknown ForceUnits {fu:?}")))?;
        let tf = torque_factor(tu).ok_or_else(|| err(format!("unknown TorqueUnits {tu:?}")))?;
        let mut matrix = [[f64::NAN; 6]; 6];
        let mut range = [f64::NAN; 6];
        let mut seen = [false; 6];
        for ax in cal.children().filter(|n| n.has_tag_name("UserAxis")) {
            let name = ax.attribute("Name").unwrap_or("");
            let Some(row) = FT_CHANNELS.iter().position(|c| *c == name) else {
                return Err(err(format!(
                    "<UserAxis Name={name:?}> is not one of Fx..Tz"
                )));
            };
            if seen[row] {
                return Err(err(format!("<UserAxis Name={name:?}> appears twice")));
            }
            seen[row] = true;
            let factor = if row < 3 { ff } else { tf };
            let values: Vec<f64> = ax
                .attribute("values")
                .ok_or_else(|| err(format!("<UserAxis Name={name:?}> has no values")))?
                .split_whitespace()
                .map(|v| {
                    v.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| err(format!("{name}: {v:?} is not a finite number")))
                })
                .collect::<Result<_>>()?;
            if values.len() != 6 {
                return Err(err(format!(
                    "{name}: {} values, a six-gauge sensor has 6",
                    values.len()
                )));
            }
            for (c, v) in values.iter().enumerate() {
                matrix[row][c] = v * factor;
            }
            if let Some(m) = ax.attribute("max") {
                range[row] = m
                    .trim()
                    .parse::<f64>()
                    .map_err(|_| err(format!("{name}: max {m:?} is not a number")))?
                    * factor;
            }
        }
        if let Some(missing) = seen.iter().position(|s| !s) {
            return Err(err(format!(
                "no <UserAxis Name=\"{}\">",
                FT_CHANNELS[missing]
            )));
        }
        let range = range
            .iter()
            .all(|r| r.is_finite() && *r > 0.0)
            .then_some(range);
        Ok(Calibration {
            serial: root.attribute("Serial").map(str::to_string),
            matrix,
            range,
        })
    }

    /// Read and parse a `.cal` file.
    pub fn load(path: &Path) -> Result<Calibration> {
        let xml = std::fs::read_to_string(path).map_err(|e| Error::Calibration {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Calibration::parse(path, &xml)
    }

    /// `matrix · volts`: Fx Fy Fz (N), Tx Ty Tz (N·m).
    pub fn apply(&self, volts: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|r| (0..6).map(|c| self.matrix[r][c] * volts[c]).sum())
    }
}

/// Length of a DAQ bridge datagram header, bytes.
pub const DAQ_HEADER_LEN: usize = 6;

/// Encode a DAQ bridge datagram: samples `first_index..` with six volts each.
pub fn encode_daq_packet(first_index: u32, volts: &[[f32; 6]]) -> Vec<u8> {
    let mut b = Vec::with_capacity(DAQ_HEADER_LEN + 24 * volts.len());
    b.extend_from_slice(&first_index.to_be_bytes());
    b.extend_from_slice(&(volts.len() as u16).to_be_bytes());
    for s in volts {
        for v in s {
            b.extend_from_slice(&v.to_be_bytes());
        }
    }
    b
}

/// Decode a DAQ bridge datagram: `(first_index, samples)`, or why it is malformed.
pub fn decode_daq_packet(b: &[u8]) -> std::result::Result<(u32, Vec<[f64; 6]>), String> {
    if b.len() < DAQ_HEADER_LEN {
        return Err(format!(
            "{}-byte datagram, shorter than the 6-byte header",
            b.len()
        ));
    }
    let first = u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    let n = usize::from(u16::from_be_bytes([b[4], b[5]]));
    if n == 0 || b.len() != DAQ_HEADER_LEN + 24 * n {
        return Err(format!(
            "{}-byte datagram announcing {n} samples (expected {} bytes)",
            b.len(),
            DAQ_HEADER_LEN + 24 * n
        ));
    }
    let samples = (0..n)
        .map(|k| {
            std::array::from_fn(|c| {
                let i = DAQ_HEADER_LEN + 24 * k + 4 * c;
                f64::from(f32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]))
            })
        })
        .collect();
    Ok((first, samples))
}

/// The DAQ bridge driver.
#[derive(Debug)]
pub struct Daq {
    cfg: DaqConfig,
    cal: Calibration,
    peer: SocketAddr,
    sock: UdpSocket,
    seq: SeqUnwrap,
    queue: VecDeque<SensorSample>,
    buf: Vec<u8>,
}

impl Daq {
    /// Load the calibration and open a socket towards the bridge.
    pub fn open(cfg: &DaqConfig) -> Result<Daq> {
        cfg.validate()?;
        let cal = Calibration::load(&cfg.calibration_path)?;
        let peer = resolve(&cfg.addr, "rig.sensor.addr")?;
        Ok(Daq {
            cfg: cfg.clone(),
            cal,
            peer,
            sock: connect_udp(peer)?,
            seq: SeqUnwrap::default(),
            queue: VecDeque::new(),
            buf: vec![0u8; 65_536],
        })
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    fn request(&self, command: u16) -> Result<()> {
        self.sock
            .send(&rdt_request(command, 0))
            .map(|_| ())
            .map_err(|e| {
                Error::io(
                    format!(
                        "sending command 0x{command:04x} to the DAQ bridge {}",
                        self.peer
                    ),
                    e,
                )
            })
    }
}

impl ForceSensor for Daq {
    fn describe(&self) -> String {
        format!(
            "daq {} (calibration {})",
            self.peer,
            self.cal.serial.as_deref().unwrap_or("?")
        )
    }

    fn sample_rate_hz(&self) -> f64 {
        self.cfg.sample_rate_hz
    }

    fn start(&mut self) -> Result<()> {
        self.request(CMD_STOP)?;
        while recv_within(&self.sock, &mut self.buf, Duration::from_millis(1))?.is_some() {}
        self.queue.clear();
        self.seq.reset();
        self.request(CMD_START_REALTIME)
    }

    fn next(&mut self, timeout: Duration) -> Result<SensorRead> {
        if let Some(s) = self.queue.pop_front() {
            return Ok(SensorRead::Sample(s));
        }
        let Some(n) = recv_within(&self.sock, &mut self.buf, timeout)? else {
            return Ok(SensorRead::Nothing);
        };
        let (first, samples) = match decode_daq_packet(&self.buf[..n]) {
            Ok(p) => p,
            Err(why) => {
                return Ok(SensorRead::Garbage(format!(
                    "DAQ bridge {}: {why}",
                    self.peer
                )));
            }
        };
        let first = self.seq.index(first);
        for (k, v) in samples.iter().enumerate() {
            let saturated = v
                .iter()
                .any(|x| x.is_finite() && x.abs() >= self.cfg.gauge_range_v);
            self.queue.push_back(SensorSample {
                index: first + k as u64,
                ft: self.cal.apply(v),
                saturated,
                status: u32::from(saturated),
            });
        }
        Ok(self
            .queue
            .pop_front()
            .map_or(SensorRead::Nothing, SensorRead::Sample))
    }

    fn stop(&mut self) -> Result<()> {
        self.request(CMD_STOP)
    }
}
