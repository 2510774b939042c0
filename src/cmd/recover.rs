//! `microinject recover IN.mcap OUT.mcap`: a log cut short by a crash (or
//! with a damaged chunk) rewritten into a complete, indexed one holding
//! every intact message; says how many it kept and where the input stopped.

use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `microinject recover`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log to read (left unchanged).
    pub input: PathBuf,
    /// The complete log to write (must not be the input).
    pub output: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // The error's text names the file and the reason once; no chain to repeat it.
    let r = record::recover(&args.input, &args.output).map_err(|e| anyhow::anyhow!("{e}"))?;
    let span = r.log_time_ns.map_or_else(String::new, |(a, b)| {
        format!(", {:.3} s of log time up to {b} ns", (b - a) as f64 * 1e-9)
    });
    println!(
        "recovered {} messages from {} chunks of {} into {}{span}",
        r.messages,
        r.chunks,
        args.input.display(),
        args.output.display()
    );
    if r.dropped_chunks > 0 || r.orphans > 0 {
        println!(
            "dropped {} damaged chunks and {} messages whose channel was in one",
            r.dropped_chunks, r.orphans
        );
    }
    if r.input_complete {
        println!("the input was complete");
    } else {
        println!("reading stopped: {}", r.stopped);
    }
    Ok(ExitCode::SUCCESS)
}
