//! The servo's own moves keep the shaft clear of the neighbours, not only
//! the insertion's planned path (sim, seed 40673, found by the 10,000-embryo
//! soak): embryo 1 goes in down the pipette's line past a neighbour 1.2 mm
//! up it; at the target the tip's match does not follow the manipulator,
//! and the probe the servo then makes, back along the axis in the working
//! plane, would lower the shaft about 29 um under that line, onto the
//! neighbour's chorion. The simulator's referee checks the tip and the
//! tapered shaft along every move against every embryo.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, MemorySink, Outcome};
use sim::{SimOptions, SimRig};

#[test]
fn a_probe_that_would_bring_the_shaft_onto_a_neighbour_is_not_made() {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(40673, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let refused: Vec<&str> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Log { message, .. } if message.contains("no probe") && message.contains("within") => {
                Some(message.as_str())
            }
            _ => None,
        })
        .collect();
    assert_eq!(refused.len(), 1, "the case this test is about: {refused:?}");
    assert!(refused[0].starts_with("embryo 1: "), "{refused:?}");

    let truth = sim.truth();
    assert_eq!(truth.contacts, [], "{refused:?}");
    assert_eq!(truth.pierced_without_sample, 0);
    // Every embryo fired into its yolk; the one whose tip was not seen
    // at the target is reported unverified, not injected.
    assert_eq!(truth.injections.len(), 12);
    assert!(truth.injections.iter().all(|i| i.site == sim::Region::Yolk));
    assert!(
        matches!(report.rows[0].outcome, Outcome::Unverified { .. }),
        "{:?}",
        report.rows[0]
    );
    assert!(report.rows[1..].iter().all(|r| r.injected), "{:?}", report.rows);
}
