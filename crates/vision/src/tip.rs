//! The pipette tip by template matching: a template with the tip's offset
//! inside it, found anywhere in a frame or tracked in a window around its
//! last position, with subpixel refinement and a warning when two places
//! match about equally well.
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
//! **Search.** The answer is the global maximum of the score over every
//! position (of the frame, or of the tracking window), exactly: the same
//! position OpenCV's `matchTemplate` + `minMaxLoc` report. It is found
//! without scoring every position: each position's score is bounded from
//! above by block sums of the frame (Cauchy-Schwarz on a partition of the
//! template), and only positions whose bound reaches the best score found so
//! far are scored (see the private `zncc` module). A coarse-to-fine pyramid
//! would be faster still but can drop the true peak when the pipette's shaft
//! is self-similar or the tip lies over dark yolk; an exact search cannot.
//!
//! **Ambiguity.** When another position whose template does not overlap the
//! best one (at least a template width or height away) scores within
//! [`TipFinder::margin`] of the best, the match carries that [`Rival`] and
//! [`TipMatch::is_ambiguous`] is true: two places look like the tip and the
//! caller should not act on either.

use crate::zncc::{self, Plan, Scratch};
use crate::{ImageView, VisionError};

/// Default ambiguity margin: a rival within this much of the best score makes the match
/// ambiguous (the scores of one tip in consecutive frames of a still scene differ by less
/// than 0.01).
pub const DEFAULT_MARGIN: f64 = 0.03;

/// Longest template side accepted: keeps every exact sum of the search within 64 bits.
pub const MAX_TEMPLATE_SIDE: usize = 2048;

/// The pipette template: an owned copy, prepared for the search, and where the tip is inside it.
#[derive(Debug, Clone)]
pub struct TipTemplate {
    plan: Plan,
    tip_offset: (usize, usize),
}

impl TipTemplate {
    /// A template from a view (copied) with the tip at column `L`, row `H` inside it.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when the template is empty or larger than
    /// [`MAX_TEMPLATE_SIDE`] on a side, the offset lies outside it, or the template is flat
    /// (no contrast to match).
    pub fn new(templ: &ImageView, tip_offset: (usize, usize)) -> Result<Self, VisionError> {
        let (w, h) = (templ.width(), templ.height());
        if templ.is_empty() {
            return Err(VisionError::InvalidParameter {
                what: "the tip template has no pixels".into(),
            });
        }
        if w > MAX_TEMPLATE_SIDE || h > MAX_TEMPLATE_SIDE {
            return Err(VisionError::InvalidParameter {
                what: format!("the tip template is {w}x{h}: at most {MAX_TEMPLATE_SIDE} px a side"),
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
        let plan = Plan::new(templ);
        if plan.spread == 0 {
            return Err(VisionError::InvalidParameter {
                what: "the tip template is flat: it has no contrast to match".into(),
            });
        }
        Ok(Self { plan, tip_offset })
    }

    /// Template width in pixels.
    pub fn width(&self) -> usize {
        self.plan.tw
    }

    /// Template height in pixels.
    pub fn height(&self) -> usize {
        self.plan.th
    }

    /// The tip's position `(L, H)` inside the template: column, row.
    pub fn tip_offset(&self) -> (usize, usize) {
        self.tip_offset
    }

    /// The template's pixels, packed.
    pub fn view(&self) -> ImageView<'_> {
        self.plan.view()
    }
}

/// A second place that matches the template within the margin of the best.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rival {
    /// Where its tip would be, in frame pixels (integer position).
    pub tip: (f64, f64),
    /// Its zero-mean NCC score.
    pub score: f64,
}

/// Where the tip was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipMatch {
    /// The tip in frame pixels (subpixel): `top_left + (L, H)`.
    pub tip: (f64, f64),
    /// The template's top-left corner in frame pixels (subpixel).
    pub top_left: (f64, f64),
    /// The integer position (template top-left) of the maximum, as OpenCV's `minMaxLoc`
    /// reports it.
    pub peak: (usize, usize),
    /// Zero-mean NCC at the peak, in `[-1, 1]` (see the module docs).
    pub score: f64,
    /// The best match at least a template away, when it scores within the finder's margin.
    pub rival: Option<Rival>,
}

impl TipMatch {
    /// True when a [`Rival`] matches about as well: the tip is not known.
    pub fn is_ambiguous(&self) -> bool {
        self.rival.is_some()
    }
}

/// Finds and tracks the tip; keeps its buffers from frame to frame.
#[derive(Debug, Clone)]
pub struct TipFinder {
    template: TipTemplate,
    scratch: Scratch,
    margin: f64,
}

impl TipFinder {
    /// A finder for `template`, with the [`DEFAULT_MARGIN`].
    pub fn new(template: TipTemplate) -> Self {
        Self {
            template,
            scratch: Scratch::default(),
            margin: DEFAULT_MARGIN,
        }
    }

    /// The template searched for.
    pub fn template(&self) -> &TipTemplate {
        &self.template
    }

    /// How many positions the last search scored exactly; the rest were ruled out by
    /// their bounds (a measure of the pruning, for benchmarks and tests).
    pub fn positions_scored(&self) -> usize {
        self.scratch.scored_count()
    }

    /// The ambiguity margin (see the module docs).
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// Sets the ambiguity margin: 0 reports a rival only on an exact tie.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] unless `0 <= margin <= 2`.
    pub fn set_margin(&mut self, margin: f64) -> Result<(), VisionError> {
        if !(0.0..=2.0).contains(&margin) {
            return Err(VisionError::InvalidParameter {
                what: format!("ambiguity margin {margin}: must be within 0..2"),
            });
        }
        self.margin = margin;
        Ok(())
    }

    /// The best match of the template anywhere in `frame` (the global maximum of the score),
    /// or `None` when it scores below `min_score`.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when the frame is smaller than the template or
    /// `min_score` is not a number.
    pub fn find(&mut self, frame: &ImageView, min_score: f64) -> Result<Option<TipMatch>, VisionError> {
        let (nx, ny) = self.positions_in(frame)?;
        check_min_score(min_score)?;
        Ok(self.search(frame, (0, 0, nx, ny), min_score))
    }

    /// The best match with the tip within `radius_px` (per axis) of `last_tip`, or `None` when it
    /// scores below `min_score` or the window lies wholly outside the frame. The maximum and
    /// the rival are exact within the window.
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
        Ok(self.search(frame, (x, y, wx, wy), min_score))
    }

    /// Number of template positions in each direction, or an error when the frame is too small.
    fn positions_in(&self, frame: &ImageView) -> Result<(usize, usize), VisionError> {
        crate::ncc::match_map_size(frame, &self.template.view())
    }

    /// The exact search over the positions `(x, y, nx, ny)` of `frame`, which fit the frame.
    fn search(
        &mut self,
        frame: &ImageView,
        pos: (usize, usize, usize, usize),
        min_score: f64,
    ) -> Option<TipMatch> {
        let (px, py, nx, ny) = pos;
        let plan = &self.template.plan;
        let region = frame.clipped(crate::Rect::new(px, py, nx + plan.tw - 1, ny + plan.th - 1));
        let floor = min_score - self.margin;
        let found = zncc::search(plan, &region, self.margin, floor, &mut self.scratch)?;
        let best = found.best;
        if best.score < min_score {
            return None;
        }
        let (dx, dy) = self.subpixel(&region, (nx, ny), best);
        let (lx, ly) = self.template.tip_offset;
        let top_left = ((px + best.x) as f64 + dx, (py + best.y) as f64 + dy);
        let rival = found.rival.map(|r| Rival {
            tip: ((px + r.x + lx) as f64, (py + r.y + ly) as f64),
            score: r.score,
        });
        Some(TipMatch {
            tip: (top_left.0 + lx as f64, top_left.1 + ly as f64),
            top_left,
            peak: (px + best.x, py + best.y),
            score: best.score,
            rival,
        })
    }

    /// The peak's subpixel offset from `best` (positions of the region, `n` per axis).
    ///
    /// The quadric `a + b u + c v + d u^2 + e u v + f v^2` through the 3x3 scores around the
    /// peak (finite differences), whose maximum follows a tilted ridge: a tapered pipette's
    /// score ridges along its axis, where separate x and y parabolas are biased by up to a
    /// pixel. At the border of the positions, or where the quadric has no maximum within a
    /// pixel, one parabola per axis through the neighbours that exist.
    fn subpixel(&self, region: &ImageView, n: (usize, usize), best: zncc::Peak) -> (f64, f64) {
        let plan = &self.template.plan;
        let at = |x: usize, y: usize| zncc::exact_score(plan, region, x, y);
        let s0 = best.score;
        let inside = best.x > 0 && best.y > 0 && best.x + 1 < n.0 && best.y + 1 < n.1;
        if inside {
            let q = |du: i64, dv: i64| at((best.x as i64 + du) as usize, (best.y as i64 + dv) as usize);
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
        let left = (best.x > 0).then(|| at(best.x - 1, best.y));
        let right = (best.x + 1 < n.0).then(|| at(best.x + 1, best.y));
        let up = (best.y > 0).then(|| at(best.x, best.y - 1));
        let down = (best.y + 1 < n.1).then(|| at(best.x, best.y + 1));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::Rng;

    /// A bright, slightly uneven, noisy field with a dark tapered pipette coming in from the
    /// right, its tip at `tip`; `gain` scales the whole picture (a change of illumination).
    fn frame(w: usize, h: usize, tip: Option<(f64, f64)>, seed: u64, gain: f64) -> Vec<u8> {
        let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
        let (dir_x, dir_y) = (10f64.to_radians().cos(), -(10f64.to_radians().sin()));
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f64, y as f64);
                let mut v = 170.0 + 30.0 * fx / w as f64 - 15.0 * fy / h as f64 + 4.0 * (rng.unit() - 0.5);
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

    /// `frame` with a second, identical pipette whose tip is at `other`.
    fn two_tips(a: (f64, f64), b: (f64, f64), seed: u64) -> Vec<u8> {
        let fa = frame(W, H, Some(a), seed, 1.0);
        let fb = frame(W, H, Some(b), seed, 1.0);
        fa.iter().zip(&fb).map(|(&p, &q)| p.min(q)).collect()
    }

    #[test]
    fn two_equally_good_tips_are_ambiguous_and_one_is_not() {
        let mut f = finder();
        let (a, b) = ((80.0, 70.0), (230.0, 170.0));
        let data = two_tips(a, b, 21);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let m = f.find(&view, 0.5).expect("valid").expect("found");
        assert!(m.is_ambiguous(), "{m:?}");
        let rival = m.rival.expect("a rival");
        let (found, other) = if dist(m.tip, a) < dist(m.tip, b) {
            (a, b)
        } else {
            (b, a)
        };
        assert!(dist(m.tip, found) < 1.0, "{m:?}");
        assert!(dist(rival.tip, other) < 1.5, "{rival:?}");
        assert!((rival.score - m.score).abs() <= f.margin());
        // With no margin only an exact tie is ambiguous.
        f.set_margin(0.0).expect("valid");
        let strict = f.find(&view, 0.5).expect("valid").expect("found");
        assert!(strict.rival.is_none_or(|r| r.score == strict.score), "{strict:?}");
        assert!(f.set_margin(-0.1).is_err() && f.set_margin(f64::NAN).is_err());
        // One tip alone is not ambiguous, and the exact search scored a small part of the frame.
        let mut f = finder();
        let one = frame(W, H, Some(a), 22, 1.0);
        let view = ImageView::packed(&one, W, H).expect("fits");
        let m = f.find(&view, 0.5).expect("valid").expect("found");
        assert!(!m.is_ambiguous(), "{m:?}");
        let positions = (W - 47) * (H - 31);
        assert!(
            f.positions_scored() * 10 < positions,
            "{} of {positions}",
            f.positions_scored()
        );
        // Tracking near one of two tips: the other is outside the window, so no rival.
        let data = two_tips(a, b, 23);
        let view = ImageView::packed(&data, W, H).expect("fits");
        let t = f
            .track(&view, (a.0 + 3.0, a.1 - 2.0), 12, 0.5)
            .expect("valid")
            .expect("tracked");
        assert!(dist(t.tip, a) < 1.0 && !t.is_ambiguous(), "{t:?}");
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
