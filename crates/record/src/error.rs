//! The one error type of the crate: what went wrong, with the file, the
//! topic or the message where it happened.

use std::path::PathBuf;

/// Everything that can go wrong while writing or reading a log.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// A log file could not be created, read or flushed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer refused a record (usually an I/O failure underneath).
    #[error("writing the log, topic {topic}: {source}")]
    Write {
        /// The topic being written, or "(header)"/"(summary)".
        topic: String,
        /// Why.
        #[source]
        source: mcap::McapError,
    },
    /// A topic was first used for one kind of message and then for another.
    #[error("topic {topic} already carries {registered} messages, cannot log {requested} on it")]
    TopicConflict {
        /// The topic.
        topic: String,
        /// What it was registered for.
        registered: String,
        /// What was asked for now.
        requested: String,
    },
    /// A frame's pixel buffer does not match its size.
    #[error("topic {topic}: frame of {width}x{height} needs {expected} bytes of mono8, got {got}")]
    FrameSize {
        /// The topic.
        topic: String,
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// width * height.
        expected: u64,
        /// The buffer length given.
        got: usize,
    },
    /// A message could not be encoded.
    #[error("topic {topic}: cannot encode message: {reason}")]
    Encode {
        /// The topic.
        topic: String,
        /// Why.
        reason: String,
    },
    /// The file is not an MCAP file at all.
    #[error("{path}: not an MCAP file ({reason})")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What is wrong with its first bytes.
        reason: String,
    },
    /// The file ends before its summary and footer: the writer never finished.
    #[error(
        "{path}: truncated MCAP ({len} bytes, no footer): {readable} messages readable up to log time \
         {last_t_ns} ns, then {reason}"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Its length in bytes.
        len: u64,
        /// How many messages could still be read before the cut.
        readable: u64,
        /// Log time of the last readable message (0 when none).
        last_t_ns: u64,
        /// What the reader met at the cut.
        reason: String,
    },
    /// The file is damaged: a bad chunk CRC, a record that does not parse,
    /// a length that runs past the end of its record or of the file.
    #[error("{path}: corrupt MCAP after {after_messages} messages (last log time {last_t_ns} ns): {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// How many messages were read fine before the damage.
        after_messages: u64,
        /// Log time of the last good message (0 when none).
        last_t_ns: u64,
        /// What is wrong, and at which byte.
        reason: String,
    },
    /// A section's CRC does not match its bytes.
    #[error(
        "{path}: {section} CRC mismatch (stored {stored:08x}, computed {computed:08x}): the file is damaged"
    )]
    Crc {
        /// The file.
        path: PathBuf,
        /// Which section ("data section", "summary section").
        section: &'static str,
        /// The CRC stored in the file.
        stored: u32,
        /// The CRC of the bytes as they are.
        computed: u32,
    },
    /// `recover` was asked to write over the file it reads.
    #[error("{path}: recover would overwrite the log it reads; name another output file")]
    SameFile {
        /// The file.
        path: PathBuf,
    },
    /// A message's bytes do not decode as its channel's schema says.
    #[error("{path}: message {index} on {topic} (log time {t_ns} ns): {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's position in the file, from 0.
        index: u64,
        /// Its log time.
        t_ns: u64,
        /// Why it does not decode.
        reason: String,
    },
}
