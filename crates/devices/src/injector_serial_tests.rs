//! Tests of the serial injectors: line states on a recording double with a
//! simulated clock, and the command protocol over a real pseudo-terminal.

use std::io::{Read, Write};
use std::time::Duration;

use clock::{SimClock, SystemClock};
use serialport::{SerialPort, TTYPort};

use super::*;
use rig::Error as _;

/// Records every line change with the simulated time it happened.
#[derive(Debug)]
struct Recorder {
    clock: SimClock,
    changes: Vec<(Line, bool, Nanos)>,
    fail_after: Option<usize>,
}

impl ControlLines for Recorder {
    fn set_line(&mut self, line: Line, level: bool) -> std::io::Result<()> {
        if self.fail_after.is_some_and(|n| self.changes.len() >= n) {
            return Err(std::io::Error::other("adapter unplugged"));
        }
        self.changes.push((line, level, self.clock.now_ns()));
        Ok(())
    }
}

fn recorder(clock: &SimClock) -> Recorder {
    Recorder {
        clock: clock.clone(),
        changes: Vec::new(),
        fail_after: None,
    }
}

#[test]
fn line_pulse_has_the_configured_duration_and_is_logged() {
    let clock = SimClock::new();
    clock.advance_to(5_000_000);
    let cfg = LineTriggerConfig {
        line: Line::Rts,
        ..LineTriggerConfig::default()
    };
    let mut inj = LineTrigger::new(recorder(&clock), "test", cfg, clock.clone()).expect("opens");
    inj.pulse(120.0, 30.0).expect("pulse");
    assert_eq!(
        inj.port().changes,
        vec![
            (Line::Rts, false, 5_000_000),
            (Line::Rts, true, 5_000_000),
            (Line::Rts, false, 35_000_000)
        ]
    );
    let mut wire = Vec::new();
    inj.drain_wire(&mut wire);
    assert_eq!(wire.len(), 3, "{wire:?}");
    assert!(wire[1].note.contains("RTS high for 30 ms"), "{}", wire[1].note);
    assert!(wire[1].note.contains("120 kPa"), "{}", wire[1].note);
    assert!(wire[2].note.contains("after 30.000 ms"), "{}", wire[2].note);
    assert_eq!((wire[1].t_ns, wire[2].t_ns), (5_000_000, 35_000_000));
    assert_eq!(inj.pulses(), 1);
    inj.drain_wire(&mut wire);
    assert_eq!(wire.len(), 3, "drained records are not repeated");
}

#[test]
fn inverted_line_idles_high_and_pulses_low() {
    let clock = SimClock::new();
    let cfg = LineTriggerConfig {
        active_high: false,
        ..LineTriggerConfig::default()
    };
    let mut inj = LineTrigger::new(recorder(&clock), "test", cfg, clock.clone()).expect("opens");
    inj.pulse(0.0, 2.5).expect("pulse");
    let levels: Vec<bool> = inj.port().changes.iter().map(|c| c.1).collect();
    assert_eq!(levels, vec![true, false, true]);
    assert_eq!(inj.port().changes[2].2, 2_500_000);
}

#[test]
fn bad_durations_are_refused_before_the_line_moves() {
    let clock = SimClock::new();
    let mut inj = LineTrigger::new(
        recorder(&clock),
        "test",
        LineTriggerConfig::default(),
        clock.clone(),
    )
    .expect("opens");
    for d in [0.0, -1.0, f64::NAN, f64::INFINITY, 20_000.0] {
        let err = inj.pulse(100.0, d).expect_err("refused");
        assert_eq!(err.kind(), ErrorKind::OutOfRange, "{err}");
    }
    assert_eq!(inj.port().changes.len(), 1, "only the idle level at open");
    assert_eq!(clock.now_ns(), 0);
}

#[test]
fn a_line_that_cannot_return_to_idle_is_reported_stuck() {
    let clock = SimClock::new();
    let mut rec = recorder(&clock);
    rec.fail_after = Some(2);
    let mut inj = LineTrigger::new(rec, "ttyS0", LineTriggerConfig::default(), clock.clone()).expect("opens");
    let err = inj.pulse(100.0, 10.0).expect_err("stuck");
    assert!(matches!(err, InjectorError::Stuck { .. }), "{err}");
    assert!(err.to_string().contains("close the valve by hand"), "{err}");
    let mut wire = Vec::new();
    inj.drain_wire(&mut wire);
    assert!(wire.last().is_some_and(|w| w.note.contains("FAILED")), "{wire:?}");
}

#[test]
fn a_pseudo_terminal_has_no_modem_lines_and_says_so() {
    // Linux ptys answer TIOCMBIS with ENOTTY; the backend must not pretend.
    let (_master, slave) = TTYPort::pair().expect("pty");
    let name = slave.name().unwrap_or_default();
    let err = LineTrigger::new(slave, &name, LineTriggerConfig::default(), SystemClock::new())
        .expect_err("no modem lines on a pty");
    assert!(matches!(err, InjectorError::LineUnsupported { .. }), "{err}");
    assert!(err.to_string().contains(&name), "{err}");
    assert!(err.to_string().contains("DTR"), "{err}");
}

/// Serves one reply per command line on the master side of a pty; returns what it read
/// once `done` fires (the master stays open until then: a closed master hangs up the slave
/// before it has read the last reply).
fn serve(
    mut master: TTYPort,
    replies: Vec<&'static str>,
    done: std::sync::mpsc::Receiver<()>,
) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let _ = master.set_timeout(Duration::from_millis(2000));
        let mut seen = Vec::new();
        'replies: for reply in replies {
            let mut b = [0u8; 1];
            loop {
                match master.read(&mut b) {
                    Ok(1) => {
                        seen.push(b[0]);
                        if b[0] == b'\n' {
                            break;
                        }
                    }
                    _ => break 'replies,
                }
            }
            if master.write_all(reply.as_bytes()).is_err() {
                break;
            }
        }
        let _ = done.recv_timeout(Duration::from_secs(5));
        seen
    })
}

fn slave_with_timeout(slave: &mut TTYPort) -> String {
    slave.set_timeout(Duration::from_millis(20)).expect("timeout");
    slave.name().unwrap_or_default()
}

#[test]
fn command_protocol_over_a_pty_sends_the_pulse_and_reads_ok() {
    let (master, mut slave) = TTYPort::pair().expect("pty");
    let name = slave_with_timeout(&mut slave);
    let (done, wait) = std::sync::mpsc::channel();
    let server = serve(master, vec!["OK\r\n", "ok 12\n"], wait);
    let clock = SystemClock::new();
    let mut inj = CommandInjector::new(slave, &name, CommandConfig::default(), clock.clone());
    let t0 = clock.now_ns();
    inj.pulse(100.0, 25.0).expect("first pulse");
    assert!(clock.now_ns() - t0 >= 25_000_000, "returns only after the pulse");
    inj.pulse(80.0, 11.6).expect("second pulse");
    assert_eq!(inj.pulses(), 2);
    let mut wire = Vec::new();
    inj.drain_wire(&mut wire);
    drop(inj);
    let _ = done.send(());
    let seen = server.join().expect("server");
    assert_eq!(seen, b"P 25\nP 12\n");
    let sent: Vec<&[u8]> = wire
        .iter()
        .filter(|w| w.sent)
        .map(|w| w.bytes.as_slice())
        .collect();
    assert_eq!(sent, vec![&b"P 25\n"[..], &b"P 12\n"[..]]);
    let replies: Vec<&str> = wire.iter().filter(|w| !w.sent).map(|w| w.note.as_str()).collect();
    assert_eq!(replies, vec!["reply \"OK\"", "reply \"ok 12\""]);
}

#[test]
fn command_protocol_refusal_and_silence_are_typed_errors() {
    let (master, mut slave) = TTYPort::pair().expect("pty");
    let name = slave_with_timeout(&mut slave);
    // The second command gets no answer at all: the server keeps reading.
    let (done, wait) = std::sync::mpsc::channel();
    let server = serve(master, vec!["ERR pressure low\n", ""], wait);
    let cfg = CommandConfig {
        reply_timeout_ms: 100.0,
        ..CommandConfig::default()
    };
    let mut inj = CommandInjector::new(slave, &name, cfg, SystemClock::new());
    let err = inj.pulse(100.0, 5.0).expect_err("refused");
    assert!(matches!(err, InjectorError::Refused { .. }), "{err}");
    assert!(err.to_string().contains("ERR pressure low"), "{err}");
    let err = inj.pulse(100.0, 5.0).expect_err("silent");
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(err.to_string().contains("P 5"), "{err}");
    assert_eq!(inj.pulses(), 0);
    drop(inj);
    let _ = done.send(());
    assert_eq!(server.join().expect("server"), b"P 5\nP 5\n");
}

/// A port that answers from a script and advances a simulated clock when it has nothing.
#[derive(Debug)]
struct Scripted {
    clock: SimClock,
    reply: Vec<u8>,
    at_ns: Nanos,
    written: Vec<u8>,
}

impl Read for Scripted {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.clock.now_ns() < self.at_ns || self.reply.is_empty() {
            self.clock.sleep_ns(10_000_000);
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        buf[0] = self.reply.remove(0);
        Ok(1)
    }
}

impl Write for Scripted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.written.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn command_pulse_waits_out_the_duration_on_a_simulated_clock() {
    let clock = SimClock::new();
    let port = Scripted {
        clock: clock.clone(),
        reply: b"OK\n".to_vec(),
        at_ns: 0,
        written: Vec::new(),
    };
    let mut inj = CommandInjector::new(port, "sim", CommandConfig::default(), clock.clone());
    inj.pulse(50.0, 40.0).expect("pulse");
    assert_eq!(
        clock.now_ns(),
        40_000_000,
        "an early OK still waits for the end of the pulse"
    );

    // An answer that comes after the deadline is a timeout, measured on the same clock.
    let port = Scripted {
        clock: clock.clone(),
        reply: b"OK\n".to_vec(),
        at_ns: clock.now_ns() + 1_000_000_000,
        written: Vec::new(),
    };
    let mut inj = CommandInjector::new(port, "sim", CommandConfig::default(), clock.clone());
    let t0 = clock.now_ns();
    let err = inj.pulse(50.0, 40.0).expect_err("late");
    assert_eq!(err.kind(), ErrorKind::Timeout);
    let waited = clock.now_ns() - t0;
    assert!((540_000_000..=560_000_000).contains(&waited), "{waited}");
}
