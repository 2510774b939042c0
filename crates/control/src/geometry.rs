//! Pure image geometry for targeting: the point inside an embryo the
//! sample goes to, where the approach point beside it lies, the points
//! along the insertion line, and the order in which embryos are visited.

use vision::Embryo;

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

/// Euclidean distance between two points.
pub fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// Indices of `embryos` in visiting order: nearest the tip first, ties by
/// position (a deterministic order whatever the detector's order).
pub fn visiting_order(embryos: &[Embryo], tip: (f64, f64)) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..embryos.len()).collect();
    idx.sort_by(|&i, &j| {
        let (a, b) = (&embryos[i], &embryos[j]);
        dist(a.center, tip)
            .total_cmp(&dist(b.center, tip))
            .then(a.center.0.total_cmp(&b.center.0))
            .then(a.center.1.total_cmp(&b.center.1))
    });
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn each_target_is_aimed_at_its_own_part_of_the_embryo() {
        let mut e = embryo((500.0, 400.0), (620.0, 600.0), 0.0);
        assert_eq!(target_point(&e, Target::Center), Some((500.0, 400.0)));
        assert_eq!(
            target_point(&e, Target::Yolk),
            None,
            "no yolk seen: no yolk to aim at"
        );
        assert_eq!(target_point(&e, Target::Cell), None);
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

    #[test]
    fn order_is_nearest_the_tip_first() {
        let es = vec![
            embryo((300.0, 300.0), (600.0, 600.0), 0.0),
            embryo((900.0, 500.0), (600.0, 600.0), 0.0),
            embryo((600.0, 800.0), (600.0, 600.0), 0.0),
        ];
        assert_eq!(visiting_order(&es, (1000.0, 500.0)), vec![1, 2, 0]);
        assert!(in_view((10.0, 10.0), (100, 100), 5.0));
        assert!(!in_view((96.0, 10.0), (100, 100), 5.0));
    }
}
