//! Bringing the tip into focus: the objective, not the pipette, searches for
//! the plane where the tip is sharp (by the tip template's match, then by
//! the sharpness of the tip's region near it), so the glass does not move
//! until the working plane is known. Dish 5055 (of the CLI soak) starts the tip over
//! a textured embryo at the frame's edge, where the sharpness of the
//! pipette's region once gave no focus; dish 31003 once pressed a
//! neighbour with the shaft while the pipette was lowered in the search.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, Level, MemorySink, State};
use sim::{SimOptions, SimRig};

/// The manipulator targets commanded while the job was in `state`.
fn moves_in(sink: &MemorySink, state: State) -> Vec<[f64; 3]> {
    let mut inside = false;
    let mut out = Vec::new();
    for (_, e) in &sink.events {
        match e {
            Recorded::State { state: s, .. } => inside = *s == state,
            Recorded::Manipulator { position_um } if inside => out.push(*position_um),
            _ => {}
        }
    }
    out
}

#[test]
fn the_tip_is_focused_by_the_objective_and_the_first_shot_is_in_its_plane() {
    // 40026, 40231 and 40315 (of the 10,000-embryo soak): the template
    // match alone put the tip's plane about 100 um off, and every shot that
    // far below the embryos' plane; the sharpness of the tip's region near
    // the match's plane finds the focus.
    for seed in [5055, 31003, 17, 4242, 40026, 40231, 40315] {
        let opts = SimOptions {
            embryos: 8,
            ..SimOptions::default()
        };
        let mut sim = SimRig::new(seed, &opts).expect("sim opens");
        let mut cfg = config(&sim);
        cfg.max_embryos = Some(1);
        let fine = cfg.tip_fine_um;
        let mut sink = MemorySink::default();
        let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
        assert!(!report.safe_stopped, "seed {seed}: {:?}", report.stop_reason);
        let focused = sink.events.iter().any(|(_, e)| {
            matches!(e, Recorded::Log { level: Level::Info, message } if message.contains("pipette tip in focus with the objective"))
        });
        assert!(focused, "seed {seed}: the tip's focus is reported");
        let samples = sink
            .events
            .iter()
            .filter(|(_, e)| {
                matches!(
                    e,
                    Recorded::FocusSample {
                        axis: control::FocusAxis::Pipette,
                        ..
                    }
                )
            })
            .count();
        assert!(samples >= 3, "seed {seed}: {samples} tip focus frames");
        assert_eq!(
            moves_in(&sink, State::TipToFocus),
            Vec::<[f64; 3]>::new(),
            "seed {seed}: the pipette moved while its focus was searched"
        );
        assert_eq!(report.injected(), 1, "seed {seed}: {:?}", report.rows);
        let truth = sim.truth();
        let shot = truth.injections.first().expect("one shot");
        println!(
            "seed {seed}: first shot {:.1} um above the embryos' plane",
            shot.height_um
        );
        assert!(
            shot.height_um.abs() <= fine / 2.0,
            "seed {seed}: the shot was {:.1} um off the embryos' plane (fine step {fine} um)",
            shot.height_um
        );
    }
}

#[test]
fn without_a_tip_in_view_the_job_stops_without_moving_the_pipette_blind() {
    let mut opts = SimOptions {
        embryos: 4,
        ..SimOptions::default()
    };
    opts.faults.tip_lost_after_frame = Some(0);
    let mut sim = SimRig::new(12, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::default();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(report.safe_stopped, "{:?}", report.rows);
    let why = report.stop_reason.clone().unwrap_or_default();
    assert!(
        why.contains("tip"),
        "the stop names the step and the reason: {why}"
    );
    // Without a tip nothing is seen of the pipette: it may only go straight
    // up from where it started (and back home in the safe stop).
    let start = sim.truth().mapping.start_um;
    let blind: Vec<_> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Manipulator { position_um: p }
                if p[0] != start[0] || p[1] != start[1] || p[2] < start[2] =>
            {
                Some(*p)
            }
            _ => None,
        })
        .collect();
    assert!(
        blind.is_empty(),
        "the pipette moved blind from {start:?}: {blind:?}"
    );
    assert_eq!(sim.truth().injections.len(), 0);
}

#[test]
fn a_calibration_that_cannot_see_the_tip_where_it_starts_moves_no_further() {
    let opts = SimOptions {
        embryos: 4,
        ..SimOptions::default()
    };
    let frames_before_calibration = |sink: &MemorySink| {
        let mut seq = 0;
        for (_, e) in &sink.events {
            match e {
                Recorded::Frame { seq: s } => seq = *s,
                Recorded::State {
                    state: State::Calibrate,
                    ..
                } => return seq,
                _ => {}
            }
        }
        panic!("the clean run calibrates");
    };
    let mut clean = SimRig::new(12, &opts).expect("sim opens");
    let mut sink = MemorySink::default();
    let cfg = config(&clean);
    run_with(&mut clean, cfg, &mut sink, Cancel::new());
    let mut lost = opts.clone();
    lost.faults.tip_lost_after_frame = Some(frames_before_calibration(&sink) + 1);
    let mut sim = SimRig::new(12, &lost).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::default();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(report.safe_stopped, "{:?}", report.rows);
    let moves = moves_in(&sink, State::Calibrate);
    let start = sim.truth().mapping.start_um;
    assert!(
        !moves.is_empty(),
        "the calibration raises the tip: {:?}",
        report.stop_reason
    );
    assert!(
        moves.iter().all(|p| p[0] == start[0] && p[1] == start[1]),
        "the tip moved sideways unseen: {moves:?}"
    );
}
