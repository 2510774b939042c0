//! The deterministic injection sequence for a microinjection rig.
#![warn(missing_docs)]

pub mod autofocus;
pub mod calibrate;
mod error;

pub use error::ControlError;
