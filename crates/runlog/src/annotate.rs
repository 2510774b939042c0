//! Annotated pictures for people: a grey frame turned to RGB with the
//! detections drawn on it (the paper's green ellipse and red centre, the
//! red template rectangle and green tip dot).

use vision::ImageView;

/// An RGB colour.
pub type Rgb = [u8; 3];
/// Green, for the membrane ellipse and the tip dot.
pub const GREEN: Rgb = [0, 220, 0];
/// Red, for centres and the template rectangle.
pub const RED: Rgb = [230, 0, 0];
/// Yellow, for targets and the yolk.
pub const YELLOW: Rgb = [255, 220, 0];
/// Cyan, for the cell cap.
pub const CYAN: Rgb = [0, 200, 230];

/// A packed RGB picture to draw on.
#[derive(Debug, Clone)]
pub struct Canvas {
    /// Packed RGB bytes, row by row.
    pub rgb: Vec<u8>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl Canvas {
    /// A colour copy of a grey view.
    pub fn from_gray(view: &ImageView<'_>) -> Self {
        let mut rgb = Vec::with_capacity(view.width() * view.height() * 3);
        for row in view.rows() {
            for &v in row {
                rgb.extend_from_slice(&[v, v, v]);
            }
        }
        Self {
            rgb,
            width: view.width(),
            height: view.height(),
        }
    }

    /// Sets one pixel; points outside the picture are ignored.
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let i = (y as usize * self.width + x as usize) * 3;
        self.rgb[i..i + 3].copy_from_slice(&c);
    }

    /// A filled disc of radius `r` px around (x, y).
    pub fn dot(&mut self, x: f64, y: f64, r: f64, c: Rgb) {
        let ri = r.ceil() as i64;
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f64) <= r * r {
                    self.put(cx + dx, cy + dy, c);
                }
            }
        }
    }

    /// A line `thickness` px wide from (x0, y0) to (x1, y1).
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, thickness: f64, c: Rgb) {
        let len = ((x1 - x0).hypot(y1 - y0)).max(1.0);
        let steps = (len * 2.0).ceil() as usize;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            self.dot(x0 + t * (x1 - x0), y0 + t * (y1 - y0), thickness / 2.0, c);
        }
    }

    /// A rectangle outline with its top-left corner at (x, y).
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, thickness: f64, c: Rgb) {
        self.line(x, y, x + w, y, thickness, c);
        self.line(x + w, y, x + w, y + h, thickness, c);
        self.line(x + w, y + h, x, y + h, thickness, c);
        self.line(x, y + h, x, y, thickness, c);
    }

    /// An ellipse outline: centre, full axis lengths, angle of the major axis in degrees.
    #[allow(clippy::too_many_arguments)] // ok: a drawing call reads best with its geometry spelled out
    pub fn ellipse(
        &mut self,
        cx: f64,
        cy: f64,
        major: f64,
        minor: f64,
        angle_deg: f64,
        thickness: f64,
        c: Rgb,
    ) {
        let (a, b) = (major / 2.0, minor / 2.0);
        let (s, co) = angle_deg.to_radians().sin_cos();
        let n = ((a + b) * std::f64::consts::PI).ceil().max(16.0) as usize;
        let point = |k: usize| {
            let t = k as f64 / n as f64 * std::f64::consts::TAU;
            let (px, py) = (a * t.cos(), b * t.sin());
            (cx + px * co - py * s, cy + px * s + py * co)
        };
        let mut prev = point(0);
        for k in 1..=n {
            let p = point(k);
            self.line(prev.0, prev.1, p.0, p.1, thickness, c);
            prev = p;
        }
    }

    /// A plus-shaped cross of half-size `r` px.
    pub fn cross(&mut self, x: f64, y: f64, r: f64, thickness: f64, c: Rgb) {
        self.line(x - r, y, x + r, y, thickness, c);
        self.line(x, y - r, x, y + r, thickness, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_is_drawn_on_its_outline_not_inside() {
        let grey = vec![0u8; 100 * 80];
        let view = ImageView::packed(&grey, 100, 80).expect("fits");
        let mut c = Canvas::from_gray(&view);
        c.ellipse(50.0, 40.0, 60.0, 40.0, 0.0, 1.0, GREEN);
        let at = |x: usize, y: usize| &c.rgb[(y * 100 + x) * 3..(y * 100 + x) * 3 + 3];
        assert_eq!(at(80, 40), &GREEN, "end of the major axis");
        assert_eq!(at(50, 20), &GREEN, "end of the minor axis");
        assert_eq!(at(50, 40), &[0, 0, 0], "centre untouched");
        c.dot(-5.0, -5.0, 3.0, RED); // outside: ignored, no panic
    }
}
