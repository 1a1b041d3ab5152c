//! A sensor box on a loopback UDP socket, for tests: [`StreamEmulator`] answers the RDT
//! request (start 0x0002, stop 0x0000, bias 0x0042) and streams one datagram per sample
//! at the configured rate to whoever asked; [`NetFtEmulator`] makes those datagrams
//! 36-byte RDT records. The forces come from a caller's function of the sensor's time,
//! so a test can couple them to, e.g., the firmware emulator's stroke.
//!
//! Faults for tests ([`StreamFaults`]): go silent at a time, set a status word from a
//! time, send a garbage datagram after every n-th record, drop every n-th record, jump
//! the sequence number.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::{RDT_RECORD_LEN, RdtRecord};
use crate::error::{Error, Result};
use crate::rig::sensor::{CMD_SET_BIAS, CMD_START_REALTIME, CMD_STOP, parse_rdt_request};

/// The true load on the sensor at sensor time `t_s` (s since streaming started):
/// Fx Fy Fz (N), Tx Ty Tz (N·m).
pub type LoadFn = Box<dyn FnMut(f64) -> [f64; 6] + Send>;

/// Faults to inject, in seconds of stream time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StreamFaults {
    /// Stop sending at this time (the stream is lost).
    pub silent_after_s: Option<f64>,
    /// From this time on every record carries this status word.
    pub status_after_s: Option<(f64, u32)>,
    /// After every n-th record, also send a malformed datagram.
    pub garbage_every: Option<u64>,
    /// Skip (never send) every n-th record: lost packets.
    pub drop_every: Option<u64>,
    /// From this time on, add this to every sample's sequence number (a jump, as if
    /// that many samples were lost at once).
    pub seq_jump: Option<(f64, u64)>,
}

/// What the emulator has done (for tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StreamStats {
    /// Start requests received.
    pub starts: u64,
    /// Stop requests received.
    pub stops: u64,
    /// Bias requests received.
    pub biases: u64,
    /// Datagrams that were not a valid request.
    pub bad_requests: u64,
    /// Sample datagrams sent.
    pub sent: u64,
    /// Garbage datagrams sent.
    pub garbage_sent: u64,
}

/// Makes the datagram of sample `k` at time `t_s` with the load `ft` and status word.
pub type PacketFn = Box<dyn FnMut(u64, [f64; 6], u32) -> Vec<u8> + Send>;

/// A generic streaming sensor box on `127.0.0.1:0`; stops when dropped.
pub struct StreamEmulator {
    addr: SocketAddr,
    shutdown: Arc<AtomicBool>,
    stats: Arc<Mutex<StreamStats>>,
    streaming: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for StreamEmulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamEmulator")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl StreamEmulator {
    /// Bind and start. `rate_hz` samples per second, each datagram made by `packet` from
    /// the load `load` at that sample's time.
    pub fn spawn(
        rate_hz: f64,
        faults: StreamFaults,
        mut load: LoadFn,
        mut packet: PacketFn,
    ) -> Result<Self> {
        if !(rate_hz.is_finite() && (1.0..=20_000.0).contains(&rate_hz)) {
            return Err(Error::config(
                "emulator.rate_hz",
                format!("{rate_hz} is outside [1, 20000]"),
            ));
        }
        let sock = UdpSocket::bind("127.0.0.1:0")
            .map_err(|e| Error::io("binding the sensor emulator", e))?;
        let addr = sock
            .local_addr()
            .map_err(|e| Error::io("sensor emulator address", e))?;
        sock.set_read_timeout(Some(Duration::from_micros(500)))
            .map_err(|e| Error::io("sensor emulator timeout", e))?;
        let shutdown = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(StreamStats::default()));
        let streaming = Arc::new(AtomicU64::new(0));
        let (stop2, stats2, streaming2) = (shutdown.clone(), stats.clone(), streaming.clone());
        let thread = std::thread::Builder::new()
            .name("sensor-emulator".into())
            .spawn(move || {
                let mut buf = [0u8; 64];
                let mut client: Option<(SocketAddr, Instant)> = None;
                let mut k: u64 = 0;
                let mut bias = [0.0; 6];
                let mut last = [0.0; 6];
                let st = |f: &dyn Fn(&mut StreamStats)| {
                    f(&mut stats2.lock().unwrap_or_else(|p| p.into_inner()))
                };
                while !stop2.load(Ordering::SeqCst) {
                    if let Ok((n, from)) = sock.recv_from(&mut buf) {
                        match parse_rdt_request(&buf[..n]) {
                            Some((CMD_START_REALTIME, _)) => {
                                client = Some((from, Instant::now()));
                                k = 0;
                                streaming2.store(1, Ordering::SeqCst);
                                st(&|s| s.starts += 1);
                            }
                            Some((CMD_STOP, _)) => {
                                client = None;
                                streaming2.store(0, Ordering::SeqCst);
                                st(&|s| s.stops += 1);
                            }
                            Some((CMD_SET_BIAS, _)) => {
                                bias = last;
                                st(&|s| s.biases += 1);
                            }
                            _ => st(&|s| s.bad_requests += 1),
                        }
                    }
                    let Some((to, t0)) = client else { continue };
                    let now_s = t0.elapsed().as_secs_f64();
                    while (k as f64) / rate_hz <= now_s {
                        let t = k as f64 / rate_hz;
                        if faults.silent_after_s.is_some_and(|s| t >= s) {
                            k += 1;
                            continue;
                        }
                        last = load(t);
                        let ft: [f64; 6] = std::array::from_fn(|c| last[c] - bias[c]);
                        let status = match faults.status_after_s {
                            Some((s, word)) if t >= s => word,
                            _ => 0,
                        };
                        let seq = match faults.seq_jump {
                            Some((s, jump)) if t >= s => k + jump,
                            _ => k,
                        };
                        let p = packet(seq, ft, status);
                        let dropped = faults
                            .drop_every
                            .is_some_and(|d| d > 0 && (k + 1).is_multiple_of(d));
                        if !dropped && sock.send_to(&p, to).is_ok() {
                            st(&|s| s.sent += 1);
                        }
                        if faults
                            .garbage_every
                            .is_some_and(|g| g > 0 && (k + 1).is_multiple_of(g))
                            && sock.send_to(&[0xA5; 13], to).is_ok()
                        {
                            st(&|s| s.garbage_sent += 1);
                        }
                        k += 1;
                    }
                }
            })
            .map_err(|e| Error::io("starting the sensor emulator thread", e))?;
        Ok(StreamEmulator {
            addr,
            shutdown,
            stats,
            streaming,
            thread: Some(thread),
        })
    }

    /// The address to configure as the sensor's `addr`.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// What it has done so far.
    pub fn stats(&self) -> StreamStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Is it streaming to a client now?
    pub fn is_streaming(&self) -> bool {
        self.streaming.load(Ordering::SeqCst) == 1
    }
}

impl Drop for StreamEmulator {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A Net F/T box: RDT records with counts = load × counts per unit (rounded).
#[derive(Debug)]
pub struct NetFtEmulator(pub StreamEmulator);

impl NetFtEmulator {
    /// Start a box streaming at `rate_hz` with the given scaling, load and faults.
    pub fn spawn(
        rate_hz: f64,
        counts_per_force: f64,
        counts_per_torque: f64,
        faults: StreamFaults,
        load: LoadFn,
    ) -> Result<Self> {
        let packet: PacketFn = Box::new(move |k, ft, status| {
            let counts = std::array::from_fn(|c| {
                let cpu = if c < 3 {
                    counts_per_force
                } else {
                    counts_per_torque
                };
                (ft[c] * cpu)
                    .round()
                    .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
            });
            let r = RdtRecord {
                rdt_sequence: (k + 1) as u32,
                ft_sequence: (4 * k) as u32,
                status,
                counts,
            };
            let b: [u8; RDT_RECORD_LEN] = r.encode();
            b.to_vec()
        });
        Ok(NetFtEmulator(StreamEmulator::spawn(
            rate_hz, faults, load, packet,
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
