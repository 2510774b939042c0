//! `microinject mp285-sim`: a simulated MP-285 on a pseudo-terminal, so any
//! MP-285 client can be pointed at it. Prints the device path on the first
//! line of stdout and serves until killed.

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;
use mp285::sim::{Fault, SimConfig};

const FAULT_HELP: &str = "Inject a fault (repeatable). Syntax KIND:N[:ARG]; N counts from 1 over \
all commands for reply faults and over moves for stall-move and disconnect:
  drop-reply:N        the reply to command N is never sent
  drop-byte:N         the middle byte of that reply is lost
  delay-reply:N:MS    that reply starts MS milliseconds late
  garbage:N           three junk bytes precede that reply
  error-code:N:C      command N is refused with code C ('0'..'?', e.g. 4) then CR
  stall-move:N        move N stops halfway and never answers (until 0x03)
  disconnect:N        the link goes dead halfway through move N (the simulator exits)";

/// Arguments of `microinject mp285-sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A fault to inject, e.g. drop-reply:3 or stall-move:1 (see --help).
    #[arg(long = "fault", value_name = "KIND:N[:ARG]", long_help = FAULT_HELP)]
    pub faults: Vec<String>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let faults = args
        .faults
        .iter()
        .map(|f| f.parse::<Fault>())
        .collect::<Result<Vec<_>, _>>()?;
    serve(SimConfig {
        faults,
        ..SimConfig::default()
    })
}

#[cfg(unix)]
fn serve(cfg: SimConfig) -> anyhow::Result<ExitCode> {
    let sim = mp285::sim::PtySim::start(cfg).context("cannot create a pseudo-terminal")?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", sim.path())?;
    out.flush()?;
    drop(out);
    eprintln!(
        "mp285-sim: simulated MP-285 (v3.40, STEP_DIV 25) on {}; stop with Ctrl-C",
        sim.path()
    );
    sim.wait().context("serving the pseudo-terminal")?;
    eprintln!("mp285-sim: the simulated link was disconnected (fault); exiting");
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(unix))]
fn serve(_cfg: SimConfig) -> anyhow::Result<ExitCode> {
    anyhow::bail!("mp285-sim needs a Unix pseudo-terminal")
}
