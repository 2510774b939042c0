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
    let (truth, report, _) = truth_and_log(seed, opts);
    (truth, report)
}

/// As [`truth_with`], with the job's log lines.
fn truth_and_log(seed: u64, opts: &SimOptions) -> (sim::Truth, control::JobReport, Vec<String>) {
    let elevation_deg = opts.pipette_elevation_deg;
    let mut sim = SimRig::new(seed, opts).expect("sim opens");
    let mut cfg = config(&sim);
    cfg.pipette.elevation_deg = elevation_deg;
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let log = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            control::sink::Recorded::Log { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect();
    (sim.truth(), report, log)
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

/// Numbers uniform in `[lo, hi)` from a linear congruential generator
/// seeded with `seed`: generated cases that are the same on every run.
fn uniform(seed: u64) -> impl FnMut(f64, f64) -> f64 {
    let mut x = seed;
    move |lo, hi| {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (x >> 11) as f64 / (1u64 << 53) as f64 * (hi - lo)
    }
}

/// The insertion down the pipette's own line, as the job accepts it
/// (`geometry::path_meets` of its ray-and-balls model, 20 um clear),
/// refereed by the simulator's own formulation (ellipsoid chorions, a cone
/// shaft with a round tip): on random touching pairs along the pipette's
/// axis, no pose from the travel height down to the far one's yolk (in
/// the working plane, or raised in it as the job aims when the plane's
/// line is not clear) touches the near one. In the working plane the referee does see the
/// level path's tip press the near one, which is why the job goes down
/// the line there.
#[test]
fn down_the_line_the_job_accepts_the_referee_sees_no_contact() {
    use control::geometry::{leaves_body_at, path_meets, up_the_shaft, Body};
    use sim::contact::{touching, Pose, Shaft};
    let mut r = uniform(7);
    let (mut accepted, mut level_pressed) = (0, 0);
    // Accepted with the aim in the working plane, and raised.
    let mut by_rise = [0, 0];
    for k in 0..200 {
        let angle = r(0.0, 360.0);
        let elevation = r(25.0, 60.0);
        let axis = (angle.to_radians().cos(), angle.to_radians().sin());
        let (a_far, b_far) = (r(500.0, 700.0), r(450.0, 700.0));
        let (a_near, b_near) = (r(500.0, 700.0), r(450.0, 700.0));
        let far = sim::contact::Body {
            id: 0,
            center: [0.0, 0.0, 0.0],
            semi: [a_far.max(b_far), a_far.min(b_far), 0.5 * (a_far + b_far)],
            angle_rad: r(0.0, std::f64::consts::PI),
        };
        // The near one touches the far one, on the pipette's side.
        let gap = far.semi[0] + a_near.max(b_near);
        let near = sim::contact::Body {
            id: 1,
            center: [axis.0 * gap, axis.1 * gap, 0.0],
            semi: [a_near.max(b_near), a_near.min(b_near), 0.5 * (a_near + b_near)],
            angle_rad: r(0.0, std::f64::consts::PI),
        };
        let ball = |b: &sim::contact::Body| Body {
            center: (b.center[0], b.center[1]),
            radius: b.semi[0].max(b.semi[2]),
        };
        // The yolk's centre, somewhere in the middle of the far one; every
        // other pair aimed higher in the yolk, as the job tries when the
        // aim in the working plane is not clear.
        let target = (r(-150.0, 150.0), r(-150.0, 150.0));
        let rise = if k % 2 == 1 { r(20.0, 150.0) } else { 0.0 };
        let at = [target.0, target.1, rise];
        let s_in = leaves_body_at(at, axis, elevation, &ball(&far), 20.0).expect("inside");
        let top = up_the_shaft(
            target,
            axis,
            elevation,
            ((800.0 - rise) / elevation.to_radians().sin()).max(s_in),
        );
        let top = [top[0], top[1], top[2] + rise];
        let end = at;
        let shaft = Shaft::new(angle, elevation);
        let pose = |p: [f64; 3]| Pose {
            t_ns: 0,
            manipulator_um: p,
            tip: p,
        };
        let level_start = up_the_shaft(target, axis, 0.0, s_in);
        let level_start = [level_start[0], level_start[1], rise];
        if (0..=100).any(|k| {
            let f = f64::from(k) / 100.0;
            let p = [0, 1, 2].map(|i| level_start[i] + f * (end[i] - level_start[i]));
            touching(&near, &pose(p), &shaft).is_some()
        }) {
            level_pressed += 1;
        }
        let model = control::geometry::Shaft {
            axis,
            elevation_deg: elevation,
            taper: control::PipetteConfig::default().shank_taper,
        };
        if path_meets(top, end, &model, &[ball(&near)], 20.0, 10.0).is_some() {
            continue;
        }
        accepted += 1;
        by_rise[k % 2] += 1;
        for k in 0..=400 {
            let f = f64::from(k) / 400.0;
            let p = [0, 1, 2].map(|i| top[i] + f * (end[i] - top[i]));
            assert_eq!(
                touching(&near, &pose(p), &shaft),
                None,
                "angle {angle:.1} elevation {elevation:.1} target {target:?} at {p:?}"
            );
        }
    }
    println!(
        "{accepted} of 200 accepted down the line ({} of 100 aimed in the working plane, {} of 100 raised); \
         the level path pressed the near one in {level_pressed}",
        by_rise[0], by_rise[1]
    );
    assert!(by_rise[0] >= 20, "{by_rise:?} accepted");
    // Higher in the yolk, the shaft clears more of the near ones.
    assert!(by_rise[1] > by_rise[0], "{by_rise:?} accepted");
    assert!(level_pressed >= 150, "{level_pressed} level paths pressed");
}

/// The servo's own moves about an insertion down the pipette's line, as
/// the job checks them (`geometry::path_meets`, 10 um clear: the job's
/// `SERVO_CLEARANCE_UM`), refereed by the simulator's own formulation: on
/// random dishes with a neighbour a millimetre or so up the line, every
/// insertion the plan accepts (20 um clear), then from the tip at its
/// target a probe back along the axis in the working plane (20-80 um) and
/// a correction (up to 8 um each way). No move the check lets through
/// touches the neighbour; some probes it refuses would have (the case of
/// seed 40673).
#[test]
fn the_servo_moves_the_job_lets_through_touch_nothing() {
    use control::geometry::{leaves_body_at, path_meets, up_the_shaft, Body};
    use sim::contact::{touching, Pose, Shaft};
    let mut r = uniform(11);
    let (mut planned, mut moves, mut refused, mut refused_touching) = (0, 0, 0, 0);
    for _ in 0..400 {
        let angle = r(0.0, 360.0);
        let elevation = r(25.0, 45.0);
        let e = elevation.to_radians();
        let axis = (angle.to_radians().cos(), angle.to_radians().sin());
        let side = (-axis.1, axis.0);
        let (a, b) = (r(500.0, 700.0), r(450.0, 700.0));
        // Up the line where the shaft passes just over the neighbour.
        let semi = [a.max(b), a.min(b), 0.5 * (a + b)];
        let along = (semi[0] + r(20.0, 90.0)) / e.sin();
        let off = r(-60.0, 60.0);
        let near = sim::contact::Body {
            id: 1,
            center: [axis.0 * along + side.0 * off, axis.1 * along + side.1 * off, 0.0],
            semi,
            angle_rad: r(0.0, std::f64::consts::PI),
        };
        let ball = Body {
            center: (near.center[0], near.center[1]),
            radius: semi[0].max(semi[2]),
        };
        let own = Body {
            center: (0.0, 0.0),
            radius: 600.0,
        };
        let target = (r(-150.0, 150.0), r(-150.0, 150.0));
        let end = [target.0, target.1, 0.0];
        let s_in = leaves_body_at(end, axis, elevation, &own, 20.0).expect("inside");
        let top = up_the_shaft(target, axis, elevation, (800.0 / e.sin()).max(s_in));
        let model = control::geometry::Shaft {
            axis,
            elevation_deg: elevation,
            taper: control::PipetteConfig::default().shank_taper,
        };
        if path_meets(top, end, &model, &[ball], 20.0, 10.0).is_some() {
            continue;
        }
        planned += 1;
        let shaft = Shaft::new(angle, elevation);
        let touches = |from: [f64; 3], to: [f64; 3]| {
            (0..=100).any(|k| {
                let f = f64::from(k) / 100.0;
                let p = [0, 1, 2].map(|i| from[i] + f * (to[i] - from[i]));
                let pose = Pose {
                    t_ns: 0,
                    manipulator_um: p,
                    tip: p,
                };
                touching(&near, &pose, &shaft).is_some()
            })
        };
        let back = r(20.0, 80.0);
        let probe = [end[0] + back * axis.0, end[1] + back * axis.1, 0.0];
        let correction = [end[0] + r(-8.0, 8.0), end[1] + r(-8.0, 8.0), 0.0];
        for (k, to) in [probe, correction].into_iter().enumerate() {
            if path_meets(end, to, &model, &[ball], 10.0, 10.0).is_some() {
                if k == 0 {
                    refused += 1;
                    refused_touching += usize::from(touches(end, to));
                }
                continue;
            }
            moves += 1;
            assert!(
                !touches(end, to),
                "angle {angle:.1} elevation {elevation:.1} target {target:?} to {to:?} near {near:?}"
            );
        }
    }
    println!(
        "{planned} insertions planned, {moves} servo moves let through, {refused} probes refused, \
         {refused_touching} of them touching"
    );
    assert!(planned >= 100 && moves >= 150, "{planned} planned, {moves} moves");
    assert!(
        refused_touching >= 3,
        "{refused} refused, {refused_touching} touching"
    );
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
    let (truth, report, log) = truth_and_log(seed, &opts);
    assert_eq!(truth.contacts, [], "seed {seed}");
    assert!(report.injected() >= 6, "seed {seed}: {:?}", report.rows);
    // Each embryo the level path cannot reach for one partly out of view
    // is skipped or goes in down the pipette's line, naming it.
    let partly = log
        .iter()
        .filter(|m| m.contains("would touch the embryo partly out of view"))
        .count();
    assert!(partly >= 1, "no path was refused for one partly out of view");
}
