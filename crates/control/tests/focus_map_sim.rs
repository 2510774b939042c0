//! The focus map in the whole job on the simulated rig (sim, whose dish
//! bottom is a tilted plane with some unevenness from field to field): the
//! fields after the first are focused from the plane's prediction with a
//! 3-frame check wherever it holds (climbing a fine step at a time, up to a
//! coarse step, when the focus lies beyond it), each field says in the report and the
//! log how it was focused, and the job takes fewer focus frames than with
//! the full search in every field, for the same injections.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, FocusAxis, FocusSource, JobConfig, MemorySink};
use sim::{Region, SimOptions, SimRig};

fn run(seed: u64, map: bool) -> (SimRig, control::JobReport, MemorySink) {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(seed, &opts).expect("sim opens");
    let cfg = JobConfig {
        focus_map: map,
        ..config(&sim)
    };
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    (sim, report, sink)
}

fn objective_frames(sink: &MemorySink) -> usize {
    sink.events
        .iter()
        .filter(|(_, e)| {
            matches!(
                e,
                Recorded::FocusSample {
                    axis: FocusAxis::Objective,
                    ..
                }
            )
        })
        .count()
}

#[test]
fn a_tilted_dish_is_focused_from_its_plane_after_the_first_fields() {
    let seed = 2027;
    let (sim, report, sink) = run(seed, true);
    assert!(report.all_ok(), "{:?} {:?}", report.stop_reason, report.rows);
    let truth = sim.fields();
    let z: Vec<f64> = truth.iter().map(|f| f.focal_z_um).collect();
    let spread = z.iter().copied().fold(f64::MIN, f64::max) - z.iter().copied().fold(f64::MAX, f64::min);
    assert!(
        spread > 50.0,
        "the dish is tilted more than a check's step: {z:?}"
    );
    assert_eq!(report.searched[0].focus_source, Some(FocusSource::Search));
    let mut by_map = 0;
    let mut climbed = 0;
    for f in &report.searched {
        let source = f.focus_source.as_ref().expect("every field focused");
        let got = *f.focus.as_ref().expect("focused");
        // Within a quarter of the depth of field (63 um).
        let err = (got - truth[f.field].focal_z_um).abs();
        assert!(
            err < 16.0,
            "field {}: {source:?}: {err:.1} um from focus",
            f.field
        );
        if let FocusSource::Map { predicted_um } = source {
            by_map += 1;
            // Three frames; a frame more for each fine step climbed
            // (up to a coarse step) when the focus lay beyond the check.
            let fine = JobConfig::default().fine_um;
            for r in report.rows.iter().filter(|r| r.field == f.field) {
                assert!((3..=6).contains(&r.autofocus_frames), "{r:?}");
                if r.autofocus_frames > 3 {
                    climbed += 1;
                    assert!((got - predicted_um).abs() > 0.5 * fine, "{r:?}");
                }
            }
        }
    }
    // The first fields teach the plane (one field gives no tilt, one row no
    // tilt across it); the sim's +/-15 um of unevenness fails some checks.
    assert!(by_map >= 2, "fields from the plane: {:?}", report.searched);
    println!("{by_map} fields from the plane, {climbed} rows of them climbed");
    let said = sink
        .events
        .iter()
        .filter(|(_, e)| matches!(e, Recorded::Log { message, .. } if message.starts_with("focus from the dish's plane")))
        .count();
    assert_eq!(
        said, by_map,
        "the log says so for every field focused from the plane"
    );
    assert!(sim.truth().injections.iter().all(|i| i.site == Region::Yolk));

    // The same dish with the full search in every field: the same injections, more frames.
    let (_, searched, full) = run(seed, false);
    assert!(searched.all_ok());
    assert_eq!(searched.injected(), report.injected());
    assert!(searched
        .searched
        .iter()
        .all(|f| f.focus_source == Some(FocusSource::Search)));
    assert!(
        objective_frames(&sink) < objective_frames(&full),
        "{} frames with the map, {} without",
        objective_frames(&sink),
        objective_frames(&full)
    );
    assert!(report.elapsed_ns < searched.elapsed_ns);
}
