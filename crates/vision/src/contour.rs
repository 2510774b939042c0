//! Outer borders of the connected objects in a binary image.
//!
//! Objects are 8-connected sets of pixels equal to a chosen value (0 or 255
//! in a thresholded frame). Each object is found by a flood fill that also
//! measures its area and bounding box, so that objects of the wrong size are
//! dropped before any tracing; the rest have their outer border followed
//! with the border-following rule of Suzuki and Abe (1985), starting from the
//! object's first pixel in raster order. Holes are not traced.

use crate::VisionError;

/// The outer border of one object, as pixel coordinates in tracing order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Contour {
    /// Border pixels (x, y), counter-clockwise on screen (y down), no repeats at the end.
    pub points: Vec<(u32, u32)>,
    /// Number of pixels in the object.
    pub area: usize,
    /// Bounding box of the object: `(xmin, ymin, xmax, ymax)`, inclusive.
    pub bbox: (u32, u32, u32, u32),
}

impl Contour {
    /// Width and height of the bounding box in pixels.
    pub fn extent(&self) -> (u32, u32) {
        (self.bbox.2 - self.bbox.0 + 1, self.bbox.3 - self.bbox.1 + 1)
    }
}

/// Neighbour offsets in Suzuki–Abe order: east, then counter-clockwise on screen
/// (north-east is up-right, y down).
const DIRS: [(i32, i32); 8] = [
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// Reusable state for tracing: labels and the flood-fill stack.
#[derive(Debug, Default, Clone)]
pub struct ContourTracer {
    labels: Vec<u32>,
    stack: Vec<u32>,
}

impl ContourTracer {
    /// Empty scratch; it grows on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Outer borders of the objects of value `object` in the packed binary image.
    ///
    /// Only objects whose bounding box is at least `min_extent` pixels on its
    /// longer side and at most `max_extent` on both sides are traced; the
    /// others are counted but skipped. Contours are appended to `out` in
    /// raster order of their first pixel.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when `binary.len() != width * height`
    /// or the image has more than `u32::MAX` pixels.
    #[allow(clippy::too_many_arguments)] // the size gates are what make it fast
    pub fn trace_into(
        &mut self,
        binary: &[u8],
        width: usize,
        height: usize,
        object: u8,
        min_extent: usize,
        max_extent: usize,
        out: &mut Vec<Contour>,
    ) -> Result<(), VisionError> {
        if binary.len() != width * height || binary.len() >= u32::MAX as usize {
            return Err(VisionError::InvalidParameter {
                what: format!("binary image of {} bytes for {width}x{height}", binary.len()),
            });
        }
        self.labels.clear();
        self.labels.resize(binary.len(), 0);
        let mut next_label = 1u32;
        for start in 0..binary.len() {
            if binary[start] != object || self.labels[start] != 0 {
                continue;
            }
            let (area, bbox) = self.flood(binary, width, height, object, start, next_label);
            next_label = next_label.wrapping_add(1).max(1);
            let (bw, bh) = ((bbox.2 - bbox.0 + 1) as usize, (bbox.3 - bbox.1 + 1) as usize);
            if bw.max(bh) < min_extent || bw > max_extent || bh > max_extent {
                continue;
            }
            let points = follow_border(binary, width, height, object, start);
            out.push(Contour { points, area, bbox });
        }
        Ok(())
    }

    /// Labels the 8-connected object containing `start`; returns its area and bbox.
    fn flood(
        &mut self,
        binary: &[u8],
        width: usize,
        height: usize,
        object: u8,
        start: usize,
        label: u32,
    ) -> (usize, (u32, u32, u32, u32)) {
        let mut area = 0usize;
        let (sx, sy) = ((start % width) as u32, (start / width) as u32);
        let mut bbox = (sx, sy, sx, sy);
        self.stack.clear();
        self.stack.push(start as u32);
        self.labels[start] = label;
        while let Some(i) = self.stack.pop() {
            let i = i as usize;
            area += 1;
            let (x, y) = (i % width, i / width);
            bbox.0 = bbox.0.min(x as u32);
            bbox.1 = bbox.1.min(y as u32);
            bbox.2 = bbox.2.max(x as u32);
            bbox.3 = bbox.3.max(y as u32);
            let x0 = x.saturating_sub(1);
            let x1 = (x + 1).min(width - 1);
            let y0 = y.saturating_sub(1);
            let y1 = (y + 1).min(height - 1);
            for ny in y0..=y1 {
                for nx in x0..=x1 {
                    let j = ny * width + nx;
                    if binary[j] == object && self.labels[j] == 0 {
                        self.labels[j] = label;
                        self.stack.push(j as u32);
                    }
                }
            }
        }
        (area, bbox)
    }
}

/// Follows the outer border of the object whose first raster pixel is `start`.
fn follow_border(binary: &[u8], width: usize, height: usize, object: u8, start: usize) -> Vec<(u32, u32)> {
    let is_obj = |x: i32, y: i32| {
        x >= 0
            && y >= 0
            && (x as usize) < width
            && (y as usize) < height
            && binary[y as usize * width + x as usize] == object
    };
    let p0 = ((start % width) as i32, (start / width) as i32);
    // The west neighbour is background (first pixel in raster order). Search
    // clockwise from it for the first object pixel.
    let west = 4usize;
    let mut first = None;
    for k in 0..8 {
        let d = (west + 8 - k) % 8;
        let (dx, dy) = DIRS[d];
        if is_obj(p0.0 + dx, p0.1 + dy) {
            first = Some(d);
            break;
        }
    }
    let Some(d1) = first else {
        return vec![(p0.0 as u32, p0.1 as u32)];
    };
    let p1 = (p0.0 + DIRS[d1].0, p0.1 + DIRS[d1].1);
    let mut points = Vec::new();
    let mut prev = p1;
    let mut cur = p0;
    // A hard bound guards against any tracing loop on malformed input.
    let limit = 4 * width * height + 8;
    for _ in 0..limit {
        points.push((cur.0 as u32, cur.1 as u32));
        // Counter-clockwise search around `cur`, starting just after `prev`.
        let back = dir_of(prev.0 - cur.0, prev.1 - cur.1);
        let mut next = prev;
        for k in 1..=8 {
            let d = (back + k) % 8;
            let (dx, dy) = DIRS[d];
            if is_obj(cur.0 + dx, cur.1 + dy) {
                next = (cur.0 + dx, cur.1 + dy);
                break;
            }
        }
        if next == p0 && cur == p1 {
            break;
        }
        prev = cur;
        cur = next;
    }
    // The loop ends having pushed p1 as the last point, which closes the border.
    points
}

fn dir_of(dx: i32, dy: i32) -> usize {
    DIRS.iter().position(|&d| d == (dx, dy)).unwrap_or(0)
}

/// Outer borders of all objects of value `object` (allocating; see [`ContourTracer`]).
///
/// # Errors
/// As [`ContourTracer::trace_into`].
pub fn trace_outer_contours(
    binary: &[u8],
    width: usize,
    height: usize,
    object: u8,
) -> Result<Vec<Contour>, VisionError> {
    let mut out = Vec::new();
    ContourTracer::new().trace_into(binary, width, height, object, 0, usize::MAX, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(rows: &[&str]) -> (Vec<u8>, usize, usize) {
        let w = rows[0].len();
        let data = rows
            .iter()
            .flat_map(|r| r.bytes().map(|b| if b == b'#' { 255 } else { 0 }))
            .collect();
        (data, w, rows.len())
    }

    #[test]
    fn square_border_in_order() {
        let (img, w, h) = parse(&[".....", ".###.", ".###.", ".###.", "....."]);
        let c = trace_outer_contours(&img, w, h, 255).expect("ok");
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].area, 9);
        assert_eq!(c[0].bbox, (1, 1, 3, 3));
        // Counter-clockwise on screen from the top-left: down the left side first.
        assert_eq!(
            c[0].points,
            vec![(1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1), (2, 1)]
        );
    }

    #[test]
    fn ring_outer_border_only_and_diagonal_connectivity() {
        let (img, w, h) = parse(&[
            "#######..",
            "#.....#..",
            "#.....#..",
            "#######..",
            ".......#.",
            "........#",
        ]);
        let c = trace_outer_contours(&img, w, h, 255).expect("ok");
        // The diagonal tail joins the ring (8-connectivity): one object.
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].area, 20);
        assert!(!c[0].points.contains(&(1, 1)), "the hole is not traced");
        assert!(c[0].points.contains(&(8, 5)));
        // Background objects: the hole and the outside are separate objects of 0.
        let zeros = trace_outer_contours(&img, w, h, 0).expect("ok");
        assert_eq!(zeros.len(), 2);
    }

    #[test]
    fn single_pixels_lines_and_size_gates() {
        let (img, w, h) = parse(&["#...", "....", ".###", "...."]);
        let c = trace_outer_contours(&img, w, h, 255).expect("ok");
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].points, vec![(0, 0)]);
        // A one-pixel-wide line is walked out and back.
        assert_eq!(c[1].points, vec![(1, 2), (2, 2), (3, 2), (2, 2)]);
        let mut out = Vec::new();
        ContourTracer::new()
            .trace_into(&img, w, h, 255, 2, 10, &mut out)
            .expect("ok");
        assert_eq!(out.len(), 1, "the single pixel is below min_extent");
        assert!(trace_outer_contours(&img, w, h + 1, 255).is_err());
    }
}
