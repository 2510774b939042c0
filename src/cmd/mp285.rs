//! `microinject mp285`: bench work on a real MP-285 (or any port that speaks
//! its protocol, such as `microinject mp285-sim`). Positions are in um.

use std::process::ExitCode;

use anyhow::{anyhow, bail, Context};
use mp285::{Config, Resolution, Um, Velocity};
use numfmt::{Num, Num3};

use crate::signal;

/// Arguments of `microinject mp285`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Serial device of the controller (e.g. /dev/ttyUSB0, or the path printed by mp285-sim).
    #[arg(long, value_name = "DEV")]
    pub port: String,
    /// Baud rate (the MP-285 uses 9600).
    #[arg(long, default_value_t = 9600)]
    pub baud: u32,
    /// Travel envelope: every move target must lie within +/- this many um on each axis (at most 12500).
    #[arg(long, value_name = "UM", default_value_t = 12_500.0)]
    pub envelope_um: f64,
    /// What to do.
    #[command(subcommand)]
    pub action: Action,
}

/// One bench operation.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Print the position: x y z in um.
    Position,
    /// Print the status block, one field per line.
    Status,
    /// Move to X Y Z um (absolute), wait until done, print the position reached.
    Move {
        /// Target x in um.
        #[arg(allow_negative_numbers = true, allow_hyphen_values = true)]
        x: f64,
        /// Target y in um.
        #[arg(allow_negative_numbers = true, allow_hyphen_values = true)]
        y: f64,
        /// Target z in um.
        #[arg(allow_negative_numbers = true, allow_hyphen_values = true)]
        z: f64,
    },
    /// Set the velocity to V um/s (coarse resolution unless --fine) and read it back.
    Velocity {
        /// Speed in um/s (whole number; at most 3000 coarse, 1310 fine).
        #[arg(allow_negative_numbers = true, allow_hyphen_values = true)]
        v: f64,
        /// Fine resolution (50 microsteps per step).
        #[arg(long)]
        fine: bool,
    },
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let e = args.envelope_um;
    if !(e.is_finite() && e > 0.0 && e <= 12_500.0) {
        bail!(
            "--envelope-um {}: must be above 0 and at most 12500 (the MP-285's travel)",
            Num(e)
        );
    }
    let cfg = Config {
        envelope_um: [(-e, e); 3],
        ..Config::default()
    };
    // Every argument is checked before the port is opened, so a refusal has
    // sent nothing at all, and a dead link cannot hide it behind a timeout.
    let velocity = match &args.action {
        Action::Velocity { v, fine } => Some(parse_velocity(*v, *fine)?),
        _ => None,
    };
    if let Action::Move { x, y, z } = args.action {
        cfg.check_envelope([x, y, z])
            .map_err(|e| anyhow!("{e} (refused before {} was opened)", args.port))?;
    }
    // Only a move needs the signals: every other action ends by itself and
    // moves nothing, so Ctrl-C may end it at once.
    let signals = match args.action {
        Action::Move { .. } => Some(signal::watch().context("cannot watch for Ctrl-C (SIGINT)")?),
        _ => None,
    };
    let mut d = open(&args.port, args.baud, cfg)?;
    match args.action {
        Action::Position => print_position(dev(d.position_um())?),
        Action::Status => {
            let s = dev(d.status())?;
            print_status(&s);
        }
        Action::Move { x, y, z } => {
            let target = [x, y, z];
            let signals = signals.context("signals are watched for every move")?;
            let stop = d.interrupt_handle();
            signals.on_signal(move || stop.trigger());
            let what = format!("the move to {} um", Num3(target));
            if let Some(signal) = signals.caught() {
                return Err(
                    anyhow!("nothing moved: the signal came while the port was opening")
                        .context(signal::Stopped { signal, what }),
                );
            }
            eprintln!("mp285: moving to {}; Ctrl-C stops the move", Um(target));
            if let Err(e) = d.move_to_um(target) {
                let e = anyhow!("{e}");
                return Err(match signals.caught() {
                    Some(signal) => e.context(signal::Stopped { signal, what }),
                    None => e.context(what),
                });
            }
            let reached = dev(d.position_um())?;
            print_position(reached);
            if let Some(signal) = signals.caught() {
                return Err(anyhow!("the move had already ended at {}", Um(reached))
                    .context(signal::Stopped { signal, what }));
            }
        }
        Action::Velocity { .. } => {
            if let Some(v) = velocity {
                dev(d.set_velocity(v))?;
                let res = if v.resolution() == Resolution::Fine {
                    "fine"
                } else {
                    "coarse"
                };
                println!(
                    "velocity {} um/s {res} (XSPEED 0x{:04x} read back)",
                    v.um_s(),
                    v.word()
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Opens the port and runs the driver's opening sequence (`s`, then `a`).
fn open(port: &str, baud: u32, cfg: Config) -> anyhow::Result<mp285::serial::SerialDriver> {
    mp285::serial::open(port, baud, cfg, rig::SystemClock::new()).map_err(|e| match e {
        // Its text names the port already.
        mp285::Error::Open { .. } => anyhow!("{e}"),
        e => anyhow!("{e}").context(format!("opening the MP-285 on {port}")),
    })
}

/// A driver error as one message. Its text already names the cause; keeping
/// the `io::Error` source out of the chain stops a lost link (which the serial
/// port reports as a broken pipe) from passing for a closed stdout in `main`.
fn dev<T>(r: Result<T, mp285::Error>) -> anyhow::Result<T> {
    r.map_err(|e| anyhow!("{e}"))
}

fn parse_velocity(v: f64, fine: bool) -> anyhow::Result<Velocity> {
    let res = if fine {
        Resolution::Fine
    } else {
        Resolution::Coarse
    };
    let max = if fine {
        mp285::MAX_FINE_UM_S
    } else {
        mp285::MAX_COARSE_UM_S
    };
    if !(v.is_finite() && v.fract() == 0.0 && v >= 1.0 && v <= f64::from(max)) {
        bail!(
            "velocity {}: must be a whole number of um/s from 1 to {max} ({res:?} resolution)",
            Num(v)
        );
    }
    // ok: checked to be a whole number within 1..=3000 just above
    Velocity::new(v as u16, res).with_context(|| format!("velocity {}", Num(v)))
}

fn print_position(p: [f64; 3]) {
    println!("{:.2} {:.2} {:.2}", p[0], p[1], p[2]);
}

fn print_status(s: &mp285::Status) {
    let v = Velocity::from_word(s.xspeed);
    println!(
        "FLAGS 0x{:02x} ({} mode)",
        s.flags,
        if s.is_relative() { "relative" } else { "absolute" }
    );
    println!("UDIRX {}\nUDIRY {}\nUDIRZ {}", s.udirx, s.udiry, s.udirz);
    println!(
        "ROE_VARI {}\nUOFFSET {}\nURANGE {}\nPULSE {}\nUSPEED {}",
        s.roe_vari, s.uoffset, s.urange, s.pulse, s.uspeed
    );
    println!("INDEVICE {}\nFLAGS_2 0x{:02x}", s.indevice, s.flags_2);
    println!(
        "JUMPSPD {}\nHIGHSPD {}\nDEAD {}\nWATCH_DOG {}",
        s.jumpspd, s.highspd, s.dead, s.watch_dog
    );
    println!("STEP_DIV {}\nSTEP_MUL {}", s.step_div, s.step_mul);
    println!(
        "XSPEED 0x{:04x} ({} um/s {:?})",
        s.xspeed,
        v.um_s(),
        v.resolution()
    );
    println!("VERSION {} (v{})", s.version, s.version_string());
}
