//! The `flapfarm` command line: the [`Cli`] definition and dispatch to one module per
//! subcommand. Each subcommand module has an `Args` (clap) and a `run(args)` returning
//! the process exit code; errors are reported by `main` as one sentence with exit code 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod calibrate;
pub mod campaign;
pub mod client;
pub mod coordinator;
pub mod dashboard;
pub mod db;
pub mod export;
pub mod gap;
pub mod magnitudes;
pub mod optimize;
pub mod query;
pub mod report;
pub mod run;
pub mod sim;
pub mod transfer;
pub mod wing;

/// flapfarm: evolve flapping-wing morphologies in simulation, measure them on a force
/// rig, and study the gap between the two.
#[derive(Debug, Parser)]
#[command(name = "flapfarm", version, about, long_about = None)]
pub struct Cli {
    /// Log lines: text or json (one object per line), on stderr.
    #[arg(
        long,
        global = true,
        value_enum,
        env = "FLAPFARM_LOG_FORMAT",
        default_value = "text"
    )]
    pub log_format: flapfarm_rpc::telemetry::LogFormat,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run (or resume) a campaign to the end on this machine: a coordinator and local
    /// worker processes over loopback gRPC, results in the store.
    Run(run::Args),
    /// Serve a lone coordinator (worker, campaign and query services) for a cluster.
    Coordinator(coordinator::Args),
    /// Campaigns on a remote coordinator: submit, list, show, watch, cancel, resume,
    /// front, extend, fork.
    #[command(subcommand)]
    Campaign(campaign::Command),
    /// Run a simulation worker that dials a coordinator (same as `flapfarm-worker`).
    Worker(worker::cli::WorkerArgs),
    /// Simulate one wing (JSON) or many (JSONL, one result line each).
    Sim(sim::Args),
    /// Wing utilities: express a genotype, write a build sheet.
    #[command(subcommand)]
    Wing(wing::Command),
    /// Sim2real gap analysis of a set of transfers (STR vs C_MS, fit, figures, tables).
    Gap(gap::Args),
    /// Run NSGA-II on a built-in test problem in-process.
    Optimize(optimize::Args),
    /// Run a read-only SQL query against the store.
    Query(query::Args),
    /// Store administration: the least-privilege PostgreSQL role for user SQL.
    #[command(subcommand)]
    Db(db::Command),
    /// Export a campaign's evaluations, front or transfers as CSV, JSON lines or Parquet.
    Export(export::Args),
    /// Serve the live web dashboard over a store (read-only), with bench-agents.
    Dashboard(dashboard::Args),
    /// Every figure and table of a campaign and its transfers, from the store.
    Report(report::Args),
    /// A wing campaign's absolute figures (lift range, largest transferred L_S, B, C_MS,
    /// hand designs) beside the paper's, and the genotype bounds its front presses.
    Magnitudes(magnitudes::Args),
    /// Fit a simulator profile to a campaign's measured transfers and store it.
    Calibrate(calibrate::Args),
    /// Pick designs of a campaign's front for the rig (and submit them as bench jobs).
    #[command(subcommand)]
    Transfer(transfer::Command),
    /// The bench-agent beside the force rig and its operator commands (same as
    /// `flapfarm-bench-agent`): `flapfarm bench-agent serve --config agent.toml`, `jobs`,
    /// `show ID`, `built ID`, `mounted ID`, `start ID`, `abort ID`, ...
    BenchAgent(bench_agent::cli::Cli),
}

impl Command {
    /// Whether this command is a long-running process (a server, a worker, a campaign
    /// with child processes) rather than a one-shot command whose output may be piped
    /// into `head`.
    pub fn serves(&self) -> bool {
        match self {
            Command::Run(_) | Command::Coordinator(_) | Command::Worker(_) => true,
            Command::Dashboard(_) => true,
            Command::BenchAgent(c) => c.serves(),
            _ => false,
        }
    }
}

/// Let a one-shot command end quietly when its stdout's reader goes away
/// (`flapfarm query ... | head`): the default SIGPIPE action ends the process, as it
/// does every Unix filter, where Rust's ignored SIGPIPE would make `println!` panic.
/// Long-running processes keep SIGPIPE ignored: a log reader that dies must not kill
/// a coordinator (its sockets never raise SIGPIPE either way).
pub fn quiet_broken_pipe(cli: &Cli) {
    if !cli.command.serves() {
        sigpipe::reset();
    }
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Run(a) => run::run(a),
        Command::Coordinator(a) => coordinator::run(a),
        Command::Campaign(c) => campaign::run(c),
        Command::Worker(a) => Ok(worker::cli::main(a)),
        Command::Sim(a) => sim::run(a),
        Command::Wing(c) => wing::run(c),
        Command::Gap(a) => gap::run(a),
        Command::Optimize(a) => optimize::run(a),
        Command::Query(a) => query::run(a),
        Command::Db(c) => db::run(c),
        Command::Export(a) => export::run(a),
        Command::Dashboard(a) => dashboard::run(a),
        Command::Report(a) => report::run(a),
        Command::Magnitudes(a) => magnitudes::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Transfer(c) => transfer::run(c),
        Command::BenchAgent(c) => {
            let runtime = tokio::runtime::Runtime::new()?;
            let code = runtime.block_on(bench_agent::cli::run(c));
            Ok(ExitCode::from(u8::try_from(code).unwrap_or(1)))
        }
    }
}

/// Logs go to stderr, filtered by `RUST_LOG` (default `warn`; `info` for `flapfarm
/// worker`, as for `flapfarm-worker`, the same program, and for `flapfarm dashboard`,
/// whose info lines are who acted on the bench), so stdout stays clean for `--json`
/// output; `--log-format json` (or `FLAPFARM_LOG_FORMAT=json`) writes one JSON object
/// per line.
pub fn init_tracing(cli: &Cli) {
    let default = match cli.command {
        Command::Worker(_) | Command::Dashboard(_) => "info",
        _ => "warn",
    };
    flapfarm_rpc::telemetry::init_logging(cli.log_format, default);
}
