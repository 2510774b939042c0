//! `microinject detect` (being written).

use std::process::ExitCode;

/// Arguments of `microinject detect`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'detect' is not implemented yet")
}
