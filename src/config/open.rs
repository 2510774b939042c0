//! Devices opened from a rig file that live in the binary because they join
//! two crates: the MCAP replay camera (frames of a recorded run, read with
//! `record`, played through `rig::Camera`), the V4L2 camera switch, and the
//! real manipulator, focus drive and injector built from their sections.

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};

use rig::{Camera, Clock, ErrorKind, Frame, Injector, Nanos, SystemClock};

use super::{CameraKind, InjectorKind, LineName, RigConfig};

/// Why a camera from the rig file could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The MCAP log could not be read.
    #[error("{}: {reason}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The log has no frames on the topic.
    #[error("{}: no frames on topic {topic}", path.display())]
    NoFrames {
        /// The log file.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// Every frame of the log was played.
    #[error("{}: all {frames} frames of {topic} played", path.display())]
    Ended {
        /// The log file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// How many frames were played.
        frames: u64,
    },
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
    Injector(#[from] rig::injector_serial::InjectorError),
    /// The V4L2 camera failed.
    #[error(transparent)]
    V4l2(#[from] rig::v4l2::V4l2Error),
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
            Self::Log { .. } => ErrorKind::InvalidInput,
            Self::NoFrames { .. } => ErrorKind::InvalidInput,
            Self::Ended { .. } => ErrorKind::Disconnected,
            Self::Unsupported { .. } => ErrorKind::InvalidInput,
            Self::V4l2(e) => rig::Error::kind(e),
            Self::Port { .. } => ErrorKind::Disconnected,
            Self::Injector(e) => rig::Error::kind(e),
        }
    }
}

/// A recorded frame on its way from the reader thread.
type Recorded = Result<record::FrameMsg, String>;

/// Plays the frames of one topic of an MCAP log at their recorded pace.
///
/// A thread reads and decompresses the log and hands frames over through a
/// channel two deep, so memory stays at a few frames whatever the log's length.
#[derive(Debug)]
pub struct McapCamera<C: Clock> {
    path: PathBuf,
    topic: String,
    frames: Receiver<Recorded>,
    first: Option<record::FrameMsg>,
    size: (usize, usize),
    clock: C,
    /// (clock time, log time) of the first frame played.
    origin: Option<(Nanos, u64)>,
    played: u64,
}

impl<C: Clock> McapCamera<C> {
    /// Opens `path` and reads up to its first frame on `topic`.
    ///
    /// # Errors
    /// [`OpenError::Log`] for an unreadable or corrupt log, [`OpenError::NoFrames`].
    pub fn open(path: PathBuf, topic: &str, clock: C) -> Result<Self, OpenError> {
        let reader = record::LogReader::open(&path).map_err(|e| OpenError::Log {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let (tx, rx) = sync_channel::<Recorded>(2);
        let want = topic.to_string();
        std::thread::spawn(move || {
            for msg in reader.messages() {
                let item = match msg {
                    Ok(record::Message::Frame(f)) if f.topic == want => Ok(f),
                    Ok(_) => continue,
                    Err(e) => Err(e.to_string()),
                };
                let stop = item.is_err();
                // The camera was dropped: stop reading.
                if tx.send(item).is_err() || stop {
                    return;
                }
            }
        });
        let first = match rx.recv() {
            Ok(Ok(f)) => f,
            Ok(Err(reason)) => return Err(OpenError::Log { path, reason }),
            Err(_) => {
                return Err(OpenError::NoFrames {
                    path,
                    topic: topic.to_string(),
                })
            }
        };
        Ok(Self {
            path,
            topic: topic.to_string(),
            size: (first.width as usize, first.height as usize),
            first: Some(first),
            frames: rx,
            clock,
            origin: None,
            played: 0,
        })
    }
}

impl<C: Clock> Camera for McapCamera<C> {
    type Error = OpenError;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), OpenError> {
        let msg = match self.first.take() {
            Some(f) => f,
            None => match self.frames.recv() {
                Ok(Ok(f)) => f,
                Ok(Err(reason)) => {
                    return Err(OpenError::Log {
                        path: self.path.clone(),
                        reason,
                    })
                }
                Err(_) => {
                    return Err(OpenError::Ended {
                        path: self.path.clone(),
                        topic: self.topic.clone(),
                        frames: self.played,
                    })
                }
            },
        };
        let now = self.clock.now_ns();
        let (c0, l0) = *self.origin.get_or_insert((now, msg.t_ns));
        let due = c0 + msg.t_ns.saturating_sub(l0);
        if due > now {
            self.clock.sleep_ns(due - now);
        }
        frame.width = msg.width as usize;
        frame.height = msg.height as usize;
        frame.data = msg.data;
        frame.t_ns = self.clock.now_ns();
        frame.seq = self.played;
        self.played += 1;
        Ok(())
    }
}

impl<C: Clock> McapCamera<C> {
    /// A short description for `doctor`.
    pub fn label(&self) -> String {
        format!("(replay of {} on {}) ", self.path.display(), self.topic)
    }
}

/// A camera opened here: the MCAP replay or (with the `v4l2` feature) a V4L2 camera.
#[derive(Debug)]
pub enum ConfiguredCamera<C: Clock> {
    /// Frames of a recorded log.
    Mcap(McapCamera<C>),
    /// A V4L2 camera.
    #[cfg(feature = "v4l2")]
    V4l2(rig::v4l2::V4l2Camera<C>),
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
            Self::Mcap(m) => m.grab(frame),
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
            let vcfg = rig::v4l2::V4l2Config {
                width: cfg.camera.width,
                height: cfg.camera.height,
                fps: cfg.camera.fps,
                format: match cfg.camera.format {
                    super::PixelFormat::Auto => None,
                    super::PixelFormat::Grey => Some(rig::v4l2::PixelFormat::Grey),
                    super::PixelFormat::Yuyv => Some(rig::v4l2::PixelFormat::Yuyv),
                    super::PixelFormat::Mjpeg => Some(rig::v4l2::PixelFormat::Mjpeg),
                },
            };
            #[cfg(feature = "v4l2")]
            {
                Ok(ConfiguredCamera::V4l2(rig::v4l2::open(&device, &vcfg, clock)?))
            }
            #[cfg(not(feature = "v4l2"))]
            match rig::v4l2::open(&device, &vcfg, clock) {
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
) -> Result<rig::oriented::Oriented<mp285::serial::SerialDriver>, mp285::Error> {
    let m = &cfg.manipulator;
    let port = m.port.clone().unwrap_or_default();
    let mut d = mp285::serial::open(&port, m.baud, cfg.manipulator_driver_config())?;
    d.set_velocity_um_s(m.speed_um_s)?;
    Ok(rig::oriented::Oriented::new(d, m.axis_sign))
}

/// The focus drive of a rig file with `focus.kind = "mp285"`.
///
/// # Errors
/// The driver's error, or a setup error for the axis, sign or range.
pub fn focus(
    cfg: &RigConfig,
) -> Result<
    rig::focus_mp285::Mp285Focus<Box<dyn serialport::SerialPort>, SystemClock>,
    rig::focus_mp285::FocusError,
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
    let mut drive = rig::focus_mp285::Mp285Focus::new(d, axis, f.sign, f.range_um)?;
    drive.set_velocity_um_s(f.speed_um_s)?;
    Ok(drive)
}

/// A real injector from a rig file.
#[derive(Debug)]
pub enum ConfiguredInjector {
    /// A pulse on DTR or RTS.
    Trigger(rig::injector_serial::LineTrigger<Box<dyn serialport::SerialPort>, SystemClock>),
    /// A `P <ms>` command box.
    Command(rig::injector_serial::CommandInjector<Box<dyn serialport::SerialPort>, SystemClock>),
}

impl Injector for ConfiguredInjector {
    type Error = rig::injector_serial::InjectorError;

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
    use rig::injector_serial::{CommandConfig, CommandInjector, Line, LineTrigger, LineTriggerConfig};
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
    use rig::{Error as _, SimClock};

    /// Writes a log with frames on two topics and a JSON message in between.
    fn log_with_frames(path: &std::path::Path) {
        let mut rec = record::create_file(path).expect("create log");
        for (i, t) in [1_000_000_000u64, 1_040_000_000, 1_120_000_000]
            .iter()
            .enumerate()
        {
            rec.frame(record::topics::CAMERA_IMAGE, *t, 4, 2, &[i as u8 * 10; 8])
                .expect("frame");
            rec.frame("/other/image", *t, 2, 2, &[200; 4])
                .expect("other frame");
            rec.json("/events", *t, &serde_json::json!({"i": i}))
                .expect("json");
        }
        rec.finish().expect("finish");
    }

    #[test]
    fn replays_the_frames_of_one_topic_at_their_recorded_pace() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        log_with_frames(&path);
        let clock = SimClock::new();
        clock.advance_to(5_000);
        let mut cam =
            McapCamera::open(path.clone(), record::topics::CAMERA_IMAGE, clock.clone()).expect("open");
        assert_eq!(cam.size(), (4, 2));
        let mut f = Frame::new();
        let mut seen = Vec::new();
        for _ in 0..3 {
            cam.grab(&mut f).expect("grab");
            seen.push((f.data[0], f.seq, f.t_ns));
        }
        assert_eq!(
            seen,
            vec![(0, 0, 5_000), (10, 1, 40_005_000), (20, 2, 120_005_000)]
        );
        let err = cam.grab(&mut f).expect_err("ended");
        assert!(matches!(err, OpenError::Ended { frames: 3, .. }), "{err}");
        assert_eq!(err.kind(), ErrorKind::Disconnected);

        let err = McapCamera::open(path, "/nothing", clock).expect_err("no such topic");
        assert!(err.to_string().contains("no frames on topic /nothing"), "{err}");
    }

    #[test]
    fn a_corrupt_or_missing_log_is_a_clear_error() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("bad.mcap");
        std::fs::write(&path, b"not an mcap file at all").expect("write");
        let err = McapCamera::open(path, "/camera/image", SimClock::new()).expect_err("corrupt");
        assert!(
            matches!(err, OpenError::Log { .. }) && err.to_string().contains("bad.mcap"),
            "{err}"
        );
        let err = McapCamera::open(dir.path().join("none.mcap"), "/camera/image", SimClock::new())
            .expect_err("missing");
        assert!(err.to_string().contains("none.mcap"), "{err}");
    }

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
