//! Today's job refereed by the simulator (sim): every move of the MP-285
//! and the stage checked for contacts of the pipette with embryos it was
//! not working on.

mod common;

use common::{config, run_with};
use control::{Cancel, MemorySink};
use sim::{ContactPart, Mover, SimOptions, SimRig};

fn truth_of(seed: u64, elevation_deg: f64) -> (sim::Truth, control::JobReport) {
    let opts = SimOptions {
        pipette_elevation_deg: elevation_deg,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(seed, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    (sim.truth(), report)
}

#[test]
fn the_tip_never_touches_an_embryo_it_is_not_injecting() {
    // The job lifts the tip 800 um for every travel: whatever the shaft
    // does, the tip itself meets only the embryo it is working on.
    for seed in [1u64, 2] {
        let (truth, report) = truth_of(seed, sim::PIPETTE_ELEVATION_DEG);
        assert!(report.injected() >= 3, "seed {seed}: {:?}", report.rows);
        assert!(
            truth.moves_checked > 10 * report.injected(),
            "seed {seed}: {} moves checked",
            truth.moves_checked
        );
        assert_eq!(truth.moves_unchecked, 0);
        let by_tip: Vec<_> = truth
            .contacts
            .iter()
            .filter(|c| c.part == ContactPart::Tip || c.mover == Mover::Stage)
            .collect();
        assert!(by_tip.is_empty(), "seed {seed}: {by_tip:?}");
        assert_eq!(
            truth.collisions(),
            truth.contacts.len(),
            "nothing pierced without a sample"
        );
    }
}

#[test]
fn a_steep_pipette_touches_nothing_it_is_not_injecting() {
    // At 85 degrees the shaft rises almost straight up from the tip, so it
    // clears every neighbour the tip clears.
    for seed in [1u64, 2] {
        let (truth, report) = truth_of(seed, 85.0);
        assert!(report.injected() >= 3, "seed {seed}: {:?}", report.rows);
        assert_eq!(truth.contacts, [], "seed {seed}");
    }
}
