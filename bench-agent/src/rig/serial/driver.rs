//! The host side of the rig-controller link: [`Controller`] sends commands and waits for
//! their ACK, collects the streamed stroke position, and heartbeats.
//!
//! A reader thread decodes frames as they arrive (malformed ones are dropped and counted
//! by kind, [`Controller::bad_frames`]) and hands messages over a channel. The heartbeat is
//! sent from [`Controller::poll`] — i.e. from the measurement loop itself, not from a
//! helper thread — so a measurement loop that hangs, or an agent that dies, stops
//! heartbeating and the firmware's watchdog stops the actuator.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::SerialConfig;
use super::frame::{Decoder, FrameCounts, encode_frame};
use super::message::{AckCode, ControllerState, FaultCode, Message, PROTOCOL_VERSION, Waveform};
use crate::error::{Error, Result};
use crate::rig::sensor::SeqUnwrap;

/// A controller's reported status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerStatus {
    /// Protocol version of the firmware.
    pub version: u8,
    /// Current state.
    pub state: ControllerState,
    /// Latched fault.
    pub fault: FaultCode,
    /// Cycles completed since the last START.
    pub cycles_done: u32,
    /// Malformed frames the controller dropped.
    pub rx_bad_frames: u32,
    /// Controller uptime, ms.
    pub uptime_ms: u32,
}

/// Something the controller sent besides ACKs, in arrival order.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerEvent {
    /// Stroke angles, `dt_s` apart, the first at controller time `t0_s` (unwrapped), and
    /// the host's receive time of the batch (s since the controller was opened).
    Position {
        /// Controller time of the first sample, s (µs counter unwrapped).
        t0_s: f64,
        /// Spacing, s.
        dt_s: f64,
        /// Angles, rad.
        angles_rad: Vec<f64>,
        /// Host time the frame arrived, s since [`Controller::open`].
        received_s: f64,
    },
    /// A status report.
    Status(ControllerStatus),
    /// The controller stopped the actuator on a fault.
    Fault(FaultCode),
}

enum Rx {
    Msg(Message, Instant),
    Closed(String),
}

/// An open link to the rig controller.
pub struct Controller {
    port: String,
    writer: File,
    rx: Receiver<Rx>,
    pending: VecDeque<ControllerEvent>,
    bad: Arc<Mutex<FrameCounts>>,
    shutdown: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    seq: u8,
    heartbeats: u32,
    heartbeat: Duration,
    timeout: Duration,
    opened: Instant,
    last_tx: Instant,
    last_rx: Instant,
    streaming: bool,
    clock: SeqUnwrap,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("port", &self.port)
            .finish_non_exhaustive()
    }
}

impl Controller {
    /// Open the port, start the reader and check the firmware answers a GET_STATUS with
    /// protocol version [`PROTOCOL_VERSION`].
    pub fn open(cfg: &SerialConfig) -> Result<Controller> {
        cfg.validate()?;
        let file = super::port::open_raw(Path::new(&cfg.port), cfg.baud)?;
        let mut reader_file = file
            .try_clone()
            .map_err(|e| Error::io(format!("cloning the handle of {}", cfg.port), e))?;
        let (tx, rx) = mpsc::channel();
        let bad = Arc::new(Mutex::new(FrameCounts::default()));
        let shutdown = Arc::new(AtomicBool::new(false));
        let (bad2, stop2) = (bad.clone(), shutdown.clone());
        let reader = std::thread::Builder::new()
            .name("rig-controller-rx".into())
            .spawn(move || {
                let mut dec = Decoder::new();
                let mut buf = [0u8; 512];
                while !stop2.load(Ordering::SeqCst) {
                    match reader_file.read(&mut buf) {
                        Ok(0) => continue, // VTIME elapsed with nothing to read
                        Ok(n) => {
                            let now = Instant::now();
                            dec.feed(&buf[..n], &mut |r| match r.and_then(Message::decode) {
                                Ok((_, m)) => {
                                    let _ = tx.send(Rx::Msg(m, now));
                                }
                                Err(e) => bad2.lock().unwrap_or_else(|p| p.into_inner()).add(e),
                            });
                        }
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(1));
                        }
                        Err(e) => {
                            let _ = tx.send(Rx::Closed(e.to_string()));
                            break;
                        }
                    }
                }
            })
            .map_err(|e| Error::io("starting the rig controller's reader thread", e))?;
        let now = Instant::now();
        let mut c = Controller {
            port: cfg.port.clone(),
            writer: file,
            rx,
            pending: VecDeque::new(),
            bad,
            shutdown,
            reader: Some(reader),
            seq: 0,
            heartbeats: 0,
            heartbeat: Duration::from_millis(u64::from(cfg.heartbeat_ms)),
            timeout: Duration::from_millis(u64::from(cfg.timeout_ms)),
            opened: now,
            last_tx: now,
            last_rx: now,
            streaming: false,
            clock: SeqUnwrap::default(),
        };
        let st = c.status()?;
        if st.version != PROTOCOL_VERSION {
            return Err(Error::Controller(format!(
                "firmware on {} speaks protocol v{}, the agent v{PROTOCOL_VERSION}",
                c.port, st.version
            )));
        }
        Ok(c)
    }

    /// The port's path.
    pub fn port(&self) -> &str {
        &self.port
    }

    /// Malformed frames received from the controller and dropped, by kind.
    pub fn bad_frames(&self) -> FrameCounts {
        *self.bad.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Seconds since [`Controller::open`] (the time base of [`ControllerEvent::Position`]).
    pub fn host_time_s(&self) -> f64 {
        self.opened.elapsed().as_secs_f64()
    }

    fn send(&mut self, msg: &Message, seq: u8) -> Result<()> {
        // One write per frame: the Due's native USB port loses data on byte-wise writes.
        let frame = encode_frame(&msg.encode(seq));
        self.writer
            .write_all(&frame)
            .and_then(|()| self.writer.flush())
            .map_err(|e| Error::ControllerTimeout(format!("writing to {}: {e}", self.port)))?;
        self.last_tx = Instant::now();
        Ok(())
    }

    fn event_of(&mut self, m: Message, at: Instant) -> Option<ControllerEvent> {
        Some(match m {
            Message::Position {
                t0_us,
                dt_us,
                angles_rad,
            } => ControllerEvent::Position {
                t0_s: self.clock.index(t0_us) as f64 * 1e-6,
                dt_s: f64::from(dt_us) * 1e-6,
                angles_rad: angles_rad.into_iter().map(f64::from).collect(),
                received_s: at.duration_since(self.opened).as_secs_f64(),
            },
            Message::Status {
                version,
                state,
                fault,
                cycles_done,
                rx_bad_frames,
                uptime_ms,
            } => ControllerEvent::Status(ControllerStatus {
                version,
                state,
                fault,
                cycles_done,
                rx_bad_frames,
                uptime_ms,
            }),
            Message::Fault { code } => ControllerEvent::Fault(code),
            // Host-to-controller types echoed back, or ACKs nobody waits for: ignored.
            _ => return None,
        })
    }

    /// Wait until `want` picks a message (others are queued as events), or time out.
    fn wait_for<T>(
        &mut self,
        what: &str,
        mut want: impl FnMut(&Message) -> Option<T>,
    ) -> Result<T> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(Rx::Msg(m, at)) => {
                    self.last_rx = at;
                    if let Some(t) = want(&m) {
                        return Ok(t);
                    }
                    if let Some(e) = self.event_of(m, at) {
                        self.pending.push_back(e);
                    }
                }
                Ok(Rx::Closed(why)) => {
                    return Err(Error::ControllerTimeout(format!(
                        "{} closed: {why}",
                        self.port
                    )));
                }
                Err(RecvTimeoutError::Timeout) => {
                    return Err(Error::ControllerTimeout(format!(
                        "no {what} from {} within {} ms",
                        self.port,
                        self.timeout.as_millis()
                    )));
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(Error::ControllerTimeout(format!(
                        "{} reader stopped",
                        self.port
                    )));
                }
            }
        }
    }

    /// Send a command and wait for its ACK; a refusal is an error naming the command.
    pub fn command(&mut self, msg: &Message) -> Result<()> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        self.send(msg, seq)?;
        let name = format!("ACK of command 0x{:02x}", msg.type_byte());
        let code = self.wait_for(&name, |m| match m {
            Message::Ack { acked_seq, code } if *acked_seq == seq => Some(*code),
            _ => None,
        })?;
        match code {
            AckCode::Ok => Ok(()),
            other => Err(Error::Controller(format!(
                "the controller refused command 0x{:02x} ({other:?})",
                msg.type_byte()
            ))),
        }
    }

    /// Ask for and return the controller's status.
    pub fn status(&mut self) -> Result<ControllerStatus> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        self.send(&Message::GetStatus, seq)?;
        let mut status = None;
        self.wait_for("STATUS", |m| {
            if let Message::Status {
                version,
                state,
                fault,
                cycles_done,
                rx_bad_frames,
                uptime_ms,
            } = *m
            {
                status = Some(ControllerStatus {
                    version,
                    state,
                    fault,
                    cycles_done,
                    rx_bad_frames,
                    uptime_ms,
                });
                Some(())
            } else {
                None
            }
        })?;
        status.ok_or_else(|| Error::Controller("no status".into()))
    }

    /// Load `waveform` (the controller must be Idle).
    pub fn set_waveform(&mut self, waveform: Waveform) -> Result<()> {
        self.command(&Message::SetWaveform(waveform))
    }

    /// Power the actuator and start the firmware's watchdog with period `watchdog_ms`.
    pub fn arm(&mut self, watchdog_ms: u16) -> Result<()> {
        self.command(&Message::Arm { watchdog_ms })?;
        self.streaming = true;
        self.last_rx = Instant::now();
        Ok(())
    }

    /// Start the waveform for `cycles` cycles (0 = until STOP).
    pub fn start(&mut self, cycles: u32) -> Result<()> {
        self.command(&Message::Start { cycles })
    }

    /// Stop the actuator (any state → Idle).
    pub fn stop(&mut self) -> Result<()> {
        self.streaming = false;
        self.command(&Message::Stop)
    }

    /// Heartbeat if one is due, and return the events received since the last call.
    /// Errors if the link closed, or, armed or running, the controller has been silent
    /// for the timeout (it streams its position then, so silence means it is gone).
    pub fn poll(&mut self) -> Result<Vec<ControllerEvent>> {
        if self.last_tx.elapsed() >= self.heartbeat {
            self.heartbeats = self.heartbeats.wrapping_add(1);
            let hb = Message::Heartbeat {
                counter: self.heartbeats,
            };
            self.send(&hb, 0)?;
        }
        loop {
            match self.rx.try_recv() {
                Ok(Rx::Msg(m, at)) => {
                    self.last_rx = at;
                    if let Some(e) = self.event_of(m, at) {
                        self.pending.push_back(e);
                    }
                }
                Ok(Rx::Closed(why)) => {
                    return Err(Error::ControllerTimeout(format!(
                        "{} closed: {why}",
                        self.port
                    )));
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    return Err(Error::ControllerTimeout(format!(
                        "{} reader stopped",
                        self.port
                    )));
                }
            }
        }
        if self.streaming && self.pending.is_empty() && self.last_rx.elapsed() > self.timeout {
            return Err(Error::ControllerTimeout(format!(
                "{} silent for {} ms",
                self.port,
                self.last_rx.elapsed().as_millis()
            )));
        }
        Ok(self.pending.drain(..).collect())
    }
}

impl Drop for Controller {
    fn drop(&mut self) {
        // Best effort: never leave the actuator moving behind a closed link.
        let _ = self.send(&Message::Stop, 0);
        self.shutdown.store(true, Ordering::SeqCst);
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}
