//! Numbers echoed back in messages: never hundreds of digits.
//!
//! [`Num`] prints an `f64` with the shortest digits that read back as the
//! same value (so a number a person typed comes back as typed), in plain
//! form for 1e-5 <= |v| < 1e16 and in exponent form outside it, where plain
//! form would print up to 300 digits. Use it wherever a message shows a
//! number that came from outside (a flag, a rig file, a command argument).
//!
//! ```
//! use numfmt::Num;
//! assert_eq!(Num(1e308).to_string(), "1e308");
//! assert_eq!(Num(-1e-300).to_string(), "-1e-300");
//! assert_eq!(Num(12500.0001).to_string(), "12500.0001");
//! assert_eq!(Num(f64::NAN).to_string(), "NaN");
//! ```
#![warn(missing_docs)]

use std::fmt;

/// Below this magnitude (and above zero) plain form needs more than five leading zeros.
const PLAIN_MIN: f64 = 1e-5;
/// From this magnitude on plain form needs more than sixteen digits.
const PLAIN_MAX: f64 = 1e16;

/// An `f64` formatted for a message (see the crate docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        let a = v.abs();
        if !v.is_finite() || a == 0.0 || (PLAIN_MIN..PLAIN_MAX).contains(&a) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

/// Three numbers as `(x, y, z)`, each as [`Num`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num3(pub [f64; 3]);

impl fmt::Display for Num3 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.0;
        write!(f, "({}, {}, {})", Num(x), Num(y), Num(z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extremes_are_short_and_read_back_exactly() {
        for v in [
            1e308,
            -1e308,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            1e-300,
            -1e-6,
            1e16,
            123_456_789_012_345_680_000.0,
        ] {
            let s = Num(v).to_string();
            assert!(s.len() <= 24, "{v:?} printed as {s} ({} chars)", s.len());
            assert!(s.contains('e'), "{s}");
            assert_eq!(s.parse::<f64>().ok(), Some(v), "{s} does not read back");
        }
    }

    #[test]
    fn everyday_numbers_print_as_typed() {
        let cases = [
            (0.0, "0"),
            (-0.0, "-0"),
            (250.5, "250.5"),
            (12_500.0, "12500"),
            (12_500.000_1, "12500.0001"),
            (0.1, "0.1"),
            (1e-5, "0.00001"),
            (-3.25, "-3.25"),
            (9_999_999_999_999_998.0, "9999999999999998"),
        ];
        for (v, want) in cases {
            assert_eq!(Num(v).to_string(), want);
        }
        assert_eq!(Num(f64::INFINITY).to_string(), "inf");
        assert_eq!(Num(f64::NEG_INFINITY).to_string(), "-inf");
        assert_eq!(Num3([1.5, -1e300, 0.0]).to_string(), "(1.5, -1e300, 0)");
    }

    #[test]
    fn no_number_prints_long() {
        // A spread of magnitudes across the whole f64 range, both signs.
        let mut v = 5e-324_f64;
        while v.is_finite() {
            for x in [v, -v, v * 1.234_567_890_123, -v / 3.0] {
                let s = Num(x).to_string();
                assert!(s.len() <= 25, "{x:e} printed as {s}");
                assert_eq!(s.parse::<f64>().ok(), Some(x), "{s}");
            }
            v *= 7.0;
        }
    }
}
