//! Image annotations as plain data (circles, point sets, texts with colours),
//! and their conversion to and from `foxglove.ImageAnnotations`.
//!
//! Coordinates follow the project's pixel convention: x right, y down, the
//! origin at the *centre* of the top-left pixel. Foxglove puts the origin at
//! the top-left *corner* of that pixel, so half a pixel is added on the way
//! out and taken off on the way back in; a round trip may move a coordinate
//! by a rounding of its last bit, so compare read-back annotations with
//! [`Annotations::max_difference`].

use foxglove::messages::{
    points_annotation, CircleAnnotation, Color, ImageAnnotations, Point2, PointsAnnotation, TextAnnotation,
    Timestamp,
};

/// Offset from the project's pixel-centre origin to Foxglove's pixel-corner origin.
const HALF_PIXEL: f64 = 0.5;

/// How many vertices approximate an ellipse outline (one every 5.6 degrees:
/// smooth at embryo sizes of a few hundred pixels).
const ELLIPSE_VERTICES: usize = 64;

/// A colour with components in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rgba {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity (1 = opaque).
    pub a: f64,
}

impl Rgba {
    /// Fully transparent: "no fill".
    pub const NONE: Rgba = Rgba::new(0.0, 0.0, 0.0, 0.0);
    /// Opaque red.
    pub const RED: Rgba = Rgba::new(1.0, 0.0, 0.0, 1.0);
    /// Opaque green.
    pub const GREEN: Rgba = Rgba::new(0.0, 1.0, 0.0, 1.0);
    /// Opaque blue.
    pub const BLUE: Rgba = Rgba::new(0.0, 0.4, 1.0, 1.0);
    /// Opaque yellow.
    pub const YELLOW: Rgba = Rgba::new(1.0, 0.9, 0.0, 1.0);
    /// Opaque cyan.
    pub const CYAN: Rgba = Rgba::new(0.0, 0.9, 0.9, 1.0);
    /// Opaque white (text).
    pub const WHITE: Rgba = Rgba::new(1.0, 1.0, 1.0, 1.0);

    /// A colour from its four components.
    pub const fn new(r: f64, g: f64, b: f64, a: f64) -> Self {
        Rgba { r, g, b, a }
    }

    fn to_fox(self) -> Color {
        Color {
            r: self.r,
            g: self.g,
            b: self.b,
            a: self.a,
        }
    }

    fn from_fox(c: Option<Color>) -> Self {
        c.map_or(Rgba::NONE, |c| Rgba::new(c.r, c.g, c.b, c.a))
    }
}

/// A circle outline, optionally filled.
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    /// Centre (x, y) in pixels.
    pub centre: (f64, f64),
    /// Diameter in pixels.
    pub diameter: f64,
    /// Line thickness in pixels.
    pub thickness: f64,
    /// Outline colour.
    pub outline: Rgba,
    /// Fill colour ([`Rgba::NONE`] for none).
    pub fill: Rgba,
}

/// How a [`Points`] set is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointsKind {
    /// Separate dots.
    Points,
    /// A closed polygon.
    LineLoop,
    /// An open polyline.
    LineStrip,
    /// Independent segments, two points each.
    LineList,
}

impl PointsKind {
    fn to_fox(self) -> points_annotation::Type {
        match self {
            PointsKind::Points => points_annotation::Type::Points,
            PointsKind::LineLoop => points_annotation::Type::LineLoop,
            PointsKind::LineStrip => points_annotation::Type::LineStrip,
            PointsKind::LineList => points_annotation::Type::LineList,
        }
    }

    fn from_fox(code: i32) -> Option<Self> {
        match points_annotation::Type::try_from(code).ok()? {
            points_annotation::Type::Points => Some(PointsKind::Points),
            points_annotation::Type::LineLoop => Some(PointsKind::LineLoop),
            points_annotation::Type::LineStrip => Some(PointsKind::LineStrip),
            points_annotation::Type::LineList => Some(PointsKind::LineList),
            points_annotation::Type::Unknown => None,
        }
    }
}

/// A set of points drawn as dots, a polygon, a polyline or segments.
#[derive(Debug, Clone, PartialEq)]
pub struct Points {
    /// How the points are joined.
    pub kind: PointsKind,
    /// The points (x, y) in pixels.
    pub points: Vec<(f64, f64)>,
    /// Line (or dot) thickness in pixels.
    pub thickness: f64,
    /// Outline colour.
    pub outline: Rgba,
    /// Fill colour of a closed polygon ([`Rgba::NONE`] for none).
    pub fill: Rgba,
}

/// A text label.
#[derive(Debug, Clone, PartialEq)]
pub struct Text {
    /// Where the text starts (x, y) in pixels.
    pub position: (f64, f64),
    /// The text.
    pub text: String,
    /// Font size in pixels.
    pub font_size: f64,
    /// Text colour.
    pub colour: Rgba,
    /// Background colour ([`Rgba::NONE`] for none).
    pub background: Rgba,
}

/// Everything drawn over one frame: the embryo ellipse, its centre, the
/// template rectangle, the tip, the target, labels.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Annotations {
    /// Circles.
    pub circles: Vec<Circle>,
    /// Point sets (polygons, polylines, dots).
    pub points: Vec<Points>,
    /// Text labels.
    pub texts: Vec<Text>,
}

impl Annotations {
    /// No annotations.
    pub fn new() -> Self {
        Self::default()
    }

    /// True when nothing is drawn.
    pub fn is_empty(&self) -> bool {
        self.circles.is_empty() && self.points.is_empty() && self.texts.is_empty()
    }

    /// Adds a circle outline of `diameter` px around `centre`.
    pub fn circle(&mut self, centre: (f64, f64), diameter: f64, colour: Rgba) -> &mut Self {
        self.circles.push(Circle {
            centre,
            diameter,
            thickness: 2.0,
            outline: colour,
            fill: Rgba::NONE,
        });
        self
    }

    /// Adds an ellipse outline as a closed polygon: `axes` are the full
    /// (major, minor) lengths in px, `angle_deg` the major axis from +x
    /// towards +y (down), as the vision crate's `Ellipse` reports them.
    pub fn ellipse(
        &mut self,
        centre: (f64, f64),
        axes: (f64, f64),
        angle_deg: f64,
        colour: Rgba,
    ) -> &mut Self {
        let (a, b) = (axes.0 / 2.0, axes.1 / 2.0);
        let (s, c) = angle_deg.to_radians().sin_cos();
        let points = (0..ELLIPSE_VERTICES)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / ELLIPSE_VERTICES as f64;
                let (u, v) = (a * t.cos(), b * t.sin());
                (centre.0 + u * c - v * s, centre.1 + u * s + v * c)
            })
            .collect();
        self.polygon(points, colour)
    }

    /// Adds a closed polygon through `points`.
    pub fn polygon(&mut self, points: Vec<(f64, f64)>, colour: Rgba) -> &mut Self {
        self.points.push(Points {
            kind: PointsKind::LineLoop,
            points,
            thickness: 2.0,
            outline: colour,
            fill: Rgba::NONE,
        });
        self
    }

    /// Adds the outline of the pixel block `x..x+w`, `y..y+h` (a template
    /// rectangle or a region of interest): the lines run on the pixel borders.
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, colour: Rgba) -> &mut Self {
        let (x0, y0) = (x - HALF_PIXEL, y - HALF_PIXEL);
        let (x1, y1) = (x0 + w, y0 + h);
        self.polygon(vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1)], colour)
    }

    /// Adds one dot of `size` px (a centre, a tip, a target).
    pub fn point(&mut self, p: (f64, f64), size: f64, colour: Rgba) -> &mut Self {
        self.points.push(Points {
            kind: PointsKind::Points,
            points: vec![p],
            thickness: size,
            outline: colour,
            fill: colour,
        });
        self
    }

    /// Adds a "+" of arm length `arm` px centred on `p`.
    pub fn cross(&mut self, p: (f64, f64), arm: f64, colour: Rgba) -> &mut Self {
        self.points.push(Points {
            kind: PointsKind::LineList,
            points: vec![
                (p.0 - arm, p.1),
                (p.0 + arm, p.1),
                (p.0, p.1 - arm),
                (p.0, p.1 + arm),
            ],
            thickness: 2.0,
            outline: colour,
            fill: Rgba::NONE,
        });
        self
    }

    /// Adds a text label starting at `p`.
    pub fn text(&mut self, p: (f64, f64), text: impl Into<String>, colour: Rgba) -> &mut Self {
        self.texts.push(Text {
            position: p,
            text: text.into(),
            font_size: 16.0,
            colour,
            background: Rgba::new(0.0, 0.0, 0.0, 0.5),
        });
        self
    }

    /// The largest difference in pixels between the positions and sizes of
    /// `self` and `other`, or `None` when they differ in anything else (how
    /// many shapes, their kinds, colours or texts). For replay: a re-run of
    /// the vision should draw the same shapes within a small tolerance.
    pub fn max_difference(&self, other: &Annotations) -> Option<f64> {
        fn d(a: (f64, f64), b: (f64, f64)) -> f64 {
            (a.0 - b.0).abs().max((a.1 - b.1).abs())
        }
        let same_len = self.circles.len() == other.circles.len()
            && self.points.len() == other.points.len()
            && self.texts.len() == other.texts.len();
        if !same_len {
            return None;
        }
        let mut worst = 0.0f64;
        for (a, b) in self.circles.iter().zip(&other.circles) {
            if a.outline != b.outline || a.fill != b.fill {
                return None;
            }
            worst = worst
                .max(d(a.centre, b.centre))
                .max((a.diameter - b.diameter).abs());
            worst = worst.max((a.thickness - b.thickness).abs());
        }
        for (a, b) in self.points.iter().zip(&other.points) {
            if a.kind != b.kind
                || a.points.len() != b.points.len()
                || a.outline != b.outline
                || a.fill != b.fill
            {
                return None;
            }
            worst = worst.max((a.thickness - b.thickness).abs());
            for (&p, &q) in a.points.iter().zip(&b.points) {
                worst = worst.max(d(p, q));
            }
        }
        for (a, b) in self.texts.iter().zip(&other.texts) {
            if a.text != b.text || a.colour != b.colour || a.background != b.background {
                return None;
            }
            worst = worst
                .max(d(a.position, b.position))
                .max((a.font_size - b.font_size).abs());
        }
        // NaN coordinates make every comparison above false: report them as different.
        (!worst.is_nan()).then_some(worst)
    }

    /// The Foxglove message for these annotations at time `stamp`.
    pub(crate) fn to_fox(&self, stamp: Timestamp) -> ImageAnnotations {
        let circles = self
            .circles
            .iter()
            .map(|c| CircleAnnotation {
                timestamp: Some(stamp),
                position: Some(to_point(c.centre)),
                diameter: c.diameter,
                thickness: c.thickness,
                fill_color: Some(c.fill.to_fox()),
                outline_color: Some(c.outline.to_fox()),
                metadata: Vec::new(),
            })
            .collect();
        let points = self
            .points
            .iter()
            .map(|p| PointsAnnotation {
                timestamp: Some(stamp),
                r#type: p.kind.to_fox() as i32,
                points: p.points.iter().map(|&q| to_point(q)).collect(),
                outline_color: Some(p.outline.to_fox()),
                outline_colors: Vec::new(),
                fill_color: Some(p.fill.to_fox()),
                thickness: p.thickness,
                metadata: Vec::new(),
            })
            .collect();
        let texts = self
            .texts
            .iter()
            .map(|t| TextAnnotation {
                timestamp: Some(stamp),
                position: Some(to_point(t.position)),
                text: t.text.clone(),
                font_size: t.font_size,
                text_color: Some(t.colour.to_fox()),
                background_color: Some(t.background.to_fox()),
                metadata: Vec::new(),
            })
            .collect();
        ImageAnnotations {
            timestamp: Some(stamp),
            circles,
            points,
            texts,
            metadata: Vec::new(),
        }
    }

    /// Annotations from a Foxglove message; `Err` names an unknown points type.
    pub(crate) fn from_fox(m: ImageAnnotations) -> Result<Self, String> {
        let circles = m
            .circles
            .into_iter()
            .map(|c| Circle {
                centre: from_point(c.position),
                diameter: c.diameter,
                thickness: c.thickness,
                outline: Rgba::from_fox(c.outline_color),
                fill: Rgba::from_fox(c.fill_color),
            })
            .collect();
        let points = m
            .points
            .into_iter()
            .map(|p| {
                let kind = PointsKind::from_fox(p.r#type)
                    .ok_or_else(|| format!("points annotation of unknown type {}", p.r#type))?;
                Ok(Points {
                    kind,
                    points: p.points.into_iter().map(|q| from_point(Some(q))).collect(),
                    thickness: p.thickness,
                    outline: Rgba::from_fox(p.outline_color),
                    fill: Rgba::from_fox(p.fill_color),
                })
            })
            .collect::<Result<_, String>>()?;
        let texts = m
            .texts
            .into_iter()
            .map(|t| Text {
                position: from_point(t.position),
                text: t.text,
                font_size: t.font_size,
                colour: Rgba::from_fox(t.text_color),
                background: Rgba::from_fox(t.background_color),
            })
            .collect();
        Ok(Annotations {
            circles,
            points,
            texts,
        })
    }
}

fn to_point(p: (f64, f64)) -> Point2 {
    Point2 {
        x: p.0 + HALF_PIXEL,
        y: p.1 + HALF_PIXEL,
    }
}

fn from_point(p: Option<Point2>) -> (f64, f64) {
    p.map_or((0.0, 0.0), |p| (p.x - HALF_PIXEL, p.y - HALF_PIXEL))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_polygon_has_its_axes_where_the_angle_says() {
        let mut a = Annotations::new();
        a.ellipse((100.0, 50.0), (40.0, 20.0), 90.0, Rgba::GREEN);
        let pts = &a.points[0].points;
        assert_eq!(pts.len(), ELLIPSE_VERTICES);
        // t = 0 is the end of the major axis: at 90 degrees it points down (+y).
        assert!(
            (pts[0].0 - 100.0).abs() < 1e-9 && (pts[0].1 - 70.0).abs() < 1e-9,
            "{:?}",
            pts[0]
        );
        // A quarter turn later: the minor axis end, towards -x.
        let q = pts[ELLIPSE_VERTICES / 4];
        assert!((q.0 - 90.0).abs() < 1e-9 && (q.1 - 50.0).abs() < 1e-9, "{q:?}");
    }

    #[test]
    fn rect_runs_on_pixel_borders_and_foxglove_gets_corner_origin() {
        let mut a = Annotations::new();
        a.rect(10.0, 20.0, 5.0, 4.0, Rgba::CYAN);
        assert_eq!(
            a.points[0].points,
            vec![(9.5, 19.5), (14.5, 19.5), (14.5, 23.5), (9.5, 23.5)]
        );
        let fox = a.to_fox(Timestamp::new(0, 0));
        let p = &fox.points[0].points[0];
        assert_eq!((p.x, p.y), (10.0, 20.0));
    }

    #[test]
    fn max_difference_measures_positions_and_refuses_other_changes() {
        let mut a = Annotations::new();
        a.ellipse((50.0, 40.0), (30.0, 20.0), 10.0, Rgba::GREEN)
            .text((1.0, 2.0), "x", Rgba::WHITE);
        let mut b = Annotations::new();
        b.ellipse((50.3, 40.0), (30.0, 20.0), 10.0, Rgba::GREEN)
            .text((1.0, 2.0), "x", Rgba::WHITE);
        let diff = a.max_difference(&b).expect("same shapes");
        assert!((diff - 0.3).abs() < 1e-9, "{diff}");
        assert_eq!(a.max_difference(&a), Some(0.0));
        let mut c = b.clone();
        c.texts[0].text = "y".into();
        assert_eq!(a.max_difference(&c), None);
        let mut e = b.clone();
        e.point((0.0, 0.0), 3.0, Rgba::RED);
        assert_eq!(a.max_difference(&e), None);
    }

    #[test]
    fn foxglove_round_trip_is_exact_on_binary_fractions() {
        let mut a = Annotations::new();
        a.circle((3.25, 4.5), 12.0, Rgba::RED)
            .point((7.0, 8.0), 6.0, Rgba::YELLOW)
            .cross((1.0, 2.0), 5.0, Rgba::BLUE)
            .text((0.0, 0.0), "embryo 1", Rgba::WHITE);
        let back = Annotations::from_fox(a.to_fox(Timestamp::new(1, 2))).expect("decodes");
        assert_eq!(back, a);
    }

    #[test]
    fn unknown_points_type_is_refused() {
        let mut fox = Annotations::new().to_fox(Timestamp::new(0, 0));
        fox.points.push(PointsAnnotation {
            r#type: 0,
            ..Default::default()
        });
        assert!(Annotations::from_fox(fox).is_err());
    }
}
