//! Every setting of the sequence, with the rig's defaults (RIG.md), in one
//! validated struct the binary fills from the command line or a rig file:
//! the whole job in [`JobConfig`], the pipette's geometry in
//! [`PipetteConfig`] (a rig file's `[pipette]` table) and the point inside
//! each embryo the sample goes to in [`Target`] (`[target]`, `run --target`).

use numfmt::Num;
use vision::DetectConfig;

use crate::autofocus::AutofocusConfig;
use crate::calibrate::Calibration;
use crate::error::ControlError;

/// Most embryos one job takes (`run`, the console, a rig file's job).
pub const MAX_EMBRYOS: usize = 200;
/// Finest focus step taken, um (the autofocus itself refuses finer).
const MIN_FINE_UM: f64 = 0.1;
/// Most frames one focus search may take.
const MAX_FRAME_BUDGET: usize = 1000;
/// Most servo corrections per target.
const MAX_SERVO_ITERATIONS: usize = 100;

/// Settings of a whole job.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JobConfig {
    /// Object-space pixel size, um/px.
    pub um_per_px: f64,
    /// Embryo detection settings.
    pub detect: DetectConfig,
    /// The stage positions (x, y um) of the fields of view to visit, in order.
    pub fields_um: Vec<[f64; 2]>,
    /// The lowest and highest focus z (um) the first field's search may use.
    pub focus_range_um: (f64, f64),
    /// Later fields search from this far below the previous focus.
    pub refocus_below_um: f64,
    /// Autofocus coarse step, um.
    pub coarse_um: f64,
    /// Autofocus fine step, um.
    pub fine_um: f64,
    /// Autofocus frame budget.
    pub focus_frame_budget: usize,
    /// Predict each new field's focus from the dish's focus plane (fitted
    /// to the fields focused so far) and check it with 3 frames one fine
    /// step apart; the full search runs only when the check fails.
    #[serde(default = "yes")]
    pub focus_map: bool,
    /// Measure how the image moves with the stage (two 250 um stage moves
    /// on the first field holding a whole embryo), keep every embryo seen
    /// as an obstacle for the other fields, and visit the fields on the
    /// pipette's side of each field before it: the shaft, which leaves the
    /// view low on that side, then passes only embryos already seen.
    #[serde(default = "yes")]
    pub dish_memory: bool,
    /// Coarse step of the tip's focus search (made with the objective), um.
    pub tip_coarse_um: f64,
    /// Fine step of the tip's focus search, um.
    pub tip_fine_um: f64,
    /// How far (um) above and below the sample's focus the tip's focus
    /// search looks for the tip (the pipette does not move during it).
    pub tip_search_um: (f64, f64),
    /// Size of the raised, blurred tip's halo, px: how far beyond the frame's
    /// edge the tip is parked for a field's autofocus.
    pub tip_roi_px: usize,
    /// Minimum template score for the tip to count as found.
    pub tip_min_score: f64,
    /// Search radius around the predicted tip when tracking, px.
    pub tip_track_radius_px: usize,
    /// Half-span of the calibration moves on each axis, um.
    pub calib_span_um: f64,
    /// Largest RMS residual (px) for an accepted calibration.
    pub calib_max_rms_px: f64,
    /// Largest offset drift (px) the per-embryo re-check corrects without recalibrating.
    pub recheck_max_px: f64,
    /// Largest residual (px) of a loaded calibration on its 3-point check,
    /// after the common offset is taken out (beyond it the map is refitted).
    pub calib_check_max_px: f64,
    /// The pipette's geometry in the image and its moves.
    pub pipette: PipetteConfig,
    /// Where in each embryo the sample goes.
    pub target: Target,
    /// A calibration an earlier run accepted (the rig file's
    /// `[calibration]`): checked against 3 fresh points before it is used,
    /// refitted only when the check fails.
    #[serde(default)]
    pub calibration: Option<Calibration>,
    /// Servo tolerance, px.
    pub servo_tol_px: f64,
    /// Most corrections per servo target.
    pub servo_max_iter: usize,
    /// Injection pressure, kPa.
    pub inject_pressure_kpa: f64,
    /// Injection duration, ms.
    pub inject_duration_ms: f64,
    /// Manipulator speed, um/s.
    pub manipulator_speed_um_s: f64,
    /// Largest simulated time one embryo may take, s.
    pub embryo_budget_s: f64,
    /// Stop after this many embryos have been injected (None: every embryo found).
    pub max_embryos: Option<usize>,
}

fn yes() -> bool {
    true
}

impl Default for JobConfig {
    fn default() -> Self {
        Self {
            um_per_px: 2.0,
            detect: DetectConfig::default(),
            fields_um: vec![[0.0, 0.0]],
            focus_range_um: (0.0, 3000.0),
            refocus_below_um: 400.0,
            coarse_um: 200.0,
            fine_um: 50.0,
            focus_frame_budget: 20,
            focus_map: true,
            dish_memory: true,
            tip_coarse_um: 200.0,
            tip_fine_um: 50.0,
            tip_search_um: (1500.0, 500.0),
            tip_roi_px: 160,
            tip_min_score: 0.5,
            tip_track_radius_px: 60,
            calib_span_um: 150.0,
            calib_max_rms_px: 2.0,
            recheck_max_px: 25.0,
            calib_check_max_px: 4.0,
            pipette: PipetteConfig::default(),
            target: Target::Yolk,
            calibration: None,
            servo_tol_px: 3.0,
            servo_max_iter: 6,
            inject_pressure_kpa: 100.0,
            inject_duration_ms: 100.0,
            manipulator_speed_um_s: 3000.0,
            embryo_budget_s: 30.0,
            max_embryos: None,
        }
    }
}

impl JobConfig {
    /// The search of the objective for the pipette tip's plane, with the
    /// sample in focus at `focus_z` um: from there upward (the tip starts
    /// above the dish) over `tip_search_um`, within the focus range.
    pub fn tip_focus_search(&self, focus_z: f64) -> AutofocusConfig {
        let (above, below) = self.tip_search_um;
        let (lo, hi) = self.focus_range_um;
        let mut cfg = AutofocusConfig::new((focus_z - below).max(lo), (focus_z + above).min(hi));
        // Not clamp: a focus outside the range leaves an empty window, which
        // the search refuses as a setting, where clamp would panic.
        cfg.start_um = focus_z.max(cfg.min_um).min(cfg.max_um);
        cfg.coarse_um = self.tip_coarse_um;
        cfg.fine_um = self.tip_fine_um;
        cfg.frame_budget = self.focus_frame_budget;
        // Scored by the tip's template match, which a blurred tip still
        // scores a little: a smaller rise than the sample's sharpness still
        // means the tip.
        cfg.min_rise = 0.02;
        cfg
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the setting and the rule.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |what: String| Err(ControlError::InvalidConfig { what });
        let positive = [
            ("um_per_px", self.um_per_px),
            ("coarse_um", self.coarse_um),
            ("fine_um", self.fine_um),
            ("tip_coarse_um", self.tip_coarse_um),
            ("tip_fine_um", self.tip_fine_um),
            ("calib_span_um", self.calib_span_um),
            ("calib_max_rms_px", self.calib_max_rms_px),
            ("recheck_max_px", self.recheck_max_px),
            ("servo_tol_px", self.servo_tol_px),
            ("calib_check_max_px", self.calib_check_max_px),
            ("inject_duration_ms", self.inject_duration_ms),
            ("manipulator_speed_um_s", self.manipulator_speed_um_s),
            ("embryo_budget_s", self.embryo_budget_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be a positive number, got {}", Num(v)));
            }
        }
        let finite = [
            ("refocus_below_um", self.refocus_below_um),
            ("inject_pressure_kpa", self.inject_pressure_kpa),
            ("tip_search_um.0", self.tip_search_um.0),
            ("tip_search_um.1", self.tip_search_um.1),
        ];
        for (name, v) in finite {
            if !v.is_finite() || v < 0.0 {
                return bad(format!("{name} must be a finite number >= 0, got {}", Num(v)));
            }
        }
        // One pixel size: the detector's copy must be the job's, or the
        // sizes it accepts and the servo's distances disagree.
        if self.detect.um_per_px != self.um_per_px {
            return bad(format!(
                "detect.um_per_px {} differs from um_per_px {}: the pixel size is set once (a rig file's optics.um_per_px)",
                Num(self.detect.um_per_px),
                Num(self.um_per_px)
            ));
        }
        self.pipette.validate()?;
        if let Some(c) = &self.calibration {
            let m = &c.map;
            let finite = m.a.iter().flatten().chain(m.t.iter()).all(|v| v.is_finite());
            if !finite || m.to_um([0.0, 0.0]).is_none() || m.px_per_um() < 1e-9 {
                return bad("calibration: the map is not finite and invertible".into());
            }
        }
        let (lo, hi) = self.focus_range_um;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad(format!(
                "focus_range_um must be (low, high) with low < high, got ({}, {})",
                Num(lo),
                Num(hi)
            ));
        }
        for (name, v) in [("fine_um", self.fine_um), ("tip_fine_um", self.tip_fine_um)] {
            if v < MIN_FINE_UM {
                return bad(format!(
                    "{name} must be at least {MIN_FINE_UM} um, got {}",
                    Num(v)
                ));
            }
        }
        if self.fine_um > self.coarse_um || self.tip_fine_um > self.tip_coarse_um {
            return bad("the fine focus steps must not exceed the coarse ones".into());
        }
        let counts = [
            ("focus_frame_budget", self.focus_frame_budget, 3, MAX_FRAME_BUDGET),
            ("servo_max_iter", self.servo_max_iter, 1, MAX_SERVO_ITERATIONS),
            ("max_embryos", self.max_embryos.unwrap_or(1), 1, MAX_EMBRYOS),
        ];
        for (name, n, lo, hi) in counts {
            if !(lo..=hi).contains(&n) {
                return bad(format!("{name} must be between {lo} and {hi}, got {n}"));
            }
        }
        if !(0.0..=1.0).contains(&self.tip_min_score) {
            return bad(format!(
                "tip_min_score must be in [0, 1], got {}",
                Num(self.tip_min_score)
            ));
        }
        if self.tip_roi_px < 16 || self.tip_track_radius_px == 0 {
            return bad("tip_roi_px must be >= 16 and tip_track_radius_px >= 1".into());
        }
        if self.fields_um.is_empty() {
            return bad("fields_um names no field of view".into());
        }
        if self.fields_um.iter().flatten().any(|v| !v.is_finite()) {
            return bad("a field position is not a finite number".into());
        }
        Ok(())
    }
}

/// The point inside an embryo where the sample is deposited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Target {
    /// The yolk's centre: the paper's deposit site (the default).
    #[default]
    Yolk,
    /// The cell (blastodisc) at the animal pole, as for CRISPR reagents.
    Cell,
    /// The centre of the chorion's ellipse (the paper's image target).
    Center,
}

impl Target {
    /// Every target, in the order the command line lists them.
    pub const ALL: [Target; 3] = [Target::Yolk, Target::Cell, Target::Center];

    /// The name used on the command line, in rig files and in the table.
    pub fn name(self) -> &'static str {
        match self {
            Target::Yolk => "yolk",
            Target::Cell => "cell",
            Target::Center => "center",
        }
    }

    /// The target named `s` (`centre` is accepted for `center`).
    pub fn parse(s: &str) -> Option<Target> {
        match s.trim().to_ascii_lowercase().as_str() {
            "yolk" => Some(Target::Yolk),
            "cell" => Some(Target::Cell),
            "center" | "centre" => Some(Target::Center),
            _ => None,
        }
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The edge of the frame the pipette comes in from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EntrySide {
    /// From the right (+x), as in the paper's rig.
    #[default]
    Right,
    /// From the left (-x).
    Left,
    /// From the top (-y).
    Top,
    /// From the bottom (+y).
    Bottom,
}

impl EntrySide {
    /// The name used in rig files.
    pub fn name(self) -> &'static str {
        match self {
            EntrySide::Right => "right",
            EntrySide::Left => "left",
            EntrySide::Top => "top",
            EntrySide::Bottom => "bottom",
        }
    }

    /// The unit vector in the image pointing out of the frame through this edge.
    pub fn outward(self) -> (f64, f64) {
        match self {
            EntrySide::Right => (1.0, 0.0),
            EntrySide::Left => (-1.0, 0.0),
            EntrySide::Top => (0.0, -1.0),
            EntrySide::Bottom => (0.0, 1.0),
        }
    }
}

/// The pipette's geometry in the image and how it moves: the settings of a
/// rig file's `[pipette]` table (same names).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PipetteConfig {
    /// Direction from the tip back up the shaft, in the image, degrees from
    /// +x towards +y (0: the shaft lies to the right of its tip).
    pub axis_deg: f64,
    /// The frame edge the shaft comes in from; `axis_deg` must point within
    /// 90 degrees of it.
    pub entry: EntrySide,
    /// How far above the working plane (um) the tip travels clear of the embryos.
    pub lift_um: f64,
    /// The shaft's elevation above the dish, degrees (0 < e < 90): the
    /// pipette's shape for clearance. An embryo whose neighbour lies under
    /// the shaft on the way in is skipped, and the tip comes down onto an
    /// approach point along the shaft's line when no embryo of the field is
    /// in the way. Set it to the real pipette's.
    pub elevation_deg: f64,
    /// Distance (px) outside the chorion of the approach point, where the
    /// tip is lowered and the servo takes it before penetrating.
    pub approach_margin_px: f64,
    /// Step (um) along the insertion line while penetrating, the tip
    /// tracked after each; `None` (the default): one stroke from the
    /// approach point to the target. The servo at the target corrects
    /// either way; the frames along the way are only logged, and a single
    /// stroke dents the chorion less than a slow push.
    pub penetrate_step_um: Option<f64>,
    /// Manipulator speed (um/s) from the approach point in through the
    /// chorion and back out; `None`: the travel speed.
    pub penetrate_speed_um_s: Option<f64>,
    /// How fast the shank's radius grows up from the tip, um per um: the
    /// clearance model widens the shaft by this, so glass a millimetre up
    /// (tens of um thick) keeps clear of embryos the tip's clearance alone
    /// would graze. 0.01 is a needle 40 um across 2 mm up from a 10 um tip.
    #[serde(default = "default_shank_taper")]
    pub shank_taper: f64,
}

fn default_shank_taper() -> f64 {
    0.01
}

impl Default for PipetteConfig {
    fn default() -> Self {
        Self {
            axis_deg: 0.0,
            entry: EntrySide::Right,
            lift_um: 800.0,
            elevation_deg: 30.0,
            approach_margin_px: 30.0,
            penetrate_step_um: None,
            penetrate_speed_um_s: None,
            shank_taper: default_shank_taper(),
        }
    }
}

impl PipetteConfig {
    /// The unit vector from the tip back up the shaft, in the image.
    pub fn axis(&self) -> (f64, f64) {
        let a = self.axis_deg.to_radians();
        (a.cos(), a.sin())
    }

    /// The pipette as the clearance model sees it.
    pub fn shaft(&self) -> crate::geometry::Shaft {
        crate::geometry::Shaft {
            axis: self.axis(),
            elevation_deg: self.elevation_deg,
            taper: self.shank_taper,
        }
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the key (`pipette.<name>`) and the rule.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |what: String| Err(ControlError::InvalidConfig { what });
        if !self.axis_deg.is_finite() {
            return bad(format!(
                "pipette.axis_deg must be a finite number, got {}",
                Num(self.axis_deg)
            ));
        }
        for (name, v) in [
            ("pipette.lift_um", self.lift_um),
            ("pipette.approach_margin_px", self.approach_margin_px),
        ] {
            if !v.is_finite() || v < 0.0 {
                return bad(format!("{name} must be a finite number >= 0, got {}", Num(v)));
            }
        }
        if !(self.shank_taper.is_finite() && (0.0..=1.0).contains(&self.shank_taper)) {
            return bad(format!(
                "pipette.shank_taper must be between 0 and 1 (um of radius per um), got {}",
                Num(self.shank_taper)
            ));
        }
        if !(self.elevation_deg.is_finite() && self.elevation_deg > 0.0 && self.elevation_deg < 90.0) {
            return bad(format!(
                "pipette.elevation_deg must be between 0 and 90 degrees, got {}",
                Num(self.elevation_deg)
            ));
        }
        if let Some(v) = self.penetrate_step_um {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!(
                    "pipette.penetrate_step_um must be a positive number, got {}",
                    Num(v)
                ));
            }
        }
        if let Some(v) = self.penetrate_speed_um_s {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!(
                    "pipette.penetrate_speed_um_s must be a positive number, got {}",
                    Num(v)
                ));
            }
        }
        let (ax, ay) = self.axis();
        let (ox, oy) = self.entry.outward();
        if ax * ox + ay * oy <= 1e-9 {
            return bad(format!(
                "pipette.axis_deg {} points away from pipette.entry = \"{}\": the shaft must come in \
                 through that edge (within 90 degrees of it)",
                Num(self.axis_deg),
                self.entry.name()
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        JobConfig::default().validate().expect("defaults valid");
        let cases: Vec<(JobConfig, &str)> = vec![
            (
                JobConfig {
                    um_per_px: -2.0,
                    ..JobConfig::default()
                },
                "um_per_px",
            ),
            (
                JobConfig {
                    focus_range_um: (10.0, 5.0),
                    ..JobConfig::default()
                },
                "focus_range_um",
            ),
            (
                JobConfig {
                    um_per_px: 2.5,
                    ..JobConfig::default()
                },
                "detect.um_per_px 2 differs from um_per_px 2.5",
            ),
            (
                JobConfig {
                    fine_um: 500.0,
                    ..JobConfig::default()
                },
                "fine",
            ),
            (
                JobConfig {
                    fields_um: vec![],
                    ..JobConfig::default()
                },
                "fields_um",
            ),
            (
                JobConfig {
                    servo_tol_px: f64::NAN,
                    ..JobConfig::default()
                },
                "servo_tol_px",
            ),
            (
                JobConfig {
                    tip_min_score: 2.0,
                    ..JobConfig::default()
                },
                "tip_min_score",
            ),
            (
                JobConfig {
                    pipette: PipetteConfig {
                        approach_margin_px: -1.0,
                        ..PipetteConfig::default()
                    },
                    ..JobConfig::default()
                },
                "pipette.approach_margin_px",
            ),
            (
                JobConfig {
                    pipette: PipetteConfig {
                        axis_deg: 180.0,
                        ..PipetteConfig::default()
                    },
                    ..JobConfig::default()
                },
                "pipette.entry",
            ),
        ];
        for (cfg, word) in cases {
            let err = cfg.validate().expect_err("invalid");
            assert!(err.to_string().contains(word), "{err} lacks {word}");
        }
    }

    #[test]
    fn steps_and_counts_outside_their_range_are_refused() {
        let cases: Vec<(JobConfig, &str)> = vec![
            (
                JobConfig {
                    fine_um: 1e-300,
                    ..JobConfig::default()
                },
                "fine_um must be at least 0.1 um, got 1e-300",
            ),
            (
                JobConfig {
                    tip_fine_um: 0.01,
                    ..JobConfig::default()
                },
                "tip_fine_um must be at least 0.1 um, got 0.01",
            ),
            (
                JobConfig {
                    focus_frame_budget: 1_000_000,
                    ..JobConfig::default()
                },
                "focus_frame_budget must be between 3 and 1000, got 1000000",
            ),
            (
                JobConfig {
                    servo_max_iter: 100_000,
                    ..JobConfig::default()
                },
                "servo_max_iter must be between 1 and 100",
            ),
            (
                JobConfig {
                    max_embryos: Some(0),
                    ..JobConfig::default()
                },
                "max_embryos must be between 1 and 200, got 0",
            ),
            (
                JobConfig {
                    max_embryos: Some(100_000_000),
                    ..JobConfig::default()
                },
                "max_embryos must be between 1 and 200, got 100000000",
            ),
        ];
        for (cfg, want) in cases {
            let err = cfg.validate().expect_err("invalid").to_string();
            assert!(err.contains(want), "{err} lacks {want}");
        }
        let edge = JobConfig {
            fine_um: 0.1,
            tip_fine_um: 0.1,
            max_embryos: Some(MAX_EMBRYOS),
            ..JobConfig::default()
        };
        edge.validate().expect("the limits themselves are taken");
    }

    #[test]
    fn huge_and_tiny_values_are_echoed_in_a_few_characters() {
        let cases: Vec<(JobConfig, &str)> = vec![
            (
                JobConfig {
                    fine_um: -1e-300,
                    ..JobConfig::default()
                },
                "fine_um must be a positive number, got -1e-300",
            ),
            (
                JobConfig {
                    pipette: PipetteConfig {
                        lift_um: -1e308,
                        ..PipetteConfig::default()
                    },
                    ..JobConfig::default()
                },
                "pipette.lift_um must be a finite number >= 0, got -1e308",
            ),
            (
                JobConfig {
                    focus_range_um: (1e300, 1e-300),
                    ..JobConfig::default()
                },
                "got (1e300, 1e-300)",
            ),
            (
                JobConfig {
                    tip_min_score: 1e200,
                    ..JobConfig::default()
                },
                "got 1e200",
            ),
        ];
        for (cfg, want) in cases {
            let err = cfg.validate().expect_err("invalid").to_string();
            assert!(err.contains(want), "{err} lacks {want}");
            assert!(err.len() < 120, "{} characters: {err}", err.len());
        }
    }

    #[test]
    fn targets_and_entry_sides_read_and_write_by_name() {
        for t in Target::ALL {
            assert_eq!(Target::parse(t.name()), Some(t));
        }
        assert_eq!(Target::parse("Centre"), Some(Target::Center));
        assert_eq!(Target::parse("heart"), None);
        assert_eq!(
            JobConfig::default().target,
            Target::Yolk,
            "the paper's deposit site"
        );
        let cfg = JobConfig {
            target: Target::Cell,
            pipette: PipetteConfig {
                axis_deg: 180.0,
                entry: EntrySide::Left,
                ..PipetteConfig::default()
            },
            ..JobConfig::default()
        };
        cfg.validate()
            .expect("a pipette from the left pointing left is valid");
        let v = serde_json::to_value(&cfg).expect("json");
        assert_eq!(v["target"], "cell");
        assert_eq!(v["pipette"]["entry"], "left");
        let back: JobConfig = serde_json::from_value(v).expect("reads back");
        assert_eq!(back, cfg);
    }
}
