//! A servo that hunts round its aim inside the yolk (sim, held-out seed
//! 60012: the tip seen 7-10 px either side of the aim, never within the
//! 3 px tolerance) fires where the tip was last seen, in the yolk's inner
//! half, instead of withdrawing from a pierced embryo with no sample in it.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, MemorySink};
use sim::{SimOptions, SimRig};

#[test]
fn a_tip_seen_inside_the_yolk_after_the_servo_hunted_is_fired_there() {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(60012, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let hunted: Vec<usize> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Log { message, .. } if message.contains("did not settle") => message
                .strip_prefix("embryo ")
                .and_then(|m| m.split(':').next())
                .and_then(|k| k.parse().ok()),
            _ => None,
        })
        .collect();
    assert!(!hunted.is_empty(), "the case this test is about");
    for k in &hunted {
        let row = &report.rows[k - 1];
        assert!(row.injected && row.tip_seen, "embryo {k}: {row:?}");
    }
    let truth = sim.truth();
    assert_eq!(truth.pierced_without_sample, 0);
    assert_eq!(truth.injections.len(), 12);
    assert!(truth.injections.iter().all(|i| i.site == sim::Region::Yolk));
    assert_eq!(truth.contacts, []);
}
