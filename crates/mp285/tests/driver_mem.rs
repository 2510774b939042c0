//! The driver against the simulated controller in memory, on a simulated clock.

use clock::{Clock, SimClock};
use mp285::sim::{in_memory, in_memory_with, Fault, FaultKind, SimConfig, SimHandle};
use mp285::{Config, Driver, ErrorKind, Resolution, Status, Velocity};

type MemDriver = Driver<mp285::sim::MemPort, SimClock>;

fn open() -> (MemDriver, SimHandle, SimClock) {
    open_with(SimConfig::default(), Config::default())
}

fn open_with(sim: SimConfig, cfg: Config) -> (MemDriver, SimHandle, SimClock) {
    let clock = SimClock::new();
    let (d, h) = in_memory_with(clock.clone(), sim, cfg).unwrap_or_else(|e| panic!("open: {e}"));
    (d, h, clock)
}

fn ok<T>(r: Result<T, mp285::Error>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

fn count(h: &SimHandle, letter: u8) -> usize {
    h.commands().iter().filter(|&&c| c == letter).count()
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
}

#[test]
fn open_reads_status_then_sets_absolute_mode() {
    let (d, h, _) = open();
    assert_eq!(h.commands(), b"sa");
    assert_eq!(d.scale().step_div(), 25);
    assert_eq!(d.last_status().map(|s| s.version), Some(340));
    assert_eq!(d.velocity(), Some(Velocity::from_word(200)));
}

#[test]
fn move_read_back_velocity_status() {
    let (mut d, h, clock) = open();
    ok(d.set_velocity_um_s(1000.0));
    assert_eq!(
        h.status().xspeed,
        0x8000 | 1000,
        "fine resolution, 1000 um/s, read back"
    );
    let t0 = clock.now_ns();
    ok(d.move_to_um([3000.0, -4000.0, 12.5]));
    let took = (clock.now_ns() - t0) as f64 / 1e9;
    // 5000.0156 um straight-line at 1000 um/s.
    assert!((5.0..5.2).contains(&took), "move took {took} s of simulated time");
    assert_eq!(ok(d.position_um()), [3000.0, -4000.0, 12.52]);
    assert_eq!(h.position_um(), [3000.0, -4000.0, 12.52]);
    assert_eq!(h.position_steps(), [75_000, -100_000, 313]);
    let st = ok(d.status());
    assert_eq!((st.step_div, st.step_mul, st.version), (25, 4, 340));
    ok(d.set_velocity(Velocity::new(2500, Resolution::Coarse).unwrap_or_else(|| panic!("valid"))));
    assert_eq!(h.status().xspeed, 2500);
    ok(d.refresh_display());
}

#[test]
fn a_verified_move_leaves_its_reading_standing_for_a_moment() {
    let (mut d, h, clock) = open();
    assert_eq!(d.recent_position_um(), None, "nothing read yet");
    ok(d.move_to_um([100.0, -50.0, 20.0]));
    let reads = count(&h, b'c');
    assert!(reads >= 1, "the move is verified by a read");
    assert_eq!(d.recent_position_um(), Some([100.0, -50.0, 20.0]));
    assert_eq!(count(&h, b'c'), reads, "asking the recent position sends nothing");
    ok(d.start_move_um([200.0, -50.0, 20.0]));
    assert_eq!(d.recent_position_um(), None, "a move under way has no position");
    ok(d.finish_move());
    assert_eq!(d.recent_position_um(), Some([200.0, -50.0, 20.0]));
    ok(d.set_velocity_um_s(500.0));
    assert!(d.recent_position_um().is_some(), "a speed change moves nothing");
    clock.sleep_ns(d.config().position_fresh_ns + 1);
    assert_eq!(d.recent_position_um(), None, "an old reading is not the position");
    assert_eq!(ok(d.position_um()), [200.0, -50.0, 20.0]);
    assert!(d.recent_position_um().is_some(), "a fresh read stands again");
    ok(d.start_move_um([5000.0, -50.0, 20.0]));
    d.interrupt_handle().trigger();
    assert!(d.finish_move().is_err(), "the move was stopped");
    if let Some(p) = d.recent_position_um() {
        assert!(
            close(p, h.position_um(), 0.05),
            "a reading after a stop is where it stopped"
        );
    }
    assert!(h.position_um()[0] < 5000.0, "stopped short");
}

#[test]
fn step_div_comes_from_the_status_block() {
    let sim = SimConfig {
        status: Status {
            step_div: 50,
            ..Status::typical()
        },
        ..SimConfig::default()
    };
    let (mut d, h, _) = open_with(sim, Config::default());
    ok(d.move_to_um([100.0, 0.0, -1.0]));
    assert_eq!(h.position_steps(), [5000, 0, -50]);
    assert_eq!(ok(d.position_um()), [100.0, 0.0, -1.0]);
}

#[test]
fn envelope_refusal_sends_no_move_byte() {
    let cfg = Config {
        envelope_um: [(-1000.0, 1000.0), (-500.0, 500.0), (0.0, 200.0)],
        ..Config::default()
    };
    let (mut d, h, _) = open_with(SimConfig::default(), cfg);
    let before = h.raw_received();
    for target in [
        [1000.1, 0.0, 0.0],
        [0.0, -501.0, 0.0],
        [0.0, 0.0, -0.01],
        [f64::NAN, 0.0, 0.0],
        [0.0, f64::INFINITY, 0.0],
    ] {
        let e = d
            .move_to_um(target)
            .err()
            .unwrap_or_else(|| panic!("{target:?} accepted"));
        assert_eq!(e.kind(), ErrorKind::OutOfEnvelope, "{e}");
    }
    assert_eq!(h.raw_received(), before, "not a byte was sent");
    assert!(!h.commands().contains(&b'm'));
    assert!(!h.raw_received().contains(&b'm'));
    assert_eq!(h.position_steps(), [0, 0, 0]);
    // The edge of the envelope is inside.
    ok(d.move_to_um([1000.0, -500.0, 200.0]));
    assert_eq!(count(&h, b'm'), 1);
}

#[test]
fn invalid_velocity_is_refused_before_sending() {
    let (mut d, h, _) = open();
    for v in [0.0, -5.0, 3000.6, f64::NAN, 1e9] {
        let e = d
            .set_velocity_um_s(v)
            .err()
            .unwrap_or_else(|| panic!("{v} accepted"));
        assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    }
    assert_eq!(count(&h, b'V'), 0);
}

#[test]
fn interrupt_during_a_long_move_from_another_thread() {
    let (mut d, h, clock) = open();
    ok(d.set_velocity_um_s(100.0));
    let stop = d.interrupt_handle();
    // 10 mm at 100 um/s: 100 s. Park the simulation 30 s in and stop there.
    let t_stop = clock.now_ns() + 30_000_000_000;
    h.pause_at(t_stop);
    let mover = std::thread::spawn(move || {
        let r = d.move_to_um([10_000.0, 0.0, 0.0]);
        (d, r)
    });
    h.wait_parked();
    assert!(h.is_moving());
    stop.trigger();
    h.resume();
    let (mut d, r) = mover.join().unwrap_or_else(|_| panic!("mover panicked"));
    let e = r
        .err()
        .unwrap_or_else(|| panic!("move finished despite the e-stop"));
    assert_eq!(e.kind(), ErrorKind::Interrupted, "{e}");
    let found = e
        .resync()
        .and_then(|r| r.found_um)
        .unwrap_or_else(|| panic!("no position after e-stop: {e}"));
    assert!((2_990.0..3_020.0).contains(&found[0]), "stopped at {found:?}");
    assert!(!h.is_moving());
    assert_eq!(found, h.position_um(), "the driver knows where it stopped");
    let cmds = h.commands();
    let m = cmds
        .iter()
        .position(|&c| c == b'm')
        .unwrap_or_else(|| panic!("no move"));
    assert_eq!(
        &cmds[m..],
        &[b'm', 0x03, b'c'],
        "move, interrupt, position re-read"
    );
    // Known state: the next move works and the stop did not linger.
    ok(d.move_to_um([3000.0, 10.0, 0.0]));
    assert!(close(h.position_um(), [3000.0, 10.0, 0.0], 0.04));
}

#[test]
fn a_stop_while_idle_refuses_the_next_move_once() {
    let (mut d, h, _) = open();
    d.interrupt_handle().trigger();
    let e = d
        .move_to_um([10.0, 0.0, 0.0])
        .err()
        .unwrap_or_else(|| panic!("move despite stop"));
    assert_eq!(e.kind(), ErrorKind::Interrupted);
    assert_eq!(count(&h, b'm'), 0);
    ok(d.move_to_um([10.0, 0.0, 0.0]));
    assert_eq!(count(&h, b'm'), 1);
}

/// Injects `kind` on the next matching command after setup and runs `op`.
fn with_fault<T>(
    kind: FaultKind,
    op: impl FnOnce(&mut MemDriver) -> Result<T, mp285::Error>,
) -> (Result<T, mp285::Error>, MemDriver, SimHandle) {
    let (mut d, h, _) = open();
    ok(d.move_to_um([100.0, 100.0, 100.0]));
    h.inject(Fault { kind, nth: 1 });
    let r = op(&mut d);
    (r, d, h)
}

fn move_op(d: &mut MemDriver) -> Result<(), mp285::Error> {
    d.move_to_um([500.0, -200.0, 300.0])
}

/// After a failed move: reported position equals the controller's, and the move was sent once.
fn assert_consistent_after_move_fault(e: &mp285::Error, d: &mut MemDriver, h: &SimHandle) -> [f64; 3] {
    let found = e
        .resync()
        .and_then(|r| r.found_um)
        .unwrap_or_else(|| panic!("no resync position: {e}"));
    assert_eq!(e.resync().and_then(|r| r.target_um), Some([500.0, -200.0, 300.0]));
    assert_eq!(found, h.position_um(), "{e}");
    assert!(!h.is_moving(), "nothing left moving after {e}");
    assert_eq!(count(h, b'm'), 2, "the failed move was not repeated: {e}");
    assert_eq!(ok(d.position_um()), found);
    ok(d.move_to_um([0.0, 0.0, 0.0]));
    assert_eq!(h.position_um(), [0.0, 0.0, 0.0]);
    found
}

#[test]
fn fault_drop_reply_on_move_times_out_and_resyncs() {
    let (r, mut d, h) = with_fault(FaultKind::DropReply, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    let found = assert_consistent_after_move_fault(&e, &mut d, &h);
    assert_eq!(found, [500.0, -200.0, 300.0], "the move itself completed");
}

#[test]
fn fault_drop_byte_on_move_times_out() {
    let (r, mut d, h) = with_fault(FaultKind::DropByte, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert_consistent_after_move_fault(&e, &mut d, &h);
}

#[test]
fn fault_garbage_on_move_is_a_protocol_error() {
    let (r, mut d, h) = with_fault(FaultKind::Garbage, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
    assert!(
        e.to_string().contains("ff"),
        "the bad bytes are in the message: {e}"
    );
    assert_consistent_after_move_fault(&e, &mut d, &h);
}

#[test]
fn fault_error_code_on_move_is_a_controller_error_and_nothing_moved() {
    let (r, mut d, h) = with_fault(FaultKind::ErrorCode { code: b'4' }, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert!(
        matches!(e.kind(), ErrorKind::Controller(c) if c.bad_command()),
        "{e}"
    );
    let found = assert_consistent_after_move_fault(&e, &mut d, &h);
    assert_eq!(found, [100.0, 100.0, 100.0]);
}

#[test]
fn fault_stall_move_times_out_interrupts_and_reports_where_it_stopped() {
    let (r, mut d, h) = with_fault(FaultKind::StallMove, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    let found = assert_consistent_after_move_fault(&e, &mut d, &h);
    assert!(close(found, [300.0, -50.0, 200.0], 0.1), "halfway: {found:?}");
    assert!(h.commands().contains(&0x03));
}

#[test]
fn fault_delay_reply_beyond_the_timeout_on_move() {
    // The move takes 2.7 s, its timeout is 7.75 s, and its CR comes at 9 s.
    let (r, mut d, h) = with_fault(FaultKind::DelayReply { ns: 6_300_000_000 }, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert_eq!(count(&h, b'm'), 2, "not repeated");
    // The late CR is drained, not taken as the answer to a later command.
    if let Some(found) = e.resync().and_then(|r| r.found_um) {
        assert_eq!(found, h.position_um());
    }
    assert_eq!(ok(d.position_um()), h.position_um());
    ok(d.move_to_um([0.0, 0.0, 0.0]));
    assert_eq!(h.position_um(), [0.0, 0.0, 0.0]);
}

#[test]
fn fault_short_delay_is_tolerated() {
    let (r, _d, h) = with_fault(FaultKind::DelayReply { ns: 200_000_000 }, move_op);
    ok(r);
    assert_eq!(h.position_um(), [500.0, -200.0, 300.0]);
}

#[test]
fn fault_disconnect_mid_move() {
    let (r, mut d, h) = with_fault(FaultKind::Disconnect, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    assert!(h.is_disconnected());
    let again = d
        .position_um()
        .err()
        .unwrap_or_else(|| panic!("a dead link answered"));
    assert_eq!(again.kind(), ErrorKind::Disconnected);
    assert_eq!(count(&h, b'm'), 2);
}

#[test]
fn read_only_commands_are_retried_through_reply_faults() {
    for kind in [
        FaultKind::DropReply,
        FaultKind::DropByte,
        FaultKind::Garbage,
        FaultKind::ErrorCode { code: b'1' },
        FaultKind::DelayReply { ns: 2_000_000_000 },
    ] {
        let (r, mut d, h) = with_fault(kind, |d| d.position_um());
        assert_eq!(ok(r), [100.0, 100.0, 100.0], "{kind:?}");
        assert!(count(&h, b'c') >= 2, "{kind:?} retried");
        let (r, _, _) = with_fault(kind, |d| d.status());
        assert_eq!(ok(r).step_div, 25, "{kind:?}");
        ok(d.move_to_um([1.0, 2.0, 3.0]));
    }
}

#[test]
fn write_commands_are_not_retried() {
    let (r, _d, h) = with_fault(FaultKind::DropReply, |d| d.set_velocity_um_s(700.0));
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert_eq!(count(&h, b'V'), 1);
}

#[test]
fn persistent_silence_ends_in_a_timeout_with_the_bytes() {
    let (mut d, h, _) = open();
    for _ in 0..3 {
        h.inject(Fault {
            kind: FaultKind::DropReply,
            nth: 1,
        });
        let _ = d.refresh_display();
    }
    h.inject(Fault {
        kind: FaultKind::DropReply,
        nth: 1,
    });
    h.inject(Fault {
        kind: FaultKind::DropReply,
        nth: 2,
    });
    h.inject(Fault {
        kind: FaultKind::DropReply,
        nth: 3,
    });
    let e = d.position_um().err().unwrap_or_else(|| panic!("answered"));
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("63 0d"), "{e}");
}

#[test]
fn same_commands_same_wire_bytes() {
    let run = || {
        let (mut d, h, clock) = open();
        ok(d.set_velocity_um_s(321.0));
        ok(d.move_to_um([12.3, 45.6, -78.9]));
        h.inject(Fault {
            kind: FaultKind::StallMove,
            nth: 1,
        });
        let _ = d.move_to_um([-100.0, 0.0, 0.0]);
        let mut w = Vec::new();
        d.drain_wire(&mut w);
        (w, h.raw_received(), clock.now_ns())
    };
    let a = run();
    assert!(!a.0.is_empty());
    assert_eq!(a, run());
}

#[test]
fn wire_log_has_every_command_and_reply() {
    let (mut d, _h, _) = open();
    ok(d.move_to_um([1.0, 2.0, 3.0]));
    let mut w = Vec::new();
    d.drain_wire(&mut w);
    let sent: Vec<u8> = w.iter().filter(|e| e.sent).map(|e| e.bytes[0]).collect();
    assert_eq!(sent, b"sacmc");
    let m = w
        .iter()
        .find(|e| e.sent && e.bytes[0] == b'm')
        .unwrap_or_else(|| panic!("no move record"));
    assert_eq!(m.bytes.len(), 14);
    assert!(m.note.contains("(1.00, 2.00, 3.00) um"), "{}", m.note);
    assert!(w
        .iter()
        .any(|e| !e.sent && e.bytes == b"\r" && e.note == "move done"));
    let mut again = Vec::new();
    d.drain_wire(&mut again);
    assert!(again.is_empty());
}

#[test]
fn in_memory_is_one_call() {
    let (mut d, h) = in_memory(SimClock::new(), SimConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    ok(d.move_to_um([-1.0, -2.0, -3.0]));
    assert_eq!(h.position_um(), [-1.0, -2.0, -3.0]);
}

/// A port that answers each command with the next scripted bytes, in one read.
struct Script {
    replies: std::collections::VecDeque<Vec<u8>>,
    pending: Vec<u8>,
    clock: SimClock,
    written: Vec<u8>,
}

impl std::io::Write for Script {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.written.extend_from_slice(b);
        if b.last() == Some(&b'\r') {
            let r = self.replies.pop_front().unwrap_or_default();
            self.pending.extend(r);
        }
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl std::io::Read for Script {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.pending.is_empty() {
            self.clock.sleep_ns(5_000_000);
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(self.pending.len());
        buf[..n].copy_from_slice(&self.pending[..n]);
        self.pending.drain(..n);
        Ok(n)
    }
}

#[test]
fn bytes_after_a_reply_are_drained_not_blamed_on_the_next_command() {
    let mut pos = vec![0u8; 12];
    pos.push(b'\r');
    let mut first = pos.clone();
    first.extend_from_slice(b"\r\r"); // stray bytes in the same read as the reply
    let clock = SimClock::new();
    let port = Script {
        replies: [first, b"\r".to_vec()].into_iter().collect(),
        pending: Vec::new(),
        clock: clock.clone(),
        written: Vec::new(),
    };
    let mut d = Driver::new_unopened(port, clock, Config::default());
    assert_eq!(ok(d.position_um()), [0.0, 0.0, 0.0]);
    ok(d.refresh_display());
    let (port, _) = d.into_parts();
    assert_eq!(port.written, b"c\rn\r", "nothing retried, nothing extra");
}

#[test]
fn a_stray_reply_from_the_controller_is_survived() {
    let (mut d, h, clock) = open();
    // A stray CR right after the reply to the next position read.
    ok(d.position_um());
    h.with_controller(|c| c.handle_bytes(clock.now_ns(), b"n\r"));
    ok(d.move_to_um([5.0, 5.0, 5.0]));
    assert_eq!(h.position_um(), [5.0, 5.0, 5.0]);
    assert_eq!(count(&h, b'm'), 1);
}

#[test]
fn a_disconnect_is_not_a_broken_pipe_in_the_error_chain() {
    let (r, _d, _h) = with_fault(FaultKind::Disconnect, move_op);
    let e = r.err().unwrap_or_else(|| panic!("no error"));
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    assert!(e.to_string().contains("disconnected"), "{e}");
    assert!(
        std::error::Error::source(&e).is_none(),
        "a hang-up must not read as a closed stdout"
    );
}

#[test]
fn a_started_move_runs_while_the_host_waits_elsewhere_and_finishes_at_its_cr() {
    let (mut d, h, clock) = open();
    ok(d.set_velocity_um_s(1000.0));
    let t0 = clock.now_ns();
    ok(d.start_move_um([2000.0, 0.0, 0.0]));
    assert!(d.is_moving());
    let sent = clock.now_ns() - t0;
    assert!(sent < 50_000_000, "starting waits only for the bytes: {sent} ns");
    // Another device takes 1 s: the pipette is halfway, and still going.
    clock.advance_to(t0 + 1_000_000_000);
    let x = h.position_um()[0];
    assert!((900.0..1100.0).contains(&x), "halfway at 1 s: {x} um");
    assert!(h.is_moving());
    ok(d.finish_move());
    assert!(!d.is_moving());
    let took = (clock.now_ns() - t0) as f64 / 1e9;
    assert!((2.0..2.2).contains(&took), "done at its own time: {took} s");
    assert_eq!(h.position_um(), [2000.0, 0.0, 0.0]);
    // Finishing again waits for nothing.
    let t1 = clock.now_ns();
    ok(d.finish_move());
    assert_eq!(clock.now_ns(), t1);
}

#[test]
fn a_command_sent_during_a_started_move_waits_for_it_and_two_moves_never_overlap() {
    let (mut d, h, clock) = open();
    ok(d.set_velocity_um_s(1000.0));
    let t0 = clock.now_ns();
    ok(d.start_move_um([1000.0, 0.0, 0.0]));
    // The position is asked for at once: the answer comes after the move.
    assert_eq!(ok(d.position_um()), [1000.0, 0.0, 0.0]);
    assert!(clock.now_ns() - t0 >= 1_000_000_000);
    let t1 = clock.now_ns();
    ok(d.start_move_um([1000.0, 1000.0, 0.0]));
    ok(d.start_move_um([0.0, 1000.0, 0.0]));
    // The second started only once the first was done: 1 s each.
    assert!(clock.now_ns() - t1 >= 1_000_000_000);
    ok(d.finish_move());
    assert!(clock.now_ns() - t1 >= 2_000_000_000);
    assert_eq!(h.position_um(), [0.0, 1000.0, 0.0]);
    assert_eq!(count(&h, b'm'), 3);
}

#[test]
fn a_started_move_outside_the_envelope_sends_nothing() {
    let cfg = Config {
        envelope_um: [(-100.0, 100.0), (-100.0, 100.0), (-100.0, 100.0)],
        ..Config::default()
    };
    let (mut d, h, _) = open_with(SimConfig::default(), cfg);
    let e = d.start_move_um([500.0, 0.0, 0.0]).err().map(|e| e.kind());
    assert_eq!(e, Some(ErrorKind::OutOfEnvelope));
    assert!(!d.is_moving());
    assert_eq!(count(&h, b'm'), 0);
}

#[test]
fn a_stop_during_a_started_move_interrupts_it_at_the_wait() {
    let (mut d, h, clock) = open();
    ok(d.set_velocity_um_s(1000.0));
    let t0 = clock.now_ns();
    ok(d.start_move_um([3000.0, 0.0, 0.0]));
    clock.advance_to(t0 + 1_000_000_000);
    d.interrupt_handle().trigger();
    let e = d.finish_move().err().map(|e| e.kind());
    assert_eq!(e, Some(ErrorKind::Interrupted));
    assert!(!h.is_moving(), "0x03 sent: the controller stopped");
    let x = h.position_um()[0];
    assert!(x < 1500.0, "stopped about where the stop was seen: {x} um");
}
