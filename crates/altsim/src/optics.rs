//! Image formation: how the sharp sample looks at a given defocus.
//!
//! - **Phase contrast.** A transparent structure (a membrane, glass) is
//!   invisible in focus and shows up out of focus, bright on one side of
//!   focus and dark on the other: by the transport-of-intensity equation,
//!   `I(dz) ~ A (1 - dz lambda / (2 pi) * laplacian(phase))`.
//! - **Geometric blur.** A point `dz` out of focus spreads into a uniform
//!   disc of radius `NA * |dz|` (a pillbox, not a Gaussian: its spectrum has
//!   zeros, and fine texture vanishes within a few micrometres of focus, so
//!   Brenner's peak is narrow).
//! - **Diffraction.** A small Gaussian core, `sigma = 0.21 lambda / NA`.

use crate::raster::Layer;
use crate::scene::Optics;

/// The intensity (relative to the light) of `layer` at `defocus_um`, into `out`.
pub fn form(layer: &Layer, optics: &Optics, defocus_um: f64, out: &mut Vec<f32>) {
    let (w, h) = (layer.width, layer.height);
    out.clear();
    out.extend_from_slice(&layer.amplitude);
    let um = optics.um_per_px.max(1e-6);
    let kappa = optics.phase_gain * optics.wavelength_um / std::f64::consts::TAU / (um * um);
    if kappa * defocus_um != 0.0 {
        let k = (kappa * defocus_um) as f32;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let at = |xx: usize, yy: usize| layer.phase[yy * w + xx];
                let c = layer.phase[i];
                let lap = at(x.saturating_sub(1), y)
                    + at((x + 1).min(w - 1), y)
                    + at(x, y.saturating_sub(1))
                    + at(x, (y + 1).min(h - 1))
                    - 4.0 * c;
                out[i] = (out[i] * (1.0 - k * lap)).clamp(0.0, 2.0);
            }
        }
    }
    let radius = optics.na * defocus_um.abs() / um;
    disc_blur(out, w, h, radius);
    let sigma = 0.21 * optics.wavelength_um / optics.na.max(1e-3) / um;
    gauss_blur(out, w, h, sigma);
}

/// Blurs `img` with a uniform disc of `radius` pixels (border replicated).
///
/// The disc is a stack of row spans, each as long as the disc's area in that row and summed
/// from the row's prefix sums with fractional ends, so the result changes smoothly with the
/// radius (0 leaves the image as it is).
pub fn disc_blur(img: &mut [f32], w: usize, h: usize, radius: f64) {
    if w == 0 || h == 0 || radius <= 0.0 || !radius.is_finite() {
        return;
    }
    let r = radius.min((w + h) as f64);
    let rows = (r + 0.5).ceil() as usize;
    // Per row offset dy: the disc's area inside the band [dy - 0.5, dy + 0.5], spread as a
    // span of that length. Areas change smoothly with the radius, so does the blur.
    let band = |v: f64| {
        let v = v.clamp(-r, r);
        0.5 * (v * (r * r - v * v).max(0.0).sqrt() + r * r * (v / r).clamp(-1.0, 1.0).asin())
    };
    let spans: Vec<f64> = (0..=rows)
        // band() integrates the half chord: the full chord is twice that.
        .map(|dy| 2.0 * (band(dy as f64 + 0.5) - band(dy as f64 - 0.5)))
        .collect();
    let total: f64 = spans
        .iter()
        .enumerate()
        .map(|(dy, &area)| if dy == 0 { area } else { 2.0 * area })
        .sum();
    if total <= 0.0 {
        return;
    }
    let pad = rows + 2;
    // Prefix sums of each row padded by replication: pre[k] = sum of padded[..k].
    let pw = w + 2 * pad;
    let mut pre = vec![0.0f64; (pw + 1) * h];
    for y in 0..h {
        let row = &img[y * w..(y + 1) * w];
        let p = &mut pre[y * (pw + 1)..(y + 1) * (pw + 1)];
        let mut acc = 0.0f64;
        for k in 0..pw {
            let v = row[k.saturating_sub(pad).min(w - 1)] as f64;
            acc += v;
            p[k + 1] = acc;
        }
    }
    // The sum of row `y` over the continuous span [c - len/2, c + len/2] (pixel k covers
    // [k - 0.5, k + 0.5]).
    let span = |y: usize, c: f64, len: f64| -> f64 {
        let p = &pre[y * (pw + 1)..(y + 1) * (pw + 1)];
        let at = |u: f64| {
            let u = (u + pad as f64 + 0.5).clamp(0.0, pw as f64);
            let k = (u.floor() as usize).min(pw - 1);
            let f = u - k as f64;
            p[k] + f * (p[k + 1] - p[k])
        };
        at(c + 0.5 * len) - at(c - 0.5 * len)
    };
    let src_rows = |y: isize| y.clamp(0, h as isize - 1) as usize;
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (dy, &len) in spans.iter().enumerate() {
                if len <= 0.0 {
                    continue;
                }
                s += span(src_rows(y as isize + dy as isize), x as f64, len);
                if dy > 0 {
                    s += span(src_rows(y as isize - dy as isize), x as f64, len);
                }
            }
            out[y * w + x] = (s / total) as f32;
        }
    }
    img.copy_from_slice(&out);
}

/// Separable Gaussian blur of standard deviation `sigma` pixels (border replicated).
pub fn gauss_blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    if w == 0 || h == 0 || sigma < 0.2 || !sigma.is_finite() {
        return;
    }
    let half = (3.0 * sigma).ceil() as isize;
    let taps: Vec<f32> = (-half..=half)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp() as f32)
        .collect();
    let norm: f32 = taps.iter().sum();
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (k, &t) in taps.iter().enumerate() {
                let xx = (x as isize + k as isize - half).clamp(0, w as isize - 1) as usize;
                s += t * img[y * w + xx];
            }
            tmp[y * w + x] = s / norm;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (k, &t) in taps.iter().enumerate() {
                let yy = (y as isize + k as isize - half).clamp(0, h as isize - 1) as usize;
                s += t * tmp[yy * w + x];
            }
            img[y * w + x] = s / norm;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_disc_keeps_brightness_and_spreads_a_point_into_a_disc() {
        let (w, h) = (41, 41);
        let mut img = vec![0.0f32; w * h];
        img[20 * w + 20] = 1000.0;
        disc_blur(&mut img, w, h, 8.0);
        let total: f32 = img.iter().sum();
        assert!((total - 1000.0).abs() < 1.0, "{total}");
        // Flat inside the disc, nothing well outside it.
        let (c, mid, out) = (img[20 * w + 20], img[20 * w + 25], img[20 * w + 30]);
        assert!((c - mid).abs() < 1e-3 * c, "{c} {mid}");
        assert!(out.abs() < 1e-6, "{out}");
        // Continuous in the radius.
        let blur = |r: f64| {
            let mut v = vec![0.0f32; w * h];
            v[20 * w + 20] = 1.0;
            disc_blur(&mut v, w, h, r);
            v[20 * w + 20]
        };
        for r in [0.99, 2.0, 4.5] {
            let (a, b) = (blur(r), blur(r + 0.01));
            assert!((a - b).abs() < 0.05 * a, "jump at {r}: {a} {b}");
        }
        let mut same = vec![3.0f32; 25];
        disc_blur(&mut same, 5, 5, 0.0);
        assert!(same.iter().all(|&v| v == 3.0));
    }

    #[test]
    fn phase_objects_flip_contrast_across_focus() {
        let (w, h) = (64, 16);
        let mut layer = Layer::clear(w, h);
        for y in 0..h {
            for x in 30..34 {
                layer.phase[y * w + x] = 1.0;
            }
        }
        let optics = Optics::default();
        let (mut above, mut below, mut focus) = (Vec::new(), Vec::new(), Vec::new());
        form(&layer, &optics, 20.0, &mut above);
        form(&layer, &optics, -20.0, &mut below);
        form(&layer, &optics, 0.0, &mut focus);
        let at = |v: &[f32]| v[8 * w + 31];
        assert!(
            at(&above) > 1.0 && at(&below) < 1.0,
            "{} {}",
            at(&above),
            at(&below)
        );
        assert!(
            (at(&focus) - 1.0).abs() < 0.05,
            "invisible in focus: {}",
            at(&focus)
        );
    }
}
