//! What is under the objective: embryos, the pipette, the light, the sensor
//! and the optics, in frame pixels (sizes) and micrometres (optics), and a
//! seeded generator of random dishes.

use crate::rng::Stream;

/// An ellipse in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Centre (x, y).
    pub center: (f64, f64),
    /// Full axis lengths (major, minor).
    pub axes: (f64, f64),
    /// Angle of the major axis from +x towards +y, degrees.
    pub angle_deg: f64,
}

impl Ellipse {
    /// A circle of diameter `d` at `c`.
    pub fn circle(c: (f64, f64), d: f64) -> Self {
        Self {
            center: c,
            axes: (d, d),
            angle_deg: 0.0,
        }
    }

    /// The normalised radius of `p`: 1 on the outline, below 1 inside.
    pub fn level(&self, p: (f64, f64)) -> f64 {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let (dx, dy) = (p.0 - self.center.0, p.1 - self.center.1);
        let u = (dx * c + dy * s) / (0.5 * self.axes.0);
        let v = (-dx * s + dy * c) / (0.5 * self.axes.1);
        (u * u + v * v).sqrt()
    }

    /// Approximate signed distance of `p` to the outline in pixels (negative inside).
    pub fn distance(&self, p: (f64, f64)) -> f64 {
        // The normalised radius scaled by the local semi-axis: exact for a circle, close
        // for the near-round shapes of embryos.
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let (dx, dy) = (p.0 - self.center.0, p.1 - self.center.1);
        let (u, v) = (dx * c + dy * s, -dx * s + dy * c);
        let (a, b) = (0.5 * self.axes.0, 0.5 * self.axes.1);
        let r = (u * u + v * v).sqrt();
        if r < 1e-9 {
            return -b;
        }
        let (cu, cv) = (u / r, v / r);
        let edge = 1.0 / ((cu / a).powi(2) + (cv / b).powi(2)).sqrt();
        r - edge
    }

    /// True when `p` lies inside.
    pub fn contains(&self, p: (f64, f64)) -> bool {
        self.level(p) <= 1.0
    }
}

/// A zebrafish embryo in its chorion.
#[derive(Debug, Clone, PartialEq)]
pub struct Embryo {
    /// The chorion's outline (its membrane).
    pub chorion: Ellipse,
    /// The yolk's outline.
    pub yolk: Ellipse,
    /// The blastodisc is the part of this circle (centre, radius in px) outside the yolk.
    pub cap: ((f64, f64), f64),
    /// How much light the yolk lets through, 0..1 (0.4 is a dark yolk, 0.75 a pale one).
    pub yolk_transmission: f64,
    /// Seed of the yolk's granules and the cells' outlines.
    pub texture_seed: u64,
}

/// Which edge of the frame the pipette comes in from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// From the left edge.
    Left,
    /// From the right edge.
    Right,
    /// From the top edge.
    Top,
    /// From the bottom edge.
    Bottom,
}

impl Side {
    /// The direction from the tip up the shaft, degrees from +x towards +y.
    pub fn shaft_angle_deg(&self) -> f64 {
        match self {
            Side::Right => 0.0,
            Side::Bottom => 90.0,
            Side::Left => 180.0,
            Side::Top => 270.0,
        }
    }
}

/// A pulled glass injection pipette with a bevelled tip.
#[derive(Debug, Clone, PartialEq)]
pub struct Pipette {
    /// The tip's apex (the front-most point), frame pixels.
    pub tip_px: (f64, f64),
    /// Direction from the tip up the shaft, degrees from +x towards +y.
    pub angle_deg: f64,
    /// Outer radius at the tip, um.
    pub tip_radius_um: f64,
    /// Outer radius the shaft widens to, um.
    pub shaft_radius_um: f64,
    /// Length over which the radius closes 63 % of the way to the shaft's, um
    /// (an exponential taper; a short one leaves a long parallel shaft).
    pub taper_um: f64,
    /// Angle of the bevel cut across the tip, degrees (0: square end).
    pub bevel_deg: f64,
    /// Wall thickness as a fraction of the outer radius.
    pub wall_fraction: f64,
    /// How much light the wall takes away, 0..1.
    pub wall_darkness: f64,
    /// Height of the tip above the focal plane of the sample, um (adds to its defocus).
    pub height_um: f64,
}

impl Pipette {
    /// A typical pipette coming in from `side`, tilted by `tilt_deg`, its tip at `tip_px`.
    pub fn from_side(side: Side, tip_px: (f64, f64), tilt_deg: f64) -> Self {
        Self {
            tip_px,
            angle_deg: side.shaft_angle_deg() + tilt_deg,
            tip_radius_um: 6.0,
            shaft_radius_um: 45.0,
            taper_um: 220.0,
            bevel_deg: 35.0,
            wall_fraction: 0.3,
            wall_darkness: 0.55,
            height_um: 0.0,
        }
    }
}

/// An off-centre bright spot of the illumination.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HotSpot {
    /// Centre, frame pixels.
    pub center_px: (f64, f64),
    /// Gaussian radius (standard deviation), pixels.
    pub radius_px: f64,
    /// Extra brightness at the centre, as a fraction of the level.
    pub gain: f64,
}

/// The illumination across the field.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Grey level of clear medium at the brightest end of the gradient, before the hot spot.
    pub level: f64,
    /// Brightest over darkest end of a linear gradient across the frame (1: even).
    pub gradient_ratio: f64,
    /// Direction in which the light gets brighter, degrees.
    pub gradient_angle_deg: f64,
    /// A bright spot, if any.
    pub hot_spot: Option<HotSpot>,
    /// Corner darkening: the level falls by this fraction at the corners (fourth power of the radius).
    pub vignetting: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            level: 200.0,
            gradient_ratio: 1.0,
            gradient_angle_deg: 0.0,
            hot_spot: None,
            vignetting: 0.0,
        }
    }
}

/// The camera's noise: photon shot noise, read noise and fixed column offsets.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    /// Grey levels per photo-electron (shot noise variance is this times the level).
    pub dn_per_electron: f64,
    /// Read noise, grey levels (standard deviation).
    pub read_noise_dn: f64,
    /// Standard deviation of the fixed offset of each column, grey levels.
    pub column_noise_dn: f64,
}

impl Default for Sensor {
    fn default() -> Self {
        Self {
            dn_per_electron: 0.02,
            read_noise_dn: 0.8,
            column_noise_dn: 0.4,
        }
    }
}

/// The objective and the camera's pixel size.
#[derive(Debug, Clone, PartialEq)]
pub struct Optics {
    /// Numerical aperture: a point `dz` out of focus spreads into a disc of radius `NA * dz`.
    pub na: f64,
    /// Wavelength of the light, um (diffraction and phase contrast).
    pub wavelength_um: f64,
    /// Object-space pixel size, um.
    pub um_per_px: f64,
    /// Strength of the phase contrast defocus brings out of transparent structures (0: none).
    pub phase_gain: f64,
}

impl Default for Optics {
    fn default() -> Self {
        Self {
            na: 0.1,
            wavelength_um: 0.55,
            um_per_px: 2.0,
            phase_gain: 0.1,
        }
    }
}

/// A field of view.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, pixels.
    pub height: usize,
    /// Seed of the noise and textures.
    pub seed: u64,
    /// The objective.
    pub optics: Optics,
    /// The light.
    pub lighting: Lighting,
    /// The camera.
    pub sensor: Sensor,
    /// The embryos.
    pub embryos: Vec<Embryo>,
    /// The pipette, if in view.
    pub pipette: Option<Pipette>,
    /// The focus-drive z (um) at which the embryos are in focus.
    pub focus_z_um: f64,
}

/// What [`Scene::random`] draws.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOptions {
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, pixels.
    pub height: usize,
    /// Object-space pixel size, um.
    pub um_per_px: f64,
    /// How many embryos to try to place (fewer when they do not fit).
    pub embryos: usize,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 1024,
            um_per_px: 2.0,
            embryos: 2,
        }
    }
}

/// One embryo of typical size drawn from `rng`, at `center` (px), for `um_per_px`.
pub fn random_embryo(rng: &mut Stream, center: (f64, f64), um_per_px: f64) -> Embryo {
    let px = |um: f64| um / um_per_px;
    let chorion_d = px(rng.range(1100.0, 1300.0));
    let chorion = Ellipse {
        center,
        axes: (chorion_d, chorion_d * rng.range(0.95, 1.0)),
        angle_deg: rng.range(0.0, 180.0),
    };
    let yolk_d = px(rng.range(560.0, 700.0));
    let yolk_axes = (yolk_d, yolk_d * rng.range(0.9, 1.0));
    // The yolk anywhere in the chorion, as long as its cap still fits inside.
    let free = 0.5 * (chorion.axes.1 - yolk_axes.0) - px(40.0);
    let off_r = rng.range(0.0, 0.8) * free.max(0.0);
    let off_a = rng.range(0.0, std::f64::consts::TAU);
    let yolk = Ellipse {
        center: (center.0 + off_r * off_a.cos(), center.1 + off_r * off_a.sin()),
        axes: yolk_axes,
        angle_deg: rng.range(0.0, 180.0),
    };
    let ry = 0.5 * yolk_axes.1;
    let cap_r = ry * rng.range(0.45, 0.7);
    let cap_a = rng.range(0.0, std::f64::consts::TAU);
    let reach = ry * rng.range(0.55, 0.8);
    let mut cap_c = (
        yolk.center.0 + reach * cap_a.cos(),
        yolk.center.1 + reach * cap_a.sin(),
    );
    // Pull the cap back towards the yolk until it sits inside the chorion.
    for _ in 0..20 {
        let far = chorion.distance(cap_c) + cap_r;
        if far <= -px(15.0) {
            break;
        }
        cap_c = (
            0.9 * cap_c.0 + 0.1 * yolk.center.0,
            0.9 * cap_c.1 + 0.1 * yolk.center.1,
        );
    }
    Embryo {
        chorion,
        yolk,
        cap: (cap_c, cap_r),
        yolk_transmission: rng.range(0.4, 0.75),
        texture_seed: rng.bits(),
    }
}

impl Scene {
    /// The ground truth: the tip's apex, the focus z, and each embryo's ellipses.
    pub fn truth(&self) -> crate::Truth {
        crate::truth::truth(self)
    }

    /// An empty, evenly lit field of `width x height` at the default optics.
    pub fn empty(width: usize, height: usize, seed: u64) -> Self {
        Self {
            width,
            height,
            seed,
            optics: Optics::default(),
            lighting: Lighting::default(),
            sensor: Sensor::default(),
            embryos: Vec::new(),
            pipette: None,
            focus_z_um: 0.0,
        }
    }

    /// A random dish from `seed`: whole, non-overlapping embryos, uneven light with a hot
    /// spot, no pipette.
    pub fn random(seed: u64, opts: &SceneOptions) -> Self {
        let mut rng = Stream::new(seed, 0xD15);
        let mut scene = Self::empty(opts.width, opts.height, seed);
        scene.optics.um_per_px = opts.um_per_px;
        scene.lighting = Lighting {
            level: rng.range(150.0, 220.0),
            gradient_ratio: rng.range(1.0, 3.0),
            gradient_angle_deg: rng.range(0.0, 360.0),
            hot_spot: Some(HotSpot {
                center_px: (
                    rng.range(0.1, 0.9) * opts.width as f64,
                    rng.range(0.1, 0.9) * opts.height as f64,
                ),
                radius_px: rng.range(0.15, 0.4) * opts.width as f64,
                gain: rng.range(0.05, 0.3),
            }),
            vignetting: rng.range(0.0, 0.35),
        };
        let margin = 1350.0 / opts.um_per_px / 2.0;
        for _ in 0..opts.embryos {
            for _try in 0..200 {
                let c = (
                    rng.range(margin, opts.width as f64 - margin),
                    rng.range(margin, opts.height as f64 - margin),
                );
                if c.0 >= opts.width as f64 - margin || c.1 >= opts.height as f64 - margin {
                    break;
                }
                let e = random_embryo(&mut rng, c, opts.um_per_px);
                let clear = scene.embryos.iter().all(|o| {
                    let d = (o.chorion.center.0 - c.0).hypot(o.chorion.center.1 - c.1);
                    d > 0.5 * (o.chorion.axes.0 + e.chorion.axes.0) + 4.0
                });
                if clear {
                    scene.embryos.push(e);
                    break;
                }
            }
        }
        scene
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_levels_and_distances() {
        let e = Ellipse {
            center: (10.0, 20.0),
            axes: (40.0, 20.0),
            angle_deg: 90.0,
        };
        assert!((e.level((10.0, 40.0)) - 1.0).abs() < 1e-9, "major axis along y");
        assert!((e.level((20.0, 20.0)) - 1.0).abs() < 1e-9);
        assert!(e.contains((10.0, 20.0)) && !e.contains((21.0, 20.0)));
        let c = Ellipse::circle((0.0, 0.0), 10.0);
        assert!((c.distance((8.0, 0.0)) - 3.0).abs() < 1e-9);
        assert!((c.distance((0.0, 0.0)) + 5.0).abs() < 1e-9);
    }

    #[test]
    fn random_dishes_hold_whole_separate_embryos() {
        for seed in 0..10 {
            let opts = SceneOptions {
                embryos: 3,
                ..SceneOptions::default()
            };
            let s = Scene::random(seed, &opts);
            assert!(!s.embryos.is_empty());
            for (i, e) in s.embryos.iter().enumerate() {
                let r = 0.5 * e.chorion.axes.0;
                assert!(e.chorion.center.0 > r && e.chorion.center.0 < s.width as f64 - r);
                assert!(e.chorion.center.1 > r && e.chorion.center.1 < s.height as f64 - r);
                // The yolk and its cap lie inside the chorion.
                assert!(e.chorion.distance(e.yolk.center) + 0.5 * e.yolk.axes.0 < 0.0);
                assert!(
                    e.chorion.distance(e.cap.0) + e.cap.1 < 0.0,
                    "seed {seed} embryo {i}"
                );
                for o in &s.embryos[i + 1..] {
                    let d = (o.chorion.center.0 - e.chorion.center.0)
                        .hypot(o.chorion.center.1 - e.chorion.center.1);
                    assert!(d > 0.5 * (o.chorion.axes.0 + e.chorion.axes.0));
                }
            }
            assert_eq!(s, Scene::random(seed, &opts), "seeded");
        }
    }
}
