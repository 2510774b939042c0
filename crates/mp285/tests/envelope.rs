//! Every commanded position lies inside the envelope, on every path into a move.

use clock::SimClock;
use mp285::fuzzing::moves_in as moves_on_the_wire;
use mp285::sim::{in_memory_with, MemPort, SimConfig, SimHandle};
use mp285::{Config, Driver, ErrorKind, Status};
use proptest::prelude::*;

fn inside(p: [i32; 3], step_div: u16, env: [(f64, f64); 3]) -> bool {
    (0..3).all(|i| {
        let um = f64::from(p[i]) / f64::from(step_div);
        um >= env[i].0 && um <= env[i].1
    })
}

#[test]
fn an_unopened_driver_reads_step_div_and_sets_absolute_mode_before_its_first_move() {
    // A controller left in relative mode with STEP_DIV 10 (not the default 25).
    let sim = SimConfig {
        status: Status {
            step_div: 10,
            flags: Status::FLAG_RELATIVE,
            ..Status::typical()
        },
        ..SimConfig::default()
    };
    let env = [(-2_000.0, 2_000.0); 3];
    let clock = SimClock::new();
    let (port, h) = MemPort::new(clock.clone(), sim);
    let cfg = Config {
        envelope_um: env,
        ..Config::default()
    };
    let mut d = Driver::new_unopened(port, clock, cfg);
    d.move_to_um([1_000.0, 0.0, 0.0])
        .unwrap_or_else(|e| panic!("{e}"));
    // 25 steps/um in relative mode would have put the arm at 2500 um.
    assert_eq!(h.position_um(), [1_000.0, 0.0, 0.0]);
    let cmds = h.commands();
    let m = cmds
        .iter()
        .position(|&c| c == b'm')
        .unwrap_or_else(|| panic!("no move"));
    assert!(cmds[..m].contains(&b's') && cmds[..m].contains(&b'a'), "{cmds:?}");
    for p in moves_on_the_wire(&h.raw_received()) {
        assert!(inside(p, 10, env), "{p:?} sent");
    }
}

#[test]
fn rounding_never_commands_a_step_outside_the_envelope() {
    // 100.03 um is inside; its nearest microstep (2501 = 100.04 um) is not.
    let env = [(-100.035, 100.035), (-1.0, 1.0), (-1.0, 1.0)];
    let cfg = Config {
        envelope_um: env,
        ..Config::default()
    };
    let (mut d, h) =
        in_memory_with(SimClock::new(), SimConfig::default(), cfg).unwrap_or_else(|e| panic!("{e}"));
    d.move_to_um([100.03, 0.0, -0.99])
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(h.position_steps(), [2500, 0, -25]);
    d.move_to_um([-100.03, 0.0, 0.0])
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(h.position_steps(), [-2500, 0, 0]);
}

#[test]
fn an_envelope_narrower_than_a_microstep_or_inverted_is_refused() {
    let (mut d, h) = in_memory_with(
        SimClock::new(),
        SimConfig::default(),
        Config {
            envelope_um: [(10.005, 10.015), (-1.0, 1.0), (-1.0, 1.0)],
            ..Config::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let e = d
        .move_to_um([10.01, 0.0, 0.0])
        .err()
        .unwrap_or_else(|| panic!("moved"));
    assert_eq!(e.kind(), ErrorKind::OutOfEnvelope, "{e}");
    assert!(e.to_string().contains("axis x"), "{e}");
    let cfg = Config {
        envelope_um: [(0.0, 1.0), (5.0, -5.0), (f64::NAN, 1.0)],
        ..Config::default()
    };
    for target in [[0.5, 0.0, 0.0], [0.5, 5.0, 0.0]] {
        let e = cfg
            .check_envelope(target)
            .err()
            .unwrap_or_else(|| panic!("accepted"));
        assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
        assert!(e.to_string().contains("axis y is 5..-5"), "{e}");
    }
    assert!(moves_on_the_wire(&h.raw_received()).is_empty());
}

fn sim_with(step_div: u16) -> SimConfig {
    SimConfig {
        status: Status {
            step_div,
            xspeed: 0x8000 | 1000,
            ..Status::typical()
        },
        // The simulated travel follows the steps, whatever STEP_DIV is.
        limit_steps: 12_500 * i32::from(step_div),
        ..SimConfig::default()
    }
}

fn handle_and_driver(step_div: u16, env: [(f64, f64); 3]) -> (Driver<MemPort, SimClock>, SimHandle) {
    let cfg = Config {
        envelope_um: env,
        ..Config::default()
    };
    in_memory_with(SimClock::new(), sim_with(step_div), cfg).unwrap_or_else(|e| panic!("{e}"))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Whatever the envelope, STEP_DIV and targets, no `m` outside the
    /// envelope reaches the controller, a refused target sends no `m`, and an
    /// accepted one ends within a microstep of it.
    #[test]
    fn no_move_outside_the_envelope_reaches_the_wire(
        div in prop::sample::select(vec![1u16, 10, 25, 50]),
        lo in prop::array::uniform3(-12_500.0f64..100.0),
        width in prop::array::uniform3(0.0f64..12_500.0),
        targets in prop::collection::vec(prop::array::uniform3(-13_000.0f64..13_000.0), 1..4),
    ) {
        let env = [0, 1, 2].map(|i| (lo[i], (lo[i] + width[i]).min(12_500.0)));
        let (mut d, h) = handle_and_driver(div, env);
        for t in targets {
            let before = moves_on_the_wire(&h.raw_received()).len();
            match d.move_to_um(t) {
                Ok(()) => {
                    let at = h.position_um();
                    for i in 0..3 {
                        prop_assert!((at[i] - t[i]).abs() <= 1.0 / f64::from(div) + 1e-9, "{t:?} -> {at:?}");
                    }
                }
                Err(e) => {
                    prop_assert_eq!(e.kind(), ErrorKind::OutOfEnvelope, "{}", e);
                    prop_assert_eq!(moves_on_the_wire(&h.raw_received()).len(), before);
                }
            }
        }
        for p in moves_on_the_wire(&h.raw_received()) {
            prop_assert!(inside(p, div, env), "{:?} sent for envelope {:?}", p, env);
        }
    }
}
