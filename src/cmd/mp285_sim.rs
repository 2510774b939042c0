//! `microinject mp285_sim` (being written).

use std::process::ExitCode;

/// Arguments of `microinject mp285_sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'mp285_sim' is not implemented yet")
}
