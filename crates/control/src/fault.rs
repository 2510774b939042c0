//! Why a step failed, and whether the run may go on after it.

use rig::ErrorKind;
use thiserror::Error;
use vision::VisionError;

use crate::autofocus::NoFocusReason;

/// Which device reported a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Device {
    /// The camera.
    Camera,
    /// The microscope focus drive.
    Focus,
    /// The micromanipulator.
    Manipulator,
    /// The dish stage.
    Stage,
    /// The pressure injector.
    Injector,
}

impl Device {
    /// The device's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::Focus => "focus drive",
            Self::Manipulator => "manipulator",
            Self::Stage => "stage",
            Self::Injector => "injector",
        }
    }
}

/// Why a step failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum StepError {
    /// A device reported an error.
    #[error("{} error ({kind:?}): {message}", device.name())]
    Device {
        /// Which device.
        device: Device,
        /// The kind of error.
        kind: ErrorKind,
        /// The device's own message.
        message: String,
    },
    /// A manipulator target lies outside the travel envelope; nothing was sent.
    #[error("target ({:.1}, {:.1}, {:.1}) um is outside the manipulator envelope on axis {axis}", target[0], target[1], target[2])]
    OutOfEnvelope {
        /// The refused target, um.
        target: [f64; 3],
        /// The axis (x, y or z) that is out.
        axis: char,
    },
    /// No focus was found.
    #[error("no focus: {}", reason.describe())]
    NoFocus {
        /// Why.
        reason: NoFocusReason,
    },
    /// The pipette tip was not found in the image.
    #[error("the pipette tip is not in view (best template score below {min_score})")]
    TipLost {
        /// The score threshold that was not reached.
        min_score: f64,
    },
    /// The tip's focus search settled in the sample's own plane: no tip
    /// stands above the dish in view (or one stands among the embryos).
    #[error(
        "the tip's focus search found nothing above the sample: its best match lies {height_um:.0} um from the \
         sample's focus, within the {min_um} um of the sample's own plane; raise the pipette above the dish, its \
         tip in view, and start again"
    )]
    TipNotAbove {
        /// Where the search settled, um above the sample's focus.
        height_um: f64,
        /// The least height accepted, um.
        min_um: f64,
    },
    /// The best matches of the tip's focus search wandered from frame to
    /// frame: the sample's texture, not a tip, which would stay put.
    #[error(
        "the tip's focus search matched something that moved {spread_px:.1} px between its best frames (a tip \
         stays within {max_px} px while the objective moves): no pipette tip in view"
    )]
    TipUnsteady {
        /// The largest distance between the best matches, px.
        spread_px: f64,
        /// The most accepted, px.
        max_px: f64,
    },
    /// The calibration was rejected.
    #[error("{reason}")]
    Calibration {
        /// Why.
        reason: String,
    },
    /// The servo did not reach the tolerance within its iterations.
    #[error("servo did not converge: {error_px:.1} px left after {iterations} corrections (tolerance {tol_px} px)")]
    NotConverged {
        /// Corrections made.
        iterations: usize,
        /// Error left, px.
        error_px: f64,
        /// The tolerance, px.
        tol_px: f64,
    },
    /// A servo move would bring the pipette too near another embryo.
    #[error(
        "the servo's move would bring the pipette within {} um of the embryo at ({:.0}, {:.0}) px: not made",
        crate::embryo::SERVO_CLEARANCE_UM, at_px.0, at_px.1
    )]
    ShaftBlocked {
        /// That embryo's centre, px.
        at_px: (f64, f64),
    },
    /// The embryo's time budget ran out.
    #[error("over the time budget of {budget_s} s")]
    OverBudget {
        /// The budget, s.
        budget_s: f64,
    },
    /// A setting is invalid.
    #[error("invalid setting: {reason}")]
    Config {
        /// Which setting and why.
        reason: String,
    },
    /// The vision code refused the frame.
    #[error("vision: {0}")]
    Vision(#[from] VisionError),
    /// A stop was asked for from outside (a signal, the operator).
    #[error("stop requested")]
    Stopped,
}

impl StepError {
    /// Wraps a device error with its kind.
    pub fn device<E: rig::Error>(device: Device, e: &E) -> Self {
        Self::Device {
            device,
            kind: e.kind(),
            message: e.to_string(),
        }
    }

    /// True when going on after this error would be unsafe or blind: the
    /// manipulator, camera, focus drive or stage failed. The job then
    /// withdraws the pipette if it can and stops.
    pub fn is_fatal(&self) -> bool {
        match self {
            Self::Device { device, kind, .. } => {
                // A refused target moved nothing; the rest leave the rig in doubt.
                !(*device == Device::Injector
                    || *kind == ErrorKind::OutOfRange && *device == Device::Manipulator)
            }
            Self::Calibration { .. } | Self::Stopped => true,
            _ => false,
        }
    }
}
