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
    /// Log lines: text or json (one object per line), on stderr.
    #[arg(long, value_enum, env = "FLAPFARM_LOG_FORMAT", default_value = "text")]
    log_format: flapfarm_rpc::telemetry::LogFormat,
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
    flapfarm_rpc::telemetry::init_logging(cli.log_format, "info");
    worker::cli::main(cli.args)
}
