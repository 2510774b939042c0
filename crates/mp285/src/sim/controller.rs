//! The simulated MP-285: the controller's end of the wire protocol as a
//! sans-IO state machine.
//!
//! Bytes go in with [`Controller::handle_bytes`]`(now, ..)`, reply bytes come
//! out of [`Controller::poll_transmit`]`(now, ..)` once their time on the wire
//! has come (9600 baud by default, about 1 ms per byte), and
//! [`Controller::poll_timeout`] says when something next happens (a byte is
//! due, a move ends). It reads no clock and does no I/O.
//!
//! Behaviour: commands are executed one at a time; bytes that arrive while a
//! move is running wait until it ends, except 0x03, which stops the move at
//! once and is answered `8` CR (an idle 0x03 is ignored). Unknown commands and
//! commands whose terminator is not CR are answered `4` CR, after skipping to
//! the next CR. Moves travel in a straight line at XSPEED um/s (bits 0-14),
//! ramping up and down at [`SimConfig::accel_um_s2`] when it is set, and
//! stop at the travel limits.

use std::collections::VecDeque;

use crate::codec::{encode_position_reply, CR, INTERRUPT};
use crate::sim::fault::{Fault, FaultKind};
use crate::sim::ramp::Ramp;
use crate::status::Status;

/// Keep at most this many received bytes / commands for inspection.
const LOG_CAP: usize = 1 << 16;
/// Keep at most this many ended moves for [`Controller::drain_moves`]; older
/// ones are dropped (and counted) when nobody drains them.
const MOVE_LOG_CAP: usize = 1 << 12;

/// Settings of the simulated controller.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The status block at power-up (STEP_DIV, XSPEED, VERSION).
    pub status: Status,
    /// Position at power-up, microsteps.
    pub start_steps: [i32; 3],
    /// Travel limit per axis, +/- microsteps (12.5 mm at 25 usteps/um).
    pub limit_steps: i32,
    /// Time on the wire per byte (10 bits at 9600 baud).
    pub byte_ns: u64,
    /// Time from a command's CR to the first byte of its reply.
    pub latency_ns: u64,
    /// Faults armed from power-up.
    pub faults: Vec<Fault>,
    /// Acceleration and deceleration of every move, um/s^2 (`None`: moves
    /// start and stop at full speed).
    pub accel_um_s2: Option<f64>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            status: Status::typical(),
            start_steps: [0; 3],
            limit_steps: 312_500,
            byte_ns: 1_041_667,
            latency_ns: 1_000_000,
            faults: Vec::new(),
            accel_um_s2: None,
        }
    }
}

/// A move: from, to (microsteps), its start and end times (ns) and speed profile.
#[derive(Debug, Clone)]
pub struct Motion {
    /// Where it started, microsteps.
    pub from: [i32; 3],
    /// Where it ends, microsteps.
    pub to: [i32; 3],
    /// When it started, ns.
    pub start: u64,
    /// When it ends (or ended), ns.
    pub end: u64,
    ramp: Ramp,
    /// Straight-line length, um.
    dist_um: f64,
    /// Stalls or disconnects at this time (halfway) instead of finishing.
    fault_at: Option<(u64, FaultKind)>,
    /// A fault for the CR sent when the move ends.
    reply_fault: Option<FaultKind>,
}

/// A move that has ended (arrived, was interrupted, stalled and was
/// stopped, or died with the link): the path it took and when it stopped.
#[derive(Debug, Clone)]
pub struct EndedMove {
    /// The move as it was commanded.
    pub motion: Motion,
    /// When it stopped, ns (its end, or the interrupt or disconnect).
    pub stopped: u64,
}

impl EndedMove {
    /// Where the move was at `t`, microsteps (its stop point after it stopped).
    pub fn at(&self, t: u64) -> [i32; 3] {
        self.motion.at(t.min(self.stopped))
    }

    /// Where it came to rest, microsteps.
    pub fn rest(&self) -> [i32; 3] {
        self.at(self.stopped)
    }
}

impl Motion {
    /// Where the move is at `t`, microsteps.
    pub fn at(&self, t: u64) -> [i32; 3] {
        let stop = self.fault_at.map(|(ft, _)| ft).unwrap_or(self.end);
        let t = t.min(stop).max(self.start);
        if self.end <= self.start {
            return self.to;
        }
        let frac = self.ramp.fraction(self.dist_um, (t - self.start) as f64 * 1e-9);
        // ok: the result lies between two i32 values, so the cast is exact.
        std::array::from_fn(|i| {
            let (a, b) = (f64::from(self.from[i]), f64::from(self.to[i]));
            (a + (b - a) * frac).round() as i32
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Armed {
    kind: FaultKind,
    /// Fires on this command (or move) count.
    at: u64,
}

/// The simulated controller.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: SimConfig,
    status: Status,
    pos: [i32; 3],
    motion: Option<Motion>,
    stalled: bool,
    rx: Vec<u8>,
    skip_to_cr: bool,
    tx: VecDeque<(u64, u8)>,
    tx_free_at: u64,
    commands_seen: u64,
    moves_seen: u64,
    armed: Vec<Armed>,
    raw_log: Vec<u8>,
    command_log: Vec<u8>,
    disconnected: bool,
    ended: VecDeque<EndedMove>,
    ended_dropped: u64,
}

impl Controller {
    /// A controller at power-up.
    pub fn new(cfg: SimConfig) -> Controller {
        let mut c = Controller {
            status: cfg.status,
            pos: cfg.start_steps,
            motion: None,
            stalled: false,
            rx: Vec::new(),
            skip_to_cr: false,
            tx: VecDeque::new(),
            tx_free_at: 0,
            commands_seen: 0,
            moves_seen: 0,
            armed: Vec::new(),
            raw_log: Vec::new(),
            command_log: Vec::new(),
            disconnected: false,
            ended: VecDeque::new(),
            ended_dropped: 0,
            cfg,
        };
        for f in c.cfg.faults.clone() {
            c.arm(f);
        }
        c
    }

    // ---- getters ----

    /// Position in microsteps at `now` (interpolated during a move).
    pub fn position_at(&self, now: u64) -> [i32; 3] {
        match &self.motion {
            Some(m) => m.at(now),
            None => self.pos,
        }
    }
    /// The move under way, if any.
    pub fn motion(&self) -> Option<&Motion> {
        self.motion.as_ref()
    }
    /// True while a move is running (or stalled).
    pub fn is_moving(&self) -> bool {
        self.motion.is_some()
    }
    /// True once a disconnect fault has fired: the link is dead.
    pub fn is_disconnected(&self) -> bool {
        self.disconnected
    }
    /// The current status block.
    pub fn status(&self) -> Status {
        self.status
    }
    /// Every byte received (the most recent 64 KiB).
    pub fn raw_received(&self) -> &[u8] {
        &self.raw_log
    }
    /// The letters of the commands parsed so far (0x03 for interrupts), most recent 64 Ki.
    pub fn commands(&self) -> &[u8] {
        &self.command_log
    }
    /// Faults armed and not yet fired.
    pub fn pending_faults(&self) -> usize {
        self.armed.len()
    }
    /// Moves the ended-move record dropped because it was full and nobody drained it.
    pub fn moves_dropped(&self) -> u64 {
        self.ended_dropped
    }

    /// Moves every move that has ended by `now`, oldest first, into `out`.
    pub fn drain_moves(&mut self, now: u64, out: &mut Vec<EndedMove>) {
        self.advance(now);
        out.extend(self.ended.drain(..));
    }

    // ---- commands ----

    /// Arms a fault for the `nth` matching command from now.
    pub fn arm(&mut self, f: Fault) {
        let base = if f.kind.is_move_fault() {
            self.moves_seen
        } else {
            self.commands_seen
        };
        self.armed.push(Armed {
            kind: f.kind,
            at: base + u64::from(f.nth.max(1)),
        });
    }

    /// Cuts the link at once (as a pulled cable).
    pub fn disconnect(&mut self, now: u64) {
        self.advance(now);
        if let Some(m) = self.motion.take() {
            self.pos = m.at(now);
            self.record_end(m, now);
        }
        self.disconnected = true;
        self.tx.clear();
    }

    // ---- handlers ----

    /// Takes bytes received at `now`.
    pub fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        self.advance(now);
        if self.disconnected {
            return;
        }
        for &b in bytes {
            if self.raw_log.len() >= LOG_CAP {
                self.raw_log.drain(..LOG_CAP / 2);
            }
            self.raw_log.push(b);
            if self.motion.is_some() && b == INTERRUPT {
                self.interrupt(now);
            } else {
                self.rx.push(b);
            }
        }
        self.parse(now);
    }

    /// Lets time pass to `now`: ends moves, fires mid-move faults.
    pub fn handle_timeout(&mut self, now: u64) {
        self.advance(now);
    }

    // ---- polls ----

    /// When something next happens, if anything is scheduled.
    pub fn poll_timeout(&self) -> Option<u64> {
        if self.disconnected {
            return None;
        }
        let tx = self.tx.front().map(|&(t, _)| t);
        let mv = self.motion.as_ref().and_then(|m| match m.fault_at {
            Some((t, _)) if !self.stalled => Some(t),
            Some(_) => None,
            None => Some(m.end),
        });
        match (tx, mv) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Appends the reply bytes due by `now` to `out`; returns how many.
    pub fn poll_transmit(&mut self, now: u64, out: &mut Vec<u8>) -> usize {
        self.advance(now);
        let mut n = 0;
        while let Some(&(t, b)) = self.tx.front() {
            if t > now {
                break;
            }
            self.tx.pop_front();
            out.push(b);
            n += 1;
        }
        n
    }

    // ---- internals ----

    fn advance(&mut self, now: u64) {
        loop {
            if self.disconnected {
                return;
            }
            let Some(m) = self.motion.clone() else { return };
            if let Some((t, kind)) = m.fault_at {
                if self.stalled || now < t {
                    return;
                }
                match kind {
                    FaultKind::Disconnect => {
                        self.pos = m.at(t);
                        self.motion = None;
                        self.record_end(m, t);
                        self.disconnected = true;
                        self.tx.clear();
                        return;
                    }
                    _ => {
                        self.stalled = true;
                        return;
                    }
                }
            }
            if now < m.end {
                return;
            }
            self.pos = m.to;
            self.motion = None;
            let (end, reply_fault) = (m.end, m.reply_fault);
            self.record_end(m, end);
            self.reply(end, vec![CR], reply_fault);
            // Commands that arrived during the move are taken up when it ends.
            self.parse(end);
        }
    }

    fn record_end(&mut self, motion: Motion, stopped: u64) {
        if self.ended.len() >= MOVE_LOG_CAP {
            self.ended.pop_front();
            self.ended_dropped += 1;
        }
        self.ended.push_back(EndedMove { motion, stopped });
    }

    fn interrupt(&mut self, now: u64) {
        if let Some(m) = self.motion.take() {
            self.pos = m.at(now);
            self.record_end(m, now);
        }
        self.stalled = false;
        self.log_command(INTERRUPT);
        self.reply(now, vec![b'8', CR], None);
    }

    fn log_command(&mut self, c: u8) {
        if self.command_log.len() >= LOG_CAP {
            self.command_log.drain(..LOG_CAP / 2);
        }
        self.command_log.push(c);
    }

    fn parse(&mut self, now: u64) {
        while self.motion.is_none() && !self.disconnected && !self.rx.is_empty() {
            if self.skip_to_cr {
                match self.rx.iter().position(|&b| b == CR) {
                    Some(i) => {
                        self.rx.drain(..=i);
                        self.skip_to_cr = false;
                        self.bad_command(now);
                    }
                    None => {
                        self.rx.clear();
                        return;
                    }
                }
                continue;
            }
            let first = self.rx[0];
            let len = match first {
                INTERRUPT => {
                    // An interrupt with nothing moving: nothing to stop.
                    self.rx.remove(0);
                    continue;
                }
                b'c' | b's' | b'o' | b'n' | b'a' | b'b' | b'r' => 2,
                b'm' => 14,
                b'V' => 4,
                _ => {
                    self.skip_to_cr = true;
                    continue;
                }
            };
            if self.rx.len() < len {
                return;
            }
            if self.rx[len - 1] != CR {
                self.skip_to_cr = true;
                continue;
            }
            let cmd: Vec<u8> = self.rx.drain(..len).collect();
            self.execute(now, &cmd);
        }
    }

    fn bad_command(&mut self, now: u64) {
        self.commands_seen += 1;
        self.log_command(b'?');
        let fault = self.take_fault(false);
        self.reply(now, vec![b'4', CR], fault);
    }

    fn take_fault(&mut self, is_move: bool) -> Option<FaultKind> {
        let n_cmd = self.commands_seen;
        let n_move = self.moves_seen;
        let i = self.armed.iter().position(|a| {
            if a.kind.is_move_fault() {
                is_move && a.at == n_move
            } else {
                a.at == n_cmd
            }
        })?;
        Some(self.armed.remove(i).kind)
    }

    fn execute(&mut self, now: u64, cmd: &[u8]) {
        let letter = cmd[0];
        self.commands_seen += 1;
        let is_move = letter == b'm';
        if is_move {
            self.moves_seen += 1;
        }
        self.log_command(letter);
        // A move can carry a reply fault and a move fault at once; take both.
        let reply_fault = self.take_fault(false);
        let move_fault = if is_move { self.take_fault(true) } else { None };
        if let Some(FaultKind::ErrorCode { code }) = reply_fault {
            self.reply(now, vec![code, CR], None);
            return;
        }
        let done = vec![CR];
        match letter {
            b'c' => {
                let mut r = Vec::with_capacity(13);
                encode_position_reply(self.pos, &mut r);
                self.reply(now, r, reply_fault);
            }
            b's' => {
                let mut r = self.status.to_bytes().to_vec();
                r.push(CR);
                self.reply(now, r, reply_fault);
            }
            b'o' => {
                self.pos = [0; 3];
                self.reply(now, done, reply_fault);
            }
            b'n' => self.reply(now, done, reply_fault),
            b'a' => {
                self.status.flags &= !Status::FLAG_RELATIVE;
                self.reply(now, done, reply_fault);
            }
            b'b' => {
                self.status.flags |= Status::FLAG_RELATIVE;
                self.reply(now, done, reply_fault);
            }
            b'r' => {
                // Soft reset: back to absolute mode, no reply.
                self.status.flags &= !Status::FLAG_RELATIVE;
            }
            b'V' => {
                self.status.xspeed = u16::from_le_bytes([cmd[1], cmd[2]]);
                self.reply(now, done, reply_fault);
            }
            b'm' => self.start_move(now, cmd, reply_fault, move_fault),
            _ => self.reply(now, vec![b'4', CR], reply_fault),
        }
    }

    fn start_move(
        &mut self,
        now: u64,
        cmd: &[u8],
        reply_fault: Option<FaultKind>,
        move_fault: Option<FaultKind>,
    ) {
        let mut arg = [0i32; 3];
        for (i, v) in arg.iter_mut().enumerate() {
            let o = 1 + 4 * i;
            *v = i32::from_le_bytes([cmd[o], cmd[o + 1], cmd[o + 2], cmd[o + 3]]);
        }
        let lim = i64::from(self.cfg.limit_steps.abs());
        let relative = self.status.is_relative();
        let mut to = [0i32; 3];
        for i in 0..3 {
            let t = if relative {
                i64::from(self.pos[i]) + i64::from(arg[i])
            } else {
                i64::from(arg[i])
            };
            to[i] = t.clamp(-lim, lim) as i32; // ok: clamped into i32 range
        }
        let step_div = f64::from(self.status.step_div.max(1));
        let dist_um = (0..3)
            .map(|i| (f64::from(to[i]) - f64::from(self.pos[i])) / step_div)
            .map(|d| d * d)
            .sum::<f64>()
            .sqrt();
        let v = f64::from((self.status.xspeed & 0x7FFF).max(1));
        let ramp = Ramp::new(v, self.cfg.accel_um_s2);
        let dur = ramp.duration_ns(dist_um);
        let fault_at = move_fault.map(|k| (now + dur / 2, k));
        self.stalled = false;
        self.motion = Some(Motion {
            from: self.pos,
            to,
            start: now,
            end: now + dur,
            ramp,
            dist_um,
            fault_at,
            reply_fault,
        });
        self.advance(now);
    }

    /// Schedules reply bytes after `now`, applying a reply fault.
    fn reply(&mut self, now: u64, mut bytes: Vec<u8>, fault: Option<FaultKind>) {
        let mut start = now + self.cfg.latency_ns;
        match fault {
            Some(FaultKind::DropReply) => return,
            Some(FaultKind::DropByte) => {
                let mid = bytes.len() / 2;
                bytes.remove(mid);
            }
            Some(FaultKind::DelayReply { ns }) => start += ns,
            Some(FaultKind::Garbage) => {
                let mut g = vec![0xFF, 0x7E, 0x00];
                g.extend_from_slice(&bytes);
                bytes = g;
            }
            _ => {}
        }
        let mut t = start.max(self.tx_free_at);
        for b in bytes {
            t += self.cfg.byte_ns;
            self.tx.push_back((t, b));
        }
        self.tx_free_at = t;
    }
}

#[cfg(test)]
#[path = "controller_tests.rs"]
mod tests;
