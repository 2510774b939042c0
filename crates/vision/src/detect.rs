//! Embryo detection: the paper's block-size loop of adaptive threshold,
//! contours and ellipse fits, made to find every embryo in view.
//!
//! The frame is first box-averaged so that an embryo is about 70 px across
//! (noise averages out and each threshold costs little); one integral image
//! then serves every block size. For each (block, param1) the dark objects
//! of the binary image are traced, their borders cut into smooth arcs (so
//! that embryos touching each other, a glass edge or the pipette come apart),
//! and arcs lying on a common ellipse are grouped and fitted. An ellipse is
//! a candidate when its size matches the expected diameter, it lies wholly
//! inside the frame (embryos cut by the border are reported apart, below), and
//! dark borders support most of its perimeter (a neighbour's arc does not).
//! Candidates found at several (block, param1) are merged, keeping the best
//! supported; each survivor is refitted at full resolution on the membrane
//! found along its normals, scored, and tested for opacity (dead embryos).
//!
//! Embryos cut by the border are reported apart ([`Detector::partial`]): a
//! circle through the arcs that end at the frame's edge, supported over the
//! in-frame part of its perimeter, and a disc that conservatively holds it.
//! They are obstacles for the pipette, never targets.

mod arcs;
mod inner;
mod pairs;
mod paper;
mod partial;
mod refine;

pub use pairs::{band_px, fit_pair, reproduces_pair, PairScratch, MIN_COVER, MIN_OBJECT};
pub use paper::PaperRun;
pub use partial::PartialEmbryo;

use crate::contour::{Contour, ContourTracer};
use crate::ellipse::Ellipse;
use crate::threshold::{check_block, BoxSums, Thresholder};
use crate::{ImageView, VisionError};

use arcs::{group_arcs, split_into_arcs, Arc, Scale};
use partial::{find_partial, merge_partial, PartialCandidate, PartialScratch};

/// Which loop finds the embryos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectMethod {
    /// Thresholds of a downscaled frame, borders cut into arcs (touching embryos come
    /// apart), every (block, param1) tried, refitted at full resolution; each embryo's pair
    /// is then checked at full resolution ([`reproduces_pair`]).
    #[default]
    Fast,
    /// The paper's Figure 8 at full resolution: the first (block, param1), block upward,
    /// whose thresholded borders fit an ellipse with its major axis in range.
    Paper,
}

impl DetectMethod {
    /// The method called `s` (`fast` or `paper`, any case), or `None`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "fast" => Some(Self::Fast),
            "paper" => Some(Self::Paper),
            _ => None,
        }
    }

    /// The method's name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Fast => "fast",
            Self::Paper => "paper",
        }
    }
}

/// Settings of the detector: optics, expected size and the threshold loop.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectConfig {
    /// Object-space pixel size in micrometres per pixel.
    pub um_per_px: f64,
    /// Expected embryo diameter range (min, max) in micrometres; the major axis must fall in it.
    pub diameter_um: (f64, f64),
    /// Adaptive-threshold block sizes in frame pixels (odd, >= 3), tried in order.
    pub blocks: Vec<usize>,
    /// Threshold offsets `param1` (grey levels), tried for every block.
    pub param1s: Vec<f64>,
    /// Least fraction of the ellipse perimeter that dark borders must cover (0..1).
    pub min_support: f64,
    /// Mean inside / mean outside below which an embryo with a smooth interior is opaque (dead).
    pub dead_darkness: f64,
    /// Which loop to run.
    pub method: DetectMethod,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            um_per_px: 2.0,
            diameter_um: (1000.0, 1400.0),
            blocks: (7..=101).step_by(2).collect(),
            param1s: vec![5.0, 2.0, 9.0],
            min_support: 0.6,
            dead_darkness: 0.55,
            method: DetectMethod::Fast,
        }
    }
}

impl DetectConfig {
    /// Checks every field; the detector calls this first.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] naming the field and the rule.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |what: String| Err(VisionError::InvalidParameter { what });
        if !(self.um_per_px.is_finite() && self.um_per_px > 0.0) {
            return bad(format!("um_per_px {}: must be a positive number", self.um_per_px));
        }
        let (lo, hi) = self.diameter_um;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
            return bad(format!("diameter_um ({lo}, {hi}): must be 0 < min <= max"));
        }
        if self.blocks.is_empty() || self.param1s.is_empty() {
            return bad("blocks and param1s must not be empty".into());
        }
        for &b in &self.blocks {
            check_block(b)?;
        }
        if self.param1s.iter().any(|p| !p.is_finite()) {
            return bad("param1s must be finite".into());
        }
        if !(0.0..=1.0).contains(&self.min_support) {
            return bad(format!("min_support {}: must be within 0..1", self.min_support));
        }
        if !(self.dead_darkness.is_finite() && self.dead_darkness > 0.0) {
            return bad(format!("dead_darkness {}: must be positive", self.dead_darkness));
        }
        Ok(())
    }
}

/// One embryo found in a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Embryo {
    /// Centre (x, y) in frame pixels.
    pub center: (f64, f64),
    /// Full axis lengths (major, minor) of the membrane ellipse, pixels.
    pub axes: (f64, f64),
    /// Angle of the major axis from +x towards +y, degrees in `[0, 180)`.
    pub angle_deg: f64,
    /// The block size (frame pixels, from the config) whose threshold gives this ellipse at
    /// full resolution (see [`Embryo::reproduces`]).
    pub block: usize,
    /// The `param1` paired with `block`.
    pub param1: f64,
    /// 0..1: perimeter support, membrane inliers, fit residual and roundness combined.
    pub confidence: f64,
    /// True when the interior is dark and uniform (an opaque, dead embryo).
    pub dead: bool,
    /// The yolk's outline (the paper's injection site), when found; `None` in a dead embryo.
    pub yolk: Option<Ellipse>,
    /// The cell cap (blastodisc) at the animal pole, as the ellipse of its area's centroid and
    /// second moments, when found.
    pub cell: Option<Ellipse>,
    /// True when OpenCV's `adaptiveThreshold` at (`block`, `param1`) gives this ellipse back by
    /// the rule of [`reproduces_pair`]; false when no configured pair does (the pair is then
    /// the one the fast loop found it with).
    pub reproduces: bool,
}

impl Embryo {
    /// The membrane ellipse.
    pub fn ellipse(&self) -> Ellipse {
        Ellipse {
            center: self.center,
            axes: self.axes,
            angle_deg: self.angle_deg,
        }
    }
}

/// A candidate in downscaled coordinates.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    ellipse: Ellipse,
    support: f64,
    block: usize,
    param1: f64,
}

/// Target embryo diameter in the downscaled frame, px.
const SMALL_DIAMETER: f64 = 60.0;

/// Most distinct downscaled block sizes tried; more add time, not embryos.
const MAX_SMALL_BLOCKS: usize = 6;

/// Samples along an ellipse for the perimeter-support measure.
const SUPPORT_SAMPLES: usize = 90;

/// The detector, owning every scratch buffer so that repeated calls (and
/// the iterations of the block loop) do not allocate once warmed up.
#[derive(Debug, Default)]
pub struct Detector {
    small: Vec<u8>,
    acc: Vec<u32>,
    sums: BoxSums,
    binary: Vec<u8>,
    edges: Vec<u8>,
    tracer: ContourTracer,
    contours: Vec<Contour>,
    arcs: Vec<Arc>,
    groups: Vec<(Ellipse, Vec<usize>)>,
    candidates: Vec<Candidate>,
    pts: Vec<(f64, f64)>,
    inner: inner::InnerScratch,
    thresholder: Thresholder,
    pairs: PairScratch,
    last_paper: Option<PaperRun>,
    /// Whether the loop under way looks for embryos cut by the border (not inside a chorion).
    seek_partial: bool,
    partial_candidates: Vec<PartialCandidate>,
    partial_scratch: PartialScratch,
    partial: Vec<PartialEmbryo>,
}

impl Detector {
    /// A detector with empty scratch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Finds every whole embryo in `view`, most confident first.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when the config is invalid
    /// (see [`DetectConfig::validate`]) or the frame is too large for 32-bit sums.
    pub fn detect(&mut self, view: &ImageView, cfg: &DetectConfig) -> Result<Vec<Embryo>, VisionError> {
        let mut found = match cfg.method {
            DetectMethod::Fast => {
                let mut found = self.outlines(view, cfg, true)?;
                for e in &mut found {
                    self.choose_pair(view, cfg, e)?;
                }
                self.last_paper = None;
                found
            }
            DetectMethod::Paper => {
                self.partial.clear();
                let (mut found, run) = self.paper(view, cfg)?;
                for e in &mut found {
                    e.reproduces = reproduces_pair(view, &e.ellipse(), e.block, e.param1, &mut self.pairs)?;
                }
                self.last_paper = Some(run);
                found
            }
        };
        for e in found.iter_mut().filter(|e| !e.dead) {
            let inside = inner::find_inner(view, &e.ellipse(), cfg, &mut self.inner);
            e.yolk = inside.yolk;
            e.cell = inside.cell;
        }
        Ok(found)
    }

    /// The embryos cut by the frame's border in the last [`Detector::detect`], best supported
    /// first: obstacles, never targets. Found by [`DetectMethod::Fast`] only (empty after
    /// [`DetectMethod::Paper`]).
    pub fn partial(&self) -> &[PartialEmbryo] {
        &self.partial
    }

    /// How the paper's loop ended in the last [`Detector::detect`] with [`DetectMethod::Paper`].
    pub fn last_paper_run(&self) -> Option<PaperRun> {
        self.last_paper
    }

    /// Sets the embryo's pair to one that reproduces its ellipse at full resolution: the pair
    /// that found it if it does, else the first in the loop's order that does.
    fn choose_pair(
        &mut self,
        view: &ImageView,
        cfg: &DetectConfig,
        e: &mut Embryo,
    ) -> Result<(), VisionError> {
        let ellipse = e.ellipse();
        if reproduces_pair(view, &ellipse, e.block, e.param1, &mut self.pairs)? {
            e.reproduces = true;
            return Ok(());
        }
        for &block in &cfg.blocks {
            for &param1 in &cfg.param1s {
                if (block, param1) != (e.block, e.param1)
                    && reproduces_pair(view, &ellipse, block, param1, &mut self.pairs)?
                {
                    (e.block, e.param1, e.reproduces) = (block, param1, true);
                    return Ok(());
                }
            }
        }
        Ok(())
    }

    /// The membrane ellipses, without looking inside them; with `partial`, the embryos cut
    /// by the border too ([`Detector::partial`]).
    fn outlines(
        &mut self,
        view: &ImageView,
        cfg: &DetectConfig,
        partial: bool,
    ) -> Result<Vec<Embryo>, VisionError> {
        cfg.validate()?;
        self.partial.clear();
        self.seek_partial = partial;
        let d_min = cfg.diameter_um.0 / cfg.um_per_px;
        let d_max = cfg.diameter_um.1 / cfg.um_per_px;
        // An embryo about 50 px across after downscaling keeps the ring, loses
        // the noise, and makes each threshold cheap; precision comes back in
        // the full-resolution refit.
        let factor = ((d_min / SMALL_DIAMETER).floor() as usize).clamp(1, 64);
        let (sw, sh) = refine::downscale_into(view, factor, &mut self.small, &mut self.acc);
        let scale = Scale {
            d_min: d_min / factor as f64,
            d_max: d_max / factor as f64,
        };
        if sw < 8 || sh < 8 || (sw.min(sh) as f64) < 0.9 * scale.d_min {
            return Ok(Vec::new());
        }
        // Moved out for the loop so `self` can be borrowed mutably; put back below.
        let small_buf = std::mem::take(&mut self.small);
        let small = ImageView::packed(&small_buf, sw, sh)?;
        let blocks = small_blocks(&cfg.blocks, factor, scale);
        let pad = blocks.iter().map(|b| b.0 / 2).max().unwrap_or(1);
        self.sums.build(&small, pad)?;
        self.binary.resize(sw * sh, 0);
        self.edges.resize(sw * sh, 0);
        self.candidates.clear();
        self.partial_candidates.clear();
        for &(b_small, b_full) in &blocks {
            for &p1 in &cfg.param1s {
                self.sums.threshold_into(&small, b_small, p1, &mut self.binary)?;
                self.candidates_at(sw, sh, scale, cfg.min_support, b_full, p1)?;
            }
        }
        self.small = small_buf;
        let found = self.finish(view, cfg, factor, (d_min, d_max));
        let whole: Vec<((f64, f64), f64)> = found.iter().map(|e| (e.center, e.axes.1)).collect();
        self.partial = merge_partial(&mut self.partial_candidates, factor, &whole);
        Ok(found)
    }

    /// Traces, splits and fits one binary image; pushes the accepted candidates.
    fn candidates_at(
        &mut self,
        sw: usize,
        sh: usize,
        scale: Scale,
        min_support: f64,
        block: usize,
        param1: f64,
    ) -> Result<(), VisionError> {
        self.contours.clear();
        let min_extent = (0.3 * scale.d_min) as usize;
        self.tracer.trace_into(
            &self.binary,
            sw,
            sh,
            0,
            min_extent,
            usize::MAX,
            &mut self.contours,
        )?;
        self.edges.iter_mut().for_each(|e| *e = 0);
        self.arcs.clear();
        for c in &self.contours {
            for &(x, y) in &c.points {
                let (x, y) = (x as usize, y as usize);
                for yy in y.saturating_sub(1)..=(y + 1).min(sh - 1) {
                    for xx in x.saturating_sub(1)..=(x + 1).min(sw - 1) {
                        self.edges[yy * sw + xx] = 1;
                    }
                }
            }
            split_into_arcs(&c.points, scale, &mut self.arcs);
        }
        self.groups.clear();
        group_arcs(&self.arcs, scale, 1.5, &mut self.groups);
        for (e, members) in &self.groups {
            if !strictly_plausible(e, scale, sw, sh) {
                continue;
            }
            let pe = e.prepared();
            let (n, d) = members
                .iter()
                .flat_map(|&m| &self.arcs[m].points)
                .fold((0usize, 0.0), |acc, &q| (acc.0 + 1, acc.1 + pe.distance(q).abs()));
            if n == 0 || d / n as f64 > 1.5 {
                continue;
            }
            let support = perimeter_support(e, &self.edges, sw, sh);
            if support >= min_support {
                self.candidates.push(Candidate {
                    ellipse: *e,
                    support,
                    block,
                    param1,
                });
            }
        }
        if !self.seek_partial {
            return Ok(());
        }
        find_partial(
            &self.arcs,
            &self.edges,
            (sw, sh),
            scale,
            min_support,
            &mut self.partial_scratch,
            &mut self.partial_candidates,
        );
        Ok(())
    }

    /// Merges duplicates, refines at full resolution, scores and orders.
    fn finish(&mut self, view: &ImageView, cfg: &DetectConfig, factor: usize, d: (f64, f64)) -> Vec<Embryo> {
        // Best supported first; ties broken by position so the order is total.
        self.candidates.sort_by(|a, b| {
            b.support
                .total_cmp(&a.support)
                .then(a.ellipse.center.1.total_cmp(&b.ellipse.center.1))
                .then(a.ellipse.center.0.total_cmp(&b.ellipse.center.0))
        });
        let f = factor as f64;
        let mut found: Vec<Embryo> = Vec::new();
        let mut kept: Vec<Candidate> = Vec::new();
        for c in &self.candidates {
            // Same embryo seen at another (block, param1), or overlapping a better one.
            match kept.iter_mut().find(|k| overlaps(&k.ellipse, &c.ellipse)) {
                None => kept.push(*c),
                // The chorion is the outermost membrane: an inner one (a dark
                // yolk, an opaque mass) can be better supported, but a
                // well-supported ellipse enclosing it is the embryo.
                Some(k) if encloses(&c.ellipse, &k.ellipse) && c.support >= 0.8 * k.support => *k = *c,
                Some(_) => {}
            }
        }
        for c in &kept {
            let e = c.ellipse;
            let guess = Ellipse {
                center: (e.center.0 * f + (f - 1.0) / 2.0, e.center.1 * f + (f - 1.0) / 2.0),
                axes: (e.axes.0 * f, e.axes.1 * f),
                angle_deg: e.angle_deg,
            };
            let Some(r) = refine::refine(view, &guess, 1.5 * f + 4.0, &mut self.pts) else {
                continue;
            };
            let fe = r.ellipse;
            let moved = (fe.center.0 - guess.center.0).hypot(fe.center.1 - guess.center.1);
            let size_ok = fe.axes.0 >= 0.9 * d.0 && fe.axes.0 <= 1.1 * d.1 && fe.axes.1 >= 0.7 * fe.axes.0;
            let (x0, y0, x1, y1) = fe.bounds();
            let inside = x0 >= -1.0 && y0 >= -1.0 && x1 <= view.width() as f64 && y1 <= view.height() as f64;
            if !size_ok || !inside || moved > 0.1 * fe.axes.1 || r.inliers < 0.5 {
                continue;
            }
            let quality = (1.0 - r.rms / (0.01 * fe.axes.1)).clamp(0.0, 1.0);
            let round = ((fe.axes.1 / fe.axes.0 - 0.7) / 0.25).clamp(0.0, 1.0);
            let confidence =
                (0.35 * c.support + 0.35 * r.inliers + 0.15 * quality + 0.15 * round).clamp(0.0, 1.0);
            let o = refine::opacity(view, &fe);
            // Opaque: dark on average, no clear perivitelline space, and a deep
            // dark tail (a live yolk filling the chorion is less dark than that).
            let dead = o.darkness < cfg.dead_darkness && o.clear < 0.2 && o.low < 0.35;
            found.push(Embryo {
                center: fe.center,
                axes: fe.axes,
                angle_deg: fe.angle_deg,
                block: c.block,
                param1: c.param1,
                confidence,
                dead,
                yolk: None,
                cell: None,
                reproduces: false,
            });
        }
        // Refinement can move two candidates onto one embryo: keep the more confident.
        found.sort_by(|a, b| {
            b.confidence
                .total_cmp(&a.confidence)
                .then(a.center.1.total_cmp(&b.center.1))
                .then(a.center.0.total_cmp(&b.center.0))
        });
        let mut out: Vec<Embryo> = Vec::with_capacity(found.len());
        for e in found {
            if !out.iter().any(|k| overlaps(&k.ellipse(), &e.ellipse())) {
                out.push(e);
            }
        }
        out
    }
}

/// Finds every whole embryo in `view` with a fresh [`Detector`].
///
/// # Errors
/// As [`Detector::detect`].
pub fn detect_embryos(view: &ImageView, cfg: &DetectConfig) -> Result<Vec<Embryo>, VisionError> {
    Detector::new().detect(view, cfg)
}

/// The configured blocks mapped to the downscaled frame, deduplicated:
/// `(small block, first configured block that maps to it)`.
fn small_blocks(blocks: &[usize], factor: usize, scale: Scale) -> Vec<(usize, usize)> {
    let cap = ((scale.d_max / 2.0) as usize | 1).max(3);
    let mut out: Vec<(usize, usize)> = Vec::new();
    for &b in blocks {
        let q = b as f64 / factor as f64;
        let odd = ((2.0 * ((q - 1.0) / 2.0).round() + 1.0).max(3.0) as usize).min(cap);
        if !out.iter().any(|&(s, _)| s == odd) {
            out.push((odd, b));
        }
    }
    if out.len() > MAX_SMALL_BLOCKS {
        // Keep an even spread over the configured range, ends included.
        let n = out.len();
        out = (0..MAX_SMALL_BLOCKS)
            .map(|i| out[i * (n - 1) / (MAX_SMALL_BLOCKS - 1)])
            .collect();
    }
    out
}

/// Size, shape and position rules for a candidate in downscaled pixels.
fn strictly_plausible(e: &Ellipse, scale: Scale, sw: usize, sh: usize) -> bool {
    let (x0, y0, x1, y1) = e.bounds();
    e.axes.0 >= 0.9 * scale.d_min
        && e.axes.0 <= 1.1 * scale.d_max + 2.0
        && e.axes.1 >= 0.7 * e.axes.0
        && x0 >= -1.0
        && y0 >= -1.0
        && x1 <= sw as f64
        && y1 <= sh as f64
}

/// Fraction of points along `e` that lie on a dark border (dilated edge map).
fn perimeter_support(e: &Ellipse, edges: &[u8], sw: usize, sh: usize) -> f64 {
    let mut hit = 0;
    for k in 0..SUPPORT_SAMPLES {
        let p = e.point_at(k as f64 * std::f64::consts::TAU / SUPPORT_SAMPLES as f64);
        let (x, y) = (p.0.round(), p.1.round());
        if x >= 0.0
            && y >= 0.0
            && (x as usize) < sw
            && (y as usize) < sh
            && edges[y as usize * sw + x as usize] != 0
        {
            hit += 1;
        }
    }
    hit as f64 / SUPPORT_SAMPLES as f64
}

/// True when `outer` is clearly larger than `inner` and holds its centre.
fn encloses(outer: &Ellipse, inner: &Ellipse) -> bool {
    outer.axes.1 > 1.04 * inner.axes.0 && outer.contains(inner.center)
}

/// True when two ellipses are the same embryo or overlap more than touching ones can.
fn overlaps(a: &Ellipse, b: &Ellipse) -> bool {
    let d = (a.center.0 - b.center.0).hypot(a.center.1 - b.center.1);
    d < 0.75 * (a.axes.1 + b.axes.1) / 2.0
}
