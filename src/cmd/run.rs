//! `microinject run`: the whole automatic job, on the simulated rig by
//! default: a progress line per step on stderr, the paper's Table 4 on
//! stdout, the MCAP log with `--log`, the table (CSV, JSON), one annotated
//! PNG per embryo and the focus curves (SVG) with `--out`. The exit status
//! is 0 when every embryo was injected (or deliberately skipped), 1 when
//! any failed or the run stopped safely, 2 on bad input. With `--config
//! FILE` the rig file's settings drive the job, on its real devices unless
//! every device is `sim`, and an accepted calibration is written back to it.

mod real;
pub mod template;

pub use runlog::header::SimRun;
pub use runlog::{header, report, sink};

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use control::calibrate::Calibration;
use control::{Job, JobConfig, JobReport, Rig, Sink, MAX_EMBRYOS};
use rig::SystemClock;
use sim::{SimOptions, SimRig, FOCUS_RANGE_UM, UM_PER_PX};
use vision::TipFinder;

use config::{now_unix_s, write_calibration, CalibrationRecord, RigConfig};
use sink::RunSink;

/// Arguments of `microinject run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run on the simulated rig (the default until a real rig is configured).
    #[arg(long)]
    pub sim: bool,
    /// Seed of the simulated dish.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Embryos in the simulated dish.
    #[arg(long, default_value_t = 4)]
    pub embryos: usize,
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


/// The simulated dish of `run`.
///
/// # Errors
/// When the simulated rig cannot be built.
pub fn sim_rig(run: SimRun) -> anyhow::Result<SimRig> {
    let defaults = SimOptions::default();
    let opts = SimOptions {
        embryos: run.embryos,
        envelope_um: run.envelope_um.unwrap_or(defaults.envelope_um),
        ..defaults
    };
    SimRig::new(run.seed, &opts).map_err(|e| anyhow::anyhow!("the simulated rig: {e}"))
}

/// The job settings of a simulated run: a rig file's (`None`: the
/// simulator's own), with the fields always from the simulated dish.
pub fn sim_job_config(sim: &SimRig, rig_cfg: Option<&RigConfig>) -> JobConfig {
    match rig_cfg {
        // focus.range_um describes a real drive's travel (0-3 mm by default);
        // the simulated drive searches its own, where the simulated dish is.
        Some(c) => JobConfig {
            fields_um: sim.fields_um(),
            focus_range_um: FOCUS_RANGE_UM,
            ..c.job_config()
        },
        None => JobConfig {
            um_per_px: UM_PER_PX,
            fields_um: sim.fields_um(),
            focus_range_um: FOCUS_RANGE_UM,
            ..JobConfig::default()
        },
    }
}

/// Runs the job with `cfg` on the simulated rig into `sink`; `stopwatch`
/// times detection for the table. Returns the report and the calibration
/// the job accepted.
///
/// # Errors
/// When the job settings are refused.
pub fn run_on_sim(
    sim: &mut SimRig,
    cfg: JobConfig,
    finder: TipFinder,
    sink: &mut dyn Sink,
    stopwatch: bool,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    let rig = Rig {
        camera: &mut sim.camera,
        focus: &mut sim.focus,
        manipulator: &mut sim.manipulator,
        stage: &mut sim.stage,
        injector: &mut sim.injector,
        clock: sim.clock.clone(),
    };
    let job = Job::new(rig, cfg, finder, sink).context("job settings")?;
    let mut job = if stopwatch {
        job.with_stopwatch(Box::new(SystemClock::new()))
    } else {
        job
    };
    let report = job.run();
    Ok((report, job.calibration().cloned()))
}

/// The simulated run of `run`: its log header first, then the job.
fn run_sim<W: Write>(
    run: SimRun,
    rig_cfg: Option<&RigConfig>,
    sink: &mut RunSink<W>,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    let mut sim = sim_rig(run)?;
    let cfg = sim_job_config(&sim, rig_cfg);
    let template = sim::tip_template()?;
    let file = rig_cfg.and_then(|c| c.path.as_deref());
    sink.start(&header::sim_config(
        header::COMMAND_RUN,
        run,
        &cfg,
        &template,
        file,
    )?);
    run_on_sim(&mut sim, cfg, TipFinder::new(template), sink, true)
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
    if !(1..=MAX_EMBRYOS).contains(&args.embryos) {
        anyhow::bail!("--embryos {}: must be between 1 and {MAX_EMBRYOS}", args.embryos);
    }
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
    };
    let outcome = match &rig_cfg {
        Some(c) if !c.is_simulated() => real::run_real(c, &mut sink),
        _ => run_sim(run, rig_cfg.as_ref(), &mut sink),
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
    Ok(if report.all_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
