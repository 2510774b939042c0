//! Contours cut into smooth arcs, and arcs grouped into ellipse candidates.
//!
//! When embryos touch each other, a glass edge or the pipette, their dark
//! rings merge into one object and one ellipse cannot fit its border. The
//! border is therefore cut wherever it turns sharply or turns the wrong way
//! (concave), the straight pieces are dropped, and every long enough arc
//! seeds an ellipse that gathers the other arcs lying on it.

use crate::ellipse::{fit_ellipse, Ellipse};

/// A smooth piece of a contour, in downscaled pixel coordinates.
#[derive(Debug, Clone)]
pub(crate) struct Arc {
    /// The points in tracing order.
    pub points: Vec<(f64, f64)>,
    /// Centre of the points' bounding box.
    pub mid: (f64, f64),
    /// Half the bounding-box diagonal.
    pub reach: f64,
}

impl Arc {
    /// An arc of `points`, with its bounding box's centre and half diagonal.
    pub(crate) fn new(points: Vec<(f64, f64)>) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in &points {
            x0 = x0.min(p.0);
            y0 = y0.min(p.1);
            x1 = x1.max(p.0);
            y1 = y1.max(p.1);
        }
        Self {
            mid: ((x0 + x1) / 2.0, (y0 + y1) / 2.0),
            reach: (x1 - x0).hypot(y1 - y0) / 2.0,
            points,
        }
    }
}

/// Expected embryo size in downscaled pixels, which sets every scale here.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Scale {
    /// Smallest expected diameter.
    pub d_min: f64,
    /// Largest expected diameter.
    pub d_max: f64,
}

impl Scale {
    /// Chord step for measuring turning: a few percent of the perimeter.
    pub(crate) fn step(&self) -> usize {
        ((std::f64::consts::PI * self.d_min / 24.0).round() as usize).max(4)
    }
}

/// Cuts a closed contour into smooth, curved arcs and appends them to `out`.
pub(crate) fn split_into_arcs(points: &[(u32, u32)], scale: Scale, out: &mut Vec<Arc>) {
    let n = points.len();
    let k = scale.step();
    let min_len = (0.1 * std::f64::consts::PI * scale.d_min) as usize;
    if n < 2 * k + 1 || n < min_len.max(6) {
        return;
    }
    let p = |i: usize| {
        let q = points[i % n];
        (q.0 as f64, q.1 as f64)
    };
    // Orientation: positive signed area means convex turns are positive.
    let mut area2 = 0.0;
    for i in 0..n {
        let (a, b) = (p(i), p(i + 1));
        area2 += a.0 * b.1 - b.0 * a.1;
    }
    let sign = if area2 >= 0.0 { 1.0 } else { -1.0 };
    // On a circle of the largest expected radius, a chord step of k turns by ~k/R.
    let expected = k as f64 / (scale.d_max / 2.0);
    let corner = (2.5 * expected).max(45f64.to_radians());
    let concave = -(1.5 * expected).max(25f64.to_radians());
    let mut good = vec![false; n];
    for (i, g) in good.iter_mut().enumerate() {
        let (a, b, c) = (p(i + n - k), p(i), p(i + k));
        let (v1, v2) = ((b.0 - a.0, b.1 - a.1), (c.0 - b.0, c.1 - b.1));
        let turn = sign * (v1.0 * v2.1 - v1.1 * v2.0).atan2(v1.0 * v2.0 + v1.1 * v2.1);
        *g = turn < corner && turn > concave;
    }
    // Runs of good points, cyclic. Start just after a bad point if any.
    let Some(first_bad) = good.iter().position(|g| !g) else {
        push_if_curved(
            points.iter().map(|q| (q.0 as f64, q.1 as f64)).collect(),
            scale,
            out,
        );
        return;
    };
    let mut run: Vec<(f64, f64)> = Vec::new();
    for j in 1..=n {
        let i = (first_bad + j) % n;
        if good[i] {
            run.push(p(i));
        } else if !run.is_empty() {
            if run.len() >= min_len {
                push_if_curved(std::mem::take(&mut run), scale, out);
            }
            run.clear();
        }
    }
    if run.len() >= min_len {
        push_if_curved(run, scale, out);
    }
}

/// Keeps an arc unless it is nearly straight (a glass edge, the pipette's side).
fn push_if_curved(points: Vec<(f64, f64)>, scale: Scale, out: &mut Vec<Arc>) {
    let (first, last) = (points[0], points[points.len() - 1]);
    let (dx, dy) = (last.0 - first.0, last.1 - first.1);
    let chord = dx.hypot(dy);
    // Largest distance of a point from the chord (or from the start, for a closed loop).
    let mut sag = 0f64;
    for q in &points {
        let d = if chord > 1e-9 {
            ((q.0 - first.0) * dy - (q.1 - first.1) * dx).abs() / chord
        } else {
            (q.0 - first.0).hypot(q.1 - first.1)
        };
        sag = sag.max(d);
    }
    // A circular arc of radius R and chord c sags by R - sqrt(R^2 - c^2/4).
    let r = scale.d_max / 2.0;
    let half = (chord / 2.0).min(r);
    let circle_sag = r - (r * r - half * half).sqrt();
    if sag >= 0.5 * circle_sag && sag >= 1.5 {
        out.push(Arc::new(points));
    }
}

/// Ellipses of plausible size made of one seed arc and the arcs lying on it.
///
/// Each candidate lists the arcs it used; `tol` is the distance (px) within
/// which a point counts as lying on the ellipse.
pub(crate) fn group_arcs(arcs: &[Arc], scale: Scale, tol: f64, out: &mut Vec<(Ellipse, Vec<usize>)>) {
    let seed_len = (0.18 * std::f64::consts::PI * scale.d_min) as usize;
    let mut members: Vec<usize> = Vec::new();
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for (s, seed) in arcs.iter().enumerate() {
        if seed.points.len() < seed_len {
            continue;
        }
        let Ok(mut e) = fit_ellipse(&seed.points) else {
            continue;
        };
        if !loosely_plausible(&e, scale) {
            continue;
        }
        members.clear();
        members.push(s);
        // Two rounds: gather arcs on the seed's ellipse, refit, gather again.
        for _ in 0..2 {
            members.truncate(1);
            let pe = e.prepared();
            for (i, arc) in arcs.iter().enumerate() {
                if i == s {
                    continue;
                }
                let d = (arc.mid.0 - e.center.0).hypot(arc.mid.1 - e.center.1);
                if d > e.axes.0 / 2.0 + arc.reach + tol || d + arc.reach < e.axes.1 / 2.0 - tol {
                    continue;
                }
                let near = arc
                    .points
                    .iter()
                    .filter(|&&q| pe.distance(q).abs() <= tol)
                    .count();
                if near * 10 >= arc.points.len() * 8 {
                    members.push(i);
                }
            }
            pts.clear();
            for &m in &members {
                pts.extend_from_slice(&arcs[m].points);
            }
            match fit_ellipse(&pts) {
                Ok(refit) if loosely_plausible(&refit, scale) => e = refit,
                _ => break,
            }
        }
        members.sort_unstable();
        if out.iter().any(|(_, m)| *m == members) {
            continue;
        }
        out.push((e, members.clone()));
    }
}

/// Size and shape generous enough for a first fit to a partial arc.
fn loosely_plausible(e: &Ellipse, scale: Scale) -> bool {
    e.axes.0 <= 1.6 * scale.d_max && e.axes.1 >= 0.5 * scale.d_min && e.axes.1 >= 0.5 * e.axes.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(cx: f64, cy: f64, r: f64, from: f64, to: f64) -> Vec<(u32, u32)> {
        let n = (r * (to - from)).ceil() as usize * 2;
        let mut v: Vec<(u32, u32)> = Vec::new();
        for i in 0..n {
            let t = from + (to - from) * i as f64 / n as f64;
            let q = (
                (cx + r * t.cos()).round() as u32,
                (cy + r * t.sin()).round() as u32,
            );
            if v.last() != Some(&q) {
                v.push(q);
            }
        }
        v
    }

    #[test]
    fn a_full_circle_is_one_arc_and_a_figure_eight_is_two() {
        let scale = Scale {
            d_min: 60.0,
            d_max: 80.0,
        };
        let mut arcs = Vec::new();
        split_into_arcs(
            &circle(50.0, 50.0, 35.0, 0.0, std::f64::consts::TAU),
            scale,
            &mut arcs,
        );
        assert_eq!(arcs.len(), 1);
        // Two touching circles traced as one border: most of each, joined at a neck.
        let a = 0.6f64;
        let mut two = circle(50.0, 50.0, 35.0, a, std::f64::consts::TAU - a);
        two.extend(circle(
            115.0,
            50.0,
            35.0,
            std::f64::consts::PI + a,
            3.0 * std::f64::consts::PI - a,
        ));
        arcs.clear();
        split_into_arcs(&two, scale, &mut arcs);
        assert_eq!(
            arcs.len(),
            2,
            "{:?}",
            arcs.iter().map(|a| a.mid).collect::<Vec<_>>()
        );
        let mut cands = Vec::new();
        group_arcs(&arcs, scale, 2.0, &mut cands);
        let mut centres: Vec<_> = cands.iter().map(|(e, _)| e.center.0.round()).collect();
        centres.sort_by(f64::total_cmp);
        assert_eq!(centres.len(), 2);
        assert!(
            (centres[0] - 50.0).abs() <= 1.0 && (centres[1] - 115.0).abs() <= 1.0,
            "{centres:?}"
        );
    }

    #[test]
    fn straight_borders_give_no_arcs() {
        let scale = Scale {
            d_min: 60.0,
            d_max: 80.0,
        };
        // A long thin bar traced out and back.
        let mut bar: Vec<(u32, u32)> = (0..200).map(|x| (x, 10)).collect();
        bar.extend((1..199).rev().map(|x| (x, 11)));
        let mut arcs = Vec::new();
        split_into_arcs(&bar, scale, &mut arcs);
        assert!(arcs.is_empty(), "{}", arcs.len());
    }
}
