//! `microinject threshold` (being written).

use std::process::ExitCode;

/// Arguments of `microinject threshold`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'threshold' is not implemented yet")
}
