//! Knobs of the simulated rig, including the faults other code is tested against.

use crate::devices::{check, SimError};

/// The pipette's elevation above the dish by default, degrees (a common
/// injection rig's angle).
pub const PIPETTE_ELEVATION_DEG: f64 = 30.0;
/// The elevations the simulator accepts, degrees: flatter, the shaft lies
/// in the dish; steeper, the pipette would hit the objective.
pub const PIPETTE_ELEVATION_RANGE_DEG: (f64, f64) = (5.0, 85.0);

/// How the simulated rig is built.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Target embryos in the dish (K, at most `MAX_EMBRYOS`); they are spread over fields of 1-2.
    pub embryos: usize,
    /// Probability that an embryo is dead (opaque).
    pub dead_fraction: f64,
    /// Probability that a field holds two embryos instead of one.
    pub two_per_field: f64,
    /// Probability that the two embryos of a field touch.
    pub touching: f64,
    /// Probability of a partial neighbour embryo at a field's border.
    pub partial_neighbours: f64,
    /// Whether a partial neighbour may also sit at the right border, the
    /// pipette's side, where the shaft passes over it (off by default: the
    /// top, bottom or left border only).
    pub partial_on_pipette_side: bool,
    /// Largest illumination gradient (brightest / darkest).
    pub max_gradient_ratio: f64,
    /// Vignetting at the frame corners (0-1).
    pub vignetting: f64,
    /// Probability that a glass-slide edge crosses the dish.
    pub glass_edge: f64,
    /// Dirt and bubble shadows in the dish.
    pub shadows: usize,
    /// Sensor noise sigma in grey levels.
    pub noise_sigma: f64,
    /// The manipulator's travel envelope, (min, max) um per axis in the
    /// controller's coordinates, checked by the MP-285 driver before any
    /// move is sent, as on a real rig (a rig file's `envelope_*_um`).
    pub envelope_um: [(f64, f64); 3],
    /// The pipette's elevation above the dish, degrees
    /// ([`PIPETTE_ELEVATION_RANGE_DEG`]): the slope its shaft rises at from
    /// the tip, which decides what the shaft passes over.
    pub pipette_elevation_deg: f64,
    /// Faults to inject.
    pub faults: SimFaults,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            embryos: 4,
            dead_fraction: 0.0,
            two_per_field: 0.4,
            touching: 0.5,
            partial_neighbours: 0.5,
            partial_on_pipette_side: false,
            max_gradient_ratio: 2.0,
            vignetting: 0.15,
            glass_edge: 0.2,
            shadows: 6,
            noise_sigma: 2.0,
            envelope_um: mp285::Config::default().envelope_um,
            pipette_elevation_deg: PIPETTE_ELEVATION_DEG,
            faults: SimFaults::default(),
        }
    }
}

impl SimOptions {
    /// Checks the options a simulated rig cannot be built from.
    ///
    /// # Errors
    /// A pipette elevation outside [`PIPETTE_ELEVATION_RANGE_DEG`] or not a number.
    pub fn validate(&self) -> Result<(), SimError> {
        check(
            "pipette",
            "elevation deg",
            self.pipette_elevation_deg,
            PIPETTE_ELEVATION_RANGE_DEG,
        )
    }
}

/// Faults the simulated rig commits on purpose, for testing the control loop.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimFaults {
    /// This field (index into `SimRig::fields_um`) cannot be brought into
    /// focus: its embryos lie beyond the focus drive's travel, so every frame
    /// is a featureless blur.
    pub unfocusable_field: Option<usize>,
    /// From this camera frame number on, the pipette has slipped in its holder
    /// and its tip is out of the view.
    pub tip_lost_after_frame: Option<u64>,
    /// MP-285 faults, armed once the driver has opened (N counts from then);
    /// e.g. `StallMove` on move 5 times the driver out mid-servo.
    pub mp285: Vec<mp285::sim::Fault>,
    /// Backlash and a non-linear distortion between the manipulator and the
    /// image: an affine calibration leaves a large residual.
    pub bad_calibration: bool,
    /// The tip cannot be seen while it is inside a chorion (a tip lost in
    /// dark yolk): the camera does not draw the pipette then.
    pub tip_hidden_inside: bool,
    /// The injector refuses this pulse (1-based), as a valve box that answers an error.
    pub injector_fails_on: Option<usize>,
}
