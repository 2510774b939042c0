//! One field of view: move the dish, autofocus, bring the pipette tip into
//! the focal plane, calibrate (first field), detect the embryos, then visit
//! them one by one.

use std::collections::VecDeque;

use clock::Clock;
use rig::{Camera, FocusDrive, Injector, Manipulator, Stage};

use crate::autofocus::{AutofocusConfig, AutofocusOutcome, AutofocusSearch, NoFocusReason};
use crate::calibrate::Calibration;
use crate::calibrate::{calibration_pattern, fit_affine_robust};
use crate::fault::{Device, StepError};
use crate::focus_map::{CheckFailure, CheckOutcome, FocusCheck};
use crate::focusing::{drive_plan, drive_plan_scored, FocusPlan};
use crate::geometry::{aim_point, approach_through, segment_meets_rect, visiting_order, Body};
use crate::job::{Job, Look};
use crate::process::{detect_timed, entry_point};
use crate::report::{EmbryoReport, FieldSearch, FocusSource, Outcome};
use crate::shaft::ShaftFrames;
use crate::sink::{Event, FocusAxis, Level};
use crate::state::State;
use crate::tip_focus::{judge, TipSample};

/// What the field's autofocus found, copied into each embryo's row.
#[derive(Debug, Clone)]
pub(crate) struct FieldFocus {
    pub z_um: f64,
    pub frames: usize,
    pub source: FocusSource,
}

/// The outer planes of a focus check must score this much lower than the
/// middle one, together, as a fraction of it: the autofocus's own flatness
/// threshold, so a check never accepts a curve the search would call flat.
const CHECK_MIN_FALL: f64 = 0.05;

type Fatal = (State, StepError);

/// The first sample of a focus plan only.
struct First<'a, P> {
    plan: &'a mut P,
    fed: bool,
}

impl<'a, P> First<'a, P> {
    fn new(plan: &'a mut P) -> Self {
        Self { plan, fed: false }
    }
}

impl<P: FocusPlan> FocusPlan for First<'_, P> {
    fn next_z(&self) -> Option<f64> {
        if self.fed {
            None
        } else {
            self.plan.next_z()
        }
    }
    fn feed(&mut self, score: f64) {
        self.fed = true;
        self.plan.feed(score);
    }
}

impl<C, F, M, S, I, K> Job<'_, C, F, M, S, I, K>
where
    C: Camera,
    F: FocusDrive,
    M: Manipulator,
    S: Stage,
    I: Injector,
    K: Clock,
{
    pub(crate) fn field(
        &mut self,
        field: usize,
        pos: [f64; 2],
        pending: &mut VecDeque<usize>,
    ) -> Result<(), Fatal> {
        // Never move the dish under a lowered pipette.
        if self.calibration.is_some() {
            self.lift().map_err(|e| (State::MoveStage, e))?;
        }
        self.enter(State::MoveStage, None);
        let stage_err = |e: &S::Error| (State::MoveStage, StepError::device(Device::Stage, e));
        self.rig.stage.start_move_um(pos).map_err(|e| stage_err(&e))?;
        // While the dish moves under the raised pipette, the tip leaves the
        // view for the field's autofocus: two devices, one wait.
        self.park().map_err(|e| (State::MoveStage, e))?;
        // And the objective goes to the field's predicted focus: three devices.
        if let Some(z) = self.predicted_focus(pos) {
            self.move_focus(z).map_err(|e| (State::MoveStage, e))?;
        }
        self.rig.stage.wait().map_err(|e| stage_err(&e))?;
        self.wait_manip().map_err(|e| (State::MoveStage, e))?;
        self.log(
            Level::Info,
            &format!("field {field} at ({:.0}, {:.0}) um", pos[0], pos[1]),
        );
        self.searched.push(FieldSearch {
            field,
            stage_um: pos,
            focus: Err("not focused (the job stopped first)".into()),
            focus_source: None,
            embryos: None,
        });

        self.enter(State::Autofocus, None);
        let af = self.field_autofocus(pos).map_err(|e| (State::Autofocus, e))?;
        let focus = match af {
            Ok(f) => f,
            Err((reason, frames)) => {
                self.note_search(|f| f.focus = Err(format!("no focus: {}", reason.describe())));
                let mut row = EmbryoReport::new(self.rows.len() + 1, field);
                row.autofocus_frames = frames;
                let e = StepError::NoFocus { reason };
                let t0 = self.now();
                self.record_failure(row, State::Autofocus, &e, t0);
                return Ok(());
            }
        };

        let source = focus.source.clone();
        self.note_search(|f| {
            f.focus = Ok(focus.z_um);
            f.focus_source = Some(source);
        });
        if self.tip_focus_offset.is_none() {
            self.enter(State::TipToFocus, None);
            self.tip_to_focus(focus.z_um)
                .map_err(|e| (State::TipToFocus, e))?;
        }
        if self.calibration.is_none() {
            self.enter(State::Calibrate, None);
            self.calibrate().map_err(|e| (State::Calibrate, e))?;
        }

        self.enter(State::Detect, None);
        // A check confirmed within a fine step of its prediction took its
        // first frame at the plane focused now: that detection stands.
        // (Logged when made, right after its frame.)
        let early = self.early_look.take();
        let sharp = |p: &f64| (focus.z_um - p).abs() <= self.cfg.fine_um;
        let (look, logged) = match early {
            Some(look) if matches!(&focus.source, FocusSource::Map { predicted_um } if sharp(predicted_um)) => {
                (look, true)
            }
            _ => {
                self.grab().map_err(|e| (State::Detect, e))?;
                (self.detect_here().map_err(|e| (State::Detect, e))?, false)
            }
        };
        let Look {
            found,
            partial,
            ms: detect_ms,
            seq,
        } = look;
        self.partial = partial;
        let embryos = match found {
            Ok(e) => e,
            Err(e) => {
                let row = EmbryoReport::new(self.rows.len() + 1, field);
                let t0 = self.now();
                self.record_failure(row, State::Detect, &StepError::Vision(e), t0);
                return Ok(());
            }
        };
        self.note_search(|f| f.embryos = Some(embryos.len()));
        if !logged {
            self.emit(&Event::Detections {
                frame_seq: seq,
                embryos: &embryos,
            });
        }
        self.log(
            Level::Info,
            &format!(
                "field {field}: {} embryos detected, {} more partly out of view (kept clear of, not injected)",
                embryos.len(),
                self.partial.len()
            ),
        );
        let s = self.cfg.um_per_px;
        let bodies: Vec<Body> = embryos
            .iter()
            .map(|e| Body::of(e, s))
            .chain(self.partial.iter().map(|p| Body::around(p, s)))
            .collect();
        let waits = self
            .know_the_dish(field, pos, (&bodies, embryos.len()), pending)
            .map_err(|e| (State::Detect, e))?;
        if waits {
            return Ok(());
        }
        let (w, h) = (self.frame.width, self.frame.height);
        let tip = self
            .last_tip
            .unwrap_or_else(|| entry_point(w, h, self.cfg.pipette.entry));
        let (axis, margin) = (self.cfg.pipette.axis(), self.cfg.pipette.approach_margin_px);
        for i in visiting_order(&embryos, tip, axis, margin) {
            if self.done_enough() {
                break;
            }
            let index = self.rows.len() + 1;
            self.embryo(index, field, (&embryos, i), &focus, detect_ms)?;
        }
        Ok(())
    }

    /// The focus the dish's plane predicts at stage position `pos`, with the focus map on.
    fn predicted_focus(&self, pos: [f64; 2]) -> Option<f64> {
        self.cfg.focus_map.then(|| self.focus_map.predict(pos)).flatten()
    }

    /// Updates what the report says about the field under way.
    fn note_search(&mut self, f: impl FnOnce(&mut FieldSearch)) {
        if let Some(last) = self.searched.last_mut() {
            f(last);
        }
    }

    /// The autofocus of the field at stage position `pos`: the focus
    /// plane's prediction checked with 3 frames when there is one, else (or
    /// when the check fails) the two-phase search, over the whole range
    /// first, then from just below the last focus or the prediction.
    #[allow(clippy::type_complexity)]
    fn field_autofocus(
        &mut self,
        pos: [f64; 2],
    ) -> Result<Result<FieldFocus, (NoFocusReason, usize)>, StepError> {
        let (lo, hi) = self.cfg.focus_range_um;
        let predicted = self.predicted_focus(pos);
        let mut check_frames = 0;
        let mut source = FocusSource::Search;
        if let Some(p) = predicted {
            let (checked, curve) = self.check_focus(p)?;
            check_frames = curve.len();
            match checked {
                Ok(z_um) => {
                    self.curves.push(curve);
                    self.log(
                        Level::Info,
                        &format!(
                            "focus from the dish's plane: predicted z {p:.1} um, checked with {check_frames} frames, \
                             focused at z {z_um:.1} um"
                        ),
                    );
                    let source = FocusSource::Map { predicted_um: p };
                    return self.focused(pos, z_um, check_frames, source).map(Ok);
                }
                Err(why) => {
                    let why = why.describe();
                    self.log(
                        Level::Info,
                        &format!("focus check of the predicted z {p:.1} um failed ({why}): full search"),
                    );
                    source = FocusSource::SearchAfterCheck { predicted_um: p, why };
                }
            }
        }
        let mut cfg = AutofocusConfig::new(lo, hi);
        cfg.coarse_um = self.cfg.coarse_um;
        cfg.fine_um = self.cfg.fine_um;
        cfg.frame_budget = self.cfg.focus_frame_budget;
        // Upward from where the drive is (the operator left it below the
        // dish), or from just below the predicted or the last field's
        // focus: the dish's tilt moves the focus little from field to field.
        let here = self.focus_position()?;
        let start = predicted
            .or(self.focus_z)
            .map_or(here, |z| z - self.cfg.refocus_below_um);
        cfg.start_um = start.clamp(lo, hi);
        let (outcome, curve) = self.autofocus_objective(cfg, None)?;
        self.curves.push(curve);
        match outcome {
            AutofocusOutcome::Focused { z_um, frames, .. } => {
                self.log(
                    Level::Info,
                    &format!("focused at z {z_um:.1} um in {frames} frames"),
                );
                self.focused(pos, z_um, check_frames + frames, source).map(Ok)
            }
            AutofocusOutcome::NoFocus { reason, frames } => {
                self.log(Level::Warn, &format!("no focus: {}", reason.describe()));
                Ok(Err((reason, check_frames + frames)))
            }
        }
    }

    /// The field at `pos` is in focus at `z_um`: the drive goes there, the
    /// focus map learns it, and the raised tip follows the focal plane.
    fn focused(
        &mut self,
        pos: [f64; 2],
        z_um: f64,
        frames: usize,
        source: FocusSource,
    ) -> Result<FieldFocus, StepError> {
        self.move_focus(z_um)?;
        let shift = self.focus_z.map(|old| z_um - old);
        self.focus_z = Some(z_um);
        self.focus_map.add(pos, z_um);
        // The raised tip keeps at least the lift above the focal plane (its
        // offset is known after the first field); higher is clear too.
        if let (Some(offset), Some(_)) = (self.tip_focus_offset, shift) {
            let at = self.manip_position()?;
            let high = z_um - offset + self.cfg.pipette.lift_um;
            if at[2] < high {
                self.move_manip([at[0], at[1], high])?;
            }
        }
        Ok(FieldFocus { z_um, frames, source })
    }

    /// Images the predicted z and one fine step below and above it. On the
    /// predicted plane's frame the embryos are detected and the raised tip
    /// started towards the first one ([`Job::look_ahead`]), so it travels
    /// while the other two planes are imaged.
    /// Returns the refined z or why the check failed, and its samples.
    #[allow(clippy::type_complexity)]
    fn check_focus(
        &mut self,
        predicted: f64,
    ) -> Result<(Result<f64, CheckFailure>, Vec<(f64, f64)>), StepError> {
        self.early_look = None;
        // A field off the plane by up to a coarse step is found by climbing
        // fine steps from the check; further off, the full search runs.
        let climb = ((self.cfg.coarse_um / self.cfg.fine_um).round() as usize).saturating_sub(1);
        let mut check = match FocusCheck::new(
            predicted,
            self.cfg.fine_um,
            self.cfg.focus_range_um,
            CHECK_MIN_FALL,
        ) {
            Ok(c) => c.with_climb(climb),
            Err(why) => return Ok((Err(why), Vec::new())),
        };
        self.drive_check(&mut First::new(&mut check))?;
        self.look_ahead(predicted)?;
        self.drive_check(&mut check)?;
        self.wait_manip()?;
        let verdict = match check.outcome() {
            Some(CheckOutcome::Confirmed { z_um }) => Ok(*z_um),
            Some(CheckOutcome::Failed(why)) => Err(*why),
            None => Err(CheckFailure::NoVertex),
        };
        Ok((verdict, check.curve()))
    }

    /// Runs `plan` on the objective's focus drive, scoring whole frames.
    fn drive_check<P: FocusPlan>(&mut self, plan: &mut P) -> Result<(), StepError> {
        drive_plan(&mut self.focus_scope()?, plan, None)
    }

    /// The embryos in the current frame, the detector's time and the frame's number.
    pub(crate) fn detect_here(&mut self) -> Result<Look, StepError> {
        let view = self.frame.view()?;
        let (found, ms) = detect_timed(
            &mut self.detector,
            &view,
            &self.cfg.detect,
            self.stopwatch.as_deref(),
        );
        let partial = match found {
            Ok(_) => self.detector.partial().to_vec(),
            Err(_) => Vec::new(),
        };
        Ok(Look {
            found,
            partial,
            ms,
            seq: self.frame.seq,
        })
    }

    /// On a field after the first (calibrated, the tip's plane known), with
    /// the frame of the predicted focus in hand: the embryos detected, kept
    /// for the detection step, and the raised tip started towards the
    /// point outside the view on the first embryo's approach line, high
    /// enough to come down from there along the shaft's line
    /// ([`crate::geometry::descent_start`]). The trip is made only when it
    /// stays out of the view: the check's other frames must not see the tip.
    fn look_ahead(&mut self, predicted_focus: f64) -> Result<(), StepError> {
        let (Some(cal), Some(offset)) = (self.calibration, self.tip_focus_offset) else {
            return Ok(());
        };
        let look = self.detect_here()?;
        if let Ok(embryos) = &look.found {
            self.emit(&Event::Detections {
                frame_seq: look.seq,
                embryos,
            });
        }
        let first = look.found.as_ref().ok().and_then(|e| self.first_approach(e));
        self.early_look = Some(look);
        let Some(a) = first else {
            return Ok(());
        };
        let size = (self.frame.width as f64, self.frame.height as f64);
        let margin = self.cfg.tip_roi_px as f64;
        let Some(out) = exit_along([a.0, a.1], self.cfg.pipette.axis(), size, margin) else {
            return Ok(());
        };
        let pos = self.manip_position()?;
        let now = cal.map.to_px([pos[0], pos[1]]);
        let inner = margin - 1.0;
        let (lo, hi) = ((-inner, -inner), (size.0 + inner, size.1 + inner));
        if segment_meets_rect((now[0], now[1]), (out[0], out[1]), lo, hi) {
            return Ok(());
        }
        let (Some(xy), Some(end)) = (cal.map.to_um(out), cal.map.to_um([a.0, a.1])) else {
            return Ok(());
        };
        // High enough for the descent whatever the check refines (within a fine step).
        let z = predicted_focus - offset;
        let run = (xy[0] - end[0]).hypot(xy[1] - end[1]);
        let rise = run * self.cfg.pipette.elevation_deg.to_radians().tan() + self.cfg.fine_um;
        // Where the descent from there leaves the unseen outside of the view
        // it must still clear the tallest embryo that could be there.
        let seen_run = exit_along([a.0, a.1], self.cfg.pipette.axis(), size, 0.0)
            .and_then(|e| cal.map.to_um(e))
            .map_or(0.0, |e| (e[0] - end[0]).hypot(e[1] - end[1]));
        let blind = if seen_run > 1.0 {
            (self.unseen_top_um() + self.cfg.fine_um) * run / seen_run
        } else {
            0.0
        };
        let height = (z + rise.max(blind))
            .max(z + self.cfg.pipette.lift_um)
            .max(pos[2]);
        let target = [xy[0], xy[1], height];
        if !self.reachable(target) {
            return Ok(());
        }
        self.start_manip(target)
    }

    /// The approach point of the first embryo the field's visit would inject.
    fn first_approach(&self, embryos: &[vision::Embryo]) -> Option<(f64, f64)> {
        let (w, h) = (self.frame.width, self.frame.height);
        let tip = self
            .last_tip
            .unwrap_or_else(|| entry_point(w, h, self.cfg.pipette.entry));
        let pip = &self.cfg.pipette;
        let e = visiting_order(embryos, tip, pip.axis(), pip.approach_margin_px)
            .into_iter()
            .map(|i| &embryos[i])
            .find(|e| !e.dead)?;
        let (t, _) = aim_point(e, self.cfg.target)?;
        let a = approach_through(e, t, pip.axis_deg, pip.approach_margin_px);
        self.trackable(a).then_some(a)
    }

    /// Starts the raised tip out of the view (calibrated rigs only), so the
    /// field's autofocus sees the sample and not the pipette. The tip goes
    /// back along the pipette's axis only as far as it takes to leave the
    /// frame by a margin (its shaft lies further out still): every
    /// micrometre of this trip is made twice, out now and back for the next
    /// embryo.
    fn park(&mut self) -> Result<(), StepError> {
        let (Some(cal), Some(z)) = (self.calibration, self.working_z()) else {
            return Ok(());
        };
        let pos = self.manip_position()?;
        let tip = cal.map.to_px([pos[0], pos[1]]);
        let size = (self.frame.width as f64, self.frame.height as f64);
        // The raised tip is blurred: keep its halo clear of the frame too.
        let margin = self.cfg.tip_roi_px as f64;
        let Some(out) = exit_along(tip, self.cfg.pipette.axis(), size, margin) else {
            return Ok(());
        };
        let Some(xy) = cal.map.to_um(out) else {
            return Ok(());
        };
        let high = pos[2].max(z + self.cfg.pipette.lift_um);
        if self.reachable([xy[0], xy[1], high]) {
            if (high - pos[2]).abs() > 1e-6 {
                self.move_manip([pos[0], pos[1], high])?;
            }
            // Started only: the caller waits for it before the view is used.
            self.start_manip([xy[0], xy[1], high])?;
        }
        Ok(())
    }

    /// Raises the pipette by the travel lift (clear of every embryo).
    pub(crate) fn lift(&mut self) -> Result<(), StepError> {
        let pos = self.manip_position()?;
        let z = self
            .working_z()
            .map_or(pos[2], |w| w + self.cfg.pipette.lift_um)
            .max(pos[2]);
        if (z - pos[2]).abs() > 1e-6 {
            self.move_manip([pos[0], pos[1], z])?;
        }
        Ok(())
    }

    /// The manipulator z that puts the tip in the current focal plane.
    pub(crate) fn working_z(&self) -> Option<f64> {
        Some(self.focus_z? - self.tip_focus_offset?)
    }

    /// Finds how far above the sample's focus the tip stands, without
    /// moving the pipette: the objective searches upward from the sample's
    /// focus `focus_z` for the plane where the tip's template matches best,
    /// then refines it by the sharpness of the tip's region
    /// ([`Job::sharpen_tip_focus`]).
    /// The tip is sharp only in its own plane, and the sample is blurred
    /// there, so the match follows the tip whatever lies beneath it.
    /// Leaves the tip where the operator put it and the objective back at
    /// `focus_z`; the working plane is then known ([`Job::working_z`]).
    /// A tip found within a fine step of the sample's plane, or one whose
    /// best matches wander, is refused ([`judge`]).
    ///
    /// Searching with the pipette instead would lower the glass, half a
    /// millimetre and more, beside embryos it cannot yet see.
    fn tip_to_focus(&mut self, focus_z: f64) -> Result<(), StepError> {
        let pos = self.manip_position()?;
        let (found, samples) = self.tip_focus_search(focus_z)?;
        let z = judge(found, &samples, focus_z, self.cfg.tip_fine_um)?;
        let z = self.sharpen_tip_focus(z, focus_z, &samples)?;
        self.move_focus(z)?;
        self.grab()?;
        let min = self.cfg.tip_min_score;
        if self.find_tip(None, 0, min)?.is_none() {
            return Err(StepError::TipLost { min_score: min });
        }
        self.tip_focus_offset = Some(z - pos[2]);
        self.move_focus(focus_z)?;
        self.log(
            Level::Info,
            &format!(
                "pipette tip in focus with the objective at z {z:.1} um, {:.0} um above the sample's focus: \
                 its working plane is manipulator z {:.1} um",
                z - focus_z,
                pos[2] - (z - focus_z)
            ),
        );
        Ok(())
    }

    /// Refines the tip's plane `z` found by the template match: the match
    /// of a blurred tip falls off slowly and unevenly, so its peak can lie
    /// a few fine steps from the tip's focus. Near `z` the sample (in focus
    /// at `focus_z`, further down) is blurred away, and the sharpness of
    /// the region around the tip follows the tip alone: a search over
    /// `z` +/- 3 fine steps, kept a fine step above the sample, scored by
    /// it. Returns `z` unchanged when that search finds no peak.
    fn sharpen_tip_focus(&mut self, z: f64, focus_z: f64, samples: &[TipSample]) -> Result<f64, StepError> {
        let Some(tip) = samples
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .and_then(|s| s.2)
        else {
            return Ok(z);
        };
        let fine = self.cfg.tip_fine_um;
        let (lo, hi) = self.cfg.focus_range_um;
        let floor = if z > focus_z { focus_z + fine } else { lo };
        let mut cfg = AutofocusConfig::new((z - 3.0 * fine).max(floor).max(lo), (z + 3.0 * fine).min(hi));
        cfg.start_um = cfg.min_um;
        cfg.coarse_um = fine;
        cfg.fine_um = fine / 4.0;
        cfg.frame_budget = self.cfg.focus_frame_budget;
        let Ok(mut search) = AutofocusSearch::new(cfg) else {
            return Ok(z);
        };
        let roi = self.tip_roi(tip);
        drive_plan_scored(
            &mut self.focus_scope()?,
            &mut search,
            FocusAxis::Pipette,
            |_, frame| Ok(vision::brenner(&frame.view()?.clipped(roi)) as f64),
        )?;
        Ok(match search.outcome() {
            Some(AutofocusOutcome::Focused { z_um, .. }) => *z_um,
            _ => z,
        })
    }

    /// The region scored for the tip's sharpness: a square reaching back up the pipette.
    fn tip_roi(&self, tip: (f64, f64)) -> vision::Rect {
        let side = self.cfg.tip_roi_px as f64;
        let (ax, ay) = self.cfg.pipette.axis();
        let cx = tip.0 + ax * side / 4.0;
        let cy = tip.1 + ay * side / 4.0;
        let x = (cx - side / 2.0).max(0.0) as usize;
        let y = (cy - side / 2.0).max(0.0) as usize;
        vision::Rect::new(x, y, self.cfg.tip_roi_px, self.cfg.tip_roi_px)
    }

    /// The two-phase search of the objective over the heights the tip may
    /// stand at above the sample's focus `focus_z`
    /// ([`crate::config::JobConfig::tip_focus_search`]), each frame scored by
    /// the tip's template match: the objective z that focuses the tip, or
    /// why there is none; and every frame's (z, score, where the match was).
    #[allow(clippy::type_complexity)]
    fn tip_focus_search(
        &mut self,
        focus_z: f64,
    ) -> Result<(Result<f64, NoFocusReason>, Vec<TipSample>), StepError> {
        let cfg = self.cfg.tip_focus_search(focus_z);
        let mut search = AutofocusSearch::new(cfg).map_err(|e| StepError::Config {
            reason: e.to_string(),
        })?;
        let mut samples = Vec::new();
        let (mut scope, finder) = self.focus_scope_and_finder()?;
        drive_plan_scored(&mut scope, &mut search, FocusAxis::Pipette, |z, frame| {
            let best = finder.find(&frame.view()?, -1.0)?;
            // (1 + NCC) / 2 stays positive, as a focus score does.
            let score = best.as_ref().map_or(0.0, |m| (1.0 + m.score) / 2.0);
            samples.push((z, score, best.map(|m| m.tip)));
            Ok(score)
        })?;
        let outcome = match search.outcome() {
            Some(AutofocusOutcome::Focused { z_um, .. }) => Ok(*z_um),
            Some(AutofocusOutcome::NoFocus { reason, .. }) => Err(*reason),
            None => Err(NoFocusReason::BudgetSpent),
        };
        Ok((outcome, samples))
    }

    /// Known moves around the current position, the tip found in each frame,
    /// and a least-squares affine fit; refused when the residual is too large.
    pub(crate) fn calibrate(&mut self) -> Result<(), StepError> {
        // The frames of the tip at its calibration places also show its shaft.
        self.shaft_frames = Some(ShaftFrames::default());
        let done = self.calibrate_map();
        if let Some(frames) = self.shaft_frames.take() {
            if done.is_ok() {
                self.measure_shaft(frames);
            }
        }
        done
    }

    fn calibrate_map(&mut self) -> Result<(), StepError> {
        if let Some(prior) = self.loaded_calibration.take() {
            match self.check_loaded(&prior)? {
                Ok(cal) => {
                    self.log(
                        Level::Info,
                        &format!(
                            "calibration from the rig file kept: checked at 3 fresh points, largest residual \
                             {:.2} px after a ({:.1}, {:.1}) px offset",
                            cal.max_px,
                            cal.map.t[0] - prior.map.t[0],
                            cal.map.t[1] - prior.map.t[1]
                        ),
                    );
                    self.emit(&Event::Calibration(&cal));
                    self.calibration = Some(cal);
                    return Ok(());
                }
                Err(why) => self.log(
                    Level::Warn,
                    &format!("calibration from the rig file failed its 3-point check ({why}): refitting"),
                ),
            }
        }
        let pattern = calibration_pattern([0.0, 0.0], self.cfg.calib_span_um);
        let pairs = self.sight_raised(&pattern)?;
        let pairs: Vec<([f64; 2], [f64; 2])> = pairs
            .into_iter()
            .filter_map(|(p, seen)| seen.map(|t| (p, t)))
            .collect();
        // The pattern visits its centre first and last: the tip must come back.
        if let (Some(first), Some(last)) = (pairs.first(), pairs.last()) {
            let (a, b) = (first.1, last.1);
            let gap = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            if pairs.len() >= 2 && first.0 == last.0 && gap > 2.0 * self.cfg.calib_max_rms_px {
                return Err(StepError::Calibration {
                    reason: format!(
                        "calibration failed: the tip came back {gap:.1} px from where it started at the same \
                         manipulator position (backlash or slip): too much residual"
                    ),
                });
            }
        }
        let cal =
            fit_affine_robust(&pairs, self.cfg.calib_max_rms_px, 2).map_err(|e| StepError::Calibration {
                reason: e.to_string(),
            })?;
        // The optics say how many pixels a micrometre is: a fit far from it tracked something else.
        let expected = 1.0 / self.cfg.um_per_px;
        let ratio = cal.map.px_per_um() / expected;
        if !(0.5..=2.0).contains(&ratio) {
            return Err(StepError::Calibration {
                reason: format!(
                    "calibration failed: scale {:.3} px/um is far from the optics' {expected:.3} px/um",
                    cal.map.px_per_um()
                ),
            });
        }
        self.emit(&Event::Calibration(&cal));
        self.log(
            Level::Info,
            &format!(
                "calibrated: {:.4} px/um, rotation {:.2} deg, residual {:.2} px RMS over {} points",
                cal.map.px_per_um(),
                cal.map.rotation_deg(),
                cal.rms_px,
                cal.samples
            ),
        );
        self.calibration = Some(cal);
        Ok(())
    }

    /// Moves the tip, raised the travel lift above the working plane with
    /// the objective following it, to each offset of `offsets` (um) from
    /// where it stands, and finds it there; back over where it was
    /// afterwards, still raised (the job's next trips start from the travel
    /// height), the objective back where it was.
    /// Returns each manipulator x, y with the tip seen there (`None`: not
    /// found, logged); when the tip is not seen at the first offset, that
    /// one alone.
    ///
    /// Raised, the tip stays sharp, it cannot touch an embryo, and the
    /// blurred embryos cannot be mistaken for it; the x, y map does not
    /// depend on the height.
    #[allow(clippy::type_complexity)]
    fn sight_raised(&mut self, offsets: &[[f64; 2]]) -> Result<Vec<([f64; 2], Option<[f64; 2]>)>, StepError> {
        let pos = self.manip_position()?;
        let min = self.cfg.tip_min_score;
        let focus0 = self.focus_position()?;
        // The objective z that focuses the tip at manipulator z `z`.
        let offset = self.tip_focus_offset.unwrap_or(focus0 - pos[2]);
        let high = self
            .working_z()
            .map_or(pos[2], |w| w + self.cfg.pipette.lift_um)
            .max(pos[2]);
        let seen_at = |z: f64| z + offset <= self.cfg.focus_range_um.1;
        let z = if self.reachable([pos[0], pos[1], high]) && seen_at(high) {
            high
        } else {
            pos[2]
        };
        if z > pos[2] {
            self.move_manip([pos[0], pos[1], z])?;
        }
        if (z + offset - focus0).abs() > 1e-6 {
            self.move_focus(z + offset)?;
        }
        let mut seen = Vec::new();
        for o in offsets {
            let p = [pos[0] + o[0], pos[1] + o[1]];
            self.move_manip([p[0], p[1], z])?;
            self.grab()?;
            let tip = self.find_tip(None, 0, min)?.map(|m| [m.tip.0, m.tip.1]);
            if let (Some(keep), Some(t)) = (self.shaft_frames.as_mut(), tip) {
                keep.offer(&self.frame, (t[0], t[1]), self.cfg.pipette.axis());
            }
            if tip.is_none() {
                self.log(
                    Level::Warn,
                    &format!("calibration: no tip at ({:.0}, {:.0}) um", p[0], p[1]),
                );
            }
            let first_unseen = seen.is_empty() && tip.is_none();
            seen.push((p, tip));
            if first_unseen {
                // Not even where it stands: no move away from here would
                // be seen either (the moves are blind without the tip).
                break;
            }
        }
        self.move_manip([pos[0], pos[1], z])?;
        if (z + offset - focus0).abs() > 1e-6 {
            self.move_focus(focus0)?;
        }
        Ok(seen)
    }

    /// Checks a calibration from an earlier run at 3 fresh points (here,
    /// and one span along each manipulator axis): the tip may have moved in
    /// its holder since (a common offset, corrected up to `recheck_max_px`),
    /// but the map's scale and rotation must still explain every point
    /// within `calib_check_max_px`. Returns the calibration with the offset
    /// corrected, or why it failed.
    fn check_loaded(&mut self, prior: &Calibration) -> Result<Result<Calibration, String>, StepError> {
        let s = self.cfg.calib_span_um;
        let seen = self.sight_raised(&[[0.0, 0.0], [s, 0.0], [0.0, s]])?;
        let mut resid = Vec::new();
        for (p, tip) in &seen {
            let Some(t) = tip else {
                return Ok(Err(format!("no tip seen at ({:.0}, {:.0}) um", p[0], p[1])));
            };
            let q = prior.map.to_px(*p);
            resid.push([t[0] - q[0], t[1] - q[1]]);
        }
        let n = resid.len() as f64;
        let off = resid
            .iter()
            .fold([0.0, 0.0], |m, r| [m[0] + r[0] / n, m[1] + r[1] / n]);
        let shift = off[0].hypot(off[1]);
        if shift > self.cfg.recheck_max_px {
            return Ok(Err(format!(
                "the tip is {shift:.1} px from where the map puts it (at most {:.1} px is corrected)",
                self.cfg.recheck_max_px
            )));
        }
        let left: Vec<f64> = resid
            .iter()
            .map(|r| (r[0] - off[0]).hypot(r[1] - off[1]))
            .collect();
        let max_px = left.iter().copied().fold(0.0, f64::max);
        if max_px > self.cfg.calib_check_max_px {
            return Ok(Err(format!(
                "residual {max_px:.2} px after the offset, more than the {:.2} px allowed",
                self.cfg.calib_check_max_px
            )));
        }
        let mut map = prior.map;
        map.t[0] += off[0];
        map.t[1] += off[1];
        let rms_px = (left.iter().map(|r| r * r).sum::<f64>() / n).sqrt();
        Ok(Ok(Calibration {
            map,
            rms_px,
            max_px,
            samples: seen.len(),
        }))
    }

    /// Fills a skipped row.
    pub(crate) fn skip(&mut self, mut row: EmbryoReport, reason: String) {
        self.log(Level::Info, &format!("embryo {}: skipped: {reason}", row.index));
        row.outcome = Outcome::Skipped { reason };
        self.push_row(row);
    }
}

/// Where a point leaving `p` along the unit direction `d` first lies `margin`
/// px outside a `size` (w, h) frame; `None` when `p` is out that far already
/// (or `d` is not a direction).
fn exit_along(p: [f64; 2], d: (f64, f64), size: (f64, f64), margin: f64) -> Option<[f64; 2]> {
    let (lo, hi) = ((-margin, -margin), (size.0 + margin, size.1 + margin));
    if !(p[0] > lo.0 && p[0] < hi.0 && p[1] > lo.1 && p[1] < hi.1) {
        return None;
    }
    // Inside the widened frame the ray leaves through the nearest side ahead of it.
    let ahead = |v: f64, from: f64, low: f64, high: f64| {
        if v > 1e-9 {
            (high - from) / v
        } else if v < -1e-9 {
            (low - from) / v
        } else {
            f64::INFINITY
        }
    };
    let t = ahead(d.0, p[0], lo.0, hi.0).min(ahead(d.1, p[1], lo.1, hi.1));
    t.is_finite().then(|| [p[0] + d.0 * t, p[1] + d.1 * t])
}

#[cfg(test)]
mod tests {
    use super::exit_along;

    #[test]
    fn the_parking_point_is_just_outside_the_frame_along_the_axis() {
        let size = (1280.0, 1024.0);
        let right = exit_along([800.0, 500.0], (1.0, 0.0), size, 100.0).expect("inside");
        assert!((right[0] - 1380.0).abs() < 1e-9 && (right[1] - 500.0).abs() < 1e-9);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        // Leaves through the top before the right side.
        let up = exit_along([1000.0, 50.0], (s, -s), size, 10.0).expect("inside");
        assert!((up[1] + 10.0).abs() < 1e-9 && (up[0] - 1060.0).abs() < 1e-9);
        let left = exit_along([300.0, 500.0], (-1.0, 0.0), size, 50.0).expect("inside");
        assert!((left[0] + 50.0).abs() < 1e-9);
        assert_eq!(
            exit_along([1500.0, 500.0], (1.0, 0.0), size, 100.0),
            None,
            "out already"
        );
        assert_eq!(
            exit_along([500.0, 500.0], (0.0, 0.0), size, 100.0),
            None,
            "no direction"
        );
    }
}
