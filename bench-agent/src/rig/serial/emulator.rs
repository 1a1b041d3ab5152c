//! A firmware emulator of the rig controller on a pseudo-terminal, for tests and for
//! trying the hardware rig's code path without hardware.
//!
//! It implements the protocol of `docs/rig-protocol.md` as the firmware must: the state
//! machine Idle → Armed → Running (→ Armed after the commanded cycles) and Fault, the ACK
//! of every command, STATUS on request and on every state change, a continuous stroke
//! position stream, the count of malformed frames, and the **watchdog**: armed or
//! running, no valid frame from the host for the ARM's watchdog period stops the actuator
//! (state Fault, fault Watchdog, a FAULT frame). Position is streamed while Armed or
//! Running. The actuator is a first-order lag `τ` on
//! the commanded waveform, stepped exactly on the position sample grid.
//!
//! The driver opens [`FirmwareEmulator::port`] as it would open `/dev/ttyACM0`.

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::frame::{Decoder, FrameCounts, encode_frame};
use super::message::{
    AckCode, ControllerState, FaultCode, MAX_POSITION_SAMPLES, Message, PROTOCOL_VERSION, Waveform,
};
use super::port::Pty;
use crate::error::{Error, Result};
use wing::stroke::Stroke;

/// The emulated firmware's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorConfig {
    /// Position sample rate, Hz, in [10, 10000]. Default 1000.
    pub position_rate_hz: f64,
    /// Samples per POSITION frame, in [1, 32]. Default 10.
    pub batch: usize,
    /// Actuator tracking lag τ, s, ≥ 0. Default 0.002.
    pub lag_s: f64,
    /// Firmware hard limit on |amplitude|, rad: SET_WAVEFORM beyond it is refused with
    /// BadArgument. Default 1.2.
    pub max_amplitude_rad: f64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            position_rate_hz: 1000.0,
            batch: 10,
            lag_s: 0.002,
            max_amplitude_rad: 1.2,
        }
    }
}

/// What the emulated firmware is doing (a snapshot for tests).
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorState {
    /// Controller state.
    pub state: ControllerState,
    /// Latched fault.
    pub fault: FaultCode,
    /// Malformed frames received from the host, by kind.
    pub rx_bad: FrameCounts,
    /// Valid frames received.
    pub rx_frames: u64,
    /// Heartbeats received.
    pub heartbeats: u64,
    /// Times the watchdog stopped the actuator.
    pub watchdog_trips: u64,
    /// Times a STOP was executed.
    pub stops: u64,
    /// The loaded waveform.
    pub waveform: Option<Waveform>,
    /// Measured (lagged) stroke angle, rad.
    pub angle_rad: f64,
    /// Commanded stroke rate, rad/s (0 unless running).
    pub commanded_rate_rad_per_s: f64,
    /// Cycles completed since the last START.
    pub cycles_done: u32,
    /// Frames that could not be written because the host was not reading.
    pub tx_dropped: u64,
}

impl EmulatorState {
    /// Is the actuator powered and moving or holding (Armed or Running)?
    pub fn actuator_powered(&self) -> bool {
        matches!(
            self.state,
            ControllerState::Armed | ControllerState::Running
        )
    }
}

struct Shared {
    state: Mutex<EmulatorState>,
    shutdown: AtomicBool,
    master: Mutex<File>,
}

fn lock(m: &Mutex<EmulatorState>) -> MutexGuard<'_, EmulatorState> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A running firmware emulator; stops when dropped.
pub struct FirmwareEmulator {
    shared: Arc<Shared>,
    port: PathBuf,
    thread: Option<JoinHandle<()>>,
    _pty_slave: File,
}

impl std::fmt::Debug for FirmwareEmulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FirmwareEmulator")
            .field("port", &self.port)
            .finish_non_exhaustive()
    }
}

impl FirmwareEmulator {
    /// Open a pty and start the firmware on its master end.
    pub fn spawn(cfg: EmulatorConfig) -> Result<FirmwareEmulator> {
        if !(cfg.position_rate_hz.is_finite() && (10.0..=10_000.0).contains(&cfg.position_rate_hz))
        {
            return Err(Error::config(
                "emulator.position_rate_hz",
                format!("{} is outside [10, 10000]", cfg.position_rate_hz),
            ));
        }
        if !(1..=MAX_POSITION_SAMPLES).contains(&cfg.batch) {
            return Err(Error::config(
                "emulator.batch",
                format!("{} is outside [1, 32]", cfg.batch),
            ));
        }
        if !(cfg.lag_s.is_finite() && cfg.lag_s >= 0.0) {
            return Err(Error::config("emulator.lag_s", "must be finite and >= 0"));
        }
        let pty = Pty::open()?;
        // Non-blocking master: a host that does not read must not stall the firmware
        // (its watchdog above all); unread output is dropped and counted.
        let fl = rustix::fs::fcntl_getfl(pty.master.as_fd())
            .map_err(|e| Error::io("pty: fcntl(F_GETFL)", e.into()))?;
        rustix::fs::fcntl_setfl(pty.master.as_fd(), fl | rustix::fs::OFlags::NONBLOCK)
            .map_err(|e| Error::io("pty: fcntl(F_SETFL, O_NONBLOCK)", e.into()))?;
        let reader = pty
            .master
            .try_clone()
            .map_err(|e| Error::io("pty: cloning the master", e))?;
        let shared = Arc::new(Shared {
            state: Mutex::new(EmulatorState {
                state: ControllerState::Idle,
                fault: FaultCode::None,
                rx_bad: FrameCounts::default(),
                rx_frames: 0,
                heartbeats: 0,
                watchdog_trips: 0,
                stops: 0,
                waveform: None,
                angle_rad: 0.0,
                commanded_rate_rad_per_s: 0.0,
                cycles_done: 0,
                tx_dropped: 0,
            }),
            shutdown: AtomicBool::new(false),
            master: Mutex::new(pty.master),
        });
        let s2 = shared.clone();
        let thread = std::thread::Builder::new()
            .name("firmware-emulator".into())
            .spawn(move || Firmware::new(cfg, s2, reader).run())
            .map_err(|e| Error::io("starting the firmware emulator thread", e))?;
        Ok(FirmwareEmulator {
            shared,
            port: pty.slave_path,
            thread: Some(thread),
            _pty_slave: pty.slave,
        })
    }

    /// The device path the driver opens.
    pub fn port(&self) -> &Path {
        &self.port
    }

    /// A snapshot of the firmware's state.
    pub fn state(&self) -> EmulatorState {
        lock(&self.shared.state).clone()
    }

    /// A handle that reads the firmware's state from another thread (e.g. a sensor
    /// emulator whose load follows the stroke).
    pub fn probe(&self) -> EmulatorProbe {
        EmulatorProbe(self.shared.clone())
    }

    /// Write raw bytes to the host, as line noise or a buggy firmware would.
    pub fn inject(&self, bytes: &[u8]) -> Result<()> {
        self.shared
            .master
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .write_all(bytes)
            .map_err(|e| Error::io("firmware emulator: injecting bytes", e))
    }
}

/// Reads a [`FirmwareEmulator`]'s state from any thread.
#[derive(Clone)]
pub struct EmulatorProbe(Arc<Shared>);

impl std::fmt::Debug for EmulatorProbe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("EmulatorProbe")
    }
}

impl EmulatorProbe {
    /// A snapshot of the firmware's state.
    pub fn state(&self) -> EmulatorState {
        lock(&self.0.state).clone()
    }
}

impl Drop for FirmwareEmulator {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The firmware's loop state.
struct Firmware {
    cfg: EmulatorConfig,
    shared: Arc<Shared>,
    reader: File,
    boot: Instant,
    watchdog: Duration,
    last_valid: Instant,
    stroke: Option<Stroke>,
    run_start_s: f64,
    run_cycles: u32,
    next_sample: u64,
    batch: Vec<f32>,
    batch_t0_us: u32,
    out_seq: u8,
}

impl Firmware {
    fn new(cfg: EmulatorConfig, shared: Arc<Shared>, reader: File) -> Self {
        let now = Instant::now();
        Firmware {
            cfg,
            shared,
            reader,
            boot: now,
            watchdog: Duration::from_millis(250),
            last_valid: now,
            stroke: None,
            run_start_s: 0.0,
            run_cycles: 0,
            next_sample: 0,
            batch: Vec::with_capacity(MAX_POSITION_SAMPLES),
            batch_t0_us: 0,
            out_seq: 0,
        }
    }

    fn send(&mut self, msg: &Message, seq: u8) {
        let frame = encode_frame(&msg.encode(seq));
        let r = self
            .shared
            .master
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .write_all(&frame);
        if r.is_err() {
            lock(&self.shared.state).tx_dropped += 1;
        }
    }

    fn status_msg(&self) -> Message {
        let st = lock(&self.shared.state);
        Message::Status {
            version: PROTOCOL_VERSION,
            state: st.state,
            fault: st.fault,
            cycles_done: st.cycles_done,
            rx_bad_frames: st.rx_bad.total() as u32,
            uptime_ms: self.boot.elapsed().as_millis() as u32,
        }
    }

    fn set_state(&mut self, state: ControllerState, fault: FaultCode) {
        {
            let mut st = lock(&self.shared.state);
            if st.state == state && st.fault == fault {
                return;
            }
            st.state = state;
            st.fault = fault;
        }
        self.out_seq = self.out_seq.wrapping_add(1);
        let m = self.status_msg();
        self.send(&m, self.out_seq);
    }

    fn state(&self) -> ControllerState {
        lock(&self.shared.state).state
    }

    fn handle(&mut self, seq: u8, msg: Message) {
        self.last_valid = Instant::now();
        lock(&self.shared.state).rx_frames += 1;
        let state = self.state();
        let code = match msg {
            Message::Heartbeat { .. } => {
                lock(&self.shared.state).heartbeats += 1;
                return;
            }
            Message::GetStatus => {
                let m = self.status_msg();
                self.send(&m, seq);
                return;
            }
            Message::SetWaveform(w) => match (state, w.to_stroke()) {
                (ControllerState::Idle, Some(s))
                    if s.validate().is_ok()
                        && f64::from(w.amplitude_rad).abs() <= self.cfg.max_amplitude_rad =>
                {
                    self.stroke = Some(s);
                    lock(&self.shared.state).waveform = Some(w);
                    AckCode::Ok
                }
                (ControllerState::Idle, _) => AckCode::BadArgument,
                _ => AckCode::BadState,
            },
            Message::Arm { watchdog_ms } => {
                if state == ControllerState::Idle && self.stroke.is_some() {
                    self.watchdog = Duration::from_millis(u64::from(watchdog_ms.clamp(20, 2000)));
                    self.send(
                        &Message::Ack {
                            acked_seq: seq,
                            code: AckCode::Ok,
                        },
                        seq,
                    );
                    self.set_state(ControllerState::Armed, FaultCode::None);
                    return;
                }
                AckCode::BadState
            }
            Message::Start { cycles } => {
                if state == ControllerState::Armed {
                    self.run_start_s = self.sample_time_s(self.next_sample);
                    self.run_cycles = cycles;
                    lock(&self.shared.state).cycles_done = 0;
                    self.send(
                        &Message::Ack {
                            acked_seq: seq,
                            code: AckCode::Ok,
                        },
                        seq,
                    );
                    self.set_state(ControllerState::Running, FaultCode::None);
                    return;
                }
                AckCode::BadState
            }
            Message::Stop => {
                lock(&self.shared.state).stops += 1;
                // Stopped first, then acknowledged, as a controller must: a host that
                // has its ACK may rely on the actuator being off.
                self.set_state(ControllerState::Idle, FaultCode::None);
                self.send(
                    &Message::Ack {
                        acked_seq: seq,
                        code: AckCode::Ok,
                    },
                    seq,
                );
                return;
            }
            // Controller-to-host types sent to the controller: a protocol error, but a
            // well-formed frame; refuse it.
            Message::Ack { .. }
            | Message::Status { .. }
            | Message::Position { .. }
            | Message::Fault { .. } => AckCode::BadArgument,
        };
        self.send(
            &Message::Ack {
                acked_seq: seq,
                code,
            },
            seq,
        );
    }

    fn sample_time_s(&self, k: u64) -> f64 {
        k as f64 / self.cfg.position_rate_hz
    }

    /// Step the actuator to position sample `k` and stream it.
    fn sample(&mut self, k: u64) {
        let t = self.sample_time_s(k);
        let dt = 1.0 / self.cfg.position_rate_hz;
        let state = self.state();
        let (cmd, rate) = match (self.stroke, state) {
            (Some(s), ControllerState::Running) => {
                let u = t - self.run_start_s;
                let done = (u / s.period_s()).floor().max(0.0) as u32;
                lock(&self.shared.state).cycles_done = done;
                if self.run_cycles > 0 && done >= self.run_cycles {
                    self.set_state(ControllerState::Armed, FaultCode::None);
                    (s.angle_rad(0.0), 0.0)
                } else {
                    (s.angle_rad(u), s.rate_rad_per_s(u))
                }
            }
            (Some(s), ControllerState::Armed) => (s.angle_rad(0.0), 0.0),
            _ => (0.0, 0.0),
        };
        let angle = {
            let mut st = lock(&self.shared.state);
            let a = if self.cfg.lag_s > 0.0 {
                st.angle_rad + (cmd - st.angle_rad) * (1.0 - (-dt / self.cfg.lag_s).exp())
            } else {
                cmd
            };
            st.angle_rad = a;
            st.commanded_rate_rad_per_s = rate;
            a
        };
        if !matches!(
            self.state(),
            ControllerState::Armed | ControllerState::Running
        ) {
            // Position is streamed while the actuator is powered only.
            self.batch.clear();
            return;
        }
        if self.batch.is_empty() {
            self.batch_t0_us = (t * 1e6).round() as u64 as u32;
        }
        self.batch.push(angle as f32);
        if self.batch.len() >= self.cfg.batch {
            let m = Message::Position {
                t0_us: self.batch_t0_us,
                dt_us: (1e6 / self.cfg.position_rate_hz).round() as u16,
                angles_rad: std::mem::take(&mut self.batch),
            };
            self.out_seq = self.out_seq.wrapping_add(1);
            self.send(&m, self.out_seq);
        }
    }

    fn run(mut self) {
        let mut dec = Decoder::new();
        let mut buf = [0u8; 1024];
        while !self.shared.shutdown.load(Ordering::SeqCst) {
            // Read whatever the host sent.
            let mut frames = Vec::new();
            match self.reader.read(&mut buf) {
                Ok(n) if n > 0 => {
                    let mut bad = Vec::new();
                    dec.feed(&buf[..n], &mut |r| match r.and_then(Message::decode) {
                        Ok(f) => frames.push(f),
                        Err(e) => bad.push(e),
                    });
                    let mut st = lock(&self.shared.state);
                    for e in bad {
                        st.rx_bad.add(e);
                    }
                }
                Ok(_) => {}
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {}
                // EIO: no slave open right now; keep running (the watchdog above all).
                Err(_) => {}
            }
            for (seq, m) in frames {
                self.handle(seq, m);
            }
            // The watchdog.
            if matches!(
                self.state(),
                ControllerState::Armed | ControllerState::Running
            ) && self.last_valid.elapsed() > self.watchdog
            {
                lock(&self.shared.state).watchdog_trips += 1;
                self.out_seq = self.out_seq.wrapping_add(1);
                self.send(
                    &Message::Fault {
                        code: FaultCode::Watchdog,
                    },
                    self.out_seq,
                );
                self.set_state(ControllerState::Fault, FaultCode::Watchdog);
            }
            // The actuator and the position stream, on the sample grid.
            let now_s = self.boot.elapsed().as_secs_f64();
            while self.sample_time_s(self.next_sample) <= now_s {
                let k = self.next_sample;
                self.sample(k);
                self.next_sample += 1;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }
}
