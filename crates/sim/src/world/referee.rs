//! The world as referee: every move of the MP-285 and of the dish stage is
//! checked along its whole path against every embryo of the dish (see
//! `crate::contact` for the geometry), and the contacts are kept as ground
//! truth. Checking changes nothing the camera or the injector sees.
//!
//! A move is checked once it has ended. The tip's path is sampled in time
//! (at most [`crate::contact::PATH_STEP_UM`] apart) with the stage where it
//! was at each sample's time and the manipulator where it was then (with the
//! backlash dead band: over a straight move it is the clamp of the apparent
//! position before the move into the band around the motor's).

use std::collections::VecDeque;

use mp285::sim::{EndedMove, SimHandle};

use super::{StageMotion, World, HEIGHT, UM_PER_PX, WIDTH};
use crate::contact::{check_path, samples_for, Body, Contact, Mover, Pose, Shaft};
use rig::Nanos;

/// Ended manipulator moves kept for checking the stage's moves against.
const MANIP_HISTORY: usize = 64;
/// Stage moves kept for placing the dish under the manipulator's moves.
const STAGE_HISTORY: usize = 8;

/// An ended move of the manipulator, in um, with the apparent (backlash) x, y before it.
#[derive(Debug, Clone)]
struct Tracked {
    ended: EndedMove,
    entry_xy: [f64; 2],
}

/// The referee's state: the moves seen, their place in time, and the contacts.
pub(crate) struct Referee {
    handle: Option<SimHandle>,
    shaft: Shaft,
    /// Microsteps per um of the controller.
    div: f64,
    manip: VecDeque<Tracked>,
    /// Where the manipulator rested after the last ended move, um.
    rest_um: [f64; 3],
    /// The apparent x, y after the last ended move (backlash), um.
    apparent_xy: [f64; 2],
    /// Stage moves, oldest first, and whether each has been checked.
    stage: VecDeque<(StageMotion, bool)>,
    /// Where the stage was before the oldest kept move.
    stage_before: [f64; 2],
    pub(crate) contacts: Vec<Contact>,
    pub(crate) moves_checked: usize,
    pub(crate) moves_dropped: u64,
}

impl Referee {
    /// A referee watching `handle`'s moves (none: it sees no move), the
    /// manipulator powered up at `start_um`, the stage at `stage_um`.
    pub(crate) fn new(
        handle: Option<SimHandle>,
        shaft: Shaft,
        start_um: [f64; 3],
        stage_um: [f64; 2],
    ) -> Referee {
        let div = handle
            .as_ref()
            .map_or(1.0, |h| f64::from(h.status().step_div.max(1)));
        Referee {
            handle,
            shaft,
            div,
            manip: VecDeque::new(),
            rest_um: start_um,
            apparent_xy: [start_um[0], start_um[1]],
            stage: VecDeque::new(),
            stage_before: stage_um,
            contacts: Vec::new(),
            moves_checked: 0,
            moves_dropped: 0,
        }
    }
}

/// The apparent position of the tip: the dead band `g` um wide each side
/// of the motor's x, y, entered from `entry`.
fn dead_band(entry: [f64; 2], motor: [f64; 3], g: f64) -> [f64; 2] {
    if g > 0.0 {
        [
            entry[0].clamp(motor[0] - g, motor[0] + g),
            entry[1].clamp(motor[1] - g, motor[1] + g),
        ]
    } else {
        [motor[0], motor[1]]
    }
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl World {
    /// The solids of every embryo of the dish.
    fn bodies(&self) -> Vec<Body> {
        self.embryos
            .iter()
            .enumerate()
            .map(|(id, e)| Body::of_spec(id, &e.spec, e.center_um, e.plane_z_um, UM_PER_PX))
            .collect()
    }

    /// Where the stage had the dish at `t`, um.
    fn stage_at(&self, t: Nanos) -> [f64; 2] {
        let r = &self.referee;
        if r.stage.is_empty() {
            return self.stage_um;
        }
        match r.stage.iter().rev().find(|(m, _)| m.start_ns <= t) {
            Some((m, _)) => m.at(t),
            None => r.stage_before,
        }
    }

    /// The manipulator's motor position and the apparent x, y at `t`, um.
    fn manipulator_at(&self, t: Nanos) -> ([f64; 3], [f64; 2]) {
        let r = &self.referee;
        let g = 0.5 * self.mapping.backlash_um;
        let um = |s: [i32; 3]| s.map(|v| f64::from(v) / r.div);
        if let Some(m) = r.handle.as_ref().and_then(SimHandle::current_move) {
            if m.start <= t {
                let motor = um(m.at(t));
                return (motor, dead_band(r.apparent_xy, motor, g));
            }
        }
        match r.manip.iter().rev().find(|k| k.ended.motion.start <= t) {
            Some(k) => {
                let motor = um(k.ended.at(t));
                (motor, dead_band(k.entry_xy, motor, g))
            }
            None => match r.manip.front() {
                Some(k) => (um(k.ended.motion.from), k.entry_xy),
                None => (r.rest_um, r.apparent_xy),
            },
        }
    }

    /// The tip's pose for the manipulator at `motor` (apparent x, y `xy`) and the stage at `stage`.
    fn pose(&self, t: Nanos, motor: [f64; 3], xy: [f64; 2], stage: [f64; 2]) -> Pose {
        let map = &self.mapping;
        let px = map.warped_px(xy);
        Pose {
            t_ns: t,
            manipulator_um: motor,
            tip: [
                stage[0] + (px[0] - 0.5 * WIDTH as f64) * UM_PER_PX,
                stage[1] + (px[1] - 0.5 * HEIGHT as f64) * UM_PER_PX,
                motor[2] + map.z_offset_um,
            ],
        }
    }

    /// Samples `n` instants over `t0..=t1`.
    fn instants(t0: Nanos, t1: Nanos, n: usize) -> impl Iterator<Item = Nanos> {
        let n = n.max(2);
        let span = t1.saturating_sub(t0) as f64;
        (0..n).map(move |k| t0 + (span * k as f64 / (n - 1) as f64).round() as u64)
        // ok: within t0..=t1
    }

    /// A stage move as a bound on the dish's travel, um.
    fn stage_travel(&self, t0: Nanos, t1: Nanos) -> f64 {
        let (a, b) = (self.stage_at(t0), self.stage_at(t1));
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// Checks every move that has ended since the last call.
    pub(crate) fn referee(&mut self) {
        let Some(handle) = self.referee.handle.clone() else {
            return;
        };
        let now = handle.now_ns();
        let mut ended = Vec::new();
        self.referee.moves_dropped = handle.drain_moves(&mut ended);
        let bodies = self.bodies();
        let shaft = self.referee.shaft;
        let g = 0.5 * self.mapping.backlash_um;
        let mut found = Vec::new();
        for m in ended {
            let div = self.referee.div;
            let um = |s: [i32; 3]| s.map(|v| f64::from(v) / div);
            let entry = self.referee.apparent_xy;
            let (t0, t1) = (m.motion.start, m.stopped.max(m.motion.start));
            let path = dist3(um(m.motion.from), um(m.motion.to)) + self.stage_travel(t0, t1);
            let poses: Vec<Pose> = Self::instants(t0, t1, samples_for(path))
                .map(|t| {
                    let motor = um(m.at(t));
                    self.pose(t, motor, dead_band(entry, motor, g), self.stage_at(t))
                })
                .collect();
            check_path(&poses, &bodies, &shaft, Mover::Manipulator, &mut found);
            let rest = um(m.rest());
            let r = &mut self.referee;
            r.moves_checked += 1;
            r.rest_um = rest;
            r.apparent_xy = dead_band(entry, rest, g);
            if r.manip.len() >= MANIP_HISTORY {
                r.manip.pop_front();
            }
            r.manip.push_back(Tracked {
                ended: m,
                entry_xy: entry,
            });
        }
        for k in 0..self.referee.stage.len() {
            let (m, checked) = self.referee.stage[k];
            if checked || m.end_ns > now {
                continue;
            }
            let path = (m.to[0] - m.from[0]).hypot(m.to[1] - m.from[1]);
            let poses: Vec<Pose> = Self::instants(m.start_ns, m.end_ns, samples_for(path))
                .map(|t| {
                    let (motor, xy) = self.manipulator_at(t);
                    self.pose(t, motor, xy, m.at(t))
                })
                .collect();
            check_path(&poses, &bodies, &shaft, Mover::Stage, &mut found);
            self.referee.stage[k].1 = true;
            self.referee.moves_checked += 1;
        }
        self.referee.contacts.append(&mut found);
    }

    /// Starts a move of the stage: the referee checks what ended before it, then keeps it.
    pub(crate) fn start_stage_motion(&mut self, m: StageMotion) {
        self.referee();
        let r = &mut self.referee;
        while r.stage.len() >= STAGE_HISTORY && r.stage.front().is_some_and(|(_, checked)| *checked) {
            if let Some((old, _)) = r.stage.pop_front() {
                r.stage_before = old.to;
            }
        }
        r.stage.push_back((m, false));
        self.stage_motion = Some(m);
    }
}
