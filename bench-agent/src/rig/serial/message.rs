//! The rig-controller protocol's messages and their payload layout (protocol version 1).
//!
//! A payload is `type: u8, seq: u8, body`; every multi-byte field is little-endian, every
//! real an IEEE-754 `f32`. Host → controller types are `0x01..=0x06`, controller → host
//! types `0x81..=0x84`. The byte-by-byte table is in `docs/rig-protocol.md`; this module
//! is its reference implementation, shared by the driver and the firmware emulator.

use super::frame::{FrameError, MAX_PAYLOAD};
use wing::stroke::Stroke;

/// Protocol version, reported by the controller in [`Message::Status`].
pub const PROTOCOL_VERSION: u8 = 1;
/// Most position samples in one [`Message::Position`].
pub const MAX_POSITION_SAMPLES: usize = 32;

/// Waveform kinds of [`Message::SetWaveform`].
pub const WAVEFORM_SINUSOID: u8 = 1;
/// A rounded triangle (see `wing::stroke`).
pub const WAVEFORM_TRIANGLE: u8 = 2;

/// Controller states, as reported in [`Message::Status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ControllerState {
    /// Actuator unpowered; a waveform may be set.
    Idle = 0,
    /// Waveform loaded, actuator powered and holding the waveform's start angle;
    /// the watchdog runs.
    Armed = 1,
    /// Following the waveform; the watchdog runs.
    Running = 2,
    /// Stopped on a fault (see [`FaultCode`]); only STOP leaves it (to Idle).
    Fault = 3,
}

impl ControllerState {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => ControllerState::Idle,
            1 => ControllerState::Armed,
            2 => ControllerState::Running,
            3 => ControllerState::Fault,
            _ => return None,
        })
    }
}

/// Why the controller stopped the actuator on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FaultCode {
    /// No fault.
    None = 0,
    /// No valid frame from the host for the watchdog period while armed or running.
    Watchdog = 1,
    /// The position sensor's reading is invalid (laser out of range).
    PositionSensor = 2,
    /// |commanded − measured| exceeded the firmware's tracking limit.
    TrackingError = 3,
    /// Drive over-current or over-temperature.
    Drive = 4,
}

impl FaultCode {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => FaultCode::None,
            1 => FaultCode::Watchdog,
            2 => FaultCode::PositionSensor,
            3 => FaultCode::TrackingError,
            4 => FaultCode::Drive,
            _ => return None,
        })
    }

    /// What it means, for an operator.
    pub fn describe(self) -> &'static str {
        match self {
            FaultCode::None => "no fault",
            FaultCode::Watchdog => "watchdog: no heartbeat from the agent",
            FaultCode::PositionSensor => "position sensor reading invalid",
            FaultCode::TrackingError => "tracking error beyond the firmware's limit",
            FaultCode::Drive => "drive over-current or over-temperature",
        }
    }
}

/// Result codes of [`Message::Ack`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum AckCode {
    /// Done.
    Ok = 0,
    /// Not allowed in the current state (e.g. START while idle).
    BadState = 1,
    /// A field is outside the firmware's range (e.g. amplitude beyond its hard limit).
    BadArgument = 2,
}

impl AckCode {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => AckCode::Ok,
            1 => AckCode::BadState,
            2 => AckCode::BadArgument,
            _ => return None,
        })
    }
}

/// The waveform the controller follows (the fields of a [`Stroke`] it can drive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waveform {
    /// [`WAVEFORM_SINUSOID`] or [`WAVEFORM_TRIANGLE`].
    pub kind: u8,
    /// Frequency, Hz.
    pub frequency_hz: f32,
    /// Amplitude, rad.
    pub amplitude_rad: f32,
    /// Phase, rad.
    pub phase_rad: f32,
    /// Triangle reversal fraction (ignored for a sinusoid).
    pub smoothing: f32,
}

impl Waveform {
    /// The waveform for `stroke`; `None` for a revolving stroke (the actuator oscillates).
    pub fn from_stroke(stroke: &Stroke) -> Option<Self> {
        match *stroke {
            Stroke::Sinusoid {
                frequency_hz,
                amplitude_rad,
                phase_rad,
            } => Some(Waveform {
                kind: WAVEFORM_SINUSOID,
                frequency_hz: frequency_hz as f32,
                amplitude_rad: amplitude_rad as f32,
                phase_rad: phase_rad as f32,
                smoothing: 0.0,
            }),
            Stroke::Triangle {
                frequency_hz,
                amplitude_rad,
                phase_rad,
                smoothing,
            } => Some(Waveform {
                kind: WAVEFORM_TRIANGLE,
                frequency_hz: frequency_hz as f32,
                amplitude_rad: amplitude_rad as f32,
                phase_rad: phase_rad as f32,
                smoothing: smoothing as f32,
            }),
            Stroke::Revolve { .. } => None,
        }
    }

    /// The stroke this waveform drives (`None` for an unknown kind).
    pub fn to_stroke(&self) -> Option<Stroke> {
        let (f, a, p) = (
            f64::from(self.frequency_hz),
            f64::from(self.amplitude_rad),
            f64::from(self.phase_rad),
        );
        match self.kind {
            WAVEFORM_SINUSOID => Some(Stroke::Sinusoid {
                frequency_hz: f,
                amplitude_rad: a,
                phase_rad: p,
            }),
            WAVEFORM_TRIANGLE => Some(Stroke::Triangle {
                frequency_hz: f,
                amplitude_rad: a,
                phase_rad: p,
                smoothing: f64::from(self.smoothing),
            }),
            _ => None,
        }
    }
}

/// One message of the protocol (without its sequence byte).
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// `0x01` host → controller: load a waveform (Idle only).
    SetWaveform(Waveform),
    /// `0x02` host → controller: power the actuator and hold the start angle; the
    /// watchdog starts with the given period, ms (firmware clamps to [20, 2000]).
    Arm {
        /// Watchdog period, ms.
        watchdog_ms: u16,
    },
    /// `0x03` host → controller: follow the waveform from its t = 0 for `cycles` cycles,
    /// then return to Armed (0 = until STOP).
    Start {
        /// Cycles to run, 0 = until STOP.
        cycles: u32,
    },
    /// `0x04` host → controller: stop the actuator now (any state → Idle; clears a fault).
    Stop,
    /// `0x05` host → controller: the agent is alive (any valid frame also feeds the
    /// watchdog; the heartbeat is what the host sends when it has nothing else to say).
    Heartbeat {
        /// Host counter, increments per heartbeat.
        counter: u32,
    },
    /// `0x06` host → controller: ask for a [`Message::Status`].
    GetStatus,
    /// `0x81` controller → host: the command with sequence `seq` was executed (or not).
    Ack {
        /// The acknowledged command's sequence byte.
        acked_seq: u8,
        /// The result.
        code: AckCode,
    },
    /// `0x82` controller → host: the controller's state, sent on GET_STATUS and on every
    /// state change.
    Status {
        /// Protocol version of the firmware.
        version: u8,
        /// Current state.
        state: ControllerState,
        /// Latched fault (None unless `state` is Fault).
        fault: FaultCode,
        /// Cycles completed since the last START.
        cycles_done: u32,
        /// Malformed frames the controller has dropped since power-up.
        rx_bad_frames: u32,
        /// Controller uptime, ms.
        uptime_ms: u32,
    },
    /// `0x83` controller → host: measured stroke angles, `dt_us` apart, the first at
    /// controller time `t0_us` (µs since power-up, wrapping).
    Position {
        /// Time of the first sample, µs.
        t0_us: u32,
        /// Sample spacing, µs.
        dt_us: u16,
        /// Measured angles, rad (1..=32).
        angles_rad: Vec<f32>,
    },
    /// `0x84` controller → host: the actuator was stopped on a fault (state → Fault).
    Fault {
        /// Why.
        code: FaultCode,
    },
}

impl Message {
    /// The message type byte.
    pub fn type_byte(&self) -> u8 {
        match self {
            Message::SetWaveform(_) => 0x01,
            Message::Arm { .. } => 0x02,
            Message::Start { .. } => 0x03,
            Message::Stop => 0x04,
            Message::Heartbeat { .. } => 0x05,
            Message::GetStatus => 0x06,
            Message::Ack { .. } => 0x81,
            Message::Status { .. } => 0x82,
            Message::Position { .. } => 0x83,
            Message::Fault { .. } => 0x84,
        }
    }

    /// The payload `type, seq, body` for sequence byte `seq`.
    pub fn encode(&self, seq: u8) -> Vec<u8> {
        let mut p = vec![self.type_byte(), seq];
        match self {
            Message::SetWaveform(w) => {
                p.push(w.kind);
                for v in [w.frequency_hz, w.amplitude_rad, w.phase_rad, w.smoothing] {
                    p.extend_from_slice(&v.to_le_bytes());
                }
            }
            Message::Arm { watchdog_ms } => p.extend_from_slice(&watchdog_ms.to_le_bytes()),
            Message::Start { cycles } => p.extend_from_slice(&cycles.to_le_bytes()),
            Message::Stop | Message::GetStatus => {}
            Message::Heartbeat { counter } => p.extend_from_slice(&counter.to_le_bytes()),
            Message::Ack { acked_seq, code } => p.extend_from_slice(&[*acked_seq, *code as u8]),
            Message::Status {
                version,
                state,
                fault,
                cycles_done,
                rx_bad_frames,
                uptime_ms,
            } => {
                p.extend_from_slice(&[*version, *state as u8, *fault as u8]);
                for v in [cycles_done, rx_bad_frames, uptime_ms] {
                    p.extend_from_slice(&v.to_le_bytes());
                }
            }
            Message::Position {
                t0_us,
                dt_us,
                angles_rad,
            } => {
                let n = angles_rad.len().min(MAX_POSITION_SAMPLES);
                p.extend_from_slice(&t0_us.to_le_bytes());
                p.extend_from_slice(&dt_us.to_le_bytes());
                p.push(n as u8);
                for a in &angles_rad[..n] {
                    p.extend_from_slice(&a.to_le_bytes());
                }
            }
            Message::Fault { code } => p.push(*code as u8),
        }
        debug_assert!(p.len() <= MAX_PAYLOAD);
        p
    }

    /// Parse a CRC-checked payload into `(seq, message)`.
    pub fn decode(payload: &[u8]) -> Result<(u8, Message), FrameError> {
        let (&ty, rest) = payload.split_first().ok_or(FrameError::TooShort)?;
        let (&seq, b) = rest.split_first().ok_or(FrameError::TooShort)?;
        let f32_at = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let want = |n: usize| {
            if b.len() == n {
                Ok(())
            } else {
                Err(FrameError::BadBody)
            }
        };
        let msg = match ty {
            0x01 => {
                want(17)?;
                Message::SetWaveform(Waveform {
                    kind: b[0],
                    frequency_hz: f32_at(1),
                    amplitude_rad: f32_at(5),
                    phase_rad: f32_at(9),
                    smoothing: f32_at(13),
                })
            }
            0x02 => {
                want(2)?;
                Message::Arm {
                    watchdog_ms: u16_at(0),
                }
            }
            0x03 => {
                want(4)?;
                Message::Start { cycles: u32_at(0) }
            }
            0x04 => {
                want(0)?;
                Message::Stop
            }
            0x05 => {
                want(4)?;
                Message::Heartbeat { counter: u32_at(0) }
            }
            0x06 => {
                want(0)?;
                Message::GetStatus
            }
            0x81 => {
                want(2)?;
                Message::Ack {
                    acked_seq: b[0],
                    code: AckCode::from_u8(b[1]).ok_or(FrameError::BadBody)?,
                }
            }
            0x82 => {
                want(15)?;
                Message::Status {
                    version: b[0],
                    state: ControllerState::from_u8(b[1]).ok_or(FrameError::BadBody)?,
                    fault: FaultCode::from_u8(b[2]).ok_or(FrameError::BadBody)?,
                    cycles_done: u32_at(3),
                    rx_bad_frames: u32_at(7),
                    uptime_ms: u32_at(11),
                }
            }
            0x83 => {
                if b.len() < 7 {
                    return Err(FrameError::BadBody);
                }
                let n = b[6] as usize;
                if n == 0 || n > MAX_POSITION_SAMPLES {
                    return Err(FrameError::BadBody);
                }
                want(7 + 4 * n)?;
                Message::Position {
                    t0_us: u32_at(0),
                    dt_us: u16_at(4),
                    angles_rad: (0..n).map(|k| f32_at(7 + 4 * k)).collect(),
                }
            }
            0x84 => {
                want(1)?;
                Message::Fault {
                    code: FaultCode::from_u8(b[0]).ok_or(FrameError::BadBody)?,
                }
            }
            _ => return Err(FrameError::UnknownType),
        };
        Ok((seq, msg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_message_round_trips() {
        let all = [
            Message::SetWaveform(Waveform::from_stroke(&Stroke::default()).unwrap()),
            Message::Arm { watchdog_ms: 200 },
            Message::Start { cycles: 9 },
            Message::Stop,
            Message::Heartbeat { counter: 77 },
            Message::GetStatus,
            Message::Ack {
                acked_seq: 3,
                code: AckCode::BadState,
            },
            Message::Status {
                version: PROTOCOL_VERSION,
                state: ControllerState::Running,
                fault: FaultCode::None,
                cycles_done: 4,
                rx_bad_frames: 2,
                uptime_ms: 123_456,
            },
            Message::Position {
                t0_us: 1_000_000,
                dt_us: 1000,
                angles_rad: vec![0.1, -0.2, 0.3],
            },
            Message::Fault {
                code: FaultCode::Watchdog,
            },
        ];
        for (i, m) in all.iter().enumerate() {
            let p = m.encode(i as u8);
            assert_eq!(Message::decode(&p).unwrap(), (i as u8, m.clone()));
        }
        assert_eq!(Message::decode(&[0x42, 0]), Err(FrameError::UnknownType));
        assert_eq!(Message::decode(&[0x02, 0, 1]), Err(FrameError::BadBody));
    }
}
