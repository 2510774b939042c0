//! The simulated rig as its users see it: through the rig traits, checked
//! against the ground truth.

use super::*;
use rig::{Camera, Clock, FocusDrive, Frame, Injector, Manipulator, Stage};

fn brenner(f: &Frame) -> u64 {
    f.data
        .chunks(f.width)
        .map(|row| {
            (2..row.len())
                .map(|x| {
                    let d = i64::from(row[x]) - i64::from(row[x - 2]);
                    (d * d) as u64
                })
                .sum::<u64>()
        })
        .sum()
}

fn rig(seed: u64, opts: &SimOptions) -> SimRig {
    match SimRig::new(seed, opts) {
        Ok(r) => r,
        Err(e) => panic!("sim rig: {e}"),
    }
}

/// Manipulator target that puts the tip at image `px`, `height_um` above the embryos' plane.
fn target_for(rig: &SimRig, px: [f64; 2], height_um: f64) -> [f64; 3] {
    let t = rig.truth();
    let m = &t.mapping;
    let xy = m.manipulator_xy_for(px).unwrap_or([0.0, 0.0]);
    [xy[0], xy[1], t.focal_z_um + height_um - m.z_offset_um]
}

#[test]
fn same_seed_same_frames_and_truth() {
    let opts = SimOptions {
        embryos: 3,
        glass_edge: 1.0,
        ..SimOptions::default()
    };
    let (mut a, mut b) = (rig(9, &opts), rig(9, &opts));
    let (mut fa, mut fb) = (Frame::new(), Frame::new());
    for _ in 0..2 {
        a.camera.grab(&mut fa).ok();
        b.camera.grab(&mut fb).ok();
        assert_eq!(fa, fb);
    }
    assert_eq!(a.truth(), b.truth());
    assert_eq!(a.fields(), b.fields());
    let mut c = rig(10, &opts);
    let mut fc = Frame::new();
    c.camera.grab(&mut fc).ok();
    assert_ne!(fa.data, fc.data);
    assert_ne!(a.mapping(), c.mapping());
}

#[test]
fn clock_moves_only_when_a_device_waits() {
    let mut r = rig(1, &SimOptions::default());
    let t0 = r.clock.now_ns();
    let _ = r.truth();
    let _ = r.focus.z_um();
    let _ = r.stage.position_um();
    assert_eq!(r.clock.now_ns(), t0, "looking takes no time");
    let mut f = Frame::new();
    r.camera.grab(&mut f).ok();
    // The sensor runs free at 25 fps: the exposure starts at the next frame
    // boundary and the frame is there after its exposure and readout.
    let slot = t0.div_ceil(FRAME_NS) * FRAME_NS;
    assert_eq!(
        (f.t_ns, f.seq, f.width, f.height, f.data.len()),
        (slot, 0, 1280, 1024, 1280 * 1024)
    );
    assert_eq!(r.clock.now_ns(), slot + timing::EXPOSURE_NS + timing::READOUT_NS);
    r.camera.grab(&mut f).ok();
    assert_eq!(
        (f.t_ns, f.seq),
        (slot + FRAME_NS, 1),
        "frames are at least a period apart"
    );
    let z = r.focus.z_um().unwrap_or(0.0);
    let t1 = r.clock.now_ns();
    r.focus.move_z_um(z + 200.0).ok();
    assert_eq!(
        r.clock.now_ns() - t1,
        FOCUS_SETTLE_NS + timing::focus_ramp().duration_ns(200.0),
        "200 um ramped at the focus drive's acceleration, plus settling"
    );
    assert!(
        r.clock.now_ns() - t1 > FOCUS_SETTLE_NS + 40_000_000,
        "slower than an instant start"
    );
    let t2 = r.clock.now_ns();
    r.injector.pulse(100.0, 80.0).ok();
    assert_eq!(r.clock.now_ns() - t2, 80_000_000);
}

#[test]
fn the_start_pose_s_shaft_lies_clear_of_every_embryo() {
    // Seeds 40163 and 40429 (12 embryos) started with the shaft on a
    // neighbour beyond the first field's right border; with partial
    // neighbours on every field's pipette side more seeds put one there.
    let edge = SimOptions {
        embryos: 12,
        partial_neighbours: 1.0,
        partial_on_pipette_side: true,
        ..SimOptions::default()
    };
    let plain = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let cases = [(40163, &plain), (40429, &plain)]
        .into_iter()
        .chain((0..40).map(|s| (s, &edge)));
    for (seed, opts) in cases {
        let mut r = rig(seed, opts);
        // A move to where it stands: the referee checks the pose.
        let start = r.manipulator.position_um().unwrap_or([0.0; 3]);
        assert!(r.manipulator.move_to_um(start).is_ok(), "seed {seed}");
        assert_eq!(r.truth().contacts, [], "seed {seed}");
    }
}

#[test]
fn the_start_shows_a_whole_target_defocused_with_the_tip_on_the_right() {
    for seed in 0..8 {
        let r = rig(
            seed,
            &SimOptions {
                embryos: 3,
                two_per_field: 1.0,
                ..SimOptions::default()
            },
        );
        let t = r.truth();
        assert_eq!(t.field, Some(0));
        let whole: Vec<_> = t.embryos.iter().filter(|e| e.target && e.whole).collect();
        assert!(
            !whole.is_empty() && whole.len() <= 2,
            "seed {seed}: {:?}",
            t.embryos
        );
        assert!(
            t.tip_in_view && (800.0..=1200.0).contains(&t.tip_px[0]),
            "seed {seed}: tip {:?}",
            t.tip_px
        );
        for e in &t.embryos {
            let d = ((t.tip_px[0] - e.center_px[0]).powi(2) + (t.tip_px[1] - e.center_px[1]).powi(2)).sqrt();
            assert!(
                d > 0.5 * e.axes_px[0] + 10.0,
                "seed {seed}: the tip starts over clear medium"
            );
        }
        let off = t.focal_z_um - t.focus_z_um;
        assert!(
            (300.0..=700.0).contains(&off),
            "seed {seed}: start {off} um below focus"
        );
        assert!(t.tip_z_um > t.focal_z_um + 200.0, "tip starts above the embryos");
        let m = &t.mapping;
        assert!((2.0..=5.0).contains(&m.rotation_deg.abs()) && (m.scale_px_per_um - 0.5).abs() <= 0.02);
        for e in &whole {
            assert!((575.0..=630.0).contains(&e.axes_px[0]));
        }
    }
}

#[test]
fn brenner_peaks_at_the_true_focal_plane() {
    let mut r = rig(3, &SimOptions::default());
    let focal = r.truth().focal_z_um;
    let mut f = Frame::new();
    let mut scores = Vec::new();
    for dz in [-400.0, -200.0, -50.0, 0.0, 50.0, 200.0, 400.0] {
        r.focus.move_z_um(focal + dz).ok();
        r.camera.grab(&mut f).ok();
        scores.push(brenner(&f));
    }
    let best = scores.iter().enumerate().max_by_key(|s| *s.1).map(|s| s.0);
    assert_eq!(best, Some(3), "{scores:?}");
    assert!(scores[0] < scores[1] && scores[1] < scores[2] && scores[6] < scores[5] && scores[5] < scores[4]);
}

#[test]
fn the_stage_brings_other_fields_into_view() {
    let opts = SimOptions {
        embryos: 5,
        ..SimOptions::default()
    };
    let mut r = rig(4, &opts);
    let fields = r.fields();
    assert!(fields.len() >= 3);
    assert_eq!(fields.iter().map(|f| f.embryos.len()).sum::<usize>(), 5);
    assert_eq!(r.fields_um().len(), fields.len());
    let mut f0 = Frame::new();
    r.camera.grab(&mut f0).ok();
    let t0 = r.truth();
    r.stage.move_to_um(fields[1].center_um).ok();
    let t1 = r.truth();
    assert_eq!(t1.field, Some(1));
    let ids: Vec<usize> = t1
        .embryos
        .iter()
        .filter(|e| e.target && e.whole)
        .map(|e| e.id)
        .collect();
    assert_eq!(ids, fields[1].embryos);
    assert!(
        (t1.focal_z_um - t0.focal_z_um).abs() < 80.0 && t1.focal_z_um != t0.focal_z_um,
        "dish tilt"
    );
    let mut f1 = Frame::new();
    r.camera.grab(&mut f1).ok();
    assert_ne!(f0.data, f1.data);
    assert!(r.stage.move_to_um([1e9, 0.0]).is_err());
    assert!(r.focus.move_z_um(f64::NAN).is_err());
}

#[test]
fn injecting_in_the_yolk_is_recorded_and_leaves_a_bolus() {
    let mut r = rig(5, &SimOptions::default());
    let t = r.truth();
    let e = t.embryos.iter().find(|e| e.target && e.whole).cloned();
    let Some(e) = e else { panic!("no target in view") };
    r.focus.move_z_um(t.focal_z_um).ok();
    // A pulse with the tip in the medium: recorded as outside, no bolus.
    r.injector.pulse(50.0, 20.0).ok();
    let mut f = Frame::new();
    r.camera.grab(&mut f).ok();
    let yolk = |f: &Frame| {
        let (x, y) = (
            e.yolk_center_px[0].round() as usize,
            e.yolk_center_px[1].round() as usize,
        );
        (-3..=3i64)
            .map(|d| i64::from(f.data[y * 1280 + (x as i64 + d) as usize]))
            .sum::<i64>()
    };
    let before = yolk(&f);
    // Straight into the yolk centre at the embryos' plane: the chorion gives way.
    let target = target_for(&r, e.yolk_center_px, 0.0);
    r.manipulator.set_velocity_um_s(1000.0).ok();
    if let Err(err) = r.manipulator.move_to_um(target) {
        panic!("move: {err}");
    }
    r.injector.pulse(100.0, 50.0).ok();
    let t = r.truth();
    assert_eq!(t.injections.len(), 2);
    assert_eq!(
        (t.injections[0].site, t.injections[0].embryo),
        (Region::Outside, None)
    );
    assert_eq!(
        (t.injections[1].site, t.injections[1].embryo),
        (Region::Yolk, Some(e.id))
    );
    let now = t.embryos.iter().find(|x| x.id == e.id).cloned();
    assert!(now.as_ref().is_some_and(|x| x.pierced && x.injected));
    // Withdraw and look: the bolus shows in the yolk.
    let out = target_for(&r, [1100.0, 500.0], 300.0);
    r.manipulator.move_to_um(out).ok();
    r.camera.grab(&mut f).ok();
    assert!(
        (yolk(&f) - before).abs() > 7 * 25,
        "bolus visible: {before} -> {}",
        yolk(&f)
    );
    let mut wire = Vec::new();
    r.injector.drain_wire(&mut wire);
    // The real valve box's line protocol, command and reply, for each pulse.
    let bytes: Vec<&[u8]> = wire.iter().map(|w| w.bytes.as_slice()).collect();
    assert_eq!(bytes, [&b"P 20\n"[..], b"OK\n", b"P 50\n", b"OK\n"]);
    assert_eq!(wire.iter().filter(|w| w.sent).count(), 2);
    // Where the sample went is ground truth: never in what the device says.
    assert!(wire
        .iter()
        .all(|w| !w.note.contains("Yolk") && !w.note.contains("Outside")));
    let tally = Tally::of(&t.injections, Aim::Yolk);
    assert_eq!(
        (tally.shots, tally.into_yolk, tally.into_target, tally.missed),
        (2, 1, 1, 1)
    );
    assert_eq!(Tally::of(&t.injections, Aim::Cell).into_target, 0);
    // The yolk centre of this embryo is near its chorion centre.
    let near = t.injections[1].center_error_px.expect("in an embryo");
    let off = (e.yolk_center_px[0] - e.center_px[0]).hypot(e.yolk_center_px[1] - e.center_px[1]);
    assert!((near - off).abs() < 3.0, "{near} vs {off}");
}

#[test]
fn pressing_slowly_dents_then_pierces_and_a_held_chorion_keeps_the_sample_out() {
    let mut r = rig(6, &SimOptions::default());
    let t = r.truth();
    let Some(e) = t.embryos.iter().find(|e| e.target && e.whole).cloned() else {
        panic!("no target")
    };
    r.manipulator.set_velocity_um_s(1000.0).ok();
    // Approach along the line from the yolk centre to the right of the embryo.
    let a = 0.5 * e.axes_px[0];
    let mut f = Frame::new();
    let mut pierced_at = None;
    for step in 0..60 {
        let depth_px = -10.0 + step as f64 * 2.0;
        let px = [e.center_px[0] + a - depth_px, e.center_px[1]];
        let m = target_for(&r, px, 0.0);
        r.manipulator.move_to_um(m).ok();
        r.camera.grab(&mut f).ok();
        let now = r.truth();
        let pierced = now.embryos.iter().any(|x| x.id == e.id && x.pierced);
        if depth_px > 4.0 && pierced_at.is_none() && !pierced {
            // While pressed, an injection stays outside the chorion.
            r.injector.pulse(50.0, 10.0).ok();
            let last = r.truth().injections.last().cloned();
            assert!(last.is_some_and(|i| i.site == Region::Chorion && i.embryo == Some(e.id)));
        }
        if pierced && pierced_at.is_none() {
            pierced_at = Some(depth_px * UM_PER_PX);
        }
    }
    let d = pierced_at.unwrap_or(f64::NAN);
    // The axis is a little off the major axis, so allow the ring's curvature.
    assert!((35.0..=90.0).contains(&d), "pierced after pushing {d} um");
}

#[test]
fn faults_do_what_they_say() {
    let faults = SimFaults {
        unfocusable_field: Some(0),
        tip_lost_after_frame: Some(2),
        mp285: vec![mp285::sim::Fault {
            kind: mp285::sim::FaultKind::StallMove,
            nth: 2,
        }],
        bad_calibration: true,
        ..SimFaults::default()
    };
    let mut r = rig(
        7,
        &SimOptions {
            faults,
            ..SimOptions::default()
        },
    );
    let t = r.truth();
    assert!(!t.focusable && t.focal_z_um > FOCUS_RANGE_UM.1);
    // No z in range gives a sharp frame: the focus curve stays flat.
    let mut f = Frame::new();
    let mut scores = Vec::new();
    for z in [2000.0, 4000.0, 6000.0, 11_000.0] {
        r.focus.move_z_um(z).ok();
        r.camera.grab(&mut f).ok();
        scores.push(brenner(&f) as f64);
    }
    let (lo, hi) = scores
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), &s| (l.min(s), h.max(s)));
    assert!(hi / lo < 1.1, "flat: {scores:?}");
    // The tip has slipped out of view from frame 2 on.
    assert!(!r.truth().tip_in_view);
    // Bad calibration: after a move the tip is not where the affine map puts it.
    let start = r.manipulator.position_um().unwrap_or([0.0; 3]);
    let target = [start[0] - 600.0, start[1] + 400.0, start[2]];
    r.manipulator.set_velocity_um_s(1000.0).ok();
    assert!(r.manipulator.move_to_um(target).is_ok(), "first move works");
    let t = r.truth();
    let affine = t.mapping.tip_px(target);
    let err = ((t.tip_px[0] - 3.0 * 1280.0 - affine[0]).powi(2) + (t.tip_px[1] - affine[1]).powi(2)).sqrt();
    assert!(err > 5.0, "non-affine by {err} px");
    // The second move stalls and the driver times out.
    let e = r.manipulator.move_to_um(start);
    assert!(
        e.is_err_and(|e| rig::Error::kind(&e) == rig::ErrorKind::Timeout),
        "stalled move times out"
    );
}

#[test]
fn an_empty_dish_works_and_the_rig_can_move_to_a_worker_thread() {
    fn is_send<T: Send>(_: &T) {}
    let mut r = rig(
        2,
        &SimOptions {
            embryos: 0,
            glass_edge: 1.0,
            ..SimOptions::default()
        },
    );
    is_send(&r);
    // One field of medium: a job has somewhere to look and finds nothing.
    assert_eq!(r.fields().len(), 1);
    assert!(r.fields()[0].embryos.is_empty());
    let mut f = Frame::new();
    assert!(r.camera.grab(&mut f).is_ok());
    assert!(r.truth().embryos.is_empty());
    assert!(r.injector.pulse(f64::NAN, 10.0).is_err());
    assert!(r.injector.pulse(10.0, -1.0).is_err());
    assert!(r.truth().injections.is_empty(), "refused pulses are not recorded");
}

#[test]
fn a_big_dish_stays_inside_the_stage_travel() {
    let r = rig(
        3,
        &SimOptions {
            embryos: 10_000,
            two_per_field: 0.0,
            ..SimOptions::default()
        },
    );
    let fields = r.fields();
    assert_eq!(fields.iter().map(|f| f.embryos.len()).sum::<usize>(), MAX_EMBRYOS);
    for f in &fields {
        for v in f.center_um {
            assert!(
                v >= STAGE_RANGE_UM.0 && v <= STAGE_RANGE_UM.1,
                "field at {:?}",
                f.center_um
            );
        }
    }
}

/// The first field's target, the tip moved to `side_px` of it (px from its
/// centre) `height_um` above the embryos' plane by way of a point above it.
fn beside_first_target(r: &mut SimRig, side_px: [f64; 2], height_um: f64) -> TrueEmbryo {
    let t = r.truth();
    let Some(e) = t.embryos.iter().find(|e| e.target && e.whole).cloned() else {
        panic!("no target in view")
    };
    r.manipulator.set_velocity_um_s(2000.0).ok();
    let px = [e.center_px[0] + side_px[0], e.center_px[1] + side_px[1]];
    for h in [700.0, height_um] {
        if let Err(err) = r.manipulator.move_to_um(target_for(r, px, h)) {
            panic!("move: {err}");
        }
    }
    e
}

#[test]
fn a_move_straight_through_an_embryo_is_a_contact_and_over_it_is_not() {
    for (height_um, through) in [(0.0, true), (700.0, false)] {
        let mut r = rig(5, &SimOptions::default());
        let a0 = 0.5 * r.truth().embryos[0].axes_px[0];
        let e = beside_first_target(&mut r, [a0 + 40.0, 0.0], 700.0);
        let a = 0.5 * e.axes_px[0];
        let right = [e.center_px[0] + a + 40.0, e.center_px[1]];
        let left = [e.center_px[0] - a - 40.0, e.center_px[1]];
        for px in [right, right, left] {
            let m = target_for(&r, px, height_um);
            if let Err(err) = r.manipulator.move_to_um(m) {
                panic!("move: {err}");
            }
        }
        let t = r.truth();
        assert!(t.moves_checked >= 4, "{} moves checked", t.moves_checked);
        let on_e: Vec<&Contact> = t.contacts.iter().filter(|c| c.embryo == e.id).collect();
        if through {
            assert_eq!(on_e.len(), 1, "{:?}", t.contacts);
            assert_eq!(
                (on_e[0].part, on_e[0].mover),
                (ContactPart::Tip, Mover::Manipulator)
            );
            assert!(on_e[0].height_um.abs() < 50.0, "{:?}", on_e[0]);
            assert_eq!(t.collisions(), t.contacts.len());
        } else {
            assert_eq!(t.contacts, [], "above the tops");
        }
    }
}

#[test]
fn going_into_the_embryo_and_back_out_is_no_contact() {
    let mut r = rig(5, &SimOptions::default());
    let a = 0.5 * r.truth().embryos[0].axes_px[0];
    let e = beside_first_target(&mut r, [a + 40.0, 0.0], 0.0);
    let out = [e.center_px[0] + 0.5 * e.axes_px[0] + 40.0, e.center_px[1]];
    let mut f = Frame::new();
    for px in [e.yolk_center_px, out] {
        if let Err(err) = r.manipulator.move_to_um(target_for(&r, px, 0.0)) {
            panic!("move: {err}");
        }
        r.camera.grab(&mut f).ok();
    }
    let t = r.truth();
    assert!(t.embryos.iter().any(|x| x.id == e.id && x.pierced), "it went in");
    assert_eq!(t.contacts, []);
    assert!(t.moves_checked >= 4);
}

#[test]
fn the_dish_moved_under_a_lowered_tip_is_a_contact_of_the_stage() {
    let mut r = rig(5, &SimOptions::default());
    let a = 0.5 * r.truth().embryos[0].axes_px[0];
    let e = beside_first_target(&mut r, [a + 40.0, 0.0], 0.0);
    assert_eq!(r.truth().contacts, []);
    // The dish slides right under the tip by the embryo's width and more:
    // the embryo passes through where the tip is.
    let s = r.truth().stage_um;
    let shift_um = (2.0 * (0.5 * e.axes_px[0]) + 80.0) * UM_PER_PX;
    r.stage.move_to_um([s[0] - shift_um, s[1]]).ok();
    let t = r.truth();
    let on_e: Vec<&Contact> = t.contacts.iter().filter(|c| c.embryo == e.id).collect();
    assert_eq!(on_e.len(), 1, "{:?}", t.contacts);
    assert_eq!((on_e[0].part, on_e[0].mover), (ContactPart::Tip, Mover::Stage));
}

#[test]
fn the_pipette_elevation_is_checked() {
    for bad in [4.9, 85.5, f64::NAN, -30.0] {
        let opts = SimOptions {
            pipette_elevation_deg: bad,
            ..SimOptions::default()
        };
        match SimRig::new(1, &opts) {
            Ok(_) => panic!("elevation {bad} accepted"),
            Err(e) => assert!(e.to_string().contains("pipette: elevation deg"), "{e}"),
        }
    }
    for good in [5.0, 30.0, 85.0] {
        let opts = SimOptions {
            pipette_elevation_deg: good,
            ..SimOptions::default()
        };
        assert!(SimRig::new(1, &opts).is_ok(), "elevation {good}");
    }
}
