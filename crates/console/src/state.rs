//! What the console shows, shared between the HTTP threads and the worker:
//! the latest frame and its overlays, the focus curve, detections, progress,
//! the results table, saved files and the status line; plus the rules for
//! which buttons make sense in which state.
//!
//! The worker writes it through [`Shared::publish`]; the HTTP side only
//! reads it, except for the synchronous bookkeeping of an accepted action
//! ([`Shared::accept`]) so that two quick clicks cannot both start a run.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};

use rig::Frame;
use serde::Serialize;

/// The buttons of the console (the paper's seven plus the emergency Stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    /// Start Live: open the camera and show live video.
    StartLive,
    /// Stop Live: stop the video, keep the current image.
    StopLive,
    /// Save Image: the current frame, lossless, with its metadata.
    SaveImage,
    /// Cell Autofocus.
    Autofocus,
    /// Image Process: detect the embryos and the tip.
    ImageProcess,
    /// Cell Auto Microinject: the whole sequence on every embryo.
    Microinject,
    /// Exit: finish the step, close the log, save the report, stop.
    Exit,
    /// Emergency stop of all motion.
    Stop,
    /// Continue: the operator did what the rig asked (moved the dish).
    Continue,
}

impl Action {
    /// Every action, in the order of the page's buttons.
    pub const ALL: [Action; 9] = [
        Action::StartLive,
        Action::StopLive,
        Action::SaveImage,
        Action::Autofocus,
        Action::ImageProcess,
        Action::Microinject,
        Action::Exit,
        Action::Stop,
        Action::Continue,
    ];

    /// The name used in URLs (`/api/action/<name>`).
    pub fn slug(self) -> &'static str {
        match self {
            Action::StartLive => "start-live",
            Action::StopLive => "stop-live",
            Action::SaveImage => "save-image",
            Action::Autofocus => "autofocus",
            Action::ImageProcess => "image-process",
            Action::Microinject => "microinject",
            Action::Exit => "exit",
            Action::Stop => "stop",
            Action::Continue => "continue",
        }
    }

    /// The action named `slug`, if any.
    pub fn from_slug(slug: &str) -> Option<Action> {
        Action::ALL.into_iter().find(|a| a.slug() == slug)
    }

    /// The paper's button label.
    pub fn label(self) -> &'static str {
        match self {
            Action::StartLive => "Start Live",
            Action::StopLive => "Stop Live",
            Action::SaveImage => "Save Image",
            Action::Autofocus => "Cell Autofocus",
            Action::ImageProcess => "Image Process",
            Action::Microinject => "Cell Auto Microinject",
            Action::Exit => "Exit",
            Action::Stop => "Stop",
            Action::Continue => "Continue",
        }
    }

    /// Whether the action runs for a while on the worker (one at a time).
    pub fn is_long(self) -> bool {
        matches!(
            self,
            Action::Autofocus | Action::ImageProcess | Action::Microinject
        )
    }
}

/// A frame with the positions read right after it was grabbed.
#[derive(Debug, Clone)]
pub struct Shot {
    /// The camera frame (its `t_ns` is the rig clock's time).
    pub frame: Frame,
    /// Focus drive position, um.
    pub z_um: Option<f64>,
    /// Manipulator position (x, y, z), um.
    pub manip_um: Option<[f64; 3]>,
}

/// One detected embryo, as the info blocks show it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EmbryoInfo {
    /// Centre (x, y) px.
    pub center: [f64; 2],
    /// Full axes (major, minor) px.
    pub axes: [f64; 2],
    /// Major-axis angle, degrees.
    pub angle_deg: f64,
    /// Adaptive-threshold block size b that found it.
    pub block: usize,
    /// Adaptive-threshold constant param1.
    pub param1: f64,
    /// Judged dead (opaque): skipped by the sequence.
    pub dead: bool,
}

/// The located pipette tip.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TipInfo {
    /// Tip (x, y) px.
    pub tip: [f64; 2],
    /// Matched template rectangle (x, y, width, height) px.
    pub rect: [f64; 4],
    /// Normalised cross-correlation score.
    pub score: f64,
    /// The frame it was found in (drawn on that frame only).
    pub frame_seq: u64,
}

/// Where the sequence is: which embryo, which step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Progress {
    /// Embryo being worked on, from 1.
    pub embryo: usize,
    /// Embryos to do in all (0 while not known yet).
    pub of: usize,
    /// The step's name ("autofocus", "servo", "inject", ...).
    pub step: String,
    /// Which of the embryo's steps this is, from 0 (none for field steps).
    pub step_index: Option<usize>,
    /// Steps per embryo.
    pub steps: usize,
}

/// One row of the results table (the paper's Table 4 columns).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultRow {
    /// Embryo number, from 1.
    pub embryo: usize,
    /// Autofocus succeeded.
    pub autofocus_ok: bool,
    /// Major axis px.
    pub major_px: Option<f64>,
    /// Minor axis px.
    pub minor_px: Option<f64>,
    /// Block size b.
    pub block: Option<usize>,
    /// param1.
    pub param1: Option<f64>,
    /// Detection time, s.
    pub detect_s: Option<f64>,
    /// What was aimed at: "yolk", "cell" or "center".
    pub target: &'static str,
    /// Target (x, y) px.
    pub target_px: Option<[f64; 2]>,
    /// Where the servo started the tip from (x, y) px.
    pub tip_start_px: Option<[f64; 2]>,
    /// The last tip actually seen (x, y) px.
    pub tip_px: Option<[f64; 2]>,
    /// Whether the tip was seen at the target before the pulse.
    pub tip_seen: bool,
    /// Injected.
    pub injected: bool,
    /// Elapsed simulated (or real) time for this embryo, s.
    pub elapsed_s: f64,
    /// "ok" or why it failed.
    pub outcome: String,
}

/// A saved image and its metadata file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Saved {
    /// The lossless image.
    pub image: PathBuf,
    /// Its metadata (time, z, manipulator position, pixel size).
    pub meta: PathBuf,
}

/// What the worker tells the page.
#[derive(Debug, Clone)]
pub enum Event {
    /// A new frame to show.
    Frame(Box<Shot>),
    /// Positions read outside a frame.
    Positions {
        /// Focus z um.
        z_um: Option<f64>,
        /// Manipulator um.
        manip_um: Option<[f64; 3]>,
    },
    /// Autofocus is starting: clear the curve.
    FocusStart,
    /// One focus sample.
    FocusSample {
        /// z um.
        z_um: f64,
        /// Score.
        score: f64,
    },
    /// Autofocus finished (best z, or none found).
    FocusDone {
        /// Best z um.
        best_z_um: Option<f64>,
    },
    /// Embryo detections, with the time they took.
    Detections {
        /// The frame they were found in.
        frame_seq: u64,
        /// Embryos found.
        embryos: Vec<EmbryoInfo>,
        /// Detection compute time, ms, when it was measured.
        elapsed_ms: Option<f64>,
    },
    /// The tip, or lost.
    Tip(Option<TipInfo>),
    /// The current target (x, y) px and the frame it belongs to.
    Target(Option<([f64; 2], u64)>),
    /// Sequence progress.
    Progress(Progress),
    /// A finished results row.
    Row(ResultRow),
    /// A line for the status and message list.
    Status(String),
}

/// Everything the page shows.
#[derive(Debug, Default)]
pub struct ConsoleState {
    /// The status line.
    pub status: String,
    /// Live video is on.
    pub live: bool,
    /// The long action running, if any.
    pub busy: Option<Action>,
    /// Exit was asked for.
    pub exiting: bool,
    /// The worker finished: log closed, report saved.
    pub exited: bool,
    /// The emergency stop was pressed since the last action started.
    pub stopped: bool,
    /// The latest frame.
    pub shot: Option<Arc<Shot>>,
    /// JPEG of the latest frame (seq, bytes), encoded on first request.
    pub jpeg: Option<(u64, Arc<Vec<u8>>)>,
    /// Focus z um.
    pub z_um: Option<f64>,
    /// Manipulator um.
    pub manip_um: Option<[f64; 3]>,
    /// (z, score) samples of the latest autofocus.
    pub focus_curve: Vec<[f64; 2]>,
    /// Best z of the latest autofocus.
    pub focus_best_z: Option<f64>,
    /// The latest autofocus has finished.
    pub focus_done: bool,
    /// Latest detections.
    pub embryos: Vec<EmbryoInfo>,
    /// The frame the latest detections were found in.
    pub embryos_frame_seq: Option<u64>,
    /// Latest detection time, ms.
    pub detect_ms: Option<f64>,
    /// Latest tip.
    pub tip: Option<TipInfo>,
    /// Latest target.
    pub target: Option<[f64; 2]>,
    /// The frame the latest target was aimed at in.
    pub target_frame_seq: Option<u64>,
    /// Sequence progress.
    pub progress: Option<Progress>,
    /// Results rows so far.
    pub results: Vec<ResultRow>,
    /// Saved images.
    pub saved: Vec<Saved>,
    /// Recent messages, newest last.
    pub messages: VecDeque<String>,
    /// Rig pixel size, um/px.
    pub um_per_px: f64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// The MCAP log.
    pub log_path: PathBuf,
    /// Where the report went, once saved.
    pub report: Option<PathBuf>,
}

/// How many messages the page keeps.
const MESSAGES: usize = 60;

impl ConsoleState {
    /// Whether `action` makes sense now, and if not, why.
    pub fn allowed(&self, action: Action) -> Result<(), &'static str> {
        if action == Action::Stop {
            return Ok(());
        }
        if self.exited || self.exiting {
            return Err("the console is closing");
        }
        match action {
            Action::StartLive if self.live => Err("live video is already on"),
            Action::StopLive if !self.live => Err("live video is not on"),
            Action::SaveImage if self.shot.is_none() => Err("there is no image yet"),
            Action::SaveImage | Action::StartLive | Action::StopLive if self.busy.is_some() => {
                Err("an action is running")
            }
            a if a.is_long() && self.busy.is_some() => Err("an action is running"),
            _ => Ok(()),
        }
    }

    /// Notes an accepted action before the worker sees it.
    fn accept(&mut self, action: Action) {
        match action {
            Action::StartLive => self.live = true,
            Action::StopLive => self.live = false,
            Action::Exit => self.exiting = true,
            a if a.is_long() => {
                self.busy = Some(a);
                self.stopped = false;
            }
            _ => {}
        }
        let line = format!("{} requested", action.label());
        self.status = line.clone();
        self.push_message(line);
    }

    /// Adds a line to the message list.
    pub fn push_message(&mut self, line: String) {
        if self.messages.len() == MESSAGES {
            self.messages.pop_front();
        }
        self.messages.push_back(line);
    }

    fn apply(&mut self, event: Event) {
        match event {
            Event::Frame(shot) => {
                if shot.z_um.is_some() {
                    self.z_um = shot.z_um;
                }
                if shot.manip_um.is_some() {
                    self.manip_um = shot.manip_um;
                }
                self.shot = Some(Arc::from(shot));
            }
            Event::Positions { z_um, manip_um } => {
                self.z_um = z_um.or(self.z_um);
                self.manip_um = manip_um.or(self.manip_um);
            }
            Event::FocusStart => {
                self.focus_curve.clear();
                self.focus_best_z = None;
                self.focus_done = false;
            }
            Event::FocusSample { z_um, score } => self.focus_curve.push([z_um, score]),
            Event::FocusDone { best_z_um } => {
                self.focus_best_z = best_z_um;
                self.focus_done = true;
            }
            Event::Detections {
                frame_seq,
                embryos,
                elapsed_ms,
            } => {
                self.embryos = embryos;
                self.embryos_frame_seq = Some(frame_seq);
                self.detect_ms = elapsed_ms;
            }
            Event::Tip(t) => self.tip = t,
            Event::Target(t) => {
                self.target = t.map(|(at, _)| at);
                self.target_frame_seq = t.map(|(_, seq)| seq);
            }
            Event::Progress(p) => {
                self.status = format!("embryo {}/{}: {}", p.embryo, p.of, p.step);
                self.progress = Some(p);
            }
            Event::Row(r) => {
                if r.detect_s.is_some() {
                    self.detect_ms = r.detect_s.map(|s| s * 1e3);
                }
                self.push_message(format!("embryo {}: {}", r.embryo, r.outcome));
                self.results.push(r);
            }
            Event::Status(s) => {
                self.status = s.clone();
                self.push_message(s);
            }
        }
    }
}

/// The console state behind a lock, shared by every thread.
#[derive(Debug, Default)]
pub struct Shared {
    inner: Mutex<ConsoleState>,
}

impl Shared {
    /// A fresh state for a run directory and log.
    pub fn new(run_dir: PathBuf, log_path: PathBuf, um_per_px: f64) -> Self {
        let state = ConsoleState {
            status: "ready: press Start Live".into(),
            run_dir,
            log_path,
            um_per_px,
            ..ConsoleState::default()
        };
        Self {
            inner: Mutex::new(state),
        }
    }

    /// The state, locked. A thread that panicked while holding the lock
    /// left at worst a half-updated display, so the poison is ignored.
    pub fn lock(&self) -> MutexGuard<'_, ConsoleState> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Applies a worker event.
    pub fn publish(&self, event: Event) {
        self.lock().apply(event);
    }

    /// Checks and notes an action in one step; `Err` says why it was refused
    /// and nothing changed.
    pub fn accept(&self, action: Action) -> Result<(), &'static str> {
        let mut s = self.lock();
        s.allowed(action)?;
        s.accept(action);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shot(seq: u64) -> Box<Shot> {
        let mut frame = Frame::new();
        frame.reshape(4, 2);
        frame.seq = seq;
        Box::new(Shot {
            frame,
            z_um: Some(10.0),
            manip_um: Some([1.0, 2.0, 3.0]),
        })
    }

    #[test]
    fn buttons_make_sense_only_in_their_states() {
        let shared = Shared::new("d".into(), "d/l.mcap".into(), 2.0);
        assert!(shared.accept(Action::StopLive).is_err(), "not live");
        assert!(shared.accept(Action::SaveImage).is_err(), "no frame yet");
        shared.accept(Action::StartLive).expect("start");
        assert!(shared.accept(Action::StartLive).is_err(), "already live");
        shared.publish(Event::Frame(shot(1)));
        shared.accept(Action::SaveImage).expect("a frame exists");
        shared.accept(Action::Microinject).expect("idle");
        assert!(shared.accept(Action::Microinject).is_err(), "no second run");
        assert!(shared.accept(Action::Autofocus).is_err(), "busy");
        assert!(shared.accept(Action::StopLive).is_err(), "busy");
        shared.accept(Action::Stop).expect("stop is always allowed");
        shared
            .accept(Action::Exit)
            .expect("exit while busy finishes the step");
        assert!(shared.accept(Action::Exit).is_err(), "already closing");
        assert!(shared.accept(Action::ImageProcess).is_err(), "closing");
        shared.accept(Action::Stop).expect("stop still allowed");
    }

    #[test]
    fn events_fill_the_display() {
        let shared = Shared::new("d".into(), "d/l.mcap".into(), 2.0);
        shared.publish(Event::Frame(shot(7)));
        shared.publish(Event::FocusStart);
        shared.publish(Event::FocusSample {
            z_um: 0.0,
            score: 1.0,
        });
        shared.publish(Event::FocusSample {
            z_um: 200.0,
            score: 3.0,
        });
        shared.publish(Event::FocusDone {
            best_z_um: Some(190.0),
        });
        let s = shared.lock();
        assert_eq!(s.shot.as_ref().map(|s| s.frame.seq), Some(7));
        assert_eq!(s.manip_um, Some([1.0, 2.0, 3.0]));
        assert_eq!(s.focus_curve, vec![[0.0, 1.0], [200.0, 3.0]]);
        assert_eq!(s.focus_best_z, Some(190.0));
        assert!(s.focus_done);
    }
}
