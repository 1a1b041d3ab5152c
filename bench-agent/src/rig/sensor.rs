//! What the hardware rig needs from a force/torque sensor driver ([`ForceSensor`]), and
//! the UDP request both stream drivers send.
//!
//! A driver yields samples one at a time, each with its index on the sensor's own sample
//! clock (the Net F/T's RDT sequence, the DAQ bridge's sample counter), so the rig can
//! place them on a uniform time grid and notice lost ones.

use std::time::Duration;

use crate::error::Result;

/// One calibrated sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    /// Index on the sensor's sample clock (consecutive samples differ by 1).
    pub index: u64,
    /// Fx Fy Fz (N), Tx Ty Tz (N·m), sensor frame.
    pub ft: [f64; 6],
    /// The sensor reported saturation or an error for this sample.
    pub saturated: bool,
    /// The sensor's raw status word (0 when healthy), for the error message.
    pub status: u32,
}

/// What one read of a sensor gave.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorRead {
    /// A sample.
    Sample(SensorSample),
    /// A packet that could not be used, and why (counted by the rig's guard).
    Garbage(String),
    /// Nothing within the timeout.
    Nothing,
}

/// A streaming force/torque sensor.
pub trait ForceSensor: Send {
    /// Human-readable name, e.g. `net_ft 192.168.1.1:49152`.
    fn describe(&self) -> String;
    /// Sample rate, Hz.
    fn sample_rate_hz(&self) -> f64;
    /// Start streaming (discarding anything buffered from before).
    fn start(&mut self) -> Result<()>;
    /// The next sample, waiting at most `timeout`.
    fn next(&mut self, timeout: Duration) -> Result<SensorRead>;
    /// Stop streaming (idempotent).
    fn stop(&mut self) -> Result<()>;
}

/// The 8-byte request of the RDT protocol (also used by the DAQ bridge):
/// `u16 0x1234, u16 command, u32 sample count`, big-endian.
pub fn rdt_request(command: u16, count: u32) -> [u8; 8] {
    let mut r = [0u8; 8];
    r[..2].copy_from_slice(&0x1234u16.to_be_bytes());
    r[2..4].copy_from_slice(&command.to_be_bytes());
    r[4..].copy_from_slice(&count.to_be_bytes());
    r
}

/// Parse an RDT-style request: `(command, count)`, or `None` if it is not one.
pub fn parse_rdt_request(b: &[u8]) -> Option<(u16, u32)> {
    if b.len() != 8 || b[..2] != 0x1234u16.to_be_bytes() {
        return None;
    }
    Some((
        u16::from_be_bytes([b[2], b[3]]),
        u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
    ))
}

/// RDT command: stop streaming.
pub const CMD_STOP: u16 = 0x0000;
/// RDT command: start real-time streaming.
pub const CMD_START_REALTIME: u16 = 0x0002;
/// RDT command: set the software bias (tare) in the box.
pub const CMD_SET_BIAS: u16 = 0x0042;

/// Unwraps a 32-bit wrapping sequence number into a monotonic 64-bit index.
#[derive(Debug, Default, Clone)]
pub struct SeqUnwrap {
    last: Option<u32>,
    high: u64,
}

impl SeqUnwrap {
    /// The 64-bit index of `seq` (a jump back by more than half the range is a wrap).
    pub fn index(&mut self, seq: u32) -> u64 {
        if let Some(prev) = self.last
            && seq < prev
            && prev - seq > u32::MAX / 2
        {
            self.high += 1 << 32;
        }
        self.last = Some(seq);
        self.high + u64::from(seq)
    }

    /// Forget the history (a new stream).
    pub fn reset(&mut self) {
        *self = SeqUnwrap::default();
    }
}
