//! Harnesses shared by the cargo-fuzz targets (`crates/mp285/fuzz`) and the
//! bounded runs in `cargo test` (`tests/fuzz.rs`, replaying the corpus under
//! `testdata/fuzz/mp285/`).
//!
//! Each takes arbitrary bytes and returns the first broken invariant as
//! text (a panic counts too; callers catch it). No I/O: the driver harness
//! runs over an in-memory port on a simulated clock.

use std::collections::VecDeque;
use std::io::{self, Read, Write};

use clock::{Clock, SimClock};

use crate::codec::{Decoder, Expect, Reply, CR, STATUS_REPLY_LEN};
use crate::driver::{Config, Driver};
use crate::error::ErrorKind;

/// Feeds `data` to a [`Decoder`]: byte 0 picks the split, the timing and
/// the expectations, the rest is the wire.
///
/// Returns how many replies decoded successfully (so a run can show it got
/// past the first byte). Invariants: a position or status block it yields was on the wire, CR
/// included; it yields no more successful replies than there were CRs; it
/// never holds more than one reply's worth of bytes; an error code it
/// yields is a code byte.
pub fn decoder(data: &[u8]) -> Result<usize, String> {
    let Some((&ctl, bytes)) = data.split_first() else {
        return Ok(0);
    };
    let crs = bytes.iter().filter(|&&b| b == CR).count();
    let mut ok_replies = 0usize;
    let mut d = Decoder::new();
    let mut t = 0u64;
    let mut k = u32::from(ctl);
    for chunk in bytes.chunks(usize::from(ctl % 17) + 1) {
        if d.expected().is_none() {
            d.expect(match k % 3 {
                0 => Expect::Position,
                1 => Expect::Status,
                _ => Expect::Done,
            });
            k = k.wrapping_mul(7).wrapping_add(1);
        }
        d.handle_bytes(t, chunk);
        t += u64::from(ctl) * 1_000_000;
        d.handle_timeout(t);
        if d.partial().len() >= STATUS_REPLY_LEN {
            return Err(format!("holds {} bytes of one reply", d.partial().len()));
        }
        while let Some(r) = d.poll_reply() {
            let Ok(r) = r else { continue };
            ok_replies += 1;
            match r {
                Reply::Position(p) => {
                    let mut want: Vec<u8> = p.iter().flat_map(|v| v.to_le_bytes()).collect();
                    want.push(CR);
                    if !bytes.windows(want.len()).any(|w| w == want.as_slice()) {
                        return Err(format!("invented position {p:?}"));
                    }
                }
                Reply::Status(s) => {
                    let mut want = s.to_bytes().to_vec();
                    want.push(CR);
                    if !bytes.windows(want.len()).any(|w| w == want.as_slice()) {
                        return Err(format!("invented status block {s:?}"));
                    }
                }
                Reply::Error(c) if !crate::codec::ErrorCodes::is_code_byte(c.raw()) => {
                    return Err(format!("error reply with non-code byte {:#04x}", c.raw()));
                }
                Reply::Error(_) | Reply::Done => {}
            }
        }
    }
    if ok_replies > crs {
        return Err(format!("{ok_replies} replies from {crs} CRs"));
    }
    Ok(ok_replies)
}

/// A port that answers each command with the next bytes of a script, as
/// many as that command's reply should have, whatever they are: edits of
/// the script then become garbled, short, long or shifted replies.
#[derive(Debug)]
struct ScriptPort {
    script: VecDeque<u8>,
    ready: VecDeque<u8>,
    chunk: usize,
    clock: SimClock,
    written: Vec<u8>,
}

impl Read for ScriptPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        // Every read costs simulated time, so timeouts always come; when
        // nothing is ready, big steps reach even a slow move's timeout soon.
        if self.ready.is_empty() {
            self.clock.sleep_ns(1_000_000_000);
            return Err(io::ErrorKind::TimedOut.into());
        }
        self.clock.sleep_ns(3_000_000);
        let n = buf.len().min(self.chunk).min(self.ready.len());
        for (slot, b) in buf.iter_mut().zip(self.ready.drain(..n)) {
            *slot = b;
        }
        Ok(n)
    }
}

impl Write for ScriptPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.written.extend_from_slice(buf);
        let mut i = 0;
        while i < buf.len() {
            let (cmd_len, reply_len) = match buf[i] {
                b'c' => (2, 13),
                b's' => (2, STATUS_REPLY_LEN),
                b'm' => (14, 1),
                b'V' => (4, 1),
                0x03 => (1, 2),
                b'r' => (2, 0),
                _ => (2, 1),
            };
            let n = reply_len.min(self.script.len());
            self.ready.extend(self.script.drain(..n));
            i += cmd_len;
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The move targets (microsteps) in a stream the driver wrote.
pub fn moves_in(written: &[u8]) -> Vec<[i32; 3]> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < written.len() {
        let len = match written[i] {
            b'm' => 14,
            b'V' => 4,
            0x03 => 1,
            _ => 2,
        };
        if written[i] == b'm' {
            if let Some(b) = written.get(i + 1..i + 13) {
                let w = |k: usize| i32::from_le_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]);
                out.push([w(0), w(4), w(8)]);
            }
        }
        i += len;
    }
    out
}

/// Runs a driver against a controller whose every reply is fuzz bytes.
///
/// Byte 0 picks the read chunk size, byte 1 the targets; the rest is what
/// the "controller" says, a reply's length at a time, whatever it is asked.
/// Returns how many moves were sent. Invariants: no panic; every
/// `m` the driver writes lies inside the envelope in the STEP_DIV it last
/// adopted; a move is sent at most once per call (never repeated after a
/// fault); a refused target (outside the envelope) sends no `m`.
pub fn driver(data: &[u8]) -> Result<usize, String> {
    let [chunk, seed, replies @ ..] = data else {
        return Ok(0);
    };
    let clock = SimClock::new();
    let port = ScriptPort {
        script: replies.iter().copied().collect(),
        ready: VecDeque::new(),
        chunk: usize::from(chunk % 16) + 1,
        clock: clock.clone(),
        written: Vec::new(),
    };
    let env = [(-1_000.0, 1_000.0), (-500.0, 2_000.0), (0.0, 300.0)];
    let cfg = Config {
        envelope_um: env,
        // Short waits keep a run quick; the logic is the same.
        open_settle_ns: 0,
        reply_timeout_ns: 20_000_000,
        drain_quiet_ns: 6_000_000,
        drain_max_ns: 50_000_000,
        move_margin_ns: 20_000_000,
        ..Config::default()
    };
    let mut d = Driver::new_unopened(port, clock, cfg);
    let _ = d.status();
    let _ = d.set_absolute();
    let mut s = u32::from(*seed);
    for call in 0..4 {
        s = s.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        // Mostly inside the envelope, sometimes just outside it.
        let pick =
            |shift: u32, mid: f64, span: f64| mid + (f64::from((s >> shift) & 0xFF) / 255.0 - 0.5) * span;
        let target = [
            pick(0, 0.0, 2_200.0),
            pick(8, 750.0, 2_700.0),
            pick(16, 150.0, 360.0),
        ];
        let before = moves_in(&d.port_ref().written).len();
        let inside = d.check_envelope(target).is_ok();
        let r = d.move_to_um(target);
        let moves = moves_in(&d.port_ref().written);
        let sent = &moves[before..];
        if sent.len() > 1 {
            return Err(format!("call {call}: {} moves sent for one call", sent.len()));
        }
        if !inside && !sent.is_empty() {
            return Err(format!("call {call}: {target:?} is outside but a move was sent"));
        }
        if let Err(e) = &r {
            if !inside && e.kind() != ErrorKind::OutOfEnvelope {
                return Err(format!("call {call}: outside target gave {e}"));
            }
        }
        // The STEP_DIV the move was computed with (no status is read after `m`).
        let div = f64::from(d.scale().step_div());
        for m in sent {
            let ok = (0..3).all(|i| {
                let um = f64::from(m[i]) / div;
                um >= env[i].0 && um <= env[i].1
            });
            if !ok {
                return Err(format!(
                    "call {call}: move {m:?} at STEP_DIV {div} leaves {env:?}"
                ));
            }
        }
        if let Err(e) = d.position_um() {
            if e.kind() == ErrorKind::Disconnected {
                break;
            }
        }
    }
    Ok(moves_in(&d.port_ref().written).len())
}
