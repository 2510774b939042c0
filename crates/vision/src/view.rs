//! Borrowed, strided 8-bit mono images and their regions of interest.

use crate::VisionError;

/// An axis-aligned rectangle in pixels: top-left corner and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Rect {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl Rect {
    /// A rectangle from its corner and size.
    pub const fn new(x: usize, y: usize, width: usize, height: usize) -> Self {
        Self { x, y, width, height }
    }
}

/// An 8-bit mono image borrowed from a byte slice, with a row stride.
///
/// Row `y` starts at byte `y * stride`; only the first `width` bytes of a
/// row are pixels. The last row needs only `width` bytes, so a sub-view of
/// a larger frame borrows exactly the bytes it spans.
#[derive(Debug, Clone, Copy)]
pub struct ImageView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> ImageView<'a> {
    /// A view of `width x height` pixels with rows `stride` bytes apart.
    ///
    /// # Errors
    /// [`VisionError::BadStride`] when `stride < width`, and
    /// [`VisionError::BufferTooSmall`] when `data` cannot hold the rows.
    pub fn new(data: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self, VisionError> {
        if stride < width {
            return Err(VisionError::BadStride { width, stride });
        }
        let needed = if height == 0 {
            0
        } else {
            (height - 1) * stride + width
        };
        if data.len() < needed {
            return Err(VisionError::BufferTooSmall {
                len: data.len(),
                width,
                height,
                stride,
            });
        }
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// A view of a tightly packed buffer (`stride == width`).
    ///
    /// # Errors
    /// As [`ImageView::new`].
    pub fn packed(data: &'a [u8], width: usize, height: usize) -> Result<Self, VisionError> {
        Self::new(data, width, height, width)
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes from the start of one row to the start of the next.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// True when the view has no pixels.
    pub fn is_empty(&self) -> bool {
        self.width == 0 || self.height == 0
    }

    /// The pixels of row `y` (exactly `width` bytes).
    ///
    /// # Panics
    /// When `y >= height`; callers iterate over `0..height()`.
    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }

    /// The pixel at column `x`, row `y`, or `None` outside the view.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> Option<u8> {
        if x < self.width && y < self.height {
            Some(self.data[y * self.stride + x])
        } else {
            None
        }
    }

    /// Iterates over the rows, top to bottom.
    pub fn rows(&self) -> impl Iterator<Item = &'a [u8]> + '_ {
        (0..self.height).map(move |y| self.row(y))
    }

    /// A region of interest of this view, sharing its bytes.
    ///
    /// # Errors
    /// [`VisionError::RegionOutside`] when the rectangle leaves the view.
    pub fn sub(&self, x: usize, y: usize, width: usize, height: usize) -> Result<ImageView<'a>, VisionError> {
        self.sub_rect(Rect::new(x, y, width, height))
    }

    /// As [`ImageView::sub`], with a [`Rect`].
    ///
    /// # Errors
    /// [`VisionError::RegionOutside`] when the rectangle leaves the view.
    pub fn sub_rect(&self, rect: Rect) -> Result<ImageView<'a>, VisionError> {
        let fits_x = rect
            .x
            .checked_add(rect.width)
            .is_some_and(|end| end <= self.width);
        let fits_y = rect
            .y
            .checked_add(rect.height)
            .is_some_and(|end| end <= self.height);
        if !fits_x || !fits_y {
            return Err(VisionError::RegionOutside {
                rect,
                width: self.width,
                height: self.height,
            });
        }
        if rect.width == 0 || rect.height == 0 {
            return Ok(ImageView {
                data: &[],
                width: rect.width,
                height: rect.height,
                stride: self.stride,
            });
        }
        let start = rect.y * self.stride + rect.x;
        let end = start + (rect.height - 1) * self.stride + rect.width;
        Ok(ImageView {
            data: &self.data[start..end],
            width: rect.width,
            height: rect.height,
            stride: self.stride,
        })
    }

    /// The part of `rect` that lies inside the view, as a sub-view.
    pub fn clipped(&self, rect: Rect) -> ImageView<'a> {
        let x = rect.x.min(self.width);
        let y = rect.y.min(self.height);
        let w = rect.width.min(self.width - x);
        let h = rect.height.min(self.height - y);
        // Inside by construction.
        match self.sub(x, y, w, h) {
            Ok(v) => v,
            Err(_) => ImageView {
                data: &[],
                width: 0,
                height: 0,
                stride: self.stride,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_view_reads_the_parent_bytes() {
        let data: Vec<u8> = (0..=255).collect(); // 16 x 16
        let v = ImageView::packed(&data, 16, 16).expect("fits");
        let roi = v.sub(3, 2, 4, 5).expect("inside");
        assert_eq!(roi.row(0), &[35, 36, 37, 38]);
        assert_eq!(roi.get(3, 4), Some(6 * 16 + 6));
        assert_eq!(roi.get(4, 0), None);
        let nested = roi.sub(1, 1, 2, 2).expect("inside");
        assert_eq!(nested.row(1), &[4 * 16 + 4, 4 * 16 + 5]);
    }

    #[test]
    fn refuses_short_buffers_and_outside_regions() {
        let data = vec![0u8; 10];
        assert!(matches!(
            ImageView::new(&data, 4, 3, 4),
            Err(VisionError::BufferTooSmall { .. })
        ));
        assert!(matches!(
            ImageView::new(&data, 4, 2, 3),
            Err(VisionError::BadStride { .. })
        ));
        // The last row needs only `width` bytes.
        let v = ImageView::new(&data, 2, 3, 4).expect("fits");
        assert!(matches!(
            v.sub(1, 1, 2, 1),
            Err(VisionError::RegionOutside { .. })
        ));
        assert!(matches!(
            v.sub(usize::MAX, 0, 2, 1),
            Err(VisionError::RegionOutside { .. })
        ));
    }

    #[test]
    fn clipped_keeps_the_inside_part() {
        let data = vec![7u8; 100];
        let v = ImageView::packed(&data, 10, 10).expect("fits");
        let c = v.clipped(Rect::new(8, 5, 10, 10));
        assert_eq!((c.width(), c.height()), (2, 5));
        let none = v.clipped(Rect::new(20, 20, 5, 5));
        assert!(none.is_empty());
    }
}
