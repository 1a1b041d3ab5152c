//! `flapfarm`: the user's one entry point. Parsing and dispatch only; each subcommand
//! lives in `flapfarm_cli::<name>`.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = flapfarm_cli::Cli::parse();
    flapfarm_cli::quiet_broken_pipe(&cli);
    flapfarm_cli::init_tracing(&cli);
    match flapfarm_cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            // One sentence, then the chain of causes; never a panic.
            eprintln!("flapfarm: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
