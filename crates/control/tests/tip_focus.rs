//! Bringing the tip into focus when the sharpness of the pipette's region
//! does not follow it: a dish (seed 5055 of the CLI soak) whose pipette
//! starts over a textured embryo at the frame's edge, where that region's
//! Brenner score rose towards the end of the search range and the run used
//! to stop safely at tip-to-focus. The tip's template match finds it.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, Level, MemorySink};
use sim::{SimOptions, SimRig};

#[test]
fn a_tip_over_a_textured_embryo_is_focused_by_its_template_match() {
    let opts = SimOptions {
        embryos: 8,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(5055, &opts).expect("sim opens");
    let mut cfg = config(&sim);
    cfg.max_embryos = Some(1);
    let mut sink = MemorySink::default();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let said = |level: Level, what: &str| {
        sink.events.iter().any(|(_, e)| {
            matches!(e, Recorded::Log { level: l, message } if *l == level && message.contains(what))
        })
    };
    assert!(
        said(Level::Warn, "searching again by the tip's template match"),
        "the sharpness search is expected to fail on this dish"
    );
    assert!(said(Level::Info, "pipette tip in focus"));
    assert!(!report.safe_stopped, "{:?}", report.stop_reason);
    assert_eq!(report.injected(), 1, "{:?}", report.rows);
}
