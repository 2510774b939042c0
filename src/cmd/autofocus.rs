//! `microinject autofocus` (being written).

use std::process::ExitCode;

/// Arguments of `microinject autofocus`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("'autofocus' is not implemented yet")
}
