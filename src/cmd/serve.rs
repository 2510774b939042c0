//! `microinject serve`: the operator console in a browser.
//!
//! Binds 127.0.0.1:8285 by default. Any other address needs `--bind` and a
//! token: `--token T`, or one is generated and printed. With a token every
//! request must carry it; the printed URL does.

use std::io::Write as _;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;

use crate::console;

/// Arguments of `microinject serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Drive the simulated rig (the default until real backends are configured).
    #[arg(long)]
    pub sim: bool,
    /// Address to listen on; anything but loopback needs a token.
    #[arg(long, default_value = "127.0.0.1:8285", value_name = "ADDR")]
    pub bind: SocketAddr,
    /// Access token (8-128 characters of A-Z a-z 0-9 - _ . ~); generated when binding beyond loopback.
    #[arg(long, value_name = "T")]
    pub token: Option<String>,
    /// Seed of the simulated rig.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Embryos in the simulated dish.
    #[arg(long, default_value_t = 3)]
    pub embryos: usize,
    /// Run directory for saved images, the report and (by default) the log.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The MCAP log (default: DIR/console.mcap).
    #[arg(long, value_name = "FILE.mcap")]
    pub log: Option<PathBuf>,
    /// Simulated seconds per wall-clock second while an action runs (0: as fast as possible).
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    pub speed: f64,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let token = match (&args.token, args.bind.ip().is_loopback()) {
        (Some(t), _) if !console::token_is_safe(t) => {
            anyhow::bail!("--token must be 8-128 characters of A-Z a-z 0-9 - _ . ~")
        }
        (Some(t), _) => Some(t.clone()),
        (None, true) => None,
        (None, false) => {
            Some(console::access::random_hex(16).context("cannot generate a token (reading /dev/urandom)")?)
        }
    };
    if !(args.speed.is_finite() && args.speed >= 0.0) {
        anyhow::bail!("--speed must be a number >= 0, got {}", numfmt::Num(args.speed));
    }
    let run_dir = args.out.clone().unwrap_or_else(console::worker::default_run_dir);
    std::fs::create_dir_all(&run_dir).with_context(|| format!("cannot create {}", run_dir.display()))?;
    let log_path = args.log.clone().unwrap_or_else(|| run_dir.join("console.mcap"));
    let backend = console::sim::SimBackend::new(args.seed, args.embryos, args.speed, &log_path)?;
    let cfg = console::Config {
        bind: args.bind,
        token,
        run_dir: run_dir.clone(),
        log_path: log_path.clone(),
    };
    console::serve(cfg, Box::new(backend), |url| {
        // The first line is the URL (scripts and tests read it); then where files go.
        println!("{url}");
        println!("run directory {}, log {}", run_dir.display(), log_path.display());
        let _ = std::io::stdout().flush();
    })?;
    Ok(ExitCode::SUCCESS)
}
