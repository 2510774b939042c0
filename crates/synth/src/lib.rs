//! Seeded synthetic microscope: what the rig's camera would see of a dish of
//! chorionated zebrafish embryos under a 4x bright-field objective.
//!
//! - [`Scene`] describes a field of view: [`EmbryoSpec`]s (chorion ring,
//!   perivitelline space, granular yolk, cell cap, dead or injected),
//!   [`Illumination`] (gradient, vignetting), an optional [`GlassEdge`],
//!   [`Shadow`] blobs, sensor noise and an optional [`Pipette`].
//!   [`Scene::random`] draws one from a seed and [`SceneOptions`].
//! - [`Renderer`] turns a scene into 8-bit mono frames at any defocus, fast:
//!   the sharp sample is cached, blur is a Gaussian-like running-sum filter
//!   whose cost does not depend on its width, and per-frame noise comes from
//!   the scene seed and the frame number.
//! - [`optics`] holds the defocus model (blur sigma and contrast against um).
//!
//! Sizes in a scene are pixels, drawn from physical sizes through
//! `um_per_px`, so other optics work too. This crate does no I/O and reads
//! no clock; the same seed gives the same bytes.
//!
//! ```
//! use synth::{render, Scene, SceneOptions};
//! let opts = SceneOptions { width: 320, height: 256, um_per_px: 8.0, embryos: 1, ..SceneOptions::default() };
//! let scene = Scene::random(7, &opts);
//! let (mut a, mut b) = (Vec::new(), Vec::new());
//! render(&scene, 0.0, &mut a);
//! render(&scene, 0.0, &mut b);
//! assert_eq!(a.len(), 320 * 256);
//! assert_eq!(a, b);
//! ```
#![warn(missing_docs)]

mod blur;
pub mod optics;
mod pipette;
mod renderer;
pub mod rng;
mod scene;
mod shade;

pub use pipette::{contacts, Contact};
pub use renderer::{render, Renderer};
pub use scene::{
    random_embryo, EmbryoSpec, GlassEdge, Illumination, Pipette, Region, Scene, SceneOptions, Shadow,
    DEPTH_OF_FIELD_UM,
};

#[cfg(test)]
mod tests;
