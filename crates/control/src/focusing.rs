//! The autofocus search driven against real devices: move the focus drive
//! to each z the search asks for, grab, score Brenner over the region of
//! interest, feed the score; at the end, move to the best z. The job, the
//! `autofocus --stack` command and the console all call [`run_autofocus`].

use clock::Clock;
use rig::{Camera, FocusDrive, Frame};
use vision::{brenner, Rect};

use crate::autofocus::{AutofocusConfig, AutofocusOutcome, AutofocusSearch, NoFocusReason};
use crate::fault::{Device, StepError};
use crate::focus_map::FocusCheck;
use crate::job::Cancel;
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

/// A focus plan driven over the devices: which z to image next and the
/// score measured there (the full search and the focus map's check).
pub trait FocusPlan {
    /// The z to image next, `None` when the plan is over.
    fn next_z(&self) -> Option<f64>;
    /// Takes the score measured at the last `next_z`.
    fn feed(&mut self, score: f64);
}

impl FocusPlan for AutofocusSearch {
    fn next_z(&self) -> Option<f64> {
        AutofocusSearch::next_z(self)
    }
    fn feed(&mut self, score: f64) {
        AutofocusSearch::feed(self, score)
    }
}

impl FocusPlan for FocusCheck {
    fn next_z(&self) -> Option<f64> {
        FocusCheck::next_z(self)
    }
    fn feed(&mut self, score: f64) {
        FocusCheck::feed(self, score)
    }
}

/// The devices and the record a focus plan runs over.
pub(crate) struct Scope<'a, C, F> {
    pub camera: &'a mut C,
    pub focus: &'a mut F,
    pub clock: &'a dyn Clock,
    pub frame: &'a mut Frame,
    pub sink: &'a mut dyn Sink,
    /// A stop asked for ends the plan before its next sample (the job's:
    /// another device may be moving meanwhile).
    pub cancel: Option<&'a Cancel>,
}

/// Images every z `plan` asks for on the objective's focus drive and feeds
/// it the Brenner score over `roi`; every frame and sample goes to the sink.
///
/// # Errors
/// A device error, or a `roi` outside the frame.
pub(crate) fn drive_plan<C: Camera, F: FocusDrive, P: FocusPlan>(
    o: &mut Scope<'_, C, F>,
    plan: &mut P,
    roi: Option<Rect>,
) -> Result<(), StepError> {
    drive_plan_scored(o, plan, FocusAxis::Objective, |_, frame| frame_score(frame, roi))
}

/// Images every z `plan` asks for on the objective's focus drive and feeds
/// it `score(z, frame)`; every frame, and every sample as one of `axis`,
/// goes to the sink.
///
/// # Errors
/// A device error, or what `score` returns.
pub(crate) fn drive_plan_scored<C: Camera, F: FocusDrive, P: FocusPlan>(
    o: &mut Scope<'_, C, F>,
    plan: &mut P,
    axis: FocusAxis,
    mut score: impl FnMut(f64, &Frame) -> Result<f64, StepError>,
) -> Result<(), StepError> {
    while let Some(z) = plan.next_z() {
        if o.cancel.is_some_and(|c| c.count() > 0) {
            return Err(StepError::Stopped);
        }
        let moved = o.focus.move_z_um(z);
        drain_focus(o.focus, o.sink);
        moved.map_err(|e| StepError::device(Device::Focus, &e))?;
        o.camera
            .grab(o.frame)
            .map_err(|e| StepError::device(Device::Camera, &e))?;
        o.sink.event(o.clock.now_ns(), &Event::Frame(o.frame));
        let score = score(z, o.frame)?;
        let frame_seq = o.frame.seq;
        o.sink.event(
            o.clock.now_ns(),
            &Event::FocusSample {
                axis,
                z_um: z,
                score,
                frame_seq,
            },
        );
        plan.feed(score);
    }
    Ok(())
}

/// Moves the objective's focus drive to `z`, its wire records logged.
pub(crate) fn focus_to<F: FocusDrive>(focus: &mut F, sink: &mut dyn Sink, z: f64) -> Result<(), StepError> {
    let moved = focus.move_z_um(z);
    drain_focus(focus, sink);
    moved.map_err(|e| StepError::device(Device::Focus, &e))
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
    let mut o = Scope {
        camera,
        focus,
        clock,
        frame,
        sink,
        cancel: None,
    };
    autofocus_in(&mut o, cfg, roi)
}

/// [`run_autofocus`] over a scope.
pub(crate) fn autofocus_in<C: Camera, F: FocusDrive>(
    o: &mut Scope<'_, C, F>,
    cfg: AutofocusConfig,
    roi: Option<Rect>,
) -> Result<AutofocusRun, StepError> {
    let mut search = AutofocusSearch::new(cfg).map_err(|e| StepError::Config {
        reason: e.to_string(),
    })?;
    drive_plan(o, &mut search, roi)?;
    let outcome = search.outcome().cloned().unwrap_or(AutofocusOutcome::NoFocus {
        reason: NoFocusReason::BudgetSpent,
        frames: search.frames(),
    });
    if let Some(z) = outcome.z_um() {
        focus_to(o.focus, o.sink, z)?;
    }
    Ok(AutofocusRun {
        outcome,
        curve: search.curve().to_vec(),
    })
}
