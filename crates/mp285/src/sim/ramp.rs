//! A move's speed profile: constant acceleration up to the top speed,
//! cruise, constant deceleration to rest (a trapezoid, or a triangle when
//! the move is too short to reach the top speed). Stepper-driven stages
//! and manipulators move this way; a move that starts at full speed would
//! skip steps.

/// A trapezoidal speed profile: top speed and acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    /// Top speed, um/s.
    pub speed_um_s: f64,
    /// Acceleration (and deceleration), um/s^2; `None`: full speed at once.
    pub accel_um_s2: Option<f64>,
}

impl Ramp {
    /// A profile of `speed_um_s` reached at `accel_um_s2`.
    pub fn new(speed_um_s: f64, accel_um_s2: Option<f64>) -> Ramp {
        Ramp {
            speed_um_s,
            accel_um_s2,
        }
    }

    fn accel(&self) -> Option<f64> {
        self.accel_um_s2.filter(|a| a.is_finite() && *a > 0.0)
    }

    fn speed(&self) -> f64 {
        if self.speed_um_s.is_finite() && self.speed_um_s > 0.0 {
            self.speed_um_s
        } else {
            1.0
        }
    }

    /// How long a move of `dist_um` takes, s.
    pub fn duration_s(&self, dist_um: f64) -> f64 {
        let d = dist_um.abs();
        if !d.is_finite() || d == 0.0 {
            return 0.0;
        }
        let v = self.speed();
        match self.accel() {
            None => d / v,
            Some(a) => {
                let ramp_d = v * v / a; // accelerating and braking together
                if d >= ramp_d {
                    d / v + v / a
                } else {
                    2.0 * (d / a).sqrt()
                }
            }
        }
    }

    /// How long a move of `dist_um` takes, ns (rounded up).
    pub fn duration_ns(&self, dist_um: f64) -> u64 {
        let s = (self.duration_s(dist_um) * 1e9).ceil();
        if s.is_finite() && s > 0.0 {
            s.min(1e15) as u64 // ok: finite, non-negative, capped
        } else {
            0
        }
    }

    /// The fraction (0 to 1) of a `dist_um` move covered `t_s` seconds after it started.
    pub fn fraction(&self, dist_um: f64, t_s: f64) -> f64 {
        let d = dist_um.abs();
        let total = self.duration_s(d);
        if !(d > 0.0 && total > 0.0) || t_s >= total {
            return 1.0;
        }
        if t_s <= 0.0 {
            return 0.0;
        }
        let v = self.speed();
        let covered = match self.accel() {
            None => v * t_s,
            Some(a) => {
                let peak = v.min((a * d).sqrt()); // the speed actually reached
                let t_up = peak / a;
                let t_cruise = total - 2.0 * t_up;
                if t_s < t_up {
                    0.5 * a * t_s * t_s
                } else if t_s < t_up + t_cruise {
                    0.5 * a * t_up * t_up + peak * (t_s - t_up)
                } else {
                    let left = total - t_s;
                    d - 0.5 * a * left * left
                }
            }
        };
        (covered / d).clamp(0.0, 1.0)
    }

    /// The highest speed a `dist_um` move reaches, um/s.
    pub fn peak_um_s(&self, dist_um: f64) -> f64 {
        let v = self.speed();
        match self.accel() {
            None => v,
            Some(a) => v.min((a * dist_um.abs()).sqrt()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_move_ramps_up_cruises_and_ramps_down() {
        // 3000 um/s reached at 30 000 um/s^2: 0.1 s and 150 um each way.
        let r = Ramp::new(3000.0, Some(30_000.0));
        assert!((r.duration_s(3000.0) - 1.1).abs() < 1e-12);
        assert!((r.fraction(3000.0, 0.1) - 150.0 / 3000.0).abs() < 1e-12);
        assert!((r.fraction(3000.0, 0.55) - 0.5).abs() < 1e-12, "symmetric");
        assert!((r.fraction(3000.0, 1.0) - (3000.0 - 150.0) / 3000.0).abs() < 1e-12);
        assert_eq!(r.fraction(3000.0, 2.0), 1.0);
        assert_eq!(r.peak_um_s(3000.0), 3000.0);
    }

    #[test]
    fn a_short_move_never_reaches_the_top_speed() {
        let r = Ramp::new(3000.0, Some(30_000.0));
        // 30 um: a triangle, 2 sqrt(d / a) = 2 sqrt(0.001) s.
        assert!((r.duration_s(30.0) - 2.0 * 0.001f64.sqrt()).abs() < 1e-12);
        assert!(r.peak_um_s(30.0) < 1000.0);
        // Never faster than the top speed, and monotonic.
        let mut last = 0.0;
        for k in 0..=100 {
            let f = r.fraction(30.0, r.duration_s(30.0) * k as f64 / 100.0);
            assert!(f >= last);
            last = f;
        }
        assert_eq!(last, 1.0);
    }

    #[test]
    fn without_a_ramp_the_speed_is_constant() {
        let r = Ramp::new(200.0, None);
        assert_eq!(r.duration_ns(1000.0), 5_000_000_000);
        assert!((r.fraction(1000.0, 2.5) - 0.5).abs() < 1e-12);
        assert_eq!(Ramp::new(200.0, Some(0.0)).duration_s(1000.0), 5.0);
    }
}
