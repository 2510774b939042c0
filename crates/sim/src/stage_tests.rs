//! The simulated stage moves in the background: busy until its move has
//! ended and settled, never two moves at once, the dish seen where it is
//! at each moment, and another device's move overlapping it.

use super::*;
use rig::{Camera, Clock, Frame, Manipulator, Stage};

fn rig() -> SimRig {
    SimRig::new(11, &SimOptions::default()).expect("sim")
}

#[test]
fn the_stage_is_busy_until_its_move_has_settled_and_moves_one_at_a_time() {
    let mut r = rig();
    let from = r.stage.position_um().expect("position");
    let to = [from[0] + 6000.0, from[1] - 2600.0];
    let ramp = timing::stage_ramp();
    let t0 = r.clock.now_ns();
    r.stage.start_move_um(to).expect("starts");
    assert_eq!(r.clock.now_ns(), t0, "starting a move takes no rig time");
    // Seen while it moves: between the two ends, on the line between them.
    let mut frame = Frame::new();
    r.camera.grab(&mut frame).expect("grab");
    let mid = r.truth().stage_um;
    assert!(mid[0] > from[0] && mid[0] < to[0], "{mid:?}");
    let f = (mid[0] - from[0]) / (to[0] - from[0]);
    assert!(
        (mid[1] - (from[1] + f * (to[1] - from[1]))).abs() < 1e-6,
        "{mid:?}"
    );
    // A second move waits for the first to end and settle.
    let back = from;
    r.stage.start_move_um(back).expect("queued");
    let first_done = t0 + ramp.duration_ns(6000.0) + STAGE_SETTLE_NS;
    assert!(
        r.clock.now_ns() >= first_done,
        "the second move started before the first settled"
    );
    assert_eq!(
        r.stage.position_um().expect("position"),
        to,
        "the second move starts from the first's end"
    );
    r.stage.wait().expect("waits");
    assert_eq!(r.stage.position_um().expect("position"), back);
    assert_eq!(
        r.clock.now_ns(),
        first_done + ramp.duration_ns(6000.0) + STAGE_SETTLE_NS
    );
    let t = r.clock.now_ns();
    r.stage.wait().expect("nothing under way");
    assert_eq!(
        r.clock.now_ns(),
        t,
        "waiting with nothing under way takes no time"
    );
}

#[test]
fn a_manipulator_move_overlaps_a_stage_move() {
    let mut r = rig();
    let from = r.stage.position_um().expect("position");
    let to = [from[0] + 3000.0, from[1]];
    let stage_ns = timing::stage_ramp().duration_ns(3000.0) + STAGE_SETTLE_NS;
    let p = r.manipulator.position_um().expect("position");
    let up = [p[0], p[1], p[2] + 300.0];
    // Each alone.
    let t0 = r.clock.now_ns();
    r.manipulator.move_to_um(up).expect("moves");
    let manip_ns = r.clock.now_ns() - t0;
    r.manipulator.move_to_um(p).expect("moves back");
    // Together: the longer of the two, not their sum.
    let t1 = r.clock.now_ns();
    r.stage.start_move_um(to).expect("starts");
    r.manipulator.move_to_um(up).expect("moves");
    r.stage.wait().expect("waits");
    let both = r.clock.now_ns() - t1;
    assert_eq!(
        both,
        stage_ns.max(manip_ns),
        "stage {stage_ns} ns, manipulator {manip_ns} ns"
    );
    assert!(both < stage_ns + manip_ns);
    assert_eq!(r.truth().stage_um, to);
}
