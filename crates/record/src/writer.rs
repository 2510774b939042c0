//! The [`Recorder`]: one MCAP writer for every topic of a run.
//!
//! Channels and schemas are registered on first use, so their ids follow
//! the order of the calls; together with an explicit log time on every call,
//! a fixed library string and no wall-clock metadata, the same calls give
//! the same bytes. zstd runs single-threaded for the same reason: the
//! multi-threaded encoder's output depends on the number of workers, which
//! defaults to the machine's core count.
//!
//! A crash must cost little: chunks are written whole (the writer buffers a
//! chunk and never seeks back into the file), a chunk is closed once it
//! spans [`Options::chunk_span_ns`] of log time (one second by default) or
//! holds [`Options::chunk_size`] bytes, and every close that the span
//! forces, and every [`Recorder::flush`], reaches the operating system. A
//! log cut by `kill -9` then reads up to its last closed chunk, and
//! `recover` makes it whole.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use foxglove::messages::{log::Level as FoxLevel, Timestamp};
use foxglove::Encode;
use mcap::records::MessageHeader;
use mcap::write::NoSeek;

use crate::annotations::Annotations;
use crate::json::{JsonMessage, Wire};
use crate::{rawimage, topics, RecordError};

/// The library string in the MCAP header: fixed per release, never a date.
pub const LIBRARY: &str = concat!("microinject-record ", env!("CARGO_PKG_VERSION"));

/// Severity of a [`Recorder::log`] line (Foxglove's levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Level {
    /// Detail for debugging.
    Debug,
    /// Normal progress.
    Info,
    /// Something odd that the run survived.
    Warning,
    /// A step failed.
    Error,
    /// The run cannot go on.
    Fatal,
}

impl Level {
    pub(crate) fn to_fox(self) -> FoxLevel {
        match self {
            Level::Debug => FoxLevel::Debug,
            Level::Info => FoxLevel::Info,
            Level::Warning => FoxLevel::Warning,
            Level::Error => FoxLevel::Error,
            Level::Fatal => FoxLevel::Fatal,
        }
    }

    pub(crate) fn from_fox(code: i32) -> Option<Self> {
        match FoxLevel::try_from(code).ok()? {
            FoxLevel::Debug => Some(Level::Debug),
            FoxLevel::Info => Some(Level::Info),
            FoxLevel::Warning => Some(Level::Warning),
            FoxLevel::Error => Some(Level::Error),
            FoxLevel::Fatal => Some(Level::Fatal),
            FoxLevel::Unknown => None,
        }
    }
}

/// How a log is written; [`Options::default`] is what a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Compress chunks with zstd (otherwise they are stored as is).
    pub zstd: bool,
    /// zstd level (1 fastest .. 19 smallest); 0 means zstd's default (3).
    pub zstd_level: u32,
    /// Target uncompressed chunk size in bytes. A frame larger than this
    /// closes its chunk, so a 1280x1024 frame is one chunk.
    pub chunk_size: u64,
    /// Longest log time one chunk may span, ns (0: no limit): a message
    /// this much later than the open chunk's first closes it, and the
    /// closed chunk is flushed to the file, so a crash loses less than this
    /// much of the log.
    pub chunk_span_ns: u64,
}

impl Default for Options {
    fn default() -> Self {
        // Level 1: camera noise makes higher levels cost time for little gain
        // (see the README's measurements).
        Options {
            zstd: true,
            zstd_level: 1,
            chunk_size: 1024 * 1024,
            chunk_span_ns: 1_000_000_000,
        }
    }
}

/// What a channel carries, so one topic cannot mix kinds of message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Frame,
    Annotations,
    Log,
    /// JSON with this schema name, or schemaless (`None`).
    Json(Option<&'static str>),
}

impl Kind {
    fn describe(self) -> String {
        match self {
            Kind::Frame => "foxglove.RawImage".into(),
            Kind::Annotations => "foxglove.ImageAnnotations".into(),
            Kind::Log => "foxglove.Log".into(),
            Kind::Json(Some(name)) => format!("JSON {name}"),
            Kind::Json(None) => "schemaless JSON".into(),
        }
    }
}

#[derive(Debug)]
struct Channel {
    id: u16,
    kind: Kind,
    sequence: u32,
}

/// Writes one MCAP log; every call takes its time in ns on the run's clock,
/// and the log holds that time plus the recorder's epoch
/// ([`Recorder::set_epoch_ns`]).
///
/// Call [`Recorder::finish`] at the end to see any error; a recorder dropped
/// without it still writes the summary and footer, ignoring errors.
pub struct Recorder<W: Write> {
    writer: mcap::Writer<NoSeek<W>>,
    channels: HashMap<String, Channel>,
    /// Reused encode buffer: a frame is copied once, into this.
    buf: Vec<u8>,
    /// Log time of the run clock's zero, ns.
    epoch_ns: u64,
    /// Clock time of the first message written since the last flush.
    unflushed_since: Option<u64>,
    chunk_span_ns: u64,
}

impl<W: Write> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("channels", &self.channels.len())
            .finish_non_exhaustive()
    }
}

/// Creates `path` and a recorder with [`Options::default`] writing to it.
pub fn create_file(path: impl AsRef<Path>) -> Result<Recorder<BufWriter<File>>, RecordError> {
    let path = path.as_ref();
    let file = File::create(path).map_err(|source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Recorder::new(BufWriter::with_capacity(1 << 20, file))
}

impl<W: Write> Recorder<W> {
    /// A recorder over `w` with [`Options::default`]; writes the MCAP header now.
    pub fn new(w: W) -> Result<Self, RecordError> {
        Self::with_options(w, Options::default())
    }

    /// A recorder over `w` with the given options.
    pub fn with_options(w: W, options: Options) -> Result<Self, RecordError> {
        let compression = options.zstd.then_some(mcap::Compression::Zstd);
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .compression_level(options.zstd_level)
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size))
            .disable_seeking(true)
            .profile("")
            .library(LIBRARY)
            .create(NoSeek::new(w))
            .map_err(|source| RecordError::Write {
                topic: "(header)".into(),
                source,
            })?;
        Ok(Recorder {
            writer,
            channels: HashMap::new(),
            buf: Vec::new(),
            epoch_ns: 0,
            unflushed_since: None,
            chunk_span_ns: options.chunk_span_ns,
        })
    }

    /// Sets the log time of the run clock's zero, ns since the Unix epoch:
    /// every message from now on is logged at `epoch_ns + t_ns`. Set it
    /// before the first message (a run logs its start there).
    pub fn set_epoch_ns(&mut self, epoch_ns: u64) {
        self.epoch_ns = epoch_ns;
    }

    /// The epoch set with [`Recorder::set_epoch_ns`] (0 by default).
    pub fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    /// Closes the open chunk and flushes the writer: everything logged so
    /// far is in the file and survives a crash of the program.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.unflushed_since = None;
        self.writer.flush().map_err(|source| RecordError::Write {
            topic: "(flush)".into(),
            source,
        })
    }

    /// Logs a mono8 frame of `width` x `height` (rows packed, no padding) as
    /// `foxglove.RawImage`, losslessly; its MCAP sequence counts the topic's
    /// messages (see [`Recorder::frame_seq`] for the camera's numbers).
    pub fn frame(
        &mut self,
        topic: &str,
        t_ns: u64,
        width: u32,
        height: u32,
        mono8: &[u8],
    ) -> Result<(), RecordError> {
        self.frame_with(topic, t_ns, None, (width, height), mono8)
    }

    /// As [`Recorder::frame`], with the camera's frame number `seq` as the
    /// message's MCAP sequence, so that what refers to the frame by number
    /// (`frame_seq` on `/vision/detections`) names the image's sequence.
    /// MCAP sequences are 32-bit: `seq` is taken modulo 2^32.
    pub fn frame_seq(
        &mut self,
        topic: &str,
        t_ns: u64,
        seq: u64,
        width: u32,
        height: u32,
        mono8: &[u8],
    ) -> Result<(), RecordError> {
        // ok: the modulo is documented; the low bits still order the frames.
        let seq = (seq & u64::from(u32::MAX)) as u32;
        self.frame_with(topic, t_ns, Some(seq), (width, height), mono8)
    }

    fn frame_with(
        &mut self,
        topic: &str,
        t_ns: u64,
        seq: Option<u32>,
        (width, height): (u32, u32),
        mono8: &[u8],
    ) -> Result<(), RecordError> {
        let expected = u64::from(width) * u64::from(height);
        if width == 0 || height == 0 || expected != mono8.len() as u64 {
            return Err(RecordError::FrameSize {
                topic: topic.to_owned(),
                width,
                height,
                expected,
                got: mono8.len(),
            });
        }
        let id = self.channel::<foxglove::messages::RawImage>(topic, Kind::Frame)?;
        self.buf.clear();
        let stamp = self.stamp(t_ns);
        rawimage::encode_mono8(&mut self.buf, stamp, width, height, mono8);
        self.write(topic, id, t_ns, seq)
    }

    /// Logs what the vision drew over a frame, as `foxglove.ImageAnnotations`.
    pub fn annotations(&mut self, topic: &str, t_ns: u64, a: &Annotations) -> Result<(), RecordError> {
        let id = self.channel::<foxglove::messages::ImageAnnotations>(topic, Kind::Annotations)?;
        let stamp = self.stamp(t_ns);
        self.encode_proto(topic, &a.to_fox(stamp))?;
        self.write(topic, id, t_ns, None)
    }

    /// Logs a human-readable line on [`topics::LOG`] as `foxglove.Log`;
    /// `name` says who speaks (`autofocus`, `servo`).
    pub fn log(&mut self, t_ns: u64, level: Level, name: &str, message: &str) -> Result<(), RecordError> {
        let topic = topics::LOG;
        let id = self.channel::<foxglove::messages::Log>(topic, Kind::Log)?;
        let msg = foxglove::messages::Log {
            timestamp: Some(self.stamp(t_ns)),
            level: level.to_fox() as i32,
            message: message.to_owned(),
            name: name.to_owned(),
            file: String::new(),
            line: 0,
        };
        self.encode_proto(topic, &msg)?;
        self.write(topic, id, t_ns, None)
    }

    /// Logs any JSON value on a schemaless JSON channel (Foxglove plots its numeric fields).
    pub fn json(&mut self, topic: &str, t_ns: u64, value: &serde_json::Value) -> Result<(), RecordError> {
        let id = self.json_channel(topic, None, "")?;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value).map_err(|e| RecordError::Encode {
            topic: topic.to_owned(),
            reason: e.to_string(),
        })?;
        self.write(topic, id, t_ns, None)
    }

    /// Logs a typed JSON message on its default topic ([`JsonMessage::TOPIC`]).
    pub fn publish<M: JsonMessage>(&mut self, t_ns: u64, msg: &M) -> Result<(), RecordError> {
        self.publish_on(M::TOPIC, t_ns, msg)
    }

    /// Logs a typed JSON message on `topic`, with its JSON Schema.
    pub fn publish_on<M: JsonMessage>(&mut self, topic: &str, t_ns: u64, msg: &M) -> Result<(), RecordError> {
        let id = self.json_channel(topic, Some(M::SCHEMA_NAME), M::JSON_SCHEMA)?;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).map_err(|e| RecordError::Encode {
            topic: topic.to_owned(),
            reason: e.to_string(),
        })?;
        self.write(topic, id, t_ns, None)
    }

    /// Logs one byte exchange with `device` on `/<device>/wire` (see [`topics::wire`]).
    pub fn wire(
        &mut self,
        t_ns: u64,
        device: &str,
        sent: bool,
        bytes: &[u8],
        note: &str,
    ) -> Result<(), RecordError> {
        self.publish_on(&topics::wire(device), t_ns, &Wire::new(device, sent, bytes, note))
    }

    /// Writes the last chunk, the summary and the footer; returns the
    /// flushed writer.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.writer.finish().map_err(|source| RecordError::Write {
            topic: "(summary)".into(),
            source,
        })?;
        let mut w = self.writer.into_inner().into_inner();
        w.flush().map_err(|source| RecordError::Write {
            topic: "(summary)".into(),
            source: mcap::McapError::Io(source),
        })?;
        Ok(w)
    }

    /// The channel id for `topic`, registering schema and channel on first use.
    fn channel<M: Encode>(&mut self, topic: &str, kind: Kind) -> Result<u16, RecordError> {
        if let Some(id) = self.known(topic, kind)? {
            return Ok(id);
        }
        let schema = M::get_schema().ok_or_else(|| RecordError::Encode {
            topic: topic.to_owned(),
            reason: "the foxglove crate has no schema for this message".into(),
        })?;
        let werr = |source| RecordError::Write {
            topic: topic.to_owned(),
            source,
        };
        let schema_id = self
            .writer
            .add_schema(&schema.name, &schema.encoding, &schema.data)
            .map_err(werr)?;
        let id = self
            .writer
            .add_channel(schema_id, topic, &M::get_message_encoding(), &Default::default())
            .map_err(werr)?;
        self.channels.insert(
            topic.to_owned(),
            Channel {
                id,
                kind,
                sequence: 0,
            },
        );
        Ok(id)
    }

    fn json_channel(
        &mut self,
        topic: &str,
        schema_name: Option<&'static str>,
        schema: &str,
    ) -> Result<u16, RecordError> {
        let kind = Kind::Json(schema_name);
        if let Some(id) = self.known(topic, kind)? {
            return Ok(id);
        }
        let werr = |source| RecordError::Write {
            topic: topic.to_owned(),
            source,
        };
        let schema_id = match schema_name {
            Some(name) => self
                .writer
                .add_schema(name, "jsonschema", schema.as_bytes())
                .map_err(werr)?,
            None => 0,
        };
        let id = self
            .writer
            .add_channel(schema_id, topic, "json", &Default::default())
            .map_err(werr)?;
        self.channels.insert(
            topic.to_owned(),
            Channel {
                id,
                kind,
                sequence: 0,
            },
        );
        Ok(id)
    }

    fn known(&self, topic: &str, kind: Kind) -> Result<Option<u16>, RecordError> {
        match self.channels.get(topic) {
            Some(c) if c.kind == kind => Ok(Some(c.id)),
            Some(c) => Err(RecordError::TopicConflict {
                topic: topic.to_owned(),
                registered: c.kind.describe(),
                requested: kind.describe(),
            }),
            None => Ok(None),
        }
    }

    fn encode_proto<M: Encode>(&mut self, topic: &str, msg: &M) -> Result<(), RecordError> {
        self.buf.clear();
        msg.encode(&mut self.buf).map_err(|e| RecordError::Encode {
            topic: topic.to_owned(),
            reason: e.to_string(),
        })
    }

    /// A run-clock time as the protobuf timestamp inside messages.
    fn stamp(&self, t_ns: u64) -> Timestamp {
        stamp(self.epoch_ns.saturating_add(t_ns))
    }

    /// Writes `self.buf` as the next message of channel `id`, with
    /// `sequence` or else the channel's own count.
    fn write(&mut self, topic: &str, id: u16, t_ns: u64, sequence: Option<u32>) -> Result<(), RecordError> {
        let counted = match self.channels.get_mut(topic) {
            Some(c) => {
                c.sequence = c.sequence.wrapping_add(1);
                c.sequence
            }
            None => 0,
        };
        // Close the open chunk before it spans more than the allowed log
        // time, so a crash loses at most that much.
        match self.unflushed_since {
            Some(since) if self.chunk_span_ns > 0 && t_ns.saturating_sub(since) >= self.chunk_span_ns => {
                self.flush()?;
                self.unflushed_since = Some(t_ns);
            }
            None => self.unflushed_since = Some(t_ns),
            Some(_) => {}
        }
        let log_time = self.epoch_ns.saturating_add(t_ns);
        let header = MessageHeader {
            channel_id: id,
            sequence: sequence.unwrap_or(counted),
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| RecordError::Write {
                topic: topic.to_owned(),
                source,
            })
    }
}

/// A log time as the protobuf timestamp inside messages.
fn stamp(t_ns: u64) -> Timestamp {
    const NS: u64 = 1_000_000_000;
    // Seconds since the Unix epoch fit u32 until 2106; saturate rather than
    // wrap beyond that.
    let sec = u32::try_from(t_ns / NS).unwrap_or(u32::MAX);
    Timestamp::new(sec, (t_ns % NS) as u32)
}
