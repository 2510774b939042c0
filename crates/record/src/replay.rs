//! Replay primitives: a log cut into [`Step`]s, one per camera frame with
//! every message logged after it up to the next frame, in file order. This
//! is what `microinject replay` walks to re-run the vision on each frame and
//! compare with the detections and commands logged after it.

use crate::reader::{FrameMsg, LogReader, Message, Messages};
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
