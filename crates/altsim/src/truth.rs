//! Ground truth: the ellipses a detector should find, and where the tip is.

use crate::scene::{Ellipse, Embryo, Scene};

/// The truth about one embryo.
#[derive(Debug, Clone, PartialEq)]
pub struct EmbryoTruth {
    /// The chorion's outline.
    pub chorion: Ellipse,
    /// The yolk's outline.
    pub yolk: Ellipse,
    /// The blastodisc (cell cap): the ellipse with its area's centroid and second moments.
    pub cell: Ellipse,
    /// The embryo proper (yolk and cap together), by moments.
    pub proper: Ellipse,
}

/// The truth about a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The pipette's apex, frame pixels.
    pub tip_px: Option<(f64, f64)>,
    /// The focus-drive z at which the embryos are in focus, um.
    pub focus_z_um: f64,
    /// One entry per embryo, in the scene's order.
    pub embryos: Vec<EmbryoTruth>,
}

/// The truth of `scene` (see [`Scene::truth`]).
pub(crate) fn truth(scene: &Scene) -> Truth {
    Truth {
        tip_px: scene.pipette.as_ref().map(|p| p.tip_px),
        focus_z_um: scene.focus_z_um,
        embryos: scene.embryos.iter().map(embryo_truth).collect(),
    }
}

fn embryo_truth(e: &Embryo) -> EmbryoTruth {
    let ((cx, cy), r) = e.cap;
    let in_cap = |p: (f64, f64)| (p.0 - cx).hypot(p.1 - cy) <= r && !e.yolk.contains(p);
    let cell = moments(e, in_cap).unwrap_or(Ellipse::circle(e.cap.0, 0.0));
    let proper = moments(e, |p| in_cap(p) || e.yolk.contains(p)).unwrap_or(e.yolk);
    EmbryoTruth {
        chorion: e.chorion,
        yolk: e.yolk,
        cell,
        proper,
    }
}

/// The ellipse of the same centroid and second moments as the region `inside` within the
/// chorion's box, sampled every half pixel.
fn moments(e: &Embryo, inside: impl Fn((f64, f64)) -> bool) -> Option<Ellipse> {
    let r = 0.5 * e.chorion.axes.0;
    let (x0, y0) = (e.chorion.center.0 - r, e.chorion.center.1 - r);
    let step = 0.5;
    let n = (2.0 * r / step).ceil() as usize;
    let (mut m0, mut mx, mut my, mut mxx, mut mxy, mut myy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for j in 0..n {
        for i in 0..n {
            let p = (x0 + (i as f64 + 0.5) * step, y0 + (j as f64 + 0.5) * step);
            if inside(p) {
                m0 += 1.0;
                mx += p.0;
                my += p.1;
                mxx += p.0 * p.0;
                mxy += p.0 * p.1;
                myy += p.1 * p.1;
            }
        }
    }
    if m0 < 4.0 {
        return None;
    }
    let (cx, cy) = (mx / m0, my / m0);
    let (sxx, sxy, syy) = (mxx / m0 - cx * cx, mxy / m0 - cx * cy, myy / m0 - cy * cy);
    let mean = 0.5 * (sxx + syy);
    let dev = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let (l1, l2) = (mean + dev, (mean - dev).max(0.0));
    // A uniform ellipse of semi-axes a, b has variances a^2/4, b^2/4: full axes 4 sqrt(var).
    Some(Ellipse {
        center: (cx, cy),
        axes: (4.0 * l1.sqrt(), 4.0 * l2.sqrt()),
        angle_deg: (0.5 * (2.0 * sxy).atan2(sxx - syy))
            .to_degrees()
            .rem_euclid(180.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_of_a_plain_yolk_give_it_back() {
        let yolk = Ellipse {
            center: (200.0, 150.0),
            axes: (160.0, 120.0),
            angle_deg: 30.0,
        };
        let e = Embryo {
            chorion: Ellipse::circle((200.0, 150.0), 300.0),
            yolk,
            // A cap hidden inside the yolk: the embryo proper is the yolk.
            cap: ((200.0, 150.0), 10.0),
            yolk_transmission: 0.5,
            texture_seed: 1,
        };
        let t = embryo_truth(&e);
        let p = t.proper;
        assert!(
            (p.center.0 - 200.0).abs() < 0.05 && (p.center.1 - 150.0).abs() < 0.05,
            "{p:?}"
        );
        assert!(
            (p.axes.0 - 160.0).abs() < 0.5 && (p.axes.1 - 120.0).abs() < 0.5,
            "{p:?}"
        );
        assert!((p.angle_deg - 30.0).abs() < 0.5, "{p:?}");
        assert_eq!(t.cell.axes, (0.0, 0.0));
    }
}
