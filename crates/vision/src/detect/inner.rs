//! Inside one chorion: the embryo proper, its yolk and its cell cap.
//!
//! **Yolk.** The yolk is the largest closed outline inside the chorion: a
//! dark ring round a pale yolk, or the edge of a dark one. It is found by the
//! same block-size loop that finds chorions (adaptive threshold, contours,
//! arcs, ellipse fits, full-resolution refit), run on the chorion's box with
//! the yolk's size range (0.35 to 0.85 of the chorion's minor axis), keeping
//! the best-supported ellipse lying wholly inside the chorion.
//!
//! **Cell.** Between the yolk and the chorion lies mostly clear
//! perivitelline fluid, smooth and bright. The cell cap (pale cells with
//! dark outlines, or a darker cap) stands out from it: its neighbourhood is
//! darker, or more textured, than the annulus's median by more than three
//! robust deviations (median absolute deviation). The largest such region,
//! holes filled, is the cell, reported as the ellipse of its centroid and
//! second moments. This part works on a copy downscaled so the chorion is
//! about [`WORK_DIAMETER`] pixels across.

use super::refine::downscale_into;
use super::{DetectConfig, Detector};
use crate::ellipse::Ellipse;
use crate::ImageView;

/// Chorion diameter in the working copy, px.
const WORK_DIAMETER: f64 = 160.0;
/// Part of the chorion (by its axes) searched: inside the membrane and its halo.
const INTERIOR: f64 = 0.88;
/// The yolk's major axis as a fraction of the chorion's minor axis (the chorion itself, at 1,
/// stays out of reach of the loop's 10 % tolerance).
const YOLK_SIZE: (f64, f64) = (0.35, 0.85);
/// Smallest cell cap reported, as a fraction of the yolk's area.
const MIN_CELL_AREA: f64 = 0.02;

/// What the interior of one chorion holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Inner {
    /// The yolk's outline.
    pub yolk: Option<Ellipse>,
    /// The cell cap, as the ellipse of its area's moments.
    pub cell: Option<Ellipse>,
}

/// Scratch for [`find_inner`].
#[derive(Debug, Default)]
pub(crate) struct InnerScratch {
    small: Vec<u8>,
    acc: Vec<u32>,
    mean: Vec<f32>,
    texture: Vec<f32>,
    mask: Vec<u8>,
    stack: Vec<u32>,
    /// The outline loop run again inside the chorion, for the yolk.
    rings: Option<Box<Detector>>,
}

/// The yolk and cell inside `chorion` (frame coordinates) of `view`, with the block sizes and
/// offsets of `cfg`.
pub(crate) fn find_inner(
    view: &ImageView,
    chorion: &Ellipse,
    cfg: &DetectConfig,
    s: &mut InnerScratch,
) -> Inner {
    let (x0, y0, x1, y1) = chorion.bounds();
    let clampx = |v: f64| v.clamp(0.0, view.width() as f64) as usize;
    let clampy = |v: f64| v.clamp(0.0, view.height() as f64) as usize;
    let (rx0, ry0, rx1, ry1) = (
        clampx(x0.floor()),
        clampy(y0.floor()),
        clampx(x1.ceil()),
        clampy(y1.ceil()),
    );
    if rx1 <= rx0 + 8 || ry1 <= ry0 + 8 {
        return Inner {
            yolk: None,
            cell: None,
        };
    }
    let Ok(roi) = view.sub(rx0, ry0, rx1 - rx0, ry1 - ry0) else {
        return Inner {
            yolk: None,
            cell: None,
        };
    };
    let yolk = find_yolk(&roi, (rx0, ry0), chorion, cfg, s);
    let cell = yolk.and_then(|y| find_cell(&roi, (rx0, ry0), chorion, &y, s));
    Inner { yolk, cell }
}

/// The cell cap: the largest region beside the yolk that stands out from the fluid.
///
/// Between the yolk and the chorion lies mostly clear fluid, so the median and the median
/// absolute deviation of that annulus describe the fluid; a pixel is cell when its
/// neighbourhood is darker, or more textured, than the fluid by more than three of those
/// deviations.
fn find_cell(
    roi: &ImageView,
    origin: (usize, usize),
    chorion: &Ellipse,
    yolk: &Ellipse,
    s: &mut InnerScratch,
) -> Option<Ellipse> {
    let factor = ((chorion.axes.1 / WORK_DIAMETER).floor() as usize).max(1);
    let (w, h) = downscale_into(roi, factor, &mut s.small, &mut s.acc);
    if w < 16 || h < 16 {
        return None;
    }
    let f = factor as f64;
    let (ox, oy) = (origin.0 as f64, origin.1 as f64);
    // Small pixel (i, j) is centred on frame (ox + i f + (f - 1) / 2, ...).
    let to_frame = |p: (f64, f64)| (ox + p.0 * f + (f - 1.0) / 2.0, oy + p.1 * f + (f - 1.0) / 2.0);
    let to_small = |p: (f64, f64)| ((p.0 - ox - (f - 1.0) / 2.0) / f, (p.1 - oy - (f - 1.0) / 2.0) / f);
    let scaled = |e: &Ellipse, k: f64| Ellipse {
        center: to_small(e.center),
        axes: (e.axes.0 / f * k, e.axes.1 / f * k),
        angle_deg: e.angle_deg,
    };
    let radius = ((0.012 * chorion.axes.1 / f).round() as usize).max(1);
    features(&s.small, w, h, radius, &mut s.mean, &mut s.texture);
    // The yolk grown past its outline and the reach of the texture window, so that its rim
    // does not count as cell.
    let yolk_s = scaled(yolk, 1.0);
    let grow = 1.0 + 2.0 * (2 * radius + 2) as f64 / yolk_s.axes.1;
    let (interior, yolk_g) = (
        scaled(chorion, INTERIOR).prepared(),
        scaled(yolk, grow).prepared(),
    );
    let annulus: Vec<bool> = (0..w * h)
        .map(|i| {
            let p = ((i % w) as f64, (i / w) as f64);
            interior.contains(p) && !yolk_g.contains(p)
        })
        .collect();
    if annulus.iter().filter(|&&a| a).count() < 100 {
        return None;
    }
    let fluid = percentile(&s.mean, &annulus, 0.5).max(1.0);
    let dark: Vec<f32> = s.mean.iter().map(|&m| (fluid - m) / fluid).collect();
    let (dz, tz) = (robust_z(&dark, &annulus), robust_z(&s.texture, &annulus));
    s.mask.clear();
    s.mask
        .extend((0..w * h).map(|i| u8::from(annulus[i] && (dz(dark[i]) > 3.0 || tz(s.texture[i]) > 3.0))));
    if !largest_region(&mut s.mask, w, h, &mut s.stack) {
        return None;
    }
    fill_holes(&mut s.mask, w, h, &mut s.stack);
    let cell = moments(&s.mask, w, to_frame)?;
    let yolk_area = std::f64::consts::PI * yolk.axes.0 * yolk.axes.1 / 4.0;
    let area = s.mask.iter().filter(|&&m| m == 1).count() as f64 * f * f;
    (area >= MIN_CELL_AREA * yolk_area).then_some(cell)
}

/// `v -> (v - median) / (1.4826 MAD)` over the masked values.
fn robust_z(v: &[f32], mask: &[bool]) -> impl Fn(f32) -> f32 {
    let med = percentile(v, mask, 0.5);
    let dev: Vec<f32> = v.iter().map(|&x| (x - med).abs()).collect();
    let mad = (1.4826 * percentile(&dev, mask, 0.5)).max(1e-6);
    move |x| (x - med) / mad
}

/// The ellipse of the centroid and second moments of the ones in `mask`, in frame coordinates.
fn moments(mask: &[u8], w: usize, to_frame: impl Fn((f64, f64)) -> (f64, f64)) -> Option<Ellipse> {
    let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &m) in mask.iter().enumerate() {
        if m == 1 {
            let p = to_frame(((i % w) as f64, (i / w) as f64));
            n += 1.0;
            sx += p.0;
            sy += p.1;
            sxx += p.0 * p.0;
            sxy += p.0 * p.1;
            syy += p.1 * p.1;
        }
    }
    if n < 3.0 {
        return None;
    }
    let (cx, cy) = (sx / n, sy / n);
    let (vxx, vxy, vyy) = (sxx / n - cx * cx, sxy / n - cx * cy, syy / n - cy * cy);
    let mean = 0.5 * (vxx + vyy);
    let dev = (0.25 * (vxx - vyy).powi(2) + vxy * vxy).sqrt();
    let (l1, l2) = (mean + dev, (mean - dev).max(0.0));
    // A uniform ellipse of semi-axes a, b has variances a^2/4, b^2/4: full axes 4 sqrt(var).
    Some(Ellipse {
        center: (cx, cy),
        axes: (4.0 * l1.sqrt(), 4.0 * l2.sqrt()),
        angle_deg: (0.5 * (2.0 * vxy).atan2(vxx - vyy))
            .to_degrees()
            .rem_euclid(180.0),
    })
}

/// The best-supported yolk-sized outline wholly inside `chorion`, in frame coordinates.
fn find_yolk(
    roi: &ImageView,
    origin: (usize, usize),
    chorion: &Ellipse,
    cfg: &DetectConfig,
    s: &mut InnerScratch,
) -> Option<Ellipse> {
    let minor = chorion.axes.1;
    let rings_cfg = DetectConfig {
        um_per_px: 1.0,
        diameter_um: (YOLK_SIZE.0 * minor, YOLK_SIZE.1 * minor),
        // Cells can hide part of the yolk's outline.
        min_support: 0.5,
        ..cfg.clone()
    };
    let rings = s.rings.get_or_insert_with(Box::default);
    let found = rings.outlines(roi, &rings_cfg, false).ok()?;
    let inner_chorion = Ellipse {
        axes: (chorion.axes.0 * 0.97, chorion.axes.1 * 0.97),
        ..*chorion
    }
    .prepared();
    found
        .into_iter()
        .map(|e| Ellipse {
            center: (e.center.0 + origin.0 as f64, e.center.1 + origin.1 as f64),
            axes: e.axes,
            angle_deg: e.angle_deg,
        })
        .find(|e| {
            // Wholly inside: every point of its outline within the chorion's membrane.
            (0..36).all(|k| inner_chorion.contains(e.point_at(k as f64 * std::f64::consts::TAU / 36.0)))
        })
}

/// Local mean (box of `2 radius + 1`) and local mean gradient magnitude of `img`.
fn features(img: &[u8], w: usize, h: usize, radius: usize, mean: &mut Vec<f32>, texture: &mut Vec<f32>) {
    let at = |x: isize, y: isize| {
        img[(y.clamp(0, h as isize - 1) as usize) * w + x.clamp(0, w as isize - 1) as usize] as f32
    };
    let mut grad = vec![0.0f32; w * h];
    for y in 0..h as isize {
        for x in 0..w as isize {
            let gx = at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1)
                - at(x - 1, y - 1)
                - 2.0 * at(x - 1, y)
                - at(x - 1, y + 1);
            let gy = at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1)
                - at(x - 1, y - 1)
                - 2.0 * at(x, y - 1)
                - at(x + 1, y - 1);
            grad[y as usize * w + x as usize] = 0.125 * gx.hypot(gy);
        }
    }
    let src: Vec<f32> = img.iter().map(|&v| v as f32).collect();
    box_mean(&src, w, h, radius, mean);
    box_mean(&grad, w, h, 2 * radius, texture);
}

/// Separable box mean of radius `r`, border replicated.
fn box_mean(src: &[f32], w: usize, h: usize, r: usize, out: &mut Vec<f32>) {
    let mut tmp = vec![0.0f32; w * h];
    let n = (2 * r + 1) as f32;
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let mut s = 0.0;
            for d in 0..=2 * r {
                s += row[(x + d).saturating_sub(r).min(w - 1)];
            }
            tmp[y * w + x] = s / n;
        }
    }
    out.clear();
    out.resize(w * h, 0.0);
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for d in 0..=2 * r {
                s += tmp[(y + d).saturating_sub(r).min(h - 1) * w + x];
            }
            out[y * w + x] = s / n;
        }
    }
}

/// The `q` quantile of `v` over the pixels where `mask` is set.
fn percentile(v: &[f32], mask: &[bool], q: f64) -> f32 {
    let mut vals: Vec<f32> = v.iter().zip(mask).filter(|(_, &m)| m).map(|(&x, _)| x).collect();
    if vals.is_empty() {
        return 0.0;
    }
    let k = ((vals.len() - 1) as f64 * q).round() as usize;
    let (_, kth, _) = vals.select_nth_unstable_by(k, f32::total_cmp);
    *kth
}

/// Keeps only the largest 8-connected region of ones in `mask`; false when there is none.
fn largest_region(mask: &mut [u8], w: usize, h: usize, stack: &mut Vec<u32>) -> bool {
    // Label regions 2, 3, ... in place; remember the largest.
    let (mut label, mut best, mut best_size) = (2u8, 0u8, 0usize);
    let mut sizes: Vec<(u8, usize)> = Vec::new();
    for start in 0..w * h {
        if mask[start] != 1 {
            continue;
        }
        let size = flood(mask, w, h, start, 1, label, stack);
        sizes.push((label, size));
        if size > best_size {
            (best, best_size) = (label, size);
        }
        label = if label == 254 { 2 } else { label + 1 };
    }
    if best_size == 0 {
        return false;
    }
    for m in mask.iter_mut() {
        *m = u8::from(*m == best);
    }
    true
}

/// Fills 8-connected `from` pixels reachable from `start` with `to`; returns how many.
fn flood(mask: &mut [u8], w: usize, h: usize, start: usize, from: u8, to: u8, stack: &mut Vec<u32>) -> usize {
    stack.clear();
    stack.push(start as u32);
    mask[start] = to;
    let mut n = 0;
    while let Some(i) = stack.pop() {
        n += 1;
        let (x, y) = ((i as usize) % w, (i as usize) / w);
        for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
            for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                let j = ny * w + nx;
                if mask[j] == from {
                    mask[j] = to;
                    stack.push(j as u32);
                }
            }
        }
    }
    n
}

/// Sets to 1 every 0 pixel not connected to the border (the region's holes).
fn fill_holes(mask: &mut [u8], w: usize, h: usize, stack: &mut Vec<u32>) {
    for i in 0..w * h {
        let (x, y) = (i % w, i / w);
        if (x == 0 || y == 0 || x == w - 1 || y == h - 1) && mask[i] == 0 {
            flood(mask, w, h, i, 0, 2, stack);
        }
    }
    for m in mask.iter_mut() {
        *m = u8::from(*m != 2);
    }
}
