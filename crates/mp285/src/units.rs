//! Micrometres, microsteps and the velocity word.
//!
//! The program speaks micrometres; microsteps exist only inside this crate.
//! The conversion factor is STEP_DIV from the status block; 25 microsteps per
//! micrometre is only the default until the block has been read.
//!
//! Velocity: the `V` word carries the speed in bits 0-14 and the resolution in
//! bit 15. This crate takes the speed field to be micrometres per second in
//! both resolutions (the reading of most public drivers, and the one that
//! matches XSPEED 200 on a real unit being a usable speed), and refuses
//! speeds above [`MAX_FINE_UM_S`] (fine) and [`MAX_COARSE_UM_S`] (coarse),
//! the lowest maxima any public source quotes, so a disagreement between
//! sources can only make a move slower than asked, never faster.

/// Microsteps per micrometre until STEP_DIV has been read.
pub const DEFAULT_STEP_DIV: u16 = 25;
/// Highest fine-resolution speed accepted, um/s.
pub const MAX_FINE_UM_S: u16 = 1310;
/// Highest coarse-resolution speed accepted, um/s.
pub const MAX_COARSE_UM_S: u16 = 3000;
/// The resolution bit of the `V` word.
pub const FINE_BIT: u16 = 0x8000;

/// Step resolution of a move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Resolution {
    /// 10 microsteps per step: faster, coarser.
    Coarse,
    /// 50 microsteps per step: smoother, slower.
    Fine,
}

/// A velocity the controller accepts: whole um/s and a resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Velocity {
    um_s: u16,
    resolution: Resolution,
}

impl Velocity {
    /// A velocity of `um_s` um/s, `None` if zero or above the resolution's maximum.
    pub fn new(um_s: u16, resolution: Resolution) -> Option<Velocity> {
        let max = match resolution {
            Resolution::Fine => MAX_FINE_UM_S,
            Resolution::Coarse => MAX_COARSE_UM_S,
        };
        (1..=max).contains(&um_s).then_some(Velocity { um_s, resolution })
    }

    /// The velocity for `v` um/s: fine resolution when it allows that speed,
    /// coarse above; `None` if not finite, below 0.5 or above the coarse maximum.
    pub fn from_um_s(v: f64) -> Option<Velocity> {
        if !v.is_finite() || !(0.5..=f64::from(MAX_COARSE_UM_S)).contains(&v) {
            return None;
        }
        let um_s = v.round() as u16; // ok: range checked just above
        let res = if um_s <= MAX_FINE_UM_S {
            Resolution::Fine
        } else {
            Resolution::Coarse
        };
        Velocity::new(um_s, res)
    }

    /// Decodes a `V` / XSPEED word (no range check: it describes what the controller holds).
    pub fn from_word(w: u16) -> Velocity {
        let resolution = if w & FINE_BIT != 0 {
            Resolution::Fine
        } else {
            Resolution::Coarse
        };
        Velocity {
            um_s: w & !FINE_BIT,
            resolution,
        }
    }

    /// The `V` word.
    pub fn word(&self) -> u16 {
        let bit = if self.resolution == Resolution::Fine {
            FINE_BIT
        } else {
            0
        };
        (self.um_s & !FINE_BIT) | bit
    }

    /// Speed in um/s.
    pub fn um_s(&self) -> u16 {
        self.um_s
    }

    /// The resolution.
    pub fn resolution(&self) -> Resolution {
        self.resolution
    }
}

/// Converts between micrometres and microsteps with a given STEP_DIV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scale {
    step_div: u16,
}

impl Default for Scale {
    fn default() -> Self {
        Scale {
            step_div: DEFAULT_STEP_DIV,
        }
    }
}

impl Scale {
    /// A scale of `step_div` microsteps per um; `None` for zero.
    pub fn new(step_div: u16) -> Option<Scale> {
        (step_div > 0).then_some(Scale { step_div })
    }

    /// Microsteps per micrometre.
    pub fn step_div(&self) -> u16 {
        self.step_div
    }

    /// Micrometres to the nearest microstep, `None` if not finite or out of i32.
    pub fn to_steps(&self, um: f64) -> Option<i32> {
        let s = (um * f64::from(self.step_div)).round();
        (s.is_finite() && s >= f64::from(i32::MIN) && s <= f64::from(i32::MAX)).then_some(s as i32)
    }

    /// The microstep nearest `um` that lies within `[lo, hi]` um.
    ///
    /// Rounding to the nearest microstep can carry a target at the edge of
    /// the envelope just outside it (0.02 um at STEP_DIV 25); the step is
    /// then taken one towards the inside. `None` if `um` is not finite, no
    /// whole microstep lies within the bounds, or it is out of i32.
    pub fn to_steps_within(&self, um: f64, lo: f64, hi: f64) -> Option<i32> {
        let mut s = i64::from(self.to_steps(um)?);
        let um_of = |s: i64| s as f64 / f64::from(self.step_div); // ok: |s| <= 2^31, exact in f64
                                                                  // At most two steps each way: the rounding moved less than one.
        for _ in 0..2 {
            if um_of(s) > hi {
                s -= 1;
            } else if um_of(s) < lo {
                s += 1;
            }
        }
        let inside = um_of(s) >= lo && um_of(s) <= hi;
        inside.then(|| i32::try_from(s).ok()).flatten()
    }

    /// Microsteps to micrometres.
    pub fn to_um(&self, steps: i32) -> f64 {
        f64::from(steps) / f64::from(self.step_div)
    }

    /// Three axes to micrometres.
    pub fn to_um3(&self, s: [i32; 3]) -> [f64; 3] {
        s.map(|v| self.to_um(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_within_never_leave_the_bounds() {
        let sc = Scale::default();
        // 100.03 um rounds to 2501 steps = 100.04 um, past a 100.035 um edge.
        assert_eq!(sc.to_steps(100.03), Some(2501));
        assert_eq!(sc.to_steps_within(100.03, -100.035, 100.035), Some(2500));
        assert_eq!(sc.to_steps_within(-100.03, -100.035, 100.035), Some(-2500));
        // Inside and representable: unchanged.
        assert_eq!(sc.to_steps_within(12.5, 0.0, 200.0), Some(313));
        assert_eq!(sc.to_steps_within(200.0, 0.0, 200.0), Some(5000));
        // No whole microstep between the bounds.
        assert_eq!(sc.to_steps_within(10.01, 10.005, 10.015), None);
        assert_eq!(sc.to_steps_within(f64::NAN, 0.0, 1.0), None);
        assert_eq!(sc.to_steps_within(1e300, -1e301, 1e301), None);
    }

    #[test]
    fn steps_within_hold_for_many_edges() {
        for div in [1u16, 10, 25, 50, 64] {
            let sc = Scale::new(div).unwrap_or_default();
            for i in 0..2000 {
                let hi = f64::from(i) * 0.0137 + 0.001;
                let lo = -hi * 0.7;
                for t in [hi, lo, hi * 0.999, (lo + hi) / 2.0] {
                    // 0 lies inside every one of these envelopes, so a step always exists.
                    let s = sc
                        .to_steps_within(t, lo, hi)
                        .unwrap_or_else(|| panic!("div {div}: no step for {t} in [{lo}, {hi}]"));
                    let um = sc.to_um(s);
                    assert!(
                        um >= lo && um <= hi,
                        "div {div}: {t} -> {s} steps = {um}, outside [{lo}, {hi}]"
                    );
                    assert!((um - t).abs() <= 1.0 / f64::from(div) + 1e-9, "{t} -> {um}");
                }
            }
        }
    }
}
