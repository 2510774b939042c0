//! The MCAP records this crate reads, parsed by hand from the MCAP
//! specification, and [`RawReader`], which streams a file one record (and
//! one chunk) at a time so that memory stays at about one chunk whatever the
//! file's length.
//!
//! Every length is checked before anything is allocated: a record may claim
//! no more bytes than remain in the input, a field no more than remain in its
//! record, and a chunk no more than [`MAX_RECORD_BYTES`] once uncompressed.
//! Buffers grow with `try_reserve`, so a claim that passes these checks but
//! still cannot be met is an error, not an abort.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::sync::Arc;

/// The eight bytes at both ends of an MCAP file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode (1 byte) and body length (u64) before every record.
pub(crate) const PREFIX: u64 = 9;
/// The footer's body: summary start, summary-offset start, summary CRC.
pub(crate) const FOOTER_BODY: u64 = 20;
/// The data-end record's body: the data section's CRC.
pub(crate) const DATA_END_BODY: u64 = 4;

/// The largest record (a chunk's compressed records included) and the
/// largest uncompressed chunk the reader accepts. Our writer's chunks hold
/// at most one frame beyond the chunk size; an 8192x8192 mono8 frame is
/// 64 MiB, so 256 MiB leaves room for other writers without letting a
/// corrupt length claim gigabytes.
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Record opcodes (MCAP specification).
pub(crate) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const STATISTICS: u8 = 0x0B;
    pub const DATA_END: u8 = 0x0F;
}

fn op_name(op: u8) -> String {
    let name = match op {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0A => "attachment index",
        op::STATISTICS => "statistics",
        0x0C => "metadata",
        0x0D => "metadata index",
        0x0E => "summary offset",
        op::DATA_END => "data end",
        _ => return format!("record 0x{op:02x}"),
    };
    name.to_owned()
}

/// The fields of one record body, read front to back with bounds checks.
pub(crate) struct Fields<'a> {
    b: &'a [u8],
    at: usize,
    what: &'static str,
}

impl<'a> Fields<'a> {
    /// The fields of `b`, the body of a `what` record (named in errors).
    pub(crate) fn new(b: &'a [u8], what: &'static str) -> Self {
        Fields { b, at: 0, what }
    }

    fn take(&mut self, n: u64, field: &str) -> Result<&'a [u8], String> {
        let left = self.b.len() - self.at;
        match usize::try_from(n) {
            Ok(n) if n <= left => {
                let s = &self.b[self.at..self.at + n];
                self.at += n;
                Ok(s)
            }
            _ => Err(format!(
                "{} record: {field} claims {n} bytes but only {left} remain in the record",
                self.what
            )),
        }
    }

    fn array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], String> {
        let s = self.take(N as u64, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u16(&mut self, field: &str) -> Result<u16, String> {
        self.array(field).map(u16::from_le_bytes)
    }

    pub(crate) fn u32(&mut self, field: &str) -> Result<u32, String> {
        self.array(field).map(u32::from_le_bytes)
    }

    pub(crate) fn u64(&mut self, field: &str) -> Result<u64, String> {
        self.array(field).map(u64::from_le_bytes)
    }

    /// A string with its u32 length prefix.
    pub(crate) fn string(&mut self, field: &str) -> Result<&'a str, String> {
        let n = self.u32(field)?;
        let s = self.take(u64::from(n), field)?;
        std::str::from_utf8(s).map_err(|_| format!("{} record: {field} is not UTF-8", self.what))
    }

    /// Bytes with a u32 length prefix.
    pub(crate) fn bytes32(&mut self, field: &str) -> Result<&'a [u8], String> {
        let n = self.u32(field)?;
        self.take(u64::from(n), field)
    }

    /// Bytes with a u64 length prefix.
    pub(crate) fn bytes64(&mut self, field: &str) -> Result<&'a [u8], String> {
        let n = self.u64(field)?;
        self.take(n, field)
    }
}

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Schema {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

impl Schema {
    pub(crate) fn parse(body: &[u8]) -> Result<Self, String> {
        let mut f = Fields::new(body, "schema");
        let id = f.u16("id")?;
        let name = f.string("name")?.to_owned();
        let encoding = f.string("encoding")?.to_owned();
        let data = f.bytes32("data")?.to_vec();
        if id == 0 {
            return Err(format!(
                "schema {name:?} has id 0, which MCAP reserves for \"no schema\""
            ));
        }
        Ok(Schema {
            id,
            name,
            encoding,
            data,
        })
    }
}

/// A channel record, with its schema resolved (`None`: schemaless).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Channel {
    pub id: u16,
    pub schema: Option<Arc<Schema>>,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

impl Channel {
    /// Parses a channel whose schema must be one of `schemas` (or 0).
    pub(crate) fn parse(body: &[u8], schemas: &HashMap<u16, Arc<Schema>>) -> Result<Self, String> {
        let mut f = Fields::new(body, "channel");
        let id = f.u16("id")?;
        let schema_id = f.u16("schema_id")?;
        let topic = f.string("topic")?.to_owned();
        let message_encoding = f.string("message_encoding")?.to_owned();
        let map = f.bytes32("metadata")?;
        let mut m = Fields::new(map, "channel");
        let mut metadata = BTreeMap::new();
        while m.at < map.len() {
            let k = m.string("metadata key")?.to_owned();
            let v = m.string("metadata value")?.to_owned();
            metadata.insert(k, v);
        }
        let schema = match schema_id {
            0 => None,
            s => Some(schemas.get(&s).cloned().ok_or_else(|| {
                format!("channel {id} ({topic}) names schema {s}, which is not defined before it")
            })?),
        };
        Ok(Channel {
            id,
            schema,
            topic,
            message_encoding,
            metadata,
        })
    }
}

/// The statistics record of a summary section (only what the reader uses).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Statistics {
    pub message_count: u64,
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

impl Statistics {
    pub(crate) fn parse(body: &[u8]) -> Result<Self, String> {
        let mut f = Fields::new(body, "statistics");
        let message_count = f.u64("message_count")?;
        f.u16("schema_count")?;
        for field in [
            "channel_count",
            "attachment_count",
            "metadata_count",
            "chunk_count",
        ] {
            f.u32(field)?;
        }
        let message_start_time = f.u64("message_start_time")?;
        let message_end_time = f.u64("message_end_time")?;
        let map = f.bytes32("channel_message_counts")?;
        let mut m = Fields::new(map, "statistics");
        let mut channel_message_counts = BTreeMap::new();
        while m.at < map.len() {
            let id = m.u16("channel id")?;
            let n = m.u64("message count")?;
            channel_message_counts.insert(id, n);
        }
        Ok(Statistics {
            message_count,
            message_start_time,
            message_end_time,
            channel_message_counts,
        })
    }
}

/// The header record: profile and library strings.
pub(crate) fn parse_header(body: &[u8]) -> Result<(String, String), String> {
    let mut f = Fields::new(body, "header");
    let profile = f.string("profile")?.to_owned();
    let library = f.string("library")?.to_owned();
    Ok((profile, library))
}

/// One message as stored: its channel, header fields and bytes.
#[derive(Debug)]
pub(crate) struct RawMessage<'a> {
    pub channel: Arc<Channel>,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

/// What [`RawReader::next`] found.
#[derive(Debug)]
pub(crate) enum Next<'a> {
    /// The next message.
    Message(RawMessage<'a>),
    /// The data section ended (a data-end or footer record).
    End,
    /// The input has no more bytes yet (only for a growing input).
    Pending,
}

/// Why [`RawReader::next`] could not go on.
#[derive(Debug)]
pub(crate) enum RawError {
    /// The input ends inside a record or where a record should start.
    Cut {
        /// Byte offset where the missing part starts.
        at: u64,
        /// What is missing.
        reason: String,
    },
    /// A record is malformed, a chunk does not decompress or fails its CRC.
    Corrupt {
        /// Byte offset of the record.
        at: u64,
        /// What is wrong.
        reason: String,
    },
    /// The input could not be read.
    Io(std::io::Error),
}

impl std::fmt::Display for RawError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RawError::Cut { at, reason } => write!(f, "cut at byte {at}: {reason}"),
            RawError::Corrupt { at, reason } => write!(f, "at byte {at}: {reason}"),
            RawError::Io(e) => write!(f, "{e}"),
        }
    }
}

/// Grows `buf` to exactly `n` bytes of zeros, refusing rather than aborting
/// when the memory is not there.
fn resize(buf: &mut Vec<u8>, n: u64, at: u64) -> Result<(), RawError> {
    let n = usize::try_from(n).map_err(|_| RawError::Corrupt {
        at,
        reason: format!("{n} bytes do not fit in memory"),
    })?;
    buf.clear();
    buf.try_reserve_exact(n).map_err(|_| RawError::Corrupt {
        at,
        reason: format!("cannot allocate {n} bytes"),
    })?;
    buf.resize(n, 0);
    Ok(())
}

/// Counts kept while reading, for `recover` and the error messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Counts {
    /// Chunks read whole and intact.
    pub chunks: u64,
    /// Chunks skipped for a bad CRC or compression ([`RawReader::lenient`]).
    pub dropped_chunks: u64,
    /// Messages skipped because their channel was never defined ([`RawReader::lenient`]).
    pub orphans: u64,
}

/// Where [`RawReader`] stands inside the current chunk.
#[derive(Debug, Default)]
struct ChunkPos {
    /// Offset of the chunk record in the input, for errors.
    at: u64,
    /// Next record inside the decompressed records.
    next: usize,
    /// Whether a chunk is being read.
    open: bool,
}

/// Streams the records of an MCAP input: schemas and channels are kept,
/// messages handed out one by one, chunks decompressed one at a time.
pub(crate) struct RawReader<R> {
    r: R,
    /// Bytes consumed from the start of the input.
    pos: u64,
    /// Bytes the input holds (or holds so far, when growing).
    limit: u64,
    /// More bytes may be appended (a log being written).
    growing: bool,
    /// Skip damaged chunks and messages of unknown channels instead of failing.
    lenient: bool,
    started: bool,
    done: bool,
    header: Option<(String, String)>,
    body: Vec<u8>,
    chunk: Vec<u8>,
    chunk_pos: ChunkPos,
    schemas: HashMap<u16, Arc<Schema>>,
    channels: HashMap<u16, Arc<Channel>>,
    counts: Counts,
}

impl<R> std::fmt::Debug for RawReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawReader")
            .field("pos", &self.pos)
            .field("limit", &self.limit)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl<R: Read> RawReader<R> {
    /// A reader of the first `limit` bytes of `r`, which starts at the
    /// file's beginning (the magic).
    pub(crate) fn new(r: R, limit: u64) -> Self {
        RawReader {
            r,
            pos: 0,
            limit,
            growing: false,
            lenient: false,
            started: false,
            done: false,
            header: None,
            body: Vec::new(),
            chunk: Vec::new(),
            chunk_pos: ChunkPos::default(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: Counts::default(),
        }
    }

    /// A reader of an input that is still being written: when it runs out
    /// of bytes between records it answers [`Next::Pending`]; call
    /// [`RawReader::grow`] as bytes arrive.
    pub(crate) fn growing(r: R) -> Self {
        RawReader {
            growing: true,
            ..Self::new(r, 0)
        }
    }

    /// Skips damaged chunks and messages of unknown channels, counting them.
    pub(crate) fn lenient(mut self) -> Self {
        self.lenient = true;
        self
    }

    /// Knows these channels (and their schemas) before reading, as a
    /// complete file's summary repeats them: a message whose channel was
    /// defined in a damaged chunk is then still readable.
    pub(crate) fn know(&mut self, channels: &[Arc<Channel>]) {
        for c in channels {
            if let Some(s) = &c.schema {
                self.schemas.entry(s.id).or_insert_with(|| s.clone());
            }
            self.channels.entry(c.id).or_insert_with(|| c.clone());
        }
    }

    /// `n` more bytes are available (growing inputs).
    pub(crate) fn grow(&mut self, n: u64) {
        self.limit = self.limit.saturating_add(n);
    }

    /// The header's (profile, library), once read.
    pub(crate) fn header(&self) -> Option<&(String, String)> {
        self.header.as_ref()
    }

    /// What was read and skipped so far.
    pub(crate) fn counts(&self) -> Counts {
        self.counts
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), RawError> {
        self.r.read_exact(buf).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => RawError::Cut {
                at: self.pos,
                reason: "the input ended before its stated length".into(),
            },
            _ => RawError::Io(e),
        })?;
        self.pos += buf.len() as u64;
        Ok(())
    }

    fn skip(&mut self, mut n: u64) -> Result<(), RawError> {
        let mut scratch = [0u8; 8192];
        while n > 0 {
            let k = n.min(scratch.len() as u64) as usize;
            self.read_exact(&mut scratch[..k])?;
            n -= k as u64;
        }
        Ok(())
    }

    /// Reads `n` bytes into `self.body` (taken out and put back by the caller).
    fn read_body(&mut self, buf: &mut Vec<u8>, n: u64) -> Result<(), RawError> {
        resize(buf, n, self.pos)?;
        self.read_exact(buf)
    }

    fn corrupt(&self, at: u64, reason: String) -> RawError {
        RawError::Corrupt { at, reason }
    }

    fn start(&mut self) -> Result<(), RawError> {
        if self.limit < MAGIC.len() as u64 {
            return Err(RawError::Cut {
                at: 0,
                reason: "the input is shorter than the MCAP magic".into(),
            });
        }
        let mut magic = [0u8; 8];
        self.read_exact(&mut magic)?;
        if &magic != MAGIC {
            return Err(self.corrupt(0, "the input does not start with the MCAP magic".into()));
        }
        self.started = true;
        Ok(())
    }

    /// The next top-level record's opcode and length, with the length checked.
    fn prefix(&mut self) -> Result<Option<(u8, u64, u64)>, RawError> {
        let at = self.pos;
        let left = self.limit.saturating_sub(at);
        if left == 0 {
            if self.growing {
                return Ok(None);
            }
            return Err(RawError::Cut {
                at,
                reason: "the input ends where a record should start".into(),
            });
        }
        if left < PREFIX {
            return Err(RawError::Cut {
                at,
                reason: format!("a record's opcode and length are cut after {left} bytes"),
            });
        }
        let mut p = [0u8; PREFIX as usize];
        self.read_exact(&mut p)?;
        let op = p[0];
        let mut len = [0u8; 8];
        len.copy_from_slice(&p[1..]);
        let len = u64::from_le_bytes(len);
        let left = self.limit - self.pos;
        if len > left {
            return Err(RawError::Cut {
                at,
                reason: format!(
                    "{} record claims {len} bytes, only {left} remain in the input",
                    op_name(op)
                ),
            });
        }
        if len > MAX_RECORD_BYTES {
            return Err(self.corrupt(
                at,
                format!(
                    "{} record claims {len} bytes, more than the reader's limit of {MAX_RECORD_BYTES}",
                    op_name(op)
                ),
            ));
        }
        Ok(Some((op, len, at)))
    }

    /// Reads the magic and the header record, if not read yet.
    pub(crate) fn begin(&mut self) -> Result<(), RawError> {
        if !self.started {
            self.start()?;
        }
        if self.header.is_none() {
            let Some((op, len, at)) = self.prefix()? else {
                return Ok(());
            };
            if op != op::HEADER {
                return Err(self.corrupt(
                    at,
                    format!("the first record is a {}, not the header", op_name(op)),
                ));
            }
            let mut body = std::mem::take(&mut self.body);
            self.read_body(&mut body, len)?;
            let h = parse_header(&body).map_err(|r| self.corrupt(at, r));
            self.body = body;
            self.header = Some(h?);
        }
        Ok(())
    }

    /// The next message, the end of the data section, or (growing inputs) pending.
    pub(crate) fn next(&mut self) -> Result<Next<'_>, RawError> {
        loop {
            if self.done {
                return Ok(Next::End);
            }
            if self.chunk_pos.open {
                if let Some(range) = self.next_in_chunk()? {
                    return Ok(self.message_at(range));
                }
                continue;
            }
            if !self.started {
                if self.growing && self.limit < MAGIC.len() as u64 {
                    return Ok(Next::Pending);
                }
                self.start()?;
            }
            let Some((op, len, at)) = self.prefix()? else {
                return Ok(Next::Pending);
            };
            if self.header.is_none() && op != op::HEADER {
                return Err(self.corrupt(
                    at,
                    format!("the first record is a {}, not the header", op_name(op)),
                ));
            }
            match op {
                op::HEADER if self.header.is_none() => {
                    let mut body = std::mem::take(&mut self.body);
                    self.read_body(&mut body, len)?;
                    let h = parse_header(&body).map_err(|r| self.corrupt(at, r));
                    self.body = body;
                    self.header = Some(h?);
                }
                op::HEADER => return Err(self.corrupt(at, "a second header record".into())),
                op::SCHEMA | op::CHANNEL => {
                    let mut body = std::mem::take(&mut self.body);
                    self.read_body(&mut body, len)?;
                    let r = self.define(op, &body).map_err(|r| self.corrupt(at, r));
                    self.body = body;
                    r?;
                }
                op::MESSAGE => {
                    let mut body = std::mem::take(&mut self.body);
                    self.read_body(&mut body, len)?;
                    self.body = body;
                    let (id, sequence, log_time, publish_time, data) =
                        self.message_header(&self.body).map_err(|r| self.corrupt(at, r))?;
                    if let Some(channel) = self.channel_of(id, at)? {
                        return Ok(Next::Message(RawMessage {
                            channel,
                            sequence,
                            log_time,
                            publish_time,
                            data: &self.body[data..],
                        }));
                    }
                }
                op::CHUNK => self.open_chunk(len, at)?,
                op::DATA_END | op::FOOTER => {
                    self.skip(len)?;
                    self.done = true;
                    return Ok(Next::End);
                }
                _ => self.skip(len)?,
            }
        }
    }

    /// Registers a schema or channel record.
    fn define(&mut self, op: u8, body: &[u8]) -> Result<(), String> {
        if op == op::SCHEMA {
            let s = Schema::parse(body)?;
            self.schemas.insert(s.id, Arc::new(s));
        } else {
            let c = Channel::parse(body, &self.schemas)?;
            self.channels.insert(c.id, Arc::new(c));
        }
        Ok(())
    }

    /// The header fields of the message record `b` and where its data starts.
    fn message_header(&self, b: &[u8]) -> Result<(u16, u32, u64, u64, usize), String> {
        let mut f = Fields::new(b, "message");
        let channel = f.u16("channel_id")?;
        let sequence = f.u32("sequence")?;
        let log_time = f.u64("log_time")?;
        let publish_time = f.u64("publish_time")?;
        Ok((channel, sequence, log_time, publish_time, f.at))
    }

    fn channel_of(&mut self, id: u16, at: u64) -> Result<Option<Arc<Channel>>, RawError> {
        match self.channels.get(&id) {
            Some(c) => Ok(Some(c.clone())),
            None if self.lenient => {
                self.counts.orphans += 1;
                Ok(None)
            }
            None => Err(self.corrupt(
                at,
                format!("a message on channel {id}, which is not defined before it"),
            )),
        }
    }

    fn message_at(&self, (channel, sequence, log_time, publish_time, start, end): InChunk) -> Next<'_> {
        Next::Message(RawMessage {
            channel,
            sequence,
            log_time,
            publish_time,
            data: &self.chunk[start..end],
        })
    }

    /// Reads a chunk record of `len` bytes at `at` and decompresses its records.
    fn open_chunk(&mut self, len: u64, at: u64) -> Result<(), RawError> {
        let mut body = std::mem::take(&mut self.body);
        self.read_body(&mut body, len)?;
        let mut chunk = std::mem::take(&mut self.chunk);
        let r = self.decompress(&body, &mut chunk);
        self.body = body;
        self.chunk = chunk;
        match r {
            Ok(()) => {
                self.counts.chunks += 1;
                self.chunk_pos = ChunkPos {
                    at,
                    next: 0,
                    open: true,
                };
                Ok(())
            }
            Err(reason) if self.lenient => {
                let _ = reason;
                self.counts.dropped_chunks += 1;
                Ok(())
            }
            Err(reason) => Err(self.corrupt(at, reason)),
        }
    }

    /// The chunk record `body`'s records, decompressed into `out` and checked.
    fn decompress(&self, body: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
        let mut f = Fields::new(body, "chunk");
        f.u64("message_start_time")?;
        f.u64("message_end_time")?;
        let size = f.u64("uncompressed_size")?;
        let crc = f.u32("uncompressed_crc")?;
        let compression = f.string("compression")?;
        let records = f.bytes64("records")?;
        if size > MAX_RECORD_BYTES {
            return Err(format!(
                "chunk claims {size} bytes uncompressed, more than the reader's limit of {MAX_RECORD_BYTES}"
            ));
        }
        match compression {
            "" => {
                if records.len() as u64 != size {
                    return Err(format!(
                        "uncompressed chunk holds {} bytes, its header says {size}",
                        records.len()
                    ));
                }
                out.clear();
                out.try_reserve_exact(records.len())
                    .map_err(|_| format!("cannot allocate {size} bytes"))?;
                out.extend_from_slice(records);
            }
            "zstd" => {
                // Decompressed as a stream into a buffer that grows with what
                // the frame really holds, never to the size the header claims:
                // a damaged header cannot make the reader allocate gigabytes.
                let mut d =
                    zstd::stream::read::Decoder::with_buffer(records).map_err(|e| format!("zstd: {e}"))?;
                out.clear();
                let got = (&mut d)
                    .take(size.saturating_add(1))
                    .read_to_end(out)
                    .map_err(|e| format!("zstd chunk does not decompress: {e}"))?;
                if got as u64 > size {
                    return Err(format!(
                        "zstd chunk decompresses to more than the {size} bytes its header says"
                    ));
                }
                if (got as u64) < size {
                    return Err(format!(
                        "zstd chunk decompresses to {got} bytes, its header says {size}"
                    ));
                }
            }
            other => {
                return Err(format!(
                    "chunk compression {other:?} is not supported (only zstd or none)"
                ))
            }
        }
        if crc != 0 {
            let computed = crc32fast::hash(out);
            if computed != crc {
                return Err(format!(
                    "chunk CRC mismatch (stored {crc:08x}, computed {computed:08x}): the chunk is damaged"
                ));
            }
        }
        Ok(())
    }

    /// The next message inside the open chunk, registering schemas and
    /// channels on the way; `None` when the chunk is done.
    fn next_in_chunk(&mut self) -> Result<Option<InChunk>, RawError> {
        loop {
            let start = self.chunk_pos.next;
            let left = self.chunk.len() - start;
            if left == 0 {
                self.chunk_pos.open = false;
                return Ok(None);
            }
            let at = self.chunk_pos.at;
            let bad = |reason: String| RawError::Corrupt {
                at,
                reason: format!("inside the chunk, at record byte {start}: {reason}"),
            };
            if (left as u64) < PREFIX {
                return Err(bad(format!("a record prefix is cut after {left} bytes")));
            }
            let op = self.chunk[start];
            let mut len = [0u8; 8];
            len.copy_from_slice(&self.chunk[start + 1..start + PREFIX as usize]);
            let len = u64::from_le_bytes(len);
            let body_start = start + PREFIX as usize;
            let room = (self.chunk.len() - body_start) as u64;
            if len > room {
                return Err(bad(format!(
                    "{} record claims {len} bytes, only {room} remain in the chunk",
                    op_name(op)
                )));
            }
            let end = body_start + len as usize;
            self.chunk_pos.next = end;
            match op {
                op::SCHEMA | op::CHANNEL => {
                    let chunk = std::mem::take(&mut self.chunk);
                    let r = self.define(op, &chunk[body_start..end]);
                    self.chunk = chunk;
                    r.map_err(bad)?;
                }
                op::MESSAGE => {
                    let (id, sequence, log_time, publish_time, data) =
                        self.message_header(&self.chunk[body_start..end]).map_err(bad)?;
                    let Some(channel) = self.channel_of(id, at)? else {
                        continue;
                    };
                    return Ok(Some((
                        channel,
                        sequence,
                        log_time,
                        publish_time,
                        body_start + data,
                        end,
                    )));
                }
                _ => {}
            }
        }
    }
}

/// A message inside the chunk buffer: channel, sequence, log and publish
/// time, and the data's range in the buffer.
type InChunk = (Arc<Channel>, u32, u64, u64, usize, usize);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_refuse_lengths_beyond_the_record() {
        // A schema whose name claims 4 GiB in a 12-byte record.
        let mut b = vec![1, 0];
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        b.extend_from_slice(b"abcdef");
        let err = Schema::parse(&b).expect_err("refused");
        assert!(err.contains("name claims 4294967295 bytes"), "{err}");
        assert!(Schema::parse(&[1]).is_err());
        let err = Schema::parse(&[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]).expect_err("id 0");
        assert!(err.contains("id 0"), "{err}");
    }

    #[test]
    fn a_record_longer_than_the_input_is_cut_before_any_allocation() {
        let mut b = MAGIC.to_vec();
        b.push(op::HEADER);
        b.extend_from_slice(&(1u64 << 40).to_le_bytes());
        let mut r = RawReader::new(&b[..], b.len() as u64);
        match r.next() {
            Err(RawError::Cut { at: 8, reason }) => {
                assert!(reason.contains("claims 1099511627776"), "{reason}")
            }
            other => panic!("{other:?}"),
        }
    }
}
