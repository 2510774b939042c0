//! The autofocus search driven against real devices: move the focus drive
//! to each z the search asks for, grab, score Brenner over the region of
//! interest, feed the score; at the end, move to the best z. The job, the
//! `autofocus --stack` command and the console all call [`run_autofocus`].

use clock::Clock;
use rig::{Camera, FocusDrive, Frame};
use vision::{brenner, Rect};

use crate::autofocus::{AutofocusConfig, AutofocusOutcome, AutofocusSearch, NoFocusReason};
use crate::fault::{Device, StepError};
use crate::sink::{Event, FocusAxis, Sink};

/// The result of [`run_autofocus`].
#[derive(Debug, Clone, PartialEq)]
pub struct AutofocusRun {
    /// Focused at some z, or why not.
    pub outcome: AutofocusOutcome,
    /// Every sample in the order taken: (z um, score).
    pub curve: Vec<(f64, f64)>,
}

/// Brenner over `roi` of `frame` (the whole frame without one).
///
/// # Errors
/// [`StepError::Vision`] when the region leaves the frame.
pub fn frame_score(frame: &Frame, roi: Option<Rect>) -> Result<f64, StepError> {
    let view = frame.view()?;
    let v = match roi {
        Some(r) => view.sub_rect(r)?,
        None => view,
    };
    Ok(brenner(&v) as f64)
}

/// Logs the focus drive's wire records to `sink` at their own times.
///
/// Called right after each focus command, before anything later is
/// logged, so the log's time never goes back.
pub(crate) fn drain_focus<F: FocusDrive>(focus: &mut F, sink: &mut dyn Sink) {
    let mut wire = Vec::new();
    focus.drain_wire(&mut wire);
    for w in &wire {
        sink.event(w.t_ns, &Event::Wire(w));
    }
}

/// Runs the two-phase search on the objective's focus drive; every frame
/// and focus sample goes to `sink`, timed by `clock`. When a focus is
/// found the drive is left there.
///
/// # Errors
/// A device error, an invalid `cfg`, or a `roi` outside the frame.
pub fn run_autofocus<C: Camera, F: FocusDrive>(
    camera: &mut C,
    focus: &mut F,
    clock: &dyn Clock,
    cfg: AutofocusConfig,
    roi: Option<Rect>,
    frame: &mut Frame,
    sink: &mut dyn Sink,
) -> Result<AutofocusRun, StepError> {
    let mut search = AutofocusSearch::new(cfg).map_err(|e| StepError::Config {
        reason: e.to_string(),
    })?;
    while let Some(z) = search.next_z() {
        let moved = focus.move_z_um(z);
        drain_focus(focus, sink);
        moved.map_err(|e| StepError::device(Device::Focus, &e))?;
        camera
            .grab(frame)
            .map_err(|e| StepError::device(Device::Camera, &e))?;
        sink.event(clock.now_ns(), &Event::Frame(frame));
        let score = frame_score(frame, roi)?;
        let frame_seq = frame.seq;
        sink.event(
            clock.now_ns(),
            &Event::FocusSample {
                axis: FocusAxis::Objective,
                z_um: z,
                score,
                frame_seq,
            },
        );
        search.feed(score);
    }
    let outcome = search.outcome().cloned().unwrap_or(AutofocusOutcome::NoFocus {
        reason: NoFocusReason::BudgetSpent,
        frames: search.frames(),
    });
    if let Some(z) = outcome.z_um() {
        let moved = focus.move_z_um(z);
        drain_focus(focus, sink);
        moved.map_err(|e| StepError::device(Device::Focus, &e))?;
    }
    Ok(AutofocusRun {
        outcome,
        curve: search.curve().to_vec(),
    })
}
