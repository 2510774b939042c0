//! `run --config FILE` on real devices: every section of the rig file opened
//! by `config::open` on one wall clock, shared by the devices, the drivers,
//! the job and so the log, and run by the same `control::Job` as the
//! simulated rig. The tip finder matches the file's `[tip]` template (the
//! picture of this rig's pipette), never the simulator's rendered one.
//!
//! The dish stage is the file's `[stage]`: one fixed field, a second MP-285,
//! or the operator moving the dish by hand, prompted on the terminal (the
//! question on stderr, the answer, Enter or "s", on stdin) before each field.

use std::io::Write;
use std::sync::Arc;

use anyhow::Context;
use config::{open, RigConfig};
use control::calibrate::Calibration;
use control::{Cancel, Job, JobReport, Target};
use devices::stage::LinePrompt;
use rig::{Manipulator, SystemClock};

use super::sink::RunSink;
use crate::signal::Watch;

/// Opens every device of `cfg` and runs the job into `sink` (aiming at
/// `target` when given); a signal caught by `watch` interrupts the MP-285
/// at once and stops the job. Returns the report and the calibration the
/// job accepted, if any.
///
/// # Errors
/// When a device is simulated, `[tip]` is missing, a device does not open
/// (naming the key and port) or the job settings are refused.
pub fn run_real<W: Write>(
    cfg: &RigConfig,
    target: Option<Target>,
    sink: &mut RunSink<W>,
    watch: &Watch,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    // Checks that need no device come first, so a mistake costs no port.
    open::refuse_sim_kinds(cfg)?;
    let finder = vision::TipFinder::new(open::tip_template(cfg)?);
    // One clock for the devices, the drivers, the job and the log; the log's
    // time starts with it, at the wall-clock time now.
    let clock = Arc::new(SystemClock::new());
    let epoch_ns = super::header::wall_epoch_ns();
    let prompt = LinePrompt::new(std::io::BufReader::new(std::io::stdin()), std::io::stderr());
    let devices = open::real_devices(cfg, clock.clone(), Box::new(prompt))?;
    let mut job_cfg = cfg.job_config();
    if let Some(t) = target {
        job_cfg.target = t;
    }
    let optics = super::header::real_optics(&cfg.optics.microscope, cfg.optics.embryo_diameter_um);
    let template_path = cfg
        .tip
        .as_ref()
        .map(|t| t.template_path.clone())
        .unwrap_or_default();
    sink.start(&super::header::real_config(
        &job_cfg,
        optics,
        finder.template(),
        &template_path,
        cfg.path.as_deref(),
        epoch_ns,
    )?);
    let rig = devices.into_rig(clock.clone());
    let cancel = Cancel::new();
    let (stop, asked) = (rig.manipulator.stop_handle(), cancel.clone());
    watch.on_signal(move || {
        stop.stop();
        asked.request();
    });
    let mut job = Job::new(rig, job_cfg, finder, sink)
        .context("job settings")?
        .with_cancel(cancel)
        .with_stopwatch(Box::new(clock));
    let report = job.run();
    Ok((report, job.calibration().cloned()))
}
