//! A log cut short or damaged, made whole: [`recover`] reads the input
//! record by record, keeps every message of every chunk that decompresses
//! and passes its CRC, skips the chunks that do not, stops where the input
//! is cut, and writes what it kept to a new file with a fresh summary and
//! index (as the `mcap` tool's `recover` does).

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Seek, SeekFrom, Write};
use std::path::Path;

use mcap::records::MessageHeader;

use crate::raw::{self, RawError, RawReader};
use crate::reader::{footer, read_summary, Input};
use crate::writer::LIBRARY;
use crate::RecordError;

/// What [`recover`] kept and why it stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// Messages written to the output.
    pub messages: u64,
    /// Chunks read whole and intact.
    pub chunks: u64,
    /// Chunks skipped because they did not decompress or failed their CRC.
    pub dropped_chunks: u64,
    /// Messages skipped because their channel was defined in a dropped chunk.
    pub orphans: u64,
    /// Earliest and latest log time kept, ns (`None` when nothing was kept).
    pub log_time_ns: Option<(u64, u64)>,
    /// True when the input's data section ended properly (it was not cut).
    pub input_complete: bool,
    /// Where and why reading stopped, for a person.
    pub stopped: String,
}

/// Reads the log at `input` as far as it goes and writes every intact
/// message to a new, complete log at `output` (zstd chunks, summary,
/// index), keeping each message's channel, sequence and times and the
/// input's header strings.
///
/// # Errors
/// [`RecordError::SameFile`] when `output` is `input`; [`RecordError::Io`]
/// when either file cannot be opened; [`RecordError::NotMcap`] when the input
/// is not an MCAP file at all; [`RecordError::Write`] when the output cannot
/// be written.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecordError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RecordError::Io {
            path: path.clone(),
            source,
        }
    };
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(RecordError::SameFile {
            path: output.to_path_buf(),
        });
    }
    let file = File::open(input).map_err(io(input))?;
    let len = file.metadata().map_err(io(input))?.len();
    let mut file = BufReader::with_capacity(1 << 18, file);
    let known = summary_channels(input, &mut file, len);
    file.seek(SeekFrom::Start(0)).map_err(io(input))?;
    let mut reader = RawReader::new(file, len).lenient();
    reader.know(&known);
    // The magic and the header decide whether this is an MCAP file at all.
    match reader.begin() {
        Err(RawError::Cut { at: 0, reason } | RawError::Corrupt { at: 0, reason }) => {
            return Err(RecordError::NotMcap {
                path: input.to_path_buf(),
                reason,
            })
        }
        Err(RawError::Io(source)) => {
            return Err(RecordError::Io {
                path: input.to_path_buf(),
                source,
            })
        }
        // A cut or damaged header leaves nothing to keep; the loop says so.
        _ => {}
    }
    let (profile, library) = reader
        .header()
        .cloned()
        .unwrap_or_else(|| (String::new(), LIBRARY.to_owned()));
    let out = File::create(output).map_err(io(output))?;
    let werr = |source| RecordError::Write {
        topic: "(recover)".into(),
        source,
    };
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        .compression_threads(0)
        .profile(profile)
        .library(library)
        .create(BufWriter::with_capacity(1 << 20, out))
        .map_err(werr)?;
    let mut ids: HashMap<u16, u16> = HashMap::new();
    let mut kept = 0u64;
    let mut span: Option<(u64, u64)> = None;
    let (input_complete, stopped) = loop {
        let m = match reader.next() {
            Ok(raw::Next::Message(m)) => m,
            Ok(_) => break (true, "the data section ended: the input was complete".to_owned()),
            Err(RawError::Io(source)) => {
                return Err(RecordError::Io {
                    path: input.to_path_buf(),
                    source,
                })
            }
            Err(e) => break (false, e.to_string()),
        };
        let id = match ids.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let c = &m.channel;
                let schema_id = match &c.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(werr)?,
                    None => 0,
                };
                let id = w
                    .add_channel(schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(werr)?;
                ids.insert(c.id, id);
                id
            }
        };
        let header = MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, m.data).map_err(werr)?;
        kept += 1;
        span = Some(span.map_or((m.log_time, m.log_time), |(a, b)| {
            (a.min(m.log_time), b.max(m.log_time))
        }));
    };
    w.finish().map_err(werr)?;
    let mut inner = w.into_inner();
    inner.flush().map_err(io(output))?;
    let counts = reader.counts();
    Ok(Recovered {
        messages: kept,
        chunks: counts.chunks,
        dropped_chunks: counts.dropped_chunks,
        orphans: counts.orphans,
        log_time_ns: span,
        input_complete,
        stopped,
    })
}

/// The channels a complete file's summary repeats (none when the file has
/// no readable summary): they keep the messages of a channel defined in a
/// damaged chunk.
fn summary_channels(path: &Path, input: &mut dyn Input, len: u64) -> Vec<std::sync::Arc<raw::Channel>> {
    match footer(path, input, len) {
        Ok(Some((start, _, footer_at))) if start != 0 && start <= footer_at => {
            read_summary(path, input, start, footer_at).map_or_else(|_| Vec::new(), |s| s.channels)
        }
        _ => Vec::new(),
    }
}
