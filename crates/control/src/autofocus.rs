//! The autofocus search as a pure state machine: it says which z to image
//! next ([`AutofocusSearch::next_z`]) and takes the focus score measured
//! there ([`AutofocusSearch::feed`]); it never touches a device.
//!
//! The search is the paper's two-phase Brenner search, made robust:
//!
//! 1. **Coarse**: from the start z, steps of `coarse_um` upward. Each new
//!    score is compared with the previous two; when it is below both, and the
//!    best score so far stands clearly above the floor of the curve, the peak
//!    has been passed. When the best sample is the lowest one, the search
//!    probes below the start (within the range) so the peak is bracketed.
//! 2. **Fine**: steps of `fine_um` back down over the bracket around the best
//!    coarse sample (the samples already taken are not repeated), planned
//!    within the frames left (a few kept back for step 3), nearest the coarse
//!    peak first when they do not all fit.
//! 3. **Refinement** of a peak narrower than the fine step (a high-NA or
//!    finely textured sample: at NA 0.1 the blur radius is about 0.1 x dz, so
//!    fine texture is gone 25 um from focus). When the best sample's
//!    neighbours have lost more than half of its rise above the floor, the
//!    peak lies nearer the best sample than either neighbour (it is
//!    unimodal), so the search samples halfway towards the higher neighbour
//!    (both sides when they are about equal; first the mirror of the nearer
//!    neighbour when they are at unequal distances), and repeats, halving
//!    the spacing, until the neighbours are resolved, the spacing reaches
//!    `fine_um / 8`, or the budget is spent. The fine planes kept back for
//!    this are imaged after all when the peak turns out to be wide.
//! 4. **Interpolation**: a Gaussian (a parabola on log scores above the
//!    curve's floor) fitted by weighted least squares to every sample in the
//!    upper part of the peak, or, when fewer than three samples are there, to
//!    the best sample and its two neighbours. For a single peak this lands
//!    between samples; for a phase object whose contrast has a local minimum
//!    exactly at focus (two humps around it) the broad fit lands on the
//!    centre between the humps instead of on one of them.
//!
//! Every search ends within a frame budget with an [`AutofocusOutcome`]:
//! focused at some z, or "no focus found" with the reason (flat curve, peak
//! at the edge of the range, budget spent). Every plan is bounded by the
//! frames left before it is built, so no setting makes a plan longer than
//! the budget.

use crate::error::ControlError;
use crate::optics::Optics;

/// The finest fine step accepted, um: below this no focus drive moves, and
/// plans would only repeat planes.
pub const MIN_FINE_UM: f64 = 0.1;

/// The largest frame budget accepted (a search of more frames than this is a mistake).
pub const MAX_FRAME_BUDGET: usize = 1000;

/// Frames the fine phase leaves for the refinement of a narrow peak, when it has them.
pub const REFINE_FRAMES: usize = 4;

/// One sample of the focus curve: (z um, score).
type Sample = (f64, f64);

/// Settings of one autofocus search; z in micrometres of the focus axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AutofocusConfig {
    /// The coarse step (the paper: 200 um).
    pub coarse_um: f64,
    /// The fine step (the paper: 50 um, below the depth of field).
    pub fine_um: f64,
    /// Where the coarse search starts; it moves upward from here.
    pub start_um: f64,
    /// The lowest z the search may image.
    pub min_um: f64,
    /// The highest z the search may image.
    pub max_um: f64,
    /// The most frames the search may take, coarse and fine together.
    pub frame_budget: usize,
    /// How far the peak must rise above the curve's floor, as a fraction of
    /// the peak score, to count as a focus (below it the curve is flat).
    pub min_rise: f64,
}

impl AutofocusConfig {
    /// The paper's steps (200 um coarse, 50 um fine) over `[min_um, max_um]`,
    /// starting at `min_um`, with a budget of 20 frames.
    pub fn new(min_um: f64, max_um: f64) -> Self {
        Self {
            coarse_um: 200.0,
            fine_um: 50.0,
            start_um: min_um,
            min_um,
            max_um,
            frame_budget: 20,
            min_rise: 0.05,
        }
    }

    /// Checks that the numbers make a search possible.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the setting and the rule.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |what: &str| {
            Err(ControlError::InvalidConfig {
                what: format!("autofocus: {what}"),
            })
        };
        let finite = [
            self.coarse_um,
            self.fine_um,
            self.start_um,
            self.min_um,
            self.max_um,
            self.min_rise,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return bad("every setting must be a finite number");
        }
        if self.coarse_um <= 0.0 || self.fine_um <= 0.0 {
            return bad("coarse and fine steps must be positive");
        }
        if self.fine_um < MIN_FINE_UM {
            return Err(ControlError::InvalidConfig {
                what: format!(
                    "autofocus: the fine step {} um is below {MIN_FINE_UM} um",
                    short(self.fine_um)
                ),
            });
        }
        if self.fine_um > self.coarse_um {
            return bad("the fine step must not be larger than the coarse step");
        }
        if self.min_um > self.max_um {
            return bad("min_um is above max_um");
        }
        if self.start_um < self.min_um || self.start_um > self.max_um {
            return bad("start_um lies outside [min_um, max_um]");
        }
        if self.frame_budget < 3 {
            return bad("the frame budget must allow at least 3 frames");
        }
        if self.frame_budget > MAX_FRAME_BUDGET {
            return Err(ControlError::InvalidConfig {
                what: format!(
                    "autofocus: a frame budget of {} is more than {MAX_FRAME_BUDGET} frames",
                    self.frame_budget
                ),
            });
        }
        if !(0.0..1.0).contains(&self.min_rise) {
            return bad("min_rise must be in [0, 1)");
        }
        Ok(())
    }

    /// [`AutofocusConfig::validate`], and the fine step below the depth of field of
    /// `optics` (paper Eq. 5): a larger step can skip the whole in-focus range.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the setting, its value and the limit.
    pub fn validate_for(&self, optics: &Optics) -> Result<(), ControlError> {
        self.validate()?;
        optics.validate()?;
        let dof = optics.depth_of_field_um();
        if self.fine_um >= dof {
            return Err(ControlError::InvalidConfig {
                what: format!(
                    "autofocus: the fine step {} um is not below the depth of field {} um \
                     (NA {}, magnification {}, {} um light)",
                    short(self.fine_um),
                    short(dof),
                    short(optics.na),
                    short(optics.magnification),
                    short(optics.wavelength_um)
                ),
            });
        }
        Ok(())
    }
}

/// A number in a message: up to 4 significant decimals, huge or tiny ones in scientific form.
fn short(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e6 || v.abs() < 1e-3) {
        format!("{v:.3e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

/// Why no focus was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoFocusReason {
    /// The scores hardly change with z (empty field, no contrast, only noise).
    Flat,
    /// The scores were still rising (or highest) at the end of the range.
    PeakAtEdge,
    /// The frame budget ran out before a peak was bracketed.
    BudgetSpent,
}

impl NoFocusReason {
    /// A short human description.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::Flat => "the focus curve is flat (no contrast to focus on)",
            Self::PeakAtEdge => "the focus curve peaks at the edge of the search range",
            Self::BudgetSpent => "the frame budget ran out before the peak was bracketed",
        }
    }
}

/// How the best z was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FocusMethod {
    /// A Gaussian fitted to the upper part of the peak.
    Interpolated,
    /// The best sample itself (the fit was not concave or left the samples).
    BestSample,
}

/// The end of a search.
#[derive(Debug, Clone, PartialEq)]
pub enum AutofocusOutcome {
    /// A focus was found.
    Focused {
        /// The best z in um.
        z_um: f64,
        /// The best sampled score.
        peak_score: f64,
        /// Frames taken.
        frames: usize,
        /// Interpolated or the best sample.
        method: FocusMethod,
    },
    /// No focus was found.
    NoFocus {
        /// Why.
        reason: NoFocusReason,
        /// Frames taken.
        frames: usize,
    },
}

impl AutofocusOutcome {
    /// The best z when focused.
    pub fn z_um(&self) -> Option<f64> {
        match self {
            Self::Focused { z_um, .. } => Some(*z_um),
            Self::NoFocus { .. } => None,
        }
    }

    /// Frames the search took.
    pub fn frames(&self) -> usize {
        match self {
            Self::Focused { frames, .. } | Self::NoFocus { frames, .. } => *frames,
        }
    }
}

/// Which phase the search is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Coarse steps upward.
    Coarse,
    /// Coarse steps below the start, because the start was the best so far.
    Below,
    /// Fine steps over the bracketed peak.
    Fine,
    /// Ever finer samples around a peak narrower than the fine step.
    Refine,
    /// Finished: see [`AutofocusSearch::outcome`].
    Done,
}

/// The two-phase search; drive it with `next_z` / `feed` until it is done.
///
/// ```
/// use control::autofocus::{AutofocusConfig, AutofocusSearch};
/// let mut cfg = AutofocusConfig::new(0.0, 3000.0);
/// cfg.start_um = 0.0;
/// let mut search = AutofocusSearch::new(cfg).expect("valid settings");
/// // A Gaussian focus curve peaking at z = 1234 um.
/// let curve = |z: f64| 1000.0 + 9000.0 * (-((z - 1234.0) / 150.0).powi(2)).exp();
/// while let Some(z) = search.next_z() {
///     search.feed(curve(z));
/// }
/// let best = search.outcome().and_then(|o| o.z_um()).expect("focused");
/// assert!((best - 1234.0).abs() < 10.0);
/// assert!(search.frames() <= 20);
/// ```
#[derive(Debug, Clone)]
pub struct AutofocusSearch {
    cfg: AutofocusConfig,
    phase: Phase,
    /// Every sample so far, in the order taken: (z, score).
    curve: Vec<(f64, f64)>,
    /// The z waiting for its score.
    pending: Option<f64>,
    /// Fine z values still to image, in order.
    fine_queue: Vec<f64>,
    /// Fine planes left out of the plan to keep frames for refinement, nearest the coarse
    /// peak first; imaged after all when the peak turns out not to need them.
    fine_spare: Vec<f64>,
    outcome: Option<AutofocusOutcome>,
}

impl AutofocusSearch {
    /// A search with validated settings.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] from [`AutofocusConfig::validate`].
    pub fn new(cfg: AutofocusConfig) -> Result<Self, ControlError> {
        cfg.validate()?;
        let start = cfg.start_um;
        Ok(Self {
            cfg,
            phase: Phase::Coarse,
            curve: Vec::new(),
            pending: Some(start),
            fine_queue: Vec::new(),
            fine_spare: Vec::new(),
            outcome: None,
        })
    }

    /// The z to image next, or `None` when the search is over.
    pub fn next_z(&self) -> Option<f64> {
        self.pending
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The samples so far, in the order taken: (z um, score).
    pub fn curve(&self) -> &[(f64, f64)] {
        &self.curve
    }

    /// Frames taken so far.
    pub fn frames(&self) -> usize {
        self.curve.len()
    }

    /// The settings.
    pub fn config(&self) -> &AutofocusConfig {
        &self.cfg
    }

    /// The result, once [`AutofocusSearch::next_z`] has returned `None`.
    pub fn outcome(&self) -> Option<&AutofocusOutcome> {
        self.outcome.as_ref()
    }

    /// Records the score measured at the z from [`AutofocusSearch::next_z`]
    /// and decides the next z. A non-finite score counts as zero contrast.
    /// Calls after the search has ended are ignored.
    pub fn feed(&mut self, score: f64) {
        let Some(z) = self.pending.take() else {
            return;
        };
        let score = if score.is_finite() { score.max(0.0) } else { 0.0 };
        self.curve.push((z, score));
        match self.phase {
            Phase::Coarse => self.after_coarse(),
            Phase::Below => self.after_below(),
            Phase::Fine | Phase::Refine => self.next_fine(),
            Phase::Done => {}
        }
    }

    fn budget_left(&self) -> usize {
        self.cfg.frame_budget.saturating_sub(self.curve.len())
    }

    /// Index of the best sample (the first of equal ones).
    fn best(&self) -> Option<(usize, f64, f64)> {
        let mut best: Option<(usize, f64, f64)> = None;
        for (i, &(z, s)) in self.curve.iter().enumerate() {
            if best.is_none_or(|(_, _, bs)| s > bs) {
                best = Some((i, z, s));
            }
        }
        best
    }

    fn floor(&self) -> f64 {
        self.curve.iter().map(|&(_, s)| s).fold(f64::INFINITY, f64::min)
    }

    /// True when the best score rises clearly above the floor.
    fn prominent(&self) -> bool {
        match self.best() {
            Some((_, _, best)) if best > 0.0 => (best - self.floor()) / best >= self.cfg.min_rise,
            _ => false,
        }
    }

    fn finish(&mut self, outcome: AutofocusOutcome) {
        self.phase = Phase::Done;
        self.pending = None;
        self.outcome = Some(outcome);
    }

    fn no_focus(&mut self, reason: NoFocusReason) {
        let frames = self.curve.len();
        self.finish(AutofocusOutcome::NoFocus { reason, frames });
    }

    fn after_coarse(&mut self) {
        let n = self.curve.len();
        let s = |i: usize| self.curve[i].1;
        if n >= 3 && self.prominent() {
            let (_, _, best) = self.best().unwrap_or((0, 0.0, 0.0));
            let last = s(n - 1);
            // The paper's test: below both previous values means falling; the
            // drop from the best must also stand out from the noise.
            let falling = last < s(n - 2) && last < s(n - 3);
            let dropped = best - last >= 0.25 * (best - self.floor());
            if falling && dropped {
                return self.bracket();
            }
        }
        if self.budget_left() == 0 {
            return self.give_up_or_bracket(NoFocusReason::BudgetSpent);
        }
        let last_z = self.curve[n - 1].0;
        if last_z >= self.cfg.max_um - 1e-9 {
            return self.give_up_or_bracket(NoFocusReason::PeakAtEdge);
        }
        self.pending = Some((last_z + self.cfg.coarse_um).min(self.cfg.max_um));
    }

    /// At the end of the range or budget: bracket an interior peak if there is one.
    fn give_up_or_bracket(&mut self, reason: NoFocusReason) {
        if !self.prominent() {
            return self.no_focus(NoFocusReason::Flat);
        }
        let Some((_, zb, _)) = self.best() else {
            return self.no_focus(NoFocusReason::Flat);
        };
        let top = self
            .curve
            .iter()
            .map(|&(z, _)| z)
            .fold(f64::NEG_INFINITY, f64::max);
        if zb >= top - 1e-9 {
            return self.no_focus(reason);
        }
        self.bracket()
    }

    /// The coarse peak is found above; make sure there is a lower sample below it.
    fn bracket(&mut self) {
        let Some((_, zb, _)) = self.best() else {
            return self.no_focus(NoFocusReason::Flat);
        };
        let lowest = self.curve.iter().map(|&(z, _)| z).fold(f64::INFINITY, f64::min);
        if zb <= lowest + 1e-9 {
            // The best is the lowest sample: look below the start.
            if zb <= self.cfg.min_um + 1e-9 {
                return self.no_focus(NoFocusReason::PeakAtEdge);
            }
            if self.budget_left() == 0 {
                return self.no_focus(NoFocusReason::BudgetSpent);
            }
            self.phase = Phase::Below;
            self.pending = Some((zb - self.cfg.coarse_um).max(self.cfg.min_um));
            return;
        }
        self.start_fine();
    }

    fn after_below(&mut self) {
        let n = self.curve.len();
        let (last_z, last) = self.curve[n - 1];
        let best_elsewhere = self.curve[..n - 1].iter().map(|&(_, s)| s).fold(0.0, f64::max);
        if last < best_elsewhere {
            // Bracketed from below.
            return self.start_fine();
        }
        if last_z <= self.cfg.min_um + 1e-9 {
            return self.no_focus(NoFocusReason::PeakAtEdge);
        }
        if self.budget_left() == 0 {
            return self.no_focus(NoFocusReason::BudgetSpent);
        }
        self.pending = Some((last_z - self.cfg.coarse_um).max(self.cfg.min_um));
    }

    fn start_fine(&mut self) {
        let Some((_, zb, _)) = self.best() else {
            return self.no_focus(NoFocusReason::Flat);
        };
        let (c, f) = (self.cfg.coarse_um, self.cfg.fine_um);
        let left = self.budget_left();
        // The plan is bounded by the frames left before it is built: a tiny fine step
        // must not make it long (or endless).
        let n = ((c / f).ceil() - 1.0).clamp(0.0, left as f64) as i64;
        let taken = |z: f64| self.curve.iter().any(|&(t, _)| (t - z).abs() < 0.25 * f);
        let mut fine: Vec<f64> = (-n..=n)
            .filter(|&k| k != 0)
            .map(|k| zb + k as f64 * f)
            .filter(|&z| z >= self.cfg.min_um - 1e-9 && z <= self.cfg.max_um + 1e-9)
            .filter(|&z| !taken(z))
            .collect();
        // Over budget: keep the planes nearest the coarse peak, and frames for refinement.
        let room = left.saturating_sub(REFINE_FRAMES.min(left / 2)).max(left.min(2));
        if fine.len() > room {
            fine.sort_by(|a, b| (a - zb).abs().total_cmp(&(b - zb).abs()).then(a.total_cmp(b)));
            self.fine_spare = fine.split_off(room);
        }
        // Back down over the peak, from the top (one approach direction).
        fine.sort_by(|a, b| b.total_cmp(a));
        self.phase = Phase::Fine;
        self.fine_queue = fine;
        self.fine_queue.reverse(); // popped from the end: highest first
        self.next_fine();
    }

    fn next_fine(&mut self) {
        if let Some(z) = self.fine_queue.pop() {
            self.pending = Some(z);
            return;
        }
        self.refine_or_conclude();
    }

    /// The nearest samples below and above `z`: (z, score) each.
    fn neighbours(&self, z: f64) -> (Option<Sample>, Option<Sample>) {
        let (mut lo, mut hi): (Option<Sample>, Option<Sample>) = (None, None);
        for &(t, s) in &self.curve {
            if t < z - 1e-9 && lo.is_none_or(|(l, _)| t > l) {
                lo = Some((t, s));
            }
            if t > z + 1e-9 && hi.is_none_or(|(h, _)| t < h) {
                hi = Some((t, s));
            }
        }
        (lo, hi)
    }

    /// The lowest score within a coarse step of `z`: the floor under the peak itself (a
    /// broad skirt of large structures lifts it above the floor of the whole curve).
    fn local_floor(&self, z: f64) -> f64 {
        self.curve
            .iter()
            .filter(|&&(t, _)| (t - z).abs() <= self.cfg.coarse_um + 1e-9)
            .map(|&(_, s)| s)
            .fold(f64::INFINITY, f64::min)
    }

    /// Samples halfway towards the best sample's neighbours while the peak is narrower
    /// than their spacing (see the module docs), then concludes.
    fn refine_or_conclude(&mut self) {
        let left = self.budget_left();
        let Some((_, zb, sb)) = self.best() else {
            return self.no_focus(NoFocusReason::Flat);
        };
        if left == 0 || !self.prominent() {
            return self.conclude();
        }
        let floor = self.local_floor(zb);
        let rise = sb - floor;
        let (lo, hi) = self.neighbours(zb);
        // A side is resolved when its neighbour keeps half the best sample's rise, or there is
        // no neighbour (the edge of the range).
        let resolved = |n: Option<(f64, f64)>| n.is_none_or(|(_, s)| s - floor >= 0.5 * rise);
        if rise <= 0.0 || (resolved(lo) && resolved(hi)) {
            // A wide peak: the frames kept for refinement go to the rest of the fine plan,
            // whose samples on both flanks steady the fit.
            if self.fine_spare.is_empty() {
                return self.conclude();
            }
            let take = left.min(self.fine_spare.len());
            let mut more: Vec<f64> = self.fine_spare.drain(..take).collect();
            self.fine_spare.clear();
            more.sort_by(|a, b| a.total_cmp(b)); // popped from the end: highest first
            self.phase = Phase::Fine;
            self.fine_queue = more;
            return self.next_fine();
        }
        // Neighbours at unequal distances cannot be compared: first sample the mirror of
        // the nearer one, so that the best sample sits between two at the same distance.
        if let (Some((zl, _)), Some((zh, _))) = (lo, hi) {
            let (dl, dh) = (zb - zl, zh - zb);
            let mirror = if dl < dh { zb + dl } else { zb - dh };
            let inside = mirror >= self.cfg.min_um - 1e-9 && mirror <= self.cfg.max_um + 1e-9;
            if (dl - dh).abs() > 0.05 * dl.min(dh) && inside {
                self.phase = Phase::Refine;
                self.fine_queue = vec![mirror];
                return self.next_fine();
            }
        }
        let min_step = self.cfg.fine_um / 8.0;
        let half = |n: Option<(f64, f64)>| {
            n.map(|(z, s)| (0.5 * (z + zb), s))
                .filter(|&(m, _)| (m - zb).abs() >= min_step - 1e-9)
        };
        // The peak lies nearer the best sample than either neighbour, leaning towards the
        // higher one: look there first; when the neighbours are about equal it may be on
        // either side, so look at both.
        let (a, b) = (half(lo), half(hi));
        let mut next: Vec<f64> = match (a, b) {
            (None, None) => return self.conclude(),
            (Some((m, _)), None) | (None, Some((m, _))) => vec![m],
            (Some((ma, sa)), Some((mb, sbh))) => {
                let (first, second) = if sa >= sbh { (ma, mb) } else { (mb, ma) };
                if (sa - sbh).abs() <= 0.1 * rise {
                    vec![first, second]
                } else {
                    vec![first]
                }
            }
        };
        next.truncate(left);
        self.phase = Phase::Refine;
        next.reverse(); // popped from the end
        self.fine_queue = next;
        self.next_fine();
    }

    fn conclude(&mut self) {
        let frames = self.curve.len();
        if !self.prominent() {
            return self.no_focus(NoFocusReason::Flat);
        }
        let Some((_, zb, sb)) = self.best() else {
            return self.no_focus(NoFocusReason::Flat);
        };
        let fit = peak_fit(&self.curve, zb, self.cfg.coarse_um).or_else(|| {
            let (lo, hi) = self.neighbours(zb);
            three_point_fit(lo?, (zb, sb), hi?, self.local_floor(zb))
        });
        let (z_um, method) = match fit {
            Some(z) => (z, FocusMethod::Interpolated),
            None => (zb, FocusMethod::BestSample),
        };
        self.finish(AutofocusOutcome::Focused {
            z_um,
            peak_score: sb,
            frames,
            method,
        });
    }
}

/// The centre of a Gaussian fitted to the upper part of the peak around `zb`.
///
/// Uses the samples within `half_window` of `zb` whose height above the
/// curve's floor is at least 40 % of the peak's; fits `ln(s - floor)` with a
/// parabola, weighted by the height squared (which undoes the log's
/// amplification of small values). Returns `None` when fewer than three
/// samples qualify, the parabola is not concave, or its vertex leaves the
/// sampled span.
pub fn peak_fit(curve: &[(f64, f64)], zb: f64, half_window: f64) -> Option<f64> {
    let floor = curve.iter().map(|&(_, s)| s).fold(f64::INFINITY, f64::min);
    let peak = curve.iter().map(|&(_, s)| s).fold(f64::NEG_INFINITY, f64::max);
    let range = peak - floor;
    if range.is_nan() || range <= 0.0 {
        return None;
    }
    let mut pts: Vec<(f64, f64, f64)> = curve
        .iter()
        .filter(|&&(z, s)| (z - zb).abs() <= half_window + 1e-9 && s - floor >= 0.4 * range)
        .map(|&(z, s)| {
            let h = s - floor;
            (z - zb, h.ln(), h * h)
        })
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-9);
    if pts.len() < 3 {
        return None;
    }
    let (lo, hi) = (pts[0].0, pts[pts.len() - 1].0);
    // Scale z to about [-1, 1] so the normal equations are well conditioned.
    let scale = (hi - lo).max(1e-9) / 2.0;
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for &(z, y, w) in &pts {
        let u = z / scale;
        let basis = [u * u, u, 1.0];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += w * basis[i] * basis[j];
            }
            r[i] += w * basis[i] * y;
        }
    }
    let [a, b, _] = solve3(m, r)?;
    if a.is_nan() || a >= 0.0 {
        return None;
    }
    let vertex = -b / (2.0 * a) * scale;
    if !vertex.is_finite() || vertex < lo - 1e-9 || vertex > hi + 1e-9 {
        return None;
    }
    Some(zb + vertex)
}

/// The vertex of the parabola through `ln(s - floor)` of three samples around the best one,
/// or `None` when it is not a maximum between the outer two.
pub fn three_point_fit(lo: (f64, f64), best: (f64, f64), hi: (f64, f64), floor: f64) -> Option<f64> {
    let ln = |s: f64| (s - floor).max(f64::MIN_POSITIVE).ln();
    let (x0, y0) = (lo.0, ln(lo.1));
    let (x1, y1) = (best.0, ln(best.1));
    let (x2, y2) = (hi.0, ln(hi.1));
    // Divided differences: y = y1 + b (x - x1) + a (x - x1)(x - x0)... solved directly.
    let d01 = (y1 - y0) / (x1 - x0);
    let d12 = (y2 - y1) / (x2 - x1);
    let a = (d12 - d01) / (x2 - x0);
    if a.is_nan() || a >= 0.0 || !a.is_finite() {
        return None;
    }
    // y = y0 + d01 (x - x0) + a (x - x0)(x - x1): derivative zero at
    let vertex = 0.5 * (x0 + x1) - d01 / (2.0 * a);
    (vertex.is_finite() && vertex > x0 && vertex < x2).then_some(vertex)
}

/// Solves a 3x3 linear system by Cramer's rule; `None` when singular.
fn solve3(m: [[f64; 3]; 3], r: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    let norm = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    if d.abs() <= 1e-12 * norm.powi(3) || !d.is_finite() {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut mk = m;
        for i in 0..3 {
            mk[i][k] = r[i];
        }
        *o = det(&mk) / d;
    }
    Some(out)
}

#[cfg(test)]
#[path = "autofocus_tests.rs"]
mod tests;
