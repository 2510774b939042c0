//! What a run writes, shared by `run`, `replay` and the operator console:
//!
//! - [`sink::RunSink`]: the control sequence's events into the MCAP log
//!   (the `record` crate's topics and schemas), progress lines, one
//!   annotated picture per finished embryo and the focus curves;
//! - [`header`]: the log's first message, the run's whole configuration
//!   (`record::json::RunConfig`), so `replay` re-runs a log with its own settings;
//! - [`report`]: the results table as text (the paper's Table 4), CSV and
//!   JSON, the focus curves as SVG, the per-embryo pictures;
//! - [`annotate`]: drawing detections on a grey frame for people;
//! - [`simrun`]: a simulated run's dish, settings and scored ground truth.
#![warn(missing_docs)]

pub mod annotate;
pub mod header;
pub mod report;
pub mod simrun;
pub mod sink;

use std::path::{Path, PathBuf};

/// Why a log, a table or a picture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RunLogError {
    /// A file or directory could not be written.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// What was being done ("cannot write").
        what: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// A picture could not be written.
    #[error("cannot write {}: {reason}", path.display())]
    Picture {
        /// The picture's file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A value could not be turned into JSON (a bug).
    #[error("cannot write {what} as JSON: {reason}")]
    Json {
        /// What it was.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// The log lost messages: its first write error.
    #[error("the log is incomplete: {reason}")]
    Incomplete {
        /// The first error.
        reason: String,
    },
}

impl RunLogError {
    fn io(what: &'static str, path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            what,
            path: path.to_path_buf(),
            source,
        }
    }
}
