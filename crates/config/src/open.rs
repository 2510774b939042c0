//! Devices opened from a rig file: the MCAP replay and V4L2 cameras, and
//! the real manipulator, focus drive and injector built from their sections.

use devices::mcap::McapCamera;
use rig::{Camera, Clock, ErrorKind, Frame, Injector, SystemClock};

use super::{CameraKind, InjectorKind, LineName, RigConfig};

/// Why a camera from the rig file could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The MCAP log could not be played.
    #[error(transparent)]
    Mcap(#[from] devices::mcap::McapError),
    /// A serial port did not open.
    #[error("{port}: cannot open: {reason}")]
    Port {
        /// The port.
        port: String,
        /// The OS's reason.
        reason: String,
    },
    /// The injector backend refused to start.
    #[error(transparent)]
    Injector(#[from] devices::injector_serial::InjectorError),
    /// The V4L2 camera failed.
    #[error(transparent)]
    V4l2(#[from] devices::v4l2::V4l2Error),
    /// This backend is not in this build, or this kind is opened elsewhere.
    #[error("camera.kind = {kind}: {reason}")]
    Unsupported {
        /// The kind.
        kind: String,
        /// Why.
        reason: String,
    },
}

impl rig::Error for OpenError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Mcap(e) => rig::Error::kind(e),
            Self::Unsupported { .. } => ErrorKind::InvalidInput,
            Self::V4l2(e) => rig::Error::kind(e),
            Self::Port { .. } => ErrorKind::Disconnected,
            Self::Injector(e) => rig::Error::kind(e),
        }
    }
}

/// A camera opened here: the MCAP replay or (with the `v4l2` feature) a V4L2 camera.
#[derive(Debug)]
pub enum ConfiguredCamera<C: Clock> {
    /// Frames of a recorded log.
    Mcap(McapCamera<C>),
    /// A V4L2 camera.
    #[cfg(feature = "v4l2")]
    V4l2(devices::v4l2::V4l2Camera<C>),
}

impl<C: Clock> ConfiguredCamera<C> {
    /// A short description for `doctor`.
    pub fn label(&self) -> String {
        match self {
            Self::Mcap(m) => m.label(),
            #[cfg(feature = "v4l2")]
            Self::V4l2(v) => format!("({:?}, driver rate {:.1} fps) ", v.format(), v.fps()),
        }
    }
}

impl<C: Clock> Camera for ConfiguredCamera<C> {
    type Error = OpenError;

    fn size(&self) -> (usize, usize) {
        match self {
            Self::Mcap(m) => m.size(),
            #[cfg(feature = "v4l2")]
            Self::V4l2(v) => v.size(),
        }
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), OpenError> {
        match self {
            Self::Mcap(m) => Ok(m.grab(frame)?),
            #[cfg(feature = "v4l2")]
            Self::V4l2(v) => Ok(v.grab(frame)?),
        }
    }
}

/// Opens the camera of kinds `mcap` and `v4l2` (the others are opened by their crates directly).
///
/// # Errors
/// [`OpenError`] naming the file or device and why.
pub fn camera<C: Clock>(cfg: &RigConfig, clock: C) -> Result<ConfiguredCamera<C>, OpenError> {
    match cfg.camera.kind {
        CameraKind::Mcap => {
            let path = cfg
                .camera
                .path
                .as_ref()
                .map(|p| cfg.resolve(p))
                .unwrap_or_default();
            let topic = cfg
                .camera
                .topic
                .as_deref()
                .unwrap_or(record::topics::CAMERA_IMAGE);
            Ok(ConfiguredCamera::Mcap(McapCamera::open(path, topic, clock)?))
        }
        CameraKind::V4l2 => {
            let device = cfg.camera.device.clone().unwrap_or_default();
            let vcfg = devices::v4l2::V4l2Config {
                width: cfg.camera.width,
                height: cfg.camera.height,
                fps: cfg.camera.fps,
                format: match cfg.camera.format {
                    super::PixelFormat::Auto => None,
                    super::PixelFormat::Grey => Some(devices::v4l2::PixelFormat::Grey),
                    super::PixelFormat::Yuyv => Some(devices::v4l2::PixelFormat::Yuyv),
                    super::PixelFormat::Mjpeg => Some(devices::v4l2::PixelFormat::Mjpeg),
                },
            };
            #[cfg(feature = "v4l2")]
            {
                Ok(ConfiguredCamera::V4l2(devices::v4l2::open(
                    &device, &vcfg, clock,
                )?))
            }
            #[cfg(not(feature = "v4l2"))]
            match devices::v4l2::open(&device, &vcfg, clock) {
                Err(e) => Err(e.into()),
                Ok(never) => match never {},
            }
        }
        other => Err(OpenError::Unsupported {
            kind: format!("{other:?}").to_lowercase(),
            reason: "opened by its own backend".into(),
        }),
    }
}

/// The manipulator of a rig file with `kind = "mp285"`: the driver on its port
/// with the configured envelope, flipped by `axis_sign`, speed set.
///
/// # Errors
/// The driver's error (port, status, velocity).
pub fn manipulator(
    cfg: &RigConfig,
) -> Result<
    rig::oriented::Oriented<devices::mp285::Mp285Manipulator<Box<dyn serialport::SerialPort>, SystemClock>>,
    mp285::Error,
> {
    let m = &cfg.manipulator;
    let port = m.port.clone().unwrap_or_default();
    let mut d = mp285::serial::open(&port, m.baud, cfg.manipulator_driver_config())?;
    d.set_velocity_um_s(m.speed_um_s)?;
    Ok(rig::oriented::Oriented::new(
        devices::mp285::Mp285Manipulator::new(d),
        m.axis_sign,
    ))
}

/// The focus drive of a rig file with `focus.kind = "mp285"`.
///
/// # Errors
/// The driver's error, or a setup error for the axis, sign or range.
pub fn focus(
    cfg: &RigConfig,
) -> Result<
    devices::focus_mp285::Mp285Focus<Box<dyn serialport::SerialPort>, SystemClock>,
    devices::focus_mp285::FocusError,
> {
    let f = &cfg.focus;
    let port = f.port.clone().unwrap_or_default();
    let axis = f.axis_index();
    let sign = f64::from(f.sign);
    let (lo, hi) = f.range_um;
    let mut envelope = mp285::Config::default().envelope_um;
    envelope[axis] = ((lo * sign).min(hi * sign), (lo * sign).max(hi * sign));
    let dcfg = mp285::Config {
        envelope_um: envelope,
        ..mp285::Config::default()
    };
    let d = mp285::serial::open(&port, f.baud, dcfg)?;
    let mut drive = devices::focus_mp285::Mp285Focus::new(d, axis, f.sign, f.range_um)?;
    drive.set_velocity_um_s(f.speed_um_s)?;
    Ok(drive)
}

/// A real injector from a rig file.
#[derive(Debug)]
pub enum ConfiguredInjector {
    /// A pulse on DTR or RTS.
    Trigger(devices::injector_serial::LineTrigger<Box<dyn serialport::SerialPort>, SystemClock>),
    /// A `P <ms>` command box.
    Command(devices::injector_serial::CommandInjector<Box<dyn serialport::SerialPort>, SystemClock>),
}

impl Injector for ConfiguredInjector {
    type Error = devices::injector_serial::InjectorError;

    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), Self::Error> {
        match self {
            Self::Trigger(t) => t.pulse(pressure_kpa, duration_ms),
            Self::Command(c) => c.pulse(pressure_kpa, duration_ms),
        }
    }

    fn drain_wire(&mut self, out: &mut Vec<rig::WireRecord>) {
        match self {
            Self::Trigger(t) => t.drain_wire(out),
            Self::Command(c) => c.drain_wire(out),
        }
    }
}

/// The injector of a rig file with `injector.kind = "trigger"` or `"command"` (None for `"sim"`).
///
/// # Errors
/// [`OpenError::Port`] when the port does not open, or the backend's error.
pub fn injector(cfg: &RigConfig) -> Result<Option<ConfiguredInjector>, OpenError> {
    use devices::injector_serial::{CommandConfig, CommandInjector, Line, LineTrigger, LineTriggerConfig};
    let i = &cfg.injector;
    if i.kind == InjectorKind::Sim {
        return Ok(None);
    }
    let port = i.port.clone().unwrap_or_default();
    let p = serialport::new(&port, i.baud)
        .timeout(std::time::Duration::from_millis(20))
        .open()
        .map_err(|e| OpenError::Port {
            port: port.clone(),
            reason: e.to_string(),
        })?;
    let clock = SystemClock::new();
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
            ConfiguredInjector::Trigger(LineTrigger::new(p, &port, tcfg, clock)?)
        }
        _ => {
            let ccfg = CommandConfig {
                reply_timeout_ms: i.reply_timeout_ms,
                ok_reply: i.ok_reply.clone(),
                max_pulse_ms: i.max_pulse_ms,
            };
            ConfiguredInjector::Command(CommandInjector::new(p, &port, ccfg, clock))
        }
    }))
}

/// What to try when the configured camera does not open.
pub fn camera_hint(cfg: &RigConfig) -> String {
    match cfg.camera.kind {
        CameraKind::V4l2 => {
            "`v4l2-ctl --list-devices` names the camera's node; set camera.device to it".into()
        }
        CameraKind::Mcap => "camera.path must be a log written by `microinject run --log FILE.mcap`".into(),
        _ => "check camera.path".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig::Error as _;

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
        let mut arm = manipulator(&cfg).expect("opens");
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
        assert!(injector(&rig_file("")).expect("sim").is_none());
        let (_master, slave) = serialport::TTYPort::pair().expect("pty");
        let path = serialport::SerialPort::name(&slave).expect("name");
        let trig = rig_file(&format!(
            "[injector]\nkind = \"trigger\"\nport = \"{path}\"\nline = \"dtr\"\n"
        ));
        let err = injector(&trig).expect_err("a pty has no modem lines");
        assert!(matches!(err, OpenError::Injector(_)), "{err}");
        let cmd = rig_file(&format!("[injector]\nkind = \"command\"\nport = \"{path}\"\n"));
        assert!(matches!(injector(&cmd), Ok(Some(ConfiguredInjector::Command(_)))));
        let gone = rig_file("[injector]\nkind = \"command\"\nport = \"/dev/ttyGONE42\"\n");
        let err = injector(&gone).expect_err("missing port");
        assert!(err.to_string().contains("/dev/ttyGONE42"), "{err}");
        assert_eq!(err.kind(), ErrorKind::Disconnected);
    }
}
