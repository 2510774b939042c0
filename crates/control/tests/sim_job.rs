//! The whole job against the simulated rig (sim): every embryo
//! injected into its yolk, deterministic commands, and each fault giving
//! its clear outcome.

mod common;

use common::{config, run_with};
use control::{Cancel, MemorySink, Outcome, State};
use sim::{Region, SimFaults, SimOptions, SimRig};

fn run(seed: u64, opts: &SimOptions) -> (SimRig, control::JobReport, MemorySink) {
    run_cfg(seed, opts, |_| {})
}

fn run_cfg(
    seed: u64,
    opts: &SimOptions,
    edit: impl FnOnce(&mut control::JobConfig),
) -> (SimRig, control::JobReport, MemorySink) {
    let mut sim = SimRig::new(seed, opts).expect("sim opens");
    let mut cfg = config(&sim);
    edit(&mut cfg);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    (sim, report, sink)
}

#[test]
fn every_embryo_is_injected_into_its_yolk() {
    for seed in [1u64, 3] {
        let opts = SimOptions {
            embryos: 3,
            ..SimOptions::default()
        };
        let (sim, report, sink) = run(seed, &opts);
        assert!(
            report.all_ok(),
            "seed {seed}: {:?} {:?}",
            report.stop_reason,
            report.rows
        );
        // Every target gets a row; the ones the detector calls dead are skipped
        // (the detector's call, not the sequence's), and so are those the
        // pipette cannot reach without touching a neighbour; every other one
        // is injected.
        assert_eq!(report.rows.len(), 3, "seed {seed}: {:?}", report.rows);
        let skipped = report
            .rows
            .iter()
            .filter(|r| {
                matches!(&r.outcome, Outcome::Skipped { reason }
                    if reason.contains("dead") || reason.contains("would touch the embryo at"))
            })
            .count();
        assert_eq!(report.injected() + skipped, 3, "seed {seed}: {:?}", report.rows);
        assert!(report.injected() >= 2, "seed {seed}: {:?}", report.rows);
        let truth = sim.truth();
        assert_eq!(truth.injections.len(), report.injected());
        for inj in &truth.injections {
            assert_eq!(inj.site, Region::Yolk, "seed {seed}: {inj:?}");
        }
        for r in report.rows.iter().filter(|r| r.injected) {
            let (t, tip) = (r.target_px.expect("target"), r.tip_px.expect("tip"));
            assert!(r.tip_seen, "{r:?}");
            assert!((t.0 - tip.0).hypot(t.1 - tip.1) <= 3.0, "{r:?}");
        }
        assert!(sink.frames() > 0);
        assert!(!sink.sent_bytes("mp285").is_empty());
        assert_eq!(sink.states().last(), Some(&State::Done));
    }
}

#[test]
fn same_seed_same_commands_byte_for_byte() {
    let opts = SimOptions {
        embryos: 2,
        ..SimOptions::default()
    };
    let (_, a, sa) = run(7, &opts);
    let (_, b, sb) = run(7, &opts);
    assert_eq!(a.rows, b.rows);
    assert_eq!(sa.sent_bytes("mp285"), sb.sent_bytes("mp285"));
    assert_eq!(sa.events, sb.events);
}

#[test]
fn an_unfocusable_field_fails_alone_and_the_run_goes_on() {
    let opts = SimOptions {
        embryos: 3,
        two_per_field: 0.0,
        faults: SimFaults {
            unfocusable_field: Some(1),
            ..SimFaults::default()
        },
        ..SimOptions::default()
    };
    let (sim, report, sink) = run(3, &opts);
    assert!(!report.safe_stopped, "{:?} {:?}", report.stop_reason, report.rows);
    let failed: Vec<_> = report.rows.iter().filter(|r| r.outcome.is_failure()).collect();
    assert_eq!(failed.len(), 1, "{:?}", report.rows);
    assert!(!failed[0].autofocus_ok);
    assert!(
        matches!(&failed[0].outcome, Outcome::Failed { step: State::Autofocus, reason } if reason.contains("no focus"))
    );
    // One embryo lies so near the border on the pipette's side that the
    // shaft, on its way in in the working plane, would press the embryo cut
    // by that border (the job before obstacles partly out of view did press
    // it): it goes in down the pipette's line instead, pressing nothing.
    let refused = sink
        .events
        .iter()
        .filter(|(_, e)| {
            matches!(e, control::sink::Recorded::Log { message, .. }
                if message.contains("would touch the embryo partly out of view"))
        })
        .count();
    assert_eq!(refused, 1, "{:?}", report.rows);
    assert_eq!(report.injected(), 2, "{:?}", report.rows);
    assert_eq!(sim.truth().contacts, []);
}

#[test]
fn a_bad_calibration_stops_safely() {
    let opts = SimOptions {
        embryos: 2,
        faults: SimFaults {
            bad_calibration: true,
            ..SimFaults::default()
        },
        ..SimOptions::default()
    };
    let (sim, report, _) = run(4, &opts);
    assert!(report.safe_stopped, "{:?}", report.rows);
    let reason = report.stop_reason.clone().unwrap_or_default();
    assert!(
        reason.contains("calibrate") && reason.contains("residual"),
        "{reason}"
    );
    assert!(sim.truth().injections.is_empty());
}

/// How many MP-285 moves a run sent before it first entered `state`.
fn moves_before(sink: &MemorySink, state: State) -> u32 {
    let mut moves = 0;
    for (_, e) in &sink.events {
        match e {
            control::sink::Recorded::State { state: s, .. } if *s == state => return moves,
            control::sink::Recorded::Wire(w)
                if w.device == "mp285" && w.sent && w.bytes.first() == Some(&b'm') =>
            {
                moves += 1;
            }
            _ => {}
        }
    }
    panic!("the run never entered {state:?}");
}

#[test]
fn an_mp285_timeout_mid_servo_withdraws_and_stops_safely() {
    let mut opts = SimOptions {
        embryos: 2,
        ..SimOptions::default()
    };
    // The stroke into the first embryo, however many moves it takes to get there.
    let (_, _, clean) = run(5, &opts);
    let stall = mp285::sim::Fault {
        kind: mp285::sim::FaultKind::StallMove,
        nth: moves_before(&clean, State::Penetrate) + 1,
    };
    opts.faults.mp285 = vec![stall];
    let (sim, report, sink) = run(5, &opts);
    assert!(report.safe_stopped, "{:?}", report.rows);
    let reason = report.stop_reason.clone().unwrap_or_default();
    assert!(reason.contains("manipulator"), "{reason}");
    assert_eq!(sink.states().last(), Some(&State::SafeStop));
    // Whatever was injected went into a yolk; nothing was injected blind.
    assert!(sim.truth().injections.iter().all(|i| i.site == Region::Yolk));
    assert!(report.rows.iter().any(|r| r.outcome.is_failure()));
}

#[test]
fn a_tip_lost_from_view_fails_its_embryo_without_injecting_blind() {
    let mut opts = SimOptions {
        embryos: 3,
        two_per_field: 0.0,
        ..SimOptions::default()
    };
    // The tip slips as the job leaves the first embryo, however many
    // frames it took to get there: before it is seen again (a tip lost at
    // the target after a sighting is placed by the map instead).
    let (_, _, clean) = run(6, &opts);
    let first_done = clean
        .events
        .iter()
        .scan(0, |seq, (_, e)| {
            if let control::sink::Recorded::Frame { seq: s } = e {
                *seq = *s;
            }
            Some((*seq, matches!(e, control::sink::Recorded::Row(_))))
        })
        .find(|(_, row)| *row)
        .map(|(seq, _)| seq)
        .expect("the clean run finishes an embryo");
    opts.faults.tip_lost_after_frame = Some(first_done + 1);
    let (sim, report, _) = run(6, &opts);
    let lost: Vec<_> = report
        .rows
        .iter()
        .filter(|r| matches!(&r.outcome, Outcome::Failed { reason, .. } if reason.contains("tip")))
        .collect();
    assert!(!lost.is_empty(), "{:?}", report.rows);
    assert!(!report.all_ok());
    let truth = sim.truth();
    assert!(
        truth.injections.iter().all(|i| i.site == Region::Yolk),
        "{:?}",
        truth.injections
    );
    assert!(truth.injections.len() < 3);
}

#[test]
fn the_dish_is_travelled_in_a_short_path_with_the_tip_parked_meanwhile_and_no_embryo_worked_over_an_injected_one(
) {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    // The plan's own order, shortened (the dish memory's order, the
    // pipette's side first, is tested in dish_memory.rs).
    let (sim, report, sink) = run_cfg(4242, &opts, |c| c.dish_memory = false);
    assert!(report.all_ok(), "{:?} {:?}", report.stop_reason, report.rows);
    // After the first field, the raised tip leaves the view while the dish moves.
    let mut moving = 0;
    let mut parked_while_moving = 0;
    let mut in_move = false;
    let mut moved = false;
    for (_, e) in &sink.events {
        match e {
            control::sink::Recorded::State { state, .. } => {
                parked_while_moving += usize::from(in_move && moved);
                in_move = *state == State::MoveStage;
                moving += usize::from(in_move);
                moved = false;
            }
            control::sink::Recorded::Manipulator { .. } => moved = true,
            _ => {}
        }
    }
    assert_eq!(
        parked_while_moving,
        moving - 1,
        "every field but the first: {moving} stage moves"
    );
    // The stage's path: the longer axis of each move sets its time.
    let travel = |stops: &[[f64; 2]]| -> f64 {
        stops
            .windows(2)
            .map(|w| (w[0][0] - w[1][0]).abs().max((w[0][1] - w[1][1]).abs()))
            .sum()
    };
    let visited: Vec<[f64; 2]> = report.searched.iter().map(|f| f.stage_um).collect();
    let plan = sim.fields_um();
    assert_eq!(visited.len(), plan.len(), "every field visited once");
    assert!(
        travel(&visited) < 0.9 * travel(&plan),
        "{} um of stage travel against the plan's {} um",
        travel(&visited),
        travel(&plan)
    );
    // Within a field, an embryo in the pipette's way to another is injected after it.
    let as_embryo = |r: &control::EmbryoReport| vision::Embryo {
        center: r.target_px.expect("aimed"),
        axes: r.axes_px.expect("measured"),
        angle_deg: r.angle_deg.unwrap_or(0.0),
        block: 0,
        param1: 0.0,
        confidence: 1.0,
        dead: false,
        yolk: None,
        cell: None,
        reproduces: true,
    };
    let pip = control::PipetteConfig::default();
    let mut pairs = 0;
    for (k, a) in report.rows.iter().enumerate() {
        for b in report.rows[k + 1..].iter().filter(|b| b.field == a.field) {
            pairs += 1;
            assert!(
                !control::geometry::in_the_way(
                    &as_embryo(a),
                    &as_embryo(b),
                    pip.axis(),
                    pip.approach_margin_px
                ),
                "embryo {} was injected before embryo {}, whose approach runs over it",
                a.index,
                b.index
            );
        }
    }
    assert!(pairs > 0, "the dish has fields of two");
    assert!(sim.truth().injections.iter().all(|i| i.site == Region::Yolk));
}

#[test]
fn the_tip_travels_out_of_view_while_a_field_s_focus_is_checked_and_comes_down_in_one_move() {
    let opts = SimOptions {
        embryos: 8,
        two_per_field: 0.0,
        ..SimOptions::default()
    };
    // Pinned on the plan's order: the dish memory's order starts with a
    // long stage move, whose focus prediction from one field is too rough
    // for the trip's height, and its remembered embryos block some lines.
    let (sim, report, sink) = run_cfg(4243, &opts, |c| c.dish_memory = false);
    assert!(report.all_ok(), "{:?} {:?}", report.stop_reason, report.rows);
    let map = sim.mapping();
    let outside = |m: [f64; 3]| {
        let p = map.tip_px(m);
        p[0] < 0.0 || p[1] < 0.0 || p[0] > 1279.0 || p[1] > 1023.0
    };
    use control::sink::Recorded;
    // Per field: was a move started between the check's samples, where did
    // it go, and how many moves brought the tip down to the first embryo.
    let (mut state, mut samples, mut overlapped, mut descents) = (State::Prepare, 0, 0, Vec::new());
    let mut sent_in_check = false;
    let mut last_pos: Option<[f64; 3]> = None;
    let mut locate_moves = 0;
    let mut axial_next = false;
    for (_, e) in &sink.events {
        match e {
            Recorded::Log { message, .. } if message.contains("inserted down the pipette's own line") => {
                axial_next = true;
            }
            Recorded::State { state: s, .. } => {
                if state == State::LocateTip && *s != State::LocateTip {
                    // An insertion down the pipette's line travels raised first.
                    if !axial_next {
                        descents.push(locate_moves);
                    }
                    axial_next = false;
                }
                if *s == State::Autofocus {
                    samples = 0;
                    sent_in_check = false;
                }
                if *s == State::LocateTip {
                    locate_moves = 0;
                }
                state = *s;
            }
            Recorded::FocusSample { .. } if state == State::Autofocus => samples += 1,
            Recorded::Wire(w)
                if state == State::Autofocus
                    && w.device == "mp285"
                    && w.sent
                    && w.bytes.first() == Some(&b'm')
                    && (1..3).contains(&samples) =>
            {
                sent_in_check = true;
            }
            Recorded::Manipulator { position_um } => {
                // Waited for after the check's last plane (3, or more when it climbs).
                if state == State::Autofocus && sent_in_check && samples >= 3 {
                    overlapped += 1;
                    let from = last_pos.expect("the tip was somewhere before");
                    assert!(
                        outside(from) && outside(*position_um),
                        "in view: {from:?} -> {position_um:?}"
                    );
                    sent_in_check = false;
                }
                if state == State::LocateTip {
                    locate_moves += 1;
                }
                last_pos = Some(*position_um);
            }
            _ => {}
        }
    }
    let checked = report
        .searched
        .iter()
        .filter(|f| {
            matches!(
                f.focus_source,
                Some(control::FocusSource::Map { .. } | control::FocusSource::SearchAfterCheck { .. })
            )
        })
        .count();
    let mapped = report
        .searched
        .iter()
        .filter(|f| matches!(f.focus_source, Some(control::FocusSource::Map { .. })))
        .count();
    assert!(mapped >= 3, "{:?}", report.searched);
    assert_eq!(overlapped, checked, "a trip under every check");
    // After such a trip the tip comes down along the shaft's line in one
    // move, where the check confirmed the plane it planned from (a check
    // that climbed away from it detects again), and where that line keeps
    // clear of the embryos (the target's own ball reaches only as far as
    // its chorion does towards the approach point, so an embryo lying
    // across the axis no longer holds its own approach point).
    let fine = control::JobConfig::default().fine_um;
    let planned = report
        .searched
        .iter()
        .filter(|f| match (&f.focus_source, &f.focus) {
            (Some(control::FocusSource::Map { predicted_um }), Ok(z)) => (z - predicted_um).abs() <= fine,
            _ => false,
        })
        .count();
    assert!(planned >= 3, "{:?}", report.searched);
    let ones = descents.iter().filter(|&&n| n == 1).count();
    assert!(4 * ones >= 3 * planned, "{descents:?} for {planned} fields");
}

#[test]
fn the_penetration_speed_is_set_for_the_way_in_and_out_and_the_travel_speed_restored() {
    let opts = SimOptions {
        embryos: 2,
        two_per_field: 0.0,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(7, &opts).expect("sim opens");
    let mut cfg = config(&sim);
    cfg.pipette.penetrate_speed_um_s = Some(500.0);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(report.all_ok(), "{:?} {:?}", report.stop_reason, report.rows);
    // Each velocity command with the state it was sent in.
    let mut state = State::Prepare;
    let mut set = Vec::new();
    for (_, e) in &sink.events {
        match e {
            control::sink::Recorded::State { state: s, .. } => state = *s,
            control::sink::Recorded::Wire(w)
                if w.device == "mp285" && w.sent && w.bytes.first() == Some(&b'V') =>
            {
                let word = u16::from_le_bytes([w.bytes[1], w.bytes[2]]);
                set.push((state, word & 0x7fff));
            }
            _ => {}
        }
    }
    let expected: Vec<(State, u16)> = std::iter::once((State::Prepare, 3000))
        .chain((0..report.injected()).flat_map(|_| [(State::Penetrate, 500), (State::Withdraw, 3000)]))
        .collect();
    assert_eq!(set, expected);
}

#[test]
fn the_far_one_of_a_touching_pair_is_injected_down_the_pipette_s_line_over_the_near_one() {
    // Seed 31000's dish holds touching pairs along the pipette's axis: in
    // the working plane the far one of a pair cannot be reached without
    // pressing the near one (the approach point beside the far one lies in
    // it). Down the pipette's own line the shaft passes over the near one.
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(31000, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let axial: Vec<usize> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            control::sink::Recorded::Log { message, .. }
                if message.contains("inserted down the pipette's own line") =>
            {
                message
                    .strip_prefix("embryo ")
                    .and_then(|m| m.split(':').next())
                    .and_then(|k| k.parse().ok())
            }
            _ => None,
        })
        .collect();
    assert!(!axial.is_empty(), "no insertion down the line: {:?}", report.rows);
    for k in &axial {
        let row = &report.rows[k - 1];
        assert!(row.injected, "embryo {k}: {row:?}");
    }
    // No contact while an embryo inserted down the line is worked on (the
    // dish's other contacts are the shaft's with embryos beyond the
    // frame's edge, which no path of the job avoids).
    let truth = sim.truth();
    let mut working_on = Vec::new();
    for (t, e) in &sink.events {
        if let control::sink::Recorded::State { embryo, .. } = e {
            working_on.push((*t, *embryo));
        }
    }
    for c in &truth.contacts {
        let during = working_on
            .iter()
            .rev()
            .find(|(t, _)| *t <= c.t_ns)
            .and_then(|w| w.1);
        assert!(
            during.is_none_or(|k| !axial.contains(&k)),
            "a contact while embryo {during:?} went in down the line: {c:?}"
        );
    }
    assert_eq!(
        truth.injections.len(),
        report.rows.iter().filter(|r| r.fired).count()
    );
    assert!(
        truth.injections.iter().all(|i| i.site == Region::Yolk),
        "{:?}",
        truth.injections
    );
    // What neither way can reach is skipped, unfired, with the reason.
    for r in &report.rows {
        if let Outcome::Skipped { reason } = &r.outcome {
            if reason.contains("would touch the embryo at") {
                assert!(!r.fired && reason.contains("down its own line"), "{r:?}");
            }
        }
    }
}
