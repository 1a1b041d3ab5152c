//! `flapfarm optimize` (to be written).

use std::process::ExitCode;

/// Arguments of `flapfarm optimize`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `flapfarm optimize`.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("flapfarm optimize is not built yet")
}
