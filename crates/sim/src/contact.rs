//! The referee's geometry: the pipette as a solid (a tip ball and a tapered
//! shaft rising from it) and the embryos' chorions as solids, and the check
//! of a sampled path of the tip against them. Pure: no clock, no world.
//!
//! The pipette, in dish coordinates (x, y um as the image's axes, z um up,
//! the focus drive's coordinates):
//! - the tip: a ball of [`TIP_RADIUS_UM`] (the 20 um tip the camera draws);
//! - the shaft: a cone along the unit direction that leaves the tip going
//!   back up the pipette in the image (`pipette_angle_deg`) and rises at the
//!   elevation angle above the dish, its radius growing from the tip's to
//!   [`SHAFT_MAX_RADIUS_UM`] over [`SHAFT_TAPER_UM`] (a pulled injection
//!   needle's long shank), then a cylinder of that radius, endless (a
//!   pipette is centimetres long; past the embryos' tops it touches
//!   nothing). This is thinner than the shaft the camera draws (a 3.5
//!   degree taper up to 120 um), which is a picture of a wider capillary,
//!   not the needle's glass near the tip; at elevations under about 10
//!   degrees the real capillary's widening beyond the shank, not modelled,
//!   would matter.
//!
//! An embryo is the solid its chorion's outer surface bounds: an ellipsoid
//! with the chorion's in-plane semi-axes and a vertical semi-axis of their
//! mean, centred on its field's focal plane, the same body `region_at` and
//! `press_depth_px` of the renderer use. A ball of radius r touches it when
//! its centre lies inside the ellipsoid whose semi-axes are each grown by r:
//! exact for a sphere, and for these chorions (minor over major 0.93 or
//! more) within r (1 - minor / major) <= 9 um of the true offset surface at
//! the shaft's widest, a few um for the tip.
//!
//! The shaft is checked analytically, piece by piece: the cone in pieces of
//! [`CONE_PIECE_UM`], the cylinder in one; a piece of radius r touches when
//! the axis's interval inside the ellipsoid grown by r overlaps the piece. A
//! cone piece taken at its widest radius that touches, and at its narrowest
//! that does not, is split until [`CONE_REFINE_UM`] long (then it is taken
//! at its widest, too wide by 0.005 um at most). The tip's path is sampled every
//! [`PATH_STEP_UM`] or finer, so a graze shallower than
//! `PATH_STEP_UM^2 / (8 R)` (about 0.005 um for a 600 um chorion) can pass
//! between two samples.

use rig::Nanos;

/// Radius of the tip's ball, um (a 20 um outer diameter).
pub const TIP_RADIUS_UM: f64 = 10.0;
/// The shaft's radius where its shank ends, um.
pub const SHAFT_MAX_RADIUS_UM: f64 = 40.0;
/// Length of the shank over which the shaft widens from the tip's radius, um.
pub const SHAFT_TAPER_UM: f64 = 3000.0;
/// Largest step of the tip between two checked samples of a path, um.
pub const PATH_STEP_UM: f64 = 5.0;
/// Length of one piece of the shaft's cone in the analytic check, um.
pub const CONE_PIECE_UM: f64 = 100.0;
/// A piece in doubt is split down to this length, um.
pub const CONE_REFINE_UM: f64 = 0.5;

/// Which part of the pipette touched an embryo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactPart {
    /// The tip's ball.
    Tip,
    /// The shaft behind it.
    Shaft,
}

/// Which device's move brought the pipette against an embryo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mover {
    /// A move of the MP-285 (the pipette moved).
    Manipulator,
    /// A move of the dish stage (the dish moved under the pipette).
    Stage,
}

/// The pipette touched an embryo it was not engaged with during one move.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// Dish id of the embryo touched.
    pub embryo: usize,
    /// When it was first touched during that move.
    pub t_ns: Nanos,
    /// Which part touched it.
    pub part: ContactPart,
    /// Whose move it was.
    pub mover: Mover,
    /// The manipulator's position then, um.
    pub manipulator_um: [f64; 3],
    /// Where the tip was in the dish then, um (x, y in the stage's frame).
    pub tip_dish_um: [f64; 2],
    /// The tip's height above that embryo's centre plane then, um.
    pub height_um: f64,
    /// That embryo's centre in the dish, um.
    pub embryo_dish_um: [f64; 2],
}

/// An embryo's chorion as a solid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Dish id.
    pub id: usize,
    /// Centre: dish x, y and focus-drive z, um.
    pub center: [f64; 3],
    /// Outer semi-axes along its major axis, minor axis and up, um.
    pub semi: [f64; 3],
    /// Direction of the major axis in the dish plane, radians.
    pub angle_rad: f64,
}

impl Body {
    /// The solid of the chorion of `spec` (sizes in pixels of `um_per_px`)
    /// centred at dish `center_um`, its centre at focus-drive `plane_z_um`:
    /// the outer surface of the ring `region_at` calls chorion.
    pub fn of_spec(
        id: usize,
        spec: &synth::EmbryoSpec,
        center_um: [f64; 2],
        plane_z_um: f64,
        um_per_px: f64,
    ) -> Body {
        let (a, b) = spec.semi_axes_px();
        let c = 0.5 * (a + b);
        let grow = 1.0 + 0.5 * spec.chorion_thickness_px.max(1.0) / c.max(1e-9);
        Body {
            id,
            center: [center_um[0], center_um[1], plane_z_um],
            semi: [a, b, c].map(|v| v * grow * um_per_px),
            angle_rad: spec.angle_deg.to_radians(),
        }
    }

    fn local(&self, p: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.angle_rad.sin_cos();
        let (dx, dy) = (p[0] - self.center[0], p[1] - self.center[1]);
        [dx * c + dy * s, -dx * s + dy * c, p[2] - self.center[2]]
    }

    fn local_dir(&self, d: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.angle_rad.sin_cos();
        [d[0] * c + d[1] * s, -d[0] * s + d[1] * c, d[2]]
    }

    /// True when a ball of radius `r` um centred at `p` touches the body.
    pub fn ball_touches(&self, p: [f64; 3], r: f64) -> bool {
        let q = self.local(p);
        (0..3).map(|i| (q[i] / (self.semi[i] + r)).powi(2)).sum::<f64>() <= 1.0
    }

    /// The interval of `s` (um along unit `d` from `p`) where the axis lies
    /// inside the body grown by `r`, if the line meets it.
    fn ray_interval(&self, p: [f64; 3], d: [f64; 3], r: f64) -> Option<(f64, f64)> {
        let (q, e) = (self.local(p), self.local_dir(d));
        let (mut a, mut b, mut c) = (0.0, 0.0, -1.0);
        for i in 0..3 {
            let k = 1.0 / (self.semi[i] + r).powi(2);
            a += e[i] * e[i] * k;
            b += 2.0 * q[i] * e[i] * k;
            c += q[i] * q[i] * k;
        }
        let disc = b * b - 4.0 * a * c;
        // NaN-safe: a degenerate or non-finite ray meets nothing.
        if a.is_nan() || a <= 0.0 || disc.is_nan() || disc < 0.0 {
            return None;
        }
        let root = disc.sqrt();
        Some(((-b - root) / (2.0 * a), (-b + root) / (2.0 * a)))
    }

    /// True when the shaft of `shaft` leaving a tip at `p` touches the body
    /// (the tip's own ball is [`Body::ball_touches`]).
    pub fn shaft_touches(&self, p: [f64; 3], shaft: &Shaft) -> bool {
        let d = shaft.dir;
        // The widest shaft misses: nothing narrower can touch.
        let Some((lo, hi)) = self.ray_interval(p, d, shaft.max_radius) else {
            return false;
        };
        if hi < 0.0 {
            return false;
        }
        // The cylinder beyond the cone has the widest radius.
        if hi >= shaft.cone_len {
            return true;
        }
        let first = (lo.max(0.0) / CONE_PIECE_UM).floor() as usize; // ok: lo.max(0) finite, >= 0
        let mut k = first;
        loop {
            let s0 = k as f64 * CONE_PIECE_UM;
            if s0 > hi || s0 >= shaft.cone_len {
                return false;
            }
            let s1 = (s0 + CONE_PIECE_UM).min(shaft.cone_len);
            if self.piece_touches(p, shaft, s0, s1) {
                return true;
            }
            k += 1;
        }
    }

    /// True when the shaft's cone between `s0` and `s1` um up from the tip
    /// at `p` touches: the piece at its widest misses, or at its narrowest
    /// touches, or it is split in two until it is [`CONE_REFINE_UM`] long
    /// (then its widest radius decides, at most `CONE_REFINE_UM * slope` too wide).
    fn piece_touches(&self, p: [f64; 3], shaft: &Shaft, s0: f64, s1: f64) -> bool {
        let overlaps = |r: f64| {
            self.ray_interval(p, shaft.dir, r)
                .is_some_and(|(a, b)| a <= s1 && b >= s0)
        };
        if !overlaps(shaft.radius_at(s1)) {
            return false;
        }
        if overlaps(shaft.radius_at(s0)) || s1 - s0 <= CONE_REFINE_UM {
            return true;
        }
        let mid = 0.5 * (s0 + s1);
        self.piece_touches(p, shaft, s0, mid) || self.piece_touches(p, shaft, mid, s1)
    }
}

/// The pipette's shaft: its direction and radius profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaft {
    /// Unit direction from the tip up the shaft (dish x, y, z up).
    pub dir: [f64; 3],
    /// The radius at the tip, um.
    pub tip_radius: f64,
    /// Radius growth per um along the shaft.
    pub slope: f64,
    /// The widest radius, um.
    pub max_radius: f64,
    /// Length of the cone (where the widest radius is reached), um.
    pub cone_len: f64,
}

impl Shaft {
    /// The simulated pipette's shaft: leaving the tip along `angle_deg` in
    /// the image (from +x toward +y), rising at `elevation_deg` above the dish.
    pub fn new(angle_deg: f64, elevation_deg: f64) -> Shaft {
        let (a, e) = (angle_deg.to_radians(), elevation_deg.to_radians());
        Shaft {
            dir: [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()],
            tip_radius: TIP_RADIUS_UM,
            slope: (SHAFT_MAX_RADIUS_UM - TIP_RADIUS_UM) / SHAFT_TAPER_UM,
            max_radius: SHAFT_MAX_RADIUS_UM,
            cone_len: SHAFT_TAPER_UM,
        }
    }

    /// The shaft's radius `s` um up from the tip.
    pub fn radius_at(&self, s: f64) -> f64 {
        (self.tip_radius + s.max(0.0) * self.slope).min(self.max_radius)
    }
}

/// The tip at one instant of a move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// When.
    pub t_ns: Nanos,
    /// The manipulator's position, um.
    pub manipulator_um: [f64; 3],
    /// The tip's centre: dish x, y and focus-drive z, um.
    pub tip: [f64; 3],
}

/// Which part of the pipette at `pose` touches `body`, if any.
pub fn touching(body: &Body, pose: &Pose, shaft: &Shaft) -> Option<ContactPart> {
    if body.ball_touches(pose.tip, shaft.tip_radius) {
        Some(ContactPart::Tip)
    } else if body.shaft_touches(pose.tip, shaft) {
        Some(ContactPart::Shaft)
    } else {
        None
    }
}

/// Checks one move's path, `poses` in time order, against `bodies` and
/// appends a contact for each body touched that the tip did not touch at
/// the move's first or last pose (the embryo being worked on).
pub fn check_path(poses: &[Pose], bodies: &[Body], shaft: &Shaft, mover: Mover, out: &mut Vec<Contact>) {
    let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
        return;
    };
    // Bodies farther than this from the path's box cannot be reached: the
    // shaft is above the tallest of them by then.
    let mut bbox = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    let mut z_min = f64::MAX;
    for p in poses {
        bbox[0] = bbox[0].min(p.tip[0]);
        bbox[1] = bbox[1].min(p.tip[1]);
        bbox[2] = bbox[2].max(p.tip[0]);
        bbox[3] = bbox[3].max(p.tip[1]);
        z_min = z_min.min(p.tip[2]);
    }
    let rise = shaft.dir[2].max(1e-3) / (1.0 - shaft.dir[2] * shaft.dir[2]).sqrt().max(1e-9);
    for b in bodies {
        let top = b.center[2] + b.semi[2] + shaft.max_radius;
        let reach = (top - z_min).max(0.0) / rise + b.semi[0].max(b.semi[1]) + shaft.max_radius;
        let dx = (bbox[0] - b.center[0]).max(b.center[0] - bbox[2]).max(0.0);
        let dy = (bbox[1] - b.center[1]).max(b.center[1] - bbox[3]).max(0.0);
        if dx.hypot(dy) > reach {
            continue;
        }
        let engaged =
            b.ball_touches(first.tip, shaft.tip_radius) || b.ball_touches(last.tip, shaft.tip_radius);
        if engaged {
            continue;
        }
        if let Some((pose, part)) = poses
            .iter()
            .find_map(|p| touching(b, p, shaft).map(|part| (p, part)))
        {
            out.push(Contact {
                embryo: b.id,
                t_ns: pose.t_ns,
                part,
                mover,
                manipulator_um: pose.manipulator_um,
                tip_dish_um: [pose.tip[0], pose.tip[1]],
                height_um: pose.tip[2] - b.center[2],
                embryo_dish_um: [b.center[0], b.center[1]],
            });
        }
    }
}

/// How many samples a move needs so that no step is longer than
/// [`PATH_STEP_UM`]: `path_um` is a bound on its length, and a ramped move
/// is at most twice its mean speed.
pub fn samples_for(path_um: f64) -> usize {
    let n = (2.0 * path_um.max(0.0) / PATH_STEP_UM).ceil();
    if n.is_finite() {
        (n as usize).clamp(1, 1_000_000) + 1 // ok: finite, clamped
    } else {
        2
    }
}

#[cfg(test)]
#[path = "contact_tests.rs"]
mod tests;
