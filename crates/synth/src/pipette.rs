//! The injection pipette: a tapered glass needle drawn over the blurred
//! sample with its own defocus, and the dents its tip presses into chorions.

use crate::optics;
use crate::scene::{Pipette, Scene};
use crate::shade::{Area, Dent};

/// Largest outer radius of the shaft, um (a pulled capillary of 1 mm tapers up to this in view).
const MAX_RADIUS_UM: f64 = 120.0;

/// Geometry of the needle in pixels, ready for per-pixel evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Needle {
    tip: (f64, f64),
    dir: (f64, f64),
    r0: f64,
    slope: f64,
    r_max: f64,
    sigma: f64,
    contrast: f64,
}

impl Needle {
    /// The needle of `p` for optics of `um_per_px`.
    pub fn new(p: &Pipette, um_per_px: f64) -> Needle {
        let a = p.angle_deg.to_radians();
        Needle {
            tip: p.tip_px,
            dir: (a.cos(), a.sin()),
            r0: 0.5 * p.tip_diameter_px.max(1.0),
            slope: p.taper_deg.clamp(0.0, 30.0).to_radians().tan(),
            r_max: MAX_RADIUS_UM / um_per_px,
            sigma: optics::blur_sigma_px(p.defocus_um, um_per_px),
            contrast: optics::contrast(p.defocus_um),
        }
    }

    fn radius_at(&self, s: f64) -> f64 {
        (self.r0 + s.max(0.0) * self.slope).min(self.r_max)
    }

    /// The pixels the needle can darken in a w x h frame.
    pub fn area(&self, w: usize, h: usize) -> Area {
        let len = (w + h) as f64 * 1.5;
        let end = (self.tip.0 + self.dir.0 * len, self.tip.1 + self.dir.1 * len);
        let m = self.radius_at(len) + 4.0 * self.sigma + 2.0;
        let m0 = self.r0 + 4.0 * self.sigma + 2.0;
        let x0 = (self.tip.0 - m0).min(end.0 - m);
        let x1 = (self.tip.0 + m0).max(end.0 + m);
        let y0 = (self.tip.1 - m0).min(end.1 - m);
        let y1 = (self.tip.1 + m0).max(end.1 + m);
        Area::clipped(x0, y0, x1 + 1.0, y1 + 1.0, w, h)
    }

    /// Transmittance of the needle at (x, y): dark outer walls, a bright wall
    /// band, a darker lumen; each band edge blurred by the needle's defocus.
    pub fn transmittance(&self, x: f64, y: f64) -> f64 {
        let rx = x - self.tip.0;
        let ry = y - self.tip.1;
        let s = rx * self.dir.0 + ry * self.dir.1;
        let l = -rx * self.dir.1 + ry * self.dir.0;
        let rs = self.radius_at(s);
        // Depth inside the outline (negative outside); the tip end is rounded.
        let depth = if s >= 0.0 {
            rs - l.abs()
        } else {
            self.r0 - (s * s + l * l).sqrt()
        };
        let sig = self.sigma.max(0.3);
        if depth < -4.0 * sig {
            return 1.0;
        }
        let e1 = (0.25 * rs).max(1.5);
        let e2 = (0.5 * rs).max(2.6);
        let k = 1.7 / sig;
        // A logistic edge (close to the Gaussian-blurred step); saturated far from the edge, which
        // skips the exponential for most pixels.
        let step = |d: f64| {
            let z = k * d;
            if z > 12.0 {
                1.0
            } else if z < -12.0 {
                0.0
            } else {
                1.0 / (1.0 + (-z).exp())
            }
        };
        const EDGE: f64 = 0.2;
        const WALL: f64 = 0.85;
        const LUMEN: f64 = 0.55;
        let t = 1.0
            + (EDGE - 1.0) * step(depth)
            + (WALL - EDGE) * step(depth - e1)
            + (LUMEN - WALL) * step(depth - e2);
        1.0 - self.contrast * (1.0 - t)
    }
}

/// The pipette tip pressing one embryo's chorion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Index of the embryo in the scene.
    pub embryo: usize,
    /// How far the tip has pushed the chorion in, pixels.
    pub depth_px: f64,
}

/// Where the pipette of `scene` presses unpierced chorions when the embryos'
/// plane is `defocus_um` from the focal plane (the same contacts the renderer
/// draws as dents); empty without a pipette.
pub fn contacts(scene: &Scene, defocus_um: f64) -> Vec<Contact> {
    dents(scene, defocus_um)
        .iter()
        .map(|d| Contact {
            embryo: d.embryo,
            depth_px: d.depth_px,
        })
        .collect()
}

/// The dents the pipette of `scene` presses into unpierced chorions when the
/// embryos' plane is `defocus_um` from the focal plane.
pub(crate) fn dents(scene: &Scene, defocus_um: f64) -> Vec<Dent> {
    let Some(p) = scene.pipette.as_ref() else {
        return Vec::new();
    };
    let um = scene.um_per_px.max(1e-6);
    // Height of the tip above the embryos' equatorial plane, in pixels.
    let h_px = (defocus_um - p.defocus_um) / um;
    let mut out = Vec::new();
    for (i, e) in scene.embryos.iter().enumerate() {
        if e.pierced {
            continue;
        }
        let (a, b) = e.semi_axes_px();
        let mean_r = 0.5 * (a + b);
        // Only the outer part of the ring can be drawn dented; a tip deeper than
        // that is past the membrane in any picture.
        if h_px.abs() >= 0.8 * mean_r {
            continue;
        }
        let Some(depth) = e.press_depth_px(p.tip_px, h_px) else {
            continue;
        };
        let section = (1.0 - (h_px / mean_r).powi(2)).sqrt();
        if depth > 0.7 * section * mean_r {
            continue;
        }
        let depth = depth.min(0.35 * mean_r);
        let ang = e.angle_deg.to_radians();
        let dx = p.tip_px.0 - e.center_px.0;
        let dy = p.tip_px.1 - e.center_px.1;
        let u = dx * ang.cos() + dy * ang.sin();
        let v = -dx * ang.sin() + dy * ang.cos();
        let tip_r = 0.5 * p.tip_diameter_px.max(1.0);
        out.push(Dent {
            embryo: i,
            angle: v.atan2(u),
            depth_px: depth,
            width_px: tip_r + 1.3 * depth + 3.0,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::EmbryoSpec;

    #[test]
    fn needle_is_dark_at_the_tip_and_absent_ahead_of_it() {
        let p = Pipette::typical((100.0, 50.0), 2.0);
        let n = Needle::new(&p, 2.0);
        assert!(n.transmittance(101.0, 50.0) < 0.9);
        assert!(n.transmittance(110.0, 54.8) < 0.45, "outer wall dark");
        assert!(
            n.transmittance(110.0, 50.0) > n.transmittance(110.0, 54.8),
            "lumen lighter than the wall"
        );
        assert!(n.transmittance(80.0, 50.0) > 0.999, "nothing ahead of the tip");
        assert!(n.transmittance(150.0, 80.0) > 0.999, "nothing beside the shaft");
        let area = n.area(200, 100);
        assert!(area.x0 < 100 && area.x1 == 200 && area.y0 < 50 && area.y1 > 50);
        // Defocused: the walls fade.
        let blurred = Needle::new(
            &Pipette {
                defocus_um: 400.0,
                ..p
            },
            2.0,
        );
        assert!(blurred.transmittance(110.0, 54.8) > n.transmittance(110.0, 54.8) + 0.2);
    }

    #[test]
    fn tip_inside_an_unpierced_chorion_dents_it() {
        let mut s = Scene {
            width: 800,
            height: 800,
            ..Scene::default()
        };
        s.embryos.push(EmbryoSpec {
            aspect: 1.0,
            ..EmbryoSpec::typical((400.0, 400.0), 2.0)
        });
        let a = s.embryos[0].semi_axes_px().0;
        s.pipette = Some(Pipette::typical((400.0 + a - 20.0, 400.0), 2.0));
        let d = dents(&s, 0.0);
        assert_eq!(d.len(), 1);
        assert!((d[0].depth_px - 20.0).abs() < 1e-6 && d[0].angle.abs() < 1e-9);
        // Far above the embryo, or pierced, or outside: no dent.
        assert!(dents(&s, 1000.0).is_empty());
        s.embryos[0].pierced = true;
        assert!(dents(&s, 0.0).is_empty());
        s.embryos[0].pierced = false;
        s.pipette = Some(Pipette::typical((400.0 + a + 5.0, 400.0), 2.0));
        assert!(dents(&s, 0.0).is_empty());
    }
}
