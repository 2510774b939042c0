//! The microscope's optics, in the one struct every setting that depends on
//! them reads: the pixel size in object space and the depth of field.
//!
//! The depth of field is the paper's Eq. 5,
//! `D = 1e-3 / (7 A M) mm + lambda / (2 A^2)`, with A the objective's
//! numerical aperture and M the total magnification (objective, camera
//! adapter and the eyepiece the formula was written for): 63.2 um for the
//! rig's 4x / NA 0.1 objective, 10x eyepiece and green light.

use crate::error::ControlError;

/// The optics of a rig.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Optics {
    /// Numerical aperture of the objective.
    pub na: f64,
    /// Total magnification M of Eq. 5 (objective x adapter x eyepiece).
    pub magnification: f64,
    /// Illumination wavelength, um.
    pub wavelength_um: f64,
    /// Object-space pixel size, um/px.
    pub um_per_px: f64,
}

impl Default for Optics {
    /// The rig of RIG.md: 4x NA 0.1 objective, 0.65x adapter, 10x eyepiece
    /// (M = 40 for the depth of field), 550 nm, 2.0 um/px.
    fn default() -> Self {
        Self {
            na: 0.1,
            magnification: 40.0,
            wavelength_um: 0.55,
            um_per_px: 2.0,
        }
    }
}

impl Optics {
    /// The depth of field, um (Eq. 5).
    pub fn depth_of_field_um(&self) -> f64 {
        1.0e3 / (7.0 * self.na * self.magnification) + self.wavelength_um / (2.0 * self.na * self.na)
    }

    /// Checks that the numbers describe a microscope.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the setting and its range.
    pub fn validate(&self) -> Result<(), ControlError> {
        let ranges = [
            ("optics.na", self.na, 0.01, 1.6),
            ("optics.magnification", self.magnification, 0.1, 10_000.0),
            ("optics.wavelength_um", self.wavelength_um, 0.2, 2.0),
            ("optics.um_per_px", self.um_per_px, 0.01, 1_000.0),
        ];
        for (name, v, lo, hi) in ranges {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(ControlError::InvalidConfig {
                    what: format!("{name} must be in [{lo}, {hi}], got {}", numfmt::Num(v)),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rigs_depth_of_field_is_the_papers() {
        let d = Optics::default().depth_of_field_um();
        assert!((d - 63.2).abs() < 0.05, "{d}");
        // A wider aperture focuses thinner.
        let wide = Optics {
            na: 0.3,
            ..Optics::default()
        };
        assert!(wide.depth_of_field_um() < d / 3.0);
    }

    #[test]
    fn impossible_optics_are_named() {
        Optics::default().validate().expect("valid");
        for (o, word) in [
            (
                Optics {
                    na: 0.0,
                    ..Optics::default()
                },
                "optics.na",
            ),
            (
                Optics {
                    um_per_px: f64::NAN,
                    ..Optics::default()
                },
                "optics.um_per_px",
            ),
            (
                Optics {
                    wavelength_um: 550.0,
                    ..Optics::default()
                },
                "optics.wavelength_um",
            ),
        ] {
            let e = o.validate().expect_err("invalid");
            assert!(e.to_string().contains(word), "{e}");
        }
    }
}
