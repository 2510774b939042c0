//! Camera frames owned by the caller and lent to the vision code.

use clock::Nanos;
use vision::{ImageView, VisionError};

/// An 8-bit mono frame, its buffer reused from grab to grab.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Frame {
    /// Packed pixels, `width * height` bytes, row by row.
    pub data: Vec<u8>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// When the frame was exposed, from the run's clock.
    pub t_ns: Nanos,
    /// Frame counter of the camera, from 0.
    pub seq: u64,
}

impl Frame {
    /// An empty frame; the first grab sizes it.
    pub fn new() -> Self {
        Self::default()
    }

    /// Resizes the buffer for `width x height`, keeping its allocation when it fits.
    pub fn reshape(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0);
    }

    /// The frame as a borrowed view for the vision code.
    ///
    /// # Errors
    /// When `data` is shorter than `width * height` (a backend bug).
    pub fn view(&self) -> Result<ImageView<'_>, VisionError> {
        ImageView::packed(&self.data, self.width, self.height)
    }
}
