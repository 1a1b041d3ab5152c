//! `flapfarm gap` (to be written).

use std::process::ExitCode;

/// Arguments of `flapfarm gap`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `flapfarm gap`.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("flapfarm gap is not built yet")
}
