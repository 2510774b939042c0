//! The real backends of the rig's device traits: everything that touches a
//! file, a serial port or a camera driver, kept out of `rig` so the control
//! sequence builds without them.
//!
//! - cameras: [`sequence::SequenceCamera`] (image files at a rate),
//!   [`zstack`] (a z-stack on disk as a camera and a focus drive),
//!   [`mcap::McapCamera`] (the frames of a recorded run), [`v4l2`] (USB/UVC
//!   cameras, capture behind the `v4l2` feature), [`stream::StreamCamera`]
//!   (frames from a bridge process over a local socket);
//! - [`mp285::Mp285Manipulator`] and [`focus_mp285::Mp285Focus`]: the MP-285
//!   driver as the manipulator and as a focus drive;
//! - [`injector_serial`]: a pulse on a serial control line, or a `P <ms>` command box;
//! - [`stage`]: the dish stage, fixed, moved by hand (with a prompt) or on an MP-285;
//! - [`imagefile`]: decoding and writing the image files the cameras and commands read,
//!   within one set of size limits;
//! - [`bounded`]: reading a file whole with a size cap, so no path can flood memory.
//!
//! Each backend takes the job's clock when it is made and reads time only
//! through it, so every frame and wire record of a run is on one time base.
#![warn(missing_docs)]

pub mod bounded;
pub mod focus_mp285;
pub mod imagefile;
pub mod injector_serial;
pub mod mcap;
pub mod mp285;
pub mod sequence;
pub mod stage;
pub mod stream;
pub mod v4l2;
pub mod zstack;

/// Fastest frame rate a camera may be asked for, frames per second.
pub const MAX_FPS: f64 = 1000.0;
