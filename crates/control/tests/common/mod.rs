//! What the tests of the whole job on the simulated rig share: the job's
//! settings for a simulated dish, the simulator's tip template, and one run.

use control::calibrate::Calibration;
use control::{Cancel, Job, JobConfig, JobReport, Rig, Sink};
use sim::{SimRig, FOCUS_RANGE_UM, UM_PER_PX};
use vision::TipFinder;

/// The job settings for `sim`'s dish.
pub fn config(sim: &SimRig) -> JobConfig {
    JobConfig {
        um_per_px: UM_PER_PX,
        fields_um: sim.fields_um(),
        focus_range_um: FOCUS_RANGE_UM,
        ..JobConfig::default()
    }
}

/// A tip template rendered by the synthetic microscope: the pipette in focus on a blank field.
pub fn finder() -> TipFinder {
    TipFinder::new(sim::tip_template().expect("the simulated tip template renders"))
}

/// Runs the job on `sim` with `cfg` into `sink`; returns the report and the calibration it ended with.
pub fn run_with(
    sim: &mut SimRig,
    cfg: JobConfig,
    sink: &mut dyn Sink,
    cancel: Cancel,
) -> (JobReport, Option<Calibration>) {
    let rig = Rig {
        camera: &mut sim.camera,
        focus: &mut sim.focus,
        manipulator: &mut sim.manipulator,
        stage: &mut sim.stage,
        injector: &mut sim.injector,
        clock: sim.clock.clone(),
    };
    let mut job = Job::new(rig, cfg, finder(), sink)
        .expect("valid config")
        .with_cancel(cancel);
    let report = job.run();
    (report, job.calibration().copied())
}
