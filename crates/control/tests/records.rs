//! Honest records on the simulated rig: every row and event says what was
//! measured (the tip where it was seen, the servo's own iteration, the
//! injector's own answer), an empty dish is a failure that says what was
//! searched, a calibration from an earlier run is checked before it is
//! reused, and a stop request withdraws the pipette and stops.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, Event, JobConfig, Level, MemorySink, Outcome, Sink, State, Target};
use sim::{Aim, SimFaults, SimOptions, SimRig, Tally};

fn logs(sink: &MemorySink, level: Level) -> Vec<String> {
    sink.events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Log { level: l, message } if *l == level => Some(message.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn rows_carry_the_tips_actually_seen_and_the_servo_its_own_iterations() {
    let opts = SimOptions {
        embryos: 3,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(1, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(report.all_ok(), "{:?}", report.rows);
    let tips: Vec<(f64, f64)> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Tip { tip: Some(m), .. } => Some(m.tip),
            _ => None,
        })
        .collect();
    for r in report.rows.iter().filter(|r| r.injected) {
        let (start, last) = (r.tip_start_px.expect("start"), r.tip_px.expect("last"));
        // Both are sightings of the tip, not the target copied over.
        assert!(tips.contains(&start) && tips.contains(&last), "{r:?}");
        assert_ne!(Some(last), r.target_px, "the tip seen, never the target itself");
        assert!(r.tip_seen && r.fired);
        assert_eq!(r.target, Target::Yolk);
        // The servo starts beside the embryo, far from its target.
        let t = r.target_px.expect("target");
        assert!((start.0 - t.0).hypot(start.1 - t.1) > 100.0, "{r:?}");
        assert!((last.0 - t.0).hypot(last.1 - t.1) <= 3.0, "{r:?}");
    }
    // One injection event per injected row, numbered from 1, measured.
    let inj: Vec<(usize, bool, bool)> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Injection {
                embryo, ok, tip_seen, ..
            } => Some((*embryo, *ok, *tip_seen)),
            _ => None,
        })
        .collect();
    let rows: Vec<(usize, bool, bool)> = report
        .rows
        .iter()
        .filter(|r| r.fired)
        .map(|r| (r.index, true, r.tip_seen))
        .collect();
    assert_eq!(inj, rows);
    assert!(inj.iter().all(|&(i, _, _)| i >= 1));
    let tally = Tally::of(&sim.truth().injections, Aim::Yolk);
    assert_eq!(tally.into_target, report.injected(), "{tally:?}");
}

#[test]
fn the_servo_error_carries_the_iteration_it_was_measured_at() {
    let opts = SimOptions {
        embryos: 1,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(1, &opts).expect("sim opens");
    // A tolerance below the first step's error makes the servo correct.
    let tol = 0.1;
    let cfg = JobConfig {
        servo_tol_px: tol,
        ..config(&sim)
    };
    let mut sink = MemorySink::new();
    run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let its: Vec<(usize, f64)> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::ServoError {
                iteration, error_px, ..
            } => Some((*iteration, *error_px)),
            _ => None,
        })
        .collect();
    assert!(its.iter().any(|&(i, _)| i >= 1), "{its:?}");
    // Each target counts its own corrections from 0, one per error above the tolerance.
    assert_eq!(its.first().map(|p| p.0), Some(0));
    for w in its.windows(2) {
        let ((a, err), (b, _)) = (w[0], w[1]);
        assert!(b == 0 || (b == a + 1 && err > tol), "{its:?}");
    }
}

#[test]
fn a_tip_hidden_at_the_target_fires_but_is_not_counted_and_says_so() {
    let opts = SimOptions {
        embryos: 2,
        two_per_field: 0.0,
        faults: SimFaults {
            tip_hidden_inside: true,
            ..SimFaults::default()
        },
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(2, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(!report.all_ok(), "unverified shots are not a success");
    assert_eq!(report.injected(), 0, "{:?}", report.rows);
    let blind: Vec<_> = report
        .rows
        .iter()
        .filter(|r| matches!(r.outcome, Outcome::Unverified { .. }))
        .collect();
    assert!(!blind.is_empty(), "{:?}", report.rows);
    for r in &blind {
        assert!(r.fired && !r.tip_seen && !r.injected, "{r:?}");
        // The last tip seen is where it was before it vanished, not the target.
        let (t, last) = (r.target_px.expect("target"), r.tip_px.expect("seen earlier"));
        assert!((t.0 - last.0).hypot(t.1 - last.1) > 20.0, "{r:?}");
    }
    for (_, e) in &sink.events {
        if let Recorded::Injection { tip_seen, tip_px, .. } = e {
            assert!(!tip_seen && tip_px.is_none(), "{e:?}");
        }
    }
    let warned = logs(&sink, Level::Warn);
    assert!(
        warned.iter().any(|m| m.contains("placed by the map")),
        "the fallback is a WARNING: {warned:?}"
    );
}

#[test]
fn the_injectors_own_answer_is_logged() {
    let opts = SimOptions {
        embryos: 2,
        faults: SimFaults {
            injector_fails_on: Some(1),
            ..SimFaults::default()
        },
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(3, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    let oks: Vec<bool> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Injection { ok, .. } => Some(*ok),
            _ => None,
        })
        .collect();
    assert_eq!(oks.first(), Some(&false), "{oks:?}");
    assert!(oks[1..].iter().all(|&ok| ok), "{oks:?}");
    let first = &report.rows[0];
    assert!(!first.injected && !first.fired, "{first:?}");
    assert!(
        matches!(&first.outcome, Outcome::Failed { step: State::Inject, reason } if reason.contains("refused")),
        "{first:?}"
    );
}

#[test]
fn an_empty_dish_is_a_failure_that_says_what_was_searched() {
    let opts = SimOptions {
        embryos: 0,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(4, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(report.nothing_found());
    assert!(!report.all_ok());
    let line = report.nothing_found_line().expect("a line");
    assert!(
        line.starts_with("no embryos found: searched 1 field of view (field 0 at (0, 0) um"),
        "{line}"
    );
    assert!(logs(&sink, Level::Error).contains(&line));
}

#[test]
fn a_calibration_from_an_earlier_run_is_checked_and_reused_or_refitted() {
    let opts = SimOptions {
        embryos: 1,
        ..SimOptions::default()
    };
    let mut first = SimRig::new(5, &opts).expect("sim opens");
    let cfg = config(&first);
    let (_, cal) = run_with(&mut first, cfg, &mut MemorySink::new(), Cancel::new());
    let cal = cal.expect("calibrated");

    // The same rig again: the map still holds; 3 points check it, no refit.
    let mut again = SimRig::new(5, &opts).expect("sim opens");
    let cfg = JobConfig {
        calibration: Some(cal),
        ..config(&again)
    };
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut again, cfg, &mut sink, Cancel::new());
    assert!(report.all_ok(), "{:?}", report.rows);
    let info = logs(&sink, Level::Info);
    assert!(
        info.iter()
            .any(|m| m.contains("calibration from the rig file kept") && m.contains("3 fresh points")),
        "{info:?}"
    );
    assert!(
        !info.iter().any(|m| m.starts_with("calibrated:")),
        "no refit: {info:?}"
    );

    // Another rig (another seed, another mapping): the check fails, the map is refitted.
    let mut other = SimRig::new(6, &opts).expect("sim opens");
    let cfg = JobConfig {
        calibration: Some(cal),
        ..config(&other)
    };
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut other, cfg, &mut sink, Cancel::new());
    assert!(report.all_ok(), "{:?}", report.rows);
    let warned = logs(&sink, Level::Warn);
    assert!(
        warned
            .iter()
            .any(|m| m.contains("failed its 3-point check") && m.contains("refitting")),
        "{warned:?}"
    );
    assert!(logs(&sink, Level::Info)
        .iter()
        .any(|m| m.starts_with("calibrated:")));
}

/// Asks for a stop when the job first reaches `at`.
struct StopAt {
    inner: MemorySink,
    at: State,
    cancel: Cancel,
    stop: std::sync::Arc<dyn rig::StopHandle>,
}

impl Sink for StopAt {
    fn event(&mut self, t: u64, e: &Event<'_>) {
        if let Event::State { state, .. } = e {
            if *state == self.at && self.cancel.count() == 0 {
                self.stop.stop();
                self.cancel.request();
            }
        }
        self.inner.event(t, e);
    }
}

#[test]
fn a_stop_request_withdraws_the_pipette_and_stops_before_anything_else() {
    use rig::Manipulator;
    let opts = SimOptions {
        embryos: 2,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(7, &opts).expect("sim opens");
    let cfg = config(&sim);
    let cancel = Cancel::new();
    let mut sink = StopAt {
        inner: MemorySink::new(),
        at: State::Penetrate,
        cancel: cancel.clone(),
        stop: sim.manipulator.stop_handle(),
    };
    let (report, _) = run_with(&mut sim, cfg, &mut sink, cancel);
    assert!(report.safe_stopped);
    assert!(report
        .stop_reason
        .as_deref()
        .unwrap_or("")
        .contains("stop requested"));
    assert!(sim.truth().injections.is_empty(), "nothing fired after the stop");
    let ev = &sink.inner.events;
    let stop_at = ev
        .iter()
        .position(|(_, e)| {
            matches!(
                e,
                Recorded::State {
                    state: State::Penetrate,
                    ..
                }
            )
        })
        .expect("reached penetrate");
    // After the stop: no frame, only the withdrawal's moves, then the safe stop.
    assert!(!ev[stop_at..]
        .iter()
        .any(|(_, e)| matches!(e, Recorded::Frame { .. })));
    let moves: Vec<[f64; 3]> = ev[stop_at..]
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Manipulator { position_um } => Some(*position_um),
            _ => None,
        })
        .collect();
    assert_eq!(moves.len(), 2, "back along the axis, then home: {moves:?}");
    assert_eq!(sink.inner.states().last(), Some(&State::SafeStop));
    let pos = sim.mp285().position_um();
    let home = moves[1];
    assert!(
        (0..3).all(|i| (pos[i] - home[i]).abs() < 0.1),
        "{pos:?} vs {home:?}"
    );
    // The pipette left every embryo: the tip is outside them all.
    let truth = sim.truth();
    assert!(truth.embryos.iter().all(|e| (e.center_px[0] - truth.tip_px[0])
        .hypot(e.center_px[1] - truth.tip_px[1])
        > e.axes_px[0] / 2.0));
}

#[test]
fn a_tip_lost_under_the_cell_after_a_sighting_is_placed_by_the_map_not_failed() {
    // Seed 3 aimed at the cells: on two embryos the tip, seen once on the
    // way in, is lost under the cell's texture; it used to fail the embryo.
    let opts = SimOptions {
        embryos: 4,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(3, &opts).expect("sim opens");
    let mut cfg = config(&sim);
    cfg.target = Target::Cell;
    // The case is pinned on the plan's field order. The dish memory's order
    // (the pipette's side first) focuses field 2 first, from field 0's
    // plane, and there the cap's centroid falls in the yolk (see the vision
    // test `yolk_and_cell_on_altsim_dishes`): another defect than this one.
    cfg.dish_memory = false;
    let mut sink = MemorySink::default();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    assert!(
        report
            .rows
            .iter()
            .all(|r| !matches!(r.outcome, Outcome::Failed { .. })),
        "{:?}",
        report.rows
    );
    let unseen = report
        .rows
        .iter()
        .filter(|r| matches!(r.outcome, Outcome::Unverified { .. }))
        .count();
    assert!(unseen >= 1, "the case this test is about: {:?}", report.rows);
    let tally = Tally::of(&sim.truth().injections, Aim::Cell);
    let fired = report.rows.iter().filter(|r| r.fired).count();
    assert!(fired >= 3, "{:?}", report.rows);
    assert_eq!((tally.shots, tally.into_cell), (fired, fired), "{tally:?}");
}

/// Asks for a stop when the job starts a manipulator move during a focus check.
struct StopInCheck {
    inner: MemorySink,
    state: State,
    cancel: Cancel,
    stop: std::sync::Arc<dyn rig::StopHandle>,
    /// When the stop was made and how many events came before it.
    at: Option<(u64, usize)>,
}

impl Sink for StopInCheck {
    fn event(&mut self, t: u64, e: &Event<'_>) {
        match e {
            Event::State { state, .. } => self.state = *state,
            Event::Wire(w)
                if self.state == State::Autofocus
                    && self.at.is_none()
                    && w.device == "mp285"
                    && w.sent
                    && w.bytes.first() == Some(&b'm') =>
            {
                self.stop.stop();
                self.cancel.request();
                self.at = Some((t, self.inner.events.len()));
            }
            _ => {}
        }
        self.inner.event(t, e);
    }
}

#[test]
fn a_stop_while_the_tip_travels_under_a_focus_check_interrupts_it_within_a_frame() {
    use rig::Manipulator;
    let opts = SimOptions {
        embryos: 6,
        two_per_field: 0.0,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(4243, &opts).expect("sim opens");
    let cfg = config(&sim);
    let cancel = Cancel::new();
    let mut sink = StopInCheck {
        inner: MemorySink::new(),
        state: State::Prepare,
        cancel: cancel.clone(),
        stop: sim.manipulator.stop_handle(),
        at: None,
    };
    let (report, _) = run_with(&mut sim, cfg, &mut sink, cancel);
    let (at, before) = sink.at.expect("a move started under a focus check");
    assert!(report.safe_stopped, "{:?}", report.rows);
    let ev = &sink.inner.events;
    // In order, not by time: a sample may share the stop's clock reading.
    let after = ev.iter().skip(before);
    let mut interrupt = None;
    for (t, e) in after {
        match e {
            Recorded::FocusSample { .. } => panic!("a focus sample after the stop at {t} ns"),
            Recorded::Wire(w) if w.device == "mp285" && w.sent && interrupt.is_none() && w.bytes == [3] => {
                interrupt = Some(*t);
            }
            Recorded::Wire(w)
                if w.device == "mp285"
                    && w.sent
                    && interrupt.is_none()
                    && w.bytes.first() == Some(&b'm')
                    && *t > at =>
            {
                panic!("a move before the interrupt: {w:?}")
            }
            _ => {}
        }
    }
    let sent = interrupt.expect("0x03 sent");
    assert!(
        sent - at < 100_000_000,
        "0x03 {} ms after the stop",
        (sent - at) / 1_000_000
    );
}
