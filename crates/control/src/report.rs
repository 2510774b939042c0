//! What a run reports: one row per embryo (the paper's Table 4) and the
//! outcome of each, plus the whole job's summary and what it searched.
//!
//! Every field is measured or absent. An embryo counts as injected only
//! when the injector fired with the tip *seen* within the servo tolerance
//! of the target in the frame grabbed there. When the tip could not be
//! seen at the target (a tip hidden in dark yolk), the calibrated map
//! alone placed it; the injector still fires (the chorion is already
//! pierced, and withdrawing would waste the embryo), but the row says
//! [`Outcome::Unverified`], `injected` stays false, and the run's exit
//! status says the operator must look at that embryo.

use crate::config::Target;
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
    /// The injector fired with the tip placed by the calibrated map, but
    /// the tip was not seen at the target: not counted as injected.
    Unverified {
        /// What was (not) seen.
        reason: String,
    },
    /// Not attempted, because the run stopped safely before it.
    NotAttempted,
}

impl Outcome {
    /// True when this row counts as a failure for the exit status.
    pub fn is_failure(&self) -> bool {
        matches!(
            self,
            Self::Failed { .. } | Self::Unverified { .. } | Self::NotAttempted
        )
    }

    /// A short word for tables: injected, skipped, failed, unverified, not-attempted.
    pub fn word(&self) -> &'static str {
        match self {
            Self::Injected => "injected",
            Self::Skipped { .. } => "skipped",
            Self::Failed { .. } => "failed",
            Self::Unverified { .. } => "unverified",
            Self::NotAttempted => "not-attempted",
        }
    }

    /// The reason, or an empty string.
    pub fn reason(&self) -> String {
        match self {
            Self::Injected | Self::NotAttempted => String::new(),
            Self::Skipped { reason } | Self::Unverified { reason } => reason.clone(),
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
    /// Which point of the embryo was aimed at.
    pub target: Target,
    /// The injection target (the chosen point of the detected embryo), px.
    pub target_px: Option<(f64, f64)>,
    /// Where the tip was seen when the servo started on this embryo (the
    /// paper's "Injection Tip Location"), px; `None` if it was not seen.
    pub tip_start_px: Option<(f64, f64)>,
    /// The last tip actually seen on this embryo, px; `None` if never seen.
    pub tip_px: Option<(f64, f64)>,
    /// Whether the tip was seen within the servo tolerance of the target when the injector fired.
    pub tip_seen: bool,
    /// Whether the injector fired (seen or not).
    pub fired: bool,
    /// Whether the sample went in with the tip seen at the target (see the module docs).
    pub injected: bool,
    /// Simulated (rig clock) time spent on this embryo, s.
    pub elapsed_s: f64,
    /// How it ended.
    pub outcome: Outcome,
}

impl EmbryoReport {
    /// An empty row for embryo `index` in `field`, aiming at the yolk.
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
            target: Target::Yolk,
            target_px: None,
            tip_start_px: None,
            tip_px: None,
            tip_seen: false,
            fired: false,
            injected: false,
            elapsed_s: 0.0,
            outcome: Outcome::NotAttempted,
        }
    }
}

/// What the job found in one field of view it visited.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldSearch {
    /// 0-based field.
    pub field: usize,
    /// Stage position, um.
    pub stage_um: [f64; 2],
    /// The focus z, or why there was none.
    pub focus: Result<f64, String>,
    /// How the focus was found (`None` before it was).
    pub focus_source: Option<FocusSource>,
    /// Embryos the detector reported (live and dead), once it ran.
    pub embryos: Option<usize>,
}

/// How a field's focus was found.
#[derive(Debug, Clone, PartialEq)]
pub enum FocusSource {
    /// The full two-phase search (no prediction yet, or the focus map is off).
    Search,
    /// The dish's focus plane, confirmed by the 3-frame check.
    Map {
        /// The z the plane predicted, um.
        predicted_um: f64,
    },
    /// The plane's prediction failed its check; the full search ran.
    SearchAfterCheck {
        /// The z the plane predicted, um.
        predicted_um: f64,
        /// Why the check failed.
        why: String,
    },
}

impl FocusSource {
    /// A short word for tables: search, map, search-after-check.
    pub fn word(&self) -> &'static str {
        match self {
            Self::Search => "search",
            Self::Map { .. } => "map",
            Self::SearchAfterCheck { .. } => "search-after-check",
        }
    }

    /// The plane's prediction, when there was one.
    pub fn predicted_um(&self) -> Option<f64> {
        match self {
            Self::Search => None,
            Self::Map { predicted_um } | Self::SearchAfterCheck { predicted_um, .. } => Some(*predicted_um),
        }
    }
}

impl FieldSearch {
    /// One line for a person: "field 0 at (0, 0) um: focused at z 4012.3 um, 0 embryos".
    pub fn describe(&self) -> String {
        let focus = match &self.focus {
            Ok(z) => format!("focused at z {z:.1} um"),
            Err(why) => why.clone(),
        };
        let found = match self.embryos {
            Some(n) => format!(", {n} embryo{} detected", if n == 1 { "" } else { "s" }),
            None => String::new(),
        };
        format!(
            "field {} at ({:.0}, {:.0}) um: {focus}{found}",
            self.field, self.stage_um[0], self.stage_um[1]
        )
    }
}

/// The end of a whole job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobReport {
    /// One row per embryo (and per field that failed before detection).
    pub rows: Vec<EmbryoReport>,
    /// Every field visited, in order, with what was found there.
    pub searched: Vec<FieldSearch>,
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
    /// True when every row was injected or deliberately skipped, at least
    /// one embryo was found, and the run did not stop early.
    pub fn all_ok(&self) -> bool {
        !self.safe_stopped && !self.nothing_found() && self.rows.iter().all(|r| !r.outcome.is_failure())
    }

    /// True when the job ran to its end and no field showed an embryo: a
    /// job with nothing to do. A job that stopped early says why instead.
    pub fn nothing_found(&self) -> bool {
        !self.safe_stopped && self.searched.iter().all(|f| f.embryos.unwrap_or(0) == 0)
    }

    /// "no embryos found: searched ..." naming every field visited, when
    /// [`JobReport::nothing_found`]; `None` otherwise.
    pub fn nothing_found_line(&self) -> Option<String> {
        if !self.nothing_found() {
            return None;
        }
        if self.searched.is_empty() {
            return Some("no embryos found: no field of view was searched".into());
        }
        let fields: Vec<String> = self.searched.iter().map(FieldSearch::describe).collect();
        Some(format!(
            "no embryos found: searched {} field{} of view ({})",
            self.searched.len(),
            if self.searched.len() == 1 { "" } else { "s" },
            fields.join("; ")
        ))
    }

    /// How many embryos were injected.
    pub fn injected(&self) -> usize {
        self.rows.iter().filter(|r| r.injected).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(searched: Vec<FieldSearch>, rows: Vec<EmbryoReport>) -> JobReport {
        JobReport {
            rows,
            searched,
            safe_stopped: false,
            stop_reason: None,
            elapsed_ns: 0,
            focus_curves: Vec::new(),
        }
    }

    #[test]
    fn an_empty_dish_is_a_failure_that_says_what_was_searched() {
        let empty = report(
            vec![
                FieldSearch {
                    field: 0,
                    stage_um: [0.0, 0.0],
                    focus: Ok(4012.34),
                    focus_source: Some(FocusSource::Search),
                    embryos: Some(0),
                },
                FieldSearch {
                    field: 1,
                    stage_um: [3000.0, 0.0],
                    focus: Err("no focus: flat".into()),
                    focus_source: None,
                    embryos: None,
                },
            ],
            vec![],
        );
        assert!(!empty.all_ok(), "nothing to do is not a success");
        let line = empty.nothing_found_line().expect("said");
        assert!(
            line.starts_with("no embryos found: searched 2 fields of view"),
            "{line}"
        );
        assert!(
            line.contains("field 0 at (0, 0) um: focused at z 4012.3 um, 0 embryos detected"),
            "{line}"
        );
        assert!(line.contains("field 1 at (3000, 0) um: no focus: flat"), "{line}");
        assert!(report(vec![], vec![]).nothing_found_line().is_some());
        // Stopped before detection (say at tip-to-focus): the stop is the
        // story, not an empty dish.
        let stopped = JobReport {
            safe_stopped: true,
            stop_reason: Some("tip-to-focus: no focus".into()),
            ..report(empty.searched.clone(), vec![])
        };
        assert!(!stopped.all_ok());
        assert!(stopped.nothing_found_line().is_none());

        let mut row = EmbryoReport::new(1, 0);
        row.outcome = Outcome::Injected;
        row.injected = true;
        let one = report(
            vec![FieldSearch {
                field: 0,
                stage_um: [0.0, 0.0],
                focus: Ok(1.0),
                focus_source: Some(FocusSource::Search),
                embryos: Some(1),
            }],
            vec![row.clone()],
        );
        assert!(one.all_ok() && one.nothing_found_line().is_none());
        row.outcome = Outcome::Unverified {
            reason: "tip not seen".into(),
        };
        row.injected = false;
        let blind = report(one.searched.clone(), vec![row]);
        assert!(!blind.all_ok(), "a shot with the tip unseen is not a success");
        assert_eq!(blind.injected(), 0);
    }
}
