//! The pipette's shaft direction measured during the calibration: the
//! configured `pipette.axis_deg` is the operator's estimate, and a few
//! degrees off it put the glass a millimetre up the shaft a hundred
//! micrometres to the side of where the clearance model keeps it.
//!
//! The calibration's frames show the raised tip, in focus, at several
//! places; the first and the one moved furthest across the configured axis
//! are kept ([`ShaftFrames`]), and [`vision::shaft_direction`] measures the
//! direction from the pair.

use clock::Clock;
use rig::{Camera, FocusDrive, Frame, Injector, Manipulator, Stage};

use crate::job::Job;
use crate::sink::Level;

/// The furthest the measured direction may lie from the configured one, degrees.
const MAX_DEV_DEG: f64 = 15.0;

/// A move across the axis shorter than this (px) measures nothing.
const MIN_ACROSS_PX: f64 = 20.0;

/// One kept calibration frame and where the tip was in it.
#[derive(Debug, Clone)]
struct Kept {
    data: Vec<u8>,
    tip: (f64, f64),
}

/// The calibration's first frame and the one with the tip moved furthest
/// across the configured axis from it.
#[derive(Debug, Clone, Default)]
pub(crate) struct ShaftFrames {
    first: Option<Kept>,
    across: Option<(Kept, f64)>,
}

impl ShaftFrames {
    /// Offers `frame` with the tip at `tip`; `axis` is the configured
    /// direction (unit) from the tip back up the shaft.
    pub(crate) fn offer(&mut self, frame: &Frame, tip: (f64, f64), axis: (f64, f64)) {
        let kept = || Kept {
            data: frame.data.clone(),
            tip,
        };
        let Some(first) = &self.first else {
            self.first = Some(kept());
            return;
        };
        let side = ((tip.0 - first.tip.0) * -axis.1 + (tip.1 - first.tip.1) * axis.0).abs();
        if self.across.as_ref().is_none_or(|(_, s)| side > *s) {
            self.across = Some((kept(), side));
        }
    }
}

impl<C, F, M, S, I, K> Job<'_, C, F, M, S, I, K>
where
    C: Camera,
    F: FocusDrive,
    M: Manipulator,
    S: Stage,
    I: Injector,
    K: Clock,
{
    /// Measures the shaft's direction from the calibration's kept frames
    /// and uses it in place of the configured `pipette.axis_deg`; keeps the
    /// configured one (logged at WARNING) when the frames do not show the
    /// shaft, or show it too far from the configuration to trust.
    pub(crate) fn measure_shaft(&mut self, frames: ShaftFrames) {
        let configured = self.cfg.pipette.axis_deg;
        let (w, h) = (self.frame.width, self.frame.height);
        let measured = match (&frames.first, &frames.across) {
            (Some(a), Some((b, side))) if *side >= MIN_ACROSS_PX => {
                let search = vision::ShaftSearch {
                    guess_deg: configured,
                    max_dev_deg: MAX_DEV_DEG,
                    ..vision::ShaftSearch::default()
                };
                match (
                    vision::ImageView::packed(&a.data, w, h),
                    vision::ImageView::packed(&b.data, w, h),
                ) {
                    (Ok(va), Ok(vb)) => vision::shaft_direction(&va, &vb, (a.tip, b.tip), &search),
                    _ => None,
                }
            }
            _ => None,
        };
        let pipette = &self.cfg.pipette;
        let accepted = measured.filter(|&deg| {
            let with = crate::PipetteConfig {
                axis_deg: deg,
                ..pipette.clone()
            };
            with.validate().is_ok()
        });
        match accepted {
            Some(deg) => {
                self.log(
                    Level::Info,
                    &format!(
                        "pipette shaft measured at {deg:.1} deg in the image (configured {configured:.1} deg): \
                         the approach lines and the clearance model use {deg:.1} deg"
                    ),
                );
                self.cfg.pipette.axis_deg = deg;
            }
            None => self.log(
                Level::Warn,
                &format!(
                    "pipette shaft not measured from the calibration's frames: the configured \
                     {configured:.1} deg is used (set pipette.angle_deg to the real pipette's)"
                ),
            ),
        }
    }
}
