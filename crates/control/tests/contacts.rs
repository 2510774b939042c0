//! Today's job refereed by the simulator (sim): every move of the MP-285
//! and the stage checked for contacts of the pipette with embryos it was
//! not working on.

mod common;

use common::{config, run_with};
use control::{Cancel, MemorySink};
use sim::{Mover, SimOptions, SimRig};

/// The ground truth after the job on `seed`'s default dish with the
/// pipette at `elevation_deg`, the job told that elevation.
fn truth_of(seed: u64, elevation_deg: f64) -> (sim::Truth, control::JobReport) {
    truth_with(
        seed,
        &SimOptions {
            pipette_elevation_deg: elevation_deg,
            ..SimOptions::default()
        },
    )
}

/// The ground truth after the job on `seed`'s dish built with `opts`, the
/// job told the pipette's elevation.
fn truth_with(seed: u64, opts: &SimOptions) -> (sim::Truth, control::JobReport) {
    let elevation_deg = opts.pipette_elevation_deg;
    let mut sim = SimRig::new(seed, opts).expect("sim opens");
    let mut cfg = config(&sim);
    cfg.pipette.elevation_deg = elevation_deg;
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    (sim.truth(), report)
}

#[test]
fn every_move_is_refereed_and_the_dish_never_moves_under_a_lowered_pipette() {
    // The job lifts the pipette before every stage move: the dish slides
    // under a raised tip and shaft, so no stage move touches an embryo.
    for seed in [1u64, 2] {
        let (truth, report) = truth_of(seed, sim::PIPETTE_ELEVATION_DEG);
        assert!(report.injected() >= 3, "seed {seed}: {:?}", report.rows);
        assert!(
            truth.moves_checked > 10 * report.injected(),
            "seed {seed}: {} moves checked",
            truth.moves_checked
        );
        assert_eq!(truth.moves_unchecked, 0);
        let by_stage: Vec<_> = truth
            .contacts
            .iter()
            .filter(|c| c.mover == Mover::Stage)
            .collect();
        assert!(by_stage.is_empty(), "seed {seed}: {by_stage:?}");
        assert_eq!(
            truth.collisions(),
            truth.contacts.len(),
            "nothing pierced without a sample"
        );
    }
}

#[test]
fn a_steep_pipette_the_job_knows_touches_nothing_it_is_not_injecting() {
    // At 85 degrees the shaft rises almost straight up from the tip, so it
    // clears every neighbour the tip clears, and the job's descents (along
    // the elevation it is told) keep the tip clear.
    for seed in [1u64, 2] {
        let (truth, report) = truth_of(seed, 85.0);
        assert!(report.injected() >= 3, "seed {seed}: {:?}", report.rows);
        assert_eq!(truth.contacts, [], "seed {seed}");
    }
}

#[test]
fn at_30_degrees_the_tip_touches_nothing() {
    // The job keeps its planned paths clear of every embryo it detected,
    // and above the tallest acceptable one wherever the view cannot tell
    // (seed 1's descent went through a neighbour before). A 30 degree
    // shaft still reaches embryos beyond the frame's edge from the
    // approach pose itself: those contacts are the shaft's.
    for seed in [1u64, 31000] {
        let (truth, report) = truth_of(seed, 30.0);
        assert!(report.injected() >= 3, "seed {seed}: {:?}", report.rows);
        let tip: Vec<_> = truth
            .contacts
            .iter()
            .filter(|c| c.part == sim::ContactPart::Tip)
            .collect();
        assert!(tip.is_empty(), "seed {seed}: {tip:?}");
    }
}

#[test]
fn the_shaft_keeps_clear_of_embryos_the_frame_cuts_on_the_pipettes_side() {
    // A partial neighbour at a border of every field, the right one (the
    // pipette's side) among them: the 30 degree shaft, reaching about 1.1 mm
    // back behind the tip before it clears a chorion's top, passes over it.
    // With only whole embryos as obstacles the referee counted shaft
    // contacts on these dishes; the embryos cut by the border are obstacles
    // now, so it counts none, and an embryo that cannot be reached without
    // pressing one is skipped, naming it as partly out of view.
    let opts = SimOptions {
        embryos: 12,
        partial_neighbours: 1.0,
        partial_on_pipette_side: true,
        pipette_elevation_deg: 30.0,
        ..SimOptions::default()
    };
    // Seed 31001: the old job's shaft pressed the partial neighbour at the
    // right border of a field in four moves (locate-tip, penetrate, withdraw).
    let seed = 31001;
    let (truth, report) = truth_with(seed, &opts);
    assert_eq!(truth.contacts, [], "seed {seed}");
    assert!(report.injected() >= 6, "seed {seed}: {:?}", report.rows);
    let partly = report
        .rows
        .iter()
        .filter(|r| {
            r.outcome
                .reason()
                .contains("would touch the embryo partly out of view")
        })
        .count();
    assert!(partly >= 1, "no embryo was skipped for one partly out of view");
}
