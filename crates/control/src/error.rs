//! The control crate's error type: what went wrong, in which step, and why.

use thiserror::Error;

/// Why a control call could not proceed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ControlError {
    /// A setting is out of its allowed range; `what` names it and the rule.
    #[error("invalid setting: {what}")]
    InvalidConfig {
        /// Which setting, and the rule it broke.
        what: String,
    },
    /// The image -> manipulator calibration could not be made.
    #[error("calibration failed: {reason}")]
    Calibration {
        /// Why.
        reason: String,
    },
}
