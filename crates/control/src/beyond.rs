//! The job's side of the dish beyond the view ([`crate::dish`]): the stage
//! map measured with two small stage moves on the first field holding a
//! whole embryo, the fields reordered so the pipette's side of each is seen
//! first, and every field's embryos kept as obstacles for the others.

use std::collections::VecDeque;

use clock::Clock;
use rig::{Camera, FocusDrive, Injector, Manipulator, Stage};

use crate::dish::{matched_shift, pipette_side_first, DishMemory, StageMap, MAX_SCALE_ERROR};
use crate::embryo::CLEARANCE_UM;
use crate::fault::{Device, StepError};
use crate::geometry::Body;
use crate::job::Job;
use crate::sink::Level;

/// The stage moves (um, along each stage axis) that measure the stage map:
/// small enough that an embryo stays in view, large enough that a pixel of
/// detection error is a fraction of a percent of it.
pub(crate) const PROBE_UM: f64 = 250.0;

/// Fields tried for the stage map before the job goes on without it.
const PROBE_TRIES: usize = 3;

impl<C, F, M, S, I, K> Job<'_, C, F, M, S, I, K>
where
    C: Camera,
    F: FocusDrive,
    M: Manipulator,
    S: Stage,
    I: Injector,
    K: Clock,
{
    /// After field `field`'s detection (stage at `pos`, `bodies` its embryos
    /// in um, the first `whole` of them whole, then those cut by the
    /// border): measures the stage map if none is known yet,
    /// keeps the field's embryos, and sets the embryos of other fields that
    /// lie beyond this view as obstacles. When the map was measured here,
    /// the fields still to visit (`pending`) are reordered so that each
    /// comes after those on its pipette's side; `true` when this field
    /// itself then waits its turn (it is in `pending` again).
    pub(crate) fn know_the_dish(
        &mut self,
        field: usize,
        pos: [f64; 2],
        (bodies, whole): (&[Body], usize),
        pending: &mut VecDeque<usize>,
    ) -> Result<bool, StepError> {
        let mut deferred = false;
        // The whole embryos' centres are what the stage probe tracks.
        let centres_um: Vec<(f64, f64)> = bodies[..whole].iter().map(|b| b.center).collect();
        // A dish of one field has nothing beyond the view to remember.
        if self.cfg.dish_memory
            && self.cfg.fields_um.len() > 1
            && self.dish.is_none()
            && self.stage_probes < PROBE_TRIES
            && !centres_um.is_empty()
        {
            self.stage_probes += 1;
            match self.probe_stage(pos, &centres_um)? {
                Ok(map) => {
                    self.log(
                        Level::Info,
                        &format!("stage map (field {field}): {}", map.describe()),
                    );
                    self.dish = Some(DishMemory::new(map));
                    deferred = self.reorder(field, pos, &map, pending);
                }
                Err(why) => {
                    let msg =
                        format!("field {field}: no stage map ({why}): embryos beyond the view stay unknown");
                    self.log(Level::Warn, &msg);
                }
            }
        }
        let view = self.view_um();
        (self.beyond, self.seen_areas) = match (&mut self.dish, self.focus_z) {
            (Some(dish), Some(z)) => {
                dish.remember(field, pos, z, bodies);
                (
                    dish.beyond_view(field, pos, view, z),
                    dish.views_beyond(field, pos, view, CLEARANCE_UM),
                )
            }
            _ => (Vec::new(), Vec::new()),
        };
        Ok(deferred)
    }

    /// The frame's size, um.
    fn view_um(&self) -> (f64, f64) {
        let s = self.cfg.um_per_px;
        (self.frame.width as f64 * s, self.frame.height as f64 * s)
    }

    /// Puts `field` (the one under way) and `pending` in the order that sees
    /// each field's pipette's side first; true when `field` must wait.
    fn reorder(
        &mut self,
        field: usize,
        pos: [f64; 2],
        map: &StageMap,
        pending: &mut VecDeque<usize>,
    ) -> bool {
        // The content the shaft lies over, beyond the view along the
        // pipette's axis, comes into view by moving the image back along it.
        let a = self.cfg.pipette.axis();
        let Some(shaft) = map.stage_dir((-a.0, -a.1)) else {
            return false;
        };
        let (w, h) = self.view_um();
        let band = 0.5 * (w * a.0.abs() + h * a.1.abs());
        let ids: Vec<usize> = std::iter::once(field).chain(pending.iter().copied()).collect();
        let points: Vec<[f64; 2]> = ids.iter().map(|&i| self.cfg.fields_um[i]).collect();
        let order: Vec<usize> = pipette_side_first(&points, shaft, band, pos)
            .into_iter()
            .map(|k| ids[k])
            .collect();
        let waits = order.first() != Some(&field);
        let list = order.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(", ");
        let msg = if waits {
            format!(
                "fields reordered so each comes after the fields on its pipette's side: {list}; \
                 field {field}'s embryos wait their turn"
            )
        } else {
            format!("fields reordered so each comes after the fields on its pipette's side: {list}")
        };
        self.log(Level::Info, &msg);
        *pending = order.into_iter().filter(|&i| i != field || waits).collect();
        waits
    }

    /// Measures the stage map with a stage move along each stage axis,
    /// towards the rest of the dish first (the other way when no embryo
    /// stays in view), the embryos' centres (`before`, um) tracked between
    /// frames; the dish goes back to `pos` after. The pipette is raised
    /// first. A probe the stage refuses as out of its travel gives no map.
    fn probe_stage(
        &mut self,
        pos: [f64; 2],
        before: &[(f64, f64)],
    ) -> Result<Result<StageMap, String>, StepError> {
        self.lift()?;
        let s = self.cfg.um_per_px;
        let n = self.cfg.fields_um.len() as f64;
        let mean = [0, 1].map(|i| self.cfg.fields_um.iter().map(|f| f[i]).sum::<f64>() / n);
        let mut pairs = Vec::new();
        for (i, axis) in [[1.0, 0.0], [0.0, 1.0]].into_iter().enumerate() {
            let inward = if mean[i] < pos[i] { -1.0 } else { 1.0 };
            let mut found = None;
            for sign in [inward, -inward] {
                let d = [sign * PROBE_UM * axis[0], sign * PROBE_UM * axis[1]];
                let to = [pos[0] + d[0], pos[1] + d[1]];
                self.check_cancel()?;
                if let Err(e) = self.rig.stage.start_move_um(to) {
                    if rig::Error::kind(&e) != rig::ErrorKind::OutOfRange {
                        return Err(StepError::device(Device::Stage, &e));
                    }
                    self.move_stage(pos)?;
                    return Ok(Err(format!(
                        "the stage refused the probe to ({:.0}, {:.0}) um: {e}",
                        to[0], to[1]
                    )));
                }
                self.rig
                    .stage
                    .wait()
                    .map_err(|e| StepError::device(Device::Stage, &e))?;
                self.grab()?;
                let look = self.detect_here()?;
                let after: Vec<(f64, f64)> = match &look.found {
                    Ok(e) => e.iter().map(|e| (e.center.0 * s, e.center.1 * s)).collect(),
                    Err(_) => Vec::new(),
                };
                // A stage with the optics' scale moves the image as far as
                // itself; a shift that does not is a detection gone wrong
                // (an embryo merged with a neighbour coming into view).
                let shift = matched_shift(before, &after, PROBE_UM, 3.0 * s)
                    .filter(|m| (m[0].hypot(m[1]) / PROBE_UM - 1.0).abs() <= MAX_SCALE_ERROR);
                if let Some(shift) = shift {
                    found = Some((d, shift));
                    break;
                }
            }
            match found {
                Some(pair) => pairs.push(pair),
                None => {
                    self.move_stage(pos)?;
                    return Ok(Err(format!(
                        "no embryo stayed in view, alone within its reach, through a {PROBE_UM:.0} um stage move"
                    )));
                }
            }
        }
        self.move_stage(pos)?;
        Ok(StageMap::fit(&pairs))
    }

    /// Moves the dish to `p` (um) and waits for it.
    fn move_stage(&mut self, p: [f64; 2]) -> Result<(), StepError> {
        self.check_cancel()?;
        let stage = |e: &S::Error| StepError::device(Device::Stage, e);
        self.rig.stage.start_move_um(p).map_err(|e| stage(&e))?;
        self.rig.stage.wait().map_err(|e| stage(&e))
    }
}
