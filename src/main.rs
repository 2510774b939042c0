//! The `microinject` binary: command line, run-loop wiring and console server.
//!
//! `main` parses the command line, hands it to one `cmd` module and turns
//! its outcome into an exit status; every error becomes one clear line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;
mod error_line;
mod signal;

/// Runs a robotic zebrafish-embryo microinjection rig (simulated by default).
#[derive(Debug, Parser)]
#[command(name = "microinject", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole automatic job: autofocus, detect, calibrate, servo, inject every embryo.
    Run(cmd::run::Args),
    /// The operator console in a browser.
    Serve(cmd::serve::Args),
    /// Find the embryos in image files.
    Detect(cmd::detect::Args),
    /// Find the pipette tip in image files by template matching.
    Tip(cmd::tip::Args),
    /// Focus scores of image files.
    Focus(cmd::focus::Args),
    /// Adaptive mean threshold of an image file, written as a 0/255 PNG.
    Threshold(cmd::threshold::Args),
    /// Two-phase autofocus over a z-stack on disk.
    Autofocus(cmd::autofocus::Args),
    /// Re-run the vision on a recorded log and report the first divergence.
    Replay(cmd::replay::Args),
    /// Rewrite a log cut short by a crash into a complete one.
    Recover(cmd::recover::Args),
    /// Check every configured device.
    Doctor(cmd::doctor::Args),
    /// Talk to an MP-285 controller on a serial port.
    Mp285(cmd::mp285::Args),
    /// Serve a simulated MP-285 on a pseudo-terminal.
    #[command(name = "mp285-sim")]
    Mp285Sim(cmd::mp285_sim::Args),
    /// The simulated world behind real interfaces (ptys, a stream camera); writes a rig file.
    #[command(name = "rig-sim")]
    RigSim(cmd::rig_sim::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Run(a) => cmd::run::run(a),
        Command::Serve(a) => cmd::serve::run(a),
        Command::Detect(a) => cmd::detect::run(a),
        Command::Tip(a) => cmd::tip::run(a),
        Command::Focus(a) => cmd::focus::run(a),
        Command::Threshold(a) => cmd::threshold::run(a),
        Command::Autofocus(a) => cmd::autofocus::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Recover(a) => cmd::recover::run(a),
        Command::Doctor(a) => cmd::doctor::run(a),
        Command::Mp285(a) => cmd::mp285::run(a),
        Command::Mp285Sim(a) => cmd::mp285_sim::run(a),
        Command::RigSim(a) => cmd::rig_sim::run(a),
    };
    match outcome {
        Ok(code) => code,
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            let line = error_line::one_line(&e);
            // A stop the user asked for is not an error, but it is not success either.
            if e.downcast_ref::<signal::Stopped>().is_some() {
                eprintln!("microinject: {line}");
                return ExitCode::from(signal::EXIT_STOPPED);
            }
            eprintln!("microinject: error: {line}");
            ExitCode::from(2)
        }
    }
}

/// A reader that closed our stdout early (`| head`) is not an error.
///
/// Only a bare `BrokenPipe` counts: the stdout writes in `cmd` use `?` without
/// context, while a device error (a serial port hung up, which the OS also
/// reports as a broken pipe) always carries context and must stay an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().count() == 1
        && e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
}
