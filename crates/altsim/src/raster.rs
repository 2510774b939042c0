//! The sharp sample: per-pixel transmission (how much light gets through)
//! and phase (radians of optical path a transparent structure adds), for the
//! embryos and for the pipette, each drawn with anti-aliased edges.

use crate::rng::value_noise;
use crate::scene::{Embryo, Pipette, Scene};

/// Transmission and phase of a frame-sized layer.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Layer {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Transmission per pixel, 1 for clear medium.
    pub amplitude: Vec<f32>,
    /// Phase per pixel, radians.
    pub phase: Vec<f32>,
}

impl Layer {
    /// Clear medium everywhere.
    pub fn clear(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            amplitude: vec![1.0; width * height],
            phase: vec![0.0; width * height],
        }
    }

    /// The pixel rectangle `[x0, x1) x [y0, y1)` clipped to the layer.
    fn clip(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> (usize, usize, usize, usize) {
        let cx = |v: f64| v.clamp(0.0, self.width as f64) as usize;
        let cy = |v: f64| v.clamp(0.0, self.height as f64) as usize;
        (cx(x0.floor()), cy(y0.floor()), cx(x1.ceil()), cy(y1.ceil()))
    }
}

/// 1 well inside (`d <= -0.5`), 0 well outside (`d >= 0.5`), linear between: pixel coverage.
fn inside(d: f64) -> f64 {
    (0.5 - d).clamp(0.0, 1.0)
}

/// A Gaussian line profile of width `w` at distance `d`.
fn line(d: f64, w: f64) -> f64 {
    (-0.5 * (d / w) * (d / w)).exp()
}

/// Draws the embryos of `scene` into `layer`.
pub fn draw_embryos(scene: &Scene, layer: &mut Layer) {
    for e in &scene.embryos {
        draw_embryo(e, scene.optics.um_per_px, layer);
    }
}

fn draw_embryo(e: &Embryo, um_per_px: f64, layer: &mut Layer) {
    let px = |um: f64| um / um_per_px;
    let membrane = px(2.5).max(0.8);
    let outline = px(3.0).max(0.8);
    let r = 0.5 * e.chorion.axes.0 + 4.0 * membrane + 2.0;
    let (x0, y0, x1, y1) = layer.clip(
        e.chorion.center.0 - r,
        e.chorion.center.1 - r,
        e.chorion.center.0 + r,
        e.chorion.center.1 + r,
    );
    let seed = e.texture_seed;
    let cells = cell_seeds(e, seed);
    let (grain_speck, grain_fine, grain_mid, grain_coarse) = (px(1.2), px(2.5), px(6.0), px(18.0));
    let ((cx, cy), cap_r) = e.cap;
    for y in y0..y1 {
        for x in x0..x1 {
            let p = (x as f64, y as f64);
            let mut a = 1.0f64;
            let mut phi = 0.0f64;
            // Chorion: a thin absorbing, refracting membrane, and the faint shell inside.
            let dc = e.chorion.distance(p);
            let ring = line(dc, membrane);
            a *= 1.0 - 0.22 * ring;
            phi += 1.2 * ring;
            if dc < 0.0 {
                a *= 0.985;
            }
            // Yolk: a dark granular mass with a dark outline.
            let dy = e.yolk.distance(p);
            let in_yolk = inside(dy);
            if in_yolk > 0.0 {
                // Granules from 1 to 20 um: the finest vanish within a few um of focus.
                let t = 0.35 * value_noise(seed ^ 4, p.0 / grain_speck, p.1 / grain_speck)
                    + 0.3 * value_noise(seed ^ 1, p.0 / grain_fine, p.1 / grain_fine)
                    + 0.2 * value_noise(seed, p.0 / grain_mid, p.1 / grain_mid)
                    + 0.15 * value_noise(seed ^ 2, p.0 / grain_coarse, p.1 / grain_coarse);
                let yolk_a = e.yolk_transmission.clamp(0.0, 1.0) * (1.0 + 0.35 * t);
                a *= 1.0 - in_yolk * (1.0 - yolk_a);
                let lv = e.yolk.level(p).min(1.0);
                phi += in_yolk * 0.8 * (1.0 - lv * lv).sqrt();
            }
            a *= 1.0 - 0.35 * line(dy, outline);
            // Blastodisc: the part of the cap circle outside the yolk, lighter than the yolk,
            // with cell outlines.
            let dcap = (p.0 - cx).hypot(p.1 - cy) - cap_r;
            let in_cap = inside(dcap) * (1.0 - in_yolk);
            if in_cap > 0.0 {
                let t = value_noise(seed ^ 3, p.0 / grain_mid, p.1 / grain_mid);
                let b = cell_boundary(&cells, p, px(1.5).max(0.7));
                a *= 1.0 - in_cap * (0.2 + 0.05 * t + 0.12 * b);
                phi += in_cap * (0.35 + 0.5 * b);
            }
            let edge = line(dcap, outline) * (1.0 - in_yolk);
            a *= 1.0 - 0.2 * edge;
            phi += 0.6 * edge;
            let i = y * layer.width + x;
            layer.amplitude[i] *= a as f32;
            layer.phase[i] += phi as f32;
        }
    }
}

/// A few cell centres spread over the cap (early cleavage stages).
fn cell_seeds(e: &Embryo, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = crate::rng::Stream::new(seed, 0xCE11);
    let ((cx, cy), r) = e.cap;
    let n = 4 + (rng.bits() % 5) as usize;
    (0..n)
        .map(|_| {
            let a = rng.range(0.0, std::f64::consts::TAU);
            let d = r * rng.unit().sqrt();
            (cx + d * a.cos(), cy + d * a.sin())
        })
        .collect()
}

/// How close `p` is to the border between its two nearest cells (1 on the border).
fn cell_boundary(cells: &[(f64, f64)], p: (f64, f64), w: f64) -> f64 {
    let (mut d1, mut d2) = (f64::INFINITY, f64::INFINITY);
    for &c in cells {
        let d = (p.0 - c.0).hypot(p.1 - c.1);
        if d < d1 {
            d2 = d1;
            d1 = d;
        } else if d < d2 {
            d2 = d;
        }
    }
    if d2.is_finite() {
        line(0.5 * (d2 - d1), w)
    } else {
        0.0
    }
}

/// The pipette's shape in frame pixels.
#[derive(Debug, Clone, Copy)]
struct Shape {
    origin: (f64, f64),
    along: (f64, f64),
    across: (f64, f64),
    r_tip: f64,
    r_shaft: f64,
    taper: f64,
    bevel: f64,
    wall: f64,
    dark: f64,
    glass_phase: f64,
}

impl Shape {
    fn new(p: &Pipette, um_per_px: f64) -> Self {
        let a = p.angle_deg.to_radians();
        let along = (a.cos(), a.sin());
        let across = (-along.1, along.0);
        let r_tip = (p.tip_radius_um / um_per_px).max(0.5);
        // The apex is on the +across wall; the axis starts one tip radius beside it.
        let origin = (p.tip_px.0 - r_tip * across.0, p.tip_px.1 - r_tip * across.1);
        Self {
            origin,
            along,
            across,
            r_tip,
            r_shaft: (p.shaft_radius_um / um_per_px).max(r_tip),
            taper: (p.taper_um / um_per_px).max(1.0),
            bevel: p.bevel_deg.clamp(0.0, 75.0).to_radians().tan(),
            wall: p.wall_fraction.clamp(0.05, 0.95),
            dark: p.wall_darkness.clamp(0.0, 1.0),
            // Radians of phase per pixel of glass path, kept moderate.
            glass_phase: 0.3 * um_per_px,
        }
    }

    fn radius(&self, s: f64) -> f64 {
        self.r_tip + (self.r_shaft - self.r_tip) * (1.0 - (-s.max(0.0) / self.taper).exp())
    }

    /// Transmission and phase at `p`.
    fn at(&self, p: (f64, f64)) -> (f64, f64) {
        let (dx, dy) = (p.0 - self.origin.0, p.1 - self.origin.1);
        let s = dx * self.along.0 + dy * self.along.1;
        let t = dx * self.across.0 + dy * self.across.1;
        let r = self.radius(s);
        // The bevel: a cut through the apex, the far wall ending further back.
        let cut = s - (self.r_tip - t) * self.bevel;
        let cover = inside(t.abs() - r) * inside(-cut / (1.0 + self.bevel * self.bevel).sqrt());
        if cover <= 0.0 {
            return (1.0, 0.0);
        }
        let r_in = r * (1.0 - self.wall);
        let in_wall = inside(r_in - t.abs());
        let lumen = 1.0 - 0.15 * self.dark;
        let wall = 1.0 - self.dark;
        let a = lumen * (1.0 - in_wall) + wall * in_wall;
        let path = (r * r - t * t).max(0.0).sqrt() - (r_in * r_in - t * t).max(0.0).sqrt();
        (1.0 - cover * (1.0 - a), cover * self.glass_phase * path)
    }
}

/// Draws `pipette` into `layer` (its shaft runs off the frame).
pub fn draw_pipette(p: &Pipette, um_per_px: f64, layer: &mut Layer) {
    let sh = Shape::new(p, um_per_px);
    let len = (layer.width + layer.height) as f64 * 1.5;
    let end = (sh.origin.0 + sh.along.0 * len, sh.origin.1 + sh.along.1 * len);
    let m = sh.r_shaft + 2.0;
    let (x0, y0, x1, y1) = layer.clip(
        sh.origin.0.min(end.0) - m,
        sh.origin.1.min(end.1) - m,
        sh.origin.0.max(end.0) + m,
        sh.origin.1.max(end.1) + m,
    );
    for y in y0..y1 {
        for x in x0..x1 {
            let (a, phi) = sh.at((x as f64, y as f64));
            if a < 1.0 || phi > 0.0 {
                let i = y * layer.width + x;
                layer.amplitude[i] *= a as f32;
                layer.phase[i] += phi as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Side;

    #[test]
    fn the_pipette_ends_at_its_apex_and_runs_off_its_side() {
        let mut layer = Layer::clear(200, 120);
        let p = Pipette::from_side(Side::Left, (120.0, 60.0), 0.0);
        draw_pipette(&p, 2.0, &mut layer);
        let at = |x: usize, y: usize| layer.amplitude[y * 200 + x];
        // Glass left of the apex along its row, clear medium right of it; the axis runs one
        // tip radius (3 px) below the apex; dark walls around a lighter lumen.
        assert!(at(118, 60) < 0.9 && at(1, 60) < 0.99);
        assert!(
            at(60, 73) < 0.5 && at(60, 63) > 0.9,
            "{} {}",
            at(60, 73),
            at(60, 63)
        );
        assert!(at(123, 60) > 0.999 && at(150, 60) > 0.999);
        assert!(layer.phase[60 * 200 + 100] > 0.0);
        // A bevelled tip: the far wall ends further back than the apex.
        let first_dark = |y: usize| (0..200).rev().find(|&x| at(x, y) < 0.95);
        let (apex_row, far_row) = (first_dark(60), first_dark(65));
        assert!(
            apex_row.zip(far_row).is_some_and(|(a, f)| f < a),
            "{apex_row:?} {far_row:?}"
        );
    }
}
