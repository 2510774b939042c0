//! The pipette tip by template matching: a template with the tip's offset
//! inside it, found in a whole frame coarse-to-fine, or tracked in a window
//! around its last position, with subpixel refinement.
//!
//! **What the score means.** [`TipMatch::score`] is the zero-mean normalised
//! cross-correlation (OpenCV's `TM_CCOEFF_NORMED`) of the template with the
//! frame at the integer peak, in `[-1, 1]`: 1 is a perfect match up to
//! brightness and contrast, values near 0 mean "nothing like the template".
//! The paper's Eq. 10 (`TM_CCORR_NORMED`, [`crate::match_template_into`]) is
//! near 1 on any bright, blank field, so a threshold on it cannot tell "tip
//! absent" from "tip present"; the zero-mean score can, and its peak is
//! sharper, so the finder searches and scores with it.
//!
//! **Search.** The frame (or the tracking window) is halved up to three times
//! with 2x2 means, as far as the template keeps at least
//! [`MIN_LEVEL_SIDE`] pixels a side. The coarsest level is scored at every
//! position; its [`CANDIDATES`] best separated local maxima are each refined
//! level by level in a small window around twice their position, and the best
//! at full resolution wins. Keeping several candidates guards against the
//! coarse level ranking a near-miss above the true peak.

use crate::ncc::{scores_into, Positions, Score, Scratch, TemplateStats};
use crate::pyramid::downsample_2x_into;
use crate::{ImageView, VisionError};

/// A pyramid level keeps at least this many template pixels along its shorter side.
pub const MIN_LEVEL_SIDE: usize = 8;
/// Deepest pyramid level searched (1/8 resolution).
pub const MAX_LEVEL: usize = 3;
/// Coarse-level local maxima carried down to full resolution.
pub const CANDIDATES: usize = 8;
/// Half-size of the window searched around a candidate at each finer level.
const REFINE_RADIUS: usize = 2;
/// Half-size of the final full-resolution window: a tapered pipette's score ridges along its
/// axis, and the true peak can sit a few pixels from where a coarse candidate lands.
const FINAL_RADIUS: usize = 4;

/// One pyramid level of the template.
#[derive(Debug, Clone)]
struct Level {
    data: Vec<u8>,
    width: usize,
    height: usize,
    stats: TemplateStats,
}

impl Level {
    fn new(data: Vec<u8>, width: usize, height: usize) -> Result<Self, VisionError> {
        let stats = TemplateStats::of(&ImageView::packed(&data, width, height)?);
        Ok(Self {
            data,
            width,
            height,
            stats,
        })
    }

    fn view(&self) -> ImageView<'_> {
        packed(&self.data, self.width, self.height)
    }
}

/// A view of a buffer this module sized to `w * h` itself.
fn packed(data: &[u8], w: usize, h: usize) -> ImageView<'_> {
    #[allow(clippy::expect_used)]
    ImageView::packed(data, w, h).expect("buffer sized w * h") // ok: every caller allocated w * h bytes
}

/// The pipette template: an owned copy, its pyramid, and where the tip is inside it.
#[derive(Debug, Clone)]
pub struct TipTemplate {
    levels: Vec<Level>,
    tip_offset: (usize, usize),
}

impl TipTemplate {
    /// A template from a view (copied) with the tip at column `L`, row `H` inside it.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when the template is empty, the offset lies outside it,
    /// or the template is flat (no contrast to match).
    pub fn new(templ: &ImageView, tip_offset: (usize, usize)) -> Result<Self, VisionError> {
        let (w, h) = (templ.width(), templ.height());
        if templ.is_empty() {
            return Err(VisionError::InvalidParameter {
                what: "the tip template has no pixels".into(),
            });
        }
        if tip_offset.0 >= w || tip_offset.1 >= h {
            return Err(VisionError::InvalidParameter {
                what: format!(
                    "tip offset ({}, {}) is outside the {w}x{h} template",
                    tip_offset.0, tip_offset.1
                ),
            });
        }
        let mut data = Vec::with_capacity(w * h);
        for row in templ.rows() {
            data.extend_from_slice(row);
        }
        let base = Level::new(data, w, h)?;
        if base.stats.spread() == 0 {
            return Err(VisionError::InvalidParameter {
                what: "the tip template is flat: it has no contrast to match".into(),
            });
        }
        let mut levels = vec![base];
        while levels.len() <= MAX_LEVEL {
            let last = &levels[levels.len() - 1];
            if last.width.min(last.height) / 2 < MIN_LEVEL_SIDE {
                break;
            }
            let mut half = Vec::new();
            let (hw, hh) = downsample_2x_into(&last.view(), &mut half);
            let level = Level::new(half, hw, hh)?;
            if level.stats.spread() == 0 {
                break;
            }
            levels.push(level);
        }
        Ok(Self { levels, tip_offset })
    }

    /// Template width in pixels.
    pub fn width(&self) -> usize {
        self.levels[0].width
    }

    /// Template height in pixels.
    pub fn height(&self) -> usize {
        self.levels[0].height
    }

    /// The tip's position `(L, H)` inside the template: column, row.
    pub fn tip_offset(&self) -> (usize, usize) {
        self.tip_offset
    }

    /// The template's pixels, packed.
    pub fn view(&self) -> ImageView<'_> {
        self.levels[0].view()
    }

    /// How many pyramid levels below full resolution the template supports.
    pub fn max_level(&self) -> usize {
        self.levels.len() - 1
    }
}

/// Where the tip was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipMatch {
    /// The tip in frame pixels (subpixel): `top_left + (L, H)`.
    pub tip: (f64, f64),
    /// The template's top-left corner in frame pixels (subpixel).
    pub top_left: (f64, f64),
    /// Zero-mean NCC at the peak, in `[-1, 1]` (see the module docs).
    pub score: f64,
}

/// Finds and tracks the tip; keeps its buffers from frame to frame.
#[derive(Debug, Clone)]
pub struct TipFinder {
    template: TipTemplate,
    /// Pyramid levels 1.. of the searched region (level 0 is the caller's view).
    pyramid: Vec<(Vec<u8>, usize, usize)>,
    scratch: Scratch,
    scores: Vec<f32>,
}

/// A candidate position at some level, with its score.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    x: usize,
    y: usize,
    score: f32,
}

impl TipFinder {
    /// A finder for `template`.
    pub fn new(template: TipTemplate) -> Self {
        Self {
            template,
            pyramid: Vec::new(),
            scratch: Scratch::default(),
            scores: Vec::new(),
        }
    }

    /// The template searched for.
    pub fn template(&self) -> &TipTemplate {
        &self.template
    }

    /// The best match of the template anywhere in `frame`, or `None` when it scores below
    /// `min_score`.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when the frame is smaller than the template or
    /// `min_score` is not a number.
    pub fn find(&mut self, frame: &ImageView, min_score: f64) -> Result<Option<TipMatch>, VisionError> {
        let (nx, ny) = self.positions_in(frame)?;
        check_min_score(min_score)?;
        self.search(frame, Positions { x: 0, y: 0, nx, ny }, min_score)
    }

    /// The best match with the tip within `radius_px` (per axis) of `last_tip`, or `None` when it
    /// scores below `min_score` or the window lies wholly outside the frame.
    ///
    /// # Errors
    /// As [`TipFinder::find`], and when `last_tip` is not finite.
    pub fn track(
        &mut self,
        frame: &ImageView,
        last_tip: (f64, f64),
        radius_px: usize,
        min_score: f64,
    ) -> Result<Option<TipMatch>, VisionError> {
        let (nx, ny) = self.positions_in(frame)?;
        check_min_score(min_score)?;
        if !last_tip.0.is_finite() || !last_tip.1.is_finite() {
            return Err(VisionError::InvalidParameter {
                what: format!(
                    "last tip ({}, {}) is not a finite position",
                    last_tip.0, last_tip.1
                ),
            });
        }
        let (lx, ly) = self.template.tip_offset;
        let r = radius_px as f64;
        let window = |centre: f64, n: usize| -> Option<(usize, usize)> {
            let lo = (centre - r).round().max(0.0);
            let hi = (centre + r).round().min(n as f64 - 1.0);
            (lo <= hi).then_some((lo as usize, (hi - lo) as usize + 1))
        };
        let (Some((x, wx)), Some((y, wy))) = (
            window(last_tip.0 - lx as f64, nx),
            window(last_tip.1 - ly as f64, ny),
        ) else {
            return Ok(None);
        };
        self.search(frame, Positions { x, y, nx: wx, ny: wy }, min_score)
    }

    /// Number of template positions in each direction, or an error when the frame is too small.
    fn positions_in(&self, frame: &ImageView) -> Result<(usize, usize), VisionError> {
        crate::ncc::match_map_size(frame, &self.template.view())
    }

    /// Coarse-to-fine search over the positions `pos` of `frame`.
    fn search(
        &mut self,
        frame: &ImageView,
        pos: Positions,
        min_score: f64,
    ) -> Result<Option<TipMatch>, VisionError> {
        let (tw, th) = (self.template.width(), self.template.height());
        let region = frame.sub(pos.x, pos.y, pos.nx + tw - 1, pos.ny + th - 1)?;
        let levels = self.levels_for(pos);
        self.build_pyramid(&region, levels);

        // Every position of the coarsest level.
        let mut cands = {
            let (img, tl) = self.level(&region, levels);
            let all = Positions {
                x: 0,
                y: 0,
                nx: img.width() - tl.width + 1,
                ny: img.height() - tl.height + 1,
            };
            self.score_window(&region, levels, all);
            local_maxima(&self.scores, all.nx, all.ny, CANDIDATES)
        };
        // Each candidate refined level by level.
        for level in (0..levels).rev() {
            let mut next: Vec<Candidate> = Vec::with_capacity(cands.len());
            let radius = if level == 0 { FINAL_RADIUS } else { REFINE_RADIUS };
            for c in &cands {
                let best = self.best_near(&region, level, 2 * c.x, 2 * c.y, radius);
                if !next.iter().any(|n| n.x == best.x && n.y == best.y) {
                    next.push(best);
                }
            }
            cands = next;
        }
        // Climb to a local maximum at full resolution (a candidate may sit on a window edge).
        let Some(mut best) = cands.into_iter().max_by(|a, b| a.score.total_cmp(&b.score)) else {
            return Ok(None);
        };
        for _ in 0..16 {
            let b = self.best_near(&region, 0, best.x, best.y, 1);
            if b.score <= best.score {
                break;
            }
            best = b;
        }
        if (best.score as f64) < min_score {
            return Ok(None);
        }
        let (dx, dy) = self.subpixel(&region, best);
        let top_left = ((pos.x + best.x) as f64 + dx, (pos.y + best.y) as f64 + dy);
        let (lx, ly) = self.template.tip_offset;
        Ok(Some(TipMatch {
            tip: (top_left.0 + lx as f64, top_left.1 + ly as f64),
            top_left,
            score: best.score as f64,
        }))
    }

    /// The deepest level where both the template and the grid of positions stay usable.
    fn levels_for(&self, pos: Positions) -> usize {
        let mut levels = 0;
        while levels < self.template.max_level() {
            let next = levels + 1;
            if (pos.nx >> next) < 4 || (pos.ny >> next) < 4 {
                break;
            }
            levels = next;
        }
        levels
    }

    fn build_pyramid(&mut self, region: &ImageView, levels: usize) {
        self.pyramid.resize_with(levels, Default::default);
        for l in 0..levels {
            let (done, rest) = self.pyramid.split_at_mut(l);
            let src = match done.last() {
                Some((data, w, h)) => packed(data, *w, *h),
                None => *region,
            };
            let (buf, w, h) = &mut rest[0];
            let (nw, nh) = downsample_2x_into(&src, buf);
            (*w, *h) = (nw, nh);
        }
    }

    /// The region at `level` and the template at the same level.
    fn level<'s>(&'s self, region: &ImageView<'s>, level: usize) -> (ImageView<'s>, &'s Level) {
        let img = if level == 0 {
            *region
        } else {
            let (data, w, h) = &self.pyramid[level - 1];
            packed(data, *w, *h)
        };
        (img, &self.template.levels[level])
    }

    /// The best position within `radius` of `(cx, cy)` at `level`.
    fn best_near(
        &mut self,
        region: &ImageView,
        level: usize,
        cx: usize,
        cy: usize,
        radius: usize,
    ) -> Candidate {
        let window = self.window(region, level, cx, cy, radius);
        self.score_window(region, level, window);
        let mut best = Candidate {
            x: window.x,
            y: window.y,
            score: f32::NEG_INFINITY,
        };
        for (i, &s) in self.scores[..window.nx * window.ny].iter().enumerate() {
            if s > best.score {
                best = Candidate {
                    x: window.x + i % window.nx,
                    y: window.y + i / window.nx,
                    score: s,
                };
            }
        }
        best
    }

    /// Positions within `radius` of `(cx, cy)` that keep the template inside `level`.
    fn window(&self, region: &ImageView, level: usize, cx: usize, cy: usize, radius: usize) -> Positions {
        let (img, tl) = self.level(region, level);
        let (nx, ny) = (img.width() - tl.width + 1, img.height() - tl.height + 1);
        let (cx, cy) = (cx.min(nx - 1), cy.min(ny - 1));
        let (x0, y0) = (cx.saturating_sub(radius), cy.saturating_sub(radius));
        let (x1, y1) = ((cx + radius).min(nx - 1), (cy + radius).min(ny - 1));
        Positions {
            x: x0,
            y: y0,
            nx: x1 - x0 + 1,
            ny: y1 - y0 + 1,
        }
    }

    fn score_window(&mut self, region: &ImageView, level: usize, window: Positions) {
        let mut scores = std::mem::take(&mut self.scores);
        scores.resize(window.nx * window.ny, 0.0);
        let mut scratch = std::mem::take(&mut self.scratch);
        {
            let (img, tl) = self.level(region, level);
            scores_into(
                &img,
                &tl.view(),
                &tl.stats,
                window,
                Score::Zncc,
                &mut scratch,
                &mut scores,
            );
        }
        self.scratch = scratch;
        self.scores = scores;
    }

    /// The peak's subpixel offset from `best`, at full resolution.
    ///
    /// The quadric `a + b u + c v + d u^2 + e u v + f v^2` through the 3x3 scores around the
    /// peak (finite differences), whose maximum follows a tilted ridge: a tapered pipette's
    /// score ridges along its axis, where separate x and y parabolas are biased by up to a
    /// pixel. At the border of the positions, or where the quadric has no maximum within a
    /// pixel, one parabola per axis through the neighbours that exist.
    fn subpixel(&mut self, region: &ImageView, best: Candidate) -> (f64, f64) {
        let w = self.window(region, 0, best.x, best.y, 1);
        self.score_window(region, 0, w);
        let at = |x: usize, y: usize| self.scores[(y - w.y) * w.nx + (x - w.x)] as f64;
        let inside = best.x > w.x && best.y > w.y && best.x + 1 < w.x + w.nx && best.y + 1 < w.y + w.ny;
        if inside {
            let q = |du: i64, dv: i64| at((best.x as i64 + du) as usize, (best.y as i64 + dv) as usize);
            let s0 = best.score as f64;
            let (b, c) = ((q(1, 0) - q(-1, 0)) / 2.0, (q(0, 1) - q(0, -1)) / 2.0);
            let (d, f) = (
                (q(1, 0) - 2.0 * s0 + q(-1, 0)) / 2.0,
                (q(0, 1) - 2.0 * s0 + q(0, -1)) / 2.0,
            );
            let e = (q(1, 1) - q(1, -1) - q(-1, 1) + q(-1, -1)) / 4.0;
            let det = 4.0 * d * f - e * e;
            if d < 0.0 && det > 0.0 {
                let dx = (-2.0 * f * b + e * c) / det;
                let dy = (-2.0 * d * c + e * b) / det;
                if dx.abs() <= 1.0 && dy.abs() <= 1.0 {
                    return (dx, dy);
                }
            }
        }
        let s0 = best.score as f64;
        let fit = |lo: Option<f64>, hi: Option<f64>| match (lo, hi) {
            (Some(a), Some(b)) => {
                let curvature = a - 2.0 * s0 + b;
                if curvature < 0.0 {
                    (0.5 * (a - b) / curvature).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            }
            _ => 0.0,
        };
        let left = (best.x > w.x).then(|| at(best.x - 1, best.y));
        let right = (best.x + 1 < w.x + w.nx).then(|| at(best.x + 1, best.y));
        let up = (best.y > w.y).then(|| at(best.x, best.y - 1));
        let down = (best.y + 1 < w.y + w.ny).then(|| at(best.x, best.y + 1));
        (fit(left, right), fit(up, down))
    }
}

fn check_min_score(min_score: f64) -> Result<(), VisionError> {
    if min_score.is_nan() {
        return Err(VisionError::InvalidParameter {
            what: "min_score is not a number".into(),
        });
    }
    Ok(())
}

/// Up to `k` best local maxima of a score map, at least 2 positions apart, best first.
fn local_maxima(map: &[f32], w: usize, h: usize, k: usize) -> Vec<Candidate> {
    let at = |x: usize, y: usize| map[y * w + x];
    let mut peaks = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let s = at(x, y);
            let mut is_peak = true;
            for ny in y.saturating_sub(1)..(y + 2).min(h) {
                for nx in x.saturating_sub(1)..(x + 2).min(w) {
                    if at(nx, ny) > s {
                        is_peak = false;
                    }
                }
            }
            if is_peak {
                peaks.push(Candidate { x, y, score: s });
            }
        }
    }
    peaks.sort_by(|a, b| b.score.total_cmp(&a.score).then((a.y, a.x).cmp(&(b.y, b.x))));
    let mut chosen: Vec<Candidate> = Vec::with_capacity(k);
    for p in peaks {
        if chosen.len() == k {
            break;
        }
        if chosen
            .iter()
            .all(|c| c.x.abs_diff(p.x) > 2 || c.y.abs_diff(p.y) > 2)
        {
            chosen.push(p);
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded xorshift, for test pictures.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// A bright, slightly uneven, noisy field with a dark tapered pipette coming in from the
    /// right, its tip at `tip`; `gain` scales the whole picture (a change of illumination).
    fn frame(w: usize, h: usize, tip: Option<(f64, f64)>, seed: u64, gain: f64) -> Vec<u8> {
        let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
        let (dir_x, dir_y) = (10f64.to_radians().cos(), -(10f64.to_radians().sin()));
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f64, y as f64);
                let mut v = 170.0 + 30.0 * fx / w as f64 - 15.0 * fy / h as f64 + 4.0 * (rng.next() - 0.5);
                if let Some((tx, ty)) = tip {
                    let (dx, dy) = (fx - tx, fy - ty);
                    let along = dx * dir_x + dy * dir_y;
                    let across = (-dx * dir_y + dy * dir_x).abs();
                    let half = 1.5 + along * 0.09;
                    // Coverage falls off over one pixel at the outline, so subpixel moves show.
                    let cover = if along < -0.5 {
                        0.0
                    } else {
                        (half - across + 0.5).clamp(0.0, 1.0) * (along + 0.5).clamp(0.0, 1.0)
                    };
                    let wall = 0.35 + 0.25 * ((half - across - 1.0) / 2.0).clamp(0.0, 1.0);
                    v *= 1.0 - cover * wall;
                }
                out.push((v * gain).round().clamp(0.0, 255.0) as u8);
            }
        }
        out
    }

    const W: usize = 320;
    const H: usize = 240;

    fn finder() -> TipFinder {
        let data = frame(W, H, Some((150.0, 120.0)), 1, 1.0);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let templ = view.sub(150 - 24, 120 - 16, 48, 32).expect("inside");
        TipFinder::new(TipTemplate::new(&templ, (24, 16)).expect("valid"))
    }

    fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
        (a.0 - b.0).hypot(a.1 - b.1)
    }

    #[test]
    fn finds_the_tip_within_a_pixel_anywhere() {
        let mut f = finder();
        assert!(f.template().max_level() >= 1);
        for (i, tip) in [
            (60.3, 40.7),
            (200.5, 180.2),
            (30.0, 120.0),
            (250.8, 220.4),
            (101.25, 66.75),
        ]
        .into_iter()
        .enumerate()
        {
            let data = frame(W, H, Some(tip), 10 + i as u64, 0.8 + 0.1 * i as f64);
            let view = ImageView::packed(&data, W, H).expect("fits");
            let m = f.find(&view, 0.5).expect("valid").expect("tip present");
            assert!(dist(m.tip, tip) < 1.0, "tip {tip:?} found at {:?}", m.tip);
            assert!(m.score > 0.8, "{}", m.score);
            assert!(dist((m.tip.0 - m.top_left.0, m.tip.1 - m.top_left.1), (24.0, 16.0)) < 1e-9);
        }
    }

    #[test]
    fn subpixel_refinement_beats_the_integer_peak() {
        let mut f = finder();
        let mut err_sum = 0.0;
        let tips = [(100.5, 100.5), (140.25, 90.75), (180.75, 150.25), (120.5, 60.0)];
        for (i, &tip) in tips.iter().enumerate() {
            let data = frame(W, H, Some(tip), 40 + i as u64, 1.0);
            let view = ImageView::packed(&data, W, H).expect("fits");
            let m = f.find(&view, 0.5).expect("valid").expect("tip present");
            err_sum += dist(m.tip, tip);
        }
        // Integer positions would be off by about 0.5 px on average here.
        assert!(
            err_sum / (tips.len() as f64) < 0.4,
            "mean error {}",
            err_sum / tips.len() as f64
        );
    }

    /// A 640x480 synth frame of clear medium with the pipette's tip at `tip`.
    fn synth_frame(tip: Option<(f64, f64)>, seed: u64, light: synth::Illumination) -> Vec<u8> {
        let mut scene = synth::Scene {
            width: 640,
            height: 480,
            seed,
            illumination: light,
            ..synth::Scene::default()
        };
        scene.pipette = tip.map(|t| synth::Pipette {
            angle_deg: -3.0,
            ..synth::Pipette::typical(t, scene.um_per_px)
        });
        let mut out = Vec::new();
        synth::render(&scene, 0.0, &mut out);
        out
    }

    #[test]
    fn finds_synth_pipettes_under_other_light() {
        let first = synth_frame(Some((400.0, 200.0)), 1, synth::Illumination::default());
        let view = ImageView::packed(&first, 640, 480).expect("fits");
        let templ = view.sub(400 - 16, 200 - 20, 80, 40).expect("inside");
        let mut f = TipFinder::new(TipTemplate::new(&templ, (16, 20)).expect("valid"));
        let lights = [
            synth::Illumination {
                gradient_ratio: 2.5,
                gradient_angle_deg: 30.0,
                ..Default::default()
            },
            synth::Illumination {
                level: 120.0,
                vignetting: 0.3,
                ..Default::default()
            },
            synth::Illumination {
                gradient_ratio: 3.0,
                gradient_angle_deg: 200.0,
                level: 200.0,
                vignetting: 0.2,
            },
        ];
        let tips = [(250.3, 320.6), (120.75, 90.25), (560.5, 400.5)];
        for (i, (light, tip)) in lights.into_iter().zip(tips).enumerate() {
            let data = synth_frame(Some(tip), 10 + i as u64, light);
            let view = ImageView::packed(&data, 640, 480).expect("fits");
            let m = f.find(&view, 0.8).expect("valid").expect("tip present");
            assert!(dist(m.tip, tip) < 1.0, "{tip:?} found at {:?}", m.tip);
            let t = f
                .track(&view, (tip.0 + 5.0, tip.1 - 3.0), 10, 0.8)
                .expect("valid")
                .expect("tracked");
            assert!(dist(t.tip, tip) < 1.0, "{tip:?} tracked at {:?}", t.tip);
        }
        let empty = synth_frame(None, 30, synth::Illumination::default());
        let view = ImageView::packed(&empty, 640, 480).expect("fits");
        assert_eq!(f.find(&view, 0.5).expect("valid"), None);
    }

    #[test]
    fn no_pipette_means_none() {
        let mut f = finder();
        for seed in 0..3 {
            let data = frame(W, H, None, 100 + seed, 1.0);
            let view = ImageView::packed(&data, W, H).expect("fits");
            assert_eq!(f.find(&view, 0.5).expect("valid"), None);
        }
    }

    #[test]
    fn min_score_is_honoured() {
        let mut f = finder();
        let data = frame(W, H, Some((90.0, 150.0)), 7, 1.0);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let m = f.find(&view, -1.0).expect("valid").expect("found");
        assert!(f.find(&view, m.score + 1e-3).expect("valid").is_none());
        assert_eq!(f.find(&view, m.score - 1e-3).expect("valid"), Some(m));
        assert!(f.find(&view, f64::NAN).is_err());
    }

    #[test]
    fn tracks_a_moving_tip() {
        let mut f = finder();
        let mut last = (60.0, 60.0);
        let first = frame(W, H, Some(last), 3, 1.0);
        let first = ImageView::packed(&first, W, H).expect("fits");
        last = f.find(&first, 0.5).expect("valid").expect("found").tip;
        for step in 1..20 {
            let tip = (60.0 + 7.3 * step as f64, 60.0 + 4.1 * step as f64);
            let data = frame(W, H, Some(tip), 200 + step, 1.0);
            let view = ImageView::packed(&data, W, H).expect("fits");
            let m = f.track(&view, last, 12, 0.5).expect("valid").expect("tracked");
            assert!(
                dist(m.tip, tip) < 1.0,
                "step {step}: {tip:?} tracked at {:?}",
                m.tip
            );
            last = m.tip;
        }
        // A window far from the tip holds nothing like it; one outside the frame holds nothing.
        let data = frame(W, H, Some((250.0, 200.0)), 5, 1.0);
        let view = ImageView::packed(&data, W, H).expect("fits");
        assert_eq!(f.track(&view, (60.0, 60.0), 10, 0.5).expect("valid"), None);
        assert_eq!(f.track(&view, (-500.0, 60.0), 10, 0.0).expect("valid"), None);
        assert!(f.track(&view, (f64::NAN, 1.0), 10, 0.5).is_err());
    }

    #[test]
    fn bad_templates_and_small_frames_are_errors() {
        let data = frame(W, H, Some((150.0, 120.0)), 1, 1.0);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let templ = view.sub(126, 104, 48, 32).expect("inside");
        assert!(TipTemplate::new(&templ, (48, 3)).is_err());
        assert!(TipTemplate::new(&templ, (3, 32)).is_err());
        let flat = [9u8; 100];
        let flat = ImageView::packed(&flat, 10, 10).expect("fits");
        assert!(TipTemplate::new(&flat, (1, 1)).is_err());
        let mut f = finder();
        let small = view.sub(0, 0, 40, 40).expect("inside");
        assert!(matches!(
            f.find(&small, 0.5),
            Err(VisionError::InvalidParameter { .. })
        ));
        assert!(f.track(&small, (10.0, 10.0), 5, 0.5).is_err());
    }

    #[test]
    fn a_frame_the_size_of_the_template_has_one_position() {
        let data = frame(W, H, Some((150.0, 120.0)), 1, 1.0);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let mut f = finder();
        let exact = view.sub(126, 104, 48, 32).expect("inside");
        let m = f.find(&exact, 0.5).expect("valid").expect("found");
        assert_eq!(m.top_left, (0.0, 0.0));
        assert!((m.score - 1.0).abs() < 1e-6);
        let one_more = view.sub(125, 104, 49, 33).expect("inside");
        let m = f.find(&one_more, 0.5).expect("valid").expect("found");
        assert!(dist(m.tip, (25.0, 16.0)) < 0.5, "{m:?}");
    }

    #[test]
    fn same_frame_same_answer() {
        let mut a = finder();
        let mut b = finder();
        let data = frame(W, H, Some((77.7, 88.8)), 9, 1.0);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let first = a.find(&view, 0.0).expect("valid");
        assert_eq!(first, b.find(&view, 0.0).expect("valid"));
        assert_eq!(
            first,
            a.find(&view, 0.0).expect("valid"),
            "scratch reuse changes nothing"
        );
    }
}
