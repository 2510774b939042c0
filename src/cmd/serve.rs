//! `microinject serve`: the operator console in a browser, on the
//! simulated rig, or with `--config rig.toml` on the devices of a rig file
//! (the same devices and control code as `run --config`).
//!
//! SIGINT or SIGTERM interrupts the manipulator at once, then ends the
//! session as Exit does (the action under way stops at its next step, the
//! log is closed with its summary, report.json written) and exits 130.
//!
//! Binds 127.0.0.1:8285 by default. Any other address needs `--bind` and a
//! token: from `--token-file FILE`, the `MICROINJECT_TOKEN` environment
//! variable or `--token T` (which every user of the machine sees in `ps`),
//! or one is generated and printed. With a token every request must carry
//! it; the printed URL does.

use std::io::{Read as _, Write as _};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use config::RigConfig;

use crate::signal;

/// How many embryos a simulated dish may hold: more than a dish of real
/// embryos in one field, and few enough to render.
const EMBRYOS: std::ops::RangeInclusive<u64> = 1..=200;

/// The environment variable that may hold the access token.
pub const TOKEN_ENV: &str = "MICROINJECT_TOKEN";

/// Longest token file read (a token is at most 128 characters).
const TOKEN_FILE_MAX: u64 = 4096;

/// Arguments of `microinject serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Drive the simulated rig (the default without --config).
    #[arg(long)]
    pub sim: bool,
    /// A rig file: drive its devices (as `run --config` does).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Address to listen on; anything but loopback needs a token.
    #[arg(long, default_value = "127.0.0.1:8285", value_name = "ADDR")]
    pub bind: SocketAddr,
    /// Access token (8-128 characters of A-Z a-z 0-9 - _ . ~); generated when binding beyond loopback.
    /// Every user of the machine sees it in `ps`: prefer --token-file or MICROINJECT_TOKEN.
    #[arg(long, value_name = "T", conflicts_with = "token_file")]
    pub token: Option<String>,
    /// Read the access token from FILE (surrounding whitespace ignored); with neither
    /// --token nor --token-file, the MICROINJECT_TOKEN environment variable is read.
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// Seed of the simulated rig.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where in each embryo the sample goes: yolk (the paper's site), cell or
    /// center (default: the rig file's [target], else yolk).
    #[arg(long, value_parser = super::run::parse_target)]
    pub target: Option<control::Target>,
    /// Embryos in the simulated dish (1-200).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(EMBRYOS))]
    pub embryos: u64,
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

/// Reads a token file, bounded, refusing anything but a regular file.
fn read_token_file(path: &Path) -> anyhow::Result<String> {
    let shown = path.display();
    let meta = std::fs::metadata(path).with_context(|| format!("--token-file {shown}"))?;
    if !meta.is_file() {
        anyhow::bail!("--token-file {shown}: not a regular file");
    }
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(TOKEN_FILE_MAX + 1).read_to_string(&mut text))
        .with_context(|| format!("--token-file {shown}"))?;
    if text.len() as u64 > TOKEN_FILE_MAX {
        anyhow::bail!(
            "--token-file {shown}: longer than {TOKEN_FILE_MAX} bytes; a token is 8-128 characters"
        );
    }
    Ok(text.trim().to_string())
}

/// The token from the first source given: --token, --token-file, then the environment.
fn given_token(args: &Args) -> anyhow::Result<Option<(String, String)>> {
    if let Some(t) = &args.token {
        return Ok(Some((t.clone(), "--token".into())));
    }
    if let Some(path) = &args.token_file {
        let t = read_token_file(path)?;
        return Ok(Some((t, format!("--token-file {}", path.display()))));
    }
    match std::env::var(TOKEN_ENV) {
        Ok(t) => Ok(Some((t.trim().to_string(), TOKEN_ENV.to_string()))),
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(_)) => {
            anyhow::bail!(
                "{TOKEN_ENV} must be 8-128 characters of A-Z a-z 0-9 - _ . ~ (it is not even UTF-8)"
            )
        }
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let token = match (given_token(&args)?, args.bind.ip().is_loopback()) {
        (Some((t, from)), _) if !console::token_is_safe(&t) => {
            anyhow::bail!("{from}: the token must be 8-128 characters of A-Z a-z 0-9 - _ . ~")
        }
        (Some((t, _)), _) => Some(t),
        (None, true) => None,
        (None, false) => {
            Some(console::access::random_hex(16).context("cannot generate a token (reading /dev/urandom)")?)
        }
    };
    if !(args.speed.is_finite() && args.speed >= 0.0) {
        anyhow::bail!("--speed must be a number >= 0, got {}", numfmt::Num(args.speed));
    }
    // Refused before anything is created, so a bad file leaves nothing behind.
    let rig_cfg = match &args.config {
        Some(p) => Some(RigConfig::load(p).map_err(|e| anyhow::anyhow!("--config {e}"))?),
        None => None,
    };
    let real = rig_cfg.as_ref().filter(|c| !c.is_simulated());
    if args.sim && real.is_some() {
        anyhow::bail!("--sim with --config naming real devices: drop one of them");
    }
    let watch = signal::watch().context("cannot watch SIGINT and SIGTERM")?;
    let run_dir = args.out.clone().unwrap_or_else(console::worker::default_run_dir);
    std::fs::create_dir_all(&run_dir).with_context(|| format!("cannot create {}", run_dir.display()))?;
    let log_path = args.log.clone().unwrap_or_else(|| run_dir.join("console.mcap"));
    let shutdown = console::Shutdown::new();
    let backend: Box<dyn console::backend::Backend> = match real {
        Some(c) => {
            let prompt = console::prompt::ConsolePrompt::new(shutdown.clone());
            let b = console::real::RealBackend::open(c, args.target, &log_path, Box::new(prompt.clone()))?;
            Box::new(b.with_prompt(prompt))
        }
        None => {
            let run = runlog::header::SimRun {
                seed: args.seed,
                embryos: args.embryos as usize,
                envelope_um: rig_cfg.as_ref().map(|c| c.manipulator.envelope_um()),
                pipette_elevation_deg: sim::PIPETTE_ELEVATION_DEG,
            };
            let b = console::sim::SimBackend::new(run, rig_cfg.as_ref(), args.target, args.speed, &log_path)?;
            Box::new(b)
        }
    };
    // Motion stops first, at once; then the session ends like Exit.
    let stop = backend.stop_handle();
    let ending = shutdown.clone();
    watch.on_signal(move || {
        stop.stop();
        ending.request();
    });
    let cfg = console::Config {
        bind: args.bind,
        token,
        run_dir: run_dir.clone(),
        log_path: log_path.clone(),
        shutdown,
    };
    let served = console::serve(cfg, backend, |url| {
        // The first line is the URL (scripts and tests read it); then where files go.
        println!("{url}");
        println!("run directory {}, log {}", run_dir.display(), log_path.display());
        let _ = std::io::stdout().flush();
    });
    if let Some(sig) = watch.caught() {
        served?;
        return Err(signal::Stopped {
            signal: sig,
            what: format!(
                "the console (motion interrupted; log {} closed, report in {})",
                log_path.display(),
                run_dir.display()
            ),
        }
        .into());
    }
    served?;
    Ok(ExitCode::SUCCESS)
}
