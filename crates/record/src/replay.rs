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
