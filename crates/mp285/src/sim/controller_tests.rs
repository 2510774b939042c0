use super::*;
use crate::codec::Command;

const MS: u64 = 1_000_000;

/// Sends `bytes` at `t` and collects everything sent back by `t + wait`.
fn ask(c: &mut Controller, t: u64, bytes: &[u8], wait: u64) -> Vec<u8> {
    c.handle_bytes(t, bytes);
    let mut out = Vec::new();
    c.poll_transmit(t + wait, &mut out);
    out
}

#[test]
fn answers_each_command_with_literal_bytes() {
    let mut c = Controller::new(SimConfig::default());
    assert_eq!(
        ask(&mut c, 0, b"c\r", 100 * MS),
        [0u8; 12].iter().chain(b"\r").copied().collect::<Vec<_>>()
    );
    let s = ask(&mut c, 200 * MS, b"s\r", 100 * MS);
    assert_eq!(s.len(), 33);
    assert_eq!(&s[24..26], &25u16.to_le_bytes(), "STEP_DIV 25");
    assert_eq!(&s[26..28], &4u16.to_le_bytes(), "STEP_MUL 4");
    assert_eq!(&s[30..32], &340u16.to_le_bytes(), "VERSION 340");
    for cmd in [b"a\r", b"b\r", b"n\r", b"o\r"] {
        assert_eq!(ask(&mut c, 400 * MS, cmd, 100 * MS), b"\r");
    }
    assert_eq!(ask(&mut c, 600 * MS, &[b'V', 0x2C, 0x81, b'\r'], 100 * MS), b"\r");
    assert_eq!(c.status().xspeed, 0x812C);
    assert_eq!(
        ask(&mut c, 800 * MS, b"r\r", 100 * MS),
        b"",
        "soft reset does not answer"
    );
    assert_eq!(
        ask(&mut c, 1000 * MS, b"x\r", 100 * MS),
        b"4\r",
        "unknown command"
    );
    assert_eq!(
        ask(&mut c, 1200 * MS, b"cc", 100 * MS),
        b"",
        "bad terminator: waits for CR"
    );
    assert_eq!(ask(&mut c, 1300 * MS, b"\r", 100 * MS), b"4\r");
    assert_eq!(c.commands(), b"csabnoVr??");
}

#[test]
fn replies_take_their_time_on_the_wire() {
    let cfg = SimConfig::default();
    let mut c = Controller::new(cfg.clone());
    c.handle_bytes(0, b"c\r");
    let first = c.poll_timeout().unwrap_or(0);
    assert_eq!(first, cfg.latency_ns + cfg.byte_ns);
    let mut out = Vec::new();
    c.poll_transmit(first + 5 * cfg.byte_ns, &mut out);
    assert_eq!(out.len(), 6, "six bytes by then at 9600 baud");
}

#[test]
fn moves_take_distance_over_velocity_and_interpolate() {
    let mut c = Controller::new(SimConfig::default());
    // 200 um/s (XSPEED 200); 1000 um along x = 25 000 usteps -> 5 s.
    assert_eq!(ask(&mut c, 0, &Command::Move([25_000, 0, 0]).encode(), 0), b"");
    assert!(c.is_moving());
    assert_eq!(c.position_at(2_500 * MS), [12_500, 0, 0]);
    assert_eq!(c.poll_timeout(), Some(5_000 * MS));
    let mut out = Vec::new();
    c.poll_transmit(5_000 * MS, &mut out);
    assert!(out.is_empty(), "CR goes out after the latency");
    c.poll_transmit(5_010 * MS, &mut out);
    assert_eq!(out, b"\r");
    assert!(!c.is_moving());
    assert_eq!(c.position_at(6_000 * MS), [25_000, 0, 0]);
}

#[test]
fn commands_during_a_move_wait_and_interrupt_stops_it() {
    let mut c = Controller::new(SimConfig::default());
    c.handle_bytes(0, &Command::Move([0, 50_000, 0]).encode());
    let out = ask(&mut c, 1_000 * MS, b"c\r", 10 * MS);
    assert!(out.is_empty(), "the position query waits for the move");
    let out = ask(&mut c, 2_000 * MS, &[0x03], 10 * MS);
    assert!(out.starts_with(b"8\r"), "{out:?}");
    // The queued 'c' is answered after the interrupt with the stopped position.
    let mut rest = out[2..].to_vec();
    c.poll_transmit(3_000 * MS, &mut rest);
    assert_eq!(rest.len(), 13);
    assert_eq!(i32::from_le_bytes([rest[4], rest[5], rest[6], rest[7]]), 10_000);
    assert!(!c.is_moving());
    assert_eq!(
        ask(&mut c, 4_000 * MS, &[0x03], 10 * MS),
        b"",
        "idle interrupt is ignored"
    );
}

#[test]
fn travel_stops_at_the_limits_and_relative_moves_add() {
    let mut c = Controller::new(SimConfig::default());
    c.handle_bytes(0, &Command::Move([400_000, -400_000, 5]).encode());
    c.handle_timeout(u64::MAX / 2);
    assert_eq!(c.position_at(u64::MAX / 2), [312_500, -312_500, 5]);
    let mut done = Vec::new();
    c.poll_transmit(u64::MAX / 2, &mut done);
    assert_eq!(done, b"\r", "a move to the limit still reports done");
    let t = u64::MAX / 2 + 1;
    assert_eq!(ask(&mut c, t, b"b\r", 10 * MS), b"\r");
    assert!(c.status().is_relative());
    c.handle_bytes(t + 20 * MS, &Command::Move([-2_500, 0, 0]).encode());
    c.handle_timeout(t + 10_000 * MS);
    assert_eq!(c.position_at(t + 10_000 * MS), [310_000, -312_500, 5]);
}

#[test]
fn reply_faults_change_the_bytes_of_the_nth_command() {
    let run = |kind, nth| {
        let mut c = Controller::new(SimConfig {
            faults: vec![Fault { kind, nth }],
            ..SimConfig::default()
        });
        let a = ask(&mut c, 0, b"n\r", 100 * MS);
        let b = ask(&mut c, 200 * MS, b"c\r", 100 * MS);
        (a, b)
    };
    assert_eq!(run(FaultKind::DropReply, 2).1, b"");
    assert_eq!(run(FaultKind::DropReply, 1).0, b"");
    assert_eq!(run(FaultKind::DropByte, 2).1.len(), 12);
    assert_eq!(run(FaultKind::Garbage, 1).0, [0xFF, 0x7E, 0x00, 0x0D]);
    assert_eq!(run(FaultKind::ErrorCode { code: b'2' }, 2).1, b"2\r");
    assert_eq!(run(FaultKind::DelayReply { ns: 150 * MS }, 2).1, b"", "not yet");
    let (a, b) = run(FaultKind::DelayReply { ns: 50 * MS }, 2);
    assert_eq!(
        (a.as_slice(), b.len()),
        (&b"\r"[..], 13),
        "a short delay still arrives in time"
    );
}

#[test]
fn stall_and_disconnect_happen_halfway_through_the_move() {
    let mut c = Controller::new(SimConfig::default());
    c.arm(Fault {
        kind: FaultKind::StallMove,
        nth: 1,
    });
    c.handle_bytes(0, &Command::Move([25_000, 0, 0]).encode());
    c.handle_timeout(60_000 * MS);
    assert!(c.is_moving(), "stalled: never done");
    assert_eq!(c.position_at(60_000 * MS), [12_500, 0, 0]);
    assert_eq!(c.poll_timeout(), None);
    assert_eq!(ask(&mut c, 61_000 * MS, &[0x03], 10 * MS), b"8\r");

    let mut c = Controller::new(SimConfig::default());
    c.arm(Fault {
        kind: FaultKind::Disconnect,
        nth: 1,
    });
    c.handle_bytes(0, &Command::Move([0, 0, 25_000]).encode());
    c.handle_timeout(3_000 * MS);
    assert!(c.is_disconnected());
    assert_eq!(c.position_at(3_000 * MS), [0, 0, 12_500]);
    assert_eq!(
        ask(&mut c, 4_000 * MS, b"c\r", 100 * MS),
        b"",
        "a dead link answers nothing"
    );
}

#[test]
fn with_an_acceleration_moves_ramp_up_and_take_longer() {
    // 200 um/s reached at 1000 um/s^2: 0.2 s and 20 um of ramp at each end.
    let mut c = Controller::new(SimConfig {
        accel_um_s2: Some(1000.0),
        ..SimConfig::default()
    });
    c.handle_bytes(0, &Command::Move([25_000, 0, 0]).encode());
    assert_eq!(
        c.poll_timeout(),
        Some(5_200 * MS),
        "1000 um: 5 s cruise plus 0.2 s of ramps"
    );
    // After 0.1 s only 5 um (0.5 a t^2), not the 20 um of an instant start.
    assert_eq!(c.position_at(100 * MS), [125, 0, 0]);
    assert_eq!(c.position_at(2_600 * MS), [12_500, 0, 0], "halfway at half time");
    assert!(c.motion().is_some_and(|m| m.end == 5_200 * MS));
}

#[test]
fn ended_moves_are_kept_with_their_path_and_where_they_stopped() {
    let mut c = Controller::new(SimConfig::default());
    let mut ended = Vec::new();
    // 1000 um along x at 200 um/s: 5 s, arrives.
    c.handle_bytes(0, &Command::Move([25_000, 0, 0]).encode());
    c.drain_moves(2_000 * MS, &mut ended);
    assert!(ended.is_empty(), "a move under way has not ended");
    assert_eq!(c.motion().map(|m| m.start), Some(0));
    c.drain_moves(6_000 * MS, &mut ended);
    assert_eq!(ended.len(), 1);
    let m = &ended[0];
    assert_eq!(
        (m.motion.from, m.motion.to, m.stopped),
        ([0; 3], [25_000, 0, 0], 5_000 * MS)
    );
    assert_eq!(m.at(2_500 * MS), [12_500, 0, 0]);
    // Along y, interrupted after 2 s: stopped 400 um along, where it rests.
    c.handle_bytes(6_000 * MS, &Command::Move([25_000, 50_000, 0]).encode());
    c.handle_bytes(8_000 * MS, &[0x03]);
    ended.clear();
    c.drain_moves(9_000 * MS, &mut ended);
    assert_eq!(ended.len(), 1);
    assert_eq!(ended[0].stopped, 8_000 * MS);
    assert_eq!(ended[0].rest(), [25_000, 10_000, 0]);
    assert_eq!(
        ended[0].at(20_000 * MS),
        [25_000, 10_000, 0],
        "no further after the stop"
    );
    ended.clear();
    c.drain_moves(10_000 * MS, &mut ended);
    assert!(ended.is_empty(), "each ended move is given once");
    assert_eq!(c.moves_dropped(), 0);
}
