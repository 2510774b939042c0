//! What a run reports: one row per embryo (the paper's Table 4) and the
//! outcome of each, plus the whole job's summary.

use crate::state::State;

/// How an embryo (or a field) ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The sample was deposited in the yolk.
    Injected,
    /// Deliberately not injected (dead, out of reach).
    Skipped {
        /// Why.
        reason: String,
    },
    /// A step failed; the run went on with the next embryo or stopped safely.
    Failed {
        /// The step that failed.
        step: State,
        /// Why, for a person.
        reason: String,
    },
    /// Not attempted, because the run stopped safely before it.
    NotAttempted,
}

impl Outcome {
    /// True when this row counts as a failure for the exit status.
    pub fn is_failure(&self) -> bool {
        matches!(self, Self::Failed { .. } | Self::NotAttempted)
    }

    /// A short word for tables: injected, skipped, failed, not-attempted.
    pub fn word(&self) -> &'static str {
        match self {
            Self::Injected => "injected",
            Self::Skipped { .. } => "skipped",
            Self::Failed { .. } => "failed",
            Self::NotAttempted => "not-attempted",
        }
    }

    /// The reason, or an empty string.
    pub fn reason(&self) -> String {
        match self {
            Self::Injected | Self::NotAttempted => String::new(),
            Self::Skipped { reason } => reason.clone(),
            Self::Failed { step, reason } => format!("{}: {reason}", step.name()),
        }
    }
}

/// One row of the results table.
#[derive(Debug, Clone, PartialEq)]
pub struct EmbryoReport {
    /// 1-based embryo number in the run (rows for a failed field count too).
    pub index: usize,
    /// 0-based field of view.
    pub field: usize,
    /// Whether the field's autofocus found a focus.
    pub autofocus_ok: bool,
    /// The focus z, um.
    pub focus_z_um: Option<f64>,
    /// Frames the autofocus took.
    pub autofocus_frames: usize,
    /// Major and minor axes, px.
    pub axes_px: Option<(f64, f64)>,
    /// The major axis's angle, degrees.
    pub angle_deg: Option<f64>,
    /// The block size b that found the embryo.
    pub block: Option<usize>,
    /// The param1 that found the embryo.
    pub param1: Option<f64>,
    /// Detection compute time, ms, from the job's stopwatch (None without one).
    pub detect_ms: Option<f64>,
    /// The injection target (the embryo centre), px.
    pub target_px: Option<(f64, f64)>,
    /// The tip at injection (or where it was last seen), px.
    pub tip_px: Option<(f64, f64)>,
    /// Whether the injector fired with the tip at the target.
    pub injected: bool,
    /// Simulated (rig clock) time spent on this embryo, s.
    pub elapsed_s: f64,
    /// How it ended.
    pub outcome: Outcome,
}

impl EmbryoReport {
    /// An empty row for embryo `index` in `field`.
    pub fn new(index: usize, field: usize) -> Self {
        Self {
            index,
            field,
            autofocus_ok: false,
            focus_z_um: None,
            autofocus_frames: 0,
            axes_px: None,
            angle_deg: None,
            block: None,
            param1: None,
            detect_ms: None,
            target_px: None,
            tip_px: None,
            injected: false,
            elapsed_s: 0.0,
            outcome: Outcome::NotAttempted,
        }
    }
}

/// The end of a whole job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobReport {
    /// One row per embryo (and per field that failed before detection).
    pub rows: Vec<EmbryoReport>,
    /// True when the run stopped early for safety.
    pub safe_stopped: bool,
    /// Why it stopped early, if it did.
    pub stop_reason: Option<String>,
    /// The rig clock at the end, ns.
    pub elapsed_ns: u64,
    /// The focus curves of each field: (z um, score).
    pub focus_curves: Vec<Vec<(f64, f64)>>,
}

impl JobReport {
    /// True when every row was injected or deliberately skipped and the run did not stop early.
    pub fn all_ok(&self) -> bool {
        !self.safe_stopped && self.rows.iter().all(|r| !r.outcome.is_failure())
    }

    /// How many embryos were injected.
    pub fn injected(&self) -> usize {
        self.rows.iter().filter(|r| r.injected).count()
    }
}
