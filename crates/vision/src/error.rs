//! The error type shared by every algorithm in the crate.

use crate::Rect;
use thiserror::Error;

/// Why a vision call could not give an answer.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum VisionError {
    /// The pixel buffer is too short for the width, height and stride given.
    #[error("buffer of {len} bytes is too small for {width}x{height} with stride {stride}")]
    BufferTooSmall {
        /// Length of the buffer in bytes.
        len: usize,
        /// Requested width in pixels.
        width: usize,
        /// Requested height in pixels.
        height: usize,
        /// Requested row stride in bytes.
        stride: usize,
    },
    /// A stride smaller than the width.
    #[error("stride {stride} is smaller than the width {width}")]
    BadStride {
        /// Requested width in pixels.
        width: usize,
        /// Requested row stride in bytes.
        stride: usize,
    },
    /// A region that does not lie inside the image.
    #[error("region {rect:?} is outside the {width}x{height} image")]
    RegionOutside {
        /// The requested region.
        rect: Rect,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// A parameter outside its allowed range; `what` names it and says why.
    #[error("invalid parameter: {what}")]
    InvalidParameter {
        /// Which parameter, and the rule it broke.
        what: String,
    },
    /// The points given cannot define an ellipse (too few, collinear, or a hyperbola).
    #[error("no ellipse fits: {reason}")]
    DegenerateFit {
        /// Why the fit failed.
        reason: &'static str,
    },
}
