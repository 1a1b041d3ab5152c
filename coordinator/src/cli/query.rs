//! `flapfarm query` (to be written).

use std::process::ExitCode;

/// Arguments of `flapfarm query`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `flapfarm query`.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("flapfarm query is not built yet")
}
