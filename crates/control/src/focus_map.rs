//! The dish's focus plane and the 3-frame check of its prediction, as pure
//! logic: no device, no clock.
//!
//! A dish bottom is a tilted plane, so the focus z of a field is close to
//! `z = a + b x + c y` over the stage position (x, y) of the field. The
//! [`FocusMap`] fits that plane by least squares to the fields focused so
//! far; in a new field, a [`FocusCheck`] images the predicted z and one
//! step below and above it. When the predicted z is the best of the three
//! and the curve falls on both sides (a peak), the field is focused at the
//! vertex of a Gaussian through the three samples. When an outer plane is
//! the best, a check allowed to climb ([`FocusCheck::with_climb`]) steps on
//! beyond it until a score falls and focuses at the vertex through the best
//! and its neighbours; otherwise the caller runs the full two-phase search
//! ([`crate::autofocus::AutofocusSearch`]).
//!
//! ```
//! use control::focus_map::{CheckOutcome, FocusCheck, FocusMap};
//! let mut map = FocusMap::new();
//! // Three fields focused by the full search on a dish tilted 0.01 in x.
//! for (x, y) in [(0.0, 0.0), (3000.0, 0.0), (0.0, 2600.0)] {
//!     map.add([x, y], 4000.0 + 0.01 * x);
//! }
//! let z = map.predict([6000.0, 2600.0]).expect("three fields fit a plane");
//! assert!((z - 4060.0).abs() < 1e-6);
//! // A focus curve peaking 8 um above the prediction.
//! let curve = |t: f64| 1.0e6 + 3.0e6 * (-((t - (z + 8.0)) / 45.0).powi(2)).exp();
//! let mut check = FocusCheck::new(z, 50.0, (0.0, 12_000.0), 0.05).expect("inside the range");
//! while let Some(t) = check.next_z() {
//!     check.feed(curve(t));
//! }
//! match check.outcome() {
//!     Some(CheckOutcome::Confirmed { z_um }) => assert!((z_um - (z + 8.0)).abs() < 4.0),
//!     other => panic!("{other:?}"),
//! }
//! ```

use crate::autofocus::three_point_fit;

/// One field focused: its stage position (um) and focus z (um).
type Point = ([f64; 2], f64);

/// The fields focused so far and the plane through them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FocusMap {
    points: Vec<Point>,
    /// Fields further than this from the plane (um) are left out of it.
    outlier_um: Option<f64>,
}

/// A plane `z = a + b (x - x0) + c (y - y0)` over stage positions, um.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// The focus z at the centroid of the fields, um.
    pub a: f64,
    /// dz/dx.
    pub b: f64,
    /// dz/dy.
    pub c: f64,
    /// The centroid of the fields (x0, y0), um.
    pub origin: [f64; 2],
}

impl Plane {
    /// The plane's z at stage position `p`.
    pub fn z_at(&self, p: [f64; 2]) -> f64 {
        self.a + self.b * (p[0] - self.origin[0]) + self.c * (p[1] - self.origin[1])
    }
}

impl FocusMap {
    /// No field focused yet; every field fits the plane.
    pub fn new() -> Self {
        Self::default()
    }

    /// No field focused yet; a field further than `outlier_um` from the
    /// plane of the others (a step in the dish bottom, a slide's edge) is
    /// left out of the plane, so one such field does not tilt the
    /// predictions of all the others.
    pub fn with_outliers_beyond(outlier_um: f64) -> Self {
        Self {
            points: Vec::new(),
            outlier_um: (outlier_um.is_finite() && outlier_um > 0.0).then_some(outlier_um),
        }
    }

    /// Records that the field at stage position `stage_um` is in focus at `z_um`.
    /// Non-finite values are ignored (they fit no plane).
    pub fn add(&mut self, stage_um: [f64; 2], z_um: f64) {
        if stage_um.iter().all(|v| v.is_finite()) && z_um.is_finite() {
            self.points.push((stage_um, z_um));
        }
    }

    /// How many fields the map holds.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True before the first field is added.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The least-squares plane through the fields, `None` before the first.
    ///
    /// A direction the fields do not span (one field, or a single row of
    /// them) gets no slope: the plane is level along it, so a prediction
    /// off the row is the row's own z there (the minimum-norm solution,
    /// not an extrapolation of noise).
    ///
    /// With an outlier distance, the field furthest from the plane of the
    /// others (fitted without it: a field at the end of a row would tilt its
    /// own fit towards it) is left out while it is beyond that distance and
    /// more than three fields remain.
    pub fn plane(&self) -> Option<Plane> {
        let mut kept = self.points.clone();
        if let Some(limit) = self.outlier_um {
            while kept.len() > 3 {
                let worst = (0..kept.len())
                    .filter_map(|i| {
                        let mut others = kept.clone();
                        let (s, z) = others.remove(i);
                        fit(&others).map(|p| (i, (z - p.z_at(s)).abs()))
                    })
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                match worst {
                    Some((i, d)) if d > limit => {
                        kept.remove(i);
                    }
                    _ => break,
                }
            }
        }
        fit(&kept)
    }

    /// The focus z the plane predicts at `stage_um`, `None` before the first field.
    pub fn predict(&self, stage_um: [f64; 2]) -> Option<f64> {
        let z = self.plane()?.z_at(stage_um);
        z.is_finite().then_some(z)
    }
}

/// The least-squares plane through `points` (see [`FocusMap::plane`]).
fn fit(points: &[Point]) -> Option<Plane> {
    let n = points.len();
    if n == 0 {
        return None;
    }
    let nf = n as f64;
    let mean = |f: &dyn Fn(&Point) -> f64| points.iter().map(f).sum::<f64>() / nf;
    let (x0, y0, z0) = (mean(&|p| p.0[0]), mean(&|p| p.0[1]), mean(&|p| p.1));
    // Normal equations of the slopes about the centroid.
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(s, z) in points {
        let (dx, dy, dz) = (s[0] - x0, s[1] - y0, z - z0);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
        sxz += dx * dz;
        syz += dy * dz;
    }
    let (b, c) = min_norm_2x2([[sxx, sxy], [sxy, syy]], [sxz, syz]);
    Some(Plane {
        a: z0,
        b,
        c,
        origin: [x0, y0],
    })
}

/// Solves the symmetric positive semi-definite 2x2 system `m s = r` for the
/// solution of least norm: a direction with (almost) no spread gets no slope.
fn min_norm_2x2(m: [[f64; 2]; 2], r: [f64; 2]) -> (f64, f64) {
    let (p, q, s) = (m[0][0], m[0][1], m[1][1]);
    // Eigen-decomposition of [[p, q], [q, s]].
    let tr = p + s;
    let disc = ((p - s) * (p - s) + 4.0 * q * q).sqrt();
    let (l1, l2) = (0.5 * (tr + disc), 0.5 * (tr - disc));
    if !(l1.is_finite() && l1 > 0.0) {
        return (0.0, 0.0);
    }
    // Unit eigenvector of l1; the other is perpendicular.
    let v1 = if q.abs() > 1e-12 * l1 {
        let (x, y) = (l1 - s, q);
        let n = x.hypot(y);
        (x / n, y / n)
    } else if p >= s {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let v2 = (-v1.1, v1.0);
    // An eigenvalue this far below the largest is a direction the fields do not span.
    let tiny = 1e-9 * l1;
    let mut out = (0.0, 0.0);
    for (l, v) in [(l1, v1), (l2, v2)] {
        if l > tiny {
            let k = (v.0 * r[0] + v.1 * r[1]) / l;
            out.0 += k * v.0;
            out.1 += k * v.1;
        }
    }
    out
}

/// Why a prediction did not pass its check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CheckFailure {
    /// A plane a step away from the prediction scored higher: the focus lies elsewhere.
    NotBest {
        /// The z that scored highest, um.
        best_um: f64,
    },
    /// The scores hardly fall on either side: no peak to focus on.
    NoPeak {
        /// How far the two outer scores fall below the middle one,
        /// together, as a fraction of it.
        fall: f64,
    },
    /// The three scores make no peak between the outer planes.
    NoVertex,
    /// A plane of the check lies outside the focus drive's range.
    OutOfRange,
}

impl CheckFailure {
    /// A short human description.
    pub fn describe(&self) -> String {
        match self {
            Self::NotBest { best_um } => {
                format!("the plane at z {best_um:.1} um scored higher than the predicted one")
            }
            Self::NoPeak { fall } => format!(
                "the scores fall only {:.1} % on the two sides (no peak)",
                100.0 * fall
            ),
            Self::NoVertex => "the three scores make no peak between the outer planes".into(),
            Self::OutOfRange => "a plane of the check lies outside the focus range".into(),
        }
    }
}

/// The end of a check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CheckOutcome {
    /// The prediction holds: the field is in focus at `z_um`.
    Confirmed {
        /// The vertex of the Gaussian through the best sample and its two neighbours, um.
        z_um: f64,
    },
    /// The prediction failed: run the full search.
    Failed(CheckFailure),
}

/// The check of a predicted focus z: drive it with `next_z` / `feed` (the
/// same shape as [`crate::autofocus::AutofocusSearch`]). Three frames:
/// the prediction, one step below and one above. When an outer plane
/// scores best, the focus lies beyond it, and (with
/// [`FocusCheck::with_climb`]) the check steps on that way until a score
/// falls, so a field a little off the dish's plane costs a frame or two
/// more, not a full search.
#[derive(Debug, Clone, PartialEq)]
pub struct FocusCheck {
    predicted: f64,
    step: f64,
    range: (f64, f64),
    /// The planes in the order imaged: the prediction first (its frame is
    /// the field's first sharp look, the one the job plans from while the
    /// others are taken), then one step below and one step above, then
    /// any climbed beyond the better of those.
    planes: Vec<f64>,
    scores: Vec<f64>,
    min_fall: f64,
    /// Planes the check may add beyond the first three.
    climb: usize,
    outcome: Option<CheckOutcome>,
}

impl FocusCheck {
    /// A check of `predicted_um` with planes `step_um` below and above it,
    /// all inside `range_um`; the outer scores must fall below the middle
    /// one by at least `min_fall` of it, together, to make a peak.
    ///
    /// # Errors
    /// [`CheckFailure::OutOfRange`] when a plane leaves `range_um` or a
    /// number is not finite or the step is not positive.
    pub fn new(
        predicted_um: f64,
        step_um: f64,
        range_um: (f64, f64),
        min_fall: f64,
    ) -> Result<Self, CheckFailure> {
        let planes = vec![predicted_um, predicted_um - step_um, predicted_um + step_um];
        let sane = step_um.is_finite() && step_um > 0.0 && min_fall.is_finite();
        if !sane
            || planes
                .iter()
                .any(|z| !z.is_finite() || *z < range_um.0 || *z > range_um.1)
        {
            return Err(CheckFailure::OutOfRange);
        }
        Ok(Self {
            predicted: predicted_um,
            step: step_um,
            range: range_um,
            planes,
            scores: Vec::with_capacity(3),
            min_fall,
            climb: 0,
            outcome: None,
        })
    }

    /// The same check allowed up to `planes` more, one step at a time
    /// beyond the outer plane that scored best (none by default).
    pub fn with_climb(mut self, planes: usize) -> Self {
        self.climb = planes;
        self
    }

    /// The predicted z under check.
    pub fn predicted_um(&self) -> f64 {
        self.predicted
    }

    /// The z to image next, `None` when the check is over.
    pub fn next_z(&self) -> Option<f64> {
        if self.outcome.is_some() {
            return None;
        }
        self.planes.get(self.scores.len()).copied()
    }

    /// Takes the score measured at [`FocusCheck::next_z`]; ignored once the check is over.
    pub fn feed(&mut self, score: f64) {
        if self.outcome.is_some() || self.scores.len() >= self.planes.len() {
            return;
        }
        self.scores.push(score);
        if self.scores.len() == self.planes.len() {
            self.judge();
        }
    }

    /// The samples so far: (z um, score).
    pub fn curve(&self) -> Vec<(f64, f64)> {
        self.planes
            .iter()
            .copied()
            .zip(self.scores.iter().copied())
            .collect()
    }

    /// The verdict, once the scores are in.
    pub fn outcome(&self) -> Option<&CheckOutcome> {
        self.outcome.as_ref()
    }

    /// With every plane so far scored: concludes, or plans one more plane.
    fn judge(&mut self) {
        if !self.scores.iter().all(|s| s.is_finite()) {
            self.outcome = Some(CheckOutcome::Failed(CheckFailure::NoVertex));
            return;
        }
        let mut curve = self.curve();
        curve.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The best sample; a tie goes to the prediction's side (the first found).
        let k = (0..curve.len()).fold(0, |b, i| if curve[i].1 > curve[b].1 { i } else { b });
        if k == 0 || k + 1 == curve.len() {
            let best_um = curve[k].0;
            let beyond = best_um + if k == 0 { -self.step } else { self.step };
            let climbed = self.planes.len() - 3;
            let inside = beyond >= self.range.0 && beyond <= self.range.1;
            if climbed < self.climb && inside {
                self.planes.push(beyond);
            } else {
                self.outcome = Some(CheckOutcome::Failed(CheckFailure::NotBest { best_um }));
            }
            return;
        }
        let ((z0, lo), (z1, mid), (z2, hi)) = (curve[k - 1], curve[k], curve[k + 1]);
        if hi >= mid {
            // A tie: no vertex between them to trust.
            self.outcome = Some(CheckOutcome::Failed(CheckFailure::NotBest { best_um: z2 }));
            return;
        }
        let fall = (2.0 * mid - lo - hi) / mid.abs().max(f64::MIN_POSITIVE);
        if fall < self.min_fall {
            self.outcome = Some(CheckOutcome::Failed(CheckFailure::NoPeak { fall }));
            return;
        }
        // A Gaussian through the raw scores (no floor: three samples cannot
        // tell it from the width); the middle sample is the best, so the
        // vertex lies between the outer planes.
        self.outcome = Some(match three_point_fit((z0, lo), (z1, mid), (z2, hi), 0.0) {
            Some(z) => CheckOutcome::Confirmed { z_um: z },
            None => CheckOutcome::Failed(CheckFailure::NoVertex),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plane_through_fields_on_a_tilted_dish_is_recovered() {
        let mut map = FocusMap::new();
        assert_eq!(map.predict([0.0, 0.0]), None);
        let truth = |p: [f64; 2]| 3900.0 + 0.011 * p[0] - 0.007 * p[1];
        for p in [
            [0.0, 0.0],
            [3000.0, 0.0],
            [6000.0, 0.0],
            [0.0, 2600.0],
            [3000.0, 2600.0],
        ] {
            map.add(p, truth(p));
        }
        let plane = map.plane().expect("fitted");
        assert!(
            (plane.b - 0.011).abs() < 1e-9 && (plane.c + 0.007).abs() < 1e-9,
            "{plane:?}"
        );
        let far = [12_000.0, 7800.0];
        assert!((map.predict(far).expect("predicted") - truth(far)).abs() < 1e-6);
    }

    #[test]
    fn one_field_or_one_row_predicts_no_slope_it_has_not_seen() {
        let mut map = FocusMap::new();
        map.add([0.0, 0.0], 4000.0);
        assert_eq!(map.predict([3000.0, 2600.0]), Some(4000.0));
        map.add([3000.0, 0.0], 4030.0);
        // Along the row the slope is measured; across it there is none to know.
        let z = map.predict([6000.0, 2600.0]).expect("predicted");
        assert!((z - 4060.0).abs() < 1e-9, "{z}");
        // A row along a diagonal: the slope across it is still zero.
        let mut diag = FocusMap::new();
        diag.add([0.0, 0.0], 100.0);
        diag.add([1000.0, 1000.0], 120.0);
        let across = diag.predict([1500.0, -500.0]).expect("predicted");
        assert!((across - 110.0).abs() < 1e-9, "{across}");
        diag.add([f64::NAN, 0.0], 1.0);
        diag.add([0.0, 0.0], f64::INFINITY);
        assert_eq!(diag.len(), 2, "non-finite fields are not kept");
    }

    #[test]
    fn noise_is_averaged_by_the_fit() {
        // +/-10 um of alternating error over a 4 x 3 grid: the fit's plane stays within it.
        let mut map = FocusMap::new();
        for j in 0..3 {
            for i in 0..4 {
                let p = [3000.0 * i as f64, 2600.0 * j as f64];
                let noise = if (i + j) % 2 == 0 { 10.0 } else { -10.0 };
                map.add(p, 4000.0 + 0.01 * p[0] + 0.005 * p[1] + noise);
            }
        }
        let z = map.predict([4500.0, 2600.0]).expect("predicted");
        assert!((z - (4000.0 + 45.0 + 13.0)).abs() < 10.0, "{z}");
    }

    #[test]
    fn a_field_off_the_plane_is_left_out_of_it() {
        let level = |p: [f64; 2]| 4000.0 + 0.01 * p[0];
        let mut map = FocusMap::with_outliers_beyond(50.0);
        let mut plain = FocusMap::new();
        for p in [[0.0, 0.0], [3000.0, 0.0], [6000.0, 0.0], [9000.0, 0.0]] {
            // The last field of the row sits on a 150 um step.
            let z = level(p) + if p[0] > 8000.0 { 150.0 } else { 0.0 };
            map.add(p, z);
            plain.add(p, z);
        }
        let at = [12_000.0, 2600.0];
        let z = map.predict(at).expect("predicted");
        assert!((z - level(at)).abs() < 1e-6, "{z}");
        let pulled = plain.predict(at).expect("predicted");
        assert!(
            (pulled - level(at)).abs() > 100.0,
            "without the limit the step tilts the plane: {pulled}"
        );
    }

    fn run(check: &mut FocusCheck, curve: impl Fn(f64) -> f64) -> CheckOutcome {
        let mut seen = Vec::new();
        while let Some(z) = check.next_z() {
            seen.push(z);
            check.feed(curve(z));
        }
        assert_eq!(seen.len(), 3, "three frames, no more");
        *check.outcome().expect("over")
    }

    /// A focus curve of its own (a Lorentzian on a floor, not the simulator's optics).
    fn lorentz(peak: f64, width: f64) -> impl Fn(f64) -> f64 {
        move |z| 2.0e6 + 5.0e6 / (1.0 + ((z - peak) / width).powi(2))
    }

    #[test]
    fn a_good_prediction_is_confirmed_and_refined() {
        for err in [-20.0, -8.0, 0.0, 5.0, 18.0] {
            let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 12_000.0), 0.05).expect("in range");
            match run(&mut c, lorentz(4000.0 + err, 40.0)) {
                CheckOutcome::Confirmed { z_um } => {
                    assert!(
                        (z_um - (4000.0 + err)).abs() < 0.5 * err.abs() + 1.0,
                        "{err}: {z_um}"
                    )
                }
                other => panic!("{err}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_wrong_prediction_or_a_flat_field_fails_the_check() {
        let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 12_000.0), 0.05).expect("in range");
        assert_eq!(
            run(&mut c, lorentz(4090.0, 40.0)),
            CheckOutcome::Failed(CheckFailure::NotBest { best_um: 4050.0 })
        );
        let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 12_000.0), 0.05).expect("in range");
        assert_eq!(
            run(&mut c, lorentz(3700.0, 40.0)),
            CheckOutcome::Failed(CheckFailure::NotBest { best_um: 3950.0 })
        );
        // Nothing to focus on: the scores are all but equal.
        let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 12_000.0), 0.05).expect("in range");
        let flat = |z: f64| 1.0e6 - (z - 4000.0).abs();
        assert!(matches!(
            run(&mut c, flat),
            CheckOutcome::Failed(CheckFailure::NoPeak { .. })
        ));
        assert_eq!(
            FocusCheck::new(30.0, 50.0, (0.0, 12_000.0), 0.05),
            Err(CheckFailure::OutOfRange)
        );
        assert_eq!(
            FocusCheck::new(f64::NAN, 50.0, (0.0, 12_000.0), 0.05),
            Err(CheckFailure::OutOfRange)
        );
    }

    /// Runs a check to its end; returns the outcome and the planes imaged.
    fn run_all(check: &mut FocusCheck, curve: impl Fn(f64) -> f64) -> (CheckOutcome, Vec<f64>) {
        let mut seen = Vec::new();
        while let Some(z) = check.next_z() {
            seen.push(z);
            check.feed(curve(z));
        }
        (*check.outcome().expect("over"), seen)
    }

    #[test]
    fn a_check_that_may_climb_follows_the_focus_beyond_its_planes() {
        // One plane more than it takes to pass the peak.
        for (peak, frames) in [(4070.0, 4), (4090.0, 5), (3840.0, 6)] {
            let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 12_000.0), 0.05)
                .expect("in range")
                .with_climb(3);
            let (outcome, seen) = run_all(&mut c, lorentz(peak, 40.0));
            match outcome {
                CheckOutcome::Confirmed { z_um } => assert!((z_um - peak).abs() < 12.0, "{peak}: {z_um}"),
                other => panic!("{peak}: {other:?}"),
            }
            assert_eq!(seen.len(), frames, "{peak}: {seen:?}");
            assert_eq!(&seen[..3], &[4000.0, 3950.0, 4050.0]);
        }
    }

    #[test]
    fn a_climb_ends_at_its_limit_or_the_range() {
        // Four steps beyond: not bracketed after 3 more planes.
        let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 12_000.0), 0.05)
            .expect("in range")
            .with_climb(3);
        let (outcome, seen) = run_all(&mut c, lorentz(4300.0, 40.0));
        assert_eq!(
            outcome,
            CheckOutcome::Failed(CheckFailure::NotBest { best_um: 4200.0 })
        );
        assert_eq!(seen, vec![4000.0, 3950.0, 4050.0, 4100.0, 4150.0, 4200.0]);
        // The range ends at 4060 um: no plane beyond it.
        let mut c = FocusCheck::new(4000.0, 50.0, (0.0, 4060.0), 0.05)
            .expect("in range")
            .with_climb(3);
        let (outcome, seen) = run_all(&mut c, lorentz(4090.0, 40.0));
        assert_eq!(
            outcome,
            CheckOutcome::Failed(CheckFailure::NotBest { best_um: 4050.0 })
        );
        assert_eq!(seen.len(), 3);
    }
}
