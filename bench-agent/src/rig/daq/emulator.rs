//! A DAQ bridge on a loopback UDP socket, for tests: the generic [`StreamEmulator`]
//! sending one bridge datagram (one sample of six gauge voltages) per sample. The
//! caller's function gives the six voltages at each time (e.g. the inverse calibration
//! of a known load).

use std::net::SocketAddr;

use super::encode_daq_packet;
use crate::error::Result;
use crate::rig::netft::emulator::{LoadFn, PacketFn, StreamEmulator, StreamFaults, StreamStats};

/// A DAQ bridge emulator.
#[derive(Debug)]
pub struct DaqEmulator(pub StreamEmulator);

impl DaqEmulator {
    /// Start a bridge streaming at `rate_hz`; `volts(t_s)` gives the six gauge voltages.
    /// A status word from `faults.status_after_s` is sent as 11 V on every channel
    /// (beyond a ±10 V input range: saturation).
    pub fn spawn(rate_hz: f64, faults: StreamFaults, volts: LoadFn) -> Result<Self> {
        let packet: PacketFn = Box::new(move |k, v, status| {
            let v: [f32; 6] = if status != 0 {
                [11.0; 6]
            } else {
                std::array::from_fn(|c| v[c] as f32)
            };
            encode_daq_packet(k as u32, &[v])
        });
        Ok(DaqEmulator(StreamEmulator::spawn(
            rate_hz, faults, volts, packet,
        )?))
    }

    /// See [`StreamEmulator::addr`].
    pub fn addr(&self) -> SocketAddr {
        self.0.addr()
    }

    /// See [`StreamEmulator::stats`].
    pub fn stats(&self) -> StreamStats {
        self.0.stats()
    }
}
