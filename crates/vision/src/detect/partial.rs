//! Embryos cut by the frame's border: never targets, but obstacles to the
//! pipette, whose shaft reaches far behind its tip over what the camera
//! only half sees.
//!
//! The visible membrane of a cut chorion is an arc that ends at the frame's
//! edge. Every smooth arc ending near the border seeds a circle (a chorion
//! is nearly round, and a circle is far steadier than an ellipse on a short
//! arc); the arcs lying on it are gathered and the circle refitted. It is a
//! partial embryo when its diameter is in the accepted range, it reaches
//! beyond the frame, and dark borders support most of the part of its
//! perimeter that lies inside the frame. Straight borders (the pipette's
//! shaft, a glass edge) give no arcs, and a yolk's arc is too tightly curved.

use super::arcs::{Arc, Scale};

/// An embryo cut by the frame's border, seen only in part.
///
/// It is never a target: the detector reports it apart from the whole
/// embryos so that only clearance checks use it.
#[derive(Debug, Clone, PartialEq)]
pub struct PartialEmbryo {
    /// Centre of the circle fitted to the visible membrane, frame pixels
    /// (it may lie outside the frame).
    pub center: (f64, f64),
    /// Radius of that circle, pixels.
    pub radius: f64,
    /// Fraction of the circle's perimeter inside the frame (0..1).
    pub visible: f64,
    /// Fraction of the in-frame perimeter on dark borders (0..1).
    pub support: f64,
    /// A disc, (centre, radius) in pixels, holding every border point seen
    /// of this object and any chorion up to the largest accepted diameter
    /// that shares the fitted circle's innermost point: the obstacle to keep
    /// clear of when the fit of a short arc is uncertain.
    pub bound: ((f64, f64), f64),
}

/// A partial embryo in downscaled coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PartialCandidate {
    center: (f64, f64),
    radius: f64,
    visible: f64,
    support: f64,
    bound: ((f64, f64), f64),
}

/// Samples along a circle for the in-frame support measure.
const SAMPLES: usize = 90;

/// Least fraction of a circle's perimeter that must lie in the frame for
/// its support to mean anything.
const MIN_VISIBLE: f64 = 0.12;

/// Samples this close to the frame's edge (downscaled px) are not counted:
/// a border-touching object's contour runs along the edge itself.
const EDGE_GUARD: f64 = 2.0;

/// Reusable buffers for [`find_partial`].
#[derive(Debug, Default)]
pub(crate) struct PartialScratch {
    members: Vec<usize>,
    pts: Vec<(f64, f64)>,
    seen: Vec<Vec<usize>>,
}

/// Appends to `out` the partial embryos among `arcs` of one binary image of
/// `sw x sh` (downscaled) whose dilated borders are `edges`.
pub(crate) fn find_partial(
    arcs: &[Arc],
    edges: &[u8],
    (sw, sh): (usize, usize),
    scale: Scale,
    min_support: f64,
    scratch: &mut PartialScratch,
    out: &mut Vec<PartialCandidate>,
) {
    let near_border = 2.0 * scale.step() as f64 + 2.0;
    let (r_lo, r_hi) = (0.45 * scale.d_min, 0.55 * scale.d_max + 1.0);
    let tol = 1.5;
    scratch.seen.clear();
    for (s, seed) in arcs.iter().enumerate() {
        if !ends_near_border(seed, sw, sh, near_border) {
            continue;
        }
        let Some(mut c) = fit_in_range(&seed.points, (r_lo, r_hi)) else {
            continue;
        };
        scratch.members.clear();
        scratch.members.push(s);
        for (i, arc) in arcs.iter().enumerate() {
            if i == s {
                continue;
            }
            let near = arc
                .points
                .iter()
                .filter(|&&q| ((q.0 - c.0).hypot(q.1 - c.1) - c.2).abs() <= tol)
                .count();
            if near * 10 >= arc.points.len() * 8 {
                scratch.members.push(i);
            }
        }
        if scratch.members.len() > 1 {
            scratch.pts.clear();
            for &m in &scratch.members {
                scratch.pts.extend_from_slice(&arcs[m].points);
            }
            match fit_in_range(&scratch.pts, (r_lo, r_hi)) {
                Some(refit) => c = refit,
                None => continue,
            }
        }
        scratch.members.sort_unstable();
        if scratch.seen.contains(&scratch.members) {
            continue;
        }
        scratch.seen.push(scratch.members.clone());
        let (cx, cy, r) = c;
        let inside = cx - r >= -1.0 && cy - r >= -1.0 && cx + r <= sw as f64 && cy + r <= sh as f64;
        if inside || !(r_lo..=r_hi).contains(&r) {
            continue;
        }
        let points = || scratch.members.iter().flat_map(|&m| arcs[m].points.iter());
        let (n, d) = points().fold((0usize, 0.0), |acc, q| {
            (acc.0 + 1, acc.1 + ((q.0 - cx).hypot(q.1 - cy) - r).abs())
        });
        if n == 0 || d / n as f64 > tol {
            continue;
        }
        let (visible, support) = in_frame_support((cx, cy, r), edges, sw, sh);
        if visible < MIN_VISIBLE || support < min_support {
            continue;
        }
        // The disc of the largest radius tangent inside at the circle's
        // innermost point holds the whole circle; it is widened to every
        // border point seen, should the fit be off.
        let big = (0.5 * scale.d_max).max(r);
        let (mx, my) = (0.5 * sw as f64, 0.5 * sh as f64);
        let norm = (cx - mx).hypot(cy - my);
        let u = if norm > 1e-9 {
            ((cx - mx) / norm, (cy - my) / norm)
        } else {
            (1.0, 0.0)
        };
        let bc = (cx + (big - r) * u.0, cy + (big - r) * u.1);
        let reach = points().fold(big, |m, q| m.max((q.0 - bc.0).hypot(q.1 - bc.1)));
        out.push(PartialCandidate {
            center: (cx, cy),
            radius: r,
            visible,
            support,
            bound: (bc, reach),
        });
    }
}

/// Whether either end of `arc` lies within `d` px of the frame's edge.
fn ends_near_border(arc: &Arc, sw: usize, sh: usize, d: f64) -> bool {
    let (w, h) = (sw as f64 - 1.0, sh as f64 - 1.0);
    let near = |p: &(f64, f64)| p.0 <= d || p.1 <= d || p.0 >= w - d || p.1 >= h - d;
    arc.points.first().is_some_and(near) || arc.points.last().is_some_and(near)
}

/// (fraction of the circle inside the frame, fraction of those samples on a
/// dark border), samples within [`EDGE_GUARD`] of the edge left out.
fn in_frame_support((cx, cy, r): (f64, f64, f64), edges: &[u8], sw: usize, sh: usize) -> (f64, f64) {
    let (mut inside, mut hit) = (0usize, 0usize);
    for k in 0..SAMPLES {
        let t = k as f64 * std::f64::consts::TAU / SAMPLES as f64;
        let (x, y) = ((cx + r * t.cos()).round(), (cy + r * t.sin()).round());
        if x < EDGE_GUARD
            || y < EDGE_GUARD
            || x > sw as f64 - 1.0 - EDGE_GUARD
            || y > sh as f64 - 1.0 - EDGE_GUARD
        {
            continue;
        }
        inside += 1;
        if edges[y as usize * sw + x as usize] != 0 {
            hit += 1;
        }
    }
    let visible = inside as f64 / SAMPLES as f64;
    (
        visible,
        if inside == 0 {
            0.0
        } else {
            hit as f64 / inside as f64
        },
    )
}

/// The circle nearest `points` ([`fit_circle`]) when its radius is within
/// `range`, else the nearest with its radius held at the range's nearer end
/// ([`fit_centre`]): a short arc (a sliver of a chorion at the border, or
/// one cut by the pipette) fixes the centre's direction well but not the
/// radius, which the embryo's known size then sets.
fn fit_in_range(points: &[(f64, f64)], (lo, hi): (f64, f64)) -> Option<(f64, f64, f64)> {
    let c = fit_circle(points)?;
    if (lo..=hi).contains(&c.2) {
        return Some(c);
    }
    fit_centre(points, c.2.clamp(lo, hi), (c.0, c.1))
}

/// The centre of the circle of radius `r` nearest `points`, by Gauss-Newton
/// steps from a centre on the line from the middle point through `towards`.
fn fit_centre(points: &[(f64, f64)], r: f64, towards: (f64, f64)) -> Option<(f64, f64, f64)> {
    let m = *points.get(points.len() / 2)?;
    let (ux, uy) = (towards.0 - m.0, towards.1 - m.1);
    let n = ux.hypot(uy);
    if n.is_nan() || n <= 1e-9 {
        return None;
    }
    let (mut cx, mut cy) = (m.0 + r * ux / n, m.1 + r * uy / n);
    for _ in 0..10 {
        let (mut a, mut b, mut d, mut g0, mut g1) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in points {
            let (dx, dy) = (p.0 - cx, p.1 - cy);
            let dist = dx.hypot(dy);
            if dist < 1e-9 {
                continue;
            }
            let (jx, jy, e) = (-dx / dist, -dy / dist, dist - r);
            a += jx * jx;
            b += jx * jy;
            d += jy * jy;
            g0 -= jx * e;
            g1 -= jy * e;
        }
        let det = a * d - b * b;
        if det.is_nan() || det.abs() <= 1e-12 {
            return None;
        }
        let (sx, sy) = ((g0 * d - g1 * b) / det, (g1 * a - g0 * b) / det);
        cx += sx;
        cy += sy;
        if sx.abs().max(sy.abs()) < 1e-6 {
            break;
        }
    }
    (cx.is_finite() && cy.is_finite()).then_some((cx, cy, r))
}

/// The circle (centre x, centre y, radius) nearest `points` in the sense
/// of the distances to its perimeter: an algebraic (Kasa) fit, then
/// Gauss-Newton steps on the geometric distances, which the algebraic fit
/// biases towards smaller circles on short arcs. `None` for fewer than
/// three points or points on a line.
pub(crate) fn fit_circle(points: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (mx / n, my / n);
    // Kasa: minimise sum (u^2 + v^2 - 2 a u - 2 b v - c)^2 in centred u, v.
    let (mut suu, mut suv, mut svv, mut suz, mut svz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let (u, v) = (p.0 - mx, p.1 - my);
        let z = u * u + v * v;
        suu += u * u;
        suv += u * v;
        svv += v * v;
        suz += u * z;
        svz += v * z;
    }
    let det = suu * svv - suv * suv;
    if det.is_nan() || det.abs() <= 1e-9 * (suu * svv).max(1e-12) {
        return None;
    }
    let a = 0.5 * (suz * svv - svz * suv) / det;
    let b = 0.5 * (svz * suu - suz * suv) / det;
    let (mut cx, mut cy) = (a + mx, b + my);
    let mut r = points.iter().map(|p| (p.0 - cx).hypot(p.1 - cy)).sum::<f64>() / n;
    for _ in 0..8 {
        // Normal equations of J^T J d = -J^T e, J rows (-(x-cx)/d, -(y-cy)/d, -1).
        let mut m = [[0.0f64; 3]; 3];
        let mut g = [0.0f64; 3];
        for p in points {
            let (dx, dy) = (p.0 - cx, p.1 - cy);
            let d = dx.hypot(dy);
            if d < 1e-9 {
                continue;
            }
            let j = [-dx / d, -dy / d, -1.0];
            let e = d - r;
            for (row, jr) in m.iter_mut().zip(j) {
                for (cell, jc) in row.iter_mut().zip(j) {
                    *cell += jr * jc;
                }
            }
            for (gi, ji) in g.iter_mut().zip(j) {
                *gi -= ji * e;
            }
        }
        let step = solve3(m, g)?;
        cx += step[0];
        cy += step[1];
        r += step[2];
        if step.iter().map(|s| s.abs()).fold(0.0, f64::max) < 1e-6 {
            break;
        }
    }
    (r.is_finite() && r > 0.0 && cx.is_finite() && cy.is_finite()).then_some((cx, cy, r))
}

/// Solves the 3x3 system `m x = g` by Cramer's rule; `None` when singular.
fn solve3(m: [[f64; 3]; 3], g: [f64; 3]) -> Option<[f64; 3]> {
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    if d.is_nan() || d.abs() <= 1e-12 {
        return None;
    }
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut a = m;
        for (row, gi) in a.iter_mut().zip(g) {
            row[k] = gi;
        }
        *xk = det(a) / d;
    }
    Some(x)
}

/// The partial embryos of `cands` (downscaled by `factor`), best supported
/// first, one per object, none that is one of the whole embryos `whole`
/// (centres and minor axes, full pixels) seen again.
pub(crate) fn merge_partial(
    cands: &mut [PartialCandidate],
    factor: usize,
    whole: &[((f64, f64), f64)],
) -> Vec<PartialEmbryo> {
    cands.sort_by(|a, b| {
        b.support
            .total_cmp(&a.support)
            .then(b.visible.total_cmp(&a.visible))
            .then(a.center.1.total_cmp(&b.center.1))
            .then(a.center.0.total_cmp(&b.center.0))
    });
    let f = factor as f64;
    let to_full = |p: (f64, f64)| (p.0 * f + (f - 1.0) / 2.0, p.1 * f + (f - 1.0) / 2.0);
    let mut out: Vec<PartialEmbryo> = Vec::new();
    for c in cands.iter() {
        let center = to_full(c.center);
        let radius = c.radius * f;
        let same = |(o, r): ((f64, f64), f64)| (o.0 - center.0).hypot(o.1 - center.1) < 0.75 * (r + radius);
        if whole.iter().any(|&(o, minor)| same((o, 0.5 * minor)))
            || out.iter().any(|p| same((p.center, p.radius)))
        {
            continue;
        }
        out.push(PartialEmbryo {
            center,
            radius,
            visible: c.visible,
            support: c.support,
            // Widened by a downscaled pixel for the quantisation of the fit.
            bound: (to_full(c.bound.0), c.bound.1 * f + f),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_circle_is_fitted_from_a_quarter_of_it() {
        let pts: Vec<(f64, f64)> = (0..40)
            .map(|i| {
                let t = 0.4 + i as f64 * (std::f64::consts::FRAC_PI_2 / 40.0);
                // A pixel grid's rounding.
                ((20.0 + 33.0 * t.cos()).round(), (-5.0 + 33.0 * t.sin()).round())
            })
            .collect();
        let (cx, cy, r) = fit_circle(&pts).expect("fits");
        assert!(
            (cx - 20.0).abs() < 1.0 && (cy + 5.0).abs() < 1.0 && (r - 33.0).abs() < 1.0,
            "{cx} {cy} {r}"
        );
        assert_eq!(
            fit_circle(&[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]),
            None,
            "collinear"
        );
        assert_eq!(fit_circle(&pts[..2]), None);
    }

    #[test]
    fn the_bound_holds_every_seen_point_and_the_fitted_circle() {
        let scale = Scale {
            d_min: 60.0,
            d_max: 80.0,
        };
        let (sw, sh) = (160usize, 128usize);
        // A circle of radius 31 centred 10 px beyond the right edge; its dilated border.
        let (cx, cy, r) = (170.0, 64.0, 31.0);
        let mut edges = vec![0u8; sw * sh];
        let mut pts = Vec::new();
        for k in 0..720 {
            let t = k as f64 * std::f64::consts::TAU / 720.0;
            let (x, y) = ((cx + r * t.cos()).round(), (cy + r * t.sin()).round());
            if x < 0.0 || x > (sw - 1) as f64 || y < 0.0 || y > (sh - 1) as f64 {
                continue;
            }
            if pts.last() != Some(&(x, y)) {
                pts.push((x, y));
            }
            for yy in (y as usize).saturating_sub(1)..=(y as usize + 1).min(sh - 1) {
                for xx in (x as usize).saturating_sub(1)..=(x as usize + 1).min(sw - 1) {
                    edges[yy * sw + xx] = 1;
                }
            }
        }
        let find = |points: Vec<(f64, f64)>| {
            let mut out = Vec::new();
            let mut scratch = PartialScratch::default();
            find_partial(
                &[Arc::new(points)],
                &edges,
                (sw, sh),
                scale,
                0.6,
                &mut scratch,
                &mut out,
            );
            out
        };
        let out = find(pts.clone());
        assert_eq!(out.len(), 1, "{out:?}");
        let c = out[0];
        assert!(
            (c.center.0 - cx).abs() < 1.0 && (c.radius - r).abs() < 1.0,
            "{c:?}"
        );
        assert!(c.support > 0.9 && c.visible > 0.2 && c.visible < 0.5, "{c:?}");
        let ((bx, by), br) = c.bound;
        assert!(br >= 40.0 && bx > cx, "{c:?}");
        for p in &pts {
            assert!((p.0 - bx).hypot(p.1 - by) <= br + 1e-9, "{p:?} outside {c:?}");
        }
        // The same arc moved well inside the frame is not partial.
        let out = find(pts.iter().map(|p| (p.0 - 60.0, p.1)).collect());
        assert!(out.is_empty(), "{out:?}");
    }
}
