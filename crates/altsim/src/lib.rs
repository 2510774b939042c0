//! An independent microscope model for testing the vision on scenes it was
//! not tuned on. It shares no code and no formulas with `synth` (the
//! simulator's renderer): another defocus model, another pipette, other
//! light and another sensor.
//!
//! - **Optics** ([`optics`]): a point out of focus spreads into a uniform
//!   disc of radius `NA * |dz|` (a pillbox), with a diffraction core, and
//!   transparent structures gain phase contrast that flips sign across focus
//!   (transport of intensity). Fine texture vanishes a few micrometres from
//!   focus, so the Brenner peak is narrow, as on a real NA 0.1 objective.
//! - **Pipette** ([`Pipette`]): an exponential taper to a bevelled tip, glass
//!   walls with a phase profile, entering from any side ([`Side`]), with its
//!   own height above the focal plane.
//! - **Embryos** ([`Embryo`]): chorion membrane, a dark granular yolk with a
//!   dark outline placed anywhere in the chorion, and a blastodisc cap of
//!   cells pointing in any direction.
//! - **Light and sensor** ([`Lighting`], [`Sensor`]): a linear gradient up to
//!   3:1 and more, an off-centre hot spot, fourth-power vignetting; shot
//!   noise, read noise and fixed column offsets.
//! - **Truth** ([`Truth`]): the tip's apex, the chorion, yolk, cell and
//!   embryo-proper ellipses, and the z of focus.
//!
//! The API is the shape the simulated world needs from a renderer: a scene,
//! a pipette moved to a tip pixel and angle, frames at a defocus and frame
//! number into the caller's buffer, and truth queries. No I/O, no clock:
//! the same scene gives the same bytes.
//!
//! ```
//! use altsim::{Microscope, Pipette, Scene, SceneOptions, Side};
//! let opts = SceneOptions { width: 320, height: 256, um_per_px: 5.0, embryos: 1 };
//! let mut scene = Scene::random(7, &opts);
//! scene.pipette = Some(Pipette::from_side(Side::Left, (150.0, 100.0), -5.0));
//! let mut scope = Microscope::new(scene);
//! let mut frame = vec![0u8; 320 * 256];
//! scope.render_into(25.0, 0, &mut frame).expect("sized for the scene");
//! assert_eq!(scope.truth().tip_px, Some((150.0, 100.0)));
//! ```
#![warn(missing_docs)]

mod microscope;
pub mod optics;
mod raster;
pub mod rng;
mod scene;
mod sensor;
mod truth;

pub use microscope::{Microscope, RenderError};
pub use raster::Layer;
pub use scene::{
    random_embryo, Ellipse, Embryo, HotSpot, Lighting, Optics, Pipette, Scene, SceneOptions, Sensor, Side,
};
pub use truth::{EmbryoTruth, Truth};
