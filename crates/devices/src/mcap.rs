//! The frames of a recorded run as a camera: one topic of an MCAP log
//! (read with `record`) played at its recorded pace on the job's clock.

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};

use rig::{Camera, Clock, ErrorKind, Frame, Nanos};

/// Why a recorded log could not be played.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    /// The MCAP log could not be read.
    #[error("{}: {reason}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The log has no frames on the topic.
    #[error("{}: no frames on topic {topic}", path.display())]
    NoFrames {
        /// The log file.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// Every frame of the log was played.
    #[error("{}: all {frames} frames of {topic} played", path.display())]
    Ended {
        /// The log file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// How many frames were played.
        frames: u64,
    },
}

impl rig::Error for McapError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Log { .. } => ErrorKind::InvalidInput,
            Self::NoFrames { .. } => ErrorKind::InvalidInput,
            Self::Ended { .. } => ErrorKind::Disconnected,
        }
    }
}

/// A recorded frame on its way from the reader thread.
type Recorded = Result<record::FrameMsg, String>;

/// Plays the frames of one topic of an MCAP log at their recorded pace.
///
/// A thread reads and decompresses the log and hands frames over through a
/// channel two deep, so memory stays at a few frames whatever the log's length.
#[derive(Debug)]
pub struct McapCamera<C: Clock> {
    path: PathBuf,
    topic: String,
    frames: Receiver<Recorded>,
    first: Option<record::FrameMsg>,
    size: (usize, usize),
    clock: C,
    /// (clock time, log time) of the first frame played.
    origin: Option<(Nanos, u64)>,
    played: u64,
}

impl<C: Clock> McapCamera<C> {
    /// Opens `path` and reads up to its first frame on `topic`.
    ///
    /// # Errors
    /// [`McapError::Log`] for an unreadable or corrupt log, [`McapError::NoFrames`].
    pub fn open(path: PathBuf, topic: &str, clock: C) -> Result<Self, McapError> {
        let reader = record::LogReader::open(&path).map_err(|e| McapError::Log {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let (tx, rx) = sync_channel::<Recorded>(2);
        let want = topic.to_string();
        std::thread::spawn(move || {
            for msg in reader.messages() {
                let item = match msg {
                    Ok(record::Message::Frame(f)) if f.topic == want => Ok(f),
                    Ok(_) => continue,
                    Err(e) => Err(e.to_string()),
                };
                let stop = item.is_err();
                // The camera was dropped: stop reading.
                if tx.send(item).is_err() || stop {
                    return;
                }
            }
        });
        let first = match rx.recv() {
            Ok(Ok(f)) => f,
            Ok(Err(reason)) => return Err(McapError::Log { path, reason }),
            Err(_) => {
                return Err(McapError::NoFrames {
                    path,
                    topic: topic.to_string(),
                })
            }
        };
        Ok(Self {
            path,
            topic: topic.to_string(),
            size: (first.width as usize, first.height as usize),
            first: Some(first),
            frames: rx,
            clock,
            origin: None,
            played: 0,
        })
    }
}

impl<C: Clock> Camera for McapCamera<C> {
    type Error = McapError;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), McapError> {
        let msg = match self.first.take() {
            Some(f) => f,
            None => match self.frames.recv() {
                Ok(Ok(f)) => f,
                Ok(Err(reason)) => {
                    return Err(McapError::Log {
                        path: self.path.clone(),
                        reason,
                    })
                }
                Err(_) => {
                    return Err(McapError::Ended {
                        path: self.path.clone(),
                        topic: self.topic.clone(),
                        frames: self.played,
                    })
                }
            },
        };
        let now = self.clock.now_ns();
        let (c0, l0) = *self.origin.get_or_insert((now, msg.t_ns));
        let due = c0 + msg.t_ns.saturating_sub(l0);
        if due > now {
            self.clock.sleep_ns(due - now);
        }
        frame.width = msg.width as usize;
        frame.height = msg.height as usize;
        frame.data = msg.data;
        frame.t_ns = self.clock.now_ns();
        frame.seq = self.played;
        self.played += 1;
        Ok(())
    }
}

impl<C: Clock> McapCamera<C> {
    /// A short description for `doctor`.
    pub fn label(&self) -> String {
        format!("(replay of {} on {}) ", self.path.display(), self.topic)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig::{Error as _, SimClock};

    /// Writes a log with frames on two topics and a JSON message in between.
    fn log_with_frames(path: &std::path::Path) {
        let mut rec = record::create_file(path).expect("create log");
        for (i, t) in [1_000_000_000u64, 1_040_000_000, 1_120_000_000]
            .iter()
            .enumerate()
        {
            rec.frame(record::topics::CAMERA_IMAGE, *t, 4, 2, &[i as u8 * 10; 8])
                .expect("frame");
            rec.frame("/other/image", *t, 2, 2, &[200; 4])
                .expect("other frame");
            rec.json("/events", *t, &serde_json::json!({"i": i}))
                .expect("json");
        }
        rec.finish().expect("finish");
    }

    #[test]
    fn replays_the_frames_of_one_topic_at_their_recorded_pace() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        log_with_frames(&path);
        let clock = SimClock::new();
        clock.advance_to(5_000);
        let mut cam =
            McapCamera::open(path.clone(), record::topics::CAMERA_IMAGE, clock.clone()).expect("open");
        assert_eq!(cam.size(), (4, 2));
        let mut f = Frame::new();
        let mut seen = Vec::new();
        for _ in 0..3 {
            cam.grab(&mut f).expect("grab");
            seen.push((f.data[0], f.seq, f.t_ns));
        }
        assert_eq!(
            seen,
            vec![(0, 0, 5_000), (10, 1, 40_005_000), (20, 2, 120_005_000)]
        );
        let err = cam.grab(&mut f).expect_err("ended");
        assert!(matches!(err, McapError::Ended { frames: 3, .. }), "{err}");
        assert_eq!(err.kind(), ErrorKind::Disconnected);

        let err = McapCamera::open(path, "/nothing", clock).expect_err("no such topic");
        assert!(err.to_string().contains("no frames on topic /nothing"), "{err}");
    }

    #[test]
    fn a_corrupt_or_missing_log_is_a_clear_error() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("bad.mcap");
        std::fs::write(&path, b"not an mcap file at all").expect("write");
        let err = McapCamera::open(path, "/camera/image", SimClock::new()).expect_err("corrupt");
        assert!(
            matches!(err, McapError::Log { .. }) && err.to_string().contains("bad.mcap"),
            "{err}"
        );
        let err = McapCamera::open(dir.path().join("none.mcap"), "/camera/image", SimClock::new())
            .expect_err("missing");
        assert!(err.to_string().contains("none.mcap"), "{err}");
    }
}
