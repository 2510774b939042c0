//! The pipette's shaft direction in the image, measured from two frames: the
//! configured angle is the operator's estimate, and a few degrees of error
//! put the glass a millimetre up the shaft a hundred micrometres off to the
//! side of where a clearance model would place it.

use crate::ImageView;

/// How the measured direction is looked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaftSearch {
    /// The expected direction from the tip back up the shaft, degrees from
    /// +x towards +y.
    pub guess_deg: f64,
    /// The largest departure from the guess accepted, degrees.
    pub max_dev_deg: f64,
    /// Where along the shaft (px from the tip) the profiles are taken.
    pub span_px: (f64, f64),
    /// Half-width of each profile at the tip, px (it widens with the
    /// departure allowed).
    pub half_width_px: f64,
}

impl Default for ShaftSearch {
    fn default() -> Self {
        Self {
            guess_deg: 0.0,
            max_dev_deg: 15.0,
            span_px: (40.0, 500.0),
            half_width_px: 40.0,
        }
    }
}

/// Profiles across the shaft fewer than this give no answer.
const MIN_PROFILES: usize = 8;

/// A profile counts when its largest difference exceeds this many times its
/// median (the noise's floor) ...
const MIN_CONTRAST: f64 = 6.0;
/// ... plus this many grey levels.
const MIN_STEP: f64 = 6.0;

/// Passes over the profiles: the first takes the centre of all that
/// changed, each later one the midpoint of the two copies' own centres,
/// split at the line the pass before fitted.
const PASSES: usize = 2;

/// Centres further than this (px, the median) from their line are no shaft.
const MAX_MEDIAN_RESIDUAL_PX: f64 = 3.0;

/// The direction (degrees from +x towards +y) from the tip back up the
/// pipette's shaft, within `search.max_dev_deg` of `search.guess_deg`,
/// from two frames `a` and `b` of the same scene with the pipette moved
/// between them, its tip at `tip_a` and `tip_b` (px; best moved across the
/// shaft, tens of pixels). `None` when the shaft cannot be followed (too
/// little of it in the frames, or no consistent line).
///
/// The difference of the frames keeps the pipette's two copies and drops
/// everything that did not move (embryos, uneven light). The copies are
/// symmetric about the line halfway between them, which runs along the
/// shaft: across the guessed line through the tips' midpoint, every 8 px
/// along it, a profile of the absolute difference above its median is
/// kept where the copies stand out of the noise. The centre of each
/// profile (in later passes, the midpoint of each copy's own centre, so
/// that a copy over an embryo pulls no more than the other) is fitted by a
/// line, refitted on the centres near it until it settles
/// (`trimmed_line`); it must hold half the centres.
pub fn shaft_direction(
    a: &ImageView<'_>,
    b: &ImageView<'_>,
    (tip_a, tip_b): ((f64, f64), (f64, f64)),
    search: &ShaftSearch,
) -> Option<f64> {
    if (a.width(), a.height()) != (b.width(), b.height()) {
        return None;
    }
    let g = search.guess_deg.to_radians();
    let (u, n) = ((g.cos(), g.sin()), (-g.sin(), g.cos()));
    let (w, h) = (a.width() as f64, a.height() as f64);
    let slope = search.max_dev_deg.to_radians().tan();
    let mid = (0.5 * (tip_a.0 + tip_b.0), 0.5 * (tip_a.1 + tip_b.1));
    let apart = 0.5 * (tip_a.0 - tip_b.0).hypot(tip_a.1 - tip_b.1);
    let inside = |p: (f64, f64)| p.0 >= 0.0 && p.1 >= 0.0 && p.0 <= w - 1.0 && p.1 <= h - 1.0;
    let diff = |p: (f64, f64)| {
        let (x, y) = (p.0.round() as usize, p.1.round() as usize);
        Some((f64::from(a.get(x, y)?) - f64::from(b.get(x, y)?)).abs())
    };
    // The profiles where the pipette's copies stand out of the noise's floor.
    let mut profiles: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    let mut d = search.span_px.0;
    while d <= search.span_px.1 {
        let half = search.half_width_px + apart + d * slope;
        let k_max = half.ceil() as i64;
        let at = (mid.0 + d * u.0, mid.1 + d * u.1);
        let profile: Option<Vec<(f64, f64)>> = (-k_max..=k_max)
            .map(|k| {
                let p = (at.0 + k as f64 * n.0, at.1 + k as f64 * n.1);
                inside(p).then(|| diff(p)).flatten().map(|v| (k as f64, v))
            })
            .collect();
        if let Some(mut profile) = profile {
            let mut v: Vec<f64> = profile.iter().map(|p| p.1).collect();
            v.sort_by(f64::total_cmp);
            let (floor, top) = (v[v.len() / 2], v[v.len() - 1]);
            if top > MIN_CONTRAST * floor + MIN_STEP {
                for p in &mut profile {
                    p.1 = (p.1 - floor).max(0.0);
                }
                profiles.push((d, profile));
            }
        }
        d += 8.0;
    }
    let centroid = |pts: &mut dyn Iterator<Item = &(f64, f64)>| -> Option<f64> {
        let (sw, swk) = pts.fold((0.0, 0.0), |s, &(k, v)| (s.0 + v, s.1 + v * k));
        (sw > 0.0).then(|| swk / sw)
    };
    // First the centre of all that changed; then, split at that line, the
    // midpoint of each copy's own centre, so that a copy over an embryo
    // (less contrast) pulls no more than the other.
    let mut line: Option<(f64, f64)> = None;
    for _ in 0..PASSES {
        let centres: Vec<(f64, f64)> = profiles
            .iter()
            .filter_map(|(d, prof)| {
                let c = match line {
                    None => centroid(&mut prof.iter())?,
                    Some((c, b)) => {
                        let split = c + b * d;
                        let lo = centroid(&mut prof.iter().filter(|p| p.0 < split))?;
                        let hi = centroid(&mut prof.iter().filter(|p| p.0 >= split))?;
                        0.5 * (lo + hi)
                    }
                };
                Some((*d, c))
            })
            .collect();
        line = Some(trimmed_line(&centres)?);
    }
    let (_, b) = line?;
    let dev = b.atan().to_degrees();
    (dev.abs() <= search.max_dev_deg).then_some(search.guess_deg + dev)
}

/// The least-squares line `offset = c + b * distance` through `pts`.
fn fit_line(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let m = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
    let (mx, my) = (sx / m, sy / m);
    let (sxx, sxy) = pts.iter().fold((0.0, 0.0), |s, p| {
        (s.0 + (p.0 - mx).powi(2), s.1 + (p.0 - mx) * (p.1 - my))
    });
    (sxx > 0.0).then(|| (my - sxy / sxx * mx, sxy / sxx))
}

/// The line through `centres` (distance, offset), refitted on the centres
/// near it (within 2.5 median residuals, at least 1.5 px) until it
/// settles; `None` when fewer than [`MIN_PROFILES`] or under half the
/// centres stay near it, or they scatter by more than
/// [`MAX_MEDIAN_RESIDUAL_PX`] (what lies under one copy of the pipette
/// and not the other pulls some centres off).
fn trimmed_line(centres: &[(f64, f64)]) -> Option<(f64, f64)> {
    if centres.len() < MIN_PROFILES {
        return None;
    }
    let mut kept = centres.to_vec();
    for _ in 0..6 {
        let (c, b) = fit_line(&kept)?;
        let mut res: Vec<f64> = kept.iter().map(|p| (p.1 - c - b * p.0).abs()).collect();
        res.sort_by(f64::total_cmp);
        let cut = (2.5 * res[res.len() / 2]).max(1.5);
        kept = centres
            .iter()
            .copied()
            .filter(|p| (p.1 - c - b * p.0).abs() <= cut)
            .collect();
        if kept.len() < MIN_PROFILES {
            return None;
        }
    }
    let (c, b) = fit_line(&kept)?;
    let mut res: Vec<f64> = kept.iter().map(|p| (p.1 - c - b * p.0).abs()).collect();
    res.sort_by(f64::total_cmp);
    let ok = res[res.len() / 2] <= MAX_MEDIAN_RESIDUAL_PX && kept.len() * 2 >= centres.len();
    ok.then_some((c, b))
}
