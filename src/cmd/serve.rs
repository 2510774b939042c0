//! `microinject serve` (being written).

use std::process::ExitCode;

/// Arguments of `microinject serve`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'serve' is not implemented yet")
}
