//! # flapfarm-tests — helpers for the end-to-end tests
//!
//! The tests in `tests/tests/` start the real binaries (`flapfarm coordinator`,
//! `flapfarm worker`, `flapfarm run`, `flapfarm query`) on 127.0.0.1 and talk to them
//! over real gRPC. This crate holds what they share:
//!
//! - [`process`]: spawning the coordinator and workers, each behind a guard that kills
//!   the process when it is dropped (no orphans when a test fails), the coordinator's
//!   address read from its one stdout line;
//! - [`rpc`]: connecting with retry (never a fixed sleep), the generated clients,
//!   following a campaign with `WatchCampaign`, a front as bit patterns;
//! - [`store`]: asking the store through `flapfarm query` (read-only): counts per job
//!   key, the stored front;
//! - [`farm`]: a coordinator, its store and N workers for one test, and the
//!   in-process baseline (`flapfarm run --in-process`);
//! - [`load`]: simulated workers (tokio tasks with their own channels) and a monitor
//!   of the coordinator's memory and health, for load tests;
//! - [`netns`]: a network namespace for workers joined to this one by a veth pair or
//!   by a user-space delay-and-loss link between two TUN devices, for partition tests;
//! - [`campaigns`]: the campaign configs the tests run;
//! - [`zdt`]: ZDT1 computed here, independently of the coordinator, for simulated
//!   workers;
//! - [`testdb`]: a fresh SQLite or PostgreSQL store per test, and rows to fill it
//!   ([`both_backends!`] runs a test on both);
//! - [`pgserver`]: a private PostgreSQL server for a test that stops or restarts it;
//! - [`preload`]: a store filled with millions of evaluations by the database itself;
//! - [`fake_agent`]: an in-test bench-agent that records what it is sent;
//! - [`browser`]: headless Chromium over the DevTools protocol (dashboard tests);
//! - [`http`]: a minimal HTTP/1.1 client and event-stream reader for the dashboard;
//! - [`pki`]: certificates, keys and token files for the TLS and token tests;
//! - [`rng`]: SplitMix64, the seeded generator of random designs in tests and checks.
//!
//! Binaries are found next to the test executable and refused when older than the
//! source they are built from ([`binary`]); `cargo test --workspace` builds them.

use std::path::PathBuf;

pub mod browser;
pub mod campaigns;
pub mod fake_agent;
pub mod farm;
pub mod http;
pub mod load;
pub mod netns;
pub mod pgserver;
pub mod pki;
pub mod preload;
pub mod process;
pub mod rng;
pub mod rpc;
pub mod store;
pub mod testdb;
pub mod zdt;

/// Everything a helper can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A process could not be started or waited for.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A process did not do what was expected in time (its stderr tail is included).
    #[error("{0}")]
    Process(String),
    /// A gRPC call or connection failed.
    #[error("{what}: {status}")]
    Rpc {
        /// What was being done.
        what: String,
        /// The status returned.
        status: Box<tonic::Status>,
    },
    /// A connection could not be made.
    #[error("cannot connect to {url}: {message}")]
    Connect {
        /// The address.
        url: String,
        /// The last transport error.
        message: String,
    },
    /// `flapfarm query` failed or printed something unreadable.
    #[error("store query failed: {0}")]
    Query(String),
    /// A timeout elapsed.
    #[error("timed out after {seconds:.1} s: {what}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// How long, seconds.
        seconds: f64,
    },
}

impl Error {
    /// An [`Error::Rpc`] for `what`.
    pub fn rpc(what: impl Into<String>, status: tonic::Status) -> Self {
        Error::Rpc {
            what: what.into(),
            status: Box::new(status),
        }
    }
}

/// Result of the helpers.
pub type Result<T> = std::result::Result<T, Error>;

/// Path of a workspace binary built beside the test executable
/// (`target/<profile>/<name>`), checked to be built from the current source.
///
/// `cargo test --workspace` builds every workspace binary before it runs any test (each
/// binary's package has tests of its own), so the binaries beside the test executable
/// are the current source's. A binary older than the newest file it is built from
/// (`*.rs`, `*.proto`, `*.sql`, `Cargo.toml` of its crate and the workspace crates it
/// depends on, outside tests, benches and examples) is refused with a panic saying
/// how to rebuild it: a test must never judge a stale build. Benches run from
/// `target/release/deps`, so a bench finds the release binaries.
pub fn binary(name: &str) -> PathBuf {
    let mut dir = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("."));
    dir.pop(); // the executable's file name
    if dir.ends_with("deps") {
        dir.pop();
    }
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if let Err(why) = check_fresh(&path, name) {
        panic!(
            "{why}: build the current source first, e.g. `cargo build --workspace --bins` \
             (`cargo test --workspace` does it)"
        );
    }
    path
}

/// Why `binary` is not a build of the current source, if it is not.
fn check_fresh(binary: &std::path::Path, name: &str) -> std::result::Result<(), String> {
    let built = std::fs::metadata(binary)
        .and_then(|m| m.modified())
        .map_err(|e| format!("{} cannot be used ({e})", binary.display()))?;
    match newest_source_of(name) {
        Some((when, file)) if when > built => Err(format!(
            "{} is older than {}",
            binary.display(),
            file.display()
        )),
        _ => Ok(()),
    }
}

type Newest = Option<(std::time::SystemTime, PathBuf)>;

/// The newest file the binary `name` is built from: the sources of its package and of
/// every workspace crate it depends on (normal and build dependencies, from
/// `cargo metadata`), the workspace manifest, and the migrations when the store is among
/// them. Without `cargo metadata`, every source of the workspace.
fn newest_source_of(name: &str) -> Newest {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut newest = None;
    match crate_dirs_of_binary(name) {
        Some(dirs) => {
            let store = root.join("store");
            for dir in &dirs {
                walk_sources(dir, &mut newest);
            }
            note_file(&root.join("Cargo.toml"), &mut newest);
            if dirs.iter().any(|d| d.ends_with("store") || *d == store) {
                walk_sources(&root.join("migrations"), &mut newest);
            }
        }
        None => walk_sources(&root, &mut newest),
    }
    newest
}

/// The directories of the workspace crates the binary `name` is built from.
fn crate_dirs_of_binary(name: &str) -> Option<Vec<PathBuf>> {
    static METADATA: std::sync::OnceLock<Option<serde_json::Value>> = std::sync::OnceLock::new();
    let m = METADATA
        .get_or_init(|| {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let out = std::process::Command::new(cargo)
                .args([
                    "metadata",
                    "--format-version",
                    "1",
                    "--no-deps",
                    "--offline",
                ])
                .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
                .output()
                .ok()?;
            serde_json::from_slice(&out.stdout).ok()
        })
        .as_ref()?;
    let packages = m["packages"].as_array()?;
    let by_name = |n: &str| packages.iter().find(|p| p["name"] == n);
    let owner = packages.iter().find(|p| {
        p["targets"].as_array().is_some_and(|ts| {
            ts.iter().any(|t| {
                t["name"] == name
                    && t["kind"]
                        .as_array()
                        .is_some_and(|k| k.iter().any(|k| k == "bin"))
            })
        })
    })?;
    let mut seen = std::collections::BTreeSet::new();
    let mut todo = vec![owner["name"].as_str()?.to_string()];
    let mut dirs = Vec::new();
    while let Some(n) = todo.pop() {
        if !seen.insert(n.clone()) {
            continue;
        }
        let p = by_name(&n)?;
        dirs.push(
            PathBuf::from(p["manifest_path"].as_str()?)
                .parent()?
                .to_path_buf(),
        );
        for d in p["dependencies"].as_array()? {
            let kind = d["kind"].as_str();
            if kind == Some("dev") {
                continue;
            }
            if let Some(dn) = d["name"].as_str()
                && by_name(dn).is_some()
            {
                todo.push(dn.to_string());
            }
        }
    }
    Some(dirs)
}

fn note_file(path: &std::path::Path, newest: &mut Newest) {
    if let Ok(modified) = std::fs::metadata(path).and_then(|m| m.modified())
        && newest.as_ref().is_none_or(|(t, _)| modified > *t)
    {
        *newest = Some((modified, path.to_path_buf()));
    }
}

fn walk_sources(dir: &std::path::Path, newest: &mut Newest) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        // Only what the binaries are built from: tests, benches and examples are not.
        let not_built_into_binaries = [
            "target", "tests", "benches", "examples", "docs", "deploy", "scripts", "python",
        ];
        if name.starts_with('.') || not_built_into_binaries.contains(&name.as_ref()) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        if meta.is_dir() {
            walk_sources(&path, newest);
            continue;
        }
        let is_source = name == "Cargo.toml"
            || [".rs", ".proto", ".sql"]
                .iter()
                .any(|ext| name.ends_with(ext));
        if is_source {
            note_file(&path, newest);
        }
    }
}
