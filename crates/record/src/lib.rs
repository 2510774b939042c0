//! MCAP logs of a microinjection run that Foxglove opens as they are, and
//! the reading primitives for `microinject replay` and the tests.
//!
//! - [`Recorder`] writes every topic of a run into one MCAP file: camera
//!   frames as `foxglove.RawImage` (mono8, lossless), what the vision found
//!   as `foxglove.ImageAnnotations`, log lines as `foxglove.Log` (all three
//!   protobuf, with the descriptor sets of the `foxglove` crate), and typed
//!   JSON messages with JSON Schemas for plots and device traffic
//!   ([`json`]). Chunks are zstd-compressed.
//! - [`LogReader`] reads a log back into [`Message`]s, checking CRCs,
//!   streaming it from the file a chunk at a time; a truncated or damaged
//!   file is an error that says where, and every length in it is checked
//!   against the file before anything is allocated.
//! - [`replay::steps`] cuts a log into one step per frame;
//!   [`replay::LiveCompare`] compares a log being written with a logged one.
//! - [`recover`] rewrites a log cut by a crash into a complete one.
//!
//! The crate never reads a clock: every call takes its time on the run's
//! `Clock`, logged after the recorder's epoch, so the same calls give a
//! byte-identical file. Chunks close at least once a second of log time,
//! so a crash loses less than that. [`topics`] names the topics and
//! [`palette`] the colours of the annotations.
//!
//! ```
//! use record::{json::FocusScore, topics, Annotations, Level, LogReader, Message, Recorder, Rgba};
//!
//! let mut rec = Recorder::new(std::io::Cursor::new(Vec::new()))?;
//! rec.frame(topics::CAMERA_IMAGE, 1_000, 4, 2, &[0, 10, 20, 30, 40, 50, 60, 70])?;
//! let mut a = Annotations::new();
//! a.ellipse((2.0, 1.0), (3.0, 1.5), 0.0, Rgba::GREEN).point((2.0, 1.0), 4.0, Rgba::RED);
//! rec.annotations(topics::VISION_ANNOTATIONS, 1_000, &a)?;
//! rec.publish(2_000, &FocusScore { z_um: 150.0, score: 0.8, metric: "brenner".into(), phase: "coarse".into() })?;
//! rec.wire(3_000, "mp285", true, b"c\r", "status")?;
//! rec.log(4_000, Level::Info, "autofocus", "focused at 150 um")?;
//! let bytes = rec.finish()?.into_inner();
//!
//! let log = LogReader::from_bytes("example.mcap", bytes)?;
//! assert_eq!(log.summary().count(topics::MP285_WIRE), 1);
//! let first = log.messages().next().expect("one message at least")?;
//! assert!(matches!(first, Message::Frame(f) if f.width == 4 && f.data[7] == 70));
//! # Ok::<(), record::RecordError>(())
//! ```
#![warn(missing_docs)]

mod annotations;
mod error;
pub mod json;
pub mod palette;
mod raw;
mod rawimage;
mod reader;
mod recover;
pub mod replay;
pub mod topics;
mod writer;

pub use annotations::{Annotations, Circle, Points, PointsKind, Rgba, Text};
pub use error::RecordError;
pub use raw::MAX_RECORD_BYTES;
pub use reader::{
    AnnotationsMsg, ChannelSummary, FrameMsg, JsonMsg, LogMsg, LogReader, Message, Messages, OtherMsg,
    Summary,
};
pub use recover::{recover, Recovered};
pub use writer::{create_file, Level, Options, Recorder, LIBRARY};
