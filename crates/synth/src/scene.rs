//! What is under the microscope: the scene description and its seeded
//! random generator. Sizes are in pixels of the final frame, derived from
//! physical sizes through `um_per_px` so other optics work too.

use crate::rng::Rng;

/// Depth of field of the rig's optics in um (4x, NA 0.1, see RIG.md).
pub const DEPTH_OF_FIELD_UM: f64 = 63.2;

/// Everything needed to render one field of view.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Frame width in pixels.
    pub width: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Object-space size of one pixel in um.
    pub um_per_px: f64,
    /// The embryos in (or partly in) the field.
    pub embryos: Vec<EmbryoSpec>,
    /// The light field over the frame.
    pub illumination: Illumination,
    /// The edge of a glass slide crossing the field, if any.
    pub glass_edge: Option<GlassEdge>,
    /// Soft dark blobs (dirt, bubbles out of the focal plane).
    pub shadows: Vec<Shadow>,
    /// Standard deviation of the per-frame sensor noise in grey levels.
    pub noise_sigma: f64,
    /// Seed of the textures and of the per-frame noise.
    pub seed: u64,
    /// The injection pipette, if it is in view.
    pub pipette: Option<Pipette>,
}

/// One chorionated zebrafish embryo, in pixel units.
#[derive(Debug, Clone, PartialEq)]
pub struct EmbryoSpec {
    /// Centre of the chorion in pixels.
    pub center_px: (f64, f64),
    /// Major axis of the chorion (outer dark ring) in pixels.
    pub chorion_diameter_px: f64,
    /// Minor over major axis of the chorion, about 0.93-1.
    pub aspect: f64,
    /// Direction of the major axis, degrees from +x toward +y (image y points down).
    pub angle_deg: f64,
    /// Thickness of the dark chorion ring in pixels.
    pub chorion_thickness_px: f64,
    /// Diameter of the yolk in pixels.
    pub yolk_diameter_px: f64,
    /// Offset of the yolk centre from the chorion centre, in pixels.
    pub yolk_offset_px: (f64, f64),
    /// Direction from the yolk centre to the lighter cell cap, degrees.
    pub cap_angle_deg: f64,
    /// Dead embryos are opaque: a uniformly dark interior.
    pub dead: bool,
    /// An injected embryo shows a bolus in the yolk.
    pub injected: bool,
    /// Where the bolus sits, relative to the yolk centre, in pixels.
    pub bolus_offset_px: (f64, f64),
    /// Bolus diameter in pixels (1 nl is a drop of about 124 um).
    pub bolus_diameter_px: f64,
    /// The chorion has been pierced: the pipette passes without denting it.
    pub pierced: bool,
    /// Seed of this embryo's textures, which are fixed to the embryo so they
    /// move with it when the dish moves.
    pub texture_seed: u64,
}

impl EmbryoSpec {
    /// A typical live embryo at `center_px` for optics of `um_per_px`
    /// (1.2 mm chorion, 650 um yolk, cap to the upper left).
    pub fn typical(center_px: (f64, f64), um_per_px: f64) -> Self {
        let px = |um: f64| um / um_per_px.max(1e-6);
        Self {
            center_px,
            chorion_diameter_px: px(1200.0),
            aspect: 0.96,
            angle_deg: 0.0,
            chorion_thickness_px: px(12.0),
            yolk_diameter_px: px(650.0),
            yolk_offset_px: (px(30.0), px(30.0)),
            cap_angle_deg: 225.0,
            dead: false,
            injected: false,
            bolus_offset_px: (0.0, 0.0),
            bolus_diameter_px: px(110.0),
            pierced: false,
            texture_seed: 0,
        }
    }

    /// Semi-axes (major, minor) of the chorion in pixels.
    pub fn semi_axes_px(&self) -> (f64, f64) {
        let a = 0.5 * self.chorion_diameter_px;
        (a, a * self.aspect)
    }

    /// How far a point `p` (pixels) at `height_px` above the equatorial plane
    /// is inside the chorion's outline at that height, in pixels along the
    /// ray from the centre; `None` outside (the sphere's cross-section there).
    pub fn press_depth_px(&self, p: (f64, f64), height_px: f64) -> Option<f64> {
        let (a, b) = self.semi_axes_px();
        if a <= 1.0 || b <= 1.0 {
            return None;
        }
        let q = height_px / (0.5 * (a + b));
        if q.is_nan() || q.abs() >= 1.0 {
            return None;
        }
        let section = (1.0 - q * q).sqrt();
        let ang = self.angle_deg.to_radians();
        let dx = p.0 - self.center_px.0;
        let dy = p.1 - self.center_px.1;
        let u = dx * ang.cos() + dy * ang.sin();
        let v = -dx * ang.sin() + dy * ang.cos();
        let rho = ((u / a).powi(2) + (v / b).powi(2)).sqrt() / section;
        if rho.is_nan() || rho >= 1.0 {
            return None;
        }
        let r = (u * u + v * v).sqrt();
        // At the very centre the whole radius has been pushed through.
        Some(if rho > 1e-9 { r / rho - r } else { section * b })
    }

    /// Which part of the embryo holds the point `p` (pixels) at `height_px`
    /// above or below the embryos' equatorial plane; chorion and yolk are
    /// treated as spheres, the cap as the rest of a sphere beside the yolk.
    pub fn region_at(&self, p: (f64, f64), height_px: f64) -> Region {
        let (a, b) = self.semi_axes_px();
        let (a, b) = (a.max(1e-9), b.max(1e-9));
        let ang = self.angle_deg.to_radians();
        let dx = p.0 - self.center_px.0;
        let dy = p.1 - self.center_px.1;
        let u = dx * ang.cos() + dy * ang.sin();
        let v = -dx * ang.sin() + dy * ang.cos();
        let h = height_px / (0.5 * (a + b));
        let rho2 = (u / a).powi(2) + (v / b).powi(2) + h * h;
        let t = self.chorion_thickness_px.max(1.0) / (0.5 * (a + b));
        if !rho2.is_finite() || rho2 > (1.0 + 0.5 * t).powi(2) {
            return Region::Outside;
        }
        if rho2 > (1.0 - 0.5 * t).powi(2) {
            return Region::Chorion;
        }
        let (yx, yy) = self.yolk_center_px();
        let ry = 0.5 * self.yolk_diameter_px;
        let d2 = (p.0 - yx).powi(2) + (p.1 - yy).powi(2) + height_px * height_px;
        if d2 <= ry * ry {
            return Region::Yolk;
        }
        let cap_r = 0.62 * ry;
        let ca = self.cap_angle_deg.to_radians();
        let (cx, cy) = (yx + cap_r * ca.cos(), yy + cap_r * ca.sin());
        if (p.0 - cx).powi(2) + (p.1 - cy).powi(2) + height_px * height_px <= cap_r * cap_r {
            return Region::Cap;
        }
        Region::PerivitellineSpace
    }

    /// The yolk centre in pixels.
    pub fn yolk_center_px(&self) -> (f64, f64) {
        (
            self.center_px.0 + self.yolk_offset_px.0,
            self.center_px.1 + self.yolk_offset_px.1,
        )
    }
}

/// The parts of a chorionated embryo, for ground truth (where did the tip go?).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Region {
    /// Outside the chorion, in the medium.
    Outside,
    /// In the chorion membrane itself.
    Chorion,
    /// Between the chorion and the embryo proper.
    PerivitellineSpace,
    /// In the cell cap (blastodisc) at the animal pole.
    Cap,
    /// In the yolk: the injection target.
    Yolk,
}

/// The light reaching the sample: a linear-in-log gradient plus vignetting.
#[derive(Debug, Clone, PartialEq)]
pub struct Illumination {
    /// Brightest over darkest across the frame from the gradient alone (1 = even).
    pub gradient_ratio: f64,
    /// Direction in which the light gets brighter, degrees.
    pub gradient_angle_deg: f64,
    /// Fractional darkening at the frame corners (0 = none, 0.3 = 30 %).
    pub vignetting: f64,
    /// Grey level of clear medium at the frame centre.
    pub level: f64,
}

impl Default for Illumination {
    fn default() -> Self {
        Self {
            gradient_ratio: 1.0,
            gradient_angle_deg: 0.0,
            vignetting: 0.1,
            level: 180.0,
        }
    }
}

/// The straight edge of a glass slide: beyond it the light is dimmer.
#[derive(Debug, Clone, PartialEq)]
pub struct GlassEdge {
    /// A point on the edge, in pixels.
    pub point_px: (f64, f64),
    /// Direction of the edge line, degrees.
    pub angle_deg: f64,
    /// Transmittance on the glass side (left of the direction), e.g. 0.8.
    pub step: f64,
    /// Extra darkness of the edge line itself, 0-1.
    pub line_darkness: f64,
}

/// A soft dark blob.
#[derive(Debug, Clone, PartialEq)]
pub struct Shadow {
    /// Centre in pixels.
    pub center_px: (f64, f64),
    /// Gaussian radius in pixels.
    pub radius_px: f64,
    /// Darkening at the centre, 0-1.
    pub depth: f64,
}

/// The injection pipette: a tapered glass needle entering from the right.
#[derive(Debug, Clone, PartialEq)]
pub struct Pipette {
    /// The tip in pixels.
    pub tip_px: (f64, f64),
    /// Direction from the tip back along the shaft, degrees from +x toward +y
    /// (0 = the shaft goes straight off to the right).
    pub angle_deg: f64,
    /// Outer diameter at the tip in pixels (about 20 um).
    pub tip_diameter_px: f64,
    /// Half-angle of the taper, degrees.
    pub taper_deg: f64,
    /// Distance of the focal plane from the tip in um (0 = tip in focus).
    pub defocus_um: f64,
}

impl Pipette {
    /// A pipette with a 20 um tip for optics of `um_per_px`, in focus.
    pub fn typical(tip_px: (f64, f64), um_per_px: f64) -> Self {
        Self {
            tip_px,
            angle_deg: 0.0,
            tip_diameter_px: 20.0 / um_per_px.max(1e-6),
            taper_deg: 3.5,
            defocus_um: 0.0,
        }
    }
}

/// Knobs for [`Scene::random`].
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOptions {
    /// Frame width in pixels.
    pub width: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Object-space pixel size in um.
    pub um_per_px: f64,
    /// Whole embryos to place inside the frame.
    pub embryos: usize,
    /// Place the embryos so that neighbours touch.
    pub touching: bool,
    /// Probability that an embryo is dead.
    pub dead_fraction: f64,
    /// Add partial embryos cut by the frame border.
    pub partial_neighbours: bool,
    /// Largest illumination gradient ratio (drawn in [1, this]).
    pub max_gradient_ratio: f64,
    /// Largest vignetting (drawn in [0, this]).
    pub max_vignetting: f64,
    /// Probability of a glass-slide edge across the field.
    pub glass_edge_probability: f64,
    /// Largest number of shadow blobs.
    pub max_shadows: usize,
    /// Sensor noise sigma in grey levels.
    pub noise_sigma: f64,
    /// Put a pipette in view, tip on the right side.
    pub pipette: bool,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 1024,
            um_per_px: 2.0,
            embryos: 1,
            touching: false,
            dead_fraction: 0.0,
            partial_neighbours: false,
            max_gradient_ratio: 1.5,
            max_vignetting: 0.15,
            glass_edge_probability: 0.0,
            max_shadows: 0,
            noise_sigma: 2.0,
            pipette: false,
        }
    }
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 1024,
            um_per_px: 2.0,
            embryos: Vec::new(),
            illumination: Illumination::default(),
            glass_edge: None,
            shadows: Vec::new(),
            noise_sigma: 2.0,
            seed: 0,
            pipette: None,
        }
    }
}

impl Scene {
    /// A random scene drawn from `seed`: the same seed and options give the same scene.
    ///
    /// Whole embryos are kept inside the frame and apart (or touching when
    /// asked); when the frame is too small for all of them, fewer are placed.
    pub fn random(seed: u64, opts: &SceneOptions) -> Scene {
        let mut rng = Rng::stream(seed, 1);
        let um = opts.um_per_px.max(1e-6);
        let (w, h) = (opts.width as f64, opts.height as f64);
        let mut embryos: Vec<EmbryoSpec> = Vec::new();
        for _ in 0..opts.embryos {
            let mut e = random_embryo(&mut rng, (0.0, 0.0), um, opts.dead_fraction);
            let (a, _) = e.semi_axes_px();
            let margin = a + e.chorion_thickness_px + 2.0;
            if 2.0 * margin > w || 2.0 * margin > h {
                break;
            }
            let mut placed = false;
            for attempt in 0..400 {
                let c = if opts.touching && !embryos.is_empty() && attempt < 200 {
                    // Next to a previous embryo, rings in contact.
                    let other = &embryos[rng.below(embryos.len() as u64) as usize];
                    let (oa, _) = other.semi_axes_px();
                    let dir = rng.range(0.0, std::f64::consts::TAU);
                    let d = (oa + a) * rng.range(0.965, 0.985);
                    (
                        other.center_px.0 + d * dir.cos(),
                        other.center_px.1 + d * dir.sin(),
                    )
                } else {
                    (rng.range(margin, w - margin), rng.range(margin, h - margin))
                };
                let inside = c.0 >= margin && c.0 <= w - margin && c.1 >= margin && c.1 <= h - margin;
                let clear = embryos.iter().all(|o| {
                    let (oa, _) = o.semi_axes_px();
                    let d = ((o.center_px.0 - c.0).powi(2) + (o.center_px.1 - c.1).powi(2)).sqrt();
                    d >= (oa + a) * 0.96
                });
                if inside && clear {
                    e.center_px = c;
                    placed = true;
                    break;
                }
            }
            if placed {
                embryos.push(e);
            }
        }
        if opts.partial_neighbours {
            let n = 1 + rng.below(2);
            for _ in 0..n {
                let mut e = random_embryo(&mut rng, (0.0, 0.0), um, opts.dead_fraction);
                let (a, _) = e.semi_axes_px();
                // Centre beyond a border so only an arc shows.
                let side = rng.below(4);
                let inset = a * rng.range(0.25, 0.7);
                let c = match side {
                    0 => (-a + inset, rng.range(0.0, h)),
                    1 => (w + a - inset, rng.range(0.0, h)),
                    2 => (rng.range(0.0, w), -a + inset),
                    _ => (rng.range(0.0, w), h + a - inset),
                };
                let clear = embryos.iter().all(|o| {
                    let (oa, _) = o.semi_axes_px();
                    let d = ((o.center_px.0 - c.0).powi(2) + (o.center_px.1 - c.1).powi(2)).sqrt();
                    d >= (oa + a) * 0.97
                });
                if clear {
                    e.center_px = c;
                    embryos.push(e);
                }
            }
        }
        let illumination = Illumination {
            gradient_ratio: rng.range(1.0, opts.max_gradient_ratio.max(1.0)),
            gradient_angle_deg: rng.range(0.0, 360.0),
            vignetting: rng.range(0.0, opts.max_vignetting.max(0.0)),
            level: rng.range(150.0, 200.0),
        };
        let glass_edge = rng.chance(opts.glass_edge_probability).then(|| GlassEdge {
            point_px: (rng.range(0.2 * w, 0.8 * w), rng.range(0.2 * h, 0.8 * h)),
            angle_deg: rng.range(0.0, 180.0),
            step: rng.range(0.7, 0.9),
            line_darkness: rng.range(0.2, 0.5),
        });
        let n_shadows = rng.below(opts.max_shadows as u64 + 1) as usize;
        let shadows = (0..n_shadows)
            .map(|_| Shadow {
                center_px: (rng.range(0.0, w), rng.range(0.0, h)),
                radius_px: rng.range(40.0, 160.0) * 2.0 / um,
                depth: rng.range(0.1, 0.35),
            })
            .collect();
        let pipette = opts.pipette.then(|| {
            let mut p = Pipette::typical((rng.range(0.62 * w, 0.78 * w), rng.range(0.3 * h, 0.7 * h)), um);
            p.angle_deg = rng.range(-8.0, 8.0);
            p
        });
        // A tip drawn inside a chorion has already gone through it.
        if let Some(p) = pipette.as_ref() {
            for e in embryos.iter_mut() {
                let (a, _) = e.semi_axes_px();
                let d = ((p.tip_px.0 - e.center_px.0).powi(2) + (p.tip_px.1 - e.center_px.1).powi(2)).sqrt();
                if d < a + e.chorion_thickness_px {
                    e.pierced = true;
                }
            }
        }
        Scene {
            width: opts.width,
            height: opts.height,
            um_per_px: um,
            embryos,
            illumination,
            glass_edge,
            shadows,
            noise_sigma: opts.noise_sigma.max(0.0),
            seed,
            pipette,
        }
    }
}

/// A live or dead embryo with sizes drawn from the ranges in RIG.md.
pub fn random_embryo(rng: &mut Rng, center_px: (f64, f64), um_per_px: f64, dead_fraction: f64) -> EmbryoSpec {
    let px = |v: f64| v / um_per_px;
    let chorion_um = rng.range(1150.0, 1250.0);
    let yolk_um = rng.range(600.0, 700.0);
    // The yolk sits within the chorion, off-centre by up to a quarter of the free space.
    let free = 0.5 * (chorion_um - yolk_um);
    let off = rng.range(0.0, 0.3) * free;
    let off_dir = rng.range(0.0, std::f64::consts::TAU);
    let cap_angle = off_dir.to_degrees() + 180.0 + rng.range(-25.0, 25.0);
    EmbryoSpec {
        center_px,
        chorion_diameter_px: px(chorion_um),
        aspect: rng.range(0.93, 0.995),
        angle_deg: rng.range(0.0, 180.0),
        chorion_thickness_px: px(rng.range(9.0, 15.0)),
        yolk_diameter_px: px(yolk_um),
        yolk_offset_px: (px(off * off_dir.cos()), px(off * off_dir.sin())),
        cap_angle_deg: cap_angle.rem_euclid(360.0),
        dead: rng.chance(dead_fraction),
        injected: false,
        bolus_offset_px: (0.0, 0.0),
        bolus_diameter_px: px(rng.range(90.0, 130.0)),
        pierced: false,
        texture_seed: rng.next_u64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_scene_is_deterministic_and_honours_options() {
        let opts = SceneOptions {
            embryos: 2,
            touching: true,
            dead_fraction: 1.0,
            ..SceneOptions::default()
        };
        let a = Scene::random(11, &opts);
        let b = Scene::random(11, &opts);
        assert_eq!(a, b);
        assert_ne!(a, Scene::random(12, &opts));
        assert_eq!(a.embryos.len(), 2);
        assert!(a.embryos.iter().all(|e| e.dead));
        let (e0, e1) = (&a.embryos[0], &a.embryos[1]);
        let d =
            ((e0.center_px.0 - e1.center_px.0).powi(2) + (e0.center_px.1 - e1.center_px.1).powi(2)).sqrt();
        let sum = e0.semi_axes_px().0 + e1.semi_axes_px().0;
        assert!(
            d < sum * 1.0 && d > sum * 0.95,
            "touching pair at distance {d} vs radii sum {sum}"
        );
        for e in &a.embryos {
            let (ax, _) = e.semi_axes_px();
            assert!(e.center_px.0 - ax >= 0.0 && e.center_px.0 + ax <= 1280.0);
            assert!(e.center_px.1 - ax >= 0.0 && e.center_px.1 + ax <= 1024.0);
            assert!((575.0..=625.0).contains(&e.chorion_diameter_px));
        }
    }

    #[test]
    fn regions_are_nested_as_in_an_embryo() {
        let e = EmbryoSpec::typical((500.0, 500.0), 2.0);
        let (a, _) = e.semi_axes_px();
        assert_eq!(e.region_at(e.yolk_center_px(), 0.0), Region::Yolk);
        assert_eq!(
            e.region_at(e.yolk_center_px(), 0.6 * e.yolk_diameter_px),
            Region::PerivitellineSpace
        );
        assert_eq!(e.region_at((500.0 + a, 500.0), 0.0), Region::Chorion);
        assert_eq!(e.region_at((500.0 + a + 20.0, 500.0), 0.0), Region::Outside);
        assert_eq!(
            e.region_at((500.0 + a - 20.0, 500.0), 0.0),
            Region::PerivitellineSpace
        );
        // The cap sits up-left (225 degrees) just past the yolk edge.
        let ry = 0.5 * e.yolk_diameter_px;
        let (yx, yy) = e.yolk_center_px();
        let d = (225f64).to_radians();
        assert_eq!(
            e.region_at((yx + (ry + 15.0) * d.cos(), yy + (ry + 15.0) * d.sin()), 0.0),
            Region::Cap
        );
        assert_eq!(e.region_at((f64::NAN, 0.0), 0.0), Region::Outside);
    }

    #[test]
    fn sizes_follow_the_pixel_size() {
        let opts = SceneOptions {
            um_per_px: 3.25,
            embryos: 1,
            ..SceneOptions::default()
        };
        let s = Scene::random(5, &opts);
        let d_um = s.embryos[0].chorion_diameter_px * 3.25;
        assert!((1150.0..=1250.0).contains(&d_um));
        let none = Scene::random(
            5,
            &SceneOptions {
                embryos: 0,
                ..SceneOptions::default()
            },
        );
        assert!(none.embryos.is_empty() && none.pipette.is_none() && none.glass_edge.is_none());
        let edge = Scene::random(
            5,
            &SceneOptions {
                glass_edge_probability: 1.0,
                pipette: true,
                ..opts
            },
        );
        assert!(edge.glass_edge.is_some());
        let tip = edge.pipette.as_ref().map(|p| p.tip_px.0).unwrap_or(0.0);
        assert!(tip > 0.6 * 1280.0);
    }
}
