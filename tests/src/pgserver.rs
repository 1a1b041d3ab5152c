//! A private PostgreSQL server for one test: its own data directory in a temporary
//! directory, its own loopback port, `trust` authentication, stopped and removed when
//! the [`PgServer`] drops (also when the test fails). A test that stops or restarts the
//! database does it to this one, so the shared server other tests use is never touched.
//!
//! The server binaries are found in `$PG_BINDIR`, else the newest
//! `/usr/lib/postgresql/*/bin`, else on `PATH`. PostgreSQL refuses to run as root: as
//! root, every server command runs as the `postgres` user (`runuser`), which owns the
//! data directory.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::{Error, Result};

/// A running private PostgreSQL server.
#[derive(Debug)]
pub struct PgServer {
    bin: PathBuf,
    data: PathBuf,
    port: u16,
    /// Holds the data directory; removed on drop, after the server is stopped.
    dir: tempfile::TempDir,
}

/// Where the server binaries are.
fn bin_dir() -> Result<PathBuf> {
    if let Ok(d) = std::env::var("PG_BINDIR") {
        return Ok(PathBuf::from(d));
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let v = e.file_name().to_string_lossy().parse::<u32>().ok()?;
            let bin = e.path().join("bin");
            bin.join("pg_ctl").exists().then_some((v, bin))
        })
        .collect();
    versions.sort();
    if let Some((_, bin)) = versions.pop() {
        return Ok(bin);
    }
    let which = Command::new("sh")
        .args(["-c", "command -v pg_ctl"])
        .output()
        .map_err(|source| Error::Io {
            what: "look for pg_ctl".into(),
            source,
        })?;
    let path = String::from_utf8_lossy(&which.stdout).trim().to_string();
    match Path::new(&path).parent() {
        Some(p) if which.status.success() => Ok(p.to_path_buf()),
        _ => Err(Error::Process(
            "no PostgreSQL server binaries (pg_ctl, initdb): install PostgreSQL or set PG_BINDIR"
                .into(),
        )),
    }
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// A free loopback port (bound and released; the server takes it right after).
fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(|source| Error::Io {
        what: "find a free port".into(),
        source,
    })?;
    l.local_addr()
        .map(|a| a.port())
        .map_err(|source| Error::Io {
            what: "read a bound port".into(),
            source,
        })
}

impl PgServer {
    /// Initialise a data directory and start the server on a free port.
    pub fn start() -> Result<PgServer> {
        let bin = bin_dir()?;
        let dir = tempfile::tempdir().map_err(|source| Error::Io {
            what: "create a temp dir for PostgreSQL".into(),
            source,
        })?;
        if is_root() {
            let status = Command::new("chown")
                .arg("postgres:postgres")
                .arg(dir.path())
                .status()
                .map_err(|source| Error::Io {
                    what: "chown the PostgreSQL data directory".into(),
                    source,
                })?;
            if !status.success() {
                return Err(Error::Process(
                    "cannot give the data directory to the postgres user".into(),
                ));
            }
        }
        let server = PgServer {
            data: dir.path().join("data"),
            port: free_port()?,
            bin,
            dir,
        };
        server.run(
            "initdb",
            &[
                "-D",
                &server.data.to_string_lossy(),
                "-U",
                "postgres",
                "--auth=trust",
                "--no-sync",
            ],
        )?;
        server.pg_ctl(&["start"])?;
        Ok(server)
    }

    /// A URL of database `name` on this server, as `postgres`.
    pub fn url(&self, name: &str) -> String {
        format!("postgres://postgres@127.0.0.1:{}/{name}", self.port)
    }

    /// Create database `name`; its URL.
    pub fn create_database(&self, name: &str) -> Result<String> {
        self.run(
            "psql",
            &[
                "-h",
                "127.0.0.1",
                "-p",
                &self.port.to_string(),
                "-U",
                "postgres",
                "-d",
                "postgres",
                "-v",
                "ON_ERROR_STOP=1",
                "-c",
                &format!("CREATE DATABASE {name}"),
            ],
        )?;
        Ok(self.url(name))
    }

    /// Stop the server (fast: sessions are ended, as an operator's restart does).
    pub fn stop(&self) -> Result<()> {
        self.pg_ctl(&["stop", "-m", "fast"])
    }

    /// Start the stopped server again, on the same port.
    pub fn start_again(&self) -> Result<()> {
        self.pg_ctl(&["start"])
    }

    /// Restart the server (fast), waiting until it accepts connections again.
    pub fn restart(&self) -> Result<()> {
        self.pg_ctl(&["restart", "-m", "fast"])
    }

    /// The postmaster's process id (it changes with every restart).
    pub fn postmaster_pid(&self) -> Option<u32> {
        let text = std::fs::read_to_string(self.data.join("postmaster.pid")).ok()?;
        text.lines().next()?.trim().parse().ok()
    }

    /// `pg_ctl ACTION` with this server's data directory, port and socket directory,
    /// waiting (up to 300 s, for a slow machine) for it to be done.
    fn pg_ctl(&self, action: &[&str]) -> Result<()> {
        let options = format!(
            "-p {} -c listen_addresses=127.0.0.1 -c unix_socket_directories={} -c fsync=off",
            self.port,
            self.dir.path().display()
        );
        let log = self.dir.path().join("server.log");
        let mut args = vec![
            "-D".to_string(),
            self.data.to_string_lossy().into_owned(),
            "-l".to_string(),
            log.to_string_lossy().into_owned(),
            "-o".to_string(),
            options,
            "-w".to_string(),
            "-t".to_string(),
            "300".to_string(),
        ];
        args.extend(action.iter().map(|a| a.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        self.run("pg_ctl", &args)
    }

    /// Run server program `program` (as `postgres` when root); its failure carries its
    /// output and the server log's tail.
    fn run(&self, program: &str, args: &[&str]) -> Result<()> {
        let exe = self.bin.join(program);
        let mut cmd = if is_root() {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        let out = cmd
            .args(args)
            .current_dir(self.dir.path())
            .output()
            .map_err(|source| Error::Io {
                what: format!("run {}", exe.display()),
                source,
            })?;
        if out.status.success() {
            return Ok(());
        }
        let log = std::fs::read_to_string(self.dir.path().join("server.log")).unwrap_or_default();
        let tail: String = log
            .lines()
            .rev()
            .take(20)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("\n");
        Err(Error::Process(format!(
            "{program} {args:?} failed ({}): {}{}\n--- server log ---\n{tail}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )))
    }
}

impl Drop for PgServer {
    fn drop(&mut self) {
        // Immediate: nothing of a test's server is worth a checkpoint.
        let _ = self.pg_ctl(&["stop", "-m", "immediate"]);
    }
}
