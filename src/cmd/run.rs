//! `microinject run`: the whole automatic job, on the simulated rig by
//! default: a progress line per step on stderr, the paper's Table 4 on
//! stdout, the MCAP log with `--log`, the table (CSV, JSON), one annotated
//! PNG per embryo and the focus curves (SVG) with `--out`. The exit status
//! is 0 when every embryo was injected (or deliberately skipped), 1 when
//! any failed, none was found or the run stopped safely, 2 on bad input,
//! 130 after SIGINT or SIGTERM (the MP-285 interrupted at once, the pipette
//! withdrawn, the log closed and the table so far written). With `--config
//! FILE` the rig file's settings drive the job, on its real devices unless
//! every device is `sim`; its `[calibration]` is checked and reused, and
//! an accepted calibration is written back to it. A simulated run ends its
//! log with the simulator's ground truth on `/sim/truth`.

mod real;
pub mod template;

pub use runlog::header::SimRun;
pub use runlog::{header, report, simrun, sink};

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use control::calibrate::Calibration;
use control::{Cancel, Job, JobConfig, JobReport, Rig, Sink, Target, MAX_EMBRYOS};
use rig::{Manipulator, SystemClock};
use sim::SimRig;
use vision::TipFinder;

use config::{now_unix_s, write_calibration, CalibrationRecord, RigConfig};
use sink::RunSink;

use crate::signal::{self, Watch};

/// Arguments of `microinject run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run on the simulated rig (the default until a real rig is configured).
    #[arg(long)]
    pub sim: bool,
    /// Seed of the simulated dish.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Embryos in the simulated dish (0: an empty dish).
    #[arg(long, default_value_t = 4)]
    pub embryos: usize,
    /// Where in each embryo the sample goes: yolk (the paper's site), cell or center.
    #[arg(long, value_parser = parse_target)]
    pub target: Option<Target>,
    /// Write every frame and command to this MCAP file.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Write the table (CSV, JSON), annotated PNGs and the focus SVG here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A rig configuration file (real hardware).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub(crate) fn parse_target(s: &str) -> Result<Target, String> {
    Target::parse(s).ok_or_else(|| {
        let names: Vec<&str> = Target::ALL.iter().map(|t| t.name()).collect();
        format!("{s:?} is not a target: use one of {}", names.join(", "))
    })
}

/// The simulated dish of `run`.
///
/// # Errors
/// When the simulated rig cannot be built.
pub fn sim_rig(run: SimRun) -> anyhow::Result<SimRig> {
    simrun::dish(run).map_err(|e| anyhow::anyhow!("the simulated rig: {e}"))
}

/// Runs the job with `cfg` on the simulated rig into `sink`; `stopwatch`
/// times detection for the table; `cancel` stops it. Returns the report
/// and the calibration the job accepted.
///
/// # Errors
/// When the job settings are refused.
pub fn run_on_sim(
    sim: &mut SimRig,
    cfg: JobConfig,
    finder: TipFinder,
    sink: &mut dyn Sink,
    stopwatch: bool,
    cancel: Cancel,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    let rig = Rig {
        camera: &mut sim.camera,
        focus: &mut sim.focus,
        manipulator: &mut sim.manipulator,
        stage: &mut sim.stage,
        injector: &mut sim.injector,
        clock: sim.clock.clone(),
    };
    let job = Job::new(rig, cfg, finder, sink)
        .context("job settings")?
        .with_cancel(cancel);
    let mut job = if stopwatch {
        job.with_stopwatch(Box::new(SystemClock::new()))
    } else {
        job
    };
    let report = job.run();
    Ok((report, job.calibration().cloned()))
}

/// The simulated run of `run`: its log header first, then the job, then
/// the simulator's ground truth on `/sim/truth` (kept apart from every
/// device's own record). A signal interrupts the MP-285 and stops the job.
fn run_sim<W: Write>(
    run: SimRun,
    rig_cfg: Option<&RigConfig>,
    target: Option<Target>,
    sink: &mut RunSink<W>,
    watch: &Watch,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    let mut sim = sim_rig(run)?;
    let mut cfg = simrun::job_config(&sim, rig_cfg.map(RigConfig::job_config));
    if let Some(t) = target {
        cfg.target = t;
    }
    let template = sim::tip_template()?;
    let file = rig_cfg.and_then(|c| c.path.as_deref());
    sink.start(&header::sim_config(
        header::COMMAND_RUN,
        run,
        &cfg,
        &template,
        file,
    )?);
    let cancel = Cancel::new();
    let (stop, asked) = (sim.manipulator.stop_handle(), cancel.clone());
    watch.on_signal(move || {
        stop.stop();
        asked.request();
    });
    let aim = simrun::aim(cfg.target);
    let out = run_on_sim(&mut sim, cfg, TipFinder::new(template), sink, true, cancel)?;
    simrun::log_truth(&sim, aim, sink);
    Ok(out)
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // Refused before the log is created, so a bad file leaves nothing half-written.
    let rig_cfg = match &args.config {
        Some(p) => Some(RigConfig::load(p).map_err(|e| anyhow::anyhow!("--config {e}"))?),
        None => None,
    };
    if args.sim && rig_cfg.as_ref().is_some_and(|c| !c.is_simulated()) {
        anyhow::bail!("--sim with --config naming real devices: drop one of them");
    }
    if args.embryos > MAX_EMBRYOS {
        anyhow::bail!("--embryos {}: must be between 0 and {MAX_EMBRYOS}", args.embryos);
    }
    // Watched before any device opens: a signal during setup still stops what follows.
    let watch = signal::watch().context("cannot watch for Ctrl-C (SIGINT)")?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create --out {}", out.display()))?;
    }
    let rec = match &args.log {
        Some(p) => Some(record::create_file(p).map_err(|e| anyhow::anyhow!("--log {}: {e}", p.display()))?),
        None => None,
    };
    let tw = template::size_px();
    let mut sink: RunSink<BufWriter<File>> = RunSink::new(rec, tw, true);
    if let Some(out) = &args.out {
        sink = sink.with_pictures(out.clone());
    }
    let run = SimRun {
        seed: args.seed,
        embryos: args.embryos,
        envelope_um: rig_cfg.as_ref().map(|c| c.manipulator.envelope_um()),
        pipette_elevation_deg: sim::PIPETTE_ELEVATION_DEG,
    };
    let outcome = match &rig_cfg {
        Some(c) if !c.is_simulated() => real::run_real(c, args.target, &mut sink, &watch),
        _ => run_sim(run, rig_cfg.as_ref(), args.target, &mut sink, &watch),
    };
    // Close the log cleanly whatever happened.
    let closed = sink.finish();
    let (report, calibration) = outcome?;
    closed?;
    sink.pictures_result()?;
    if let (Some(c), Some(cal)) = (&rig_cfg, calibration) {
        if let Some(path) = &c.path {
            let rec = CalibrationRecord::new(&cal, now_unix_s());
            write_calibration(path, &rec)
                .map_err(|e| anyhow::anyhow!("writing the calibration back: {e}"))?;
            eprintln!("calibration written to [calibration] of {}", path.display());
        }
    }
    print!("{}", report::table(&report));
    if let Some(out) = &args.out {
        report::write_out(out, &report, &sink.focus_curves)?;
    }
    if let Some(signal) = watch.caught() {
        return Err(anyhow::Error::new(signal::Stopped {
            signal,
            what: format!(
                "the run after {} of {} embryos injected; the pipette was withdrawn and the log closed",
                report.injected(),
                report.rows.len()
            ),
        }));
    }
    if let Some(line) = report.nothing_found_line() {
        eprintln!("microinject: {line}");
    }
    Ok(if report.all_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
