//! Spawning the real binaries, each behind a guard.
//!
//! A [`Proc`] owns a child process and kills it (SIGKILL) when dropped, so a failing
//! test leaves no coordinator or worker behind. Its stderr goes to a temporary file
//! whose tail is quoted in every error, so a failure shows the process's own words.
//!
//! [`Coordinator::start`] runs `flapfarm coordinator --listen ADDR --db DB` and reads
//! the address it serves on from its one stdout line
//! (`flapfarm coordinator listening on 127.0.0.1:PORT`); [`start_worker`] runs a worker
//! that dials it.

use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::net::SocketAddr;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::{Error, Result, binary};

/// A child process that is killed when this guard is dropped.
#[derive(Debug)]
pub struct Proc {
    name: String,
    child: Child,
    stderr: tempfile::NamedTempFile,
    exited: Option<ExitStatus>,
    /// The lines of its stdout so far, when [`Proc::spawn_announcing`] read them.
    stdout_lines: Option<std::sync::Arc<std::sync::Mutex<StdoutLines>>>,
}

/// What a reader thread collected from a child's stdout.
#[derive(Debug, Default)]
struct StdoutLines {
    lines: Vec<String>,
    closed: bool,
}

impl Proc {
    /// Spawn `command` (stdin closed, stderr to a temp file; stdout as the command has
    /// it, default inherited) under the display name `name`.
    pub fn spawn(name: impl Into<String>, mut command: Command) -> Result<Proc> {
        let name = name.into();
        let stderr = tempfile::NamedTempFile::new().map_err(|source| Error::Io {
            what: format!("create the stderr file of {name}"),
            source,
        })?;
        let err_handle = stderr.reopen().map_err(|source| Error::Io {
            what: format!("open the stderr file of {name}"),
            source,
        })?;
        command.stdin(Stdio::null()).stderr(Stdio::from(err_handle));
        let child = command.spawn().map_err(|source| Error::Io {
            what: format!("spawn {name} ({command:?})"),
            source,
        })?;
        Ok(Proc {
            name,
            child,
            stderr,
            exited: None,
            stdout_lines: None,
        })
    }

    /// [`Proc::spawn`] with stdout piped to a thread that keeps every line (so the pipe
    /// never fills), for [`Proc::wait_ready`]: servers asked to bind port 0 announce
    /// where they listen with a ready line (`flapfarm ROLE listening on ADDR`).
    pub fn spawn_announcing(name: impl Into<String>, mut command: Command) -> Result<Proc> {
        command.stdout(Stdio::piped());
        let mut proc = Proc::spawn(name, command)?;
        let stdout = proc
            .child
            .stdout
            .take()
            .ok_or_else(|| Error::Process(format!("{}: stdout is not piped", proc.name)))?;
        let collected = std::sync::Arc::new(std::sync::Mutex::new(StdoutLines::default()));
        let sink = collected.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                sink.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .lines
                    .push(line);
            }
            sink.lock().unwrap_or_else(|e| e.into_inner()).closed = true;
        });
        proc.stdout_lines = Some(collected);
        Ok(proc)
    }

    /// The address of the first ready line of `role` on the process's stdout (see
    /// `flapfarm_rpc::ready`), waiting up to `timeout`. An error, with the stderr tail,
    /// if the process exits or closes stdout first.
    pub fn wait_ready(&mut self, role: &str, timeout: Duration) -> Result<SocketAddr> {
        let lines = self.stdout_lines.clone().ok_or_else(|| {
            Error::Process(format!("{}: not spawned with spawn_announcing", self.name))
        })?;
        let deadline = Instant::now() + timeout;
        loop {
            let closed = {
                let got = lines.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(addr) = got
                    .lines
                    .iter()
                    .find_map(|l| flapfarm_rpc::ready::parse(role, l))
                {
                    return Ok(addr);
                }
                got.closed
            };
            if closed || self.try_exit_status().is_some() {
                let _ = self.wait_timeout(Duration::from_secs(5));
                let status = self.try_exit_status();
                return Err(Error::Process(format!(
                    "{} exited ({status:?}) before it said where its {role} listens; stderr:\n{}",
                    self.name,
                    self.stderr_tail()
                )));
            }
            if Instant::now() >= deadline {
                return Err(Error::Timeout {
                    what: format!(
                        "the {role} ready line of {}; stderr:\n{}",
                        self.name,
                        self.stderr_tail()
                    ),
                    seconds: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The display name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The child, e.g. to take its stdout.
    pub fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }

    /// SIGKILL the process and reap it.
    pub fn kill(&mut self) -> Result<ExitStatus> {
        if let Some(s) = self.try_exit_status() {
            return Ok(s);
        }
        self.child.kill().map_err(|source| Error::Io {
            what: format!("SIGKILL {}", self.name),
            source,
        })?;
        let status = self.child.wait().map_err(|source| Error::Io {
            what: format!("wait for {}", self.name),
            source,
        })?;
        self.exited = Some(status);
        Ok(status)
    }

    /// Send SIGTERM (through `kill -TERM`, this crate forbids `unsafe`); returns at once.
    pub fn terminate(&mut self) -> Result<()> {
        if self.try_exit_status().is_some() {
            return Ok(());
        }
        let status = Command::new("kill")
            .arg("-TERM")
            .arg(self.pid().to_string())
            .status()
            .map_err(|source| Error::Io {
                what: format!("SIGTERM {}", self.name),
                source,
            })?;
        if status.success() {
            Ok(())
        } else {
            Err(Error::Process(format!(
                "kill -TERM {} ({}) failed",
                self.pid(),
                self.name
            )))
        }
    }

    /// The exit status if the process has exited (reaping it), else `None`.
    pub fn try_exit_status(&mut self) -> Option<ExitStatus> {
        if self.exited.is_none() {
            self.exited = self.child.try_wait().ok().flatten();
        }
        self.exited
    }

    /// Wait up to `timeout` for the process to exit; its status, or a timeout error.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Result<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_exit_status() {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(Error::Timeout {
                    what: format!("{} to exit; stderr:\n{}", self.name, self.stderr_tail()),
                    seconds: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The last 4 KiB of the process's stderr (lossy UTF-8).
    pub fn stderr_tail(&self) -> String {
        let mut f = match self.stderr.reopen() {
            Ok(f) => f,
            Err(e) => return format!("(stderr unreadable: {e})"),
        };
        let len = f.metadata().map(|m| m.len()).unwrap_or(0);
        let _ = f.seek(SeekFrom::Start(len.saturating_sub(4096)));
        let mut buf = Vec::new();
        let _ = f.read_to_end(&mut buf);
        String::from_utf8_lossy(&buf).into_owned()
    }

    /// The whole stderr so far (lossy UTF-8).
    pub fn stderr_all(&self) -> String {
        std::fs::read(self.stderr.path())
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.try_exit_status().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// How to start a coordinator.
#[derive(Debug, Clone)]
pub struct CoordinatorOptions {
    /// The store: a SQLite path or a postgres:// URL.
    pub db: String,
    /// Address to listen on; default `127.0.0.1:0` (any free port).
    pub listen: String,
    /// `--lease-timeout-ms`, if set.
    pub lease_timeout_ms: Option<u64>,
    /// More arguments, appended.
    pub extra_args: Vec<String>,
    /// Environment variables to set (e.g. `RUST_LOG`).
    pub env: Vec<(String, String)>,
}

impl CoordinatorOptions {
    /// Listen on any free loopback port, store in `db`, defaults otherwise.
    pub fn new(db: impl Into<String>) -> Self {
        CoordinatorOptions {
            db: db.into(),
            listen: "127.0.0.1:0".into(),
            lease_timeout_ms: None,
            extra_args: Vec::new(),
            env: Vec::new(),
        }
    }

    /// With `--lease-timeout-ms ms`.
    pub fn lease_timeout_ms(mut self, ms: u64) -> Self {
        self.lease_timeout_ms = Some(ms);
        self
    }

    /// Listening on `addr` (e.g. the port of a coordinator that was killed).
    pub fn listen(mut self, addr: SocketAddr) -> Self {
        self.listen = addr.to_string();
        self
    }
}

/// A running `flapfarm coordinator`.
#[derive(Debug)]
pub struct Coordinator {
    /// The process.
    pub proc: Proc,
    /// Where it serves.
    pub addr: SocketAddr,
    /// How it was started.
    pub options: CoordinatorOptions,
}

impl Coordinator {
    /// Start a coordinator and wait (up to 60 s) for its "listening on" line.
    ///
    /// When `options.listen` names a fixed port that is still held by a process just
    /// killed, the bind can fail for a moment: a start that exits before printing its
    /// line is tried again, for up to 10 s.
    pub fn start(options: CoordinatorOptions) -> Result<Coordinator> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            match Self::start_once(&options) {
                Ok(c) => return Ok(c),
                Err(StartError::ExitedEarly(_))
                    if Instant::now() < deadline && !options.listen.ends_with(":0") =>
                {
                    std::thread::sleep(Duration::from_millis(100));
                }
                Err(StartError::ExitedEarly(msg)) => return Err(Error::Process(msg)),
                Err(StartError::Other(e)) => return Err(e),
            }
        }
    }

    fn start_once(options: &CoordinatorOptions) -> std::result::Result<Coordinator, StartError> {
        let mut cmd = Command::new(binary("flapfarm"));
        cmd.arg("coordinator")
            .arg("--listen")
            .arg(&options.listen)
            .arg("--db")
            .arg(&options.db);
        if let Some(ms) = options.lease_timeout_ms {
            cmd.arg("--lease-timeout-ms").arg(ms.to_string());
        }
        cmd.args(&options.extra_args);
        for (k, v) in &options.env {
            cmd.env(k, v);
        }
        let mut proc = Proc::spawn_announcing("coordinator", cmd).map_err(StartError::Other)?;
        match proc.wait_ready("coordinator", Duration::from_secs(60)) {
            Ok(addr) => Ok(Coordinator {
                proc,
                addr,
                options: options.clone(),
            }),
            Err(Error::Process(msg)) => Err(StartError::ExitedEarly(msg)),
            Err(e) => Err(StartError::Other(e)),
        }
    }

    /// `http://ADDR`, for clients and workers.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.proc.pid()
    }

    /// SIGKILL it (mid-write, no goodbye) and reap it.
    pub fn kill(&mut self) -> Result<ExitStatus> {
        self.proc.kill()
    }

    /// Start a new coordinator on the same address and store, same options.
    pub fn restart_same_port(&self) -> Result<Coordinator> {
        Coordinator::start(self.options.clone().listen(self.addr))
    }
}

enum StartError {
    ExitedEarly(String),
    Other(Error),
}

/// The worker command: `$FLAPFARM_WORKER_BIN` if set, else the `flapfarm-worker`
/// binary beside the tests if it was built, else `flapfarm worker` (the same program
/// as a subcommand).
pub fn worker_command() -> Command {
    if let Some(bin) = std::env::var_os("FLAPFARM_WORKER_BIN") {
        return Command::new(bin);
    }
    let bin = binary("flapfarm-worker");
    if bin.exists() {
        return Command::new(bin);
    }
    let mut c = Command::new(binary("flapfarm"));
    c.arg("worker");
    c
}

/// Start a worker process dialling `coordinator_url`
/// (`flapfarm-worker --coordinator URL [--capacity N] --name NAME`), stdout discarded.
pub fn start_worker(coordinator_url: &str, capacity: Option<u32>, name: &str) -> Result<Proc> {
    start_worker_with_args(coordinator_url, capacity, name, &[])
}

/// [`start_worker`] with more `flapfarm-worker` arguments.
pub fn start_worker_with_args(
    coordinator_url: &str,
    capacity: Option<u32>,
    name: &str,
    worker_args: &[&str],
) -> Result<Proc> {
    let mut cmd = worker_command();
    cmd.args(worker_args);
    cmd.arg("--coordinator")
        .arg(coordinator_url)
        .arg("--name")
        .arg(name);
    if let Some(c) = capacity {
        cmd.arg("--capacity").arg(c.to_string());
    }
    cmd.stdout(Stdio::null());
    Proc::spawn(format!("worker {name}"), cmd)
}

/// Resident set size of process `pid` in KiB (`VmRSS` of `/proc/PID/status`).
pub fn rss_kib(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// CPU time (user + system) of process `pid` so far, seconds, from `/proc/PID/stat`
/// (clock ticks assumed 100 Hz, Linux's `USER_HZ`).
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name: state is field 3; utime 14, stime 15.
    let rest = &text[text.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// The first line a `flapfarm-bench-agent serve` prints.
const AGENT_LISTENING: &str = "flapfarm bench-agent listening on ";

/// A `flapfarm-bench-agent serve` process (killed on drop) and its URL.
#[derive(Debug)]
pub struct BenchAgent {
    /// The process.
    pub proc: Proc,
    /// Its gRPC URL.
    pub url: String,
}

/// Start a bench-agent with `config` (agent TOML without `listen`; it listens on a
/// loopback port) in `dir`, once it says where it listens. Panics with its stderr if it
/// does not start: a test cannot go on without it.
pub fn start_bench_agent(dir: &std::path::Path, config: &str) -> BenchAgent {
    let path = dir.join("agent.toml");
    std::fs::write(&path, config).expect("write the agent config");
    let mut cmd = Command::new(binary("flapfarm-bench-agent"));
    cmd.args(["serve", "--listen", "127.0.0.1:0", "--config"])
        .arg(&path)
        .current_dir(dir)
        .stdout(Stdio::piped());
    let mut proc = Proc::spawn("bench-agent", cmd)
        .expect("spawn flapfarm-bench-agent (build it first: cargo build --workspace --bins)");
    let stdout = proc.child_mut().stdout.take().expect("stdout piped");
    let mut lines = BufReader::new(stdout).lines();
    let first = match lines.next() {
        Some(Ok(l)) => l,
        _ => panic!("the agent printed no line; stderr:\n{}", proc.stderr_tail()),
    };
    std::thread::spawn(move || for _ in lines {});
    let addr = first
        .strip_prefix(AGENT_LISTENING)
        .unwrap_or_else(|| panic!("agent's first line {first:?}"))
        .trim()
        .to_string();
    BenchAgent {
        proc,
        url: format!("http://{addr}"),
    }
}
