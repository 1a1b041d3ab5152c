//! The worker's command line, shared by `flapfarm-worker` and the coordinator's
//! `flapfarm worker` subcommand (which flattens [`WorkerArgs`] and calls [`main`]).

use std::process::ExitCode;

use tracing::error;

use crate::config::{WorkerConfig, default_capacity, local_hostname};
use crate::{Error, run};

/// Arguments of a worker process.
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The coordinator to dial, e.g. http://127.0.0.1:50051 or https://head:50051 (TLS).
    #[arg(long, env = "FLAPFARM_COORDINATOR", value_name = "URL")]
    pub coordinator: String,
    /// Evaluations run at once [default: the available cores].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub capacity: Option<u32>,
    /// A name for this worker, shown to the operator (e.g. the pod name).
    #[arg(
        long,
        env = "FLAPFARM_WORKER_NAME",
        value_name = "S",
        default_value = ""
    )]
    pub name: String,
    /// Long-poll wait of a lease request, ms (at most 30000).
    #[arg(long, value_name = "MS", default_value_t = 1000, value_parser = clap::value_parser!(u32).range(0..=30000))]
    pub lease_wait_ms: u32,
    /// Work to ask for per lease per evaluation thread, ms of (measured) evaluation
    /// time: smaller spreads a generation's end more evenly over the workers, larger
    /// makes fewer lease calls.
    #[arg(long, value_name = "MS", env = "FLAPFARM_LEASE_TARGET_MS", default_value_t = WorkerConfig::default().lease_target_ms)]
    pub lease_target_ms: f64,
    /// Results wait at most this long before being reported, ms (a Report also goes
    /// at once whenever every leased job is done, so a generation's end never waits
    /// for it).
    #[arg(long, value_name = "MS", env = "FLAPFARM_REPORT_FLUSH_MS", default_value_t = WorkerConfig::default().report_flush_ms)]
    pub report_flush_ms: u64,
    /// Largest delay between reconnection attempts, ms (at least 100).
    #[arg(long, value_name = "MS", default_value_t = 5000, value_parser = clap::value_parser!(u64).range(100..))]
    pub backoff_max_ms: u64,
    /// Serve Prometheus metrics on http://ADDR/metrics (e.g. 0.0.0.0:9101).
    #[arg(long, env = "FLAPFARM_METRICS_LISTEN", value_name = "ADDR")]
    pub metrics_listen: Option<String>,
    /// TLS and bearer-token settings (the token: --token-file or $FLAPFARM_TOKEN).
    #[command(flatten)]
    pub security: flapfarm_rpc::security::ClientSecurityArgs,
    /// Die with the process of this id, this worker's parent (`flapfarm run` passes its
    /// own): on Linux the kernel kills the worker when its parent ends, however it ends
    /// (even SIGKILL), so no local worker outlives the run that started it.
    #[arg(long, value_name = "PID", hide = true)]
    pub exit_with_parent: Option<u32>,
}

impl WorkerArgs {
    /// The worker settings these arguments describe (defaults for the rest).
    pub fn to_config(&self) -> WorkerConfig {
        WorkerConfig {
            coordinator_url: self.coordinator.clone(),
            capacity: self.capacity.map_or_else(default_capacity, |n| n as usize),
            name: self.name.clone(),
            hostname: local_hostname(),
            lease_wait_ms: self.lease_wait_ms,
            lease_target_ms: self.lease_target_ms,
            report_flush_ms: self.report_flush_ms,
            backoff_max_ms: self.backoff_max_ms,
            security: self.security.clone(),
            metrics_listen: self.metrics_listen.clone(),
            ..WorkerConfig::default()
        }
    }
}

/// Run a worker until SIGTERM/SIGINT (then drain) and map the outcome to an exit
/// code: 0 after a clean exit, 2 for bad arguments, 1 when the coordinator refused
/// this worker. Expects a tracing subscriber to be installed by the caller. It builds
/// its own tokio runtime, so it must not be called from inside one; async callers use
/// [`run`](crate::run()) with [`WorkerArgs::to_config`] and [`flapfarm_rpc::terminated`].
pub fn main(args: WorkerArgs) -> ExitCode {
    if let Some(parent) = args.exit_with_parent
        && let Err(why) = flapfarm_rpc::shutdown::exit_with_parent(
            parent,
            flapfarm_rpc::shutdown::ParentDeathSignal::Kill,
        )
    {
        eprintln!("flapfarm-worker: {why}");
        return ExitCode::from(1);
    }
    let config = args.to_config();
    if let Err(e) = config.validate() {
        eprintln!("flapfarm-worker: {e}");
        return ExitCode::from(2);
    }
    // One thread for all of the worker's I/O (leasing, reporting, heartbeats, the gRPC
    // connection): the simulations run on the pool's own threads, and with the I/O on
    // one thread a finished job reaches the socket without hopping between runtime
    // threads, which at a generation's end is on the farm's critical path.
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("flapfarm-worker: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(run(config, flapfarm_rpc::terminated())) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e @ Error::Invalid { .. }) => {
            eprintln!("flapfarm-worker: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            error!("{e}");
            eprintln!("flapfarm-worker: {e}");
            ExitCode::from(1)
        }
    }
}
