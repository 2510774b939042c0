//! Image algorithms for the microinjection rig, on borrowed 8-bit views.
//!
//! This crate does no I/O, starts no threads and reads no clock: the same
//! bytes in give the same numbers out on every machine. Every algorithm
//! takes an [`ImageView`], a strided borrow of a camera frame; a region of
//! interest is a sub-view made with [`ImageView::sub`], without a copy.
//!
//! - [`focus`]: Brenner, Tenengrad, normalised variance, variance of the
//!   Laplacian, exact integer sums (AVX-512 kernels where the CPU has them).
//! - [`threshold`]: OpenCV's `adaptiveThreshold` MEAN_C, bit for bit, at a
//!   cost independent of the block size.
//! - [`detect`]: every whole embryo (chorion ellipse), its yolk and its cell
//!   cap, and apart from them the embryos cut by the border (obstacles only); the paper's own loop too ([`DetectMethod::Paper`]); each reported
//!   (block, param1) checked to give its ellipse back ([`reproduces_pair`]).
//! - [`tip`]: the pipette tip as the exact global maximum of the zero-mean
//!   NCC, found by bound-based pruning, with ambiguity reported.
//!
//! ```
//! use vision::ImageView;
//! let pixels = vec![0u8; 64 * 48];
//! let frame = ImageView::new(&pixels, 64, 48, 64).expect("buffer fits");
//! let roi = frame.sub(8, 8, 16, 16).expect("inside the frame");
//! assert_eq!((roi.width(), roi.height()), (16, 16));
//! ```
#![warn(missing_docs)]

pub mod contour;
pub mod detect;
pub mod ellipse;
mod error;
pub mod focus;
#[cfg(target_arch = "x86_64")]
mod focus_avx512;
pub mod ncc;
pub mod pyramid;
pub mod shaft;
#[cfg(test)]
mod testutil;
pub mod threshold;
#[cfg(target_arch = "x86_64")]
mod threshold_avx512;
pub mod tip;
mod view;
mod zncc;

pub use contour::{trace_outer_contours, Contour, ContourTracer};
pub use detect::{
    detect_embryos, reproduces_pair, DetectConfig, DetectMethod, Detector, Embryo, PairScratch, PaperRun,
    PartialEmbryo,
};
pub use ellipse::{fit_ellipse, Ellipse, PreparedEllipse};
pub use error::VisionError;
pub use focus::{brenner, focus_score, laplacian_variance, normalized_variance, tenengrad, FocusMetric};
pub use ncc::{match_map_size, match_template, match_template_into, match_template_zncc_into};
pub use shaft::{shaft_direction, ShaftSearch};
pub use threshold::{adaptive_threshold, adaptive_threshold_into, BoxSums, Thresholder};
pub use tip::{Rival, TipFinder, TipMatch, TipTemplate};
pub use view::{ImageView, Rect};
