//! Direct least-squares ellipse fitting (Fitzgibbon, Pilu and Fisher), in
//! the numerically stable form of Halir and Flusser, plus the geometry the
//! detector needs (points on the ellipse, distance of a point to it).
//!
//! Points are centred on their mean and scaled to unit RMS radius before the
//! scatter matrices are formed, so pixel coordinates in the thousands lose
//! no precision. Degenerate input returns [`VisionError::DegenerateFit`],
//! never a NaN.

use nalgebra::{Matrix3, Vector3};

use crate::VisionError;

/// An ellipse: centre, full axis lengths and the direction of the major axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Centre (x, y) in pixels.
    pub center: (f64, f64),
    /// Full axis lengths (major, minor) in pixels; `major >= minor > 0`.
    pub axes: (f64, f64),
    /// Angle of the major axis from +x towards +y (down), degrees in `[0, 180)`.
    pub angle_deg: f64,
}

impl Ellipse {
    /// The point at parameter `t` (radians) on the outline.
    pub fn point_at(&self, t: f64) -> (f64, f64) {
        let (a, b) = (self.axes.0 / 2.0, self.axes.1 / 2.0);
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let (u, v) = (a * t.cos(), b * t.sin());
        (self.center.0 + u * c - v * s, self.center.1 + u * s + v * c)
    }

    /// The outward unit normal at parameter `t`.
    pub fn normal_at(&self, t: f64) -> (f64, f64) {
        let (a, b) = (self.axes.0 / 2.0, self.axes.1 / 2.0);
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        // Gradient of (u/a)^2 + (v/b)^2 in the ellipse frame, rotated back.
        let (gu, gv) = (t.cos() / a, t.sin() / b);
        let n = gu.hypot(gv).max(f64::MIN_POSITIVE);
        let (gu, gv) = (gu / n, gv / n);
        (gu * c - gv * s, gu * s + gv * c)
    }

    /// Approximate signed distance from `p` to the outline in pixels (negative inside).
    ///
    /// First-order (Sampson) distance: exact on a circle, within a few
    /// percent near the outline of the moderately eccentric ellipses met here.
    pub fn distance(&self, p: (f64, f64)) -> f64 {
        self.prepared().distance(p)
    }

    /// True when `p` lies inside the outline.
    pub fn contains(&self, p: (f64, f64)) -> bool {
        self.prepared().contains(p)
    }

    /// Axis-aligned bounding box `(xmin, ymin, xmax, ymax)`.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        let (a, b) = (self.axes.0 / 2.0, self.axes.1 / 2.0);
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let hx = ((a * c).powi(2) + (b * s).powi(2)).sqrt();
        let hy = ((a * s).powi(2) + (b * c).powi(2)).sqrt();
        (
            self.center.0 - hx,
            self.center.1 - hy,
            self.center.0 + hx,
            self.center.1 + hy,
        )
    }

    /// The ellipse with its rotation precomputed, for tests of many points.
    pub fn prepared(&self) -> PreparedEllipse {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        PreparedEllipse {
            center: self.center,
            a: self.axes.0 / 2.0,
            b: self.axes.1 / 2.0,
            cos: c,
            sin: s,
        }
    }

    /// Approximate perimeter (Ramanujan's second formula).
    pub fn perimeter(&self) -> f64 {
        let (a, b) = (self.axes.0 / 2.0, self.axes.1 / 2.0);
        let h = ((a - b) / (a + b)).powi(2);
        std::f64::consts::PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()))
    }
}

/// An [`Ellipse`] with its rotation precomputed: the same distance and
/// containment tests, without a sine and cosine per point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreparedEllipse {
    center: (f64, f64),
    a: f64,
    b: f64,
    cos: f64,
    sin: f64,
}

impl PreparedEllipse {
    #[inline]
    fn unit_coords(&self, p: (f64, f64)) -> (f64, f64) {
        let (dx, dy) = (p.0 - self.center.0, p.1 - self.center.1);
        (
            (dx * self.cos + dy * self.sin) / self.a,
            (-dx * self.sin + dy * self.cos) / self.b,
        )
    }

    /// As [`Ellipse::distance`].
    #[inline]
    pub fn distance(&self, p: (f64, f64)) -> f64 {
        let (u, v) = self.unit_coords(p);
        let r = (u * u + v * v).sqrt();
        if r < 1e-12 {
            return -self.b;
        }
        let (su, sv) = (u * self.a, v * self.b);
        (su * su + sv * sv).sqrt() * (1.0 - 1.0 / r)
    }

    /// As [`Ellipse::contains`].
    #[inline]
    pub fn contains(&self, p: (f64, f64)) -> bool {
        let (u, v) = self.unit_coords(p);
        u * u + v * v <= 1.0
    }
}

/// Fits an ellipse to `points` by direct least squares (Halir–Flusser).
///
/// # Errors
/// [`VisionError::DegenerateFit`] for fewer than 6 points, points on a line
/// (or otherwise too few distinct directions), data whose best conic is not
/// an ellipse, or any non-finite coordinate.
pub fn fit_ellipse(points: &[(f64, f64)]) -> Result<Ellipse, VisionError> {
    let degenerate = |reason| Err(VisionError::DegenerateFit { reason });
    if points.len() < 6 {
        return degenerate("fewer than 6 points");
    }
    if points.iter().any(|p| !p.0.is_finite() || !p.1.is_finite()) {
        return degenerate("a coordinate is not finite");
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |acc, p| (acc.0 + p.0, acc.1 + p.1));
    let (mx, my) = (mx / n, my / n);
    let rms = (points
        .iter()
        .map(|p| (p.0 - mx).powi(2) + (p.1 - my).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    if rms < 1e-9 {
        return degenerate("all points coincide");
    }
    let scale = 1.0 / rms;

    // Scatter matrices of the quadratic part D1 = [x^2, xy, y^2] and the
    // linear part D2 = [x, y, 1].
    let mut s1 = Matrix3::<f64>::zeros();
    let mut s2 = Matrix3::<f64>::zeros();
    let mut s3 = Matrix3::<f64>::zeros();
    for p in points {
        let (x, y) = ((p.0 - mx) * scale, (p.1 - my) * scale);
        let d1 = Vector3::new(x * x, x * y, y * y);
        let d2 = Vector3::new(x, y, 1.0);
        s1 += d1 * d1.transpose();
        s2 += d1 * d2.transpose();
        s3 += d2 * d2.transpose();
    }
    // Collinear points make S3 singular; its determinant is O(n^3) in scaled units.
    if s3.determinant().abs() < 1e-10 * n * n * n {
        return degenerate("the points are collinear");
    }
    let Some(s3_inv) = s3.try_inverse() else {
        return degenerate("the points are collinear");
    };
    let t = -(s3_inv * s2.transpose());
    let m = s1 + s2 * t;
    // Premultiply by the inverse of the constraint matrix C1 = [[0,0,2],[0,-1,0],[2,0,0]].
    let m = Matrix3::from_rows(&[
        (m.row(2) / 2.0).into_owned(),
        (-m.row(1)).into_owned(),
        (m.row(0) / 2.0).into_owned(),
    ]);
    let Some(a1) = ellipse_eigenvector(&m) else {
        return degenerate("the best conic is not an ellipse");
    };
    let a2 = t * a1;
    let e = conic_to_ellipse([a1[0], a1[1], a1[2], a2[0], a2[1], a2[2]], (mx, my), rms)?;
    // The direct fit always returns an ellipse, even for data that follows a
    // hyperbola or a line; such data lies far from the ellipse it gets.
    let pe = e.prepared();
    let mean_dist = points.iter().map(|&p| pe.distance(p).abs()).sum::<f64>() / n;
    if mean_dist > 0.2 * e.axes.1 / 2.0 {
        return degenerate("the points do not lie on an ellipse");
    }
    Ok(e)
}

/// The eigenvector of `m` with `4ac - b^2 > 0` (the ellipse solution), if any.
fn ellipse_eigenvector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let scale = m.abs().max();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let m = m / scale;
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for lambda in m.complex_eigenvalues().iter() {
        if lambda.im.abs() > 1e-9 * (1.0 + lambda.re.abs()) {
            continue;
        }
        let k = m - Matrix3::identity() * lambda.re;
        // The null vector of a rank-2 3x3 matrix is the largest cross product of two rows.
        let rows = [k.row(0).transpose(), k.row(1).transpose(), k.row(2).transpose()];
        let mut v = Vector3::zeros();
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            let c = rows[i].cross(&rows[j]);
            if c.norm() > v.norm() {
                v = c;
            }
        }
        let norm = v.norm();
        if norm.is_nan() || norm <= 1e-300 {
            continue;
        }
        let v = v / norm;
        let cond = 4.0 * v[0] * v[2] - v[1] * v[1];
        if cond > 1e-12 && best.as_ref().is_none_or(|(c, _)| cond > *c) {
            best = Some((cond, v));
        }
    }
    best.map(|(_, v)| v)
}

/// Centre, axes and angle of the conic `A x^2 + B xy + C y^2 + D x + E y + F`
/// given in coordinates centred on `mean` and scaled by `1 / rms`.
fn conic_to_ellipse(k: [f64; 6], mean: (f64, f64), rms: f64) -> Result<Ellipse, VisionError> {
    let degenerate = |reason| Err(VisionError::DegenerateFit { reason });
    let [a, b, c, d, e, f] = k;
    let det = 4.0 * a * c - b * b;
    if det.is_nan() || det <= 0.0 {
        return degenerate("the best conic is not an ellipse");
    }
    let xc = (b * e - 2.0 * c * d) / det;
    let yc = (b * d - 2.0 * a * e) / det;
    let f0 = f + (d * xc + e * yc) / 2.0;
    // Eigenvalues of the quadratic form [[a, b/2], [b/2, c]].
    let mean_ev = (a + c) / 2.0;
    let half_diff = (((a - c) / 2.0).powi(2) + (b / 2.0).powi(2)).sqrt();
    let (l_small, l_big) = (mean_ev - half_diff, mean_ev + half_diff);
    // Same sign for both (det > 0); -f0 / l must be positive for a real ellipse.
    let semi_major2 = -f0 / l_small;
    let semi_minor2 = -f0 / l_big;
    if !(semi_major2 > 0.0 && semi_minor2 > 0.0 && semi_major2.is_finite()) {
        return degenerate("the conic is imaginary");
    }
    // Major axis direction: eigenvector of the smaller-magnitude eigenvalue.
    let (l_major, _) = if l_small.abs() <= l_big.abs() {
        (l_small, l_big)
    } else {
        (l_big, l_small)
    };
    let (maj2, min2) = if semi_major2 >= semi_minor2 {
        (semi_major2, semi_minor2)
    } else {
        (semi_minor2, semi_major2)
    };
    let angle = if b.abs() < 1e-15 * (a.abs() + c.abs()) {
        if a <= c {
            0.0
        } else {
            std::f64::consts::FRAC_PI_2
        }
    } else {
        // (A - l) x + (B/2) y = 0 gives the direction (B/2, l - A).
        (l_major - a).atan2(b / 2.0)
    };
    let mut angle_deg = angle.to_degrees().rem_euclid(180.0);
    if angle_deg >= 180.0 {
        angle_deg = 0.0;
    }
    let out = Ellipse {
        center: (mean.0 + xc * rms, mean.1 + yc * rms),
        axes: (2.0 * maj2.sqrt() * rms, 2.0 * min2.sqrt() * rms),
        angle_deg,
    };
    let finite = [out.center.0, out.center.1, out.axes.0, out.axes.1, out.angle_deg]
        .iter()
        .all(|v| v.is_finite());
    if !finite || out.axes.1 <= 0.0 {
        return degenerate("the fit is numerically unstable");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample(e: &Ellipse, n: usize, from: f64, to: f64) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| e.point_at(from + (to - from) * i as f64 / n as f64))
            .collect()
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(180.0);
        d.min(180.0 - d)
    }

    #[test]
    fn recovers_an_exact_rotated_ellipse() {
        let truth = Ellipse {
            center: (640.5, 512.25),
            axes: (620.0, 580.0),
            angle_deg: 30.0,
        };
        let e = fit_ellipse(&sample(&truth, 50, 0.0, std::f64::consts::TAU)).expect("fits");
        assert!(
            (e.center.0 - 640.5).abs() < 1e-6 && (e.center.1 - 512.25).abs() < 1e-6,
            "{e:?}"
        );
        assert!(
            (e.axes.0 - 620.0).abs() < 1e-6 && (e.axes.1 - 580.0).abs() < 1e-6,
            "{e:?}"
        );
        assert!(angle_diff(e.angle_deg, 30.0) < 1e-6, "{e:?}");
        // Also from an arc of 120 degrees only.
        let arc = fit_ellipse(&sample(&truth, 40, 0.5, 0.5 + 2.1)).expect("fits");
        assert!((arc.center.0 - 640.5).abs() < 1e-5, "{arc:?}");
    }

    #[test]
    fn circle_and_axis_aligned_cases() {
        let c = Ellipse {
            center: (10.0, -4.0),
            axes: (8.0, 8.0),
            angle_deg: 0.0,
        };
        let e = fit_ellipse(&sample(&c, 12, 0.0, std::f64::consts::TAU)).expect("fits");
        assert!((e.axes.0 - 8.0).abs() < 1e-9 && (e.axes.1 - 8.0).abs() < 1e-9);
        let tall = Ellipse {
            center: (0.0, 0.0),
            axes: (10.0, 4.0),
            angle_deg: 90.0,
        };
        let e = fit_ellipse(&sample(&tall, 12, 0.0, std::f64::consts::TAU)).expect("fits");
        assert!(angle_diff(e.angle_deg, 90.0) < 1e-9, "{e:?}");
        let (x0, y0, x1, y1) = e.bounds();
        assert!(
            (x0 + 2.0).abs() < 1e-9
                && (y1 - 5.0).abs() < 1e-9
                && (x1 - 2.0).abs() < 1e-9
                && (y0 + 5.0).abs() < 1e-9
        );
    }

    #[test]
    fn degenerate_inputs_are_errors_not_nan() {
        let five: Vec<_> = (0..5).map(|i| (i as f64, (i * i) as f64)).collect();
        assert!(fit_ellipse(&five).is_err());
        let line: Vec<_> = (0..50).map(|i| (i as f64, 2.0 * i as f64 + 1.0)).collect();
        assert!(fit_ellipse(&line).is_err());
        let same = vec![(3.0, 3.0); 20];
        assert!(fit_ellipse(&same).is_err());
        // Both branches of the hyperbola x y = 1.
        let hyper: Vec<_> = (1..20)
            .flat_map(|i| {
                let x = i as f64 * 0.3;
                [(x, 1.0 / x), (-x, -1.0 / x)]
            })
            .collect();
        assert!(fit_ellipse(&hyper).is_err(), "{:?}", fit_ellipse(&hyper));
        let nan = vec![(f64::NAN, 1.0); 10];
        assert!(fit_ellipse(&nan).is_err());
    }

    #[test]
    fn distance_and_containment() {
        let e = Ellipse {
            center: (0.0, 0.0),
            axes: (20.0, 10.0),
            angle_deg: 0.0,
        };
        assert!((e.distance((12.0, 0.0)) - 2.0).abs() < 1e-9);
        assert!((e.distance((0.0, 3.0)) + 2.0).abs() < 1e-9);
        assert!(e.contains((9.0, 0.0)) && !e.contains((0.0, 5.5)));
        let n = e.normal_at(0.0);
        assert!((n.0 - 1.0).abs() < 1e-12 && n.1.abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn recovers_random_ellipses_from_noisy_points(
            cx in -500.0f64..1500.0, cy in -500.0f64..1500.0,
            major in 20.0f64..800.0, ratio in 0.3f64..1.0, angle in 0.0f64..180.0,
            seed in any::<u64>(),
        ) {
            let truth = Ellipse { center: (cx, cy), axes: (major, major * ratio), angle_deg: angle };
            let mut state = seed | 1;
            let mut noise = || {
                state ^= state << 13; state ^= state >> 7; state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let pts: Vec<_> = (0..200).map(|i| {
                let p = truth.point_at(i as f64 * std::f64::consts::TAU / 200.0);
                (p.0 + noise(), p.1 + noise())
            }).collect();
            let e = fit_ellipse(&pts).expect("fits");
            prop_assert!((e.center.0 - cx).abs() < 0.5 && (e.center.1 - cy).abs() < 0.5, "{:?}", e);
            prop_assert!((e.axes.0 - major).abs() < 1.0 + 0.01 * major, "{:?}", e);
            prop_assert!((e.axes.1 - major * ratio).abs() < 1.0 + 0.01 * major, "{:?}", e);
            // The angle of a nearly round or tiny ellipse is not defined by noisy points.
            if ratio < 0.85 && major > 50.0 {
                prop_assert!(angle_diff(e.angle_deg, angle) < 2.0, "{:?}", e);
            }
        }
    }
}
