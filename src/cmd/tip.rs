//! `microinject tip` (being written).

use std::process::ExitCode;

/// Arguments of `microinject tip`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'tip' is not implemented yet")
}
