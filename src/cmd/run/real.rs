//! `run --config FILE` on real devices: every section of the rig file opened
//! by `config::open` on one wall clock, shared by the devices, the drivers,
//! the job and so the log, and run by the same `control::Job` as the
//! simulated rig. The tip finder matches the file's `[tip]` template (the
//! picture of this rig's pipette), never the simulator's rendered one.
//!
//! A rig file has no dish stage section yet (the operator moves the dish by
//! hand), so the job gets `FixedStage`: one field of view at (0, 0).

use std::io::{Seek, Write};
use std::sync::Arc;

use anyhow::Context;
use config::{open, RigConfig};
use control::calibrate::Calibration;
use control::{Job, JobReport, Rig};
use devices::stage::FixedStage;
use rig::SystemClock;

use super::sink::RunSink;

/// Opens every device of `cfg` and runs the job into `sink`; returns the
/// report and the calibration the job accepted, if any.
///
/// # Errors
/// When a device is simulated, `[tip]` is missing, a device does not open
/// (naming the key and port) or the job settings are refused.
pub fn run_real<W: Write + Seek>(
    cfg: &RigConfig,
    sink: &mut RunSink<W>,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    // Checks that need no device come first, so a mistake costs no port.
    open::refuse_sim_kinds(cfg)?;
    let finder = vision::TipFinder::new(open::tip_template(cfg)?);
    let clock = Arc::new(SystemClock::new());
    let devices = open::real_devices(cfg, clock.clone())?;
    sink.header(&serde_json::json!({
        "rig": "real",
        "config": cfg.path.as_ref().map(|p| p.display().to_string()),
        "version": env!("CARGO_PKG_VERSION"),
    }));
    let rig = Rig {
        camera: devices.camera,
        focus: devices.focus,
        manipulator: devices.manipulator,
        stage: FixedStage,
        injector: devices.injector,
        clock: clock.clone(),
    };
    let mut job = Job::new(rig, cfg.job_config(), finder, sink)
        .context("job settings")?
        .with_stopwatch(Box::new(clock));
    let report = job.run();
    Ok((report, job.calibration().cloned()))
}
