//! Full-resolution work on one candidate: the downscaled frame it came from,
//! the membrane located along the ellipse normals and refitted robustly,
//! and the opacity test that marks a dead embryo.

use crate::ellipse::{fit_ellipse, Ellipse};
use crate::ImageView;

/// Box-averages `src` by an integer `factor` into `out` (rounded means).
///
/// The output is `(width / factor) x (height / factor)`; a partial block at
/// the right or bottom edge is dropped. Small pixel `i` covers full pixels
/// `i f ..= i f + f - 1`, so its centre is at `i f + (f - 1) / 2`.
pub(crate) fn downscale_into(
    src: &ImageView,
    factor: usize,
    out: &mut Vec<u8>,
    acc: &mut Vec<u32>,
) -> (usize, usize) {
    let (sw, sh) = (src.width() / factor, src.height() / factor);
    out.clear();
    out.resize(sw * sh, 0);
    if factor == 1 {
        for (y, row) in src.rows().enumerate().take(sh) {
            out[y * sw..(y + 1) * sw].copy_from_slice(&row[..sw]);
        }
        return (sw, sh);
    }
    acc.clear();
    acc.resize(sw, 0);
    let n = (factor * factor) as u32;
    for sy in 0..sh {
        acc.iter_mut().for_each(|a| *a = 0);
        for y in sy * factor..(sy + 1) * factor {
            let row = src.row(y);
            for (a, chunk) in acc.iter_mut().zip(row.chunks_exact(factor)) {
                *a += chunk.iter().map(|&v| v as u32).sum::<u32>();
            }
        }
        for (o, &a) in out[sy * sw..(sy + 1) * sw].iter_mut().zip(acc.iter()) {
            *o = ((a + n / 2) / n) as u8;
        }
    }
    (sw, sh)
}

/// Bilinear sample with the border clamped.
#[inline]
fn sample(img: &ImageView, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let x = x.clamp(0.0, w - 1.0);
    let y = y.clamp(0.0, h - 1.0);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(img.width() - 1), (y0 + 1).min(img.height() - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let (r0, r1) = (img.row(y0), img.row(y1));
    let top = r0[x0] as f64 * (1.0 - fx) + r0[x1] as f64 * fx;
    let bottom = r1[x0] as f64 * (1.0 - fx) + r1[x1] as f64 * fx;
    top * (1.0 - fy) + bottom * fy
}

/// A candidate after refinement at full resolution.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Refined {
    /// The refitted membrane ellipse.
    pub ellipse: Ellipse,
    /// Fraction of normals whose membrane point fits the final ellipse.
    pub inliers: f64,
    /// RMS distance of those points to the ellipse, px.
    pub rms: f64,
}

/// Number of normals sampled around the ellipse.
const NORMALS: usize = 144;

/// Locates the membrane along the normals of `guess` within `band` px and refits.
///
/// Along each normal the outer edge of the dark ring is the strongest
/// dark-to-bright step going outwards; the membrane is the darkest point just
/// inside it. Points far from the consensus (a glass edge, a neighbour, the
/// pipette) are dropped before the final fit. `None` when too few normals
/// find an edge.
pub(crate) fn refine(
    img: &ImageView,
    guess: &Ellipse,
    band: f64,
    pts: &mut Vec<(f64, f64)>,
) -> Option<Refined> {
    let steps = (2.0 * band).ceil() as usize + 1;
    let ring = (0.02 * guess.axes.1 / 2.0).max(3.0);
    let mut profile = vec![0.0; steps + 4];
    let mut found: Vec<((f64, f64), f64)> = Vec::with_capacity(NORMALS);
    for k in 0..NORMALS {
        let t = k as f64 * std::f64::consts::TAU / NORMALS as f64;
        let p = guess.point_at(t);
        let nrm = guess.normal_at(t);
        // profile[i] at offset s = i - 2 - band along the normal.
        for (i, v) in profile.iter_mut().enumerate() {
            let s = i as f64 - 2.0 - band;
            *v = sample(img, p.0 + nrm.0 * s, p.1 + nrm.1 * s);
        }
        let mut best = (0.0, 0usize);
        for i in 2..steps + 2 {
            let g = (profile[i + 1] + profile[i + 2]) - (profile[i - 1] + profile[i - 2]);
            if g > best.0 {
                best = (g, i);
            }
        }
        if best.0 <= 0.0 {
            continue;
        }
        // Darkest point within one ring width inside the step.
        let lo = best.1.saturating_sub(ring.ceil() as usize).max(1);
        let mut dark = best.1;
        for i in lo..=best.1 {
            if profile[i] < profile[dark] {
                dark = i;
            }
        }
        let s = dark as f64 - 2.0 - band;
        found.push(((p.0 + nrm.0 * s, p.1 + nrm.1 * s), best.0));
    }
    if found.len() < NORMALS / 4 {
        return None;
    }
    // Weak steps are noise: keep those at least a third of the median step.
    let mut strengths: Vec<f64> = found.iter().map(|f| f.1).collect();
    strengths.sort_by(f64::total_cmp);
    let median = strengths[strengths.len() / 2];
    pts.clear();
    pts.extend(
        found
            .iter()
            .filter(|f| f.1 >= median / 3.0 && f.1 >= 8.0)
            .map(|f| f.0),
    );
    let mut e = fit_ellipse(pts).ok()?;
    let mut rms = 0.0;
    for _ in 0..3 {
        let pe = e.prepared();
        let mut d: Vec<f64> = pts.iter().map(|&q| pe.distance(q).abs()).collect();
        d.sort_by(f64::total_cmp);
        let mad = d[d.len() / 2] * 1.4826;
        let cut = (3.0 * mad).max(1.5);
        pts.retain(|&q| pe.distance(q).abs() <= cut);
        if pts.len() < NORMALS / 4 {
            return None;
        }
        e = fit_ellipse(pts).ok()?;
        let pe = e.prepared();
        rms = (pts.iter().map(|&q| pe.distance(q).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
    }
    let pe = e.prepared();
    let inliers = pts
        .iter()
        .filter(|&&q| pe.distance(q).abs() <= (2.0 * rms).max(1.5))
        .count();
    Some(Refined {
        ellipse: e,
        inliers: inliers as f64 / NORMALS as f64,
        rms,
    })
}

/// Brightness statistics of an embryo's interior against its surroundings.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Opacity {
    /// Mean inside 85 % of the ellipse over the mean of a ring just outside it.
    pub darkness: f64,
    /// Fraction of the inside at least 3/4 as bright as the outside: a live
    /// embryo shows its clear perivitelline space, an opaque one does not.
    pub clear: f64,
    /// The darkest tenth of the inside (its upper bound), over the outside mean.
    pub low: f64,
}

/// Compares the inside of `e` (85 % of its size) with a ring just outside it.
pub(crate) fn opacity(img: &ImageView, e: &Ellipse) -> Opacity {
    let shrink = |k: f64| Ellipse {
        center: e.center,
        axes: (e.axes.0 * k, e.axes.1 * k),
        angle_deg: e.angle_deg,
    };
    let (inner, ring_in, ring_out) = (shrink(0.85), shrink(1.08), shrink(1.25));
    // About 100 x 100 samples whatever the size.
    let step = ((e.axes.1 / 100.0).floor() as usize).max(1);
    let (x0, y0, x1, y1) = ring_out.bounds();
    let (inner, ring_in, ring_out) = (inner.prepared(), ring_in.prepared(), ring_out.prepared());
    let clampx = |v: f64| v.clamp(0.0, img.width() as f64 - 1.0) as usize;
    let clampy = |v: f64| v.clamp(0.0, img.height() as f64 - 1.0) as usize;
    // Two passes: the outside mean first, then the inside against it.
    let (mut sum_out, mut n_out) = (0u64, 0u64);
    for y in (clampy(y0)..=clampy(y1)).step_by(step) {
        let row = img.row(y);
        for x in (clampx(x0)..=clampx(x1)).step_by(step) {
            let q = (x as f64, y as f64);
            if ring_out.contains(q) && !ring_in.contains(q) {
                sum_out += row[x] as u64;
                n_out += 1;
            }
        }
    }
    if n_out == 0 {
        return Opacity {
            darkness: 1.0,
            clear: 1.0,
            low: 1.0,
        };
    }
    let out_mean = (sum_out as f64 / n_out as f64).max(1.0);
    // v >= 0.75 * mean  <=>  4 v n >= 3 sum, in integers.
    let (mut sum_in, mut n_in, mut n_clear) = (0u64, 0u64, 0u64);
    let mut hist = [0u32; 256];
    for y in (clampy(y0)..=clampy(y1)).step_by(step) {
        let row = img.row(y);
        for x in (clampx(x0)..=clampx(x1)).step_by(step) {
            let q = (x as f64, y as f64);
            let v = row[x] as u64;
            if inner.contains(q) {
                sum_in += v;
                n_in += 1;
                hist[v as usize] += 1;
                if 4 * v * n_out >= 3 * sum_out {
                    n_clear += 1;
                }
            }
        }
    }
    if n_in == 0 {
        return Opacity {
            darkness: 1.0,
            clear: 1.0,
            low: 1.0,
        };
    }
    let mut below = 0u64;
    let mut low = 255usize;
    for (v, &c) in hist.iter().enumerate() {
        below += c as u64;
        if 10 * below >= n_in {
            low = v;
            break;
        }
    }
    Opacity {
        darkness: sum_in as f64 / n_in as f64 / out_mean,
        clear: n_clear as f64 / n_in as f64,
        low: low as f64 / out_mean,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscale_averages_blocks_and_drops_partial_ones() {
        // 5x4 image, factor 2: 2x2 output.
        let px = [
            0, 2, 10, 10, 99, 4, 6, 10, 11, 99, 1, 1, 200, 200, 99, 1, 2, 200, 201, 99u8,
        ];
        let v = ImageView::packed(&px, 5, 4).expect("fits");
        let (mut out, mut acc) = (Vec::new(), Vec::new());
        assert_eq!(downscale_into(&v, 2, &mut out, &mut acc), (2, 2));
        // (0+2+4+6)/4 = 3; (10+10+10+11)/4 = 10.25 -> 10; (1+1+1+2)/4 = 1.25 -> 1; 200.25 -> 200.
        assert_eq!(out, vec![3, 10, 1, 200]);
    }

    #[test]
    fn refine_snaps_a_rough_guess_onto_a_drawn_ring() {
        let (w, h) = (200usize, 180usize);
        let truth = Ellipse {
            center: (101.3, 88.7),
            axes: (120.0, 110.0),
            angle_deg: 20.0,
        };
        let img: Vec<u8> = (0..w * h)
            .map(|i| {
                let q = ((i % w) as f64, (i / w) as f64);
                let d = truth.distance(q).abs();
                if d < 1.5 {
                    60
                } else {
                    180
                }
            })
            .collect();
        let v = ImageView::packed(&img, w, h).expect("fits");
        let guess = Ellipse {
            center: (104.0, 86.0),
            axes: (126.0, 104.0),
            angle_deg: 0.0,
        };
        let r = refine(&v, &guess, 10.0, &mut Vec::new()).expect("edge found");
        let e = r.ellipse;
        assert!(
            (e.center.0 - 101.3).abs() < 0.5 && (e.center.1 - 88.7).abs() < 0.5,
            "{e:?}"
        );
        assert!(
            (e.axes.0 - 120.0).abs() < 1.5 && (e.axes.1 - 110.0).abs() < 1.5,
            "{e:?}"
        );
        assert!(r.inliers > 0.9, "{r:?}");
        let o = opacity(&v, &e);
        assert!(o.darkness > 0.9, "{o:?}");
    }
}
