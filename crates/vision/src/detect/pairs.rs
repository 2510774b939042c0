//! Whether a (block, param1) pair reproduces an ellipse at full resolution,
//! by a rule a user can follow with OpenCV (see [`reproduces_pair`]).

use crate::ellipse::{fit_ellipse, Ellipse};
use crate::threshold::{check_block, Thresholder};
use crate::{ImageView, VisionError};

/// Angular sectors the supporting points must spread over.
const SECTORS: usize = 36;
/// Least fraction of the sectors that must hold a supporting point.
pub const MIN_COVER: f64 = 0.6;
/// The share of the centre and axes tolerances this code allows itself (see the end of
/// [`reproduces_pair`]).
const SAFETY: f64 = 0.8;

/// A dark object counts when its bounding box is at least this fraction of the ellipse's
/// minor axis on its longer side: a ring's fragments or the ring, not noise specks.
pub const MIN_OBJECT: f64 = 0.5;

/// Scratch for [`reproduces_pair`], reused from embryo to embryo.
#[derive(Debug, Default, Clone)]
pub struct PairScratch {
    th: Thresholder,
    binary: Vec<u8>,
    labels: Vec<u32>,
    stack: Vec<u32>,
    large: Vec<bool>,
    pts: Vec<(f64, f64)>,
}

/// The half-width of the band around an ellipse in which border pixels count, px.
pub fn band_px(e: &Ellipse) -> f64 {
    (0.03 * e.axes.1).max(3.0)
}

/// True when thresholding `view` at `(block, param1)` gives `e` back.
///
/// The rule, to follow with OpenCV: `adaptiveThreshold(MEAN_C, THRESH_BINARY, block,
/// param1)` on the full frame; its dark objects (8-connected 0 pixels) whose bounding box
/// spans at least [`MIN_OBJECT`] of the ellipse's minor axis; their border pixels (a 0 pixel
/// with a 255 4-neighbour: the pixels `findContours` traces) within [`band_px`] of the
/// ellipse; `fitEllipseDirect` on those. The pair reproduces the ellipse when the fit's
/// centre is within `max(2 px, 1 %)` of the major axis, both axes within `max(3 px, 2 %)`,
/// and the points fall in at least [`MIN_COVER`] of 36 angular sectors around the centre.
/// This function claims it only within 80 % of those tolerances.
///
/// Only a box around the ellipse is thresholded: half a block beyond the band, so that every
/// pixel looked at is thresholded exactly as in the full frame, and [`MIN_OBJECT`] of the
/// minor axis beyond it, so that an object reaching the box's edge from the band is large in
/// the full frame too.
///
/// # Errors
/// [`VisionError::InvalidParameter`] for a bad block or a NaN `param1`.
pub fn reproduces_pair(
    view: &ImageView,
    e: &Ellipse,
    block: usize,
    param1: f64,
    s: &mut PairScratch,
) -> Result<bool, VisionError> {
    let Some(fit) = fit_pair(view, e, block, param1, s)? else {
        return Ok(false);
    };
    let major = e.axes.0;
    // A fifth inside the published tolerances, so that another decoder's rounding of a JPEG or
    // another fitter's arithmetic does not flip the answer of the OpenCV check.
    let centre_ok =
        (fit.center.0 - e.center.0).hypot(fit.center.1 - e.center.1) <= SAFETY * (0.01 * major).max(2.0);
    let tol = SAFETY * (0.02 * major).max(3.0);
    let axes_ok = (fit.axes.0 - e.axes.0).abs() <= tol && (fit.axes.1 - e.axes.1).abs() <= tol;
    Ok(centre_ok && axes_ok)
}

/// The ellipse the rule of [`reproduces_pair`] fits near `e` at `(block, param1)`: steps 1 to 3,
/// or `None` when the points cover too little of the perimeter or fit no ellipse.
///
/// # Errors
/// As [`reproduces_pair`].
pub fn fit_pair(
    view: &ImageView,
    e: &Ellipse,
    block: usize,
    param1: f64,
    s: &mut PairScratch,
) -> Result<Option<Ellipse>, VisionError> {
    check_block(block)?;
    if param1.is_nan() {
        return Err(VisionError::InvalidParameter {
            what: "param1 is NaN".into(),
        });
    }
    let band = band_px(e);
    let reach = MIN_OBJECT * e.axes.1;
    let margin = band + ((block / 2) as f64 + 2.0).max(reach + 2.0);
    let (x0, y0, x1, y1) = e.bounds();
    let clampx = |v: f64| v.clamp(0.0, view.width() as f64) as usize;
    let clampy = |v: f64| v.clamp(0.0, view.height() as f64) as usize;
    let (rx0, ry0) = (clampx((x0 - margin).floor()), clampy((y0 - margin).floor()));
    let (rx1, ry1) = (clampx((x1 + margin).ceil()), clampy((y1 + margin).ceil()));
    if rx1 <= rx0 + 2 || ry1 <= ry0 + 2 {
        return Ok(None);
    }
    let (w, h) = (rx1 - rx0, ry1 - ry0);
    // Pixels near the box's edge see a replicated border instead of the frame beyond: only
    // those at least half a block inside (or on the frame's own edge) are used.
    let half = block / 2 + 1;
    let trusted = |x: usize, y: usize| {
        (x >= half || rx0 == 0)
            && (y >= half || ry0 == 0)
            && (x + half < w || rx1 == view.width())
            && (y + half < h || ry1 == view.height())
    };
    let roi = view.sub(rx0, ry0, w, h)?;
    s.binary.resize(w * h, 0);
    s.th.apply_into(&roi, block, param1, &mut s.binary)?;
    label_dark_objects(&s.binary, w, h, reach, &mut s.labels, &mut s.stack, &mut s.large);
    let pe = e.prepared();
    s.pts.clear();
    let mut sectors = [false; SECTORS];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if s.binary[i] != 0 || !trusted(x, y) || !s.large[s.labels[i] as usize] {
                continue;
            }
            let p = ((rx0 + x) as f64, (ry0 + y) as f64);
            if pe.distance(p).abs() > band {
                continue;
            }
            // The frame's edge counts as background, as findContours sees it.
            let bright = |dx: isize, dy: isize| {
                let (nx, ny) = (x as isize + dx, y as isize + dy);
                nx < 0
                    || ny < 0
                    || nx >= w as isize
                    || ny >= h as isize
                    || s.binary[ny as usize * w + nx as usize] != 0
            };
            if bright(-1, 0) || bright(1, 0) || bright(0, -1) || bright(0, 1) {
                s.pts.push(p);
                let a = (p.1 - e.center.1)
                    .atan2(p.0 - e.center.0)
                    .rem_euclid(std::f64::consts::TAU);
                sectors[((a / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1)] = true;
            }
        }
    }
    let cover = sectors.iter().filter(|&&c| c).count() as f64 / SECTORS as f64;
    if cover < MIN_COVER {
        return Ok(None);
    }
    Ok(fit_ellipse(&s.pts).ok())
}

/// Labels the 8-connected dark objects of `binary` (labels from 1; 0 for bright pixels) and
/// marks in `large` those whose bounding box spans `reach` pixels or touches the box's edge.
fn label_dark_objects(
    binary: &[u8],
    w: usize,
    h: usize,
    reach: f64,
    labels: &mut Vec<u32>,
    stack: &mut Vec<u32>,
    large: &mut Vec<bool>,
) {
    labels.clear();
    labels.resize(w * h, 0);
    large.clear();
    large.push(false);
    for start in 0..w * h {
        if binary[start] != 0 || labels[start] != 0 {
            continue;
        }
        let label = large.len() as u32;
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        stack.clear();
        stack.push(start as u32);
        labels[start] = label;
        while let Some(i) = stack.pop() {
            let (x, y) = (i as usize % w, i as usize / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    let j = ny * w + nx;
                    if binary[j] == 0 && labels[j] == 0 {
                        labels[j] = label;
                        stack.push(j as u32);
                    }
                }
            }
        }
        let span = (x1 - x0 + 1).max(y1 - y0 + 1) as f64;
        let at_edge = x0 == 0 || y0 == 0 || x1 == w - 1 || y1 == h - 1;
        large.push(span >= reach || at_edge);
    }
}
