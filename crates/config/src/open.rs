//! Opening the devices a rig file names, every one on the job's clock: the
//! one code path for `run --config` and `doctor`. Each opener names the key
//! to fix when it fails. Simulated kinds are refused among real devices:
//! the simulated devices share one world and only run together.

use std::time::Duration;

use devices::focus_mp285::{FocusError, Mp285Focus};
use devices::injector_serial::{
    CommandConfig, CommandInjector, InjectorError, Line, LineTrigger, LineTriggerConfig,
};
use devices::mcap::McapCamera;
use devices::mp285::Mp285Manipulator;
use devices::sequence::SequenceCamera;
use devices::stage::{FixedStage, ManualStage, Mp285Stage, Prompt};
use devices::stream::StreamCamera;
use devices::zstack::ZStackFocus;
use rig::oriented::Oriented;
use rig::{Camera, Clock, ErrorKind};

use crate::real::{CameraError, Port, RealCamera, RealFocus, RealInjector, RealManipulator, RealStage};
use crate::{
    CameraKind, FocusKind, InjectorKind, LineName, ManipulatorKind, PixelFormat, RigConfig, StageKind,
};

/// The serial read timeout of an injector port: how long one poll for a reply waits.
const INJECTOR_READ_SLICE: Duration = Duration::from_millis(20);

/// Why a device of a rig file could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// A simulated device among real ones.
    #[error(
        "{key} = \"sim\" in a rig file with real devices: the simulated devices only run together; \
         set every kind to \"sim\" or configure this device"
    )]
    Simulated {
        /// The key (`camera.kind`).
        key: &'static str,
    },
    /// A real rig without a `[tip]` table.
    #[error(
        "tip.template: missing: a real rig needs a [tip] table with a picture of its own pipette tip \
         (template = \"tip.png\", offset = [column, row] of the tip in it; see rig.example.toml)"
    )]
    NoTip,
    /// The tip template was refused by the matcher.
    #[error("tip.template {}: {error}", path.display())]
    Tip {
        /// The template file.
        path: std::path::PathBuf,
        /// Why.
        error: vision::VisionError,
    },
    /// An MP-285 (manipulator or focus) did not open or answer.
    #[error("{}", keyed(key, port, &error.to_string()))]
    Mp285 {
        /// The key of its port (`manipulator.port`, `focus.port`).
        key: &'static str,
        /// The port.
        port: String,
        /// The driver's error.
        error: Box<mp285::Error>,
    },
    /// The focus drive's axis, sign or range was refused.
    #[error("focus: {0}")]
    Focus(FocusError),
    /// `focus.kind = "zstack"` with a camera that is not a z-stack.
    #[error("focus.kind = \"zstack\" needs camera.kind = \"zstack\"")]
    ZstackFocus,
    /// A serial port did not open.
    #[error("{key} {port}: cannot open: {reason}")]
    Port {
        /// The key of the port (`injector.port`).
        key: &'static str,
        /// The port.
        port: String,
        /// The OS's reason.
        reason: String,
    },
    /// The injector refused to start.
    #[error("injector: {0}")]
    Injector(InjectorError),
    /// The camera gives another frame size than the file says.
    #[error(
        "camera.width, camera.height: the file says {}x{}, the camera gives {}x{} frames",
        want.0, want.1, got.0, got.1
    )]
    CameraSize {
        /// The size in the file.
        want: (usize, usize),
        /// The camera's.
        got: (usize, usize),
    },
    /// The camera did not open.
    #[error("{key}: {error} (hint: {hint})")]
    Camera {
        /// The key naming it (`camera.path`, `camera.device`).
        key: &'static str,
        /// The backend's error.
        error: CameraError,
        /// What to try.
        hint: String,
    },
}

impl rig::Error for OpenError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Simulated { .. }
            | Self::NoTip
            | Self::Tip { .. }
            | Self::ZstackFocus
            | Self::CameraSize { .. } => ErrorKind::InvalidInput,
            Self::Mp285 { error, .. } => devices::mp285::kind_of(error),
            Self::Focus(e) => rig::Error::kind(e),
            Self::Port { .. } => ErrorKind::Disconnected,
            Self::Injector(e) => rig::Error::kind(e),
            Self::Camera { error, .. } => rig::Error::kind(error),
        }
    }
}

impl OpenError {
    /// True when the serial port itself did not open (the cable, the name,
    /// the permissions), as opposed to a device that does not answer.
    pub fn is_port(&self) -> bool {
        match self {
            Self::Port { .. } => true,
            Self::Mp285 { error, .. } => matches!(**error, mp285::Error::Open { .. }),
            _ => false,
        }
    }
}

/// "key port: message", the port named once even when the message names it too.
fn keyed(key: &str, port: &str, message: &str) -> String {
    if port.is_empty() || message.contains(port) {
        format!("{key}: {message}")
    } else {
        format!("{key} {port}: {message}")
    }
}

/// The devices of a real rig, opened from its file.
#[derive(Debug)]
pub struct RealDevices<C: Clock> {
    /// The camera.
    pub camera: RealCamera<C>,
    /// The focus drive.
    pub focus: RealFocus<C>,
    /// The manipulator.
    pub manipulator: RealManipulator<C>,
    /// The injector.
    pub injector: RealInjector<C>,
    /// The dish stage.
    pub stage: RealStage<C>,
}

/// Refuses a simulated device among real ones, before anything is opened.
///
/// # Errors
/// [`OpenError::Simulated`] naming the first simulated kind.
pub fn refuse_sim_kinds(cfg: &RigConfig) -> Result<(), OpenError> {
    let sims = [
        ("manipulator.kind", cfg.manipulator.kind == ManipulatorKind::Sim),
        ("injector.kind", cfg.injector.kind == InjectorKind::Sim),
        ("camera.kind", cfg.camera.kind == CameraKind::Sim),
        ("focus.kind", cfg.focus.kind == FocusKind::Sim),
    ];
    match sims.iter().find(|(_, sim)| *sim) {
        Some((key, _)) => Err(OpenError::Simulated { key }),
        None => Ok(()),
    }
}

/// This rig's pipette-tip template, from the file's `[tip]` table.
///
/// # Errors
/// [`OpenError::NoTip`] without a `[tip]` table, [`OpenError::Tip`] when the matcher refuses it.
pub fn tip_template(cfg: &RigConfig) -> Result<vision::TipTemplate, OpenError> {
    let tip = cfg.tip.as_ref().ok_or(OpenError::NoTip)?;
    tip.template().map_err(|error| OpenError::Tip {
        path: tip.template_path.clone(),
        error,
    })
}

/// Opens every device of a real rig on `clock`: the ports first (a missing
/// port is the commonest mistake and the cheapest to find), then the camera
/// and the focus drive. A manual stage asks `prompt` before each field.
///
/// # Errors
/// The first device that does not open, naming its key.
pub fn real_devices<C: Clock + Clone>(
    cfg: &RigConfig,
    clock: C,
    prompt: Box<dyn Prompt>,
) -> Result<RealDevices<C>, OpenError> {
    refuse_sim_kinds(cfg)?;
    let manipulator = manipulator(cfg, clock.clone())?;
    let injector = injector(cfg, clock.clone())?.ok_or(OpenError::Simulated { key: "injector.kind" })?;
    let stage = stage(cfg, clock.clone(), prompt)?;
    let (camera, stack_focus) = camera(cfg, clock.clone())?;
    let focus = match cfg.focus.kind {
        FocusKind::Sim => return Err(OpenError::Simulated { key: "focus.kind" }),
        FocusKind::Zstack => RealFocus::Zstack(stack_focus.ok_or(OpenError::ZstackFocus)?),
        FocusKind::Mp285 => RealFocus::Mp285(Box::new(mp285_focus(cfg, clock)?)),
    };
    Ok(RealDevices {
        camera,
        focus,
        manipulator,
        injector,
        stage,
    })
}

/// The control sequence's rig over the devices of a rig file.
pub type RealRig<C, K> =
    control::Rig<RealCamera<C>, RealFocus<C>, RealManipulator<C>, RealStage<C>, RealInjector<C>, K>;

impl<C: Clock> RealDevices<C> {
    /// The devices as the control sequence takes them, on `clock`.
    pub fn into_rig<K>(self, clock: K) -> RealRig<C, K> {
        control::Rig {
            camera: self.camera,
            focus: self.focus,
            manipulator: self.manipulator,
            stage: self.stage,
            injector: self.injector,
            clock,
        }
    }
}

/// The dish stage of a rig file on `clock`; a manual stage asks `prompt`.
///
/// # Errors
/// [`OpenError::Mp285`] naming `stage.port` when its controller does not open or answer.
pub fn stage<C: Clock>(
    cfg: &RigConfig,
    clock: C,
    prompt: Box<dyn Prompt>,
) -> Result<RealStage<C>, OpenError> {
    let s = &cfg.stage;
    match s.kind {
        StageKind::Fixed => Ok(RealStage::Fixed(FixedStage)),
        StageKind::Manual => Ok(RealStage::Manual(ManualStage::new(prompt, s.fields_um().len()))),
        StageKind::Mp285 => {
            let port = s.port.clone().unwrap_or_default();
            let failed = |source| OpenError::Mp285 {
                key: "stage.port",
                port: port.clone(),
                error: Box::new(source),
            };
            let mut envelope = mp285::Config::default().envelope_um;
            envelope[0] = (s.envelope_x_um[0], s.envelope_x_um[1]);
            envelope[1] = (s.envelope_y_um[0], s.envelope_y_um[1]);
            let dcfg = mp285::Config {
                envelope_um: envelope,
                ..mp285::Config::default()
            };
            let mut d = mp285::serial::open(&port, s.baud, dcfg, clock).map_err(failed)?;
            d.set_velocity_um_s(s.speed_um_s).map_err(failed)?;
            Ok(RealStage::Mp285(Box::new(Mp285Stage::new(d, s.axis_sign))))
        }
    }
}

/// The camera of a rig file on `clock`, with the z-stack's focus drive when it is a z-stack.
///
/// # Errors
/// [`OpenError::Camera`] naming the key, the backend's reason and a hint;
/// [`OpenError::Simulated`] for `kind = "sim"`.
pub fn camera<C: Clock>(
    cfg: &RigConfig,
    clock: C,
) -> Result<(RealCamera<C>, Option<ZStackFocus>), OpenError> {
    let c = &cfg.camera;
    let path = c.path.as_ref().map(|p| cfg.resolve(p)).unwrap_or_default();
    let failed = |key: &'static str| {
        move |e: CameraError| OpenError::Camera {
            key,
            error: e,
            hint: camera_hint(cfg),
        }
    };
    let at_path = failed("camera.path");
    match c.kind {
        CameraKind::Sim => Err(OpenError::Simulated { key: "camera.kind" }),
        CameraKind::Sequence => SequenceCamera::open(&path, c.fps, c.looped, clock)
            .map(|cam| (RealCamera::Sequence(cam), None))
            .map_err(|e| at_path(e.into())),
        CameraKind::Zstack => {
            let stack = devices::zstack::open(&path).map_err(|e| at_path(e.into()))?;
            let (cam, focus) = stack.split(clock);
            Ok((RealCamera::Zstack(cam), Some(focus)))
        }
        CameraKind::Mcap => {
            let topic = c.topic.as_deref().unwrap_or(record::topics::CAMERA_IMAGE);
            McapCamera::open(path, topic, clock)
                .map(|cam| (RealCamera::Mcap(cam), None))
                .map_err(|e| at_path(e.into()))
        }
        CameraKind::Stream => {
            let address = c.address.clone().unwrap_or_default();
            let cam =
                StreamCamera::connect(&address, clock).map_err(|e| failed("camera.address")(e.into()))?;
            if cam.size() != (c.width, c.height) {
                return Err(OpenError::CameraSize {
                    want: (c.width, c.height),
                    got: cam.size(),
                });
            }
            Ok((RealCamera::Stream(cam), None))
        }
        CameraKind::V4l2 => {
            let device = c.device.clone().unwrap_or_default();
            let vcfg = devices::v4l2::V4l2Config {
                width: c.width,
                height: c.height,
                fps: c.fps,
                format: match c.format {
                    PixelFormat::Auto => None,
                    PixelFormat::Grey => Some(devices::v4l2::PixelFormat::Grey),
                    PixelFormat::Yuyv => Some(devices::v4l2::PixelFormat::Yuyv),
                    PixelFormat::Mjpeg => Some(devices::v4l2::PixelFormat::Mjpeg),
                },
            };
            let at_device = failed("camera.device");
            #[cfg(target_os = "linux")]
            {
                devices::v4l2::open(&device, &vcfg, clock)
                    .map(|cam| (RealCamera::V4l2(cam), None))
                    .map_err(|e| at_device(e.into()))
            }
            #[cfg(not(target_os = "linux"))]
            match devices::v4l2::open(&device, &vcfg, clock) {
                Err(e) => Err(at_device(e.into())),
                Ok(never) => match never {},
            }
        }
    }
}

/// What to try when the configured camera does not open.
pub fn camera_hint(cfg: &RigConfig) -> String {
    match cfg.camera.kind {
        CameraKind::V4l2 => {
            "`v4l2-ctl --list-devices` names the camera's node; set camera.device to it".into()
        }
        CameraKind::Mcap => "camera.path must be a log written by `microinject run --log FILE.mcap`".into(),
        CameraKind::Zstack => "camera.path must be a directory with stack.csv (file,z_um)".into(),
        CameraKind::Stream => {
            "start the camera bridge first (see examples/stream_bridge_mmcore.py) and set camera.address to where it listens".into()
        }
        _ => "check camera.path (a directory or a pattern such as frames/*.png)".into(),
    }
}

/// The manipulator of a rig file with `kind = "mp285"`, on `clock`: the
/// driver on its port with the configured envelope, flipped by `axis_sign`,
/// speed set.
///
/// # Errors
/// [`OpenError::Mp285`] naming `manipulator.port` (port, status, velocity);
/// [`OpenError::Simulated`] for `kind = "sim"`.
pub fn manipulator<C: Clock>(cfg: &RigConfig, clock: C) -> Result<RealManipulator<C>, OpenError> {
    let m = &cfg.manipulator;
    if m.kind == ManipulatorKind::Sim {
        return Err(OpenError::Simulated {
            key: "manipulator.kind",
        });
    }
    let port = m.port.clone().unwrap_or_default();
    let failed = |source| OpenError::Mp285 {
        key: "manipulator.port",
        port: port.clone(),
        error: Box::new(source),
    };
    let mut d = mp285::serial::open(&port, m.baud, cfg.manipulator_driver_config(), clock).map_err(failed)?;
    d.set_velocity_um_s(m.speed_um_s).map_err(failed)?;
    Ok(Oriented::new(Mp285Manipulator::new(d), m.axis_sign))
}

/// The focus drive of a rig file with `focus.kind = "mp285"`, on `clock`.
///
/// # Errors
/// [`OpenError::Mp285`] naming `focus.port`, or [`OpenError::Focus`] for the axis, sign or range.
pub fn mp285_focus<C: Clock>(cfg: &RigConfig, clock: C) -> Result<Mp285Focus<Port, C>, OpenError> {
    let f = &cfg.focus;
    let port = f.port.clone().unwrap_or_default();
    let failed = |source| OpenError::Mp285 {
        key: "focus.port",
        port: port.clone(),
        error: Box::new(source),
    };
    let axis = f.axis_index();
    let sign = f64::from(f.sign);
    let (lo, hi) = f.range_um;
    let mut envelope = mp285::Config::default().envelope_um;
    envelope[axis] = ((lo * sign).min(hi * sign), (lo * sign).max(hi * sign));
    let dcfg = mp285::Config {
        envelope_um: envelope,
        ..mp285::Config::default()
    };
    let d = mp285::serial::open(&port, f.baud, dcfg, clock).map_err(failed)?;
    let mut drive = Mp285Focus::new(d, axis, f.sign, f.range_um).map_err(OpenError::Focus)?;
    drive.set_velocity_um_s(f.speed_um_s).map_err(|e| match e {
        FocusError::Driver(source) => failed(source),
        other => OpenError::Focus(other),
    })?;
    Ok(drive)
}

/// The injector of a rig file with `injector.kind = "trigger"` or
/// `"command"`, on `clock` (None for `"sim"`).
///
/// # Errors
/// [`OpenError::Port`] when the port does not open, [`OpenError::Injector`]
/// when the backend refuses it (a port without modem lines).
pub fn injector<C: Clock>(cfg: &RigConfig, clock: C) -> Result<Option<RealInjector<C>>, OpenError> {
    let i = &cfg.injector;
    if i.kind == InjectorKind::Sim {
        return Ok(None);
    }
    let port = i.port.clone().unwrap_or_default();
    let p: Port = serialport::new(&port, i.baud)
        .timeout(INJECTOR_READ_SLICE)
        .open()
        .map_err(|e| OpenError::Port {
            key: "injector.port",
            port: port.clone(),
            reason: e.to_string(),
        })?;
    Ok(Some(match i.kind {
        InjectorKind::Trigger => {
            let line = if i.line == Some(LineName::Rts) {
                Line::Rts
            } else {
                Line::Dtr
            };
            let tcfg = LineTriggerConfig {
                line,
                active_high: i.active_high,
                max_pulse_ms: i.max_pulse_ms,
            };
            RealInjector::Trigger(LineTrigger::new(p, &port, tcfg, clock).map_err(OpenError::Injector)?)
        }
        _ => {
            let ccfg = CommandConfig {
                reply_timeout_ms: i.reply_timeout_ms,
                ok_reply: i.ok_reply.clone(),
                max_pulse_ms: i.max_pulse_ms,
            };
            RealInjector::Command(CommandInjector::new(p, &port, ccfg, clock))
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig::{Error as _, SystemClock};

    fn rig_file(text: &str) -> RigConfig {
        RigConfig::from_toml(text, std::path::Path::new("rig.toml")).expect("valid config")
    }

    #[test]
    fn the_manipulator_section_opens_an_oriented_mp285_on_its_port() {
        let sim = mp285::sim::PtySim::start(mp285::sim::SimConfig::default()).expect("pty sim");
        let cfg = rig_file(&format!(
            "[manipulator]\nkind = \"mp285\"\nport = \"{}\"\naxis_sign = [-1, 1, 1]\nenvelope_x_um = [-1000.0, 3000.0]\n",
            sim.path()
        ));
        let mut arm = manipulator(&cfg, SystemClock::new()).expect("opens");
        assert_eq!(
            rig::Manipulator::envelope_um(&arm)[0],
            (-3000.0, 1000.0),
            "program coordinates"
        );
        rig::Manipulator::move_to_um(&mut arm, [500.0, 20.0, 0.0]).expect("move");
        assert_eq!(sim.handle().position_um(), [-500.0, 20.0, 0.0]);
        let err = rig::Manipulator::move_to_um(&mut arm, [2000.0, 0.0, 0.0]).expect_err("outside");
        assert!(err.to_string().to_lowercase().contains("envelope"), "{err}");
        drop(arm);
        let _ = sim.shutdown();
    }

    #[test]
    fn injector_sections_open_their_backends_or_say_why_not() {
        assert!(injector(&rig_file(""), SystemClock::new())
            .expect("sim")
            .is_none());
        let (_master, slave) = serialport::TTYPort::pair().expect("pty");
        let path = serialport::SerialPort::name(&slave).expect("name");
        let trig = rig_file(&format!(
            "[injector]\nkind = \"trigger\"\nport = \"{path}\"\nline = \"dtr\"\n"
        ));
        let err = injector(&trig, SystemClock::new()).expect_err("a pty has no modem lines");
        assert!(matches!(err, OpenError::Injector(_)), "{err}");
        let cmd = rig_file(&format!("[injector]\nkind = \"command\"\nport = \"{path}\"\n"));
        assert!(matches!(
            injector(&cmd, SystemClock::new()),
            Ok(Some(RealInjector::Command(_)))
        ));
        let gone = rig_file("[injector]\nkind = \"command\"\nport = \"/dev/ttyGONE42\"\n");
        let err = injector(&gone, SystemClock::new()).expect_err("missing port");
        assert!(err.to_string().contains("/dev/ttyGONE42"), "{err}");
        assert_eq!(err.kind(), ErrorKind::Disconnected);
    }
}
