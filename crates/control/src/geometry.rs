//! Pure image geometry for targeting: the point inside an embryo the
//! sample goes to, where the approach point beside it lies, the points
//! along the insertion line, and the order in which embryos are visited.

use vision::{Embryo, PartialEmbryo};

use crate::config::Target;

/// The pixel of `embryo` to deposit the sample at for `target`: the centre
/// of the yolk, of the cell (blastodisc) or of the chorion's ellipse, as the
/// detector found them; `None` when this embryo shows no yolk or no cell.
pub fn target_point(embryo: &Embryo, target: Target) -> Option<(f64, f64)> {
    match target {
        Target::Yolk => embryo.yolk.map(|y| y.center),
        Target::Cell => embryo.cell.map(|c| c.center),
        Target::Center => Some(embryo.center),
    }
}

/// The pixel the job aims at in `embryo` for `target`, and whether it is
/// the fallback: a yolk the detector could not outline is aimed at the
/// chorion's centre, which lies in the yolk of a typical embryo (the caller
/// says so). `None` when there is nothing to aim at (no cell found).
pub fn aim_point(embryo: &Embryo, target: Target) -> Option<((f64, f64), bool)> {
    match (target_point(embryo, target), target) {
        (Some(p), _) => Some((p, false)),
        (None, Target::Yolk) => Some((embryo.center, true)),
        (None, _) => None,
    }
}

/// Aim points inside `yolk` off its centre, for when the way to the centre
/// is blocked, the nearest first: a quarter and then half of the yolk's
/// radius towards the far side from the pipette (`axis`, the image
/// direction from the tip back up the shaft: deeper, so the shaft passes
/// higher over what lies on its side), obliquely deeper, and across it.
/// Half the radius keeps the tip well inside the yolk, the servo's
/// tolerance and the map's error included.
pub fn yolk_aims(yolk: &vision::Ellipse, axis: (f64, f64)) -> Vec<(f64, f64)> {
    let (deep, side) = ((-axis.0, -axis.1), (-axis.1, axis.0));
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let dirs = [
        deep,
        (h * (deep.0 + side.0), h * (deep.1 + side.1)),
        (h * (deep.0 - side.0), h * (deep.1 - side.1)),
        side,
        (-side.0, -side.1),
    ];
    [0.25, 0.5]
        .iter()
        .flat_map(|f| {
            dirs.iter().map(move |d| {
                let r = f * ellipse_radius(yolk.axes, yolk.angle_deg, d.1.atan2(d.0));
                (yolk.center.0 + r * d.0, yolk.center.1 + r * d.1)
            })
        })
        .collect()
}

/// Distance from an ellipse's centre to its boundary in direction `theta_rad`.
///
/// `axes` are full lengths (major, minor) and `angle_deg` the major axis's
/// direction, as the detector reports them.
pub fn ellipse_radius(axes: (f64, f64), angle_deg: f64, theta_rad: f64) -> f64 {
    let (a, b) = (axes.0 / 2.0, axes.1 / 2.0);
    let phi = theta_rad - angle_deg.to_radians();
    let d = ((b * phi.cos()).powi(2) + (a * phi.sin()).powi(2)).sqrt();
    if d > 0.0 {
        a * b / d
    } else {
        0.0
    }
}

/// The approach point: outside the chorion by `margin_px`, on the pipette's
/// side of the embryo (along `axis_deg`, the direction back up the pipette),
/// so the insertion runs along the pipette's own axis.
pub fn approach_point(embryo: &Embryo, axis_deg: f64, margin_px: f64) -> (f64, f64) {
    approach_through(embryo, embryo.center, axis_deg, margin_px)
}

/// The approach point for an insertion that ends at `target` (inside the
/// chorion): back from `target` along the pipette's axis `axis_deg` to
/// `margin_px` outside the chorion's ellipse, so the tip moves straight
/// along its own axis from there to the target.
pub fn approach_through(embryo: &Embryo, target: (f64, f64), axis_deg: f64, margin_px: f64) -> (f64, f64) {
    let t = axis_deg.to_radians();
    let d = (t.cos(), t.sin());
    let s = exit_distance(embryo, target, d).unwrap_or(0.0) + margin_px;
    (target.0 + s * d.0, target.1 + s * d.1)
}

/// How far from `p` along the unit direction `d` the ray leaves the
/// chorion's ellipse (0 if `p` is outside and the ray never enters it).
fn exit_distance(embryo: &Embryo, p: (f64, f64), d: (f64, f64)) -> Option<f64> {
    let (a, b) = (embryo.axes.0 / 2.0, embryo.axes.1 / 2.0);
    if !(a > 0.0 && b > 0.0) {
        return None;
    }
    let phi = embryo.angle_deg.to_radians();
    let (c, s) = (phi.cos(), phi.sin());
    let (dx, dy) = (p.0 - embryo.center.0, p.1 - embryo.center.1);
    let (u0, v0) = (dx * c + dy * s, -dx * s + dy * c);
    let (du, dv) = (d.0 * c + d.1 * s, -d.0 * s + d.1 * c);
    let qa = (du / a).powi(2) + (dv / b).powi(2);
    let qb = 2.0 * (u0 * du / (a * a) + v0 * dv / (b * b));
    let qc = (u0 / a).powi(2) + (v0 / b).powi(2) - 1.0;
    let disc = qb * qb - 4.0 * qa * qc;
    if qa <= 0.0 || disc < 0.0 {
        return Some(0.0);
    }
    let far = (-qb + disc.sqrt()) / (2.0 * qa);
    Some(far.max(0.0))
}

/// Points from `from` to `to` (excluding `from`, including `to`) at most
/// `step_px` apart.
pub fn line_points(from: (f64, f64), to: (f64, f64), step_px: f64) -> Vec<(f64, f64)> {
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let len = (dx * dx + dy * dy).sqrt();
    let n = if step_px > 0.0 && len.is_finite() {
        ((len / step_px).ceil() as usize).max(1)
    } else {
        1
    };
    (1..=n)
        .map(|k| {
            let f = k as f64 / n as f64;
            (from.0 + f * dx, from.1 + f * dy)
        })
        .collect()
}

/// Whether a point lies inside the frame with `margin` pixels to spare.
pub fn in_view(p: (f64, f64), size: (usize, usize), margin: f64) -> bool {
    p.0 >= margin
        && p.1 >= margin
        && p.0 <= size.0 as f64 - 1.0 - margin
        && p.1 <= size.1 as f64 - 1.0 - margin
}

/// Whether the segment from `a` to `b` meets the rectangle `lo`..`hi`
/// (corners, inclusive): clipped against each pair of sides in turn.
pub fn segment_meets_rect(a: (f64, f64), b: (f64, f64), lo: (f64, f64), hi: (f64, f64)) -> bool {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, d, l, h) in [(a.0, b.0 - a.0, lo.0, hi.0), (a.1, b.1 - a.1, lo.1, hi.1)] {
        if d.abs() < 1e-12 {
            if p < l || p > h {
                return false;
            }
            continue;
        }
        let (mut u, mut v) = ((l - p) / d, (h - p) / d);
        if u > v {
            std::mem::swap(&mut u, &mut v);
        }
        t0 = t0.max(u);
        t1 = t1.min(v);
        if t0 > t1 {
            return false;
        }
    }
    true
}

/// Where a straight descent onto `end` (x, y, z um) may start from
/// `start`: the point at `start`'s height, along the shaft's horizontal
/// direction `axis` (unit, from `end` back up the shaft) from `end`, as
/// near `start` as lies on or above the line the shaft takes at `end`,
/// rising at `elevation_deg`. Every pose on the descent from it is then
/// the end pose raised: neither the tip nor the shaft can meet an embryo
/// centred at or below `end`'s plane that the end pose clears. `None`
/// when `start` is not above `end` or lies behind it (no descent helps).
pub fn descent_start(
    start: [f64; 3],
    end: [f64; 3],
    axis: (f64, f64),
    elevation_deg: f64,
) -> Option<[f64; 3]> {
    let h = start[2] - end[2];
    let tan = elevation_deg.to_radians().tan();
    if !(h > 0.0 && tan.is_finite() && tan > 0.0) {
        return None;
    }
    let along = (start[0] - end[0]) * axis.0 + (start[1] - end[1]) * axis.1;
    let sigma = along.min(h / tan);
    (sigma > 0.0).then(|| [end[0] + sigma * axis.0, end[1] + sigma * axis.1, start[2]])
}

/// An embryo as a solid for clearance: a ball with its centre in the
/// working plane, in the image's axes scaled to micrometres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Centre (x, y) um.
    pub center: (f64, f64),
    /// Radius, um.
    pub radius: f64,
}

impl Body {
    /// The ball around `embryo`'s chorion (its major semi-axis) at `um_per_px`.
    pub fn of(embryo: &Embryo, um_per_px: f64) -> Body {
        Body {
            center: (embryo.center.0 * um_per_px, embryo.center.1 * um_per_px),
            radius: 0.5 * embryo.axes.0.max(embryo.axes.1) * um_per_px,
        }
    }

    /// The ball around the embryo being worked on, as the tip's way down to
    /// its approach point `approach` (px) sees it: centred on the chorion,
    /// as wide as the chorion reaches towards that point, at `um_per_px`.
    /// The approach point lies the approach margin beyond that; a ball of
    /// the major semi-axis would hold it whenever the embryo lies across
    /// the pipette. (Zebrafish chorions are round within a few percent, so
    /// the chorion's reach changes little about that direction.)
    pub fn toward(embryo: &Embryo, approach: (f64, f64), um_per_px: f64) -> Body {
        let (dx, dy) = (approach.0 - embryo.center.0, approach.1 - embryo.center.1);
        let n = dx.hypot(dy);
        let major = 0.5 * embryo.axes.0.max(embryo.axes.1);
        let r = if n > 0.0 {
            exit_distance(embryo, embryo.center, (dx / n, dy / n)).unwrap_or(major)
        } else {
            major
        };
        Body {
            center: (embryo.center.0 * um_per_px, embryo.center.1 * um_per_px),
            radius: r * um_per_px,
        }
    }

    /// The ball around an embryo cut by the frame's border: its conservative
    /// bound ([`PartialEmbryo::bound`]), which holds all that was seen of it and
    /// any chorion the detector accepts, at `um_per_px`.
    pub fn around(partial: &PartialEmbryo, um_per_px: f64) -> Body {
        let ((x, y), r) = partial.bound;
        Body {
            center: (x * um_per_px, y * um_per_px),
            radius: r * um_per_px,
        }
    }
}

/// The pipette as the clearance model sees it: the tip a point, the shaft
/// a ray from it along the image direction `axis` (unit, back up the
/// pipette) rising at `elevation_deg`, its radius growing by `taper` um per
/// um up from the tip (a pulled needle's shank widens away from its tip).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaft {
    /// Image direction from the tip back up the pipette (unit).
    pub axis: (f64, f64),
    /// Elevation above the dish, degrees.
    pub elevation_deg: f64,
    /// Growth of the shank's radius per um up from the tip.
    pub taper: f64,
}

/// Whether the pipette `shaft` with its tip at `tip` (x, y um in the
/// image's axes, z um above the working plane) comes within `clearance` um
/// of `body`. The shank's radius is taken where it is widest over the
/// stretch of the shaft that could reach the body, so the test errs
/// towards a contact.
pub fn pose_meets(tip: [f64; 3], shaft: &Shaft, body: &Body, clearance: f64) -> bool {
    let e = shaft.elevation_deg.to_radians();
    let u = [shaft.axis.0 * e.cos(), shaft.axis.1 * e.cos(), e.sin()];
    let w = [body.center.0 - tip[0], body.center.1 - tip[1], -tip[2]];
    let t = (w[0] * u[0] + w[1] * u[1] + w[2] * u[2]).max(0.0);
    let d = [w[0] - t * u[0], w[1] - t * u[1], w[2] - t * u[2]];
    let reach = body.radius + clearance;
    let shank = shaft.taper.max(0.0) * (t + reach);
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < reach + shank
}

/// The first of `bodies` that the pipette meets (within `clearance`) at any
/// pose of the straight path of its tip from `from` to `to` (as in
/// [`pose_meets`]), the path sampled every `step` um.
pub fn path_meets(
    from: [f64; 3],
    to: [f64; 3],
    shaft: &Shaft,
    bodies: &[Body],
    clearance: f64,
    step: f64,
) -> Option<usize> {
    let len = ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2) + (to[2] - from[2]).powi(2)).sqrt();
    let n = if step > 0.0 && len.is_finite() {
        ((len / step).ceil() as usize).max(1)
    } else {
        1
    };
    (0..=n).find_map(|k| {
        let f = k as f64 / n as f64;
        let p = [0, 1, 2].map(|i| from[i] + f * (to[i] - from[i]));
        bodies.iter().position(|b| pose_meets(p, shaft, b, clearance))
    })
}

/// The point `s` um up the pipette's own line from a tip at `target` (x, y
/// um in the image's axes, in the working plane): back along the image
/// direction `axis` (unit) and up at `elevation_deg`, as the shaft lies.
///
/// A pipette sliding along this line keeps its shaft on the ray of the
/// pose at `target`: every pose on the way in sweeps nothing that pose
/// does not occupy ([`pose_meets`] of the final pose decides the path).
pub fn up_the_shaft(target: (f64, f64), axis: (f64, f64), elevation_deg: f64, s: f64) -> [f64; 3] {
    let e = elevation_deg.to_radians();
    [
        target.0 + s * axis.0 * e.cos(),
        target.1 + s * axis.1 * e.cos(),
        s * e.sin(),
    ]
}

/// How far up the pipette's own line from `target` (x, y um in the
/// image's axes, z um above the working plane; the line as in
/// [`up_the_shaft`]) it leaves `body` grown by `margin` um: the distance
/// along the line, um; `None` when `target` lies outside the grown body.
pub fn leaves_body_at(
    target: [f64; 3],
    axis: (f64, f64),
    elevation_deg: f64,
    body: &Body,
    margin: f64,
) -> Option<f64> {
    let u = up_the_shaft((0.0, 0.0), axis, elevation_deg, 1.0);
    let w = [target[0] - body.center.0, target[1] - body.center.1, target[2]];
    let r = body.radius + margin;
    let c = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - r * r;
    if c >= 0.0 {
        return None;
    }
    // |w + s u|^2 = r^2 with |u| = 1: the positive root (c < 0).
    let b = w[0] * u[0] + w[1] * u[1] + w[2] * u[2];
    Some(-b + (b * b - c).sqrt())
}

/// Euclidean distance between two points.
pub fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// Indices of `embryos` in visiting order: from `tip`, each time the
/// nearest embryo that lies in no other remaining embryo's way (ties by
/// position, a deterministic order whatever the detector's order).
///
/// An embryo lies in another's way when the pipette, coming in along its
/// `axis` (the unit direction from the tip back up the shaft), would pass
/// within `margin_px` of its chorion on the way to the other's centre: it
/// is injected after that one, so no approach runs over an embryo already
/// pierced. When every remaining embryo is in some other's way (they block
/// each other), the nearest goes first.
pub fn visiting_order(embryos: &[Embryo], tip: (f64, f64), axis: (f64, f64), margin_px: f64) -> Vec<usize> {
    let mut left: Vec<usize> = (0..embryos.len()).collect();
    left.sort_by(|&i, &j| {
        let (a, b) = (embryos[i].center, embryos[j].center);
        a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1))
    });
    let mut at = tip;
    let mut order = Vec::with_capacity(left.len());
    while !left.is_empty() {
        let free = |i: usize| {
            !left
                .iter()
                .any(|&j| j != i && in_the_way(&embryos[i], &embryos[j], axis, margin_px))
        };
        let pick = |only_free: bool| {
            left.iter()
                .enumerate()
                .filter(|&(_, &i)| !only_free || free(i))
                .map(|(k, &i)| (k, dist(at, embryos[i].center)))
                .fold(None, |best: Option<(usize, f64)>, c| match best {
                    Some(b) if b.1 <= c.1 => Some(b),
                    _ => Some(c),
                })
        };
        let Some((k, _)) = pick(true).or_else(|| pick(false)) else {
            break;
        };
        let i = left.remove(k);
        at = embryos[i].center;
        order.push(i);
    }
    order
}

/// True when `blocker` lies in the way of the pipette coming along `axis`
/// to the centre of `target`: the ray from that centre back along the axis
/// passes within the blocker's major semi-axis plus `margin_px` of its centre.
pub fn in_the_way(blocker: &Embryo, target: &Embryo, axis: (f64, f64), margin_px: f64) -> bool {
    let (dx, dy) = (
        blocker.center.0 - target.center.0,
        blocker.center.1 - target.center.1,
    );
    let along = dx * axis.0 + dy * axis.1;
    let across = (dx * axis.1 - dy * axis.0).abs();
    let reach = 0.5 * blocker.axes.0.max(blocker.axes.1) + margin_px;
    // Behind the target (the pipette's side), or beside the ray but near its start.
    let nearest = if along > 0.0 { across } else { dx.hypot(dy) };
    nearest < reach
}

/// The order in which to visit the fields of `fields_um` (stage x, y um):
/// the first field first (the stage and the pipette start there), then a
/// short path through the others, measured as a stage move takes: the
/// axes move together, so the longer one sets the time.
pub fn field_order(fields_um: &[[f64; 2]]) -> Vec<usize> {
    let Some((first, rest)) = fields_um.split_first() else {
        return Vec::new();
    };
    let points: Vec<(f64, f64)> = rest.iter().map(|p| (p[0], p[1])).collect();
    let chebyshev = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs().max((a.1 - b.1).abs());
    let mut order = vec![0];
    order.extend(
        tour(&points, (first[0], first[1]), chebyshev)
            .into_iter()
            .map(|k| k + 1),
    );
    order
}

/// A short open path from `start` through every point of `points`: nearest
/// neighbour first (ties to the lower index), then 2-opt (reversing any
/// stretch of the path that makes it shorter under `d`) until no reversal
/// helps. Returns the indices of `points` in path order. Deterministic.
pub fn tour(
    points: &[(f64, f64)],
    start: (f64, f64),
    d: impl Fn((f64, f64), (f64, f64)) -> f64,
) -> Vec<usize> {
    let n = points.len();
    let mut left: Vec<usize> = (0..n).collect();
    let mut path = Vec::with_capacity(n);
    let mut at = start;
    while !left.is_empty() {
        let (k, _) = left
            .iter()
            .enumerate()
            .map(|(k, &i)| (k, d(at, points[i])))
            .fold((0, f64::INFINITY), |best, c| if c.1 < best.1 { c } else { best });
        let i = left.remove(k);
        at = points[i];
        path.push(i);
    }
    // 2-opt on the open path start -> path[0] -> ... -> path[n-1]: reversing
    // path[i..=j] changes only the edge into path[i] and the one out of path[j].
    let node = |path: &[usize], k: Option<usize>| k.map_or(start, |k| points[path[k]]);
    // Each pass only shortens the path: a bounded number of passes ends it
    // even when rounding would make two reversals undo each other.
    for _ in 0..n.max(1) * 4 {
        let mut improved = false;
        for i in 0..n {
            for j in i + 1..n {
                let before = node(&path, i.checked_sub(1));
                let (a, b) = (points[path[i]], points[path[j]]);
                let mut delta = d(before, b) - d(before, a);
                if j + 1 < n {
                    let after = points[path[j + 1]];
                    delta += d(a, after) - d(b, after);
                }
                if delta < -1e-9 {
                    path[i..=j].reverse();
                    improved = true;
                }
            }
        }
        if !improved {
            break;
        }
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_s_own_ball_reaches_its_chorion_towards_the_approach_point_not_beyond() {
        // Lying across a pipette from +x: 300 px across it, 270 along it.
        let e = embryo((500.0, 400.0), (600.0, 540.0), 90.0);
        let approach = approach_through(&e, e.center, 0.0, 30.0);
        assert!((approach.0 - 800.0).abs() < 1e-6, "{approach:?}");
        let p = (approach.0 * 2.0, approach.1 * 2.0);
        let inside = |b: &Body| dist(p, b.center) < b.radius + 20.0;
        // The ball of the major semi-axis, with the clearance, holds it ...
        assert!(inside(&Body::of(&e, 2.0)));
        // ... the ball towards the approach point leaves it the margin.
        let own = Body::toward(&e, approach, 2.0);
        assert!((own.radius - 540.0).abs() < 1e-6, "{own:?}");
        assert!(!inside(&own));
    }

    #[test]
    fn the_yolk_s_spare_aims_lie_inside_it_the_deeper_side_first() {
        let yolk = vision::Ellipse {
            center: (500.0, 400.0),
            axes: (320.0, 280.0),
            angle_deg: 30.0,
        };
        let axis = (1.0, 0.0);
        let aims = yolk_aims(&yolk, axis);
        assert_eq!(aims.len(), 10);
        for p in &aims {
            // Within half the radius: inside the yolk's ellipse shrunk by half.
            let half = vision::Ellipse {
                axes: (0.5 * yolk.axes.0 + 1e-6, 0.5 * yolk.axes.1 + 1e-6),
                ..yolk
            };
            assert!(half.contains(*p), "{p:?}");
            assert!(dist(*p, yolk.center) > 1.0, "{p:?} is the centre");
        }
        // The first goes away from the pipette's side (against the axis).
        assert!(aims[0].0 < yolk.center.0 && (aims[0].1 - yolk.center.1).abs() < 1e-9);
        // The nearer ring comes first.
        let d: Vec<f64> = aims.iter().map(|p| dist(*p, yolk.center)).collect();
        assert!(d[..5].iter().all(|a| d[5..].iter().all(|b| a < b)), "{d:?}");
    }

    /// A seeded generator of numbers uniform in `lo..hi`, for random cases.
    fn uniform(seed: u64) -> impl FnMut(f64, f64) -> f64 {
        let mut x = seed;
        move |lo, hi| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            lo + (x >> 11) as f64 / (1u64 << 53) as f64 * (hi - lo)
        }
    }

    fn embryo(center: (f64, f64), axes: (f64, f64), angle_deg: f64) -> Embryo {
        Embryo {
            center,
            axes,
            angle_deg,
            block: 21,
            param1: 5.0,
            confidence: 0.9,
            dead: false,
            yolk: None,
            cell: None,
            reproduces: true,
        }
    }

    #[test]
    fn a_segment_meets_a_rectangle_only_where_it_crosses_it() {
        let (lo, hi) = ((0.0, 0.0), (100.0, 50.0));
        assert!(
            segment_meets_rect((-10.0, 25.0), (110.0, 25.0), lo, hi),
            "straight across"
        );
        assert!(
            segment_meets_rect((50.0, 25.0), (50.0, 25.0), lo, hi),
            "a point inside"
        );
        assert!(
            !segment_meets_rect((110.0, -10.0), (130.0, 80.0), lo, hi),
            "beside it"
        );
        assert!(
            !segment_meets_rect((90.0, -30.0), (130.0, 10.0), lo, hi),
            "past the corner"
        );
        assert!(
            segment_meets_rect((90.0, -5.0), (110.0, 5.0), lo, hi),
            "across the corner"
        );
        // Against sampling the segment finely: an independent check on random cases.
        let mut u = uniform(12345);
        let mut r = || u(-100.0, 200.0);
        for _ in 0..2000 {
            let (a, b) = ((r(), r()), (r(), r()));
            let sampled = (0..=4000).any(|k| {
                let t = k as f64 / 4000.0;
                let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                p.0 >= lo.0 && p.0 <= hi.0 && p.1 >= lo.1 && p.1 <= hi.1
            });
            if sampled {
                assert!(segment_meets_rect(a, b, lo, hi), "{a:?} {b:?}");
            }
        }
    }

    /// The lowest height (above the end's plane) the end pose's shaft
    /// reaches over horizontal point `q`: a second formulation of the
    /// shaft, as a ray from the tip, for the descent's test.
    fn shaft_height_over(end: [f64; 3], axis: (f64, f64), elevation_deg: f64, q: (f64, f64)) -> Option<f64> {
        let (dx, dy) = (q.0 - end[0], q.1 - end[1]);
        let along = dx * axis.0 + dy * axis.1;
        let across = (dx * axis.1 - dy * axis.0).abs();
        (along >= 0.0 && across < 1e-6).then(|| along * elevation_deg.to_radians().tan())
    }

    #[test]
    fn every_pose_of_a_descent_is_the_end_pose_raised() {
        let mut r = uniform(99);
        for _ in 0..500 {
            let deg = r(0.0, 360.0_f64).to_radians();
            let axis = (deg.cos(), deg.sin());
            let end = [r(-3000.0, 3000.0), r(-3000.0, 3000.0), r(0.0, 2000.0)];
            let start = [r(-3000.0, 3000.0), r(-3000.0, 3000.0), end[2] + r(1.0, 1500.0)];
            let elevation = r(10.0, 80.0);
            let Some(q) = descent_start(start, end, axis, elevation) else {
                // Only when the start lies behind the end, away from the shaft.
                let along = (start[0] - end[0]) * axis.0 + (start[1] - end[1]) * axis.1;
                assert!(along <= 0.0, "{start:?} {end:?}");
                continue;
            };
            assert_eq!(q[2], start[2], "the cruise stays at the start's height");
            for k in 0..=50 {
                let t = k as f64 / 50.0;
                let p = [0, 1, 2].map(|i| end[i] + t * (q[i] - end[i]));
                let over =
                    shaft_height_over(end, axis, elevation, (p[0], p[1])).expect("on the shaft's line");
                assert!(
                    p[2] - end[2] >= over - 1e-6,
                    "below the end's shaft at {t}: {p:?}"
                );
            }
            // A pipette steeper than claimed is not covered; a shallower one is.
            let shallower = shaft_height_over(end, axis, elevation * 0.5, (q[0], q[1])).expect("on the line");
            assert!(q[2] - end[2] >= shallower);
        }
    }

    #[test]
    fn the_shaft_meets_a_ball_it_passes_through_and_not_one_it_clears() {
        // Against points sampled along the shaft: a second formulation.
        let sampled = |tip: [f64; 3], axis: (f64, f64), deg: f64, b: &Body, c: f64| {
            let e: f64 = deg.to_radians();
            (0..20_000).any(|k| {
                let s = k as f64 * 0.5;
                let p = [
                    tip[0] + s * axis.0 * e.cos(),
                    tip[1] + s * axis.1 * e.cos(),
                    tip[2] + s * e.sin(),
                ];
                ((p[0] - b.center.0).powi(2) + (p[1] - b.center.1).powi(2) + p[2].powi(2)).sqrt()
                    < b.radius + c
            })
        };
        let mut r = uniform(7);
        let mut both = [0, 0];
        for _ in 0..400 {
            let a: f64 = r(0.0, 360.0_f64).to_radians();
            let axis = (a.cos(), a.sin());
            let tip = [r(-1500.0, 1500.0), r(-1500.0, 1500.0), r(0.0, 400.0)];
            // Somewhere beside or behind the tip, up the shaft's way.
            let (along, across) = (r(-500.0, 2000.0), r(-900.0, 900.0));
            let b = Body {
                center: (
                    tip[0] + along * axis.0 - across * axis.1,
                    tip[1] + along * axis.1 + across * axis.0,
                ),
                radius: r(300.0, 700.0),
            };
            let deg = r(15.0, 75.0);
            let sh = Shaft {
                axis,
                elevation_deg: deg,
                taper: 0.0,
            };
            let exact = pose_meets(tip, &sh, &b, 10.0);
            // Sampling every 0.5 um can miss a graze by a hair: compare away from it.
            if pose_meets(tip, &sh, &b, 11.0) == pose_meets(tip, &sh, &b, 9.0) {
                assert_eq!(
                    exact,
                    sampled(tip, axis, deg, &b, 10.0),
                    "{tip:?} {axis:?} {deg} {b:?}"
                );
            }
            both[usize::from(exact)] += 1;
        }
        assert!(both[0] > 50 && both[1] > 50, "{both:?}");
        // A neighbour right behind the tip: under a 30 degree shaft, clear of a 60 degree one.
        let b = Body {
            center: (1100.0, 0.0),
            radius: 600.0,
        };
        let at = |deg: f64, taper: f64| Shaft {
            axis: (1.0, 0.0),
            elevation_deg: deg,
            taper,
        };
        assert!(pose_meets([0.0, 0.0, 0.0], &at(30.0, 0.0), &b, 0.0));
        assert!(!pose_meets([0.0, 0.0, 0.0], &at(60.0, 0.0), &b, 0.0));
        // A shank that widens reaches a body a thin ray clears: 1100 um out
        // at 55 degrees the ray passes 301 um from the surface.
        let gap = |deg: f64| 1100.0 * deg.to_radians().sin() - 600.0;
        assert!(gap(55.0) > 300.0 && gap(55.0) < 302.0);
        assert!(!pose_meets([0.0, 0.0, 0.0], &at(55.0, 0.1), &b, 0.0));
        assert!(pose_meets([0.0, 0.0, 0.0], &at(55.0, 0.3), &b, 0.0));
        let path = path_meets(
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 900.0],
            &at(30.0, 0.0),
            &[b],
            0.0,
            10.0,
        );
        assert_eq!(path, Some(0), "the path starts under it");
    }

    #[test]
    fn each_target_is_aimed_at_its_own_part_of_the_embryo() {
        let mut e = embryo((500.0, 400.0), (620.0, 600.0), 0.0);
        assert_eq!(target_point(&e, Target::Center), Some((500.0, 400.0)));
        assert_eq!(
            target_point(&e, Target::Yolk),
            None,
            "no yolk seen: no yolk to aim at"
        );
        assert_eq!(target_point(&e, Target::Cell), None);
        assert_eq!(
            aim_point(&e, Target::Yolk),
            Some(((500.0, 400.0), true)),
            "fallback"
        );
        assert_eq!(aim_point(&e, Target::Cell), None, "no cell: nothing to aim at");
        let part = |center| vision::Ellipse {
            center,
            axes: (300.0, 280.0),
            angle_deg: 0.0,
        };
        e.yolk = Some(part((480.0, 420.0)));
        e.cell = Some(part((560.0, 300.0)));
        assert_eq!(target_point(&e, Target::Yolk), Some((480.0, 420.0)));
        assert_eq!(target_point(&e, Target::Cell), Some((560.0, 300.0)));
        assert_eq!(target_point(&e, Target::Center), Some((500.0, 400.0)));
        assert_eq!(aim_point(&e, Target::Yolk), Some(((480.0, 420.0), false)));
        assert_eq!(aim_point(&e, Target::Cell), Some(((560.0, 300.0), false)));
    }

    #[test]
    fn radius_follows_the_axes() {
        assert!((ellipse_radius((600.0, 400.0), 0.0, 0.0) - 300.0).abs() < 1e-9);
        assert!((ellipse_radius((600.0, 400.0), 0.0, std::f64::consts::FRAC_PI_2) - 200.0).abs() < 1e-9);
        assert!((ellipse_radius((600.0, 400.0), 90.0, 0.0) - 200.0).abs() < 1e-9);
        assert_eq!(ellipse_radius((0.0, 0.0), 0.0, 1.0), 0.0);
    }

    #[test]
    fn approach_is_beside_the_embryo_on_the_pipette_side() {
        let e = embryo((500.0, 400.0), (620.0, 600.0), 0.0);
        let p = approach_point(&e, 0.0, 30.0);
        assert!((p.0 - 840.0).abs() < 1e-9 && (p.1 - 400.0).abs() < 1e-9, "{p:?}");
        let q = approach_point(&e, 180.0, 30.0);
        assert!((q.0 - 160.0).abs() < 1e-6, "{q:?}");
    }

    #[test]
    fn an_off_centre_target_is_approached_along_the_axis_through_it() {
        // A round chorion of radius 300 px centred at (500, 400).
        let e = embryo((500.0, 400.0), (600.0, 600.0), 0.0);
        // 100 px above the centre, the ray to +x leaves at sqrt(300^2 - 100^2).
        let p = approach_through(&e, (500.0, 300.0), 0.0, 30.0);
        let want = 500.0 + (300.0f64.powi(2) - 100.0f64.powi(2)).sqrt() + 30.0;
        assert!((p.0 - want).abs() < 1e-9 && (p.1 - 300.0).abs() < 1e-9, "{p:?}");
        // Along a tilted axis the approach point stays on the line through the target.
        let q = approach_through(&e, (450.0, 420.0), 30.0, 30.0);
        let back = ((q.1 - 420.0).atan2(q.0 - 450.0)).to_degrees();
        assert!((back - 30.0).abs() < 1e-9, "{q:?}");
        let r = ((q.0 - 500.0).powi(2) + (q.1 - 400.0).powi(2)).sqrt();
        assert!(r > 300.0 && r < 331.0, "30 px outside the chorion: {r}");
    }

    #[test]
    fn line_points_are_evenly_spaced_and_end_on_the_target() {
        let pts = line_points((0.0, 0.0), (100.0, 0.0), 30.0);
        assert_eq!(pts.len(), 4);
        assert_eq!(pts[3], (100.0, 0.0));
        assert!(pts.windows(2).all(|w| (w[1].0 - w[0].0 - 25.0).abs() < 1e-9));
        assert_eq!(line_points((1.0, 1.0), (1.0, 1.0), 10.0), vec![(1.0, 1.0)]);
    }

    fn length(points: &[(f64, f64)], start: (f64, f64), order: &[usize]) -> f64 {
        let mut at = start;
        let mut sum = 0.0;
        for &i in order {
            sum += dist(at, points[i]);
            at = points[i];
        }
        sum
    }

    /// The shortest open path by trying every order (small n only).
    fn brute_force(points: &[(f64, f64)], start: (f64, f64)) -> f64 {
        fn go(points: &[(f64, f64)], at: (f64, f64), left: &mut Vec<usize>, sum: f64, best: &mut f64) {
            if left.is_empty() {
                *best = best.min(sum);
                return;
            }
            for k in 0..left.len() {
                let i = left.remove(k);
                go(points, points[i], left, sum + dist(at, points[i]), best);
                left.insert(k, i);
            }
        }
        let mut best = f64::INFINITY;
        go(points, start, &mut (0..points.len()).collect(), 0.0, &mut best);
        best
    }

    #[test]
    fn the_tour_visits_every_point_once_and_is_near_the_shortest() {
        let mut rng = 12345u64;
        let mut next = move || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (rng >> 33) as f64 / (1u64 << 31) as f64
        };
        for n in 0..8 {
            for _ in 0..20 {
                let pts: Vec<(f64, f64)> = (0..n).map(|_| (1000.0 * next(), 1000.0 * next())).collect();
                let start = (1000.0 * next(), 1000.0 * next());
                let order = tour(&pts, start, dist);
                let mut seen = order.clone();
                seen.sort_unstable();
                assert_eq!(seen, (0..n).collect::<Vec<_>>(), "each point once");
                let (got, best) = (length(&pts, start, &order), brute_force(&pts, start));
                // 2-opt is not optimal, but on a handful of points it comes close.
                assert!(got <= 1.15 * best + 1e-6, "n {n}: {got} vs the best {best}");
                // Never longer than nearest-neighbour alone (which the 2-opt starts from).
                assert!(got <= length(&pts, start, &tour_nn(&pts, start)) + 1e-6);
            }
        }
    }

    fn tour_nn(points: &[(f64, f64)], start: (f64, f64)) -> Vec<usize> {
        let mut left: Vec<usize> = (0..points.len()).collect();
        let mut at = start;
        let mut out = Vec::new();
        while !left.is_empty() {
            let k = (0..left.len())
                .min_by(|&a, &b| dist(at, points[left[a]]).total_cmp(&dist(at, points[left[b]])))
                .unwrap_or(0);
            let i = left.remove(k);
            at = points[i];
            out.push(i);
        }
        out
    }

    #[test]
    fn the_fields_of_a_dish_are_visited_without_going_back_to_each_rows_start() {
        // Five fields a row, the plan row-major: the return to a row's start is a long move.
        let plan: Vec<[f64; 2]> = (0..10)
            .map(|i| [3000.0 * (i % 5) as f64, 2600.0 * (i / 5) as f64])
            .collect();
        let order = field_order(&plan);
        assert_eq!(order[0], 0, "the stage starts on the first field");
        let cheb = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs().max((a[1] - b[1]).abs());
        let length = |o: &[usize]| o.windows(2).map(|w| cheb(plan[w[0]], plan[w[1]])).sum::<f64>();
        let plan_order: Vec<usize> = (0..10).collect();
        let serpentine = [0, 1, 2, 3, 4, 9, 8, 7, 6, 5];
        // Back and forth (or zig-zag: a diagonal costs a stage no more than its longer axis).
        assert!(length(&order) <= 1.02 * length(&serpentine), "{order:?}");
        assert!(length(&order) < 0.8 * length(&plan_order), "{order:?}");
        assert_eq!(field_order(&plan[..1]), vec![0]);
        assert!(field_order(&[]).is_empty());
    }

    #[test]
    fn order_is_nearest_the_tip_first_unless_one_is_in_the_others_way() {
        let es = vec![
            embryo((300.0, 300.0), (400.0, 400.0), 0.0),
            embryo((900.0, 500.0), (400.0, 400.0), 0.0),
            embryo((600.0, 800.0), (400.0, 400.0), 0.0),
        ];
        // The pipette comes in from below (its shaft points down the image): no embryo is in another's way.
        assert_eq!(
            visiting_order(&es, (1000.0, 500.0), (0.0, 1.0), 10.0),
            vec![1, 2, 0]
        );
        // From the right, embryo 1 lies in embryo 0's way.
        let pair = vec![
            embryo((310.0, 480.0), (600.0, 600.0), 0.0),
            embryo((905.0, 500.0), (600.0, 600.0), 0.0),
        ];
        assert!(in_the_way(&pair[1], &pair[0], (1.0, 0.0), 10.0));
        assert!(!in_the_way(&pair[0], &pair[1], (1.0, 0.0), 10.0));
        // The tip is nearer embryo 1, but embryo 0 goes first: its approach runs over embryo 1.
        assert_eq!(
            visiting_order(&pair, (1200.0, 500.0), (1.0, 0.0), 10.0),
            vec![0, 1]
        );
        // With the pipette from the left the near one is also the free one.
        assert_eq!(visiting_order(&pair, (0.0, 500.0), (-1.0, 0.0), 10.0), vec![1, 0]);
        assert!(in_view((10.0, 10.0), (100, 100), 5.0));
        assert!(!in_view((96.0, 10.0), (100, 100), 5.0));
    }

    #[test]
    fn the_line_up_the_shaft_leaves_a_body_on_its_surface() {
        let axis = (0.8, 0.6);
        let b = Body {
            center: (100.0, -50.0),
            radius: 600.0,
        };
        for target in [
            [100.0, -50.0, 0.0],
            [350.0, 40.0, 0.0],
            [-200.0, -300.0, 0.0],
            [350.0, 40.0, 150.0],
        ] {
            let s = leaves_body_at(target, axis, 30.0, &b, 20.0).expect("inside");
            let p = up_the_shaft((target[0], target[1]), axis, 30.0, s);
            let z = p[2] + target[2];
            let r = ((p[0] - b.center.0).powi(2) + (p[1] - b.center.1).powi(2) + z * z).sqrt();
            assert!((r - 620.0).abs() < 1e-6, "{target:?}: {r}");
            assert!(s > 0.0);
        }
        assert_eq!(leaves_body_at([800.0, -50.0, 0.0], axis, 30.0, &b, 20.0), None);
        // Inside the ball's section through the working plane, outside the ball higher up.
        assert_eq!(leaves_body_at([100.0, -50.0, 630.0], axis, 30.0, &b, 20.0), None);
    }

    /// The claim the axial insertion rests on, checked pose by pose: a
    /// pipette sliding down its own line meets a body on the way only when
    /// its final pose meets it.
    #[test]
    fn sliding_along_its_own_line_the_pipette_meets_only_what_its_final_pose_meets() {
        let mut r = uniform(11);
        for _ in 0..300 {
            let a = r(0.0, std::f64::consts::TAU);
            let axis = (a.cos(), a.sin());
            let elevation = r(10.0, 80.0);
            let target = (r(-500.0, 500.0), r(-500.0, 500.0));
            let b = Body {
                center: (r(-1500.0, 1500.0), r(-1500.0, 1500.0)),
                radius: r(300.0, 700.0),
            };
            let shaft = Shaft {
                axis,
                elevation_deg: elevation,
                taper: r(0.0, 0.03),
            };
            let end = pose_meets([target.0, target.1, 0.0], &shaft, &b, 20.0);
            let top = up_the_shaft(target, axis, elevation, 2000.0);
            let path = path_meets(top, [target.0, target.1, 0.0], &shaft, &[b], 20.0, 5.0);
            assert_eq!(path.is_some(), end, "{axis:?} {elevation} {target:?} {b:?}");
        }
    }
}
