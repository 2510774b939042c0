//! The optics model: how blur and contrast change with defocus.
//!
//! Bright field at NA 0.1: a point `d` um from the focal plane spreads into a
//! disc of radius about NA x d, whose standard deviation is about half that;
//! diffraction sets a floor of about 1.2 um. Out-of-focus absorbers also lose
//! contrast, which keeps the focus curve falling over several hundred um.

/// Numerical aperture of the objective.
pub const NA: f64 = 0.1;
/// Standard deviation of the in-focus blur, um (diffraction and aberrations).
pub const FOCUS_SIGMA_UM: f64 = 1.2;
/// Defocus at which the contrast of the sample has halved, um.
pub const HALF_CONTRAST_UM: f64 = 600.0;

/// Blur standard deviation in pixels at `defocus_um` for pixels of `um_per_px`.
pub fn blur_sigma_px(defocus_um: f64, um_per_px: f64) -> f64 {
    let geo = 0.5 * NA * defocus_um.abs();
    let s = (FOCUS_SIGMA_UM * FOCUS_SIGMA_UM + geo * geo).sqrt();
    let s = s / um_per_px.max(1e-6);
    if s.is_finite() {
        s
    } else {
        0.0
    }
}

/// Fraction of the in-focus contrast left at `defocus_um` (1 in focus).
pub fn contrast(defocus_um: f64) -> f64 {
    let q = defocus_um / HALF_CONTRAST_UM;
    let c = 1.0 / (1.0 + q * q);
    if c.is_finite() {
        c
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_and_contrast_are_symmetric_and_monotonic() {
        assert!((blur_sigma_px(0.0, 2.0) - 0.6).abs() < 1e-12);
        assert_eq!(blur_sigma_px(100.0, 2.0), blur_sigma_px(-100.0, 2.0));
        assert!(blur_sigma_px(200.0, 2.0) > blur_sigma_px(100.0, 2.0));
        assert!((blur_sigma_px(200.0, 2.0) - 5.0).abs() < 0.1);
        assert_eq!(contrast(0.0), 1.0);
        assert!((contrast(600.0) - 0.5).abs() < 1e-12);
        assert!(contrast(f64::INFINITY) == 0.0 && blur_sigma_px(f64::NAN, 2.0) == 0.0);
    }
}
