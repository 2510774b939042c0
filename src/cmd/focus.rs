//! `microinject focus` (being written).

use std::process::ExitCode;

/// Arguments of `microinject focus`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'focus' is not implemented yet")
}
