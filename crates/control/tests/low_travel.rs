//! Between two embryos of one field the tip rises only as high as its
//! path needs, not the full travel lift, on the simulated rig (sim) whose
//! referee checks the tip and the tapered shaft along every move against
//! every embryo of the dish.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, MemorySink, State};
use sim::{SimOptions, SimRig};

/// For each pair of embryos injected one after the other in one field:
/// how high (um) above the first one's injection the tip went before
/// penetrating the second.
fn trips(sink: &MemorySink, rows: &[control::EmbryoReport]) -> Vec<f64> {
    let mut out = Vec::new();
    for pair in rows.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if a.field != b.field || !a.fired || !b.fired {
            continue;
        }
        let mut at_inject = None;
        let mut top = f64::MIN;
        let mut last = None;
        for (_, e) in &sink.events {
            match e {
                Recorded::State { state, embryo } if *embryo == Some(a.index) && *state == State::Inject => {
                    at_inject = last;
                }
                Recorded::State { state, embryo }
                    if *embryo == Some(b.index) && *state == State::Penetrate =>
                {
                    break;
                }
                Recorded::Manipulator { position_um } => {
                    last = Some(position_um[2]);
                    if at_inject.is_some() {
                        top = top.max(position_um[2]);
                    }
                }
                _ => {}
            }
        }
        if let Some(z) = at_inject {
            out.push(top - z);
        }
    }
    out
}

#[test]
fn the_tip_goes_between_embryos_of_a_field_below_the_lift_and_touches_none() {
    let pairs = SimOptions {
        embryos: 12,
        two_per_field: 1.0,
        ..SimOptions::default()
    };
    // Seed 5028 (8 embryos, as the CLI runs it): the way across to the
    // second embryo of a field passes over that embryo, whose chorion
    // reaches further that way than towards its approach point.
    let plain = SimOptions {
        embryos: 8,
        ..SimOptions::default()
    };
    let (mut low, mut all) = (0, 0);
    for (seed, opts) in [(21u64, &pairs), (22, &pairs), (23, &pairs), (5028, &plain)] {
        let mut sim = SimRig::new(seed, opts).expect("sim opens");
        let cfg = config(&sim);
        let lift = cfg.pipette.lift_um;
        let mut sink = MemorySink::new();
        let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
        assert!(!report.safe_stopped, "seed {seed}: {:?}", report.stop_reason);
        let truth = sim.truth();
        assert_eq!(truth.contacts, [], "seed {seed}");
        assert!(
            truth.injections.iter().all(|i| i.site == sim::Region::Yolk),
            "seed {seed}"
        );
        for h in trips(&sink, &report.rows) {
            assert!(
                h <= lift + 1.0,
                "seed {seed}: a trip {h:.0} um high, above the lift"
            );
            all += 1;
            low += usize::from(h < lift - 1.0);
        }
        // The job ends with the pipette raised clear of the dish: the
        // lift above where it last injected.
        let mut last = None;
        let mut inject_z = None;
        for (_, e) in &sink.events {
            match e {
                Recorded::Manipulator { position_um } => last = Some(position_um[2]),
                Recorded::State {
                    state: State::Inject, ..
                } => inject_z = last,
                _ => {}
            }
        }
        let (Some(end), Some(z)) = (last, inject_z) else {
            panic!("seed {seed}: no injection");
        };
        assert!(
            end >= z + lift - 1.0,
            "seed {seed}: ends at {end:.0}, injected at {z:.0}"
        );
    }
    assert!(all >= 6, "only {all} trips within a field");
    assert!(low * 2 >= all, "{low} of {all} trips below the lift");
}
