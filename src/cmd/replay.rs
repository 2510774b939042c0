//! `microinject replay FILE.mcap`: re-runs the vision on every logged frame
//! that has logged detections, with the detection settings the log's first
//! message records, and checks they are the same; for a log of a simulated
//! `run` (its configuration names the dish), runs the same job again with
//! the logged settings and compares every message as it is produced,
//! commands to the MP-285 byte for byte included. Both passes stream the
//! file, so memory stays bounded whatever the log's length. A log cut by a
//! crash is checked up to its cut. Exits non-zero at the first divergence
//! and names it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use control::{JobConfig, Sink};
use record::json::{Detections, JsonMessage, RunConfig};
use record::replay::{LiveCompare, Pipe};
use record::{replay, topics, LogReader, Message};
use vision::{Detector, ImageView, TipFinder};

use super::run::header::{self, COMMAND_RUN};
use super::run::sink::{detections, RunSink};
use super::run::{run_on_sim, sim_rig, SimRun};

/// Arguments of `microinject replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log of a run (`run --log`).
    pub file: PathBuf,
}

/// A record error as one line: its text already names the file and the
/// reason, so no source chain repeats them.
fn flat(e: record::RecordError) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// The run's configuration, if the log opens with one.
fn run_config(log: &LogReader) -> anyhow::Result<Option<RunConfig>> {
    let Some(first) = log.messages().next() else {
        return Ok(None);
    };
    let Message::Json(j) = first.map_err(flat)? else {
        return Ok(None);
    };
    match j.parse::<RunConfig>() {
        Some(c) => Ok(Some(c.with_context(|| {
            format!(
                "its first message ({}) does not read as a run configuration",
                RunConfig::TOPIC
            )
        })?)),
        None => Ok(None),
    }
}

/// The job settings a configuration records.
fn job_config(c: &RunConfig) -> anyhow::Result<JobConfig> {
    serde_json::from_value(c.job.clone()).with_context(|| {
        format!(
            "the job settings were logged by microinject {}, which this version ({}) cannot read",
            c.version,
            env!("CARGO_PKG_VERSION")
        )
    })
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let name = args.file.display().to_string();
    let log = LogReader::open_partial(&args.file).map_err(flat)?;
    if !log.is_complete() {
        eprintln!(
            "note: {name} was cut short (no footer): checking its {} readable messages; \
             `microinject recover` makes it whole",
            log.summary().message_count
        );
    }
    let config = run_config(&log).with_context(|| name.clone())?;
    let job = config
        .as_ref()
        .map(job_config)
        .transpose()
        .with_context(|| name.clone())?;
    let detect = match &job {
        Some(j) => j.detect.clone(),
        None => {
            eprintln!(
                "note: {name} records no run configuration: detection re-run with the default settings"
            );
            vision::DetectConfig::default()
        }
    };
    if let Some(code) = check_vision(&log, &detect)? {
        return Ok(code);
    }
    let (Some(config), Some(job)) = (config, job) else {
        println!("vision matches; no run configuration, so commands were not re-derived");
        return Ok(ExitCode::SUCCESS);
    };
    let Some(dish) = config
        .sim
        .filter(|_| config.rig == "sim" && config.command == COMMAND_RUN)
    else {
        println!(
            "vision matches; a {} {} log, so commands were not re-derived (only a simulated run can be run again)",
            config.rig, config.command
        );
        return Ok(ExitCode::SUCCESS);
    };
    rerun(&log, &config, job, dish)
}

/// Re-runs detection on every frame that has logged detections; `Some` exit
/// code at the first divergence.
fn check_vision(log: &LogReader, detect: &vision::DetectConfig) -> anyhow::Result<Option<ExitCode>> {
    let mut detector = Detector::new();
    let (mut frames, mut checked) = (0u64, 0u64);
    for step in replay::steps(log, topics::CAMERA_IMAGE) {
        let step = step.map_err(flat)?;
        if step.frame.is_some() {
            frames += 1;
        }
        for m in &step.messages {
            let Message::Json(j) = m else { continue };
            let Some(logged) = j.parse::<Detections>() else {
                continue;
            };
            let logged = logged.with_context(|| format!("detections at {} ns", j.t_ns))?;
            let Some(f) = &step.frame else {
                println!("divergence: detections at {} ns come before any frame", j.t_ns);
                return Ok(Some(ExitCode::from(1)));
            };
            if logged.frame_seq != u64::from(f.seq) {
                println!(
                    "divergence: detections at {} ns name frame {}, but follow frame {}",
                    j.t_ns, logged.frame_seq, f.seq
                );
                return Ok(Some(ExitCode::from(1)));
            }
            let view = ImageView::packed(&f.data, f.width as usize, f.height as usize)
                .with_context(|| format!("frame at {} ns", f.t_ns))?;
            let found = detector
                .detect(&view, detect)
                .with_context(|| format!("frame at {} ns", f.t_ns))?;
            let now = detections(logged.frame_seq, &found);
            if now != logged {
                let show = |d: &Detections| serde_json::to_string(d).unwrap_or_default();
                println!(
                    "divergence: detections on the frame at {} ns: logged {}, re-run gives {}",
                    f.t_ns,
                    show(&logged),
                    show(&now)
                );
                return Ok(Some(ExitCode::from(1)));
            }
            checked += 1;
        }
    }
    eprintln!("{frames} frames, {checked} detection sets re-run: identical");
    Ok(None)
}

/// The run's sink with every event also compared, as it is logged, with the log.
struct Checked<'a, 'l> {
    sink: &'a mut RunSink<Pipe>,
    live: &'a mut LiveCompare<'l>,
    error: Option<record::RecordError>,
}

impl Sink for Checked<'_, '_> {
    fn event(&mut self, t_ns: rig::Nanos, event: &control::Event<'_>) {
        self.sink.event(t_ns, event);
        if self.error.is_none() {
            if let Err(e) = self.live.poll() {
                self.error = Some(e);
            }
        }
    }
}

/// The same job again, on the same simulated dish with the logged settings,
/// compared message by message with the log as it runs.
fn rerun(
    log: &LogReader,
    config: &RunConfig,
    job: JobConfig,
    dish: record::json::SimDish,
) -> anyhow::Result<ExitCode> {
    let run = SimRun {
        seed: dish.seed,
        embryos: usize::try_from(dish.embryos).context("the logged dish size")?,
        envelope_um: dish.envelope_um.map(|e| e.map(|[lo, hi]| (lo, hi))),
        pipette_elevation_deg: dish.pipette_elevation_deg.unwrap_or(sim::PIPETTE_ELEVATION_DEG),
    };
    let template = sim::tip_template()?;
    let now = header::template_info(&template, "sim".into());
    if now.sha256 != config.tip_template.sha256 {
        println!(
            "divergence: the log's tip template (sha256 {}) is not the simulator's (sha256 {})",
            config.tip_template.sha256, now.sha256
        );
        return Ok(ExitCode::from(1));
    }
    let mut sim = sim_rig(run)?;
    let (mut live, pipe) = LiveCompare::new(log);
    let rec = record::Recorder::new(pipe).map_err(|e| anyhow::anyhow!("the re-run's log: {e}"))?;
    let mut sink = RunSink::new(Some(rec), super::run::template::size_px(), false);
    // The logged configuration itself, so the first messages compare equal
    // whatever this version would write.
    sink.start(config);
    let mut checked = Checked {
        sink: &mut sink,
        live: &mut live,
        error: None,
    };
    let aim = super::run::simrun::aim(job.target);
    run_on_sim(
        &mut sim,
        job,
        TipFinder::new(template),
        &mut checked,
        false,
        control::Cancel::new(),
    )?;
    // The ground truth closes a simulated run's log, as `run` writes it.
    super::run::simrun::log_truth(&sim, aim, checked.sink);
    if checked.error.is_none() {
        if let Err(e) = checked.live.poll() {
            checked.error = Some(e);
        }
    }
    if let Some(e) = checked.error.take() {
        return Err(flat(e));
    }
    sink.finish()?;
    match live.finish().map_err(flat)? {
        Some(d) => {
            println!("divergence: {d}");
            Ok(ExitCode::from(1))
        }
        None => {
            println!(
                "replay matches: {} messages, seed {} with {} embryos re-run identically{}",
                log.summary().message_count,
                run.seed,
                run.embryos,
                if log.is_complete() { "" } else { " up to the cut" }
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
