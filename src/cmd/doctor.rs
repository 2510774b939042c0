//! `microinject doctor` (being written).

use std::process::ExitCode;

/// Arguments of `microinject doctor`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'doctor' is not implemented yet")
}
