//! `microinject run` (being written).

use std::process::ExitCode;

/// Arguments of `microinject run`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'run' is not implemented yet")
}
