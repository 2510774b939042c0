//! The paper's loop (its Figure 8), at full resolution: block size upward,
//! `param1` over its set, each pair thresholding the whole frame, tracing
//! the dark objects' outer borders and fitting an ellipse to each; the loop
//! stops at the first pair for which a fitted major axis `L` is in range.
//! Each ellipse found is then refitted by the rule of
//! [`super::reproduces_pair`] at the same pair (both borders of the ring),
//! so that the reported pair gives the reported ellipse by a rule anyone can
//! apply with OpenCV.
//!
//! Its cost grows with the block size it stops at, as in the paper: every
//! smaller block was tried first. Touching embryos, whose rings merge into
//! one border, are not separated (the fast default does that).

use super::{pairs, refine, DetectConfig, Detector, Embryo};
use crate::ellipse::fit_ellipse;
use crate::{ImageView, VisionError};

/// How the paper's loop ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRun {
    /// Pairs tried, the successful one included.
    pub iterations: usize,
    /// The pair the loop stopped at, when it found an ellipse in range.
    pub pair: Option<(usize, f64)>,
}

impl Detector {
    /// Runs the paper's loop on `view` and reports the embryos of the pair it stops at.
    pub(super) fn paper(
        &mut self,
        view: &ImageView,
        cfg: &DetectConfig,
    ) -> Result<(Vec<Embryo>, PaperRun), VisionError> {
        cfg.validate()?;
        let (w, h) = (view.width(), view.height());
        let d_min = cfg.diameter_um.0 / cfg.um_per_px;
        let d_max = cfg.diameter_um.1 / cfg.um_per_px;
        let mut blocks = cfg.blocks.clone();
        blocks.sort_unstable();
        blocks.dedup();
        self.binary.resize(w * h, 0);
        let mut iterations = 0;
        for &block in &blocks {
            for &param1 in &cfg.param1s {
                iterations += 1;
                self.thresholder
                    .apply_into(view, block, param1, &mut self.binary)?;
                self.contours.clear();
                // Borders too small to hold an embryo are specks; the loop never fits them.
                let min_extent = (0.5 * d_min) as usize;
                let max_extent = (1.5 * d_max) as usize + 2;
                self.tracer
                    .trace_into(&self.binary, w, h, 0, min_extent, max_extent, &mut self.contours)?;
                let mut found: Vec<Embryo> = Vec::new();
                for c in &self.contours {
                    self.pts.clear();
                    self.pts
                        .extend(c.points.iter().map(|&(x, y)| (x as f64, y as f64)));
                    let Ok(contour_fit) = fit_ellipse(&self.pts) else {
                        continue;
                    };
                    // The ellipse this pair gives by the published rule (both borders of the
                    // ring in a band round the contour's fit), so that anyone can check it.
                    let mut e = contour_fit;
                    for _ in 0..2 {
                        match pairs::fit_pair(view, &e, block, param1, &mut self.pairs)? {
                            Some(f) => e = f,
                            None => break,
                        }
                    }
                    let (x0, y0, x1, y1) = e.bounds();
                    let in_range = e.axes.0 >= d_min && e.axes.0 <= d_max && e.axes.1 >= 0.7 * e.axes.0;
                    let inside = x0 >= -1.0 && y0 >= -1.0 && x1 <= w as f64 && y1 <= h as f64;
                    if !in_range || !inside || found.iter().any(|f| super::overlaps(&f.ellipse(), &e)) {
                        continue;
                    }
                    let pe = e.prepared();
                    let near = self.pts.iter().filter(|&&q| pe.distance(q).abs() <= 2.0).count();
                    let o = refine::opacity(view, &e);
                    found.push(Embryo {
                        center: e.center,
                        axes: e.axes,
                        angle_deg: e.angle_deg,
                        block,
                        param1,
                        confidence: near as f64 / self.pts.len().max(1) as f64,
                        dead: o.darkness < cfg.dead_darkness && o.clear < 0.2 && o.low < 0.35,
                        yolk: None,
                        cell: None,
                        reproduces: false,
                    });
                }
                if !found.is_empty() {
                    found.sort_by(|a, b| {
                        b.confidence
                            .total_cmp(&a.confidence)
                            .then(a.center.1.total_cmp(&b.center.1))
                            .then(a.center.0.total_cmp(&b.center.0))
                    });
                    return Ok((
                        found,
                        PaperRun {
                            iterations,
                            pair: Some((block, param1)),
                        },
                    ));
                }
            }
        }
        Ok((
            Vec::new(),
            PaperRun {
                iterations,
                pair: None,
            },
        ))
    }
}
