//! Image Process: what the sequence sees in one frame before it moves the
//! pipette (the embryos, the tip, and the embryo it would inject first).
//! The job's detection step and the console's Image Process button both
//! call these, so the console shows exactly what the sequence would do.

use clock::Clock;
use vision::{DetectConfig, Detector, Embryo, ImageView, TipFinder, TipMatch, VisionError};

use crate::config::{EntrySide, JobConfig};
use crate::geometry::visiting_order;

/// What one frame shows.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageProcess {
    /// The embryos found, in the detector's order.
    pub embryos: Vec<Embryo>,
    /// Detection compute time, ms (None without a stopwatch).
    pub detect_ms: Option<f64>,
    /// The pipette tip, when its template matched well enough.
    pub tip: Option<TipMatch>,
    /// Index in `embryos` of the first embryo the sequence would inject:
    /// the live one nearest the tip (or the pipette's entry point).
    pub first: Option<usize>,
}

/// Detects the embryos in `view`; `stopwatch` (a wall clock: the time is
/// reported, never acted on) times the detection.
pub fn detect_timed(
    detector: &mut Detector,
    view: &ImageView<'_>,
    cfg: &DetectConfig,
    stopwatch: Option<&dyn Clock>,
) -> (Result<Vec<Embryo>, VisionError>, Option<f64>) {
    let started = stopwatch.map(|c| c.now_ns());
    let found = detector.detect(view, cfg);
    let detect_ms = match (started, stopwatch) {
        (Some(t0), Some(c)) => Some(c.now_ns().saturating_sub(t0) as f64 * 1e-6),
        _ => None,
    };
    (found, detect_ms)
}

/// Where the visiting order starts when the tip has not been seen: the
/// middle of the frame edge the pipette comes in from.
pub fn entry_point(width: usize, height: usize, side: EntrySide) -> (f64, f64) {
    let (w, h) = (width as f64, height as f64);
    match side {
        EntrySide::Right => (w, h / 2.0),
        EntrySide::Left => (0.0, h / 2.0),
        EntrySide::Top => (w / 2.0, 0.0),
        EntrySide::Bottom => (w / 2.0, h),
    }
}

/// The embryos, the tip and the first target of one frame, with the job's settings.
///
/// # Errors
/// The vision's error for a frame it cannot process.
pub fn image_process(
    detector: &mut Detector,
    finder: &mut TipFinder,
    view: &ImageView<'_>,
    cfg: &JobConfig,
    stopwatch: Option<&dyn Clock>,
) -> Result<ImageProcess, VisionError> {
    let (found, detect_ms) = detect_timed(detector, view, &cfg.detect, stopwatch);
    let embryos = found?;
    let tip = finder.find(view, cfg.tip_min_score)?;
    let from = tip.map_or_else(
        || entry_point(view.width(), view.height(), cfg.pipette.entry),
        |m| m.tip,
    );
    let first = visiting_order(&embryos, from, cfg.pipette.axis(), cfg.pipette.approach_margin_px)
        .into_iter()
        .find(|&i| !embryos[i].dead);
    Ok(ImageProcess {
        embryos,
        detect_ms,
        tip,
        first,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clock::SimClock;

    /// A light field with dark rings of radius `r` px at `centres`.
    fn rings(w: usize, h: usize, centres: &[(f64, f64)], r: f64) -> Vec<u8> {
        let mut px = vec![200u8; w * h];
        for y in 0..h {
            for x in 0..w {
                for &(cx, cy) in centres {
                    let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                    if (d - r).abs() < 3.0 {
                        px[y * w + x] = 40;
                    }
                }
            }
        }
        px
    }

    #[test]
    fn without_a_tip_the_first_target_is_the_live_embryo_nearest_the_entry_point() {
        let (w, h) = (320usize, 240usize);
        // Not in a row along the pipette: neither lies in the other's way.
        let px = rings(w, h, &[(70.0, 60.0), (240.0, 180.0)], 40.0);
        let view = ImageView::packed(&px, w, h).expect("view");
        let mut cfg = JobConfig {
            um_per_px: 8.0,
            ..JobConfig::default()
        };
        cfg.detect.um_per_px = 8.0;
        cfg.detect.diameter_um = (400.0, 900.0);
        // A template that matches nothing in this frame: a bright spot.
        let mut tpl = vec![200u8; 12 * 12];
        tpl[6 * 12 + 6] = 255;
        let tv = ImageView::packed(&tpl, 12, 12).expect("template view");
        let mut finder = TipFinder::new(vision::TipTemplate::new(&tv, (6, 6)).expect("template"));
        let clock = SimClock::new();
        let got = image_process(&mut Detector::new(), &mut finder, &view, &cfg, Some(&clock)).expect("runs");
        assert_eq!(got.embryos.len(), 2, "{:?}", got.embryos);
        assert_eq!(got.detect_ms, Some(0.0), "the stopwatch's time, not the wall's");
        let first = got.first.expect("a target");
        assert!(
            got.embryos[first].center.0 > 200.0,
            "the embryo nearer the right edge first: {:?}",
            got.embryos[first]
        );
        assert_eq!(entry_point(w, h, EntrySide::Right), (320.0, 120.0));
        assert_eq!(entry_point(w, h, EntrySide::Top), (160.0, 0.0));
    }
}
