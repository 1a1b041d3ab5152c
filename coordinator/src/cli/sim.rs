//! `flapfarm sim` (to be written).

use std::process::ExitCode;

/// Arguments of `flapfarm sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `flapfarm sim`.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("flapfarm sim is not built yet")
}
