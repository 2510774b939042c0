//! Where the sequence reports what it sees and does: every frame, focus
//! sample, detection, tip, device exchange, servo error, injection, state
//! change and per-embryo row goes to a [`Sink`] as an [`Event`], with the
//! rig clock's time. The control crate never prints or writes; the binary
//! adapts a sink to the MCAP recorder, tests use [`MemorySink`].

use clock::Nanos;
use rig::{Frame, WireRecord};
use vision::{Embryo, TipMatch};

use crate::calibrate::Calibration;
use crate::config::Target;
use crate::report::EmbryoReport;
use crate::state::State;

/// Which axis a focus sample was taken on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FocusAxis {
    /// The microscope focus drive (the sample's focus).
    Objective,
    /// The pipette tip's focus, searched with the objective (z is the focus drive's).
    Pipette,
}

/// How serious a log message is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Progress.
    Info,
    /// Something went wrong but the run goes on.
    Warn,
    /// A step failed.
    Error,
}

/// One thing that happened, borrowed for the duration of the call.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub enum Event<'a> {
    /// The sequence entered a state (for embryo `embryo`, 1-based, when there is one).
    State {
        /// The new state.
        state: State,
        /// The embryo it concerns.
        embryo: Option<usize>,
    },
    /// A camera frame was grabbed.
    Frame(&'a Frame),
    /// A focus score at a z.
    FocusSample {
        /// Which axis moved.
        axis: FocusAxis,
        /// The z in um.
        z_um: f64,
        /// The score (Brenner over the region of interest).
        score: f64,
        /// The frame it was measured on.
        frame_seq: u64,
    },
    /// The embryos detected in a frame.
    Detections {
        /// The frame.
        frame_seq: u64,
        /// The detections, in the order the detector gave them.
        embryos: &'a [Embryo],
    },
    /// The pipette tip found (or not) in a frame.
    Tip {
        /// The frame.
        frame_seq: u64,
        /// The match, if the score passed the threshold.
        tip: Option<&'a TipMatch>,
    },
    /// One byte-level exchange with a device.
    Wire(&'a WireRecord),
    /// The manipulator position after a move, um.
    Manipulator {
        /// x, y, z in um.
        position_um: [f64; 3],
    },
    /// Where the tip was seen against where the servo wanted it.
    ServoError {
        /// The embryo, 1-based.
        embryo: usize,
        /// The servo iteration on this target, from 0 (a penetration step
        /// is the first look at its own point: 0).
        iteration: usize,
        /// The target in px.
        target_px: (f64, f64),
        /// The tip in px.
        tip_px: (f64, f64),
        /// The distance between them, px.
        error_px: f64,
    },
    /// A calibration was accepted.
    Calibration(&'a Calibration),
    /// The injector was asked to fire.
    Injection {
        /// The embryo, 1-based.
        embryo: usize,
        /// Pressure, kPa.
        pressure_kpa: f64,
        /// Duration, ms.
        duration_ms: f64,
        /// Whether the injector reported the pulse done.
        ok: bool,
        /// Whether the tip was seen within tolerance of the target in the
        /// frame before the pulse (the injection counts only then).
        tip_seen: bool,
        /// Where the tip was seen in that frame, px (`None`: not seen).
        tip_px: Option<(f64, f64)>,
        /// What was aimed at.
        target: Target,
    },
    /// The result row of one embryo (or of a field that failed before detection).
    Row(&'a EmbryoReport),
    /// A human message.
    Log {
        /// Its level.
        level: Level,
        /// The text.
        message: &'a str,
    },
}

/// Receives the events of a run, in order, with the rig clock's time.
pub trait Sink {
    /// Takes one event at time `t_ns`.
    fn event(&mut self, t_ns: Nanos, event: &Event<'_>);
}

impl<S: Sink + ?Sized> Sink for &mut S {
    fn event(&mut self, t_ns: Nanos, event: &Event<'_>) {
        (**self).event(t_ns, event)
    }
}

/// A sink that drops everything.
#[derive(Debug, Default, Clone, Copy)]
pub struct NullSink;

impl Sink for NullSink {
    fn event(&mut self, _t_ns: Nanos, _event: &Event<'_>) {}
}

/// An owned copy of an event, kept by [`MemorySink`] (frames keep only their number).
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)] // the fields mirror [`Event`]'s
pub enum Recorded {
    State {
        state: State,
        embryo: Option<usize>,
    },
    Frame {
        seq: u64,
    },
    FocusSample {
        axis: FocusAxis,
        z_um: f64,
        score: f64,
    },
    Detections {
        frame_seq: u64,
        embryos: Vec<Embryo>,
    },
    Tip {
        frame_seq: u64,
        tip: Option<TipMatch>,
    },
    Wire(WireRecord),
    Manipulator {
        position_um: [f64; 3],
    },
    ServoError {
        embryo: usize,
        iteration: usize,
        error_px: f64,
    },
    Calibration(Calibration),
    Injection {
        embryo: usize,
        ok: bool,
        tip_seen: bool,
        tip_px: Option<(f64, f64)>,
    },
    Row(EmbryoReport),
    Log {
        level: Level,
        message: String,
    },
}

/// A sink that keeps every event in memory, for tests.
#[derive(Debug, Default, Clone)]
pub struct MemorySink {
    /// The events with their times, in order.
    pub events: Vec<(Nanos, Recorded)>,
}

impl MemorySink {
    /// An empty sink.
    pub fn new() -> Self {
        Self::default()
    }

    /// The rows reported, in order.
    pub fn rows(&self) -> Vec<&EmbryoReport> {
        self.events
            .iter()
            .filter_map(|(_, e)| match e {
                Recorded::Row(r) => Some(r),
                _ => None,
            })
            .collect()
    }

    /// The states entered, in order.
    pub fn states(&self) -> Vec<State> {
        self.events
            .iter()
            .filter_map(|(_, e)| match e {
                Recorded::State { state, .. } => Some(*state),
                _ => None,
            })
            .collect()
    }

    /// How many frames were grabbed.
    pub fn frames(&self) -> usize {
        self.events
            .iter()
            .filter(|(_, e)| matches!(e, Recorded::Frame { .. }))
            .count()
    }

    /// The bytes sent to device `device`, concatenated.
    pub fn sent_bytes(&self, device: &str) -> Vec<u8> {
        self.events
            .iter()
            .filter_map(|(_, e)| match e {
                Recorded::Wire(w) if w.sent && w.device == device => Some(w.bytes.clone()),
                _ => None,
            })
            .flatten()
            .collect()
    }
}

impl Sink for MemorySink {
    fn event(&mut self, t_ns: Nanos, event: &Event<'_>) {
        let rec = match *event {
            Event::State { state, embryo } => Recorded::State { state, embryo },
            Event::Frame(f) => Recorded::Frame { seq: f.seq },
            Event::FocusSample {
                axis, z_um, score, ..
            } => Recorded::FocusSample { axis, z_um, score },
            Event::Detections { frame_seq, embryos } => Recorded::Detections {
                frame_seq,
                embryos: embryos.to_vec(),
            },
            Event::Tip { frame_seq, tip } => Recorded::Tip {
                frame_seq,
                tip: tip.cloned(),
            },
            Event::Wire(w) => Recorded::Wire(w.clone()),
            Event::Manipulator { position_um } => Recorded::Manipulator { position_um },
            Event::ServoError {
                embryo,
                iteration,
                error_px,
                ..
            } => Recorded::ServoError {
                embryo,
                iteration,
                error_px,
            },
            Event::Calibration(c) => Recorded::Calibration(*c),
            Event::Injection {
                embryo,
                ok,
                tip_seen,
                tip_px,
                ..
            } => Recorded::Injection {
                embryo,
                ok,
                tip_seen,
                tip_px,
            },
            Event::Row(r) => Recorded::Row(r.clone()),
            Event::Log { level, message } => Recorded::Log {
                level,
                message: message.to_string(),
            },
        };
        self.events.push((t_ns, rec));
    }
}
