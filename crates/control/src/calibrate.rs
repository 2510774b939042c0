//! The image <-> manipulator mapping: an affine map from manipulator x, y
//! (um) to image pixels, fitted by least squares to tip positions tracked
//! while the manipulator makes known moves, and rejected when the fit does
//! not explain the points (slip, backlash, a lost tip).

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

use crate::error::ControlError;

/// `px = A * um + t`: manipulator x, y in um to image x, y in pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Affine {
    /// The linear part, row-major: `[[a, b], [c, d]]`.
    pub a: [[f64; 2]; 2],
    /// The offset in pixels.
    pub t: [f64; 2],
}

impl Affine {
    /// The pixel where the tip shows for manipulator `um` (x, y).
    pub fn to_px(&self, um: [f64; 2]) -> [f64; 2] {
        [
            self.a[0][0] * um[0] + self.a[0][1] * um[1] + self.t[0],
            self.a[1][0] * um[0] + self.a[1][1] * um[1] + self.t[1],
        ]
    }

    fn linear_inverse(&self) -> Option<Matrix2<f64>> {
        Matrix2::new(self.a[0][0], self.a[0][1], self.a[1][0], self.a[1][1]).try_inverse()
    }

    /// The manipulator x, y (um) that puts the tip at pixel `px`.
    pub fn to_um(&self, px: [f64; 2]) -> Option<[f64; 2]> {
        let inv = self.linear_inverse()?;
        let v = inv * Vector2::new(px[0] - self.t[0], px[1] - self.t[1]);
        Some([v[0], v[1]])
    }

    /// The manipulator move (um) that shifts the tip by `dpx` pixels.
    pub fn delta_um(&self, dpx: [f64; 2]) -> Option<[f64; 2]> {
        let inv = self.linear_inverse()?;
        let v = inv * Vector2::new(dpx[0], dpx[1]);
        Some([v[0], v[1]])
    }

    /// The mean scale in pixels per um (square root of the determinant).
    pub fn px_per_um(&self) -> f64 {
        (self.a[0][0] * self.a[1][1] - self.a[0][1] * self.a[1][0])
            .abs()
            .sqrt()
    }

    /// The rotation of manipulator x against image x, in degrees.
    pub fn rotation_deg(&self) -> f64 {
        self.a[1][0].atan2(self.a[0][0]).to_degrees()
    }
}

/// A fitted and accepted calibration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    /// The mapping.
    pub map: Affine,
    /// Root-mean-square residual of the fit, px.
    pub rms_px: f64,
    /// Largest residual, px.
    pub max_px: f64,
    /// Number of (um, px) pairs used.
    pub samples: usize,
}

/// The manipulator x, y positions of a calibration pattern around `centre`:
/// the centre, then the eight points +-`span` on each axis and on the
/// diagonals, so both axes and their cross terms are seen, walked round
/// the square one span at a time (each axis moved both ways), and the
/// centre again at the end, reached from another direction (10 points):
/// with backlash or slip the two sightings of the centre disagree.
pub fn calibration_pattern(centre: [f64; 2], span_um: f64) -> Vec<[f64; 2]> {
    let s = span_um;
    let offsets = [
        (0.0, 0.0),
        (s, 0.0),
        (s, s),
        (0.0, s),
        (-s, s),
        (-s, 0.0),
        (-s, -s),
        (0.0, -s),
        (s, -s),
        (0.0, 0.0),
    ];
    offsets
        .iter()
        .map(|&(dx, dy)| [centre[0] + dx, centre[1] + dy])
        .collect()
}

/// Fits `px = A um + t` to `(um, px)` pairs by least squares.
///
/// # Errors
/// [`ControlError::Calibration`] with fewer than 4 pairs, when the moves do
/// not span both axes (the map cannot be inverted), or when the RMS residual
/// exceeds `max_rms_px` (the relation is not affine: slip, backlash or a
/// mistracked tip).
pub fn fit_affine(pairs: &[([f64; 2], [f64; 2])], max_rms_px: f64) -> Result<Calibration, ControlError> {
    let fail = |reason: String| Err(ControlError::Calibration { reason });
    if pairs.len() < 4 {
        return fail(format!("{} tip positions, at least 4 are needed", pairs.len()));
    }
    if pairs
        .iter()
        .any(|(u, p)| u.iter().chain(p.iter()).any(|v| !v.is_finite()))
    {
        return fail("a position is not a finite number".into());
    }
    // Centre the manipulator coordinates: a well conditioned design matrix.
    let n = pairs.len();
    let mean = pairs.iter().fold([0.0, 0.0], |m, (u, _)| {
        [m[0] + u[0] / n as f64, m[1] + u[1] / n as f64]
    });
    let design = DMatrix::from_fn(n, 3, |i, j| match j {
        0 => pairs[i].0[0] - mean[0],
        1 => pairs[i].0[1] - mean[1],
        _ => 1.0,
    });
    let svd = design.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-9 * smax.max(1.0) {
        return fail("the moves do not span both manipulator axes".into());
    }
    let mut a = [[0.0; 2]; 2];
    let mut t = [0.0; 2];
    for axis in 0..2 {
        let rhs = DVector::from_fn(n, |i, _| pairs[i].1[axis]);
        let sol = match svd.solve(&rhs, 1e-12) {
            Ok(s) => s,
            Err(e) => return fail(format!("least squares failed: {e}")),
        };
        a[axis] = [sol[0], sol[1]];
        // Undo the centring: px = A (u - mean) + c = A u + (c - A mean).
        t[axis] = sol[2] - sol[0] * mean[0] - sol[1] * mean[1];
    }
    let map = Affine { a, t };
    if map.linear_inverse().is_none() || map.px_per_um() < 1e-9 {
        return fail("the fitted map cannot be inverted".into());
    }
    let mut sum2 = 0.0;
    let mut max_px: f64 = 0.0;
    for (u, p) in pairs {
        let q = map.to_px(*u);
        let r = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
        sum2 += r * r;
        max_px = max_px.max(r);
    }
    let rms_px = (sum2 / n as f64).sqrt();
    if rms_px > max_rms_px {
        return fail(format!(
            "residual {rms_px:.2} px RMS (max {max_px:.2} px) exceeds the {max_rms_px:.2} px allowed: \
             the tip does not follow the manipulator affinely (slip, backlash or a mistracked tip)"
        ));
    }
    Ok(Calibration {
        map,
        rms_px,
        max_px,
        samples: n,
    })
}

/// As [`fit_affine`], but a few mistracked points (the template matched on
/// a chorion or a shadow) do not sink a good calibration: while the residual
/// is too large, the worst point is dropped and the map refitted, at most
/// `max_outliers` times and never below 6 points. Slip or backlash spreads
/// its error over every point, so it is still refused.
///
/// # Errors
/// As [`fit_affine`], for the last fit tried.
pub fn fit_affine_robust(
    pairs: &[([f64; 2], [f64; 2])],
    max_rms_px: f64,
    max_outliers: usize,
) -> Result<Calibration, ControlError> {
    let mut kept: Vec<([f64; 2], [f64; 2])> = pairs.to_vec();
    let mut dropped = 0;
    loop {
        match fit_affine(&kept, max_rms_px) {
            Ok(c) => return Ok(c),
            Err(e) if dropped >= max_outliers || kept.len() <= 6 => return Err(e),
            Err(e) => {
                // Refit without the limit to find the worst point.
                let Ok(c) = fit_affine(&kept, f64::INFINITY) else {
                    return Err(e);
                };
                let resid = |(u, p): &([f64; 2], [f64; 2])| {
                    let q = c.map.to_px(*u);
                    (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)
                };
                let worst = (0..kept.len()).max_by(|&i, &j| resid(&kept[i]).total_cmp(&resid(&kept[j])));
                match worst {
                    Some(i) => {
                        kept.remove(i);
                        dropped += 1;
                    }
                    None => return Err(e),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Affine {
        // 0.5 px/um with 3 % scale error, rotated 4 degrees, offset right of centre.
        let (s, r) = (0.515, 4f64.to_radians());
        Affine {
            a: [[s * r.cos(), -s * r.sin()], [s * r.sin(), s * r.cos()]],
            t: [900.0, 480.0],
        }
    }

    #[test]
    fn recovers_a_rotated_scaled_map_and_inverts_it() {
        let m = truth();
        let pairs: Vec<_> = calibration_pattern([1000.0, -2000.0], 150.0)
            .into_iter()
            .enumerate()
            .map(|(i, u)| {
                let p = m.to_px(u);
                // Tracking noise of a few tenths of a pixel.
                let e = 0.2 * ((i as f64 * 1.7).sin());
                (u, [p[0] + e, p[1] - e])
            })
            .collect();
        let cal = fit_affine(&pairs, 1.0).expect("fits");
        assert_eq!(cal.samples, 10);
        assert!(cal.rms_px < 0.3, "{}", cal.rms_px);
        assert!((cal.map.px_per_um() - 0.515).abs() < 0.002);
        assert!((cal.map.rotation_deg() - 4.0).abs() < 0.2);
        let target = [640.0, 512.0];
        let um = cal.map.to_um(target).expect("invertible");
        let back = m.to_px(um);
        assert!(
            (back[0] - target[0]).abs() < 0.5 && (back[1] - target[1]).abs() < 0.5,
            "{back:?}"
        );
        let d = cal.map.delta_um([10.0, 0.0]).expect("invertible");
        assert!(((d[0].powi(2) + d[1].powi(2)).sqrt() - 10.0 / 0.515).abs() < 0.2);
    }

    #[test]
    fn slip_gives_a_residual_that_is_refused() {
        let m = truth();
        let pairs: Vec<_> = calibration_pattern([0.0, 0.0], 150.0)
            .into_iter()
            .map(|u| {
                let p = m.to_px(u);
                // Backlash: moves in -x lose 30 um.
                let slip = if u[0] < 0.0 { 15.0 } else { 0.0 };
                (u, [p[0] + slip, p[1]])
            })
            .collect();
        let err = fit_affine(&pairs, 1.5).expect_err("refused");
        assert!(err.to_string().contains("residual"), "{err}");
    }

    #[test]
    fn one_mistracked_point_is_dropped_but_slip_is_not_forgiven() {
        let m = truth();
        let mut pairs: Vec<_> = calibration_pattern([0.0, 0.0], 150.0)
            .into_iter()
            .map(|u| (u, m.to_px(u)))
            .collect();
        pairs[3].1[0] += 14.0; // the template matched something else once
        assert!(fit_affine(&pairs, 1.5).is_err());
        let cal = fit_affine_robust(&pairs, 1.5, 2).expect("outlier dropped");
        assert_eq!(cal.samples, 9);
        assert!(cal.rms_px < 0.1);
        let slip: Vec<_> = calibration_pattern([0.0, 0.0], 150.0)
            .into_iter()
            .map(|u| {
                let p = m.to_px(u);
                (
                    u,
                    [
                        p[0] + if u[0] < 0.0 { 15.0 } else { 0.0 },
                        p[1] + if u[1] > 0.0 { 12.0 } else { 0.0 },
                    ],
                )
            })
            .collect();
        assert!(fit_affine_robust(&slip, 1.5, 2).is_err());
    }

    #[test]
    fn degenerate_moves_are_refused() {
        let m = truth();
        let line: Vec<_> = (0..6)
            .map(|i| [i as f64 * 10.0, 0.0])
            .map(|u| (u, m.to_px(u)))
            .collect();
        let err = fit_affine(&line, 1.0).expect_err("one axis only");
        assert!(err.to_string().contains("span"), "{err}");
        let few: Vec<_> = line[..3].to_vec();
        assert!(fit_affine(&few, 1.0)
            .expect_err("few")
            .to_string()
            .contains("at least 4"));
        let nan = vec![([f64::NAN, 0.0], [0.0, 0.0]); 5];
        assert!(fit_affine(&nan, 1.0).is_err());
    }
}
