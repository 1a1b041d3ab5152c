//! `flapfarm wing ...` (to be written).

use std::process::ExitCode;

/// `flapfarm wing` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print the wing a genotype expresses.
    Express {},
}

/// Run a `flapfarm wing` subcommand.
pub fn run(_cmd: Command) -> anyhow::Result<ExitCode> {
    anyhow::bail!("flapfarm wing is not built yet")
}
