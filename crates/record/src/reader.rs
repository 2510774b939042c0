//! Reading a log back: [`LogReader`] holds the file in memory, checks its
//! structure and CRCs, and decodes every message into a [`Message`].
//!
//! A file whose writer never finished (a crash, a run still going) has no
//! footer: [`LogReader::open`] refuses it and says how much of it is
//! readable; [`LogReader::open_partial`] reads what is there.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use foxglove::messages::{ImageAnnotations, Log as FoxLog, RawImage};
use prost::Message as _;

use crate::annotations::Annotations;
use crate::json::JsonMessage;
use crate::writer::Level;
use crate::RecordError;

/// Opcode and sizes of the records located by hand (MCAP spec).
const OP_DATA_END: u8 = 0x0F;
const OP_FOOTER: u8 = 0x02;
const RECORD_PREFIX: usize = 1 + 8; // opcode + length
const FOOTER_BODY: usize = 8 + 8 + 4;
const DATA_END_BODY: usize = 4;

/// A logged camera frame (mono8, rows packed).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameMsg {
    /// The topic.
    pub topic: String,
    /// Log time in ns.
    pub t_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` bytes.
    pub data: Vec<u8>,
}

/// Logged image annotations.
#[derive(Debug, Clone, PartialEq)]
pub struct AnnotationsMsg {
    /// The topic.
    pub topic: String,
    /// Log time in ns.
    pub t_ns: u64,
    /// What was drawn.
    pub annotations: Annotations,
}

/// A logged JSON message.
#[derive(Debug, Clone, PartialEq)]
pub struct JsonMsg {
    /// The topic.
    pub topic: String,
    /// Log time in ns.
    pub t_ns: u64,
    /// The channel's schema name, `None` for schemaless JSON.
    pub schema: Option<String>,
    /// The message.
    pub value: serde_json::Value,
}

impl JsonMsg {
    /// The message as type `M` when its schema is `M`'s, else `None`.
    pub fn parse<M: JsonMessage>(&self) -> Option<Result<M, serde_json::Error>> {
        (self.schema.as_deref() == Some(M::SCHEMA_NAME)).then(|| M::deserialize(&self.value))
    }
}

/// A logged `foxglove.Log` line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogMsg {
    /// The topic.
    pub topic: String,
    /// Log time in ns.
    pub t_ns: u64,
    /// Severity.
    pub level: Level,
    /// Who spoke.
    pub name: String,
    /// What was said.
    pub message: String,
}

/// A message of a schema this crate does not decode (another writer's).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OtherMsg {
    /// The topic.
    pub topic: String,
    /// Log time in ns.
    pub t_ns: u64,
    /// The schema name, if any.
    pub schema: Option<String>,
    /// The channel's message encoding.
    pub encoding: String,
    /// The raw message bytes.
    pub data: Vec<u8>,
}

/// One decoded message of a log, in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// A camera frame.
    Frame(FrameMsg),
    /// Image annotations.
    Annotations(AnnotationsMsg),
    /// A JSON message.
    Json(JsonMsg),
    /// A log line.
    Log(LogMsg),
    /// Anything else.
    Other(OtherMsg),
}

impl Message {
    /// The message's topic.
    pub fn topic(&self) -> &str {
        match self {
            Message::Frame(m) => &m.topic,
            Message::Annotations(m) => &m.topic,
            Message::Json(m) => &m.topic,
            Message::Log(m) => &m.topic,
            Message::Other(m) => &m.topic,
        }
    }

    /// The message's log time in ns.
    pub fn t_ns(&self) -> u64 {
        match self {
            Message::Frame(m) => m.t_ns,
            Message::Annotations(m) => m.t_ns,
            Message::Json(m) => m.t_ns,
            Message::Log(m) => m.t_ns,
            Message::Other(m) => m.t_ns,
        }
    }
}

/// One channel of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSummary {
    /// The channel id.
    pub id: u16,
    /// The topic.
    pub topic: String,
    /// The schema name, `None` when schemaless.
    pub schema: Option<String>,
    /// The schema encoding (`protobuf`, `jsonschema`), empty when schemaless.
    pub schema_encoding: String,
    /// The message encoding (`protobuf`, `json`).
    pub message_encoding: String,
    /// How many messages it holds.
    pub count: u64,
}

/// What a log holds: its writer, channels and message counts.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Summary {
    /// The library string of the MCAP header.
    pub library: String,
    /// The profile string of the MCAP header.
    pub profile: String,
    /// Channels by id.
    pub channels: Vec<ChannelSummary>,
    /// Messages in all channels.
    pub message_count: u64,
    /// Earliest log time (0 when empty).
    pub start_ns: u64,
    /// Latest log time (0 when empty).
    pub end_ns: u64,
}

impl Summary {
    /// How many messages `topic` holds (0 for an unknown topic).
    pub fn count(&self, topic: &str) -> u64 {
        self.channels
            .iter()
            .filter(|c| c.topic == topic)
            .map(|c| c.count)
            .sum()
    }

    /// The channel of `topic`, if any.
    pub fn channel(&self, topic: &str) -> Option<&ChannelSummary> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}

/// A whole log in memory, checked, ready to iterate.
pub struct LogReader {
    path: PathBuf,
    bytes: Vec<u8>,
    complete: bool,
    summary: Summary,
}

impl std::fmt::Debug for LogReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Not the bytes: a log is megabytes of pixels.
        f.debug_struct("LogReader")
            .field("path", &self.path)
            .field("len", &self.bytes.len())
            .field("complete", &self.complete)
            .field("messages", &self.summary.message_count)
            .finish()
    }
}

impl LogReader {
    /// Reads and checks the log at `path`; a truncated or damaged file is an error that says where.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref();
        Self::from_bytes(path, read(path)?)
    }

    /// Like [`LogReader::open`], but a file without footer (the writer never
    /// finished) is read up to where it stops.
    pub fn open_partial(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref();
        Self::from_bytes_partial(path, read(path)?)
    }

    /// Checks a log held in memory; `name` names it in errors.
    pub fn from_bytes(name: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<Self, RecordError> {
        let path = name.into();
        let summary = check(&path, &bytes)?;
        Ok(LogReader {
            path,
            bytes,
            complete: true,
            summary,
        })
    }

    /// Like [`LogReader::from_bytes`], accepting a file cut short.
    pub fn from_bytes_partial(name: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<Self, RecordError> {
        let path = name.into();
        match check(&path, &bytes) {
            Ok(summary) => Ok(LogReader {
                path,
                bytes,
                complete: true,
                summary,
            }),
            Err(RecordError::Truncated { .. }) => {
                let mut summary = scan_summary(&path, &bytes, false)?;
                (summary.library, summary.profile) = header_strings(&bytes);
                Ok(LogReader {
                    path,
                    bytes,
                    complete: false,
                    summary,
                })
            }
            Err(e) => Err(e),
        }
    }

    /// The file this reader was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// False when the file was cut short and read with `open_partial`.
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// Channels, schemas and message counts.
    pub fn summary(&self) -> &Summary {
        &self.summary
    }

    /// Every message in file order (the order of the writer's calls),
    /// decoded; iteration ends after the first error.
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            path: &self.path,
            inner: stream(&self.bytes, !self.complete),
            index: 0,
            last_t_ns: 0,
        }
    }
}

/// Iterator over the messages of a [`LogReader`].
pub struct Messages<'a> {
    path: &'a Path,
    inner: Option<mcap::MessageStream<'a>>,
    index: u64,
    last_t_ns: u64,
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("path", &self.path)
            .field("index", &self.index)
            .finish()
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<Message, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        let raw = match self.inner.as_mut()?.next()? {
            Ok(m) => m,
            Err(source) => {
                self.inner = None;
                return Some(Err(RecordError::Corrupt {
                    path: self.path.to_path_buf(),
                    after_messages: self.index,
                    last_t_ns: self.last_t_ns,
                    source,
                }));
            }
        };
        let index = self.index;
        self.index += 1;
        self.last_t_ns = raw.log_time;
        let decoded = decode(&raw).map_err(|reason| RecordError::Decode {
            path: self.path.to_path_buf(),
            topic: raw.channel.topic.clone(),
            index,
            t_ns: raw.log_time,
            reason,
        });
        if decoded.is_err() {
            self.inner = None;
        }
        Some(decoded)
    }
}

/// A message stream that always checks chunk CRCs, and the end magic only on complete files.
fn stream(bytes: &[u8], partial: bool) -> Option<mcap::MessageStream<'_>> {
    use mcap::read::Options;
    let stream = if partial {
        mcap::MessageStream::new_with_options(bytes, Options::ValidateChunkCrcs | Options::IgnoreEndMagic)
    } else {
        mcap::MessageStream::new_with_options(bytes, Options::ValidateChunkCrcs.into())
    };
    stream.ok()
}

fn read(path: &Path) -> Result<Vec<u8>, RecordError> {
    std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn check_start(path: &Path, bytes: &[u8]) -> Result<(), RecordError> {
    if bytes.starts_with(mcap::MAGIC) {
        return Ok(());
    }
    let reason = if bytes.is_empty() {
        "the file is empty".to_owned()
    } else if bytes.len() < mcap::MAGIC.len() {
        format!("only {} bytes", bytes.len())
    } else {
        "it does not start with the MCAP magic bytes".to_owned()
    };
    Err(RecordError::NotMcap {
        path: path.to_path_buf(),
        reason,
    })
}

/// Counts the messages readable from a file cut short, and what stops the reader.
fn scan_partial(bytes: &[u8]) -> (u64, u64, String) {
    let Some(stream) = stream(bytes, true) else {
        return (0, 0, "no record can be read".into());
    };
    let (mut n, mut last) = (0, 0);
    for m in stream {
        match m {
            Ok(m) => {
                n += 1;
                last = m.log_time;
            }
            Err(e) => return (n, last, format!("{e} at the end of the readable part")),
        }
    }
    (
        n,
        last,
        "the file ends where a chunk or the summary should start".into(),
    )
}

/// Checks a whole file and returns its summary.
fn check(path: &Path, bytes: &[u8]) -> Result<Summary, RecordError> {
    check_start(path, bytes)?;
    if !bytes.ends_with(mcap::MAGIC) || bytes.len() < 2 * mcap::MAGIC.len() + RECORD_PREFIX + FOOTER_BODY {
        let (readable, last_t_ns, reason) = scan_partial(bytes);
        let path = path.to_path_buf();
        return Err(RecordError::Truncated {
            path,
            len: bytes.len() as u64,
            readable,
            last_t_ns,
            reason,
        });
    }
    let data_crc_checked = check_crcs(path, bytes)?;
    let corrupt = |source| RecordError::Corrupt {
        path: path.to_path_buf(),
        after_messages: 0,
        last_t_ns: 0,
        source,
    };
    let mut summary = match mcap::Summary::read(bytes).map_err(corrupt)? {
        Some(s) if s.stats.is_some() && data_crc_checked => from_mcap_summary(&s),
        // No data CRC (allowed by MCAP) or no statistics: read every chunk,
        // checking its CRC, so that an opened log is known to be intact
        // before any message of a damaged chunk is handed out.
        _ => scan_summary(path, bytes, true)?,
    };
    (summary.library, summary.profile) = header_strings(bytes);
    Ok(summary)
}

/// The library and profile strings of the MCAP header (empty if unreadable).
fn header_strings(bytes: &[u8]) -> (String, String) {
    header(bytes).map(|h| (h.library, h.profile)).unwrap_or_default()
}

fn header(bytes: &[u8]) -> Option<mcap::records::Header> {
    let records =
        mcap::read::LinearReader::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into());
    match records.ok()?.next()? {
        Ok(mcap::records::Record::Header(h)) => Some(h),
        _ => None,
    }
}

/// Checks the data-section and summary-section CRCs that the footer and
/// the data-end record hold (0 means "not computed" in MCAP); true when the
/// data section's CRC was there and checked.
fn check_crcs(path: &Path, bytes: &[u8]) -> Result<bool, RecordError> {
    let footer_start = bytes.len() - mcap::MAGIC.len() - FOOTER_BODY - RECORD_PREFIX;
    if bytes[footer_start] != OP_FOOTER {
        return Err(RecordError::Corrupt {
            path: path.to_path_buf(),
            after_messages: 0,
            last_t_ns: 0,
            source: mcap::McapError::BadFooter,
        });
    }
    let body = &bytes[footer_start + RECORD_PREFIX..];
    let u64_at = |b: &[u8]| u64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8]));
    let summary_start = u64_at(&body[0..8]);
    let summary_crc = u32::from_le_bytes(body[16..20].try_into().unwrap_or([0; 4]));
    let data_end_stop = if summary_start == 0 {
        footer_start as u64
    } else {
        summary_start
    };
    let bad_index = || RecordError::Corrupt {
        path: path.to_path_buf(),
        after_messages: 0,
        last_t_ns: 0,
        source: mcap::McapError::BadIndex,
    };
    let data_end_stop = usize::try_from(data_end_stop).map_err(|_| bad_index())?;
    if data_end_stop > footer_start || data_end_stop < mcap::MAGIC.len() + RECORD_PREFIX + DATA_END_BODY {
        return Err(bad_index());
    }
    if summary_start != 0 && summary_crc != 0 {
        // The summary CRC covers the summary section and the footer up to
        // (not including) the CRC field itself.
        let covered = &bytes[data_end_stop..footer_start + RECORD_PREFIX + 16];
        let computed = crc32fast::hash(covered);
        if computed != summary_crc {
            return Err(RecordError::Crc {
                path: path.to_path_buf(),
                section: "summary section",
                stored: summary_crc,
                computed,
            });
        }
    }
    let data_end = data_end_stop - RECORD_PREFIX - DATA_END_BODY;
    let len_ok = bytes[data_end + 1..data_end + RECORD_PREFIX] == (DATA_END_BODY as u64).to_le_bytes();
    // Another writer may pad the data-end record; then its place is unknown
    // and only the chunk CRCs are checked.
    if bytes[data_end] == OP_DATA_END && len_ok {
        let at = data_end + RECORD_PREFIX;
        let stored = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap_or([0; 4]));
        let computed = crc32fast::hash(&bytes[..data_end]);
        if stored != 0 && stored != computed {
            return Err(RecordError::Crc {
                path: path.to_path_buf(),
                section: "data section",
                stored,
                computed,
            });
        }
        return Ok(stored != 0);
    }
    Ok(false)
}

fn from_mcap_summary(s: &mcap::Summary) -> Summary {
    let stats = s.stats.clone().unwrap_or_default();
    let mut channels: Vec<ChannelSummary> = s
        .channels
        .values()
        .map(|c| ChannelSummary {
            id: c.id,
            topic: c.topic.clone(),
            schema: c.schema.as_ref().map(|s| s.name.clone()),
            schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
            message_encoding: c.message_encoding.clone(),
            count: stats.channel_message_counts.get(&c.id).copied().unwrap_or(0),
        })
        .collect();
    channels.sort_by_key(|c| c.id);
    Summary {
        library: String::new(),
        profile: String::new(),
        channels,
        message_count: stats.message_count,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
    }
}

/// The summary computed by reading every message (for files without one).
fn scan_summary(path: &Path, bytes: &[u8], strict: bool) -> Result<Summary, RecordError> {
    let mut channels: BTreeMap<u16, ChannelSummary> = BTreeMap::new();
    let mut summary = Summary::default();
    let Some(stream) = stream(bytes, !strict) else {
        return Ok(summary);
    };
    let (mut start, mut end) = (u64::MAX, 0);
    for m in stream {
        let m = match m {
            Ok(m) => m,
            // A partial file ends in a broken record: what came before counts.
            Err(_) if !strict => break,
            Err(source) => {
                return Err(RecordError::Corrupt {
                    path: path.to_path_buf(),
                    after_messages: summary.message_count,
                    last_t_ns: end,
                    source,
                })
            }
        };
        let c = &m.channel;
        channels
            .entry(c.id)
            .or_insert_with(|| ChannelSummary {
                id: c.id,
                topic: c.topic.clone(),
                schema: c.schema.as_ref().map(|s| s.name.clone()),
                schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                count: 0,
            })
            .count += 1;
        summary.message_count += 1;
        start = start.min(m.log_time);
        end = end.max(m.log_time);
    }
    summary.channels = channels.into_values().collect();
    if summary.message_count > 0 {
        (summary.start_ns, summary.end_ns) = (start, end);
    }
    Ok(summary)
}

/// Decodes one message by its channel's encoding and schema name.
fn decode(m: &mcap::Message<'_>) -> Result<Message, String> {
    let topic = m.channel.topic.clone();
    let t_ns = m.log_time;
    let schema = m.channel.schema.as_ref().map(|s| s.name.as_str());
    let data: &[u8] = &m.data;
    match (m.channel.message_encoding.as_str(), schema) {
        ("protobuf", Some("foxglove.RawImage")) => {
            let img = RawImage::decode(data).map_err(|e| format!("foxglove.RawImage: {e}"))?;
            if img.encoding != "mono8" {
                return Err(format!("image encoding {:?}, only mono8 is read", img.encoding));
            }
            let (w, h) = (img.width as usize, img.height as usize);
            let step = img.step as usize;
            if step < w || img.data.len() < step.saturating_mul(h.saturating_sub(1)).saturating_add(w) {
                return Err(format!(
                    "{w}x{h} mono8 with step {step} needs more than {} bytes",
                    img.data.len()
                ));
            }
            // Rows padded to `step` are packed, so every frame is width * height.
            let data = if step == w {
                img.data[..w * h].to_vec()
            } else {
                img.data
                    .chunks(step)
                    .take(h)
                    .flat_map(|r| &r[..w])
                    .copied()
                    .collect()
            };
            Ok(Message::Frame(FrameMsg {
                topic,
                t_ns,
                width: img.width,
                height: img.height,
                data,
            }))
        }
        ("protobuf", Some("foxglove.ImageAnnotations")) => {
            let a = ImageAnnotations::decode(data).map_err(|e| format!("foxglove.ImageAnnotations: {e}"))?;
            let annotations = Annotations::from_fox(a)?;
            Ok(Message::Annotations(AnnotationsMsg {
                topic,
                t_ns,
                annotations,
            }))
        }
        ("protobuf", Some("foxglove.Log")) => {
            let l = FoxLog::decode(data).map_err(|e| format!("foxglove.Log: {e}"))?;
            let level = Level::from_fox(l.level).ok_or_else(|| format!("unknown log level {}", l.level))?;
            Ok(Message::Log(LogMsg {
                topic,
                t_ns,
                level,
                name: l.name,
                message: l.message,
            }))
        }
        ("json", schema) => {
            let value = serde_json::from_slice(data).map_err(|e| format!("JSON: {e}"))?;
            Ok(Message::Json(JsonMsg {
                topic,
                t_ns,
                schema: schema.map(str::to_owned),
                value,
            }))
        }
        (encoding, schema) => Ok(Message::Other(OtherMsg {
            topic,
            t_ns,
            schema: schema.map(str::to_owned),
            encoding: encoding.to_owned(),
            data: data.to_vec(),
        })),
    }
}
