//! The deterministic injection sequence of a robotic zebrafish-embryo
//! microinjection rig: autofocus, pipette to the focal plane, image <->
//! manipulator calibration, embryo detection, visual servoing, penetration,
//! injection and withdrawal, embryo after embryo, field after field.
//!
//! This crate does no I/O and reads no OS time: it talks to the devices
//! through the `rig` traits, reads time only from a [`clock::Clock`], and
//! reports everything it sees and does to a [`Sink`]. Given the same rig
//! (seed) and [`JobConfig`] it issues the same commands, byte for byte.
//!
//! - [`autofocus::AutofocusSearch`]: the two-phase focus search as a pure
//!   state machine (`next_z` / `feed`), also used on z-stacks on disk;
//! - [`focus_map::FocusMap`]: the dish's focus plane, and the 3-frame
//!   [`focus_map::FocusCheck`] of its prediction in a new field;
//! - [`calibrate::fit_affine`]: the least-squares image <-> manipulator map;
//! - [`Job`]: the whole sequence over a [`Rig`], one [`EmbryoReport`] per embryo.
//!
//! ```
//! use control::autofocus::{AutofocusConfig, AutofocusSearch};
//! let mut search = AutofocusSearch::new(AutofocusConfig::new(0.0, 2000.0)).expect("valid");
//! while let Some(z) = search.next_z() {
//!     let score = 1.0e6 / (1.0 + ((z - 870.0) / 120.0).powi(2)); // a focus curve
//!     search.feed(score);
//! }
//! let z = search.outcome().and_then(|o| o.z_um()).expect("focused");
//! assert!((z - 870.0).abs() < 10.0);
//! ```
#![warn(missing_docs)]

pub mod autofocus;
mod beyond;
pub mod calibrate;
mod config;
pub mod dish;
mod embryo;
mod error;
mod fault;
mod field;
pub mod focus_map;
pub mod focusing;
pub mod geometry;
mod job;
pub mod optics;
pub mod process;
mod report;
mod shaft;
pub mod sink;
mod state;
pub mod tip_focus;

pub use config::{EntrySide, JobConfig, PipetteConfig, Target, MAX_EMBRYOS};
pub use error::ControlError;
pub use fault::{Device, StepError};
pub use focusing::{run_autofocus, AutofocusRun};
pub use job::{Cancel, Job, Rig};
pub use optics::Optics;
pub use process::{image_process, ImageProcess};
pub use report::{EmbryoReport, FieldSearch, FocusSource, JobReport, Outcome};
pub use sink::{Event, FocusAxis, Level, MemorySink, NullSink, Sink};
pub use state::State;
