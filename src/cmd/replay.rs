//! `microinject replay` (being written).

use std::process::ExitCode;

/// Arguments of `microinject replay`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'replay' is not implemented yet")
}
