//! Reading a log back: [`LogReader`] checks a log's structure and CRCs on
//! opening, then streams its messages from the file one chunk at a time,
//! decoding each into a [`Message`]; memory stays at about one chunk (one
//! frame) however long the log is.
//!
//! A file whose writer never finished (a crash, a run still going) has no
//! footer: [`LogReader::open`] refuses it and says how much of it is
//! readable; [`LogReader::open_partial`] reads what is there, up to the last
//! whole record.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::messages::{ImageAnnotations, Log as FoxLog, RawImage};
use prost::Message as _;

use crate::annotations::Annotations;
use crate::json::JsonMessage;
use crate::raw::{
    self, op, Fields, RawError, RawMessage, RawReader, Statistics, DATA_END_BODY, FOOTER_BODY, MAGIC, PREFIX,
};
use crate::writer::Level;
use crate::RecordError;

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
    /// The message's MCAP sequence: the camera's frame number for frames
    /// logged with [`crate::Recorder::frame_seq`].
    pub seq: u32,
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

/// A byte source a log is read from: a file, or bytes in memory.
pub(crate) trait Input: Read + Seek + Send {}
impl<T: Read + Seek + Send> Input for T {}

/// Where a [`LogReader`]'s bytes live.
#[derive(Clone)]
enum Source {
    /// A file, opened again for every pass.
    File,
    /// Bytes held in memory (tests, a log built in memory).
    Memory(Arc<[u8]>),
}

/// A checked log, ready to stream its messages.
pub struct LogReader {
    path: PathBuf,
    source: Source,
    /// The data section ends here (the file's length for a partial log).
    data_limit: u64,
    complete: bool,
    summary: Summary,
}

impl std::fmt::Debug for LogReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogReader")
            .field("path", &self.path)
            .field("in_memory", &matches!(self.source, Source::Memory(_)))
            .field("complete", &self.complete)
            .field("messages", &self.summary.message_count)
            .finish()
    }
}

impl LogReader {
    /// Checks the log at `path` (magic, footer, data and summary CRCs); a
    /// truncated or damaged file is an error that says where.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        Self::check(path.as_ref().to_path_buf(), Source::File, false)
    }

    /// Like [`LogReader::open`], but a file without footer (the writer never
    /// finished) is read up to its last whole record.
    pub fn open_partial(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        Self::check(path.as_ref().to_path_buf(), Source::File, true)
    }

    /// Checks a log held in memory; `name` names it in errors.
    pub fn from_bytes(name: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<Self, RecordError> {
        Self::check(name.into(), Source::Memory(bytes.into()), false)
    }

    /// Like [`LogReader::from_bytes`], accepting a file cut short.
    pub fn from_bytes_partial(name: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<Self, RecordError> {
        Self::check(name.into(), Source::Memory(bytes.into()), true)
    }

    fn check(path: PathBuf, source: Source, partial_ok: bool) -> Result<Self, RecordError> {
        let (mut input, len) = open_input(&path, &source)?;
        let (summary, complete, data_limit) = check(&path, &mut input, len, partial_ok)?;
        Ok(LogReader {
            path,
            source,
            data_limit,
            complete,
            summary,
        })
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
    /// decoded, streamed from the file; iteration ends after the first
    /// error. A partial log's messages end at its last whole record.
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            log: self,
            reader: None,
            started: false,
            index: 0,
            last_t_ns: 0,
        }
    }
}

/// Opens `source` and returns it with its length in bytes.
fn open_input(path: &Path, source: &Source) -> Result<(Box<dyn Input>, u64), RecordError> {
    let io = |source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    };
    match source {
        Source::File => {
            let f = File::open(path).map_err(io)?;
            let meta = f.metadata().map_err(io)?;
            if meta.is_dir() {
                return Err(io(std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "is a directory, not a log file",
                )));
            }
            Ok((Box::new(BufReader::with_capacity(1 << 18, f)), meta.len()))
        }
        Source::Memory(b) => Ok((Box::new(Cursor::new(b.clone())), b.len() as u64)),
    }
}

/// Iterator over the messages of a [`LogReader`].
pub struct Messages<'a> {
    log: &'a LogReader,
    reader: Option<RawReader<Box<dyn Input>>>,
    started: bool,
    index: u64,
    last_t_ns: u64,
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("path", &self.log.path)
            .field("index", &self.index)
            .finish()
    }
}

impl Messages<'_> {
    fn corrupt(&self, reason: String) -> RecordError {
        RecordError::Corrupt {
            path: self.log.path.clone(),
            after_messages: self.index,
            last_t_ns: self.last_t_ns,
            reason,
        }
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<Message, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if !self.started {
            self.started = true;
            match open_input(&self.log.path, &self.log.source) {
                Ok((input, _)) => self.reader = Some(RawReader::new(input, self.log.data_limit)),
                Err(e) => return Some(Err(e)),
            }
        }
        let reader = self.reader.as_mut()?;
        let raw = match reader.next() {
            Ok(raw::Next::Message(m)) => m,
            Ok(raw::Next::End | raw::Next::Pending) => {
                self.reader = None;
                return None;
            }
            // A partial log ends where its last whole record ends.
            Err(RawError::Cut { .. }) if !self.log.complete => {
                self.reader = None;
                return None;
            }
            Err(RawError::Io(source)) => {
                self.reader = None;
                return Some(Err(RecordError::Io {
                    path: self.log.path.clone(),
                    source,
                }));
            }
            Err(e) => {
                let e = self.corrupt(e.to_string());
                self.reader = None;
                return Some(Err(e));
            }
        };
        let index = self.index;
        self.index += 1;
        self.last_t_ns = raw.log_time;
        let decoded = decode(&raw).map_err(|reason| RecordError::Decode {
            path: self.log.path.clone(),
            topic: raw.channel.topic.clone(),
            index,
            t_ns: raw.log_time,
            reason,
        });
        if decoded.is_err() {
            self.reader = None;
        }
        Some(decoded)
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn check_start(path: &Path, input: &mut dyn Input, len: u64) -> Result<(), RecordError> {
    let mut head = [0u8; 8];
    let n = len.min(8) as usize;
    input.seek(SeekFrom::Start(0)).map_err(io_err(path))?;
    input.read_exact(&mut head[..n]).map_err(io_err(path))?;
    if n == 8 && &head == MAGIC {
        return Ok(());
    }
    let reason = if len == 0 {
        "the file is empty".to_owned()
    } else if n < 8 {
        format!("only {len} bytes")
    } else {
        "it does not start with the MCAP magic bytes".to_owned()
    };
    Err(RecordError::NotMcap {
        path: path.to_path_buf(),
        reason,
    })
}

/// The footer's summary start and summary CRC, and where the footer
/// record starts; `None` when the file does not end in footer and magic.
pub(crate) fn footer(
    path: &Path,
    input: &mut dyn Input,
    len: u64,
) -> Result<Option<(u64, u32, u64)>, RecordError> {
    let tail = PREFIX + FOOTER_BODY + MAGIC.len() as u64;
    if len < MAGIC.len() as u64 + tail {
        return Ok(None);
    }
    let footer_at = len - tail;
    let mut b = [0u8; (PREFIX + FOOTER_BODY) as usize + 8];
    input.seek(SeekFrom::Start(footer_at)).map_err(io_err(path))?;
    input.read_exact(&mut b).map_err(io_err(path))?;
    if &b[b.len() - 8..] != MAGIC || b[0] != op::FOOTER {
        return Ok(None);
    }
    let mut f = Fields::new(&b[1..PREFIX as usize + FOOTER_BODY as usize], "footer");
    let parse = (|| -> Result<(u64, u64, u32), String> {
        let body_len = f.u64("length")?;
        if body_len != FOOTER_BODY {
            return Err(format!(
                "footer record of {body_len} bytes, MCAP's is {FOOTER_BODY}"
            ));
        }
        let summary_start = f.u64("summary_start")?;
        f.u64("summary_offset_start")?;
        Ok((body_len, summary_start, f.u32("summary_crc")?))
    })();
    match parse {
        Ok((_, summary_start, crc)) => Ok(Some((summary_start, crc, footer_at))),
        Err(_) => Ok(None),
    }
}

/// CRC-32 of bytes `start..end` of `input`, read in blocks.
fn crc_of(path: &Path, input: &mut dyn Input, start: u64, end: u64) -> Result<u32, RecordError> {
    input.seek(SeekFrom::Start(start)).map_err(io_err(path))?;
    let mut h = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut left = end.saturating_sub(start);
    while left > 0 {
        let k = left.min(buf.len() as u64) as usize;
        input.read_exact(&mut buf[..k]).map_err(io_err(path))?;
        h.update(&buf[..k]);
        left -= k as u64;
    }
    Ok(h.finalize())
}

/// Checks a whole file; returns its summary, whether it is complete, and
/// where its data section ends.
fn check(
    path: &Path,
    input: &mut dyn Input,
    len: u64,
    partial_ok: bool,
) -> Result<(Summary, bool, u64), RecordError> {
    check_start(path, input, len)?;
    let Some((summary_start, summary_crc, footer_at)) = footer(path, input, len)? else {
        let scan = scan(path, input, len, false)?;
        if partial_ok {
            return Ok((scan.summary, false, len));
        }
        return Err(RecordError::Truncated {
            path: path.to_path_buf(),
            len,
            readable: scan.summary.message_count,
            last_t_ns: scan.last_t_ns,
            reason: scan.stop,
        });
    };
    let corrupt = |reason: String| RecordError::Corrupt {
        path: path.to_path_buf(),
        after_messages: 0,
        last_t_ns: 0,
        reason,
    };
    let data_end_stop = if summary_start == 0 {
        footer_at
    } else {
        summary_start
    };
    if data_end_stop > footer_at || data_end_stop < MAGIC.len() as u64 + PREFIX + DATA_END_BODY {
        return Err(corrupt(format!(
            "the footer puts the summary at byte {summary_start}, outside the file's {len} bytes"
        )));
    }
    let mut stats = None;
    let mut channels = Vec::new();
    if summary_start != 0 {
        if summary_crc != 0 {
            // The summary CRC covers the summary section and the footer up to
            // (not including) the CRC field itself.
            let computed = crc_of(path, input, summary_start, footer_at + PREFIX + 16)?;
            if computed != summary_crc {
                return Err(RecordError::Crc {
                    path: path.to_path_buf(),
                    section: "summary section",
                    stored: summary_crc,
                    computed,
                });
            }
        }
        let s = read_summary(path, input, summary_start, footer_at)?;
        stats = s.stats;
        channels = s.channels;
    }
    let data_crc_checked = check_data_crc(path, input, data_end_stop)?;
    let mut summary = match stats {
        Some(st) if data_crc_checked => from_statistics(&st, &channels),
        // No data CRC (allowed by MCAP) or no statistics: read every chunk,
        // checking its CRC, so that an opened log is known to be intact
        // before any message of a damaged chunk is handed out.
        _ => {
            let scan = scan(path, input, data_end_stop, true)?;
            scan.summary
        }
    };
    (summary.library, summary.profile) = header_strings(input, len);
    Ok((summary, true, data_end_stop))
}

/// Checks the data-section CRC of the data-end record just before
/// `data_end_stop` (0 means "not computed" in MCAP); true when it was there
/// and checked. Another writer may pad the data-end record; then its place
/// is unknown and only the chunk CRCs are checked.
fn check_data_crc(path: &Path, input: &mut dyn Input, data_end_stop: u64) -> Result<bool, RecordError> {
    let data_end = data_end_stop - PREFIX - DATA_END_BODY;
    let mut b = [0u8; (PREFIX + DATA_END_BODY) as usize];
    input.seek(SeekFrom::Start(data_end)).map_err(io_err(path))?;
    input.read_exact(&mut b).map_err(io_err(path))?;
    let len_ok = b[1..PREFIX as usize] == DATA_END_BODY.to_le_bytes();
    if b[0] != op::DATA_END || !len_ok {
        return Ok(false);
    }
    let mut stored = [0u8; 4];
    stored.copy_from_slice(&b[PREFIX as usize..]);
    let stored = u32::from_le_bytes(stored);
    if stored == 0 {
        return Ok(false);
    }
    let computed = crc_of(path, input, 0, data_end)?;
    if stored != computed {
        return Err(RecordError::Crc {
            path: path.to_path_buf(),
            section: "data section",
            stored,
            computed,
        });
    }
    Ok(true)
}

/// What the summary section holds that the reader uses.
pub(crate) struct SummaryRecords {
    pub stats: Option<Statistics>,
    pub channels: Vec<Arc<raw::Channel>>,
}

/// Reads the records of the summary section `start..end`, each length
/// checked against the section before it is read.
pub(crate) fn read_summary(
    path: &Path,
    input: &mut dyn Input,
    start: u64,
    end: u64,
) -> Result<SummaryRecords, RecordError> {
    let corrupt = |at: u64, reason: String| RecordError::Corrupt {
        path: path.to_path_buf(),
        after_messages: 0,
        last_t_ns: 0,
        reason: format!("summary section, at byte {at}: {reason}"),
    };
    input.seek(SeekFrom::Start(start)).map_err(io_err(path))?;
    let mut schemas = std::collections::HashMap::new();
    let mut out = SummaryRecords {
        stats: None,
        channels: Vec::new(),
    };
    let mut pos = start;
    let mut body = Vec::new();
    while pos < end {
        let mut p = [0u8; PREFIX as usize];
        if end - pos < PREFIX {
            return Err(corrupt(pos, "a record prefix runs into the footer".into()));
        }
        input.read_exact(&mut p).map_err(io_err(path))?;
        let mut l = [0u8; 8];
        l.copy_from_slice(&p[1..]);
        let n = u64::from_le_bytes(l);
        let room = end - pos - PREFIX;
        if n > room || n > raw::MAX_RECORD_BYTES {
            return Err(corrupt(
                pos,
                format!("a record claims {n} bytes, only {room} remain in the section"),
            ));
        }
        match p[0] {
            op::SCHEMA | op::CHANNEL | op::STATISTICS => {
                body.clear();
                body.resize(n as usize, 0);
                input.read_exact(&mut body).map_err(io_err(path))?;
                match p[0] {
                    op::SCHEMA => {
                        let s = raw::Schema::parse(&body).map_err(|r| corrupt(pos, r))?;
                        schemas.insert(s.id, Arc::new(s));
                    }
                    op::CHANNEL => {
                        let c = raw::Channel::parse(&body, &schemas).map_err(|r| corrupt(pos, r))?;
                        out.channels.push(Arc::new(c));
                    }
                    _ => out.stats = Some(Statistics::parse(&body).map_err(|r| corrupt(pos, r))?),
                }
            }
            _ => {
                input.seek(SeekFrom::Current(n as i64)).map_err(io_err(path))?;
            }
        }
        pos += PREFIX + n;
    }
    Ok(out)
}

fn channel_summary(c: &raw::Channel) -> ChannelSummary {
    ChannelSummary {
        id: c.id,
        topic: c.topic.clone(),
        schema: c.schema.as_ref().map(|s| s.name.clone()),
        schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
        message_encoding: c.message_encoding.clone(),
        count: 0,
    }
}

fn from_statistics(st: &Statistics, channels: &[Arc<raw::Channel>]) -> Summary {
    let mut channels: Vec<ChannelSummary> = channels
        .iter()
        .map(|c| ChannelSummary {
            count: st.channel_message_counts.get(&c.id).copied().unwrap_or(0),
            ..channel_summary(c)
        })
        .collect();
    channels.sort_by_key(|c| c.id);
    channels.dedup_by_key(|c| c.id);
    Summary {
        library: String::new(),
        profile: String::new(),
        channels,
        message_count: st.message_count,
        start_ns: st.message_start_time,
        end_ns: st.message_end_time,
    }
}

/// The library and profile strings of the MCAP header (empty if unreadable).
fn header_strings(input: &mut dyn Input, len: u64) -> (String, String) {
    if input.seek(SeekFrom::Start(0)).is_err() {
        return Default::default();
    }
    let mut r = RawReader::new(input, len);
    // The header is the first record; an unreadable one leaves the strings empty.
    let _ = r.begin();
    r.header()
        .map(|(profile, library)| (library.clone(), profile.clone()))
        .unwrap_or_default()
}

/// What a scan of the data section found.
struct Scan {
    summary: Summary,
    last_t_ns: u64,
    /// Why the scan stopped (partial files).
    stop: String,
}

/// The summary computed by reading every message of the first `limit` bytes.
/// `strict`: the file is complete, so any damage or cut is an error;
/// otherwise the scan stops at the first broken record and says why.
fn scan(path: &Path, input: &mut dyn Input, limit: u64, strict: bool) -> Result<Scan, RecordError> {
    input.seek(SeekFrom::Start(0)).map_err(io_err(path))?;
    let mut r = RawReader::new(input, limit);
    let mut channels: BTreeMap<u16, ChannelSummary> = BTreeMap::new();
    let mut summary = Summary::default();
    let (mut start, mut end, mut last) = (u64::MAX, 0, 0);
    let stop = loop {
        match r.next() {
            Ok(raw::Next::Message(m)) => {
                channels
                    .entry(m.channel.id)
                    .or_insert_with(|| channel_summary(&m.channel))
                    .count += 1;
                summary.message_count += 1;
                start = start.min(m.log_time);
                end = end.max(m.log_time);
                last = m.log_time;
            }
            Ok(_) => break "the data section ends where the summary should start".to_owned(),
            Err(RawError::Io(source)) => {
                return Err(RecordError::Io {
                    path: path.to_path_buf(),
                    source,
                })
            }
            Err(e) if strict => {
                return Err(RecordError::Corrupt {
                    path: path.to_path_buf(),
                    after_messages: summary.message_count,
                    last_t_ns: last,
                    reason: e.to_string(),
                })
            }
            Err(e) => break e.to_string(),
        }
    };
    summary.channels = channels.into_values().collect();
    if summary.message_count > 0 {
        (summary.start_ns, summary.end_ns) = (start, end);
    }
    if let Some((profile, library)) = r.header() {
        (summary.library, summary.profile) = (library.clone(), profile.clone());
    }
    Ok(Scan {
        summary,
        last_t_ns: last,
        stop,
    })
}

/// Decodes one message by its channel's encoding and schema name.
pub(crate) fn decode(m: &RawMessage<'_>) -> Result<Message, String> {
    let topic = m.channel.topic.clone();
    let t_ns = m.log_time;
    let schema = m.channel.schema.as_ref().map(|s| s.name.as_str());
    let data: &[u8] = m.data;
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
                seq: m.sequence,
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
