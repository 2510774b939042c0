//! The rig configuration file (TOML): which devices, on which ports, the
//! optics, the manipulator envelope and speeds, the autofocus, servo and
//! injection settings, the pipette-tip template and the last calibration;
//! and opening the devices it names.
//!
//! [`RigConfig::load`] reads and validates a file; every refusal names the
//! key and the reason (unknown keys, a missing port, a negative pixel size,
//! an envelope wider than the MP-285's travel). Every section is optional:
//! an empty file is the simulated rig (4x objective, 2 um/px, the MP-285's
//! full travel). [`write_calibration`] replaces only the `[calibration]`
//! table and keeps the rest of the file, comments included.
//!
//! [`open`] turns the file's sections into devices on the job's one clock:
//! [`open::real_devices`] for `run --config`, and each device's opener on its
//! own for `doctor`, so both go through the same code.
//!
//! ```
//! let cfg = config::RigConfig::from_toml("[servo]\ntolerance_px = 3.0\n", "rig.toml".as_ref())?;
//! assert!(cfg.is_simulated());
//! assert_eq!(cfg.job_config().servo_tol_px, 3.0);
//! # Ok::<(), config::ConfigError>(())
//! ```
#![warn(missing_docs)]

mod calibration;
mod exact;
mod file;
mod locate;
pub mod open;
pub mod real;
mod sections;
mod tip;

use std::path::{Path, PathBuf};

pub use calibration::{format_utc, now_unix_s, write_calibration, CalibrationRecord};
pub use file::{
    CameraKind, CameraSection, FocusKind, FocusSection, InjectorKind, InjectorSection, LineName,
    ManipulatorKind, ManipulatorSection, PixelFormat,
};
pub use sections::{PipetteSection, StageKind, StageSection, TargetSection};
pub use tip::TipConfig;

/// Half the MP-285's travel per axis in um (its full travel is about 25 mm).
pub const MP285_TRAVEL_UM: f64 = 12_500.0;
/// Fastest coarse MP-285 speed in um/s.
pub const MP285_MAX_SPEED_UM_S: f64 = 6_550.0;

/// Largest rig file read, bytes (a hand-written file is a few KiB).
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Reads a rig file as text, at most [`MAX_FILE_BYTES`] of it.
fn read_text(path: &Path) -> Result<String, ConfigError> {
    let read = |source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    };
    let bytes = devices::bounded::read_file(path, MAX_FILE_BYTES).map_err(read)?;
    String::from_utf8(bytes).map_err(|e| {
        read(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            e.utf8_error(),
        ))
    })
}

/// Why a configuration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The reason from the OS.
        source: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown key, or a value of the wrong type.
    #[error("{}:{line}:{column}: {key}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the offending text.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The key or table it concerns (`camera.fps`, `[camera]`).
        key: String,
        /// The parser's reason, on one line.
        message: String,
    },
    /// A value is impossible or contradicts another.
    #[error("{}{}: {key}: {reason}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the key (or of its table when the key is left out), when known.
        line: Option<usize>,
        /// The key (`optics.um_per_px`).
        key: String,
        /// Why it was refused.
        reason: String,
    },
    /// The file could not be written back.
    #[error("{}: cannot write: {reason}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// Optics of the microscope and the sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Optics {
    /// The microscope: NA, magnification, wavelength and the pixel size (the
    /// one place it is set); the depth of field follows from them.
    pub microscope: control::Optics,
    /// Embryo diameter range (min, max) um, chorion included.
    pub embryo_diameter_um: (f64, f64),
}

impl Optics {
    /// Object-space pixel size, um/px.
    pub fn um_per_px(&self) -> f64 {
        self.microscope.um_per_px
    }

    /// The depth of field, um, from the NA, magnification and wavelength.
    pub fn depth_of_field_um(&self) -> f64 {
        self.microscope.depth_of_field_um()
    }
}

/// Autofocus steps and budget.
#[derive(Debug, Clone, PartialEq)]
pub struct Autofocus {
    /// Coarse step, um.
    pub coarse_um: f64,
    /// Fine step, um (below the depth of field).
    pub fine_um: f64,
    /// Most frames one search may take.
    pub frame_budget: usize,
}

/// Visual-servo tolerances.
#[derive(Debug, Clone, PartialEq)]
pub struct Servo {
    /// Distance in px between tip and target that counts as arrived.
    pub tolerance_px: f64,
    /// Most corrections per target.
    pub max_iterations: usize,
    /// Largest RMS residual (px) of an accepted calibration.
    pub calibration_max_rms_px: f64,
}

/// The injection itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Injection {
    /// Pressure, kPa (set on pumps that take no pressure command).
    pub pressure_kpa: f64,
    /// Pulse duration, ms.
    pub duration_ms: f64,
}

/// A validated rig configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct RigConfig {
    /// The file it came from (None: built-in defaults).
    pub path: Option<PathBuf>,
    /// The camera.
    pub camera: CameraSection,
    /// The manipulator carrying the pipette.
    pub manipulator: ManipulatorSection,
    /// The microscope focus drive.
    pub focus: FocusSection,
    /// The pressure injector.
    pub injector: InjectorSection,
    /// Optics and sample.
    pub optics: Optics,
    /// Autofocus.
    pub autofocus: Autofocus,
    /// Servo.
    pub servo: Servo,
    /// Injection.
    pub injection: Injection,
    /// How the pipette enters the image and moves.
    pub pipette: PipetteSection,
    /// Where the sample goes.
    pub target: TargetSection,
    /// What moves the dish.
    pub stage: StageSection,
    /// The last calibration written back, if any.
    pub calibration: Option<CalibrationRecord>,
    /// This rig's pipette-tip template (required on a real rig; the simulator renders its own).
    pub tip: Option<TipConfig>,
}

impl Default for RigConfig {
    fn default() -> Self {
        // ok: the empty document is valid by construction (tested).
        file::RigFile::default()
            .validate(None)
            .unwrap_or_else(|e| unreachable!("{e}"))
    }
}

impl RigConfig {
    /// Reads and validates a rig file.
    ///
    /// # Errors
    /// [`ConfigError::Read`], [`ConfigError::Parse`] (syntax, unknown keys,
    /// wrong types) or [`ConfigError::Invalid`], each naming the key.
    pub fn load(path: &Path) -> Result<RigConfig, ConfigError> {
        let text = read_text(path)?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates TOML text; `path` is used in errors and to resolve relative paths.
    ///
    /// # Errors
    /// As [`RigConfig::load`].
    pub fn from_toml(text: &str, path: &Path) -> Result<RigConfig, ConfigError> {
        let raw: file::RigFile = toml::from_str(text).map_err(|e| file::parse_error(path, text, &e))?;
        raw.validate(Some(path)).map_err(|e| match e {
            ConfigError::Invalid {
                path,
                line: None,
                key,
                reason,
            } => ConfigError::Invalid {
                line: locate::line_of(text, &key),
                path,
                key,
                reason,
            },
            other => other,
        })
    }

    /// A path from the file, taken relative to the file's directory.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        match self.path.as_ref().and_then(|f| f.parent()) {
            Some(dir) if p.is_relative() => dir.join(p),
            _ => p.to_path_buf(),
        }
    }

    /// True when every device is simulated.
    pub fn is_simulated(&self) -> bool {
        self.camera.kind == CameraKind::Sim
            && self.manipulator.kind == ManipulatorKind::Sim
            && self.focus.kind == FocusKind::Sim
            && self.injector.kind == InjectorKind::Sim
    }

    /// The control sequence's settings, from the defaults overridden by this file.
    pub fn job_config(&self) -> control::JobConfig {
        let um_per_px = self.optics.um_per_px();
        let mut job = control::JobConfig {
            um_per_px,
            coarse_um: self.autofocus.coarse_um,
            fine_um: self.autofocus.fine_um,
            focus_frame_budget: self.autofocus.frame_budget,
            focus_range_um: self.focus.range_um,
            calib_max_rms_px: self.servo.calibration_max_rms_px,
            servo_tol_px: self.servo.tolerance_px,
            servo_max_iter: self.servo.max_iterations,
            target: self.target.region,
            fields_um: self.stage.fields_um(),
            inject_pressure_kpa: self.injection.pressure_kpa,
            inject_duration_ms: self.injection.duration_ms,
            manipulator_speed_um_s: self.manipulator.speed_um_s,
            // Only a motorised stage can make the stage map's small probe
            // moves and come back to a field where it was.
            dish_memory: self.stage.kind == StageKind::Mp285,
            ..control::JobConfig::default()
        };
        let p = &self.pipette;
        job.pipette = control::PipetteConfig {
            axis_deg: p.axis_deg(),
            entry: p.entry,
            lift_um: p.lift_um,
            elevation_deg: p.elevation_deg,
            approach_margin_px: p.approach_margin_um / um_per_px,
            penetrate_step_um: p.penetration_step_um,
            penetrate_speed_um_s: Some(self.manipulator.fine_speed_um_s),
            shank_taper: p.shank_taper,
        };
        job.calibration = self.calibration.as_ref().map(CalibrationRecord::to_control);
        if let Some(s) = self.tip.as_ref().and_then(|t| t.min_score) {
            job.tip_min_score = s;
        }
        job.detect.um_per_px = um_per_px;
        job.detect.diameter_um = self.optics.embryo_diameter_um;
        job
    }

    /// The MP-285 driver settings for the manipulator (its envelope in controller coordinates).
    pub fn manipulator_driver_config(&self) -> mp285::Config {
        mp285::Config {
            envelope_um: self.manipulator.envelope_um(),
            ..mp285::Config::default()
        }
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_limits;
