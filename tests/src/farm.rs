//! A whole farm on loopback for one test: a temp dir with the SQLite store, one
//! `flapfarm coordinator` and N worker processes, all killed when the [`Farm`] drops.
//! Also the in-process baseline ([`run_in_process`]): the same campaign through
//! `flapfarm run --in-process`, no gRPC, no worker processes.

use std::path::{Path, PathBuf};
use std::process::Command;

use tempfile::TempDir;

use crate::process::{Coordinator, CoordinatorOptions, Proc, start_worker_with_args};
use crate::rpc::{Clients, FrontBits};
use crate::store::{self, JobCounts};
use crate::{Error, Result, binary};

/// A coordinator, its store and its workers.
#[derive(Debug)]
pub struct Farm {
    /// Workers, in start order (dropped first: they are killed before the coordinator).
    pub workers: Vec<Proc>,
    /// The coordinator.
    pub coordinator: Coordinator,
    /// The store's path (SQLite).
    pub db: String,
    /// Holds the store; removed on drop.
    pub dir: TempDir,
}

impl Farm {
    /// A coordinator on a fresh SQLite store (with `--lease-timeout-ms` if given) and
    /// `workers` workers of `capacity` each (`None`: the worker's default), named
    /// `w0`, `w1`, ...
    pub fn start(
        workers: usize,
        capacity: Option<u32>,
        lease_timeout_ms: Option<u64>,
    ) -> Result<Farm> {
        Farm::start_with_args(workers, capacity, lease_timeout_ms, &[])
    }

    /// [`Farm::start`] with more `flapfarm coordinator` arguments.
    pub fn start_with_args(
        workers: usize,
        capacity: Option<u32>,
        lease_timeout_ms: Option<u64>,
        coordinator_args: &[&str],
    ) -> Result<Farm> {
        Farm::start_with_all_args(workers, capacity, lease_timeout_ms, coordinator_args, &[])
    }

    /// [`Farm::start`] with more `flapfarm coordinator` arguments and more arguments for
    /// every worker started now.
    pub fn start_with_all_args(
        workers: usize,
        capacity: Option<u32>,
        lease_timeout_ms: Option<u64>,
        coordinator_args: &[&str],
        worker_args: &[&str],
    ) -> Result<Farm> {
        let dir = tempfile::tempdir().map_err(|source| Error::Io {
            what: "create a temp dir".into(),
            source,
        })?;
        let db = store::db_arg(&dir.path().join("farm.db"));
        let mut options = CoordinatorOptions::new(db.clone());
        options.lease_timeout_ms = lease_timeout_ms;
        options.extra_args = coordinator_args.iter().map(|a| a.to_string()).collect();
        let coordinator = Coordinator::start(options)?;
        let mut farm = Farm {
            workers: Vec::new(),
            coordinator,
            db,
            dir,
        };
        for _ in 0..workers {
            farm.add_worker_with_args(capacity, worker_args)?;
        }
        Ok(farm)
    }

    /// Start one more worker; its name (`w<k>`).
    pub fn add_worker(&mut self, capacity: Option<u32>) -> Result<String> {
        self.add_worker_with_args(capacity, &[])
    }

    /// [`Farm::add_worker`] with more `flapfarm-worker` arguments.
    pub fn add_worker_with_args(
        &mut self,
        capacity: Option<u32>,
        worker_args: &[&str],
    ) -> Result<String> {
        let name = format!("w{}", self.workers.len());
        let w = start_worker_with_args(&self.coordinator.url(), capacity, &name, worker_args)?;
        self.workers.push(w);
        Ok(name)
    }

    /// Clients connected to the coordinator.
    pub async fn clients(&self) -> Result<Clients> {
        Clients::connect(&self.coordinator.url()).await
    }

    /// What the store holds for campaign `id`.
    pub fn counts(&self, id: i64) -> Result<JobCounts> {
        store::job_counts(&self.db, id)
    }

    /// The newest front the store holds for campaign `id`.
    pub fn stored_front(&self, id: i64) -> Result<FrontBits> {
        store::front(&self.db, id)
    }

    /// Stderr tails of the coordinator and every worker, for failure messages.
    pub fn logs(&self) -> String {
        let mut s = format!(
            "--- coordinator stderr ---\n{}\n",
            self.coordinator.proc.stderr_tail()
        );
        for w in &self.workers {
            s.push_str(&format!(
                "--- {} stderr ---\n{}\n",
                w.name(),
                w.stderr_tail()
            ));
        }
        s
    }
}

/// The outcome of an in-process run.
#[derive(Debug)]
pub struct InProcess {
    /// The store it wrote.
    pub db: String,
    /// Its campaign.
    pub campaign: i64,
    /// The stored final front.
    pub front: FrontBits,
    /// The stored counts.
    pub counts: JobCounts,
    /// Wall time of the `flapfarm run` process, seconds.
    pub seconds: f64,
    /// Holds the store.
    pub dir: TempDir,
}

/// Run `config_toml` with `flapfarm run --in-process` on `threads` threads into a fresh
/// store; its front and counts.
pub fn run_in_process(config_toml: &str, threads: usize) -> Result<InProcess> {
    let dir = tempfile::tempdir().map_err(|source| Error::Io {
        what: "create a temp dir".into(),
        source,
    })?;
    let config = write_config(dir.path(), config_toml)?;
    let db = store::db_arg(&dir.path().join("inproc.db"));
    let started = std::time::Instant::now();
    let out = Command::new(binary("flapfarm"))
        .arg("run")
        .arg(&config)
        .args(["--in-process", "--json", "--workers"])
        .arg(threads.to_string())
        .arg("--db")
        .arg(&db)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .map_err(|source| Error::Io {
            what: "run flapfarm run --in-process".into(),
            source,
        })?;
    let seconds = started.elapsed().as_secs_f64();
    if !out.status.success() {
        return Err(Error::Process(format!(
            "flapfarm run --in-process failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    let campaign = store::only_campaign(&db)?;
    Ok(InProcess {
        front: store::front(&db, campaign)?,
        counts: store::job_counts(&db, campaign)?,
        db,
        campaign,
        seconds,
        dir,
    })
}

/// Write `text` to `dir/campaign.toml`; its path.
pub fn write_config(dir: &Path, text: &str) -> Result<PathBuf> {
    let path = dir.join("campaign.toml");
    std::fs::write(&path, text).map_err(|source| Error::Io {
        what: format!("write {}", path.display()),
        source,
    })?;
    Ok(path)
}
