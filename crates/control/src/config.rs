//! Every setting of the sequence, with the rig's defaults (RIG.md), in one
//! validated struct the binary fills from the command line or a rig file.

use numfmt::Num;
use vision::DetectConfig;

use crate::error::ControlError;

/// Most embryos one job takes (`run`, the console, a rig file's job).
pub const MAX_EMBRYOS: usize = 200;
/// Finest focus step taken, um (the autofocus itself refuses finer).
const MIN_FINE_UM: f64 = 0.1;
/// Most frames one focus search may take.
const MAX_FRAME_BUDGET: usize = 1000;
/// Most servo corrections per target.
const MAX_SERVO_ITERATIONS: usize = 100;

/// Where in an embryo the sample is deposited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Target {
    /// The yolk (the published rig's deposit site).
    #[default]
    Yolk,
    /// The cell (blastodisc) at the animal pole.
    Cell,
    /// The centre of the chorion's ellipse.
    Center,
}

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
    /// Pipette-focus coarse step along manipulator z, um.
    pub tip_coarse_um: f64,
    /// Pipette-focus fine step, um.
    pub tip_fine_um: f64,
    /// How far (um) the pipette-focus search may go down and up from the start z.
    pub tip_search_um: (f64, f64),
    /// Side of the square region around the tip scored for its sharpness, px.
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
    /// Direction from the tip back along the pipette, in the image, degrees
    /// (0 = towards +x: the pipette enters from the right).
    pub pipette_axis_deg: f64,
    /// Distance outside the chorion of the approach point, px.
    pub approach_margin_px: f64,
    /// Servo tolerance, px.
    pub servo_tol_px: f64,
    /// Most corrections per servo target.
    pub servo_max_iter: usize,
    /// Step along the insertion line while penetrating, um.
    pub penetrate_step_um: f64,
    /// Injection pressure, kPa.
    pub inject_pressure_kpa: f64,
    /// Injection duration, ms.
    pub inject_duration_ms: f64,
    /// Manipulator speed, um/s.
    pub manipulator_speed_um_s: f64,
    /// How far the pipette is raised (um) to travel clear of the embryos.
    pub lift_um: f64,
    /// Largest simulated time one embryo may take, s.
    pub embryo_budget_s: f64,
    /// Stop after this many embryos have been injected (None: every embryo found).
    pub max_embryos: Option<usize>,
    /// Where in each embryo the sample goes.
    #[serde(default)]
    pub target: Target,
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
            tip_coarse_um: 200.0,
            tip_fine_um: 50.0,
            tip_search_um: (1500.0, 500.0),
            tip_roi_px: 160,
            tip_min_score: 0.5,
            tip_track_radius_px: 60,
            calib_span_um: 150.0,
            calib_max_rms_px: 2.0,
            recheck_max_px: 25.0,
            pipette_axis_deg: 0.0,
            approach_margin_px: 30.0,
            servo_tol_px: 3.0,
            servo_max_iter: 6,
            penetrate_step_um: 150.0,
            inject_pressure_kpa: 100.0,
            inject_duration_ms: 100.0,
            manipulator_speed_um_s: 3000.0,
            lift_um: 800.0,
            embryo_budget_s: 30.0,
            max_embryos: None,
            target: Target::Yolk,
        }
    }
}

impl JobConfig {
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
            ("penetrate_step_um", self.penetrate_step_um),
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
            ("pipette_axis_deg", self.pipette_axis_deg),
            ("approach_margin_px", self.approach_margin_px),
            ("lift_um", self.lift_um),
            ("inject_pressure_kpa", self.inject_pressure_kpa),
            ("tip_search_um.0", self.tip_search_um.0),
            ("tip_search_um.1", self.tip_search_um.1),
        ];
        for (name, v) in finite {
            if !v.is_finite() || v < 0.0 && name != "pipette_axis_deg" {
                return bad(format!("{name} must be a finite number >= 0, got {}", Num(v)));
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
                    approach_margin_px: -1.0,
                    ..JobConfig::default()
                },
                "approach_margin_px",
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
                    lift_um: -1e308,
                    ..JobConfig::default()
                },
                "lift_um must be a finite number >= 0, got -1e308",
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
}
