//! `run --config FILE` on real devices: each section of the rig file opened
//! by its backend (`config::open`, `rig::sequence`, `rig::zstack`), wrapped
//! in one enum per device so the job is built once whatever the mix, and
//! run by the same `control::Job` as the simulated rig. The tip finder
//! matches the file's `[tip]` template (the picture of this rig's pipette),
//! never the simulator's rendered one.
//!
//! A rig file has no dish stage section (the rigs of RIG.md move the dish by
//! hand), so the job gets [`FixedStage`]: one field of view at (0, 0) that
//! refuses any other position rather than pretending to move.

use std::fmt::Display;
use std::io::Write;

use anyhow::Context;
use control::calibrate::Calibration;
use control::{Job, JobReport, Rig};
use rig::{Camera, ErrorKind, FocusDrive, Frame, Stage, SystemClock};

use crate::config::{open, CameraKind, FocusKind, InjectorKind, ManipulatorKind, RigConfig};

use super::sink::RunSink;

/// A device failure, kept as its kind and its backend's message.
#[derive(Debug, thiserror::Error)]
#[error("{device}: {message}")]
pub struct DeviceError {
    /// Which device (`camera`, `focus`, `stage`).
    device: &'static str,
    /// The backend's error kind.
    kind: ErrorKind,
    /// The backend's message.
    message: String,
}

impl rig::Error for DeviceError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

fn dev<E: rig::Error>(device: &'static str) -> impl Fn(E) -> DeviceError {
    move |e| DeviceError {
        device,
        kind: e.kind(),
        message: e.to_string(),
    }
}

/// The stage of a rig without a motorised stage: one field at (0, 0).
#[derive(Debug, Default)]
pub struct FixedStage;

impl Stage for FixedStage {
    type Error = DeviceError;

    fn position_um(&mut self) -> Result<[f64; 2], DeviceError> {
        Ok([0.0, 0.0])
    }

    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), DeviceError> {
        // Exact comparison on purpose: the only field is the literal origin.
        if target == [0.0, 0.0] {
            Ok(())
        } else {
            Err(DeviceError {
                device: "stage",
                kind: ErrorKind::OutOfRange,
                message: format!(
                    "this rig has no motorised stage; it cannot move to ({}, {}) um",
                    target[0], target[1]
                ),
            })
        }
    }
}

/// The camera of a rig file.
#[derive(Debug)]
pub enum RealCamera {
    /// Image files at a rate.
    Sequence(rig::sequence::SequenceCamera<SystemClock>),
    /// The planes of a z-stack (with [`RealFocus::Zstack`]).
    Zstack(rig::zstack::ZStackCamera),
    /// MCAP replay or V4L2.
    Opened(open::ConfiguredCamera<SystemClock>),
}

impl Camera for RealCamera {
    type Error = DeviceError;

    fn size(&self) -> (usize, usize) {
        match self {
            Self::Sequence(c) => c.size(),
            Self::Zstack(c) => c.size(),
            Self::Opened(c) => c.size(),
        }
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), DeviceError> {
        match self {
            Self::Sequence(c) => c.grab(frame).map_err(dev("camera")),
            Self::Zstack(c) => c.grab(frame).map_err(dev("camera")),
            Self::Opened(c) => c.grab(frame).map_err(dev("camera")),
        }
    }
}

/// The focus drive of a rig file.
#[derive(Debug)]
pub enum RealFocus {
    /// An axis of an MP-285.
    Mp285(Box<rig::focus_mp285::Mp285Focus<Box<dyn serialport::SerialPort>, SystemClock>>),
    /// The planes of the z-stack camera.
    Zstack(rig::zstack::ZStackFocus),
}

impl FocusDrive for RealFocus {
    type Error = DeviceError;

    fn z_um(&mut self) -> Result<f64, DeviceError> {
        match self {
            Self::Mp285(f) => f.z_um().map_err(dev("focus")),
            Self::Zstack(f) => f.z_um().map_err(dev("focus")),
        }
    }

    fn move_z_um(&mut self, z: f64) -> Result<(), DeviceError> {
        match self {
            Self::Mp285(f) => f.move_z_um(z).map_err(dev("focus")),
            Self::Zstack(f) => f.move_z_um(z).map_err(dev("focus")),
        }
    }
}

fn sim_kind_refused(key: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{key} = \"sim\" in a rig file with real devices: the simulated devices only run together; \
         set every kind to \"sim\" or configure this device"
    )
}

fn open_err(key: &str, port: Option<&str>, e: impl Display) -> anyhow::Error {
    let msg = e.to_string();
    match port {
        // The port is named once, by the backend if it already does.
        Some(p) if !msg.contains(p) => anyhow::anyhow!("{key} {p}: {msg}"),
        _ => anyhow::anyhow!("{key}: {msg}"),
    }
}

/// The camera and focus, opened together because a z-stack is both.
fn camera_and_focus(cfg: &RigConfig) -> anyhow::Result<(RealCamera, RealFocus)> {
    let path = cfg
        .camera
        .path
        .as_ref()
        .map(|p| cfg.resolve(p))
        .unwrap_or_default();
    let (camera, mut stack_focus) = match cfg.camera.kind {
        CameraKind::Sim => return Err(sim_kind_refused("camera.kind")),
        CameraKind::Sequence => {
            let cam = rig::sequence::SequenceCamera::open(
                &path,
                cfg.camera.fps,
                cfg.camera.looped,
                SystemClock::new(),
            )
            .map_err(|e| open_err("camera.path", None, e))?;
            (RealCamera::Sequence(cam), None)
        }
        CameraKind::Zstack => {
            let stack = rig::zstack::open(&path).map_err(|e| open_err("camera.path", None, e))?;
            let (cam, focus) = stack.split();
            (RealCamera::Zstack(cam), Some(focus))
        }
        CameraKind::V4l2 | CameraKind::Mcap => {
            let cam = open::camera(cfg, SystemClock::new())
                .map_err(|e| anyhow::anyhow!("camera: {e} (hint: {})", open::camera_hint(cfg)))?;
            (RealCamera::Opened(cam), None)
        }
    };
    let focus = match cfg.focus.kind {
        FocusKind::Sim => return Err(sim_kind_refused("focus.kind")),
        FocusKind::Zstack => match stack_focus.take() {
            Some(f) => RealFocus::Zstack(f),
            None => anyhow::bail!("focus.kind = \"zstack\" needs camera.kind = \"zstack\""),
        },
        FocusKind::Mp285 => RealFocus::Mp285(Box::new(
            open::focus(cfg).map_err(|e| open_err("focus.port", cfg.focus.port.as_deref(), e))?,
        )),
    };
    Ok((camera, focus))
}

/// The tip finder for this rig's pipette, from the file's `[tip]` table.
fn tip_finder(cfg: &RigConfig) -> anyhow::Result<vision::TipFinder> {
    let tip = cfg.tip.as_ref().ok_or_else(|| {
        anyhow::anyhow!(
            "tip.template: missing: a real rig needs a [tip] table with a picture of its own pipette tip \
             (template = \"tip.png\", offset = [column, row] of the tip in it; see rig.example.toml)"
        )
    })?;
    let template = tip
        .template()
        .map_err(|e| anyhow::anyhow!("tip.template {}: {e}", tip.template_path.display()))?;
    Ok(vision::TipFinder::new(template))
}

/// Refuses a simulated device among real ones before anything is opened.
fn refuse_sim_kinds(cfg: &RigConfig) -> anyhow::Result<()> {
    let sims = [
        ("manipulator.kind", cfg.manipulator.kind == ManipulatorKind::Sim),
        ("injector.kind", cfg.injector.kind == InjectorKind::Sim),
        ("camera.kind", cfg.camera.kind == CameraKind::Sim),
        ("focus.kind", cfg.focus.kind == FocusKind::Sim),
    ];
    match sims.iter().find(|(_, sim)| *sim) {
        Some((key, _)) => Err(sim_kind_refused(key)),
        None => Ok(()),
    }
}

/// Opens every device of `cfg` and runs the job into `sink`; returns the
/// report and the calibration the job accepted, if any.
///
/// # Errors
/// When a device is simulated, `[tip]` is missing, a device does not open
/// (naming the key and port) or the job settings are refused.
pub fn run_real<W: Write>(
    cfg: &RigConfig,
    sink: &mut RunSink<W>,
) -> anyhow::Result<(JobReport, Option<Calibration>)> {
    // Checks that need no device come first, so a mistake costs no port.
    refuse_sim_kinds(cfg)?;
    let finder = tip_finder(cfg)?;
    // Then the ports: a missing port is the commonest mistake and the cheapest to find.
    let manipulator = match cfg.manipulator.kind {
        ManipulatorKind::Sim => return Err(sim_kind_refused("manipulator.kind")),
        _ => open::manipulator(cfg)
            .map_err(|e| open_err("manipulator.port", cfg.manipulator.port.as_deref(), e))?,
    };
    let injector = match cfg.injector.kind {
        InjectorKind::Sim => return Err(sim_kind_refused("injector.kind")),
        _ => match open::injector(cfg).map_err(|e| open_err("injector", None, e))? {
            Some(i) => i,
            None => return Err(sim_kind_refused("injector.kind")),
        },
    };
    let (camera, focus) = camera_and_focus(cfg)?;
    // The log's time starts with the rig clock, at the wall-clock time now.
    let clock = SystemClock::new();
    let epoch_ns = super::header::wall_epoch_ns();
    let job_cfg = cfg.job_config();
    let optics = serde_json::json!({
        "um_per_px": cfg.optics.um_per_px,
        "depth_of_field_um": cfg.optics.depth_of_field_um,
        "embryo_diameter_um": [cfg.optics.embryo_diameter_um.0, cfg.optics.embryo_diameter_um.1],
    });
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
    let rig = Rig {
        camera,
        focus,
        manipulator,
        stage: FixedStage,
        injector,
        clock,
    };
    let mut job = Job::new(rig, job_cfg, finder, sink)
        .context("job settings")?
        .with_stopwatch(Box::new(SystemClock::new()));
    let report = job.run();
    Ok((report, job.calibration().cloned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixed_stage_stays_at_its_one_field_and_refuses_others() {
        let mut s = FixedStage;
        assert_eq!(s.position_um().expect("position"), [0.0, 0.0]);
        s.move_to_um([0.0, 0.0]).expect("the one field");
        let err = s.move_to_um([100.0, 0.0]).expect_err("no stage");
        assert_eq!(rig::Error::kind(&err), ErrorKind::OutOfRange);
        assert!(err.to_string().contains("no motorised stage"), "{err}");
    }
}
