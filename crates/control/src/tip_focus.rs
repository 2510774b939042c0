//! Whether a focus search of the objective found the pipette's tip: pure
//! judgement of the frames the job took, so that a second microscope model
//! can test the same rule the job applies.
//!
//! The search scores each frame by the tip template's best match. A real
//! tip stays where it is while the objective moves, and it stands above
//! the sample; the sample's own texture also matches the template a
//! little, best in its own plane, and elsewhere at places that wander
//! from plane to plane.

use crate::autofocus::NoFocusReason;
use crate::fault::StepError;

/// One frame of the tip's focus search: objective z (um), match score
/// ((1 + NCC) / 2), and where the best match lay (px), if anywhere.
pub type TipSample = (f64, f64, Option<(f64, f64)>);

/// The best matches of the three best-scoring frames must lie within this
/// many pixels of each other: the objective moves, the tip does not. A
/// blurred tip's match can slide a few pixels along its own shaft (3.8 px
/// seen on the independent model, 40 um from focus); matches on the
/// sample's texture wander further (7.7 px seen on the simulator).
pub const STEADY_PX: f64 = 6.0;

/// The largest distance (px) between the best matches of the three
/// best-scoring frames; infinite when fewer than three frames matched.
pub fn steadiness_px(samples: &[TipSample]) -> f64 {
    let mut best: Vec<&TipSample> = samples.iter().filter(|s| s.2.is_some()).collect();
    best.sort_by(|a, b| b.1.total_cmp(&a.1));
    let at: Vec<(f64, f64)> = best.iter().take(3).filter_map(|s| s.2).collect();
    if at.len() < 3 {
        return f64::INFINITY;
    }
    let mut worst: f64 = 0.0;
    for (i, a) in at.iter().enumerate() {
        for b in &at[i + 1..] {
            worst = worst.max((a.0 - b.0).hypot(a.1 - b.1));
        }
    }
    worst
}

/// The objective z that focuses the tip, from the search's `outcome` and
/// its `samples`, with the sample in focus at `focus_z`; or why no tip
/// was found. A tip within `min_height_um` of the sample's plane is
/// refused (there the sample's texture peaks, and a real tip would stand
/// among the embryos), and so is one whose best matches wander.
///
/// # Errors
/// [`StepError::NoFocus`] when the search found no peak,
/// [`StepError::TipNotAbove`] when it lies in the sample's plane,
/// [`StepError::TipUnsteady`] when the best matches wander.
pub fn judge(
    outcome: Result<f64, NoFocusReason>,
    samples: &[TipSample],
    focus_z: f64,
    min_height_um: f64,
) -> Result<f64, StepError> {
    let z = outcome.map_err(|reason| StepError::NoFocus { reason })?;
    if (z - focus_z).abs() < min_height_um {
        return Err(StepError::TipNotAbove {
            height_um: z - focus_z,
            min_um: min_height_um,
        });
    }
    let spread_px = steadiness_px(samples);
    if spread_px > STEADY_PX {
        return Err(StepError::TipUnsteady {
            spread_px,
            max_px: STEADY_PX,
        });
    }
    Ok(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(at: [(f64, f64); 4]) -> Vec<TipSample> {
        vec![
            (100.0, 0.90, Some(at[0])),
            (150.0, 0.97, Some(at[1])),
            (200.0, 0.95, Some(at[2])),
            (250.0, 0.80, Some(at[3])),
        ]
    }

    #[test]
    fn a_steady_tip_above_the_sample_is_accepted() {
        // The worst frame's match lies elsewhere: only the three best count.
        let s = samples([(50.2, 49.0), (50.0, 50.0), (51.0, 50.5), (10.0, 10.0)]);
        assert_eq!(judge(Ok(160.0), &s, 0.0, 50.0), Ok(160.0));
    }

    #[test]
    fn a_match_that_wanders_is_refused() {
        let s = samples([(50.0, 50.0), (50.0, 50.0), (57.0, 50.0), (50.0, 50.0)]);
        assert!(matches!(
            judge(Ok(160.0), &s, 0.0, 50.0),
            Err(StepError::TipUnsteady { spread_px, .. }) if (spread_px - 7.0).abs() < 1e-9
        ));
    }

    #[test]
    fn a_tip_in_the_sample_plane_or_no_peak_is_refused() {
        let s = samples([(50.0, 50.0); 4]);
        assert!(matches!(
            judge(Ok(30.0), &s, 0.0, 50.0),
            Err(StepError::TipNotAbove { .. })
        ));
        assert!(matches!(
            judge(Ok(-30.0), &s, 0.0, 50.0),
            Err(StepError::TipNotAbove { .. })
        ));
        assert_eq!(
            judge(Err(NoFocusReason::Flat), &s, 0.0, 50.0),
            Err(StepError::NoFocus {
                reason: NoFocusReason::Flat
            })
        );
        assert_eq!(steadiness_px(&s[..2]), f64::INFINITY);
    }
}
