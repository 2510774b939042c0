//! The tables that say what the rig is, beyond its devices: `[pipette]`
//! (how the pipette enters the image and moves), `[target]` (where the
//! sample goes) and `[stage]` (what moves the dish), as written in the file
//! and as validated.

use serde::Deserialize;

use control::{EntrySide, Target};

use super::exact;

/// The `[pipette]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipetteSection {
    /// The image edge the pipette comes in from.
    pub entry: EntrySide,
    /// The shaft's angle in the image away from straight in, degrees
    /// (positive turns it clockwise on the screen).
    pub angle_deg: f64,
    /// How far the pipette is raised to travel clear of the embryos, um.
    pub lift_um: f64,
    /// The shaft's elevation above the dish, degrees (the real pipette's).
    pub elevation_deg: f64,
    /// How far outside the chorion the tip stops before it goes in, um.
    pub approach_margin_um: f64,
    /// The step along the insertion line while penetrating, um; absent:
    /// one stroke from the approach point to the target.
    pub penetration_step_um: Option<f64>,
    /// How fast the shank's radius grows up from the tip, um per um (the
    /// clearance model's shaft widens by it).
    pub shank_taper: f64,
}

impl Default for PipetteSection {
    fn default() -> Self {
        Self {
            entry: EntrySide::Right,
            angle_deg: 0.0,
            lift_um: 800.0,
            elevation_deg: 30.0,
            approach_margin_um: 60.0,
            penetration_step_um: None,
            shank_taper: control::PipetteConfig::default().shank_taper,
        }
    }
}

impl PipetteSection {
    /// The direction from the tip back along the pipette in the image, degrees.
    pub fn axis_deg(&self) -> f64 {
        let (x, y) = self.entry.outward();
        y.atan2(x).to_degrees().rem_euclid(360.0) + self.angle_deg
    }
}

/// The `[target]` table.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetSection {
    /// Where the sample goes.
    pub region: Target,
}

/// What moves the dish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageKind {
    /// Nothing: one field of view.
    #[default]
    Fixed,
    /// The operator, prompted before each field.
    Manual,
    /// The x and y axes of a second MP-285 (or an MPC-200 in its protocol).
    Mp285,
}

/// The `[stage]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageSection {
    /// What moves the dish.
    pub kind: StageKind,
    /// Manual: how many fields the operator will bring into view.
    pub fields: Option<usize>,
    /// Mp285: the stage positions (x, y um) of the fields to visit, in order.
    #[serde(deserialize_with = "exact::points")]
    pub fields_um: Option<Vec<[f64; 2]>>,
    /// Mp285: the controller's serial port.
    pub port: Option<String>,
    /// Mp285: its baud rate.
    pub baud: u32,
    /// Mp285: +1 or -1 per axis (x, y).
    #[serde(deserialize_with = "exact::array")]
    pub axis_sign: [i8; 2],
    /// Mp285: allowed travel of x, (min, max) um, controller coordinates.
    #[serde(deserialize_with = "exact::array")]
    pub envelope_x_um: [f64; 2],
    /// Mp285: allowed travel of y.
    #[serde(deserialize_with = "exact::array")]
    pub envelope_y_um: [f64; 2],
    /// Mp285: speed, um/s.
    pub speed_um_s: f64,
}

impl Default for StageSection {
    fn default() -> Self {
        Self {
            kind: StageKind::Fixed,
            fields: None,
            fields_um: None,
            port: None,
            baud: 9600,
            axis_sign: [1, 1],
            envelope_x_um: [-12_500.0, 12_500.0],
            envelope_y_um: [-12_500.0, 12_500.0],
            speed_um_s: 3_000.0,
        }
    }
}

impl StageSection {
    /// The fields of view the job visits, in stage coordinates.
    pub fn fields_um(&self) -> Vec<[f64; 2]> {
        match self.kind {
            StageKind::Fixed => vec![[0.0, 0.0]],
            StageKind::Manual => vec![[0.0, 0.0]; self.fields.unwrap_or(1)],
            StageKind::Mp285 => self.fields_um.clone().unwrap_or_else(|| vec![[0.0, 0.0]]),
        }
    }
}

/// Keys that moved or became computed, with what to write instead.
pub(crate) const MOVED: &[(&str, &str)] = &[
    (
        "optics.depth_of_field_um",
        "is computed from optics.na, optics.magnification and optics.wavelength_um; remove it",
    ),
    (
        "injection.depth_um",
        "moved: the depth follows from [target]; the step is pipette.penetration_step_um",
    ),
];
