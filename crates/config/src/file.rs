//! The file's own shape (serde, unknown keys refused) and its validation
//! into [`RigConfig`]: each device section has a `kind`, and the keys a kind
//! needs are checked here so an error can say "needed for kind = mp285".

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::calibration::CalibrationTable;
use super::exact;
use super::sections::{PipetteSection, StageKind, StageSection, TargetSection, MOVED};
use super::tip::TipTable;
use super::{
    Autofocus, ConfigError, Injection, Optics, RigConfig, Servo, MP285_MAX_SPEED_UM_S, MP285_TRAVEL_UM,
};
use devices::imagefile::MAX_SIDE_PX;
use devices::MAX_FPS;
use numfmt::Num;

/// Finest autofocus step taken, um: finer than any focus drive steps, and
/// a plan of that step would never end (the autofocus refuses it too).
const MIN_FINE_UM: f64 = 0.1;
/// Most frames one autofocus search may take.
const MAX_FRAME_BUDGET: usize = 1000;
/// Most servo corrections per target taken.
const MAX_SERVO_ITERATIONS: usize = 100;
/// Longest pulse or reply wait a rig file may set, ms (a minute).
const MAX_WAIT_MS: f64 = 60_000.0;

/// Which camera backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraKind {
    /// The simulated microscope.
    #[default]
    Sim,
    /// A V4L2 (USB/UVC) camera.
    V4l2,
    /// Image files played at a rate.
    Sequence,
    /// A z-stack directory with `stack.csv` (also the focus drive).
    Zstack,
    /// The frames of a recorded MCAP log.
    Mcap,
    /// Frames from a bridge process over a local socket (vendor SDKs, Micro-Manager).
    Stream,
}

/// Pixel format asked of a V4L2 camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PixelFormat {
    /// The first of grey, YUYV, MJPEG that the camera offers.
    #[default]
    Auto,
    /// 8-bit mono (GREY).
    Grey,
    /// YUYV 4:2:2 (its luma is used).
    Yuyv,
    /// Motion JPEG (decoded to grey).
    Mjpeg,
}

/// The `[camera]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSection {
    /// Backend.
    pub kind: CameraKind,
    /// V4L2 device path.
    pub device: Option<String>,
    /// Frame width, px.
    pub width: usize,
    /// Frame height, px.
    pub height: usize,
    /// Frames per second (sequence: 0 plays one file per grab).
    pub fps: f64,
    /// V4L2 pixel format.
    pub format: PixelFormat,
    /// Sequence directory or pattern, z-stack directory, or MCAP file.
    pub path: Option<PathBuf>,
    /// Sequence: start again after the last file.
    #[serde(rename = "loop")]
    pub looped: bool,
    /// MCAP: the image topic to play.
    pub topic: Option<String>,
    /// Stream: the bridge's address, `127.0.0.1:PORT` or `unix:PATH`.
    pub address: Option<String>,
}

impl Default for CameraSection {
    fn default() -> Self {
        Self {
            kind: CameraKind::Sim,
            device: None,
            width: 1280,
            height: 1024,
            fps: 25.0,
            format: PixelFormat::Auto,
            path: None,
            looped: false,
            topic: None,
            address: None,
        }
    }
}

/// Which manipulator backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ManipulatorKind {
    /// The simulated MP-285 (in memory, through the real driver).
    #[default]
    Sim,
    /// A Sutter MP-285 on a serial port.
    Mp285,
}

/// The `[manipulator]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ManipulatorSection {
    /// Backend.
    pub kind: ManipulatorKind,
    /// Serial port.
    pub port: Option<String>,
    /// Baud rate.
    pub baud: u32,
    /// +1 or -1 per axis (x, y, z): program coordinates are controller coordinates times this.
    #[serde(deserialize_with = "exact::array")]
    pub axis_sign: [i8; 3],
    /// Allowed travel of x, (min, max) um, controller coordinates.
    #[serde(deserialize_with = "exact::array")]
    pub envelope_x_um: [f64; 2],
    /// Allowed travel of y.
    #[serde(deserialize_with = "exact::array")]
    pub envelope_y_um: [f64; 2],
    /// Allowed travel of z.
    #[serde(deserialize_with = "exact::array")]
    pub envelope_z_um: [f64; 2],
    /// Speed of travel moves, um/s.
    pub speed_um_s: f64,
    /// Speed of servo and penetration moves, um/s.
    pub fine_speed_um_s: f64,
}

impl Default for ManipulatorSection {
    fn default() -> Self {
        Self {
            kind: ManipulatorKind::Sim,
            port: None,
            baud: 9600,
            axis_sign: [1, 1, 1],
            envelope_x_um: [-9_500.0, 9_500.0],
            envelope_y_um: [-9_500.0, 9_500.0],
            envelope_z_um: [-9_500.0, 9_500.0],
            speed_um_s: 3_000.0,
            fine_speed_um_s: 500.0,
        }
    }
}

impl ManipulatorSection {
    /// The envelope as the driver takes it: (min, max) um per axis.
    pub fn envelope_um(&self) -> [(f64, f64); 3] {
        [self.envelope_x_um, self.envelope_y_um, self.envelope_z_um].map(|[a, b]| (a, b))
    }
}

/// Which focus-drive backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FocusKind {
    /// The simulated focus drive.
    #[default]
    Sim,
    /// One axis of a second MP-285 (or another stage speaking its protocol).
    Mp285,
    /// The planes of the z-stack camera.
    Zstack,
}

/// The `[focus]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FocusSection {
    /// Backend.
    pub kind: FocusKind,
    /// Serial port of the focus controller.
    pub port: Option<String>,
    /// Baud rate.
    pub baud: u32,
    /// Which controller axis moves the objective: "x", "y" or "z".
    pub axis: String,
    /// +1 or -1: focus z is the controller axis times this.
    pub sign: i8,
    /// The focus range the autofocus may use, (low, high) um.
    #[serde(deserialize_with = "exact::pair")]
    pub range_um: (f64, f64),
    /// Speed, um/s.
    pub speed_um_s: f64,
}

impl Default for FocusSection {
    fn default() -> Self {
        Self {
            kind: FocusKind::Sim,
            port: None,
            baud: 9600,
            axis: "z".into(),
            sign: 1,
            range_um: (0.0, 3_000.0),
            speed_um_s: 1_000.0,
        }
    }
}

impl FocusSection {
    /// The axis index 0..=2 (validated).
    pub fn axis_index(&self) -> usize {
        match self.axis.as_str() {
            "x" => 0,
            "y" => 1,
            _ => 2,
        }
    }
}

/// Which injector backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InjectorKind {
    /// The simulated injector.
    #[default]
    Sim,
    /// A pulse on a serial control line (DTR or RTS).
    Trigger,
    /// A line-based command box (`P <ms>` answered by `OK`).
    Command,
}

/// A serial control line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LineName {
    /// Data Terminal Ready.
    #[default]
    Dtr,
    /// Request To Send.
    Rts,
}

/// The `[injector]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InjectorSection {
    /// Backend.
    pub kind: InjectorKind,
    /// Serial port.
    pub port: Option<String>,
    /// Baud rate (command boxes).
    pub baud: u32,
    /// Trigger: the line.
    pub line: Option<LineName>,
    /// Trigger: true when a pulse raises the line.
    pub active_high: bool,
    /// Command: wait this long for the reply beyond the pulse, ms.
    pub reply_timeout_ms: f64,
    /// Command: the start of a success reply.
    pub ok_reply: String,
    /// Longest pulse accepted, ms.
    pub max_pulse_ms: f64,
}

impl Default for InjectorSection {
    fn default() -> Self {
        Self {
            kind: InjectorKind::Sim,
            port: None,
            baud: 9600,
            line: None,
            active_high: true,
            reply_timeout_ms: 500.0,
            ok_reply: "OK".into(),
            max_pulse_ms: 2_000.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct OpticsTable {
    um_per_px: f64,
    na: f64,
    magnification: f64,
    wavelength_um: f64,
    #[serde(deserialize_with = "exact::pair")]
    embryo_diameter_um: (f64, f64),
    /// Computed now; read only to say so.
    depth_of_field_um: Option<f64>,
}

impl Default for OpticsTable {
    fn default() -> Self {
        let o = control::Optics::default();
        Self {
            um_per_px: o.um_per_px,
            na: o.na,
            magnification: o.magnification,
            wavelength_um: o.wavelength_um,
            embryo_diameter_um: (1_000.0, 1_400.0),
            depth_of_field_um: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct AutofocusTable {
    coarse_um: f64,
    fine_um: f64,
    frame_budget: usize,
}

impl Default for AutofocusTable {
    fn default() -> Self {
        Self {
            coarse_um: 200.0,
            fine_um: 50.0,
            frame_budget: 20,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct ServoTable {
    tolerance_px: f64,
    max_iterations: usize,
    calibration_max_rms_px: f64,
}

impl Default for ServoTable {
    fn default() -> Self {
        Self {
            tolerance_px: 3.0,
            max_iterations: 6,
            calibration_max_rms_px: 2.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct InjectionTable {
    /// Moved to `[pipette]`; read only to say so.
    depth_um: Option<f64>,
    pressure_kpa: f64,
    duration_ms: f64,
}

impl Default for InjectionTable {
    fn default() -> Self {
        Self {
            depth_um: None,
            pressure_kpa: 100.0,
            duration_ms: 100.0,
        }
    }
}

/// The whole file as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(super) struct RigFile {
    camera: CameraSection,
    manipulator: ManipulatorSection,
    focus: FocusSection,
    injector: InjectorSection,
    optics: OpticsTable,
    autofocus: AutofocusTable,
    servo: ServoTable,
    injection: InjectionTable,
    pipette: PipetteSection,
    target: TargetSection,
    stage: StageSection,
    calibration: Option<CalibrationTable>,
    tip: Option<TipTable>,
}

/// Collects the first refusal with its key.
pub(crate) struct Check<'a> {
    pub(crate) path: &'a Path,
}

impl Check<'_> {
    pub(crate) fn fail<T>(&self, key: &str, reason: impl Into<String>) -> Result<T, ConfigError> {
        Err(ConfigError::Invalid {
            path: self.path.to_path_buf(),
            line: None,
            key: key.to_string(),
            reason: reason.into(),
        })
    }

    pub(crate) fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            self.fail(key, format!("{} must be a positive number", Num(v)))
        }
    }

    /// A number above 0 and at most `max` (in `unit`).
    fn up_to(&self, key: &str, v: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
        self.positive(key, v)?;
        if v > max {
            return self.fail(key, format!("{} must be at most {} {unit}", Num(v), Num(max)));
        }
        Ok(())
    }

    /// A count in `lo..=hi`.
    fn count(&self, key: &str, n: usize, lo: usize, hi: usize) -> Result<(), ConfigError> {
        if (lo..=hi).contains(&n) {
            Ok(())
        } else {
            self.fail(key, format!("{n} must be between {lo} and {hi}"))
        }
    }

    fn range(&self, key: &str, (lo, hi): (f64, f64)) -> Result<(), ConfigError> {
        if lo.is_finite() && hi.is_finite() && lo < hi {
            Ok(())
        } else {
            self.fail(
                key,
                format!("[{}, {}] must be [low, high] with low < high", Num(lo), Num(hi)),
            )
        }
    }

    pub(crate) fn port(&self, section: &str, kind: &str, port: &Option<String>) -> Result<(), ConfigError> {
        match port.as_deref().map(str::trim) {
            Some(p) if !p.is_empty() => Ok(()),
            _ => self.fail(
                &format!("{section}.port"),
                format!("missing: needed for kind = \"{kind}\" (e.g. \"/dev/ttyUSB0\")"),
            ),
        }
    }

    pub(crate) fn baud(&self, section: &str, baud: u32) -> Result<(), ConfigError> {
        if (300..=4_000_000).contains(&baud) {
            Ok(())
        } else {
            self.fail(
                &format!("{section}.baud"),
                format!("{baud} is not a serial baud rate"),
            )
        }
    }

    pub(crate) fn within_travel(&self, key: &str, (lo, hi): (f64, f64)) -> Result<(), ConfigError> {
        self.range(key, (lo, hi))?;
        if lo < -MP285_TRAVEL_UM || hi > MP285_TRAVEL_UM {
            return self.fail(
                key,
                format!(
                    "[{}, {}] goes beyond the MP-285's travel of +-{MP285_TRAVEL_UM} um",
                    Num(lo),
                    Num(hi)
                ),
            );
        }
        Ok(())
    }
}

impl RigFile {
    /// Checks every value and builds the validated config.
    pub(super) fn validate(self, path: Option<&Path>) -> Result<RigConfig, ConfigError> {
        let c = Check {
            path: path.unwrap_or(Path::new("(defaults)")),
        };
        self.check_camera(&c)?;
        self.check_manipulator(&c)?;
        self.check_focus(&c)?;
        self.check_injector(&c)?;
        self.check_moved(&c)?;
        let microscope = self.check_optics(&c)?;
        self.check_pipette(&c)?;
        self.check_stage(&c)?;
        self.check_autofocus(&c, microscope.depth_of_field_um())?;
        self.check_servo(&c)?;
        self.check_injection(&c)?;
        let (o, a, s, i) = (&self.optics, &self.autofocus, &self.servo, &self.injection);
        let calibration = match self.calibration {
            Some(t) => Some(t.validate(c.path)?),
            None => None,
        };
        let tip = match self.tip {
            Some(t) => Some(t.validate(c.path, path.is_some())?),
            None => None,
        };
        Ok(RigConfig {
            path: path.map(Path::to_path_buf),
            camera: self.camera,
            manipulator: self.manipulator,
            focus: self.focus,
            injector: self.injector,
            optics: Optics {
                microscope,
                embryo_diameter_um: o.embryo_diameter_um,
            },
            pipette: self.pipette,
            target: self.target,
            stage: self.stage,
            autofocus: Autofocus {
                coarse_um: a.coarse_um,
                fine_um: a.fine_um,
                frame_budget: a.frame_budget,
            },
            servo: Servo {
                tolerance_px: s.tolerance_px,
                max_iterations: s.max_iterations,
                calibration_max_rms_px: s.calibration_max_rms_px,
            },
            injection: Injection {
                pressure_kpa: i.pressure_kpa,
                duration_ms: i.duration_ms,
            },
            calibration,
            tip,
        })
    }

    /// The microscope of `[optics]`, checked.
    fn check_optics(&self, c: &Check<'_>) -> Result<control::Optics, ConfigError> {
        let o = &self.optics;
        c.positive("optics.um_per_px", o.um_per_px)?;
        let microscope = control::Optics {
            na: o.na,
            magnification: o.magnification,
            wavelength_um: o.wavelength_um,
            um_per_px: o.um_per_px,
        };
        if let Err(control::ControlError::InvalidConfig { what }) = microscope.validate() {
            // The message starts with the key it is about.
            let key = ["na", "magnification", "wavelength_um", "um_per_px"]
                .into_iter()
                .map(|k| format!("optics.{k}"))
                .find(|k| what.starts_with(k.as_str()))
                .unwrap_or_else(|| "[optics]".into());
            let rule = what.strip_prefix(&format!("{key} ")).unwrap_or(&what);
            return c.fail(&key, rule.to_string());
        }
        let (dlo, dhi) = o.embryo_diameter_um;
        if !(dlo.is_finite() && dhi.is_finite() && dlo > 0.0 && dlo <= dhi) {
            return c.fail(
                "optics.embryo_diameter_um",
                format!(
                    "[{}, {}] must be [min, max] with 0 < min <= max",
                    Num(dlo),
                    Num(dhi)
                ),
            );
        }
        Ok(microscope)
    }

    fn check_autofocus(&self, c: &Check<'_>, depth_of_field_um: f64) -> Result<(), ConfigError> {
        let a = &self.autofocus;
        let (lo, hi) = self.focus.range_um;
        c.up_to(
            "autofocus.coarse_um",
            a.coarse_um,
            hi - lo,
            "um (the width of focus.range_um)",
        )?;
        c.positive("autofocus.fine_um", a.fine_um)?;
        if a.fine_um < MIN_FINE_UM {
            return c.fail(
                "autofocus.fine_um",
                format!(
                    "{} is below {MIN_FINE_UM} um: finer than any focus drive steps, and a plan that never ends",
                    Num(a.fine_um)
                ),
            );
        }
        if a.fine_um > a.coarse_um {
            return c.fail(
                "autofocus.fine_um",
                format!(
                    "{} must not exceed autofocus.coarse_um = {}",
                    Num(a.fine_um),
                    Num(a.coarse_um)
                ),
            );
        }
        if a.fine_um >= depth_of_field_um {
            return c.fail(
                "autofocus.fine_um",
                format!(
                    "{} must stay below the depth of field ({depth_of_field_um:.1} um from [optics]) or the fine pass can step over the focus",
                    Num(a.fine_um),
                ),
            );
        }
        c.count("autofocus.frame_budget", a.frame_budget, 3, MAX_FRAME_BUDGET)
    }

    fn check_servo(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let s = &self.servo;
        c.positive("servo.tolerance_px", s.tolerance_px)?;
        c.positive("servo.calibration_max_rms_px", s.calibration_max_rms_px)?;
        c.count("servo.max_iterations", s.max_iterations, 1, MAX_SERVO_ITERATIONS)
    }

    fn check_injection(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let i = &self.injection;
        c.positive("injection.duration_ms", i.duration_ms)?;
        if !(i.pressure_kpa.is_finite() && (0.0..=1_000.0).contains(&i.pressure_kpa)) {
            return c.fail(
                "injection.pressure_kpa",
                format!("{} must be between 0 and 1000 kPa", Num(i.pressure_kpa)),
            );
        }
        if i.duration_ms > self.injector.max_pulse_ms {
            return c.fail(
                "injection.duration_ms",
                format!(
                    "{} is longer than injector.max_pulse_ms = {}",
                    Num(i.duration_ms),
                    Num(self.injector.max_pulse_ms)
                ),
            );
        }
        Ok(())
    }

    fn check_camera(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let cam = &self.camera;
        let side = MAX_SIDE_PX as usize;
        if !(1..=side).contains(&cam.width) || !(1..=side).contains(&cam.height) {
            return c.fail(
                "camera.width",
                format!(
                    "{}x{} px: width and height must be 1..={side} (the largest image decoded)",
                    cam.width, cam.height
                ),
            );
        }
        // A sequence takes 0 for one file per grab; every other rate is (0, MAX_FPS].
        let still = cam.kind == CameraKind::Sequence && cam.fps == 0.0;
        if !still {
            c.up_to("camera.fps", cam.fps, MAX_FPS, "frames per second")?;
        }
        let needs_path = matches!(
            cam.kind,
            CameraKind::Sequence | CameraKind::Zstack | CameraKind::Mcap
        );
        if needs_path && cam.path.is_none() {
            return c.fail(
                "camera.path",
                "missing: needed for kind = sequence, zstack and mcap",
            );
        }
        if !needs_path && cam.path.is_some() {
            return c.fail("camera.path", "only for kind = sequence, zstack or mcap");
        }
        if cam.kind == CameraKind::V4l2 && cam.device.as_deref().is_none_or(|d| d.trim().is_empty()) {
            return c.fail(
                "camera.device",
                "missing: needed for kind = \"v4l2\" (e.g. \"/dev/video0\")",
            );
        }
        if cam.kind != CameraKind::V4l2 && cam.device.is_some() {
            return c.fail("camera.device", "only for kind = \"v4l2\"");
        }
        if cam.kind != CameraKind::Mcap && cam.topic.is_some() {
            return c.fail("camera.topic", "only for kind = \"mcap\"");
        }
        match (&cam.address, cam.kind) {
            (None, CameraKind::Stream) => {
                return c.fail(
                    "camera.address",
                    "missing: needed for kind = \"stream\" (e.g. \"127.0.0.1:7070\" or \"unix:/run/camera.sock\")",
                )
            }
            (Some(a), CameraKind::Stream) => {
                if let Err(e) = devices::stream::Address::parse(a) {
                    return c.fail("camera.address", e.to_string());
                }
            }
            (Some(_), _) => return c.fail("camera.address", "only for kind = \"stream\""),
            (None, _) => {}
        }
        Ok(())
    }

    fn check_manipulator(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let m = &self.manipulator;
        if m.kind == ManipulatorKind::Mp285 {
            c.port("manipulator", "mp285", &m.port)?;
        } else if m.port.is_some() {
            return c.fail("manipulator.port", "only for kind = \"mp285\"");
        }
        c.baud("manipulator", m.baud)?;
        if let Some(bad) = m.axis_sign.iter().find(|s| s.abs() != 1) {
            return c.fail(
                "manipulator.axis_sign",
                format!("{bad}: each axis sign must be 1 or -1"),
            );
        }
        for (name, r) in ["x", "y", "z"].iter().zip(m.envelope_um()) {
            c.within_travel(&format!("manipulator.envelope_{name}_um"), r)?;
        }
        for (key, v) in [
            ("speed_um_s", m.speed_um_s),
            ("fine_speed_um_s", m.fine_speed_um_s),
        ] {
            let key = format!("manipulator.{key}");
            c.positive(&key, v)?;
            if v > MP285_MAX_SPEED_UM_S {
                return c.fail(
                    &key,
                    format!(
                        "{} is faster than the MP-285's {MP285_MAX_SPEED_UM_S} um/s",
                        Num(v)
                    ),
                );
            }
        }
        Ok(())
    }

    fn check_focus(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let f = &self.focus;
        c.range("focus.range_um", f.range_um)?;
        c.up_to("focus.speed_um_s", f.speed_um_s, MP285_MAX_SPEED_UM_S, "um/s")?;
        c.baud("focus", f.baud)?;
        if f.sign.abs() != 1 {
            return c.fail("focus.sign", format!("{} must be 1 or -1", f.sign));
        }
        if !matches!(f.axis.as_str(), "x" | "y" | "z") {
            return c.fail(
                "focus.axis",
                format!("{:?} must be \"x\", \"y\" or \"z\"", f.axis),
            );
        }
        match f.kind {
            FocusKind::Mp285 => {
                c.port("focus", "mp285", &f.port)?;
                let (lo, hi) = f.range_um;
                c.within_travel(
                    "focus.range_um",
                    (lo * f64::from(f.sign), hi * f64::from(f.sign)).min_max(),
                )?;
                let shared =
                    self.manipulator.kind == ManipulatorKind::Mp285 && self.manipulator.port == f.port;
                if shared {
                    return c.fail(
                        "focus.port",
                        "is the manipulator's port: the focus drive needs a second controller (the manipulator uses all three axes)",
                    );
                }
            }
            FocusKind::Zstack if self.camera.kind != CameraKind::Zstack => {
                return c.fail(
                    "focus.kind",
                    "\"zstack\" needs camera.kind = \"zstack\" (they share the stack)",
                );
            }
            _ if f.port.is_some() => return c.fail("focus.port", "only for kind = \"mp285\""),
            _ => {}
        }
        if self.camera.kind == CameraKind::Zstack && f.kind != FocusKind::Zstack {
            return c.fail(
                "focus.kind",
                "must be \"zstack\" when camera.kind = \"zstack\" (the stack answers each focus position)",
            );
        }
        Ok(())
    }

    /// Keys that moved or became computed are refused with where they went.
    fn check_moved(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let present = [
            self.optics.depth_of_field_um.is_some(),
            self.injection.depth_um.is_some(),
        ];
        match MOVED.iter().zip(present).find(|(_, p)| *p) {
            Some(((key, why), _)) => c.fail(key, *why),
            None => Ok(()),
        }
    }

    fn check_pipette(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let p = &self.pipette;
        if !(p.angle_deg.is_finite() && p.angle_deg.abs() <= 60.0) {
            return c.fail(
                "pipette.angle_deg",
                format!(
                    "{} must be within +-60 degrees of straight in (beyond that set pipette.entry to the side it comes from)",
                    numfmt::Num(p.angle_deg)
                ),
            );
        }
        if !(p.elevation_deg.is_finite() && (5.0..=85.0).contains(&p.elevation_deg)) {
            return c.fail(
                "pipette.elevation_deg",
                format!(
                    "{} must be between 5 and 85 degrees",
                    numfmt::Num(p.elevation_deg)
                ),
            );
        }
        if !(p.shank_taper.is_finite() && (0.0..=1.0).contains(&p.shank_taper)) {
            return c.fail(
                "pipette.shank_taper",
                format!(
                    "{} must be between 0 and 1 (um of radius per um up the shank)",
                    numfmt::Num(p.shank_taper)
                ),
            );
        }
        let ranges = [
            ("pipette.lift_um", Some(p.lift_um), 10.0, 5_000.0),
            (
                "pipette.approach_margin_um",
                Some(p.approach_margin_um),
                0.0,
                1_000.0,
            ),
            ("pipette.penetration_step_um", p.penetration_step_um, 1.0, 1_000.0),
        ];
        for (key, v, lo, hi) in ranges
            .into_iter()
            .filter_map(|(k, v, lo, hi)| Some((k, v?, lo, hi)))
        {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return c.fail(
                    key,
                    format!("{} must be between {lo} and {hi} um", numfmt::Num(v)),
                );
            }
        }
        Ok(())
    }

    fn check_stage(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let s = &self.stage;
        let only =
            |key: &str, kind: &str| c.fail(&format!("stage.{key}"), format!("only for kind = \"{kind}\""));
        if s.kind != StageKind::Manual && s.fields.is_some() {
            return only("fields", "manual");
        }
        if s.kind != StageKind::Mp285 && s.fields_um.is_some() {
            return only("fields_um", "mp285");
        }
        if s.kind != StageKind::Mp285 && s.port.is_some() {
            return only("port", "mp285");
        }
        let simulated = self.camera.kind == CameraKind::Sim
            && self.manipulator.kind == ManipulatorKind::Sim
            && self.focus.kind == FocusKind::Sim
            && self.injector.kind == InjectorKind::Sim;
        if simulated && s.kind != StageKind::Fixed {
            return c.fail(
                "stage.kind",
                "the simulated rig moves its own dish: leave [stage] out, or configure the real devices",
            );
        }
        match s.kind {
            StageKind::Fixed => {}
            StageKind::Manual => {
                let n = s.fields.unwrap_or(1);
                if !(1..=200).contains(&n) {
                    return c.fail("stage.fields", format!("{n} must be 1..=200"));
                }
            }
            StageKind::Mp285 => {
                c.port("stage", "mp285", &s.port)?;
                c.baud("stage", s.baud)?;
                if let Some(bad) = s.axis_sign.iter().find(|v| v.abs() != 1) {
                    return c.fail(
                        "stage.axis_sign",
                        format!("{bad}: each axis sign must be 1 or -1"),
                    );
                }
                let env = [s.envelope_x_um, s.envelope_y_um].map(|[a, b]| (a, b));
                for (name, r) in ["x", "y"].iter().zip(env) {
                    c.within_travel(&format!("stage.envelope_{name}_um"), r)?;
                }
                c.positive("stage.speed_um_s", s.speed_um_s)?;
                if s.speed_um_s > MP285_MAX_SPEED_UM_S {
                    return c.fail(
                        "stage.speed_um_s",
                        format!(
                            "{} is faster than the MP-285's {MP285_MAX_SPEED_UM_S} um/s",
                            s.speed_um_s
                        ),
                    );
                }
                let fields = s.fields_um.as_deref().unwrap_or(&[[0.0, 0.0]]);
                if fields.is_empty() || fields.len() > 200 {
                    return c.fail(
                        "stage.fields_um",
                        format!("{} fields: list 1 to 200 [x, y] positions", fields.len()),
                    );
                }
                for (i, f) in fields.iter().enumerate() {
                    // The envelope is in controller coordinates.
                    let ctl = [f[0] * f64::from(s.axis_sign[0]), f[1] * f64::from(s.axis_sign[1])];
                    let within = ctl
                        .iter()
                        .zip(env)
                        .all(|(v, (lo, hi))| v.is_finite() && *v >= lo && *v <= hi);
                    if !within {
                        return c.fail(
                            "stage.fields_um",
                            format!(
                                "field {} at [{}, {}] um lies outside stage.envelope_x_um / envelope_y_um",
                                i + 1,
                                numfmt::Num(f[0]),
                                numfmt::Num(f[1])
                            ),
                        );
                    }
                }
                let ports = [
                    ("manipulator.port", &self.manipulator.port),
                    ("focus.port", &self.focus.port),
                    ("injector.port", &self.injector.port),
                ];
                for (other, port) in ports {
                    if port.is_some() && port == &s.port {
                        return c.fail(
                            "stage.port",
                            format!("is also {other}: each device needs its own port"),
                        );
                    }
                }
            }
        }
        Ok(())
    }

    fn check_injector(&self, c: &Check<'_>) -> Result<(), ConfigError> {
        let i = &self.injector;
        c.up_to("injector.max_pulse_ms", i.max_pulse_ms, MAX_WAIT_MS, "ms")?;
        c.baud("injector", i.baud)?;
        match i.kind {
            InjectorKind::Sim => {
                if i.port.is_some() {
                    return c.fail("injector.port", "only for kind = \"trigger\" or \"command\"");
                }
            }
            InjectorKind::Trigger => {
                c.port("injector", "trigger", &i.port)?;
                if i.line.is_none() {
                    return c.fail(
                        "injector.line",
                        "missing: needed for kind = \"trigger\" (\"dtr\" or \"rts\")",
                    );
                }
            }
            InjectorKind::Command => {
                c.port("injector", "command", &i.port)?;
                c.up_to("injector.reply_timeout_ms", i.reply_timeout_ms, MAX_WAIT_MS, "ms")?;
                if i.ok_reply.trim().is_empty() {
                    return c.fail("injector.ok_reply", "must not be empty");
                }
            }
        }
        if i.kind != InjectorKind::Trigger && i.line.is_some() {
            return c.fail("injector.line", "only for kind = \"trigger\"");
        }
        let ports = [
            ("manipulator.port", &self.manipulator.port),
            ("focus.port", &self.focus.port),
        ];
        for (other, port) in ports {
            if i.port.is_some() && port == &i.port {
                return c.fail(
                    "injector.port",
                    format!("is also {other}: each device needs its own port"),
                );
            }
        }
        Ok(())
    }
}

trait MinMax {
    fn min_max(self) -> Self;
}

impl MinMax for (f64, f64) {
    fn min_max(self) -> Self {
        (self.0.min(self.1), self.0.max(self.1))
    }
}

/// Turns a TOML error into one line with its position and the key or table it concerns.
pub(super) fn parse_error(path: &Path, text: &str, e: &toml::de::Error) -> ConfigError {
    let offset = text.floor_char_boundary_compat(e.span().map_or(0, |s| s.start).min(text.len()));
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    let this_line = text[line_start..line_end].trim();
    let header = |l: &str| {
        (l.starts_with('[') && !l.starts_with("[["))
            .then(|| {
                l.trim_start_matches('[')
                    .split(']')
                    .next()
                    .unwrap_or_default()
                    .trim()
                    .to_string()
            })
            .filter(|t| !t.is_empty())
    };
    // A missing field is reported on its table's header; anything else on or below it.
    let table = header(this_line).or_else(|| before.lines().rev().map(str::trim).find_map(header));
    let message = shorten_numbers(e.message().replace('\n', " ").trim());
    // The field a message is about: serde quotes it in backticks.
    let field = message
        .split('`')
        .nth(1)
        .filter(|f| !f.is_empty())
        .map(str::to_string);
    let key = match (table, field) {
        // An unknown table is reported on its own header.
        (Some(t), Some(f))
            if message.starts_with("unknown field") && this_line.starts_with('[') && t == f =>
        {
            f
        }
        (Some(t), Some(f))
            if message.starts_with("unknown field") || message.starts_with("missing field") =>
        {
            format!("{t}.{f}")
        }
        (Some(t), _) => match this_line.split_once('=') {
            // Name the key on the offending line when there is one.
            Some((k, _)) if !this_line.starts_with('[') => format!("{t}.{}", k.trim()),
            _ => format!("[{t}]"),
        },
        (None, Some(f)) if message.starts_with("unknown field") => f,
        (None, _) => "(top level)".into(),
    };
    ConfigError::Parse {
        path: path.to_path_buf(),
        line,
        column,
        key,
        message,
    }
}

/// serde quotes a value of the wrong type in full (`1E80` as eighty digits):
/// each quoted number is written back as [`Num`] prints it.
fn shorten_numbers(message: &str) -> String {
    message
        .split('`')
        .enumerate()
        .map(|(i, part)| match part.parse::<f64>() {
            // Odd parts are the quoted ones.
            Ok(v) if i % 2 == 1 => Num(v).to_string(),
            _ => part.to_string(),
        })
        .collect::<Vec<_>>()
        .join("`")
}

/// `str::floor_char_boundary` is not stable on our toolchain floor.
trait FloorBoundary {
    fn floor_char_boundary_compat(&self, i: usize) -> usize;
}

impl FloorBoundary for str {
    fn floor_char_boundary_compat(&self, mut i: usize) -> usize {
        while i > 0 && !self.is_char_boundary(i) {
            i -= 1;
        }
        i
    }
}
