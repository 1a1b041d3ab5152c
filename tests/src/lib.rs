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
//! - [`campaigns`]: the campaign configs the tests run;
//! - [`zdt`]: ZDT1 computed here, independently of the coordinator, for simulated
//!   workers.
//!
//! Binaries are found next to the test executable ([`binary`]); `.ci/run` builds them
//! with `cargo build --workspace --bins` before `cargo test --workspace`.

use std::path::PathBuf;

pub mod campaigns;
pub mod farm;
pub mod load;
pub mod process;
pub mod rpc;
pub mod store;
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
/// (`target/<profile>/<name>`).
///
/// Cargo builds the binaries of the package under test only; `.ci/run` builds every
/// workspace binary first with `cargo build --workspace --bins`. Benches run from
/// `target/release/deps`, so a bench finds the release binaries.
pub fn binary(name: &str) -> PathBuf {
    let mut dir = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("."));
    dir.pop(); // the executable's file name
    if dir.ends_with("deps") {
        dir.pop();
    }
    dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX))
}
