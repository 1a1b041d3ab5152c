//! `flapfarm`: the user's one entry point. Parsing and dispatch only; each subcommand
//! lives in `coordinator::cli::<name>`.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = coordinator::cli::Cli::parse();
    coordinator::cli::init_tracing(cli.log_format);
    match coordinator::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            // One sentence, then the chain of causes; never a panic.
            eprintln!("flapfarm: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
