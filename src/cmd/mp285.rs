//! `microinject mp285` (being written).

use std::process::ExitCode;

/// Arguments of `microinject mp285`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'mp285' is not implemented yet")
}
