//! Replay primitives: a log cut into [`Step`]s, one per camera frame with
//! every message logged after it up to the next frame, in file order. This
//! is what `microinject replay` walks to re-run the vision on each frame and
//! compare with the detections and commands logged after it.
//!
//! Two logs are compared message by message with [`first_divergence`]; a
//! log being written now (a re-run) is compared with a logged one as it is
//! written, through a [`Pipe`] and a [`LiveCompare`], so neither is ever
//! held whole in memory or on disk.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::rc::Rc;

use crate::raw::{self, RawError, RawReader};
use crate::reader::{decode, FrameMsg, LogReader, Message, Messages};
use crate::RecordError;

/// One frame and what followed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The frame; `None` only for the messages logged before the first frame.
    pub frame: Option<FrameMsg>,
    /// The messages after the frame (on other topics, or other camera
    /// topics) until the next frame on the replayed topic.
    pub messages: Vec<Message>,
}

/// Iterator over the steps of a log (see [`steps`]).
#[derive(Debug)]
pub struct Steps<'a> {
    messages: Messages<'a>,
    camera_topic: String,
    /// The frame that ended the previous step and opens the next.
    pending: Option<FrameMsg>,
    done: bool,
}

/// The steps of `reader` for frames on `camera_topic` ([`crate::topics::CAMERA_IMAGE`]).
///
/// The first step holds the messages before the first frame, with
/// `frame: None`, and is left out when there are none.
pub fn steps<'a>(reader: &'a LogReader, camera_topic: &str) -> Steps<'a> {
    Steps {
        messages: reader.messages(),
        camera_topic: camera_topic.to_owned(),
        pending: None,
        done: false,
    }
}

impl Iterator for Steps<'_> {
    type Item = Result<Step, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let mut step = Step {
            frame: self.pending.take(),
            messages: Vec::new(),
        };
        loop {
            match self.messages.next() {
                Some(Ok(Message::Frame(f))) if f.topic == self.camera_topic => {
                    if step.frame.is_none() && step.messages.is_empty() {
                        // Nothing before the first frame: no empty prelude step.
                        step.frame = Some(f);
                        continue;
                    }
                    self.pending = Some(f);
                    return Some(Ok(step));
                }
                Some(Ok(m)) => step.messages.push(m),
                Some(Err(e)) => {
                    self.done = true;
                    return Some(Err(e));
                }
                None => {
                    self.done = true;
                    let empty = step.frame.is_none() && step.messages.is_empty();
                    return (!empty).then_some(Ok(step));
                }
            }
        }
    }
}

/// Where two logs first differ (see [`first_divergence`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Divergence {
    /// The position of the first differing message, from 0, in file order.
    pub index: u64,
    /// That message in the first log (`topic @ t_ns`), `None` if it ended first.
    pub expected: Option<String>,
    /// That message in the second log, `None` if it ended first.
    pub found: Option<String>,
    /// What differs, for a person.
    pub reason: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |m: &Option<String>| m.clone().unwrap_or_else(|| "(end of log)".into());
        write!(
            f,
            "message {}: expected {}, found {}: {}",
            self.index,
            show(&self.expected),
            show(&self.found),
            self.reason
        )
    }
}

fn describe(m: &Message) -> String {
    format!("{} @ {} ns", m.topic(), m.t_ns())
}

/// What differs between two messages at the same position, `None` if nothing.
fn difference(a: &Message, b: &Message) -> Option<String> {
    if a.topic() != b.topic() {
        return Some("different topics".into());
    }
    if a.t_ns() != b.t_ns() {
        return Some(format!("log time {} ns vs {} ns", a.t_ns(), b.t_ns()));
    }
    match (a, b) {
        (Message::Frame(x), Message::Frame(y)) if (x.width, x.height) != (y.width, y.height) => Some(
            format!("frame size {}x{} vs {}x{}", x.width, x.height, y.width, y.height),
        ),
        (Message::Frame(x), Message::Frame(y)) => {
            let at = x.data.iter().zip(&y.data).position(|(p, q)| p != q)?;
            let w = x.width.max(1) as usize;
            Some(format!(
                "pixel ({}, {}) is {} vs {}",
                at % w,
                at / w,
                x.data[at],
                y.data[at]
            ))
        }
        (Message::Json(x), Message::Json(y)) if x.schema != y.schema => {
            Some(format!("schema {:?} vs {:?}", x.schema, y.schema))
        }
        (Message::Json(x), Message::Json(y)) => {
            (x.value != y.value).then(|| format!("{} vs {}", x.value, y.value))
        }
        (x, y) => (x != y).then(|| "contents differ".to_owned()),
    }
}

/// The first message where `expected` and `found` differ (topic, log time
/// or contents, compared exactly), or `None` when they hold the same
/// messages. For determinism checks: a byte difference between two runs
/// becomes "message 812: /mp285/wire @ ... : ...".
pub fn first_divergence(expected: &LogReader, found: &LogReader) -> Result<Option<Divergence>, RecordError> {
    let (mut a, mut b) = (expected.messages(), found.messages());
    let mut index = 0u64;
    loop {
        match (a.next().transpose()?, b.next().transpose()?) {
            (None, None) => return Ok(None),
            (Some(x), Some(y)) => {
                if let Some(reason) = difference(&x, &y) {
                    return Ok(Some(Divergence {
                        index,
                        expected: Some(describe(&x)),
                        found: Some(describe(&y)),
                        reason,
                    }));
                }
            }
            (x, y) => {
                let reason = if x.is_none() {
                    "the first log ends here"
                } else {
                    "the second log ends here"
                };
                return Ok(Some(Divergence {
                    index,
                    expected: x.as_ref().map(describe),
                    found: y.as_ref().map(describe),
                    reason: reason.into(),
                }));
            }
        }
        index += 1;
    }
}

#[derive(Debug, Default)]
struct PipeBytes {
    buf: VecDeque<u8>,
    written: u64,
}

/// Where a [`crate::Recorder`] writes a log that a [`LiveCompare`] reads as
/// it grows; what has been read is dropped, so it holds about one chunk.
#[derive(Debug, Clone, Default)]
pub struct Pipe(Rc<RefCell<PipeBytes>>);

impl Write for Pipe {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let mut p = self.0.borrow_mut();
        p.buf.extend(b);
        p.written += b.len() as u64;
        Ok(b.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The reading end of a [`Pipe`].
#[derive(Debug)]
struct PipeReader(Rc<RefCell<PipeBytes>>);

impl Read for PipeReader {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        let mut p = self.0.borrow_mut();
        let n = out.len().min(p.buf.len());
        for (o, b) in out.iter_mut().zip(p.buf.drain(..n)) {
            *o = b;
        }
        Ok(n)
    }
}

/// Compares a log being written into a [`Pipe`] with a logged one, message
/// by message, as the recorder writes it (exact comparison, as
/// [`first_divergence`]). An expected log cut short (read with
/// `open_partial`) is compared up to its cut.
#[derive(Debug)]
pub struct LiveCompare<'a> {
    expected: Messages<'a>,
    expected_complete: bool,
    reader: RawReader<PipeReader>,
    pipe: Pipe,
    /// Pipe bytes handed to the reader so far.
    seen: u64,
    index: u64,
    /// The new log's data section has ended.
    ended: bool,
    /// The expected log ended (a cut log) before the new one.
    expected_ended: bool,
    divergence: Option<Divergence>,
}

impl<'a> LiveCompare<'a> {
    /// A comparison with `expected`, and the pipe to give the new log's recorder.
    pub fn new(expected: &'a LogReader) -> (Self, Pipe) {
        let pipe = Pipe::default();
        let live = LiveCompare {
            expected: expected.messages(),
            expected_complete: expected.is_complete(),
            reader: RawReader::growing(PipeReader(pipe.0.clone())),
            pipe: pipe.clone(),
            seen: 0,
            index: 0,
            ended: false,
            expected_ended: false,
            divergence: None,
        };
        (live, pipe)
    }

    /// Messages compared so far.
    pub fn compared(&self) -> u64 {
        self.index
    }

    /// Compares every message the recorder has written so far.
    ///
    /// # Errors
    /// When the expected log cannot be read, or the new one does not parse.
    pub fn poll(&mut self) -> Result<(), RecordError> {
        let written = self.pipe.0.borrow().written;
        self.reader.grow(written - self.seen);
        self.seen = written;
        if self.ended || self.divergence.is_some() || self.expected_ended {
            // Nothing more to compare: drop what arrives.
            self.pipe.0.borrow_mut().buf.clear();
            return Ok(());
        }
        loop {
            let raw = match self.reader.next() {
                Ok(raw::Next::Message(m)) => m,
                Ok(raw::Next::Pending) => return Ok(()),
                Ok(raw::Next::End) => {
                    self.ended = true;
                    self.pipe.0.borrow_mut().buf.clear();
                    return Ok(());
                }
                Err(RawError::Io(source)) => {
                    return Err(RecordError::Io {
                        path: "(re-run)".into(),
                        source,
                    })
                }
                Err(e) => {
                    return Err(RecordError::Corrupt {
                        path: "(re-run)".into(),
                        after_messages: self.index,
                        last_t_ns: 0,
                        reason: e.to_string(),
                    })
                }
            };
            let found = decode(&raw).map_err(|reason| RecordError::Decode {
                path: "(re-run)".into(),
                topic: raw.channel.topic.clone(),
                index: self.index,
                t_ns: raw.log_time,
                reason,
            })?;
            match self.expected.next().transpose()? {
                Some(x) => {
                    if let Some(reason) = difference(&x, &found) {
                        self.divergence = Some(Divergence {
                            index: self.index,
                            expected: Some(describe(&x)),
                            found: Some(describe(&found)),
                            reason,
                        });
                    }
                }
                None if !self.expected_complete => self.expected_ended = true,
                None => {
                    self.divergence = Some(Divergence {
                        index: self.index,
                        expected: None,
                        found: Some(describe(&found)),
                        reason: "the first log ends here".into(),
                    })
                }
            }
            if self.divergence.is_some() || self.expected_ended {
                self.pipe.0.borrow_mut().buf.clear();
                return Ok(());
            }
            self.index += 1;
        }
    }

    /// After the recorder has finished: compares the rest, and whether both
    /// logs end together; `None` when they hold the same messages (up to the
    /// cut of an expected log cut short).
    ///
    /// # Errors
    /// As [`LiveCompare::poll`], and when the new log never ended.
    pub fn finish(mut self) -> Result<Option<Divergence>, RecordError> {
        self.poll()?;
        if self.divergence.is_some() || self.expected_ended {
            return Ok(self.divergence);
        }
        if !self.ended {
            return Err(RecordError::Corrupt {
                path: "(re-run)".into(),
                after_messages: self.index,
                last_t_ns: 0,
                reason: "the re-run's log has no end: its recorder did not finish".into(),
            });
        }
        Ok(self.expected.next().transpose()?.map(|x| Divergence {
            index: self.index,
            expected: Some(describe(&x)),
            found: None,
            reason: "the second log ends here".into(),
        }))
    }
}
