//! `flapfarm-worker`: the simulation worker process. Parses its arguments, installs
//! logging (`RUST_LOG`, default `info`, to stderr) and hands over to
//! [`worker::cli::main`]; see the `worker` crate docs for what it does.

use std::process::ExitCode;

use clap::Parser;

/// flapfarm simulation worker: dials a coordinator, evaluates leased jobs on every core,
/// reports results in batches, drains on SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "flapfarm-worker", version, about)]
struct Cli {
    #[command(flatten)]
    args: worker::cli::WorkerArgs,
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // --help and --version print and exit 0; real errors exit 2 with clap's
            // sentence.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    worker::cli::main(cli.args)
}
