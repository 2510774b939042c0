//! Turning a scene into camera frames, fast: the sharp sample is shaded once
//! and cached, its blur is cached per quantised defocus, and each frame only
//! adds light, the pipette and fresh sensor noise.

use crate::blur::{self, Scratch};
use crate::optics;
use crate::pipette::{self, Needle};
use crate::rng::Rng;
use crate::scene::{EmbryoSpec, Scene};
use crate::shade::{self, Area, Dent};

/// Defocus is quantised to this many steps per um for the blur cache.
const DEFOCUS_STEPS_PER_UM: f64 = 4.0;
/// Length of the table of unit normal noise values frames are cut from.
const NOISE_LEN: usize = 1 << 16;

/// Unit normal noise values, fixed by the scene seed.
fn noise_table(seed: u64) -> Vec<f32> {
    let mut rng = Rng::stream(seed, 0x4E01_5E7A);
    (0..NOISE_LEN).map(|_| rng.normal() as f32).collect()
}

/// A dent as far as the cache cares: quantised so tiny moves reuse the image.
type DentKey = (usize, i64, i64);

/// Renders frames of one scene, caching everything that did not change.
///
/// ```
/// use synth::{Renderer, Scene, SceneOptions};
/// let opts = SceneOptions { width: 320, height: 256, um_per_px: 8.0, ..SceneOptions::default() };
/// let mut r = Renderer::new(Scene::random(1, &opts));
/// let mut frame = Vec::new();
/// r.render(0.0, 0, &mut frame);
/// assert_eq!(frame.len(), 320 * 256);
/// ```
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: Scene,
    illum: Vec<f32>,
    sharp: Vec<f32>,
    dented: Vec<f32>,
    dents: Vec<Dent>,
    dent_keys: Vec<DentKey>,
    blurred: Vec<f32>,
    blur_key: Option<(i64, Vec<DentKey>)>,
    scratch: Scratch,
    noise: Vec<f32>,
    needle_cache: Option<(Needle, Area, Vec<f32>)>,
}

impl Renderer {
    /// A renderer for `scene`; shades the sharp sample once (tens of ms for a full frame).
    pub fn new(scene: Scene) -> Renderer {
        let mut r = Renderer {
            scene,
            illum: Vec::new(),
            sharp: Vec::new(),
            dented: Vec::new(),
            dents: Vec::new(),
            dent_keys: Vec::new(),
            blurred: Vec::new(),
            blur_key: None,
            scratch: Scratch::default(),
            noise: Vec::new(),
            needle_cache: None,
        };
        r.build_illumination();
        r.build_sharp();
        r
    }

    /// The scene being rendered.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Replaces the scene, redoing only the work its changes need: moving the
    /// pipette or piercing a chorion is free, injecting an embryo reshades
    /// that embryo, anything else reshades the frame.
    pub fn set_scene(&mut self, scene: Scene) {
        let old = std::mem::replace(&mut self.scene, scene);
        if old.seed != self.scene.seed {
            self.noise.clear();
        }
        let size_same = old.width == self.scene.width && old.height == self.scene.height;
        if !size_same || old.illumination != self.scene.illumination {
            self.build_illumination();
        }
        let s = &self.scene;
        let global_same = size_same
            && old.um_per_px == s.um_per_px
            && old.seed == s.seed
            && old.glass_edge == s.glass_edge
            && old.shadows == s.shadows
            && old.embryos.len() == s.embryos.len();
        if !global_same {
            self.build_sharp();
            return;
        }
        let changed: Vec<Area> = old
            .embryos
            .iter()
            .zip(&s.embryos)
            .filter(|(a, b)| !same_look(a, b))
            .map(|(a, b)| {
                shade::embryo_area(a, s.width, s.height).union(&shade::embryo_area(b, s.width, s.height))
            })
            .collect();
        if changed.is_empty() {
            return;
        }
        for area in changed {
            shade::shade(&self.scene, area, &[], &mut self.sharp);
        }
        self.reset_dents();
    }

    /// Moves, adds or removes the pipette (cheap: it is drawn per frame).
    pub fn set_pipette(&mut self, pipette: Option<crate::Pipette>) {
        self.scene.pipette = pipette;
    }

    /// Renders the frame with the embryos' plane `defocus_um` from the focal
    /// plane, with the sensor noise of frame number `frame`, into `out`
    /// (resized to `width * height`, mono8, row-major).
    pub fn render(&mut self, defocus_um: f64, frame: u64, out: &mut Vec<u8>) {
        let (w, h) = (self.scene.width, self.scene.height);
        out.clear();
        out.resize(w * h, 0);
        if w == 0 || h == 0 {
            return;
        }
        let defocus_um = if defocus_um.is_finite() { defocus_um } else { 1e6 };
        let q = (defocus_um * DEFOCUS_STEPS_PER_UM).round().clamp(-1e12, 1e12) as i64;
        let d = q as f64 / DEFOCUS_STEPS_PER_UM;
        self.update_dents(d);
        let key = (q, self.dent_keys.clone());
        if self.blur_key.as_ref() != Some(&key) {
            let sigma = optics::blur_sigma_px(d, self.scene.um_per_px);
            blur::gaussian(&self.dented, w, h, sigma, &mut self.blurred, &mut self.scratch);
            self.blur_key = Some(key);
        }
        self.composite(optics::contrast(d) as f32, frame, out);
    }

    fn composite(&mut self, contrast: f32, frame: u64, out: &mut [u8]) {
        let (w, h) = (self.scene.width, self.scene.height);
        let needle = self
            .scene
            .pipette
            .as_ref()
            .map(|p| Needle::new(p, self.scene.um_per_px));
        // The needle's transmittance over its area, reused while it stays put.
        let fresh = match (&needle, &self.needle_cache) {
            (Some(n), Some((c, ca, _))) => n != c || *ca != n.area(w, h),
            (Some(_), None) => true,
            (None, _) => false,
        };
        if let (true, Some(n)) = (fresh, needle) {
            let a = n.area(w, h);
            let mut patch = Vec::with_capacity((a.x1 - a.x0) * (a.y1 - a.y0));
            for y in a.y0..a.y1 {
                for x in a.x0..a.x1 {
                    patch.push(n.transmittance(x as f64, y as f64) as f32);
                }
            }
            self.needle_cache = Some((n, a, patch));
        }
        let needle_patch = match (&needle, &self.needle_cache) {
            (Some(_), Some((_, a, p))) => Some((*a, p.as_slice())),
            _ => None,
        };
        let sigma = self.scene.noise_sigma.max(0.0) as f32;
        if self.noise.is_empty() {
            self.noise = noise_table(self.scene.seed);
        }
        let mut rng = Rng::stream(self.scene.seed, 0x4E01_5E00 ^ frame);
        let mut row_buf = vec![0f32; w];
        for y in 0..h {
            let row = y * w..(y + 1) * w;
            let (il, tb) = (&self.illum[row.clone()], &self.blurred[row.clone()]);
            for ((v, &l), &t) in row_buf.iter_mut().zip(il).zip(tb) {
                *v = l * (1.0 - contrast * (1.0 - t));
            }
            if let Some((a, patch)) = needle_patch {
                if y >= a.y0 && y < a.y1 {
                    let pw = a.x1 - a.x0;
                    let prow = &patch[(y - a.y0) * pw..(y - a.y0 + 1) * pw];
                    for (v, &t) in row_buf[a.x0..a.x1].iter_mut().zip(prow) {
                        *v *= t;
                    }
                }
            }
            // Each row reads the noise table from a fresh random offset, so
            // frames differ while the cost stays one add per pixel.
            let start = rng.below((NOISE_LEN - w.min(NOISE_LEN)) as u64 + 1) as usize;
            let noise = &self.noise[start..];
            for ((o, &v), &z) in out[row].iter_mut().zip(&row_buf).zip(noise) {
                *o = to_u8(v + z * sigma);
            }
            if w > NOISE_LEN {
                // Frames wider than the table: the rest of the row draws fresh numbers.
                for (o, &v) in out[y * w + NOISE_LEN..(y + 1) * w]
                    .iter_mut()
                    .zip(&row_buf[NOISE_LEN..])
                {
                    *o = to_u8(v + rng.normal() as f32 * sigma);
                }
            }
        }
    }

    fn update_dents(&mut self, defocus_um: f64) {
        let dents = pipette::dents(&self.scene, defocus_um);
        let keys: Vec<DentKey> = dents
            .iter()
            .map(|d| {
                (
                    d.embryo,
                    (d.angle * 1000.0).round() as i64,
                    (d.depth_px * 8.0).round() as i64,
                )
            })
            .collect();
        if keys == self.dent_keys {
            return;
        }
        let w = self.scene.width;
        for old in &self.dents {
            let a = shade::dent_area(&self.scene, old);
            for y in a.y0..a.y1 {
                self.dented[y * w + a.x0..y * w + a.x1]
                    .copy_from_slice(&self.sharp[y * w + a.x0..y * w + a.x1]);
            }
        }
        for d in &dents {
            let a = shade::dent_area(&self.scene, d);
            shade::shade(&self.scene, a, &dents, &mut self.dented);
        }
        self.dents = dents;
        self.dent_keys = keys;
        self.blur_key = None;
    }

    fn reset_dents(&mut self) {
        self.dented.clone_from(&self.sharp);
        self.dents.clear();
        self.dent_keys.clear();
        self.blur_key = None;
    }

    fn build_sharp(&mut self) {
        let (w, h) = (self.scene.width, self.scene.height);
        self.sharp.clear();
        self.sharp.resize(w * h, 1.0);
        shade::shade(
            &self.scene,
            Area {
                x0: 0,
                y0: 0,
                x1: w,
                y1: h,
            },
            &[],
            &mut self.sharp,
        );
        self.reset_dents();
    }

    fn build_illumination(&mut self) {
        let s = &self.scene;
        let (w, h) = (s.width, s.height);
        let il = &s.illumination;
        let a = il.gradient_angle_deg.to_radians();
        let (ca, sa) = (a.cos(), a.sin());
        let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
        let half_range = (cx * ca.abs() + cy * sa.abs()).max(1.0);
        let ln_g = il.gradient_ratio.max(1.0).ln();
        let r2max = (cx * cx + cy * cy).max(1.0);
        let vig = il.vignetting.clamp(0.0, 1.0);
        let level = il.level.clamp(0.0, 255.0);
        self.illum.clear();
        self.illum.reserve(w * h);
        // The gradient exp(k (dx ca + dy sa)) is a product of a column and a row factor.
        let k = 0.5 * ln_g / half_range;
        let gx: Vec<f64> = (0..w).map(|x| (k * (x as f64 - cx) * ca).exp()).collect();
        for y in 0..h {
            let dy = y as f64 - cy;
            let gy = level * (k * dy * sa).exp();
            for (x, &g) in gx.iter().enumerate() {
                let dx = x as f64 - cx;
                let v = 1.0 - vig * (dx * dx + dy * dy) / r2max;
                self.illum.push((gy * g * v) as f32);
            }
        }
    }
}

/// Rounds a grey level to a byte, clamping; NaN becomes 0.
#[inline]
fn to_u8(v: f32) -> u8 {
    // Clamp before the cast lets the loop vectorise; a NaN survives clamp and `as` maps it to 0.
    (v + 0.5).clamp(0.0, 255.0) as i32 as u8
}

/// Two embryos look the same in the sharp image (piercing leaves no mark there).
fn same_look(a: &EmbryoSpec, b: &EmbryoSpec) -> bool {
    let mut b2 = b.clone();
    b2.pierced = a.pierced;
    *a == b2
}

/// Renders one frame of `scene` (frame number 0) into `out`; for many frames
/// of the same scene keep a [`Renderer`], which caches the costly parts.
pub fn render(scene: &Scene, defocus_um: f64, out: &mut Vec<u8>) {
    Renderer::new(scene.clone()).render(defocus_um, 0, out);
}
