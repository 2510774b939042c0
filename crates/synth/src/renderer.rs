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
/// Standard deviation of the sum of four uniform bytes, for unit noise.
const SUM4_SIGMA: f32 = 147.80;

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

    fn composite(&self, contrast: f32, frame: u64, out: &mut [u8]) {
        let (w, h) = (self.scene.width, self.scene.height);
        let needle = self
            .scene
            .pipette
            .as_ref()
            .map(|p| Needle::new(p, self.scene.um_per_px));
        let n_area = needle.map(|n| n.area(w, h)).unwrap_or(Area {
            x0: 0,
            y0: 0,
            x1: 0,
            y1: 0,
        });
        let mut rng = Rng::stream(self.scene.seed, 0x4E01_5E00 ^ frame);
        let scale = (self.scene.noise_sigma.max(0.0) as f32) / SUM4_SIGMA;
        let mut bits = 0u64;
        for y in 0..h {
            let row = y * w..(y + 1) * w;
            let (il, tb, o) = (
                &self.illum[row.clone()],
                &self.blurred[row.clone()],
                &mut out[row],
            );
            for x in 0..w {
                let mut v = il[x] * (1.0 - contrast * (1.0 - tb[x]));
                if let Some(n) = needle.as_ref() {
                    if y >= n_area.y0 && y < n_area.y1 && x >= n_area.x0 && x < n_area.x1 {
                        v *= n.transmittance(x as f64, y as f64) as f32;
                    }
                }
                // Two pixels of noise per 64 random bits: a sum of four bytes each.
                if x % 2 == 0 {
                    bits = rng.next_u64();
                }
                let b = bits >> ((x % 2) * 32);
                let sum = (b & 0xFF) + ((b >> 8) & 0xFF) + ((b >> 16) & 0xFF) + ((b >> 24) & 0xFF);
                v += (sum as f32 - 510.0) * scale;
                // `as u8` saturates, so out-of-range and NaN values are safe.
                o[x] = (v + 0.5) as u8;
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
        for y in 0..h {
            let dy = y as f64 - cy;
            for x in 0..w {
                let dx = x as f64 - cx;
                let t = 0.5 * (dx * ca + dy * sa) / half_range;
                let g = (t * ln_g).exp();
                let v = 1.0 - vig * (dx * dx + dy * dy) / r2max;
                self.illum.push((level * g * v) as f32);
            }
        }
    }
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
