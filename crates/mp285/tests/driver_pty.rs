//! The driver on its hardware code path (`serialport`, wall clock) against the
//! simulated controller behind a real pseudo-terminal.
#![cfg(unix)]

use std::time::{Duration, Instant};

use clock::SystemClock;
use mp285::sim::{Fault, FaultKind, PtySim, SimConfig};
use mp285::{serial, Config, ErrorKind};

fn ok<T>(r: Result<T, mp285::Error>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

fn quick() -> Config {
    Config {
        open_settle_ns: 20_000_000,
        ..Config::default()
    }
}

fn start(sim: SimConfig) -> PtySim {
    PtySim::start(sim).unwrap_or_else(|e| panic!("pty: {e}"))
}

#[test]
fn pty_path_is_a_device_other_programs_can_open() {
    let sim = start(SimConfig::default());
    assert!(sim.path().starts_with("/dev/"), "{}", sim.path());
    assert!(std::path::Path::new(sim.path()).exists());
    // Two clients one after the other: the pty is reusable.
    for _ in 0..2 {
        let mut d = ok(serial::open(sim.path(), 9600, quick(), SystemClock::new()));
        assert_eq!(ok(d.position_um()), [0.0, 0.0, 0.0]);
    }
}

#[test]
fn pty_move_read_back_velocity_status_and_envelope() {
    let sim = start(SimConfig::default());
    let cfg = Config {
        envelope_um: [(-2000.0, 2000.0); 3],
        ..quick()
    };
    let mut d = ok(serial::open(sim.path(), 9600, cfg, SystemClock::new()));
    ok(d.set_velocity_um_s(1200.0));
    assert_eq!(sim.handle().status().xspeed, 0x8000 | 1200);
    ok(d.move_to_um([250.0, -120.0, 60.0]));
    assert_eq!(ok(d.position_um()), [250.0, -120.0, 60.0]);
    assert_eq!(sim.handle().position_um(), [250.0, -120.0, 60.0]);
    let st = ok(d.status());
    assert_eq!((st.step_div, st.version), (25, 340));
    let before = sim.handle().raw_received().len();
    let e = d
        .move_to_um([2000.5, 0.0, 0.0])
        .err()
        .unwrap_or_else(|| panic!("accepted"));
    assert_eq!(e.kind(), ErrorKind::OutOfEnvelope);
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(sim.handle().raw_received().len(), before, "no byte sent");
    assert_eq!(sim.handle().commands().iter().filter(|&&c| c == b'm').count(), 1);
}

#[test]
fn pty_interrupt_from_another_thread_during_a_long_move() {
    let sim = start(SimConfig::default());
    let mut d = ok(serial::open(sim.path(), 9600, quick(), SystemClock::new()));
    ok(d.set_velocity_um_s(100.0));
    let stop = d.interrupt_handle();
    let h = sim.handle().clone();
    let t0 = Instant::now();
    let mover = std::thread::spawn(move || d.move_to_um([0.0, 5000.0, 0.0])); // 50 s
    while !h.is_moving() && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(300));
    stop.trigger();
    let r = mover.join().unwrap_or_else(|_| panic!("mover panicked"));
    assert!(
        t0.elapsed() < Duration::from_secs(10),
        "the e-stop took {:?}",
        t0.elapsed()
    );
    let e = r.err().unwrap_or_else(|| panic!("the move was not interrupted"));
    assert_eq!(e.kind(), ErrorKind::Interrupted, "{e}");
    let found = e
        .resync()
        .and_then(|r| r.found_um)
        .unwrap_or_else(|| panic!("no position: {e}"));
    assert!(found[1] > 0.0 && found[1] < 1000.0, "{found:?}");
    assert!(!h.is_moving());
    assert_eq!(found, h.position_um());
}

#[test]
fn pty_unknown_command_gets_error_4() {
    use std::io::{Read, Write};
    let sim = start(SimConfig::default());
    let mut port = serialport::new(sim.path(), 9600)
        .timeout(Duration::from_millis(100))
        .open()
        .unwrap_or_else(|e| panic!("{e}"));
    port.write_all(b"x\r").unwrap_or_else(|e| panic!("{e}"));
    let mut got = Vec::new();
    let t0 = Instant::now();
    while got.len() < 2 && t0.elapsed() < Duration::from_secs(2) {
        let mut b = [0u8; 8];
        if let Ok(n) = port.read(&mut b) {
            got.extend_from_slice(&b[..n]);
        }
    }
    assert_eq!(got, b"4\r");
}

#[test]
fn pty_faults_give_their_error_kinds() {
    let faults = vec![Fault {
        kind: FaultKind::StallMove,
        nth: 1,
    }];
    let sim = start(SimConfig {
        faults,
        ..SimConfig::default()
    });
    let cfg = Config {
        move_margin_ns: 300_000_000,
        ..quick()
    };
    let mut d = ok(serial::open(sim.path(), 9600, cfg, SystemClock::new()));
    let e = d
        .move_to_um([100.0, 0.0, 0.0])
        .err()
        .unwrap_or_else(|| panic!("stalled move succeeded"));
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    let found = e
        .resync()
        .and_then(|r| r.found_um)
        .unwrap_or_else(|| panic!("{e}"));
    assert!((found[0] - 50.0).abs() < 0.1, "{found:?}");
    assert!(!sim.handle().is_moving());
    // The resync read the position, so the next command is the move itself.
    sim.handle().inject(Fault {
        kind: FaultKind::ErrorCode { code: b'4' },
        nth: 1,
    });
    let e = d
        .move_to_um([10.0, 0.0, 0.0])
        .err()
        .unwrap_or_else(|| panic!("refused move succeeded"));
    assert!(
        matches!(e.kind(), ErrorKind::Controller(c) if c.bad_command()),
        "{e}"
    );
    ok(d.move_to_um([10.0, 0.0, 0.0]));
    sim.handle().inject(Fault {
        kind: FaultKind::Disconnect,
        nth: 1,
    });
    let e = d
        .move_to_um([-200.0, 0.0, 0.0])
        .err()
        .unwrap_or_else(|| panic!("moved through a disconnect"));
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
}

#[test]
fn pty_reply_faults_on_moves_and_reads() {
    let cfg = || Config {
        move_margin_ns: 300_000_000,
        reply_timeout_ns: 300_000_000,
        ..quick()
    };
    let cases = [
        (FaultKind::DropReply, ErrorKind::Timeout),
        (FaultKind::DropByte, ErrorKind::Timeout),
        (FaultKind::Garbage, ErrorKind::Protocol),
        (FaultKind::DelayReply { ns: 2_000_000_000 }, ErrorKind::Timeout),
    ];
    for (kind, want) in cases {
        let sim = start(SimConfig::default());
        let mut d = ok(serial::open(sim.path(), 9600, cfg(), SystemClock::new()));
        ok(d.set_velocity_um_s(2000.0));
        ok(d.move_to_um([100.0, 0.0, 0.0]));
        // The driver knows the position, so the next command is the move.
        sim.handle().inject(Fault { kind, nth: 1 });
        let e = d
            .move_to_um([300.0, 50.0, 0.0])
            .err()
            .unwrap_or_else(|| panic!("{kind:?}: no error"));
        assert_eq!(e.kind(), want, "{kind:?}: {e}");
        let h = sim.handle();
        assert_eq!(
            h.commands().iter().filter(|&&c| c == b'm').count(),
            2,
            "{kind:?}: move not repeated"
        );
        assert!(!h.is_moving());
        // Consistent afterwards: the driver reads what the controller holds and moves on.
        assert_eq!(ok(d.position_um()), h.position_um(), "{kind:?}");
        ok(d.move_to_um([0.0, 0.0, 0.0]));
        assert_eq!(h.position_um(), [0.0, 0.0, 0.0]);
        // The same fault on a read is absorbed by a retry.
        h.inject(Fault { kind, nth: 1 });
        assert_eq!(ok(d.position_um()), [0.0, 0.0, 0.0], "{kind:?} on a read");
    }
}
