//! The pipette's shaft direction measured from the calibration's frames on
//! the simulated rig (sim), whose pipette is drawn up to 6 degrees off the
//! configured axis: the job uses the measured direction. (The measurement
//! itself is tested on synth and altsim frames in `vision/tests/shaft.rs`.)

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, MemorySink};
use sim::{SimOptions, SimRig};

#[test]
fn the_shaft_s_direction_is_measured_during_the_calibration() {
    let opts = SimOptions {
        embryos: 2,
        ..SimOptions::default()
    };
    let mut worst: f64 = 0.0;
    let mut off = 0;
    for seed in [1u64, 7, 5001, 5010, 31000, 40065, 60026, 60098] {
        let mut sim = SimRig::new(seed, &opts).expect("sim opens");
        let truth = sim.pipette_angle_deg();
        let cfg = config(&sim);
        let configured = cfg.pipette.axis_deg;
        let mut sink = MemorySink::new();
        let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
        assert!(!report.safe_stopped, "seed {seed}: {:?}", report.stop_reason);
        let measured: f64 = sink
            .events
            .iter()
            .find_map(|(_, e)| match e {
                Recorded::Log { message, .. } => message
                    .strip_prefix("pipette shaft measured at ")
                    .and_then(|m| m.split(' ').next())
                    .and_then(|d| d.parse().ok()),
                _ => None,
            })
            .unwrap_or_else(|| panic!("seed {seed}: the shaft was not measured"));
        worst = worst.max((measured - truth).abs());
        off += usize::from((configured - truth).abs() > 2.0);
    }
    eprintln!("sim: worst shaft angle error {worst:.2} deg");
    assert!(
        off >= 3,
        "the case this test is about: the configuration {off} times 2 degrees off"
    );
    assert!(worst < 2.0, "worst {worst:.2} deg");
}
