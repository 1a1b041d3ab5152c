//! `flapfarm coordinator [--listen ADDR] [--db URL]`: a lone coordinator for a cluster.
//!
//! Serves the worker, campaign and query services (plus health and reflection) on
//! `--listen`, over the store at `--db` (a SQLite path, or `postgres://...` so several
//! machines' users can query it). At start it resumes every unfinished campaign in the
//! store. Once it serves it prints one line, `flapfarm coordinator listening on
//! HOST:PORT`, on stdout (so `--listen 127.0.0.1:0` can be used by scripts and tests);
//! logs go to stderr. SIGTERM or Ctrl-C stops it gracefully: running campaigns stay
//! `running` in the store and resume at the next start; workers are asked to drain.

use std::io::Write as _;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;

use crate::farm::server::{ServerConfig, serve};
use crate::farm::{Farm, FarmConfig, QueueConfig};
use crate::store::Store;

/// Arguments of `flapfarm coordinator`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Address to serve on, e.g. 0.0.0.0:50051 or 127.0.0.1:0 (any free port).
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub listen: String,
    /// The store: a SQLite path or sqlite:// URL, or postgres://... .
    #[arg(long, default_value = "flapfarm.db", env = "FLAPFARM_DB")]
    pub db: String,
    /// Leasing and message-size settings of the coordinator.
    #[command(flatten)]
    pub farm: FarmArgs,
}

/// Leasing settings shared by `flapfarm coordinator` and `flapfarm run`.
#[derive(Debug, Clone, clap::Args)]
pub struct FarmArgs {
    /// A lease not reported or heartbeated within this many milliseconds expires and
    /// its job returns to the queue (workers heartbeat at a third of it).
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(50..=3_600_000))]
    pub lease_timeout_ms: u64,
    /// Lost leases after which a job is stored as a failed evaluation.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub max_attempts: u32,
    /// Largest gRPC message accepted or sent, MiB.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub max_message_mib: u64,
}

impl FarmArgs {
    /// The farm settings.
    pub fn farm_config(&self, resume: bool) -> FarmConfig {
        FarmConfig {
            queue: QueueConfig {
                lease_timeout: Duration::from_millis(self.lease_timeout_ms),
                max_attempts: self.max_attempts,
                ..QueueConfig::default()
            },
            resume,
        }
    }

    /// The server settings.
    pub fn server_config(&self) -> ServerConfig {
        ServerConfig {
            max_message_bytes: usize::try_from(self.max_message_mib * 1024 * 1024)
                .unwrap_or(usize::MAX),
        }
    }
}

/// Resolves on SIGTERM or SIGINT.
pub async fn terminated() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Run `flapfarm coordinator`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(async {
        let store = Store::open(&args.db).await?;
        let query_store = Store::open_read_only(&args.db).await?;
        let listener = tokio::net::TcpListener::bind(&args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        let addr = listener
            .local_addr()
            .context("cannot read the bound address")?;
        let farm = Farm::start(store.clone(), args.farm.farm_config(true)).await?;
        println!("flapfarm coordinator listening on {addr}");
        let _ = std::io::stdout().flush();
        tracing::info!(%addr, db = %crate::store::redact_url(&args.db), "coordinator serving");
        let f = farm.clone();
        let shutdown = async move {
            terminated().await;
            tracing::info!(
                "stopping: campaigns stay running in the store and resume at the next start"
            );
            f.shutdown();
        };
        serve(
            farm,
            query_store,
            listener,
            args.farm.server_config(),
            shutdown,
        )
        .await?;
        store.close().await;
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}
