//! Links between this network namespace and a fresh one for workers, for tests of real
//! network faults (`tests/tests/partition.rs`).
//!
//! A [`Link`] is a namespace for the workers joined to this one by a point-to-point
//! link whose two ends hold the only addresses the farm uses (10.231.K.1 here,
//! 10.231.K.2 there; no loopback between them). It is one of two kinds:
//!
//! - [`Link::veth`]: a veth pair, the kernel's own wire: no delay, no loss;
//! - [`Link::emulated`]: two TUN devices, one at each end, and a delay-and-loss
//!   emulator in this process between them ([`Shape`]): every IP packet one end sends
//!   is read by the emulator, dropped with a seeded probability, or written to the
//!   other end after a fixed one-way delay, in order (FIFO per direction, like netem
//!   without jitter). The kernels' TCP sees genuine delay and loss and recovers by
//!   itself. It stands in for `tc qdisc ... netem`, which the kernels this project's CI
//!   runs on do not have (no `sch_netem`, no modules to load).
//!
//! Either link is cut by taking the workers' end down ([`Link::cut`]): their packets
//! fail at once, the coordinator's go nowhere. Everything is removed on drop: the
//! emulator stops, its TUN devices close (and vanish), the veth pair and the namespace
//! are deleted. Needs root and iproute2.

use std::net::{SocketAddr, TcpStream};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tun_rs::{DeviceBuilder, InterruptEvent, SyncDevice};

use crate::process::{Proc, worker_command};
use crate::rng::SplitMix64;
use crate::{Error, Result};

/// Run a command to the end; its stderr in the error if it fails.
pub fn sh(program: &str, args: &[&str]) -> Result<()> {
    let out = Command::new(program)
        .args(args)
        .output()
        .map_err(|source| Error::Io {
            what: format!("run {program} (iproute2 is needed)"),
            source,
        })?;
    if out.status.success() {
        return Ok(());
    }
    Err(Error::Process(format!(
        "{program} {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    )))
}

/// Why this process cannot make links, if it cannot: they need root.
pub fn cannot_make_links() -> Option<String> {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let uid = status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().next().map(str::to_string));
    match uid.as_deref() {
        Some("0") => None,
        Some(uid) => Some(format!(
            "network namespaces need root (uid {uid}); CI runs as root"
        )),
        None => Some("cannot read this process's uid".into()),
    }
}

/// What an emulated link does to every packet, each direction alike.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// Fixed delay from one end to the other (half the round trip).
    pub one_way_delay: Duration,
    /// Probability that a packet is dropped, drawn independently per packet.
    pub loss: f64,
    /// Seed of the drops (each direction its own stream).
    pub seed: u64,
}

impl Shape {
    /// The link: 20 ms round trip, 1 % loss.
    pub fn rtt_20_ms_loss_1_percent(seed: u64) -> Shape {
        Shape {
            one_way_delay: Duration::from_millis(10),
            loss: 0.01,
            seed,
        }
    }
}

/// A namespace for the workers and the link to it; removed on drop.
pub struct Link {
    /// The workers' namespace.
    pub ns: String,
    /// This namespace's end of the link.
    pub host_if: String,
    /// The workers' end, in `ns`.
    pub ns_if: String,
    /// The address of this end.
    pub host_ip: String,
    /// The address of the workers' end.
    pub ns_ip: String,
    /// The emulator between the two ends of an emulated link.
    emulator: Option<Emulator>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("ns", &self.ns)
            .field("host_ip", &self.host_ip)
            .field("ns_ip", &self.ns_ip)
            .field("emulated", &self.emulator.is_some())
            .finish()
    }
}

impl Link {
    /// The names and addresses of link number `k` (each test its own, so tests can run
    /// at once); nothing made yet.
    fn named(k: u8) -> Link {
        let id = std::process::id() % 100_000;
        Link {
            ns: format!("ffw-{id}-{k}"),
            host_if: format!("ffh{id}{k}"),
            ns_if: format!("ffn{id}{k}"),
            host_ip: format!("10.231.{k}.1"),
            ns_ip: format!("10.231.{k}.2"),
            emulator: None,
        }
    }

    /// Link number `k`: a veth pair.
    pub fn veth(k: u8) -> Result<Link> {
        let link = Link::named(k);
        sh("ip", &["netns", "add", &link.ns])?;
        let (h, n) = (&link.host_if, &link.ns_if);
        sh("ip", &["link", "add", h, "type", "veth", "peer", "name", n])?;
        sh("ip", &["link", "set", n, "netns", &link.ns])?;
        let (h, n) = (format!("{}/24", link.host_ip), format!("{}/24", link.ns_ip));
        link.address_ends(&[&h], &[&n])?;
        Ok(link)
    }

    /// Link number `k`: two TUN devices with the emulator between them, shaping both
    /// directions by `shape`.
    pub fn emulated(k: u8, shape: Shape) -> Result<Link> {
        let mut link = Link::named(k);
        sh("ip", &["netns", "add", &link.ns])?;
        let host = open_tun(&link.host_if)?;
        let workers = open_tun(&link.ns_if)?;
        // The device keeps its file descriptor when it changes namespace.
        sh("ip", &["link", "set", &link.ns_if, "netns", &link.ns])?;
        link.emulator = Some(Emulator::start(host, workers, shape)?);
        let (h, n) = (link.host_ip.clone(), link.ns_ip.clone());
        link.address_ends(&[&h, "peer", &n], &[&n, "peer", &h])?;
        Ok(link)
    }

    /// Give each end its address (`host`, `ns`: the arguments of `ip addr add` before
    /// `dev`) and bring both ends and the namespace's loopback up.
    fn address_ends(&self, host: &[&str], ns: &[&str]) -> Result<()> {
        let mut args = vec!["addr", "add"];
        args.extend_from_slice(host);
        args.extend(["dev", &self.host_if]);
        sh("ip", &args)?;
        sh("ip", &["link", "set", &self.host_if, "mtu", "1500", "up"])?;
        let mut args = vec!["ip", "addr", "add"];
        args.extend_from_slice(ns);
        args.extend(["dev", &self.ns_if]);
        self.in_ns(&args)?;
        self.in_ns(&["ip", "link", "set", &self.ns_if, "mtu", "1500", "up"])?;
        self.in_ns(&["ip", "link", "set", "lo", "up"])
    }

    /// Run `args` in the workers' namespace.
    fn in_ns(&self, args: &[&str]) -> Result<()> {
        let mut all = vec!["netns", "exec", &self.ns];
        all.extend_from_slice(args);
        sh("ip", &all)
    }

    /// Cut the link: the workers' end goes down.
    pub fn cut(&self) -> Result<()> {
        self.in_ns(&["ip", "link", "set", &self.ns_if, "down"])
    }

    /// Heal it.
    pub fn heal(&self) -> Result<()> {
        self.in_ns(&["ip", "link", "set", &self.ns_if, "up"])
    }

    /// A worker of capacity 2 in the namespace dialling `coordinator`.
    pub fn worker(&self, coordinator: &str, name: &str) -> Result<Proc> {
        self.worker_with_args(coordinator, name, &[])
    }

    /// [`Link::worker`] with more `flapfarm-worker` arguments.
    pub fn worker_with_args(&self, coordinator: &str, name: &str, args: &[&str]) -> Result<Proc> {
        let w = worker_command();
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.ns]);
        cmd.arg(w.get_program());
        cmd.args(w.get_args());
        cmd.args(["--coordinator", coordinator, "--name", name]);
        cmd.args(["--capacity", "2", "--backoff-max-ms", "1000"]);
        cmd.args(args);
        cmd.stdout(std::process::Stdio::null());
        Proc::spawn(format!("worker {name}"), cmd)
    }

    /// The round trip to the workers' end, the median of `n` probes: each is a TCP
    /// connection attempt to a port nobody listens on there, refused by the workers'
    /// kernel (SYN there, RST back; a probe whose SYN or RST is lost waits for the SYN's
    /// retransmission and lands above the median).
    pub fn round_trip(&self, n: usize) -> Result<Duration> {
        let to: SocketAddr = format!("{}:9", self.ns_ip)
            .parse()
            .map_err(|e| Error::Process(format!("address of {}: {e}", self.ns_ip)))?;
        let mut times = Vec::with_capacity(n);
        for _ in 0..n {
            let started = Instant::now();
            match TcpStream::connect_timeout(&to, Duration::from_secs(5)) {
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    times.push(started.elapsed());
                }
                other => {
                    return Err(Error::Process(format!(
                        "probe of {to}: expected a refusal, got {other:?}"
                    )));
                }
            }
        }
        times.sort();
        times
            .get(n / 2)
            .copied()
            .ok_or_else(|| Error::Process("no round-trip probe".into()))
    }

    /// What the emulator has done so far (`None` on a veth link).
    pub fn emulator_counts(&self) -> Option<EmulatorCounts> {
        self.emulator.as_ref().map(Emulator::counts)
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        // The emulator first: closing its TUN devices removes them.
        self.emulator.take();
        let _ = Command::new("ip")
            .args(["link", "del", &self.host_if])
            .output();
        let _ = Command::new("ip").args(["netns", "del", &self.ns]).output();
    }
}

/// A TUN device named `name` (IP packets, no packet-information header), down and
/// without addresses; removed when its file descriptor closes.
fn open_tun(name: &str) -> Result<SyncDevice> {
    DeviceBuilder::new()
        .name(name)
        .packet_information(false)
        .build_sync()
        .map_err(|source| Error::Io {
            what: format!("open TUN device {name} (/dev/net/tun)"),
            source,
        })
}

/// Packets the emulator has seen, both directions added.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmulatorCounts {
    /// Packets delivered to the other end after the delay.
    pub forwarded: u64,
    /// Packets dropped at random.
    pub dropped: u64,
}

/// The emulator's two directions: per direction one thread reads packets and drops
/// some, another writes the rest once their delay has passed.
struct Emulator {
    stop: Arc<InterruptEvent>,
    threads: Vec<JoinHandle<()>>,
    forwarded: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

/// A packet on its way, and when it arrives.
struct InFlight {
    due: Instant,
    packet: Vec<u8>,
}

impl Emulator {
    /// Carry packets between `a` and `b` by `shape` until dropped.
    fn start(a: SyncDevice, b: SyncDevice, shape: Shape) -> Result<Emulator> {
        let stop = Arc::new(InterruptEvent::new().map_err(|source| Error::Io {
            what: "make the emulator's stop event".into(),
            source,
        })?);
        let mut emulator = Emulator {
            stop,
            threads: Vec::new(),
            forwarded: Arc::new(AtomicU64::new(0)),
            dropped: Arc::new(AtomicU64::new(0)),
        };
        let (a, b) = (Arc::new(a), Arc::new(b));
        emulator.direction(a.clone(), b.clone(), shape, shape.seed)?;
        emulator.direction(b, a, shape, shape.seed ^ 0x5bd1_e995)?;
        Ok(emulator)
    }

    /// Start the two threads carrying packets from `from` to `to`, drops seeded by `seed`.
    fn direction(
        &mut self,
        from: Arc<SyncDevice>,
        to: Arc<SyncDevice>,
        shape: Shape,
        seed: u64,
    ) -> Result<()> {
        let (tx, rx) = mpsc::channel::<InFlight>();
        let (stop, dropped) = (self.stop.clone(), self.dropped.clone());
        let reader = move || read_side(&from, &stop, tx, shape, seed, &dropped);
        let forwarded = self.forwarded.clone();
        let writer = move || write_side(&to, rx, &forwarded);
        for (name, f) in [
            ("link-read", Box::new(reader) as Box<dyn FnOnce() + Send>),
            ("link-write", Box::new(writer)),
        ] {
            let handle = std::thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(|source| Error::Io {
                    what: "start an emulator thread".into(),
                    source,
                })?;
            self.threads.push(handle);
        }
        Ok(())
    }

    fn counts(&self) -> EmulatorCounts {
        EmulatorCounts {
            forwarded: self.forwarded.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        // Stops the readers; each writer ends when its reader drops the channel.
        let _ = self.stop.trigger();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Read packets from `from` until `stop`: drop each with probability `shape.loss`,
/// send the others on with the time they are due at the other end.
fn read_side(
    from: &SyncDevice,
    stop: &InterruptEvent,
    tx: mpsc::Sender<InFlight>,
    shape: Shape,
    seed: u64,
    dropped: &AtomicU64,
) {
    let mut rng = SplitMix64::new(seed);
    let mut buf = vec![0u8; 65_536];
    loop {
        let n = match from.recv_intr(&mut buf, stop) {
            Ok(n) => n,
            Err(_) if stop.is_trigger() => return,
            // A signal, or the device down for a moment: try again shortly.
            Err(_) => {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
        };
        if rng.next_f64() < shape.loss {
            dropped.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        let due = Instant::now() + shape.one_way_delay;
        let packet = buf[..n].to_vec();
        if tx.send(InFlight { due, packet }).is_err() {
            return;
        }
    }
}

/// Write the packets from `rx` to `to`, each when it is due, in order. A write that
/// fails (the end taken down: a cut) loses the packet, as a wire would.
fn write_side(to: &SyncDevice, rx: mpsc::Receiver<InFlight>, forwarded: &AtomicU64) {
    for p in rx {
        let wait = p.due.saturating_duration_since(Instant::now());
        if !wait.is_zero() {
            std::thread::sleep(wait);
        }
        if to.send(&p.packet).is_ok() {
            forwarded.fetch_add(1, Ordering::Relaxed);
        }
    }
}
