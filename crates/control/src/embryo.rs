//! One embryo: re-check the map's offset on the tip, travel (raised) to the
//! approach point beside the embryo, servo onto it, push through the chorion
//! along the pipette's axis to the yolk target with visual correction,
//! inject, and withdraw the way it came. Where that path in the working
//! plane would press a neighbour (touching embryos along the pipette's
//! axis), the tip comes down the pipette's own line from above instead, so
//! the shaft passes over the neighbour; where neither is clear the embryo
//! is skipped, the neighbour named.

use clock::{Clock, Nanos};
use rig::{Camera, FocusDrive, Injector, Manipulator, Stage};
use vision::Embryo;

use crate::calibrate::Calibration;
use crate::config::Target;
use crate::dish::unlooked;
use crate::fault::{Device, StepError};
use crate::field::FieldFocus;
use crate::geometry::{
    aim_point, approach_through, descent_start, dist, in_view, leaves_body_at, line_points, path_meets,
    up_the_shaft, yolk_aims, Body,
};
use crate::job::{Job, Sightings};
use crate::report::{EmbryoReport, Outcome};
use crate::sink::{Event, Level};
use crate::state::State;

type Fatal = (State, StepError);

/// Where the tip was seen, with the manipulator position it was seen at.
type Sighting = ((f64, f64), [f64; 3]);

/// What the ramps of one manipulator move cost, s: the MP-285 takes about
/// 0.1 s to reach its top speed and as long to stop (the simulator's
/// timing table); the path planner weighs a move's count by it.
const MOVE_RAMP_S: f64 = 0.1;

/// How far (um) the pipette keeps from an embryo it is not working on.
pub(crate) const CLEARANCE_UM: f64 = 20.0;

/// How far (um) the servo's own moves about a planned path (a correction,
/// a probe) keep from an embryo it is not working on: half the plan's
/// [`CLEARANCE_UM`]. A correction of a few um, made once the map's offset
/// is measured again on the tip, may use some of the margin the plan kept
/// for that offset; a probe that lowers the shaft tens of um may not.
pub(crate) const SERVO_CLEARANCE_UM: f64 = 0.5 * CLEARANCE_UM;

/// Step (um) at which a planned path's poses are checked.
const PATH_STEP_UM: f64 = 10.0;

/// How deep (a fraction of its radius) a chorion cut by a view's border
/// reaches into the view when the detector reports it: the detector needs
/// 12 % of its perimeter in view, about 0.07 of the radius deep; twice
/// that and more is taken (vision's `detect_partial` test holds every
/// altsim chorion cut 0.15-0.3 of a radius deep).
const HIDDEN_SHOWS: f64 = 0.15;

/// The heights (fractions of the travel lift above the working plane) tried
/// for a trip between two embryos of one field, lowest first; the full lift
/// is the last resort.
const LOW_TRAVEL: [f64; 7] = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75];

/// The heights (fractions of the yolk's radius above the working plane)
/// tried for an aim at the yolk's centre when the pipette's line to it in
/// the working plane meets a neighbour: a tip higher in the yolk has its
/// shaft higher over what lies up the line. Half the radius leaves the
/// yolk's section there 0.87 of its radius wide, the servo's tolerance and
/// the focus's error well inside.
const RAISED_AIMS: [f64; 4] = [0.125, 0.25, 0.375, 0.5];

/// Where a trip below the lift ([`Job::low_way`]) ends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Arrival {
    /// Down onto this manipulator position in the working plane.
    Above([f64; 3]),
    /// Onto the pipette's line between `entry` and `top` (manipulator um),
    /// at the crossing's height.
    OnLine { entry: [f64; 3], top: [f64; 3] },
}

/// How the tip goes into an embryo.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Insertion {
    /// In the working plane, from the approach point (px) beside the chorion.
    Level { approach: (f64, f64) },
    /// Down the pipette's own line: from `top` (at the travel height) to
    /// `entry` (just outside the chorion), then through it (manipulator um)
    /// to the target `rise_um` above the working plane.
    Axial {
        top: [f64; 3],
        entry: [f64; 3],
        rise_um: f64,
    },
}

/// Distance between two points in space.
fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Extra frames grabbed at the target when the tip is not seen in the first.
const UNSEEN_LOOKS: usize = 2;

/// The share of the seen error the next correction takes out. An error
/// that flips side after a full correction is a limit cycle (the match's
/// bias changes with where the tip sits, as inside the yolk): the
/// correction is halved so the tip settles instead of jumping across.
fn servo_gain(last: Option<(f64, f64)>, now: (f64, f64)) -> f64 {
    match last {
        Some(d) if d.0 * now.0 + d.1 * now.1 < 0.0 => 0.5,
        _ => 1.0,
    }
}

/// The share of a commanded shift the match must follow to be taken as the
/// tip: match noise is a fraction of a pixel, a match on a static feature
/// follows none of it. (A match that slides further than the tip, as one
/// riding on the yolk's texture does, is [`servo_gain`]'s to damp.)
const FOLLOW_SHARE: f64 = 0.5;

/// How far (px) beyond the suspect feature's offset a probe takes the tip:
/// a feature out-scores the real tip only while the tip is within about
/// 15 px of it.
const PROBE_CLEAR_PX: f64 = 20.0;

/// Whether the match lags the manipulator: `predicted` is the shift the
/// calibrated map gives the commanded move, `seen` the match's; it lags
/// when it moved along the commanded shift by under [`FOLLOW_SHARE`] of it.
/// `None` when the commanded shift is under `min_px`, too small to tell.
fn lags(predicted: (f64, f64), seen: (f64, f64), min_px: f64) -> Option<bool> {
    let n = predicted.0.hypot(predicted.1);
    if n.is_nan() || n < min_px {
        return None;
    }
    let along = (seen.0 * predicted.0 + seen.1 * predicted.1) / n;
    Some(along < FOLLOW_SHARE * n)
}

/// Where to probe for the tip when the match near target `p` sits on a
/// feature at `suspect`: back along the pipette `axis` (away from the
/// target, the way the tip came) far enough that a search window of the
/// returned radius (px, half a side) about the probe point excludes the
/// feature, yet catches a tip the map misplaces by up to that much.
fn probe_plan(p: (f64, f64), suspect: (f64, f64), axis: (f64, f64)) -> ((f64, f64), usize) {
    let d = PROBE_CLEAR_PX + 2.0 * dist(p, suspect);
    let q = (p.0 + axis.0 * d, p.1 + axis.1 * d);
    (q, excluding_radius(q, suspect))
}

/// The half side (px) of a square search window about `centre` that leaves
/// out a feature at `feature`: under their distance over the square root
/// of two, with room for rounding.
fn excluding_radius(centre: (f64, f64), feature: (f64, f64)) -> usize {
    (0.5 * dist(centre, feature)).floor().max(1.0) as usize
}

/// How closely the servo must bring the tip to a point.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Accuracy {
    /// Within the servo tolerance, seen in the image.
    Closed,
    /// Within the tolerance when seen; when the tip is not seen (inside the
    /// yolk it can be hard to match) the calibrated map alone places it.
    ClosedOrMapped,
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
    /// Runs the whole sequence on one embryo; a failure of this embryo is
    /// reported in its row, a fatal one is returned for the safe stop.
    pub(crate) fn embryo(
        &mut self,
        index: usize,
        field: usize,
        (all, which): (&[Embryo], usize),
        focus: &FieldFocus,
        detect_ms: Option<f64>,
    ) -> Result<(), Fatal> {
        let e = &all[which];
        let t0 = self.now();
        let mut row = EmbryoReport::new(index, field);
        row.autofocus_ok = true;
        row.focus_z_um = Some(focus.z_um);
        row.autofocus_frames = focus.frames;
        row.axes_px = Some(e.axes);
        row.block = Some(e.block);
        row.param1 = Some(e.param1);
        row.detect_ms = detect_ms;
        row.target = self.cfg.target;
        row.angle_deg = Some(e.angle_deg);
        if e.dead {
            self.skip(row, "dead (opaque) embryo".into());
            return Ok(());
        }
        let mut target = match aim_point(e, self.cfg.target) {
            Some((t, false)) => t,
            Some((t, true)) => {
                let msg = format!("embryo {index}: no yolk outlined: aimed at the chorion's centre");
                self.log(Level::Warn, &msg);
                t
            }
            None => {
                let why = format!("no {} found in this embryo", self.cfg.target);
                self.skip(row, why);
                return Ok(());
            }
        };
        if !self.trackable(target) {
            let why = format!(
                "target ({:.0}, {:.0}) px is too near the frame's edge to see the tip there",
                target.0, target.1
            );
            row.target_px = Some(target);
            self.skip(row, why);
            return Ok(());
        }
        let s = self.cfg.um_per_px;
        // The whole embryos first, then those cut by the frame's border,
        // then those of other fields beyond the view.
        let mut others: Vec<Body> = (0..all.len())
            .filter(|&k| k != which)
            .map(|k| Body::of(&all[k], s))
            .collect();
        let whole = others.len();
        others.extend(self.partial.iter().map(|p| Body::around(p, s)));
        let seen = others.len();
        others.extend(self.beyond.iter().map(|u| u.body));
        let mut planned = self
            .plan_insertion(e, target, &others)
            .map_err(|err| (State::LocateTip, err))?;
        // A yolk has room to spare: off its centre, the pipette may pass
        // what it would touch on the way to the centre.
        if planned.is_err() && self.cfg.target == Target::Yolk {
            if let Some(yolk) = e.yolk {
                for t in yolk_aims(&yolk, self.cfg.pipette.axis()) {
                    if !self.trackable(t) {
                        continue;
                    }
                    let p = self
                        .plan_insertion(e, t, &others)
                        .map_err(|err| (State::LocateTip, err))?;
                    if p.is_ok() {
                        let msg = format!(
                            "embryo {index}: aimed at ({:.0}, {:.0}) px, {:.0} um off the yolk's centre, where \
                             the way in keeps clear of what the way to the centre would touch",
                            t.0,
                            t.1,
                            dist(t, target) * s
                        );
                        self.log(Level::Warn, &msg);
                        (target, planned) = (t, p);
                        break;
                    }
                }
            }
        }
        if let (Err(k), Some(yolk), Target::Yolk) = (planned, e.yolk, self.cfg.target) {
            let r = 0.5 * yolk.axes.0.min(yolk.axes.1) * s;
            for rise in RAISED_AIMS.map(|f| f * r) {
                let a = self
                    .axial_insertion(e, target, rise, &others)
                    .map_err(|err| (State::LocateTip, err))?;
                if let Some(a) = a {
                    let msg = format!(
                        "embryo {index}: aimed {rise:.0} um above the working plane in the yolk, where the \
                         shaft down the pipette's line keeps clear above what the aim in the plane would touch"
                    );
                    self.log(Level::Warn, &msg);
                    planned = Ok((a, Some(k)));
                    break;
                }
            }
        }
        let name = |k: usize| -> (String, (f64, f64)) {
            let at = (others[k].center.0 / s, others[k].center.1 / s);
            match (k.checked_sub(whole), k.checked_sub(seen)) {
                (None, _) => ("the embryo".to_string(), at),
                (Some(j), None) => (
                    "the embryo partly out of view".to_string(),
                    self.partial[j].center,
                ),
                (_, Some(j)) => (
                    format!("the embryo seen in field {}, out of view", self.beyond[j].field),
                    at,
                ),
            }
        };
        row.target_px = Some(target);
        let insertion = match planned {
            Ok((insertion, None)) => insertion,
            Ok((insertion, Some(k))) => {
                // A warning: the path relies on pipette.elevation_deg
                // being the real pipette's angle.
                let (what, at) = name(k);
                let msg = format!(
                    "embryo {index}: in the working plane the pipette would touch {what} at ({:.0}, {:.0}) \
                     px: inserted down the pipette's own line instead, its shaft clear above that one at \
                     the {} deg set for it",
                    at.0, at.1, self.cfg.pipette.elevation_deg
                );
                self.log(Level::Warn, &msg);
                insertion
            }
            Err(k) => {
                let (what, at) = name(k);
                let why = format!(
                    "on the way in the pipette (its tip, or its shaft at {} deg) would touch {what} at \
                     ({:.0}, {:.0}) px, in the working plane and down its own line: not injected, so that \
                     one is not pressed",
                    self.cfg.pipette.elevation_deg, at.0, at.1
                );
                self.skip(row, why);
                return Ok(());
            }
        };
        // The descent onto the approach point keeps clear of the target too.
        self.neighbours = others;
        self.target_full = Some(Body::of(e, s));
        self.neighbours.push(match insertion {
            Insertion::Level { approach } => Body::toward(e, approach, s),
            Insertion::Axial { .. } => Body::of(e, s),
        });
        self.sightings = Some(Sightings::default());
        self.yolk_inner = e
            .yolk
            .filter(|_| self.cfg.target == Target::Yolk)
            .map(|y| vision::Ellipse {
                axes: (0.5 * y.axes.0, 0.5 * y.axes.1),
                ..y
            });
        let steps = self.embryo_steps(index, &mut row, insertion, target, t0);
        (self.yolk_inner, self.target_full) = (None, None);
        if let Some(seen) = self.sightings.take() {
            row.tip_start_px = seen.first;
            row.tip_px = seen.last;
        }
        match steps {
            Ok(()) => {
                row.elapsed_s = self.now().saturating_sub(t0) as f64 * 1e-9;
                if row.injected {
                    row.outcome = Outcome::Injected;
                    self.log(Level::Info, &format!("embryo {index}: injected"));
                } else {
                    let reason = "fired with the tip not seen at the target (placed by the calibrated map): \
                                  not counted as injected"
                        .to_string();
                    self.log(Level::Warn, &format!("embryo {index}: unverified: {reason}"));
                    row.outcome = Outcome::Unverified { reason };
                }
                self.push_row(row);
                self.tip_lost_in_a_row = 0;
                Ok(())
            }
            Err((state, err)) => {
                let fatal = err.is_fatal();
                let lost = matches!(err, StepError::TipLost { .. });
                self.record_failure(row, state, &err, t0);
                if fatal {
                    return Err((state, err));
                }
                // Leave the embryo the way the pipette came, raised.
                self.enter(State::Withdraw, Some(index));
                if let Err(w) = self.withdraw_from(insertion) {
                    return Err((State::Withdraw, w));
                }
                self.tip_lost_in_a_row = if lost { self.tip_lost_in_a_row + 1 } else { 0 };
                if self.tip_lost_in_a_row >= 2 {
                    return Err((
                        state,
                        StepError::TipLost {
                            min_score: self.cfg.tip_min_score,
                        },
                    ));
                }
                Ok(())
            }
        }
    }

    fn embryo_steps(
        &mut self,
        index: usize,
        row: &mut EmbryoReport,
        insertion: Insertion,
        target: (f64, f64),
        t0: Nanos,
    ) -> Result<(), Fatal> {
        let Some(z) = self.working_z() else {
            return Err((
                State::LocateTip,
                StepError::NoFocus {
                    reason: crate::autofocus::NoFocusReason::Flat,
                },
            ));
        };
        let approach = match insertion {
            Insertion::Level { approach } => approach,
            Insertion::Axial { top, entry, rise_um } => {
                return self.axial_steps(index, row, (top, entry), (target, z, rise_um), t0)
            }
        };
        self.enter(State::LocateTip, Some(index));
        let near_edge = !self.trackable(approach);
        // Where the re-check saw the tip at the approach point, if it did.
        let mut at_approach = None;
        if near_edge {
            // The approach point is where the tip cannot be seen: check the map
            // above the embryo instead, raised clear of it with the focus raised alike.
            self.recheck_raised(target, z)
                .map_err(|e| (State::LocateTip, e))?;
        } else {
            // Beside the embryo, outside its chorion: lowering there is safe.
            self.travel_to(approach, z).map_err(|e| (State::LocateTip, e))?;
            at_approach = self.recheck_offset(z).map_err(|e| (State::LocateTip, e))?;
        }
        self.budget(t0).map_err(|e| (State::LocateTip, e))?;

        self.enter(State::Approach, Some(index));
        if near_edge {
            // The map, re-checked a moment ago, places the tip at the approach
            // point; the servo takes over once the tip is in view.
            self.travel_to(approach, z).map_err(|e| (State::Approach, e))?;
            let msg = format!("embryo {index}: approach point out of view, placed by the map");
            self.log(Level::Warn, &msg);
        } else if let Some(tip) = at_approach.filter(|&t| dist(t, approach) <= self.cfg.servo_tol_px) {
            // Seen within tolerance by the re-check: the servo's first look
            // would see the same, after a move of a fraction of a pixel.
            self.servo_report(index, 0, approach, tip);
        } else {
            self.servo(index, approach, z, Accuracy::Closed)
                .map_err(|e| (State::Approach, e))?;
        }
        self.budget(t0).map_err(|e| (State::Approach, e))?;

        self.enter(State::Penetrate, Some(index));
        // In through the chorion and back out at the penetration speed.
        let travel = self.cfg.manipulator_speed_um_s;
        self.set_speed(self.cfg.pipette.penetrate_speed_um_s.unwrap_or(travel))
            .map_err(|e| (State::Penetrate, e))?;
        let pts = match self.cfg.pipette.penetrate_step_um {
            Some(step) => line_points(approach, target, step * self.px_per_um()),
            None => vec![target],
        };
        for p in &pts[..pts.len().saturating_sub(1)] {
            let um = self.px_to_um(*p, z).map_err(|e| (State::Penetrate, e))?;
            self.move_manip(um).map_err(|e| (State::Penetrate, e))?;
            self.grab().map_err(|e| (State::Penetrate, e))?;
            if let Some(m) = self.track_near(*p).map_err(|e| (State::Penetrate, e))? {
                self.servo_report(index, 0, *p, m.tip);
            }
        }
        let seen = self
            .servo(index, target, z, Accuracy::ClosedOrMapped)
            .map_err(|e| (State::Penetrate, e))?;
        self.budget(t0).map_err(|e| (State::Penetrate, e))?;

        self.fire_and_withdraw(index, row, seen, Insertion::Level { approach })
    }

    /// Fires the injector with the tip at the target (`seen` there, or
    /// placed by the map) and takes the tip back out the way it came in.
    fn fire_and_withdraw(
        &mut self,
        index: usize,
        row: &mut EmbryoReport,
        seen: Option<(f64, f64)>,
        insertion: Insertion,
    ) -> Result<(), Fatal> {
        self.enter(State::Inject, Some(index));
        let (p, d) = (self.cfg.inject_pressure_kpa, self.cfg.inject_duration_ms);
        let r = self.rig.injector.pulse(p, d);
        self.drain_injector();
        self.emit(&Event::Injection {
            embryo: index,
            pressure_kpa: p,
            duration_ms: d,
            ok: r.is_ok(),
            tip_seen: seen.is_some(),
            tip_px: seen,
            target: self.cfg.target,
        });
        r.map_err(|e| (State::Inject, StepError::device(Device::Injector, &e)))?;
        row.fired = true;
        row.tip_seen = seen.is_some();
        row.injected = seen.is_some();

        self.enter(State::Withdraw, Some(index));
        // The frame for the record (the bolus in the yolk) is taken as the
        // tip starts back out: the camera works while the pipette moves.
        // The tip stays in the working plane beside the embryo: the next
        // trip rises only as high as its path needs ([`Job::travel_to`]),
        // and a stage move or the job's end raises it by the full lift.
        self.start_back_out(insertion).map_err(|e| (State::Withdraw, e))?;
        self.grab().map_err(|e| (State::Withdraw, e))?;
        self.set_speed(self.cfg.manipulator_speed_um_s)
            .map_err(|e| (State::Withdraw, e))?;
        self.wait_manip().map_err(|e| (State::Withdraw, e))?;
        Ok(())
    }

    /// The steps of an insertion down the pipette's own line: raised travel
    /// to `top` (the line at the travel height), down the line to `entry`
    /// (just outside the chorion) at the travel speed, through the chorion
    /// to the target pixel `rise` um above working plane `z` at the
    /// penetration speed with visual correction there, inject, and back up
    /// the line. A raised target is seen with the objective raised alike
    /// (the tip sharp where it works), and lowered back after.
    fn axial_steps(
        &mut self,
        index: usize,
        row: &mut EmbryoReport,
        (top, entry): ([f64; 3], [f64; 3]),
        (target, z, rise): ((f64, f64), f64, f64),
        t0: Nanos,
    ) -> Result<(), Fatal> {
        self.enter(State::LocateTip, Some(index));
        self.travel_onto_line((entry, top), z)
            .map_err(|e| (State::LocateTip, e))?;
        self.budget(t0).map_err(|e| (State::LocateTip, e))?;

        self.enter(State::Approach, Some(index));
        let focus0 = if rise > 0.0 {
            let f = self.focus_position().map_err(|e| (State::Approach, e))?;
            // Raised while the pipette goes down to the entry.
            self.defer_focus(f + rise);
            Some(f)
        } else {
            None
        };
        let steps = self
            .move_manip(entry)
            .map_err(|e| (State::Approach, e))
            .and_then(|()| self.axial_in_and_out(index, row, (top, entry), (target, z, rise), t0));
        if let Some(f) = focus0 {
            // Back to the working plane with the next move, whether the
            // insertion ended well or not.
            self.defer_focus(f);
        }
        steps
    }

    /// An axial insertion's part from the entry on ([`Job::axial_steps`]).
    fn axial_in_and_out(
        &mut self,
        index: usize,
        row: &mut EmbryoReport,
        (top, entry): ([f64; 3], [f64; 3]),
        (target, z, rise): ((f64, f64), f64, f64),
        t0: Nanos,
    ) -> Result<(), Fatal> {
        self.budget(t0).map_err(|e| (State::Approach, e))?;
        self.enter(State::Penetrate, Some(index));
        let travel = self.cfg.manipulator_speed_um_s;
        self.set_speed(self.cfg.pipette.penetrate_speed_um_s.unwrap_or(travel))
            .map_err(|e| (State::Penetrate, e))?;
        // The servo's first move goes from the entry to the target: down
        // the same line, through the chorion.
        let seen = self
            .servo(index, target, z + rise, Accuracy::ClosedOrMapped)
            .map_err(|e| (State::Penetrate, e))?;
        self.budget(t0).map_err(|e| (State::Penetrate, e))?;
        let insertion = Insertion::Axial {
            top,
            entry,
            rise_um: rise,
        };
        self.fire_and_withdraw(index, row, seen, insertion)
    }

    /// How the pipette goes into `embryo` to reach `target` past `others`:
    /// in the working plane when that way is clear, else down the pipette's
    /// own line (with the index of what the working plane would touch).
    /// `Err` with the index of what the working plane touches when neither
    /// way is clear.
    fn plan_insertion(
        &self,
        embryo: &Embryo,
        target: (f64, f64),
        others: &[Body],
    ) -> Result<Result<(Insertion, Option<usize>), usize>, StepError> {
        let pip = &self.cfg.pipette;
        let approach = approach_through(embryo, target, pip.axis_deg, pip.approach_margin_px);
        let Some(k) = self.shaft_path_meets(approach, target, others) else {
            return Ok(Ok((Insertion::Level { approach }, None)));
        };
        Ok(match self.axial_insertion(embryo, target, 0.0, others)? {
            Some(a) => Ok((a, Some(k))),
            None => Err(k),
        })
    }

    /// The insertion down the pipette's own line into `embryo` at pixel
    /// `target`, `rise` um above the working plane, when it keeps clear of
    /// `others`: the line from the travel
    /// height to the target, where every pose has the shaft on the final
    /// pose's ray ([`up_the_shaft`]), so that pose decides; outside the view
    /// the tip keeps above the tallest chorion the detector accepts; both
    /// ends within the envelope. `None` when it does not.
    fn axial_insertion(
        &self,
        embryo: &Embryo,
        target: (f64, f64),
        rise: f64,
        others: &[Body],
    ) -> Result<Option<Insertion>, StepError> {
        let (Some(z), s) = (self.working_z(), self.cfg.um_per_px) else {
            return Ok(None);
        };
        let pip = &self.cfg.pipette;
        let (axis, elevation) = (pip.axis(), pip.elevation_deg);
        let t = (target.0 * s, target.1 * s);
        let own = Body::of(embryo, s);
        let Some(s_in) = leaves_body_at([t.0, t.1, rise], axis, elevation, &own, CLEARANCE_UM) else {
            return Ok(None);
        };
        let s_top = ((pip.lift_um - rise) / elevation.to_radians().sin()).max(s_in);
        let up = |s_up: f64| {
            let p = up_the_shaft(t, axis, elevation, s_up);
            [p[0], p[1], p[2] + rise]
        };
        let (high, low) = (up(s_top), up(s_in));
        let end = [t.0, t.1, rise];
        if path_meets(high, end, &pip.shaft(), others, CLEARANCE_UM, PATH_STEP_UM).is_some()
            || self.blind_below_top(high, low)
        {
            return Ok(None);
        }
        let manip = |p: [f64; 3]| self.px_to_um((p[0] / s, p[1] / s), z + p[2]);
        let (top, entry) = (manip(high)?, manip(low)?);
        if !(self.reachable(top) && self.reachable(entry)) {
            return Ok(None);
        }
        Ok(Some(Insertion::Axial {
            top,
            entry,
            rise_um: rise,
        }))
    }

    /// The tip onto the pipette's line from `entry` up to `top` (manipulator
    /// um) over the working plane at `z`: from a tip below the lift, as low
    /// on the line as the way there allows ([`Job::low_way`]); else raised
    /// travel to `top`.
    fn travel_onto_line(&mut self, (entry, top): ([f64; 3], [f64; 3]), z: f64) -> Result<(), StepError> {
        let pos = self.manip_position()?;
        if self.low_trip(pos, Arrival::OnLine { entry, top }, z)? {
            return Ok(());
        }
        self.travel_high_to(top)
    }

    /// From a tip at `pos` below the lift over the working plane at `z`
    /// (by more than a micrometre: within it, the focus refined since the
    /// tip rose, the tip counts as raised), the moves of [`Job::low_way`]
    /// to `arrival`; false, with nothing moved, when the tip is raised or
    /// only the full lift is clear.
    fn low_trip(&mut self, pos: [f64; 3], arrival: Arrival, z: f64) -> Result<bool, StepError> {
        if pos[2] >= z + self.cfg.pipette.lift_um - 1.0 {
            return Ok(false);
        }
        let Some(legs) = self.low_way(pos, arrival, z)? else {
            return Ok(false);
        };
        for leg in legs {
            self.move_manip(leg)?;
        }
        Ok(true)
    }

    /// Raised travel to `top`, at or above the travel height: up to its
    /// height if the tip is lower, then straight there. Above the travel
    /// height every move is clear of the dish, and a straight move between
    /// two points there stays there: from higher up the tip comes down
    /// while it crosses.
    fn travel_high_to(&mut self, top: [f64; 3]) -> Result<(), StepError> {
        let pos = self.manip_position()?;
        if pos[2] < top[2] - 1e-6 {
            self.move_manip([pos[0], pos[1], top[2]])?;
        }
        self.move_manip(top)
    }

    /// Which of `bodies` the pipette meets on its way in from `approach` to
    /// `target` (px, in the working plane), within [`CLEARANCE_UM`].
    fn shaft_path_meets(&self, approach: (f64, f64), target: (f64, f64), bodies: &[Body]) -> Option<usize> {
        let s = self.cfg.um_per_px;
        let pip = &self.cfg.pipette;
        let (a, t) = (
            [approach.0 * s, approach.1 * s, 0.0],
            [target.0 * s, target.1 * s, 0.0],
        );
        path_meets(a, t, &pip.shaft(), bodies, CLEARANCE_UM, PATH_STEP_UM)
    }

    /// True when the whole template fits in the frame with the tip at `p`.
    pub(crate) fn trackable(&self, p: (f64, f64)) -> bool {
        let t = self.finder.template();
        let (ox, oy) = t.tip_offset();
        let (w, h) = (self.frame.width as f64, self.frame.height as f64);
        let (x0, y0) = (p.0 - ox as f64, p.1 - oy as f64);
        x0 >= 2.0 && y0 >= 2.0 && x0 + t.width() as f64 <= w - 2.0 && y0 + t.height() as f64 <= h - 2.0
    }

    fn budget(&self, t0: Nanos) -> Result<(), StepError> {
        let spent = self.now().saturating_sub(t0) as f64 * 1e-9;
        if spent > self.cfg.embryo_budget_s {
            return Err(StepError::OverBudget {
                budget_s: self.cfg.embryo_budget_s,
            });
        }
        Ok(())
    }

    fn px_per_um(&self) -> f64 {
        self.calibration
            .map_or(1.0 / self.cfg.um_per_px, |c| c.map.px_per_um())
    }

    /// The calibration in use; an error before the first one.
    fn current_calibration(&self) -> Result<Calibration, StepError> {
        self.calibration.ok_or_else(|| StepError::Calibration {
            reason: "no calibration".into(),
        })
    }

    /// The manipulator position that puts the tip at pixel `p` in plane `z`.
    fn px_to_um(&self, p: (f64, f64), z: f64) -> Result<[f64; 3], StepError> {
        let cal = self.current_calibration()?;
        let xy = cal.map.to_um([p.0, p.1]).ok_or_else(|| StepError::Calibration {
            reason: "the calibration cannot be inverted".into(),
        })?;
        Ok([xy[0], xy[1], z])
    }

    /// Tracks the tip near `p` in the current frame.
    fn track_near(&mut self, p: (f64, f64)) -> Result<Option<vision::TipMatch>, StepError> {
        let r = self.cfg.tip_track_radius_px;
        self.find_tip(Some(p), r, self.cfg.tip_min_score)
    }

    fn servo_report(&mut self, embryo: usize, iteration: usize, target: (f64, f64), tip: (f64, f64)) {
        self.emit(&Event::ServoError {
            embryo,
            iteration,
            target_px: target,
            tip_px: tip,
            error_px: dist(target, tip),
        });
    }

    /// Finds the tip where the map predicts it and corrects the map's offset;
    /// a drift larger than allowed means the map is stale: recalibrate.
    /// Returns where the tip was seen, `None` after a recalibration.
    fn recheck_offset(&mut self, z: f64) -> Result<Option<(f64, f64)>, StepError> {
        let pos = self.manip_position()?;
        if (pos[2] - z).abs() > 1.0 {
            // Raised from travel: the tip is sharp only in the working plane.
            self.move_manip([pos[0], pos[1], z])?;
        }
        let cal = self.current_calibration()?;
        let predicted = cal.map.to_px([pos[0], pos[1]]);
        self.grab()?;
        let radius = self.cfg.tip_track_radius_px + self.cfg.recheck_max_px as usize;
        let min = self.cfg.tip_min_score;
        let Some(m) = self.find_tip(Some((predicted[0], predicted[1])), radius, min)? else {
            return Err(StepError::TipLost { min_score: min });
        };
        let d = [m.tip.0 - predicted[0], m.tip.1 - predicted[1]];
        let drift = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if drift > self.cfg.recheck_max_px {
            self.log(
                Level::Warn,
                &format!("tip {drift:.1} px from where the map puts it: recalibrating"),
            );
            self.enter(State::Calibrate, None);
            return self.calibrate().map(|()| None);
        }
        if let Some(c) = self.calibration.as_mut() {
            c.map.t[0] += d[0];
            c.map.t[1] += d[1];
        }
        Ok(Some(m.tip))
    }

    /// The map re-checked with the tip raised above pixel `p` (which must be
    /// in view) and the objective raised by the same height.
    fn recheck_raised(&mut self, p: (f64, f64), z: f64) -> Result<(), StepError> {
        let lift = self.cfg.pipette.lift_um;
        let high = z + lift;
        // Seen raised, the tip is not where the servo starts from.
        let sightings = self.sightings.take();
        let um = self.px_to_um(p, high)?;
        let pos = self.manip_position()?;
        let focus0 = self.focus_position()?;
        // The objective rises while the pipette does, and comes back down
        // while it goes on to the approach point.
        self.defer_focus(focus0 + lift);
        let r = self
            .move_manip([pos[0], pos[1], pos[2].max(high)])
            .and_then(|()| self.move_manip(um))
            .and_then(|()| self.recheck_offset(high));
        // Whatever happened, the servo's sightings and the working plane's
        // focus come back.
        self.sightings = sightings;
        self.defer_focus(focus0);
        r.map(|_| ())
    }

    /// The tip to pixel `p` in plane `z`: from a tip below the lift (beside
    /// the embryo just injected), as low as the path allows ([`Job::low_way`]);
    /// else raised travel to above `p` and down, from a tip raised at least
    /// the lift down along the shaft's line ([`descent_start`]) where that
    /// is the quicker way.
    pub(crate) fn travel_to(&mut self, p: (f64, f64), z: f64) -> Result<(), StepError> {
        let um = self.px_to_um(p, z)?;
        let pos = self.manip_position()?;
        let high = z + self.cfg.pipette.lift_um;
        if self.low_trip(pos, Arrival::Above(um), z)? {
            return Ok(());
        }
        if pos[2] >= high - 1.0 {
            let elevation = self.cfg.pipette.elevation_deg;
            if let Some(q) = descent_start(pos, um, self.axis_um()?, elevation) {
                let ramp = MOVE_RAMP_S * self.cfg.manipulator_speed_um_s;
                let cruise = dist((pos[0], pos[1]), (q[0], q[1]));
                let diagonal = cruise + dist3(q, um) + ramp * if cruise > 1.0 { 2.0 } else { 1.0 };
                let square =
                    (pos[2] - high).abs() + dist((pos[0], pos[1]), (um[0], um[1])) + (high - z) + 3.0 * ramp;
                if diagonal < square && self.reachable(q) && self.descent_clear(q, um, p)? {
                    if cruise > 1.0 {
                        self.move_manip(q)?;
                    }
                    return self.move_manip(um);
                }
            }
        }
        if self.reachable([pos[0], pos[1], high]) && self.reachable([um[0], um[1], high]) {
            // Up to the travel height, unless already there or higher
            // (parked): from higher up the tip comes down while it crosses.
            if pos[2] < high - 1e-6 {
                self.move_manip([pos[0], pos[1], high])?;
            }
            self.move_manip([um[0], um[1], high])?;
        }
        self.move_manip(um)
    }

    /// The way below the travel lift from manipulator position `pos` to
    /// `arrival`, the working plane at `z`: up, across and (onto a point of
    /// the plane) down at the lowest of [`LOW_TRAVEL`] at which the pipette
    /// keeps clear of every embryo known ([`Job::neighbours`]) at every pose,
    /// the tip never out of view lower than an unseen embryo could reach.
    /// The way up is straight up or, when that is not clear (the tip beside
    /// the embryo just left), up the pipette's own line, which sweeps
    /// nothing its pose there does not occupy. The moves, none of zero
    /// length; `None` when only the full lift is clear.
    fn low_way(&self, pos: [f64; 3], arrival: Arrival, z: f64) -> Result<Option<Vec<[f64; 3]>>, StepError> {
        let cal = self.current_calibration()?;
        let s = self.cfg.um_per_px;
        let img = |m: [f64; 3]| self.model_um(&cal, m, z);
        let from = img(pos);
        let lift = self.cfg.pipette.lift_um;
        let shaft = self.cfg.pipette.shaft();
        // Only the way down onto the approach point may come as near the
        // embryo under way as its ball towards that point; up and across,
        // the tip may pass over it, and its whole chorion counts.
        let wide: Vec<Body> = match self.target_full {
            Some(full) => self
                .neighbours
                .iter()
                .map(|b| if b.center == full.center { full } else { *b })
                .collect(),
            None => self.neighbours.clone(),
        };
        let clear = |a: [f64; 3], b: [f64; 3], bodies: &[Body]| {
            path_meets(a, b, &shaft, bodies, CLEARANCE_UM, PATH_STEP_UM).is_none()
        };
        let e = self.cfg.pipette.elevation_deg.to_radians();
        for frac in LOW_TRAVEL {
            let h = (frac * lift).max(from[2]);
            if h >= lift - 1e-6 {
                break;
            }
            // Where the crossing at height h ends, and where the tip goes from there.
            let (over_um, end_um) = match arrival {
                Arrival::Above(um) => ([um[0], um[1], z + h], Some(um)),
                Arrival::OnLine { entry, top } => {
                    let f = (z + h - entry[2]) / (top[2] - entry[2]);
                    if !(0.0..=1.0).contains(&f) {
                        continue;
                    }
                    ([0, 1, 2].map(|i| entry[i] + f * (top[i] - entry[i])), None)
                }
            };
            let over = img(over_um);
            let run = (h - from[2]) / e.tan();
            let up_line = [from[0] + run * shaft.axis.0, from[1] + run * shaft.axis.1, h];
            for (top, checked) in [([from[0], from[1], h], true), (up_line, false)] {
                let mut legs = vec![(from, top), (top, over)];
                legs.extend(end_um.map(|m| (over, img(m))));
                let ok = (!checked || clear(from, top, &wide))
                    && clear(top, over, &wide)
                    && legs[2..].iter().all(|&(a, b)| clear(a, b, &self.neighbours))
                    && legs.iter().all(|&(a, b)| !self.blind_below_top(a, b));
                if !ok {
                    continue;
                }
                let top_um = self.px_to_um((top[0] / s, top[1] / s), z + h)?;
                let mut moves: Vec<[f64; 3]> = Vec::new();
                let mut at = pos;
                for m in [Some(top_um), Some(over_um), end_um].into_iter().flatten() {
                    if dist3(at, m) > 1e-6 {
                        moves.push(m);
                        at = m;
                    }
                }
                return Ok(Some(moves));
            }
        }
        Ok(None)
    }

    /// Move, look, correct: the tip brought onto pixel `p` within tolerance.
    /// Each sighting corrects the map's offset, so later targets start closer.
    /// Returns where the tip was seen within tolerance; with
    /// [`Accuracy::ClosedOrMapped`], `None` when the tip could not be seen
    /// at `p` in any of a few frames (the map alone placed it, logged at
    /// WARNING). The target itself is never returned as a tip.
    fn servo(
        &mut self,
        index: usize,
        p: (f64, f64),
        z: f64,
        acc: Accuracy,
    ) -> Result<Option<(f64, f64)>, StepError> {
        let tol = self.cfg.servo_tol_px;
        let mut last_err = f64::INFINITY;
        let mut last_dir: Option<(f64, f64)> = None;
        let mut last_seen: Option<Sighting> = None;
        // Whether a probe was made, and the map offset it verified.
        let (mut probed, mut verified): (bool, Option<[f64; 2]>) = (false, None);
        for it in 0..=self.cfg.servo_max_iter {
            let um = self.px_to_um(p, z)?;
            let mut tip = self.servo_step(index, it, p, z)?;
            if tip.is_none() && acc == Accuracy::ClosedOrMapped {
                // Each frame has its own noise: look again before giving up on
                // seeing it. Lost after a sighting (the tip going under the cell's
                // or the yolk's texture), the map that sighting corrected places it.
                for _ in 0..UNSEEN_LOOKS {
                    self.grab()?;
                    tip = self.track_near(p)?.map(|m| m.tip);
                    if let Some(t) = tip {
                        self.servo_report(index, it, p, t);
                        break;
                    }
                }
                if tip.is_none() {
                    self.log(
                        Level::Warn,
                        &format!(
                            "embryo {index}: tip not seen at the target in {} frames: placed by the map",
                            1 + UNSEEN_LOOKS
                        ),
                    );
                    return Ok(None);
                }
            }
            let Some(tip) = tip else {
                return Err(StepError::TipLost {
                    min_score: self.cfg.tip_min_score,
                });
            };
            if let Some((prev, prev_um)) = last_seen {
                let predicted = self.map_shift(prev_um, um)?;
                let seen = (tip.0 - prev.0, tip.1 - prev.1);
                if lags(predicted, seen, tol) == Some(true) {
                    let msg = format!(
                        "embryo {index}: a {:.1} px move shifted the tip's match {:.1} px: \
                         the match at ({:.1}, {:.1}) px does not follow the manipulator",
                        predicted.0.hypot(predicted.1),
                        seen.0.hypot(seen.1),
                        tip.0,
                        tip.1
                    );
                    self.log(Level::Warn, &msg);
                    if let Some(t) = verified {
                        // Back with the map the probe verified, the tip is
                        // looked for at the target with the feature kept out.
                        if let Some(c) = self.calibration.as_mut() {
                            c.map.t = t;
                        }
                        self.move_manip(self.px_to_um(p, z)?)?;
                        self.grab()?;
                        return self.narrow_look(index, p, tip, acc);
                    }
                    if !probed {
                        probed = true;
                        if let Some(seen_at) = self.probe(index, p, tip, z)? {
                            // Come back: the next move is checked from the probe's sighting.
                            last_seen = Some(seen_at);
                            last_dir = None;
                            verified = self.calibration.map(|c| c.map.t);
                            continue;
                        }
                    }
                    return self.not_followed(index, p, acc, false, dist(p, tip));
                }
            }
            last_err = dist(p, tip);
            if last_err <= tol {
                return Ok(Some(tip));
            }
            let dir = (tip.0 - p.0, tip.1 - p.1);
            self.correct_offset(p, tip, servo_gain(last_dir, dir));
            last_dir = Some(dir);
            last_seen = Some((tip, um));
        }
        // The target is the yolk, not its pixel: a tip last seen well inside
        // it is in it, however the servo hunted round the aim.
        if let (Accuracy::ClosedOrMapped, Some((tip, _)), Some(inner)) = (acc, last_seen, self.yolk_inner) {
            if inner.contains(tip) {
                let msg = format!(
                    "embryo {index}: the servo did not settle within {tol} px of the aim ({last_err:.1} px left \
                     after {} corrections), but the tip was seen at ({:.1}, {:.1}) px, in the yolk's inner half",
                    self.cfg.servo_max_iter, tip.0, tip.1
                );
                self.log(Level::Warn, &msg);
                return Ok(Some(tip));
            }
        }
        Err(StepError::NotConverged {
            iterations: self.cfg.servo_max_iter,
            error_px: last_err,
            tol_px: tol,
        })
    }

    /// The image shift the calibrated map gives a manipulator move.
    fn map_shift(&self, from: [f64; 3], to: [f64; 3]) -> Result<(f64, f64), StepError> {
        let cal = self.current_calibration()?;
        let (a, b) = (cal.map.to_px([from[0], from[1]]), cal.map.to_px([to[0], to[1]]));
        Ok((b[0] - a[0], b[1] - a[1]))
    }

    /// The match near `p` sits on a feature at `suspect` that does not follow
    /// the manipulator: the tip is moved back along the pipette's axis clear
    /// of it, looked for where the map predicts it there (the feature outside
    /// the search), and the map's offset corrected from that sighting.
    /// Returns the sighting with the manipulator position, `None` when the
    /// probe point is out of view or reach or the tip is not seen there.
    fn probe(
        &mut self,
        index: usize,
        p: (f64, f64),
        suspect: (f64, f64),
        z: f64,
    ) -> Result<Option<Sighting>, StepError> {
        let (q, radius) = probe_plan(p, suspect, self.cfg.pipette.axis());
        let um = self.px_to_um(q, z)?;
        if !self.trackable(q) || !self.reachable(um) {
            let msg = format!(
                "embryo {index}: probe point ({:.0}, {:.0}) px is out of view or reach: no probe",
                q.0, q.1
            );
            self.log(Level::Warn, &msg);
            return Ok(None);
        }
        if let Some(at) = self.move_meets(um)? {
            let msg = format!(
                "embryo {index}: the way to probe point ({:.0}, {:.0}) px brings the pipette within \
                 {SERVO_CLEARANCE_UM} um of the embryo at ({:.0}, {:.0}) px: no probe",
                q.0, q.1, at.0, at.1
            );
            self.log(Level::Warn, &msg);
            return Ok(None);
        }
        self.move_manip(um)?;
        self.grab()?;
        let Some(m) = self.find_tip(Some(q), radius, self.cfg.tip_min_score)? else {
            let msg = format!(
                "embryo {index}: probe: tip not seen within {radius} px of ({:.1}, {:.1}) px, {:.1} px back along the pipette",
                q.0,
                q.1,
                dist(p, q)
            );
            self.log(Level::Warn, &msg);
            return Ok(None);
        };
        let msg = format!(
            "embryo {index}: probe {:.1} px back along the pipette: tip seen {:.1} px from where the map puts it: offset corrected",
            dist(p, q),
            dist(q, m.tip)
        );
        self.log(Level::Info, &msg);
        self.correct_offset(q, m.tip, 1.0);
        Ok(Some((m.tip, um)))
    }

    /// With the map just verified, the tip is where it puts it, at `p`, but the
    /// match sits on a feature at `suspect`: the tip looked for in a window
    /// about `p` too small to hold the feature, and taken only as a peak
    /// inside the window (on its border the match is the feature's slope).
    fn narrow_look(
        &mut self,
        index: usize,
        p: (f64, f64),
        suspect: (f64, f64),
        acc: Accuracy,
    ) -> Result<Option<(f64, f64)>, StepError> {
        let radius = excluding_radius(p, suspect);
        let found = self.find_tip(Some(p), radius, self.cfg.tip_min_score)?;
        let inside = |m: (f64, f64)| (m.0 - p.0).abs().max((m.1 - p.1).abs()) < radius as f64 - 0.5;
        match found {
            Some(m) if dist(p, m.tip) <= self.cfg.servo_tol_px && inside(m.tip) => {
                let msg = format!(
                    "embryo {index}: the match at ({:.1}, {:.1}) px is {:.1} px from where the verified map puts the tip: \
                     tip seen {:.1} px from the target within {radius} px of it",
                    suspect.0,
                    suspect.1,
                    dist(p, suspect),
                    dist(p, m.tip)
                );
                self.log(Level::Info, &msg);
                Ok(Some(m.tip))
            }
            _ => {
                let msg = format!(
                    "embryo {index}: the match at ({:.1}, {:.1}) px is {:.1} px from where the verified map puts the tip \
                     and no tip within {radius} px of it",
                    suspect.0,
                    suspect.1,
                    dist(p, suspect)
                );
                self.log(Level::Warn, &msg);
                self.not_followed(index, p, acc, true, dist(p, suspect))
            }
        }
    }

    /// The match at `p` still does not follow the manipulator: the tip is not
    /// seen there. The map places it when it may (the target) or when a probe
    /// has just verified it nearby (the approach point); else the servo fails.
    fn not_followed(
        &mut self,
        index: usize,
        p: (f64, f64),
        acc: Accuracy,
        verified: bool,
        error_px: f64,
    ) -> Result<Option<(f64, f64)>, StepError> {
        let msg = match acc {
            Accuracy::ClosedOrMapped => {
                format!("embryo {index}: tip not seen at the target (its match does not follow): placed by the map")
            }
            Accuracy::Closed if verified => format!(
                "embryo {index}: tip not seen at ({:.0}, {:.0}) px (its match does not follow): \
                 placed by the map, verified nearby",
                p.0, p.1
            ),
            Accuracy::Closed => {
                return Err(StepError::NotConverged {
                    iterations: self.cfg.servo_max_iter,
                    error_px,
                    tol_px: self.cfg.servo_tol_px,
                });
            }
        };
        self.log(Level::Warn, &msg);
        Ok(None)
    }

    /// The tip seen at `tip` where the map put `target`: shift the map's
    /// offset by `gain` of the difference.
    fn correct_offset(&mut self, target: (f64, f64), tip: (f64, f64), gain: f64) {
        if let Some(c) = self.calibration.as_mut() {
            c.map.t[0] += gain * (tip.0 - target.0);
            c.map.t[1] += gain * (tip.1 - target.1);
        }
    }

    /// One iteration of the visual servo (the loop `servo` repeats, which
    /// then corrects the map's offset): the manipulator commanded so the
    /// calibrated map puts the tip on pixel `target_px` in plane `z_um`
    /// (envelope checked first), a frame grabbed, the tip tracked near the
    /// target and reported as iteration `iteration` of embryo `embryo`.
    /// Returns where the tip was seen, `None` when it was not. Public so the
    /// loop bench times the very step a run takes; needs a calibration
    /// ([`Job::set_calibration`] or the job's own).
    ///
    /// # Errors
    /// No calibration, a target outside the envelope, a device failure.
    pub fn servo_step(
        &mut self,
        embryo: usize,
        iteration: usize,
        target_px: (f64, f64),
        z_um: f64,
    ) -> Result<Option<(f64, f64)>, StepError> {
        let um = self.px_to_um(target_px, z_um)?;
        if let Some(at_px) = self.move_meets(um)? {
            return Err(StepError::ShaftBlocked { at_px });
        }
        self.move_manip(um)?;
        self.grab()?;
        let Some(m) = self.track_near(target_px)? else {
            return Ok(None);
        };
        self.servo_report(embryo, iteration, target_px, m.tip);
        Ok(Some(m.tip))
    }

    /// The centre (px) of the first embryo of the field other than the one
    /// under way ([`Job::neighbours`] but its last) that the pipette comes
    /// within [`SERVO_CLEARANCE_UM`] of on the straight move from where it stands
    /// to `to` (manipulator um), heights over the working plane; `None`
    /// when the move keeps clear, or no embryo is under way. The insertion's
    /// plan checked its path; this checks the servo's own moves about it: a
    /// correction, a probe back along the axis. A probe in the working
    /// plane from a tip that came down the pipette's line lowers the shaft
    /// by its length times the elevation's tangent, a millimetre up the line
    /// where a neighbour may lie just under it.
    fn move_meets(&mut self, to: [f64; 3]) -> Result<Option<(f64, f64)>, StepError> {
        let (Some(z), Some(cal)) = (self.working_z(), self.calibration) else {
            return Ok(None);
        };
        if self.neighbours.is_empty() {
            return Ok(None);
        }
        let from = self.manip_position()?;
        let others = &self.neighbours[..self.neighbours.len() - 1];
        let s = self.cfg.um_per_px;
        let shaft = self.cfg.pipette.shaft();
        let meets = path_meets(
            self.model_um(&cal, from, z),
            self.model_um(&cal, to, z),
            &shaft,
            others,
            SERVO_CLEARANCE_UM,
            PATH_STEP_UM,
        );
        Ok(meets.map(|k| (others[k].center.0 / s, others[k].center.1 / s)))
    }

    /// Manipulator position `m` (um) where the clearance model works: the
    /// tip's place in the image's axes in um (by `cal`), its height over
    /// the working plane at manipulator z `z`.
    fn model_um(&self, cal: &Calibration, m: [f64; 3], z: f64) -> [f64; 3] {
        let s = self.cfg.um_per_px;
        let p = cal.map.to_px([m[0], m[1]]);
        [p[0] * s, p[1] * s, m[2] - z]
    }

    /// Whether the straight descent from `q` to `um` (manipulator um), ending
    /// with the tip at pixel `p` in the working plane, keeps the pipette
    /// clear of the embryos of the field ([`Job::neighbours`], the target
    /// among them) at every pose.
    fn descent_clear(&self, q: [f64; 3], um: [f64; 3], p: (f64, f64)) -> Result<bool, StepError> {
        let cal = self.current_calibration()?;
        let s = self.cfg.um_per_px;
        let from = self.model_um(&cal, q, um[2]);
        let to = [p.0 * s, p.1 * s, 0.0];
        let pip = &self.cfg.pipette;
        let meets = path_meets(
            from,
            to,
            &pip.shaft(),
            &self.neighbours,
            CLEARANCE_UM,
            PATH_STEP_UM,
        );
        Ok(meets.is_none() && !self.blind_below_top(from, to))
    }

    /// Whether the tip, on the straight path `from` -> `to` (um in the
    /// image's axes, z above the working plane), is ever out of the view
    /// below the tallest chorion the detector accepts where an embryo could
    /// lie that neither this view nor another field's ([`Job::seen_areas`])
    /// showed: there no embryo is known, so none may be pressed.
    fn blind_below_top(&self, from: [f64; 3], to: [f64; 3]) -> bool {
        let s = self.cfg.um_per_px;
        let size = (self.frame.width, self.frame.height);
        let r_min = 0.5 * self.cfg.detect.diameter_um.0;
        (0..=50).any(|k| {
            let f = f64::from(k) / 50.0;
            let at = [0, 1, 2].map(|i| from[i] + f * (to[i] - from[i]));
            at[2] < self.unseen_top_um()
                && !in_view((at[0] / s, at[1] / s), size, 0.0)
                && unlooked(&self.seen_areas, (at[0], at[1]), r_min, HIDDEN_SHOWS * r_min)
        })
    }

    /// The height (um above the working plane) that clears any embryo the
    /// camera cannot see: the largest chorion the detector accepts, and the clearance.
    pub(crate) fn unseen_top_um(&self) -> f64 {
        0.5 * self.cfg.detect.diameter_um.1 + CLEARANCE_UM
    }

    /// The pipette's axis in the image (from the tip back up the shaft) as
    /// a unit direction in manipulator x, y, by the calibrated map.
    pub(crate) fn axis_um(&self) -> Result<(f64, f64), StepError> {
        let cal = self.current_calibration()?;
        let a = self.cfg.pipette.axis();
        let (o, t) = (
            cal.map.to_um([0.0, 0.0]),
            cal.map.to_um([100.0 * a.0, 100.0 * a.1]),
        );
        let (Some(o), Some(t)) = (o, t) else {
            return Err(StepError::Calibration {
                reason: "the calibration cannot be inverted".into(),
            });
        };
        let (dx, dy) = (t[0] - o[0], t[1] - o[1]);
        let n = dx.hypot(dy);
        Ok((dx / n, dy / n))
    }

    /// Straight back out to the approach point, then raised.
    fn withdraw_from(&mut self, insertion: Insertion) -> Result<(), StepError> {
        let back = self.start_back_out(insertion)?;
        self.raise_at(back)
    }

    /// Starts the tip straight back out along the insertion line: to the
    /// approach point in its own plane, or up the pipette's line to the
    /// entry; returns where it goes.
    fn start_back_out(&mut self, insertion: Insertion) -> Result<[f64; 3], StepError> {
        let back = match insertion {
            Insertion::Level { approach } => {
                let pos = self.manip_position()?;
                let z = self.working_z().unwrap_or(pos[2]);
                let xy = self.px_to_um(approach, z)?;
                [xy[0], xy[1], pos[2]]
            }
            Insertion::Axial { entry, .. } => entry,
        };
        self.start_manip(back)?;
        Ok(back)
    }

    /// Raises the tip at `back` (outside the chorion) by the lift, at the travel speed.
    fn raise_at(&mut self, back: [f64; 3]) -> Result<(), StepError> {
        self.set_speed(self.cfg.manipulator_speed_um_s)?;
        let z = self.working_z().unwrap_or(back[2]);
        let high = [back[0], back[1], back[2].max(z + self.cfg.pipette.lift_um)];
        if self.reachable(high) {
            self.move_manip(high)?;
        } else {
            self.wait_manip()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{excluding_radius, lags, probe_plan, servo_gain};
    use crate::geometry::dist;

    #[test]
    fn a_match_that_lags_the_commanded_move_is_flagged() {
        // Stuck on a static feature: 4.5 px commanded, 0.2 px seen.
        assert_eq!(lags((-4.5, 0.0), (-0.2, 0.0), 3.0), Some(true));
        // Moved across the commanded direction, not along it.
        assert_eq!(lags((0.0, 4.0), (3.0, 0.5), 3.0), Some(true));
        // Following with half a pixel of noise, in any direction.
        assert_eq!(lags((-4.5, 0.0), (-4.1, 0.3), 3.0), Some(false));
        assert_eq!(lags((0.0, 3.2), (0.4, 2.9), 3.0), Some(false));
        // Sliding further than commanded is not lagging (the gain damps it).
        assert_eq!(lags((-4.6, 0.0), (-9.9, -0.3), 3.0), Some(false));
        // A move under the minimum tells nothing.
        assert_eq!(lags((1.0, 0.5), (0.0, 0.0), 3.0), None);
        assert_eq!(lags((f64::NAN, 0.0), (0.0, 0.0), 3.0), None);
    }

    #[test]
    fn the_probe_window_excludes_the_feature_and_lies_up_the_shaft() {
        for deg in [0.0_f64, 37.0, 90.0, 135.0, 180.0, 250.0, 315.0] {
            let axis = (deg.to_radians().cos(), deg.to_radians().sin());
            for off in [(4.7, 0.0), (-3.0, 4.0), (0.0, -12.0), (8.0, 8.0)] {
                let p = (300.0, 200.0);
                let s = (p.0 + off.0, p.1 + off.1);
                let (q, r) = probe_plan(p, s, axis);
                let back = ((q.0 - p.0) * axis.0 + (q.1 - p.1) * axis.1) / dist(p, q);
                assert!((back - 1.0).abs() < 1e-9, "{deg} deg: the probe is up the shaft");
                let cheb = (s.0 - q.0).abs().max((s.1 - q.1).abs());
                assert!(cheb > r as f64 + 1.0, "{deg} deg {off:?}: feature in the window");
                assert!(
                    r >= 10,
                    "{deg} deg {off:?}: a {r} px window misses a misplaced tip"
                );
            }
        }
    }

    /// A 2-D servo model that is not the simulator's renderer: the tip goes
    /// where commanded plus a map error, and a static feature 4.7 px beside
    /// the target out-scores the tip whenever the tip is within 15 px of it
    /// and the feature is in the search window (a square of half side
    /// `radius` about the search point).
    struct Decoy {
        feature: (f64, f64),
        map_err: (f64, f64),
    }

    impl Decoy {
        fn tip(&self, commanded: (f64, f64)) -> (f64, f64) {
            (commanded.0 + self.map_err.0, commanded.1 + self.map_err.1)
        }
        fn look(&self, commanded: (f64, f64), near: (f64, f64), radius: f64) -> Option<(f64, f64)> {
            let inside = |p: (f64, f64)| (p.0 - near.0).abs().max((p.1 - near.1).abs()) <= radius;
            let tip = self.tip(commanded);
            if inside(self.feature) && dist(tip, self.feature) < 15.0 {
                return Some(self.feature);
            }
            inside(tip).then_some(tip)
        }
    }

    /// Servos the model onto the target (0, 0) with the pipette along +x;
    /// the map's offset is corrected from each sighting. With `check`, a
    /// match that lags a move sends the tip on a probe, the offset is
    /// corrected from the probe's sighting and the tip looked for at the
    /// target with the feature kept out of the window (the job does that
    /// once a correction after the probe lags too). Returns where the tip
    /// truly ends.
    fn servo_model(check: bool) -> (f64, f64) {
        let (tol, track) = (3.0, 60.0);
        let m = Decoy {
            feature: (4.7, 0.0),
            map_err: (-1.0, 0.5),
        };
        let p = (0.0, 0.0);
        // The map's offset: for pixel `p` it commands `p - off`.
        let mut off = (0.0, 0.0);
        let mut last: Option<((f64, f64), (f64, f64))> = None;
        let mut last_dir = None;
        for _ in 0..7 {
            let cmd = (p.0 - off.0, p.1 - off.1);
            let Some(seen) = m.look(cmd, p, track) else {
                break;
            };
            if let Some((prev, prev_cmd)) = last {
                let predicted = (cmd.0 - prev_cmd.0, cmd.1 - prev_cmd.1);
                let moved = (seen.0 - prev.0, seen.1 - prev.1);
                if check && lags(predicted, moved, tol) == Some(true) {
                    let (q, r) = probe_plan(p, seen, (1.0, 0.0));
                    let qcmd = (q.0 - off.0, q.1 - off.1);
                    let at_q = m.look(qcmd, q, r as f64).expect("the probe sees the tip");
                    off = (off.0 + at_q.0 - q.0, off.1 + at_q.1 - q.1);
                    // Back at the target with the verified map, looking with the feature kept out.
                    let cmd = (p.0 - off.0, p.1 - off.1);
                    let r = excluding_radius(p, seen) as f64;
                    let tip = m.look(cmd, p, r).expect("the tip is seen at the target");
                    assert!(dist(tip, p) <= tol, "seen {tip:?} off the target");
                    return m.tip(cmd);
                }
            }
            if dist(seen, p) <= tol {
                break;
            }
            let dir = (seen.0 - p.0, seen.1 - p.1);
            let g = servo_gain(last_dir, dir);
            off = (off.0 + g * dir.0, off.1 + g * dir.1);
            last_dir = Some(dir);
            last = Some((seen, cmd));
        }
        m.tip((p.0 - off.0, p.1 - off.1))
    }

    #[test]
    fn a_probe_clear_of_a_static_feature_brings_the_tip_onto_the_target() {
        let plain = servo_model(false);
        assert!(
            dist(plain, (0.0, 0.0)) > 3.0,
            "the plain servo walks the tip off: {plain:?}"
        );
        let checked = servo_model(true);
        assert!(dist(checked, (0.0, 0.0)) <= 0.5, "probed: {checked:?}");
    }

    /// A servo on a 1-D model that is not the simulator's: the tip moves
    /// exactly as commanded, but near the target its match slides twice as
    /// far as the tip does (as a match riding on a yolk feature can; seen in
    /// runs as 4 px moves that shifted the match by 8 px), with a tolerance
    /// of 3 px.
    fn settles(damped: bool) -> bool {
        let tol = 3.0;
        let mut tip: f64 = 2.0;
        let mut last = None;
        for _ in 0..7 {
            let seen = 2.0 * tip;
            if seen.abs() <= tol {
                return true;
            }
            let gain = if damped {
                servo_gain(last, (seen, 0.0))
            } else {
                1.0
            };
            tip -= gain * seen;
            last = Some((seen, 0.0));
        }
        false
    }

    #[test]
    fn an_error_that_flips_side_is_corrected_by_half() {
        assert_eq!(servo_gain(None, (4.0, 1.0)), 1.0);
        assert_eq!(servo_gain(Some((4.0, 1.0)), (3.0, 0.5)), 1.0, "same side: full");
        assert_eq!(servo_gain(Some((4.0, 1.0)), (-4.0, -1.0)), 0.5, "flipped: half");
        assert!(!settles(false), "full corrections cycle across the target");
        assert!(settles(true), "halved corrections settle within tolerance");
    }
}
