//! ATI Net F/T over UDP: the RDT (raw data transfer) protocol of ATI Industrial
//! Automation's *Net F/T Installation and Operation Manual* (its RDT interface
//! section), summarised for this rig in `docs/rig-protocol.md` ("ATI Net F/T").
//!
//! * Request, host → box port 49152, 8 bytes big-endian: `u16 0x1234`, `u16 command`
//!   (0x0002 start real-time streaming, 0x0000 stop, 0x0042 set bias), `u32 sample
//!   count` (0 = stream until stopped).
//! * Record, box → host, 36 bytes big-endian: `u32 rdt_sequence` (one per packet),
//!   `u32 ft_sequence` (the box's internal sample counter), `u32 status` (0 = healthy),
//!   then `i32` counts of Fx Fy Fz Tx Ty Tz. Force = counts / `counts_per_force`,
//!   torque = counts / `counts_per_torque` (from the box's `netftapi2.xml`, `cfgcpf` and
//!   `cfgcpt`; the agent's config takes counts per N and per N·m).
//!
//! The driver ([`NetFt`]) places samples by `rdt_sequence`; any packet that is not a
//! 36-byte record is garbage (counted by the rig's guard); a non-zero status word marks
//! the sample saturated/faulted, which aborts the run. [`emulator`] is a box on a
//! loopback UDP socket for tests.

pub mod emulator;

use serde::{Deserialize, Serialize};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use super::sensor::{
    CMD_START_REALTIME, CMD_STOP, ForceSensor, SensorRead, SensorSample, SeqUnwrap, rdt_request,
};
use crate::error::{Error, Result};

/// Length of one RDT record, bytes.
pub const RDT_RECORD_LEN: usize = 36;
/// The Net F/T's RDT port.
pub const RDT_PORT: u16 = 49152;

/// The Net F/T box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetFtConfig {
    /// `host:port` of the box (RDT port 49152).
    pub addr: String,
    /// Counts per N (`cfgcpf` in the box's `netftapi2.xml`).
    pub counts_per_force: f64,
    /// Counts per N·m (`cfgcpt`; when the box's torque unit is N·mm, multiply its value
    /// by 1000).
    pub counts_per_torque: f64,
    /// The RDT output rate configured in the box, Hz, in [1, 10000]. Default 1000.
    #[serde(default = "default_rate")]
    pub sample_rate_hz: f64,
}

fn default_rate() -> f64 {
    1000.0
}

impl NetFtConfig {
    /// Check the fields.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("rig.sensor.counts_per_force", self.counts_per_force),
            ("rig.sensor.counts_per_torque", self.counts_per_torque),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::config(name, format!("{v} must be finite and > 0")));
            }
        }
        if !(self.sample_rate_hz.is_finite() && (1.0..=10_000.0).contains(&self.sample_rate_hz)) {
            return Err(Error::config(
                "rig.sensor.sample_rate_hz",
                format!("{} Hz is outside [1, 10000]", self.sample_rate_hz),
            ));
        }
        Ok(())
    }
}

/// One decoded RDT record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RdtRecord {
    /// Packet counter.
    pub rdt_sequence: u32,
    /// The box's internal sample counter.
    pub ft_sequence: u32,
    /// Status word, 0 = healthy.
    pub status: u32,
    /// Fx Fy Fz Tx Ty Tz, counts.
    pub counts: [i32; 6],
}

impl RdtRecord {
    /// The 36 bytes on the wire.
    pub fn encode(&self) -> [u8; RDT_RECORD_LEN] {
        let mut b = [0u8; RDT_RECORD_LEN];
        b[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        b[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        b[8..12].copy_from_slice(&self.status.to_be_bytes());
        for (k, c) in self.counts.iter().enumerate() {
            b[12 + 4 * k..16 + 4 * k].copy_from_slice(&c.to_be_bytes());
        }
        b
    }

    /// Parse 36 bytes; `None` for any other length.
    pub fn decode(b: &[u8]) -> Option<RdtRecord> {
        if b.len() != RDT_RECORD_LEN {
            return None;
        }
        let u = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Some(RdtRecord {
            rdt_sequence: u(0),
            ft_sequence: u(4),
            status: u(8),
            counts: std::array::from_fn(|k| u(12 + 4 * k) as i32),
        })
    }
}

/// Resolve `addr` to one socket address (the error names the config field).
pub(crate) fn resolve(addr: &str, field: &str) -> Result<SocketAddr> {
    addr.to_socket_addrs()
        .map_err(|e| Error::config(field, format!("{addr:?}: {e}")))?
        .next()
        .ok_or_else(|| Error::config(field, format!("{addr:?} resolves to no address")))
}

/// A UDP socket connected to `peer` (so only its datagrams are received).
pub(crate) fn connect_udp(peer: SocketAddr) -> Result<UdpSocket> {
    let local: SocketAddr = if peer.is_ipv4() {
        "0.0.0.0:0".parse().expect("literal address")
    } else {
        "[::]:0".parse().expect("literal address")
    };
    let sock = UdpSocket::bind(local).map_err(|e| Error::io(format!("binding UDP {local}"), e))?;
    sock.connect(peer)
        .map_err(|e| Error::io(format!("connecting UDP to {peer}"), e))?;
    Ok(sock)
}

/// Receive one datagram within `timeout` into `buf`: `Ok(None)` on timeout.
pub(crate) fn recv_within(
    sock: &UdpSocket,
    buf: &mut [u8],
    timeout: Duration,
) -> Result<Option<usize>> {
    sock.set_read_timeout(Some(timeout.max(Duration::from_micros(100))))
        .map_err(|e| Error::io("setting the UDP read timeout", e))?;
    match sock.recv(buf) {
        Ok(n) => Ok(Some(n)),
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock
                    | std::io::ErrorKind::TimedOut
                    | std::io::ErrorKind::Interrupted
            ) =>
        {
            Ok(None)
        }
        // An ICMP port-unreachable from a box that is not there: nothing received.
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(None),
        Err(e) => Err(Error::io("receiving from the force sensor", e)),
    }
}

/// The Net F/T driver.
#[derive(Debug)]
pub struct NetFt {
    cfg: NetFtConfig,
    peer: SocketAddr,
    sock: UdpSocket,
    seq: SeqUnwrap,
    buf: Vec<u8>,
}

impl NetFt {
    /// Open a socket towards the box (nothing is sent until [`ForceSensor::start`]).
    pub fn open(cfg: &NetFtConfig) -> Result<NetFt> {
        cfg.validate()?;
        let peer = resolve(&cfg.addr, "rig.sensor.addr")?;
        Ok(NetFt {
            cfg: cfg.clone(),
            peer,
            sock: connect_udp(peer)?,
            seq: SeqUnwrap::default(),
            buf: vec![0u8; 2048],
        })
    }

    fn request(&self, command: u16) -> Result<()> {
        self.sock
            .send(&rdt_request(command, 0))
            .map(|_| ())
            .map_err(|e| {
                Error::io(
                    format!("sending RDT command 0x{command:04x} to {}", self.peer),
                    e,
                )
            })
    }

    /// Convert a record to a calibrated sample.
    pub fn calibrate(&self, r: &RdtRecord, index: u64) -> SensorSample {
        SensorSample {
            index,
            ft: std::array::from_fn(|k| {
                let cpu = if k < 3 {
                    self.cfg.counts_per_force
                } else {
                    self.cfg.counts_per_torque
                };
                f64::from(r.counts[k]) / cpu
            }),
            saturated: r.status != 0,
            status: r.status,
        }
    }
}

impl ForceSensor for NetFt {
    fn describe(&self) -> String {
        format!("net_ft {}", self.peer)
    }

    fn sample_rate_hz(&self) -> f64 {
        self.cfg.sample_rate_hz
    }

    fn start(&mut self) -> Result<()> {
        self.request(CMD_STOP)?;
        // Drain what a previous stream left in the socket buffer.
        while recv_within(&self.sock, &mut self.buf, Duration::from_millis(1))?.is_some() {}
        self.seq.reset();
        self.request(CMD_START_REALTIME)
    }

    fn next(&mut self, timeout: Duration) -> Result<SensorRead> {
        let Some(n) = recv_within(&self.sock, &mut self.buf, timeout)? else {
            return Ok(SensorRead::Nothing);
        };
        match RdtRecord::decode(&self.buf[..n]) {
            Some(r) => {
                let index = self.seq.index(r.rdt_sequence);
                Ok(SensorRead::Sample(self.calibrate(&r, index)))
            }
            None => Ok(SensorRead::Garbage(format!(
                "a {n}-byte datagram from {} (RDT records are {RDT_RECORD_LEN} bytes)",
                self.peer
            ))),
        }
    }

    fn stop(&mut self) -> Result<()> {
        self.request(CMD_STOP)
    }
}
