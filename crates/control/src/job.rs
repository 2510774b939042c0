//! The whole automatic job over every field of the dish, and the helpers
//! every step shares: grabbing (each frame reported), moving the
//! manipulator (envelope checked before asking), tracking the tip and
//! draining the devices' wire records into the sink.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use clock::{Clock, Nanos};
use rig::{Camera, FocusDrive, Frame, Injector, Manipulator, Stage};
use vision::{Detector, Rect, TipFinder, TipMatch};

use crate::autofocus::{AutofocusConfig, AutofocusOutcome};
use crate::calibrate::Calibration;
use crate::config::JobConfig;
use crate::error::ControlError;
use crate::fault::{Device, StepError};
use crate::focus_map::FocusMap;
use crate::focusing::{autofocus_in, drain_focus, Scope};
use crate::geometry::field_order;
use crate::report::{EmbryoReport, FieldSearch, JobReport, Outcome};
use crate::sink::{Event, Level, Sink};
use crate::state::State;

/// Manipulator positions this close (um, per axis) are one: a move there
/// is not sent. The MP-285 resolves 0.04 um; a height computed again from
/// the working plane differs from the one read back by rounding alone.
const SAME_UM: f64 = 0.1;

/// The devices of a rig, owned by the job while it runs.
#[derive(Debug)]
pub struct Rig<C, F, M, S, I, K> {
    /// The camera.
    pub camera: C,
    /// The microscope focus drive.
    pub focus: F,
    /// The micromanipulator with the pipette.
    pub manipulator: M,
    /// The dish stage.
    pub stage: S,
    /// The pressure injector.
    pub injector: I,
    /// The rig's clock (simulated or wall).
    pub clock: K,
}

/// A request from outside (a signal, the operator) to stop the job: the
/// job notices it before its next device command, withdraws the pipette
/// and stops; a second request stops the withdrawal too. Cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicUsize>);

impl Cancel {
    /// Not requested yet.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks the job to stop (call it together with the manipulator's
    /// [`rig::StopHandle`], which stops the move in flight).
    pub fn request(&self) {
        self.0.fetch_add(1, Ordering::SeqCst);
    }
    /// How many times the stop was asked for.
    pub fn count(&self) -> usize {
        self.0.load(Ordering::SeqCst)
    }
}

/// The first and the last tip seen on one embryo, px.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Sightings {
    pub first: Option<(f64, f64)>,
    pub last: Option<(f64, f64)>,
}

/// The automatic job: every field, every embryo, with its sink.
pub struct Job<'s, C, F, M, S, I, K> {
    pub(crate) rig: Rig<C, F, M, S, I, K>,
    pub(crate) cfg: JobConfig,
    pub(crate) sink: &'s mut dyn Sink,
    pub(crate) detector: Detector,
    pub(crate) finder: TipFinder,
    pub(crate) frame: Frame,
    pub(crate) wire: Vec<rig::WireRecord>,
    /// Measures compute time for the table only; never used for decisions.
    pub(crate) stopwatch: Option<Box<dyn Clock>>,
    pub(crate) calibration: Option<Calibration>,
    /// A calibration accepted by an earlier run, checked before it is used.
    pub(crate) loaded_calibration: Option<Calibration>,
    pub(crate) cancel: Cancel,
    /// Set while the job withdraws after a fault or a stop: moves go ahead
    /// unless the stop was asked for twice.
    pub(crate) withdrawing: bool,
    pub(crate) searched: Vec<FieldSearch>,
    /// The tips seen on the embryo under way.
    pub(crate) sightings: Option<Sightings>,
    /// Objective z minus manipulator z when the tip is in focus.
    pub(crate) tip_focus_offset: Option<f64>,
    /// Where the manipulator started: clear of the dish, the place to retreat to.
    pub(crate) home_um: [f64; 3],
    /// The last tip seen, px.
    pub(crate) last_tip: Option<(f64, f64)>,
    pub(crate) focus_z: Option<f64>,
    /// The fields focused so far: the dish's focus plane.
    pub(crate) focus_map: FocusMap,
    pub(crate) rows: Vec<EmbryoReport>,
    pub(crate) curves: Vec<Vec<(f64, f64)>>,
    pub(crate) tip_lost_in_a_row: usize,
    /// Where the manipulator's started move goes, until it is awaited.
    pub(crate) manip_moving: Option<[f64; 3]>,
    /// A focus move owed ([`Job::defer_focus`]): made while the next
    /// manipulator move runs, or before the next frame or focus use.
    focus_due: Option<f64>,
    /// The manipulator speed last set, um/s.
    pub(crate) speed_um_s: Option<f64>,
    /// The embryos of the field as solids, the one under way last: what a
    /// planned path keeps clear of.
    pub(crate) neighbours: Vec<crate::geometry::Body>,
    /// The embryo under way's whole ball (its chorion's major semi-axis):
    /// what a trip passing over it keeps clear of ([`Job::low_way`]).
    pub(crate) target_full: Option<crate::geometry::Body>,
    /// The yolk of the embryo under way with its axes halved, when the yolk
    /// is the target: a tip seen inside it is in the yolk, however far from
    /// the aim's pixel.
    pub(crate) yolk_inner: Option<vision::Ellipse>,
    /// The embryos of the field cut by the frame's border: obstacles, never targets.
    pub(crate) partial: Vec<vision::PartialEmbryo>,
    /// The detection made on a focus check's first frame, for the field's
    /// detection step when the check confirms the plane.
    pub(crate) early_look: Option<Look>,
    /// The stage map and the embryos seen in every field, once the map is measured.
    pub(crate) dish: Option<crate::dish::DishMemory>,
    /// Fields where the stage map was tried.
    pub(crate) stage_probes: usize,
    /// The embryos of other fields lying beyond this view: obstacles the
    /// camera cannot see now.
    pub(crate) beyond: Vec<crate::dish::Unseen>,
    /// The ground the detector has looked at, in this view's um: the other
    /// fields' views and this one ([`crate::dish::DishMemory::views_beyond`]).
    pub(crate) seen_areas: Vec<crate::dish::SeenArea>,
    /// While calibrating: the frames kept to measure the shaft's direction.
    pub(crate) shaft_frames: Option<crate::shaft::ShaftFrames>,
}

/// Embryos detected on one frame.
#[derive(Debug)]
pub(crate) struct Look {
    /// The whole embryos, as the detector said.
    pub found: Result<Vec<vision::Embryo>, vision::VisionError>,
    /// The embryos cut by the frame's border (empty when detection failed).
    pub partial: Vec<vision::PartialEmbryo>,
    /// The detector's time, ms.
    pub ms: Option<f64>,
    /// The frame's sequence number.
    pub seq: u64,
}

impl<C, F, M, S, I, K> std::fmt::Debug for Job<'_, C, F, M, S, I, K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Job")
            .field("cfg", &self.cfg)
            .field("calibration", &self.calibration)
            .field("rows", &self.rows.len())
            .finish_non_exhaustive()
    }
}

impl<'s, C, F, M, S, I, K> Job<'s, C, F, M, S, I, K>
where
    C: Camera,
    F: FocusDrive,
    M: Manipulator,
    S: Stage,
    I: Injector,
    K: Clock,
{
    /// A job over `rig` with validated settings; the tip template is in `finder`.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] from [`JobConfig::validate`].
    pub fn new(
        rig: Rig<C, F, M, S, I, K>,
        cfg: JobConfig,
        finder: TipFinder,
        sink: &'s mut dyn Sink,
    ) -> Result<Self, ControlError> {
        cfg.validate()?;
        Ok(Self {
            loaded_calibration: cfg.calibration,
            focus_map: FocusMap::with_outliers_beyond(cfg.fine_um),
            rig,
            cfg,
            sink,
            detector: Detector::new(),
            finder,
            frame: Frame::new(),
            wire: Vec::new(),
            stopwatch: None,
            calibration: None,
            cancel: Cancel::new(),
            withdrawing: false,
            searched: Vec::new(),
            sightings: None,
            tip_focus_offset: None,
            home_um: [0.0; 3],
            last_tip: None,
            focus_z: None,
            rows: Vec::new(),
            curves: Vec::new(),
            tip_lost_in_a_row: 0,
            manip_moving: None,
            focus_due: None,
            speed_um_s: None,
            neighbours: Vec::new(),
            target_full: None,
            yolk_inner: None,
            partial: Vec::new(),
            early_look: None,
            dish: None,
            stage_probes: 0,
            beyond: Vec::new(),
            seen_areas: Vec::new(),
            shaft_frames: None,
        })
    }

    /// Times detection with `clock` for the table's detection-time column
    /// (a wall clock in the binary); the time never steers the sequence.
    pub fn with_stopwatch(mut self, clock: Box<dyn Clock>) -> Self {
        self.stopwatch = Some(clock);
        self
    }

    /// Stops the job when `cancel` is requested (see [`Cancel`]).
    pub fn with_cancel(mut self, cancel: Cancel) -> Self {
        self.cancel = cancel;
        self
    }

    /// Gives the devices back (after [`Job::run`]).
    pub fn into_rig(self) -> Rig<C, F, M, S, I, K> {
        self.rig
    }

    /// The accepted calibration, once there is one.
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    /// Uses `cal` as the image <-> manipulator map (for
    /// [`Job::servo_step`] outside a run; [`Job::run`] calibrates itself).
    pub fn set_calibration(&mut self, cal: Calibration) {
        self.calibration = Some(cal);
    }

    /// Runs every field and embryo; failures of one embryo are reported in its
    /// row and the job goes on; a fault that makes going on unsafe withdraws
    /// the pipette (if it can) and stops.
    pub fn run(&mut self) -> JobReport {
        let mut run = self.run_fields();
        if run.is_ok() {
            // The objective back where the work left it owing.
            run = self.settle_focus().map_err(|e| (State::Done, e));
        }
        let stop = match run {
            Ok(()) => None,
            Err((state, e)) => {
                let reason = format!("{}: {e}", state.name());
                self.log(Level::Error, &format!("safe stop: {reason}"));
                // Only the pipette moves now: an owed focus move is dropped.
                self.focus_due = None;
                self.withdrawing = true;
                self.retreat();
                self.enter(State::SafeStop, None);
                Some(reason)
            }
        };
        if stop.is_none() {
            self.enter(State::Done, None);
        }
        if stop.is_none() {
            if let Some(line) = self.nothing_found_line() {
                self.log(Level::Error, &line);
            }
        }
        JobReport {
            rows: self.rows.clone(),
            searched: self.searched.clone(),
            safe_stopped: stop.is_some(),
            stop_reason: stop,
            elapsed_ns: self.now(),
            focus_curves: self.curves.clone(),
        }
    }

    fn run_fields(&mut self) -> Result<(), (State, StepError)> {
        // The devices' opening exchanges happened before the job started:
        // logged first, so log time never goes back.
        self.drain_manipulator();
        self.drain_injector();
        drain_focus(&mut self.rig.focus, self.sink);
        self.enter(State::Prepare, None);
        self.prepare().map_err(|e| (State::Prepare, e))?;
        let fields = self.cfg.fields_um.clone();
        // A short stage path through the dish plan; each field keeps its
        // index in the plan. Once the stage map is known the fields left
        // are reordered (see `Job::know_the_dish`).
        let mut pending: VecDeque<usize> = field_order(&fields).into();
        while let Some(field) = pending.pop_front() {
            if self.done_enough() {
                break;
            }
            self.field(field, fields[field], &mut pending)?;
        }
        // The last withdrawal left the tip beside its embryo: the job ends
        // with the pipette raised clear of the dish.
        if self.calibration.is_some() {
            self.lift().map_err(|e| (State::Withdraw, e))?;
        }
        Ok(())
    }

    fn nothing_found_line(&self) -> Option<String> {
        let probe = JobReport {
            rows: Vec::new(),
            searched: self.searched.clone(),
            safe_stopped: false,
            stop_reason: None,
            elapsed_ns: 0,
            focus_curves: Vec::new(),
        };
        probe.nothing_found_line()
    }

    /// Refuses the next device command once a stop was asked for (and,
    /// while withdrawing, once it was asked for twice).
    pub(crate) fn check_cancel(&self) -> Result<(), StepError> {
        let n = self.cancel.count();
        if n > usize::from(self.withdrawing) {
            return Err(StepError::Stopped);
        }
        Ok(())
    }

    pub(crate) fn done_enough(&self) -> bool {
        self.cfg
            .max_embryos
            .is_some_and(|k| self.rows.iter().filter(|r| r.injected).count() >= k)
    }

    fn prepare(&mut self) -> Result<(), StepError> {
        self.set_speed(self.cfg.manipulator_speed_um_s)?;
        self.home_um = self.manip_position()?;
        Ok(())
    }

    /// Sets the manipulator's speed (um/s) unless it is set already.
    pub(crate) fn set_speed(&mut self, v: f64) -> Result<(), StepError> {
        if self.speed_um_s == Some(v) {
            return Ok(());
        }
        self.wait_manip()?;
        let r = self.rig.manipulator.set_velocity_um_s(v);
        self.drain_manipulator();
        r.map_err(|e| StepError::device(Device::Manipulator, &e))?;
        self.speed_um_s = Some(v);
        Ok(())
    }

    /// The rig clock now.
    pub(crate) fn now(&self) -> Nanos {
        self.rig.clock.now_ns()
    }

    pub(crate) fn enter(&mut self, state: State, embryo: Option<usize>) {
        let t = self.now();
        self.sink.event(t, &Event::State { state, embryo });
    }

    pub(crate) fn log(&mut self, level: Level, message: &str) {
        let t = self.now();
        self.sink.event(t, &Event::Log { level, message });
    }

    pub(crate) fn emit(&mut self, event: &Event<'_>) {
        let t = self.now();
        self.sink.event(t, event);
    }

    pub(crate) fn push_row(&mut self, row: EmbryoReport) {
        self.emit(&Event::Row(&row));
        self.rows.push(row);
    }

    /// Grabs a frame into the job's buffer and reports it.
    pub(crate) fn grab(&mut self) -> Result<(), StepError> {
        self.check_cancel()?;
        self.settle_focus()?;
        self.rig
            .camera
            .grab(&mut self.frame)
            .map_err(|e| StepError::device(Device::Camera, &e))?;
        let t = self.now();
        self.sink.event(t, &Event::Frame(&self.frame));
        Ok(())
    }

    pub(crate) fn drain_manipulator(&mut self) {
        self.rig.manipulator.drain_wire(&mut self.wire);
        self.flush_wire();
    }

    pub(crate) fn drain_injector(&mut self) {
        self.rig.injector.drain_wire(&mut self.wire);
        self.flush_wire();
    }

    fn flush_wire(&mut self) {
        let wire = std::mem::take(&mut self.wire);
        for w in &wire {
            self.sink.event(w.t_ns, &Event::Wire(w));
        }
        self.wire = wire;
        self.wire.clear();
    }

    pub(crate) fn manip_position(&mut self) -> Result<[f64; 3], StepError> {
        self.wait_manip()?;
        // Read back on the move's arrival a moment ago: no need to ask again.
        if let Some(p) = self.rig.manipulator.recent_position_um() {
            return Ok(p);
        }
        let r = self.rig.manipulator.position_um();
        self.drain_manipulator();
        r.map_err(|e| StepError::device(Device::Manipulator, &e))
    }

    /// Moves the manipulator after checking the target against its envelope
    /// (after the move started last is done).
    pub(crate) fn move_manip(&mut self, target: [f64; 3]) -> Result<(), StepError> {
        self.start_manip(target)?;
        self.wait_manip()
    }

    /// Starts a manipulator move after checking the target against its
    /// envelope, so the camera and the focus can work while the pipette
    /// moves; [`Job::wait_manip`] (or the next manipulator call) waits for it.
    pub(crate) fn start_manip(&mut self, target: [f64; 3]) -> Result<(), StepError> {
        self.wait_manip()?;
        let env = self.rig.manipulator.envelope_um();
        for (i, (&v, &(lo, hi))) in target.iter().zip(env.iter()).enumerate() {
            if !v.is_finite() || v < lo || v > hi {
                return Err(StepError::OutOfEnvelope {
                    target,
                    axis: ['x', 'y', 'z'][i],
                });
            }
        }
        self.check_cancel()?;
        if let Some(p) = self.rig.manipulator.recent_position_um() {
            if (0..3).all(|i| (p[i] - target[i]).abs() <= SAME_UM) {
                // Already there, as read back a moment ago (a height
                // computed again differs from the one read by rounding).
                return Ok(());
            }
        }
        let r = self.rig.manipulator.start_move_to_um(target);
        self.drain_manipulator();
        r.map_err(|e| StepError::device(Device::Manipulator, &e))?;
        self.manip_moving = Some(target);
        // The objective moves while the pipette does.
        self.settle_focus()
    }

    /// Waits for the manipulator's started move to finish (at once when none is under way).
    pub(crate) fn wait_manip(&mut self) -> Result<(), StepError> {
        let Some(target) = self.manip_moving.take() else {
            return Ok(());
        };
        let r = self.rig.manipulator.wait();
        self.drain_manipulator();
        r.map_err(|e| StepError::device(Device::Manipulator, &e))?;
        self.emit(&Event::Manipulator { position_um: target });
        Ok(())
    }

    /// True when `target` lies inside the manipulator envelope.
    pub(crate) fn reachable(&self, target: [f64; 3]) -> bool {
        let env = self.rig.manipulator.envelope_um();
        target
            .iter()
            .zip(env.iter())
            .all(|(&v, &(lo, hi))| v.is_finite() && v >= lo && v <= hi)
    }

    pub(crate) fn move_focus(&mut self, z: f64) -> Result<(), StepError> {
        self.focus_due = None;
        self.check_cancel()?;
        let r = self.rig.focus.move_z_um(z);
        drain_focus(&mut self.rig.focus, self.sink);
        r.map_err(|e| StepError::device(Device::Focus, &e))
    }

    /// Moves the objective to `z` with the next manipulator move, so the
    /// two devices work at once; any frame or focus use before that makes
    /// the move first ([`Job::settle_focus`]).
    pub(crate) fn defer_focus(&mut self, z: f64) {
        self.focus_due = Some(z);
    }

    /// Makes the focus move [`Job::defer_focus`] left owing, if any.
    pub(crate) fn settle_focus(&mut self) -> Result<(), StepError> {
        match self.focus_due {
            Some(z) => self.move_focus(z),
            None => Ok(()),
        }
    }

    /// Where the focus drive stands.
    pub(crate) fn focus_position(&mut self) -> Result<f64, StepError> {
        self.settle_focus()?;
        let r = self.rig.focus.z_um();
        drain_focus(&mut self.rig.focus, self.sink);
        r.map_err(|e| StepError::device(Device::Focus, &e))
    }

    /// Finds the tip in the current frame: within `radius_px` of `near` when given (tracking), else anywhere.
    pub(crate) fn find_tip(
        &mut self,
        near: Option<(f64, f64)>,
        radius_px: usize,
        min_score: f64,
    ) -> Result<Option<TipMatch>, StepError> {
        let view = self.frame.view()?;
        // Tracking never falls back to the whole frame: a match far from
        // where the tip must be would steer the pipette somewhere else.
        let found = match near {
            Some(p) => self.finder.track(&view, p, radius_px, min_score)?,
            None => self.finder.find(&view, min_score)?,
        };
        let seq = self.frame.seq;
        self.emit(&Event::Tip {
            frame_seq: seq,
            tip: found.as_ref(),
        });
        if let Some(m) = &found {
            self.last_tip = Some(m.tip);
            if let Some(s) = self.sightings.as_mut() {
                s.first.get_or_insert(m.tip);
                s.last = Some(m.tip);
            }
        }
        Ok(found)
    }

    /// The two-phase autofocus on the objective over `cfg`, scoring `roi`.
    pub(crate) fn autofocus_objective(
        &mut self,
        cfg: AutofocusConfig,
        roi: Option<Rect>,
    ) -> Result<(AutofocusOutcome, Vec<(f64, f64)>), StepError> {
        let run = autofocus_in(&mut self.focus_scope()?, cfg, roi)?;
        Ok((run.outcome, run.curve))
    }

    /// The camera, the objective's focus drive and the record a focus plan
    /// runs over, ended by the job's stop.
    pub(crate) fn focus_scope(&mut self) -> Result<Scope<'_, C, F>, StepError> {
        Ok(self.focus_scope_and_finder()?.0)
    }

    /// [`Job::focus_scope`] and the tip finder beside it, for a plan that
    /// scores frames by the tip's match.
    pub(crate) fn focus_scope_and_finder(&mut self) -> Result<(Scope<'_, C, F>, &mut TipFinder), StepError> {
        self.settle_focus()?;
        let scope = Scope {
            camera: &mut self.rig.camera,
            focus: &mut self.rig.focus,
            clock: &self.rig.clock,
            frame: &mut self.frame,
            sink: &mut *self.sink,
            cancel: Some(&self.cancel),
        };
        Ok((scope, &mut self.finder))
    }

    /// Moves the pipette to a safe place: straight back along its axis out
    /// of any embryo, then home (where it started, clear of the dish). A
    /// withdrawal that cannot leave the embryo goes no further, and a
    /// second stop request ends it where it is.
    pub(crate) fn retreat(&mut self) {
        let home = self.home_um;
        if let Ok(pos) = self.manip_position() {
            let back = self.along_axis_um(pos, self.cfg.pipette.approach_margin_px + 400.0);
            if let Some(b) = back.filter(|b| self.reachable(*b)) {
                if let Err(e) = self.retreat_move(b) {
                    self.log(
                        Level::Error,
                        &format!("withdrawal stopped before leaving the embryo: {e}"),
                    );
                    return;
                }
            }
        }
        if let Err(e) = self.retreat_move(home) {
            self.log(Level::Error, &format!("withdrawal stopped short of home: {e}"));
        }
    }

    /// One move of the withdrawal. A stop that came while no move was in
    /// flight is latched by the driver and refuses the next move once: the
    /// withdrawal asks again, unless a second stop was asked for.
    fn retreat_move(&mut self, to: [f64; 3]) -> Result<(), StepError> {
        match self.move_manip(to) {
            Err(StepError::Device {
                kind: rig::ErrorKind::Interrupted,
                ..
            }) if self.cancel.count() <= 1 => self.move_manip(to),
            other => other,
        }
    }

    /// `pos` moved `dist_px` (image pixels) back along the pipette axis, in um.
    pub(crate) fn along_axis_um(&self, pos: [f64; 3], dist_px: f64) -> Option<[f64; 3]> {
        let cal = self.calibration?;
        let (ax, ay) = self.cfg.pipette.axis();
        let d = cal.map.delta_um([ax * dist_px, ay * dist_px])?;
        Some([pos[0] + d[0], pos[1] + d[1], pos[2]])
    }

    /// Reports `row` as failed in `state` with `e`, timed from `t0`.
    pub(crate) fn record_failure(&mut self, mut row: EmbryoReport, state: State, e: &StepError, t0: Nanos) {
        row.outcome = Outcome::Failed {
            step: state,
            reason: e.to_string(),
        };
        row.elapsed_s = (self.now().saturating_sub(t0)) as f64 * 1e-9;
        self.log(
            Level::Warn,
            &format!("embryo {}: {}: {e}", row.index, state.name()),
        );
        self.push_row(row);
    }
}
