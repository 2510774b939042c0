//! The blocking driver: one controller over any `Read + Write` port, time
//! through a [`clock::Clock`].
//!
//! Safety rules it enforces, in this order, on every move:
//! 1. the target is checked against the per-axis envelope before any byte is
//!    sent ([`Error::OutOfEnvelope`]), and so is the whole microstep actually
//!    commanded (rounding never carries it outside);
//! 2. the microsteps are computed with the controller's own STEP_DIV and sent
//!    in absolute mode: a driver that has not read the status block or set
//!    absolute mode yet does so first, so `m` never means something else;
//! 3. a latched e-stop refuses the move ([`Error::Interrupted`]);
//! 4. the move's timeout comes from the distance and velocity plus a margin;
//! 5. a timeout, a garbled reply or a controller error is never answered by
//!    sending the move again: the driver sends an interrupt, drains the line,
//!    reads the position and reports target and position found.
//!
//! Only read-only commands (`c`, `s`, `n`) are retried.
//!
//! The port's own read timeout is the driver's polling slice: keep it short
//! (10 ms on a serial port) because the e-stop flag is checked between reads.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use clock::Clock;

use crate::codec::{Command, DecodeError, Decoder, Reply};
use crate::error::{is_disconnect, Error, Exchange, Resync, Um};
use crate::status::Status;
use crate::units::{Scale, Velocity};

/// Positions further out than this are garbage, whatever STEP_DIV says.
const PLAUSIBLE_UM: f64 = 50_000.0;

/// Settings of a [`Driver`].
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Allowed travel per axis, (min, max) um in controller coordinates.
    pub envelope_um: [(f64, f64); 3],
    /// Minimum time between the end of one exchange and the next command.
    pub command_gap_ns: u64,
    /// Wait after opening the port before the first byte.
    pub open_settle_ns: u64,
    /// Timeout for replies to commands other than moves.
    pub reply_timeout_ns: u64,
    /// Factor applied to distance / velocity for a move's timeout.
    pub move_slack: f64,
    /// Added to every move's timeout.
    pub move_margin_ns: u64,
    /// Extra attempts for read-only commands.
    pub read_retries: u32,
    /// Read the position after each move and compare it with the target.
    pub verify_moves: bool,
    /// Largest accepted difference between target and position after a move, um.
    pub position_tolerance_um: f64,
    /// How long a position read from the controller stands for the current
    /// one while nothing has moved the pipette ([`Driver::recent_position_um`]).
    pub position_fresh_ns: u64,
    /// The line counts as drained after this much silence.
    pub drain_quiet_ns: u64,
    /// Draining gives up (protocol error) after this long.
    pub drain_max_ns: u64,
    /// Wire records kept until [`Driver::drain_wire`]; older ones are dropped.
    pub wire_capacity: usize,
}

impl Config {
    /// Checks `target` against the envelope; sends nothing, so callers can
    /// refuse a target before they even open the port.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for an envelope that is not finite or has
    /// min > max on some axis; [`Error::OutOfEnvelope`] for a target outside
    /// it or not a number.
    pub fn check_envelope(&self, target: [f64; 3]) -> Result<(), Error> {
        for (axis, (&t, &(lo, hi))) in target.iter().zip(self.envelope_um.iter()).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(Error::InvalidArgument {
                    what: "travel envelope (um)",
                    value: format!(
                        "axis {} is {}..{}",
                        ["x", "y", "z"][axis],
                        numfmt::Num(lo),
                        numfmt::Num(hi)
                    ),
                });
            }
            if !(t.is_finite() && t >= lo && t <= hi) {
                return Err(Error::OutOfEnvelope {
                    target_um: target,
                    axis,
                    envelope_um: self.envelope_um,
                });
            }
        }
        Ok(())
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            envelope_um: [(-12_500.0, 12_500.0); 3],
            command_gap_ns: 2_000_000,
            open_settle_ns: 200_000_000,
            reply_timeout_ns: 500_000_000,
            move_slack: 1.5,
            move_margin_ns: 1_000_000_000,
            read_retries: 2,
            verify_moves: true,
            position_tolerance_um: 1.0,
            position_fresh_ns: 1_000_000_000,
            drain_quiet_ns: 30_000_000,
            drain_max_ns: 1_000_000_000,
            wire_capacity: 4096,
        }
    }
}

/// One command or reply on the wire, for the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireEvent {
    /// When, from the driver's clock.
    pub t_ns: u64,
    /// Sent by the driver (true) or received (false).
    pub sent: bool,
    /// The raw bytes.
    pub bytes: Vec<u8>,
    /// A human reading of them.
    pub note: String,
}

/// An e-stop that interrupts a move from any thread.
///
/// Triggering it while a move is in flight makes the driver send 0x03 within
/// one read slice; triggering it while idle latches it, and the next move is
/// refused. Either way the move call returns [`Error::Interrupted`] once.
#[derive(Debug, Clone, Default)]
pub struct Interrupt(Arc<AtomicBool>);

impl Interrupt {
    /// Requests the stop.
    pub fn trigger(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// True while a stop is pending.
    pub fn is_triggered(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    fn take(&self) -> bool {
        self.0.swap(false, Ordering::SeqCst)
    }
}

/// How waiting for a reply ended.
enum Wait {
    Reply(Reply),
    Garbled(DecodeError),
    TimedOut { waited_ns: u64 },
    Stopped,
    Port(io::Error),
}

/// A driver for one MP-285 on port `T`, waiting through clock `C`.
#[derive(Debug)]
pub struct Driver<T, C> {
    port: T,
    clock: C,
    cfg: Config,
    scale: Scale,
    status: Option<Status>,
    velocity: Option<Velocity>,
    last_position: Option<[i32; 3]>,
    /// The position last read from the controller and the clock's time
    /// then, while no move or stop has been sent since.
    position_read: Option<(u64, [i32; 3])>,
    /// Absolute mode confirmed by the controller (`a` answered).
    absolute: bool,
    stop: Interrupt,
    decoder: Decoder,
    last_io_ns: Option<u64>,
    received: Vec<u8>,
    /// Commands whose reply never came: a late reply may still be on its way.
    unanswered: u32,
    wire: VecDeque<WireEvent>,
    /// The move sent by [`Driver::start_move_um`] and not yet reported done.
    pending: Option<PendingMove>,
}

/// A move on its way: what was sent, when, and how long it may take.
#[derive(Debug, Clone, Copy)]
struct PendingMove {
    cmd: Command,
    target: [f64; 3],
    sent_ns: u64,
    timeout_ns: u64,
}

impl<T: Read + Write, C: Clock> Driver<T, C> {
    /// Opens the controller: waits, drains the line, reads the status block
    /// (STEP_DIV, velocity) and sets absolute mode.
    pub fn open(port: T, clock: C, cfg: Config) -> Result<Self, Error> {
        let mut d = Driver::new_unopened(port, clock, cfg);
        d.clock.sleep_ns(d.cfg.open_settle_ns);
        d.drain(Command::Status)?;
        d.status()?;
        d.set_absolute()?;
        Ok(d)
    }

    /// A driver that has sent nothing yet (STEP_DIV 25 until [`Driver::status`]).
    pub fn new_unopened(port: T, clock: C, cfg: Config) -> Self {
        Driver {
            port,
            clock,
            cfg,
            scale: Scale::default(),
            status: None,
            velocity: None,
            last_position: None,
            position_read: None,
            absolute: false,
            stop: Interrupt::default(),
            decoder: Decoder::new(),
            last_io_ns: None,
            received: Vec::new(),
            unanswered: 0,
            wire: VecDeque::new(),
            pending: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    /// The travel envelope, (min, max) um per axis.
    pub fn envelope_um(&self) -> [(f64, f64); 3] {
        self.cfg.envelope_um
    }
    /// The um/microstep scale in use.
    pub fn scale(&self) -> Scale {
        self.scale
    }
    /// The last status block read.
    pub fn last_status(&self) -> Option<&Status> {
        self.status.as_ref()
    }
    /// The velocity the controller holds, as last set or read.
    pub fn velocity(&self) -> Option<Velocity> {
        self.velocity
    }
    /// A handle that stops moves from another thread.
    pub fn interrupt_handle(&self) -> Interrupt {
        self.stop.clone()
    }
    /// The clock the driver waits on.
    pub fn clock(&self) -> &C {
        &self.clock
    }
    /// The port, for the fuzz harness to look at what was written.
    pub(crate) fn port_ref(&self) -> &T {
        &self.port
    }
    /// Gives back the port and the clock.
    pub fn into_parts(self) -> (T, C) {
        (self.port, self.clock)
    }

    /// Moves the wire records since the last call into `out`.
    pub fn drain_wire(&mut self, out: &mut Vec<WireEvent>) {
        out.extend(self.wire.drain(..));
    }

    /// The position in microsteps (retried on failure).
    pub fn position_steps(&mut self) -> Result<[i32; 3], Error> {
        match self.exchange(Command::GetPosition, None)? {
            Reply::Position(p) => Ok(p),
            other => Err(self.unexpected(Command::GetPosition, &other)),
        }
    }

    /// The position in um.
    pub fn position_um(&mut self) -> Result<[f64; 3], Error> {
        let p = self.position_steps()?;
        Ok(self.scale.to_um3(p))
    }

    /// The position (um) the controller reported at most
    /// [`Config::position_fresh_ns`] ago, when no move or stop has been
    /// sent since (a move verified on arrival leaves its reading here);
    /// `None` otherwise. Sends nothing: a caller that needs the position
    /// now and gets `None` asks with [`Driver::position_um`].
    pub fn recent_position_um(&self) -> Option<[f64; 3]> {
        let (t, p) = self.position_read?;
        if self.pending.is_some() || self.clock.now_ns().saturating_sub(t) > self.cfg.position_fresh_ns {
            return None;
        }
        Some(self.scale.to_um3(p))
    }

    /// Reads the status block and adopts its STEP_DIV and velocity.
    pub fn status(&mut self) -> Result<Status, Error> {
        let st = match self.exchange(Command::Status, None)? {
            Reply::Status(s) => s,
            other => return Err(self.unexpected(Command::Status, &other)),
        };
        let Some(scale) = Scale::new(st.step_div) else {
            return Err(Error::Protocol {
                exchange: self.exchange_record(Command::Status),
                reason: "status block has STEP_DIV 0".into(),
                resync: Box::default(),
            });
        };
        self.scale = scale;
        self.velocity = Some(Velocity::from_word(st.xspeed));
        self.status = Some(st);
        Ok(st)
    }

    /// Sets absolute mode (`a`); the driver only ever moves in absolute mode.
    pub fn set_absolute(&mut self) -> Result<(), Error> {
        self.absolute = false;
        self.exchange(Command::Absolute, None)?;
        self.absolute = true;
        Ok(())
    }

    /// Refreshes the front-panel display (`n`).
    pub fn refresh_display(&mut self) -> Result<(), Error> {
        self.exchange(Command::Refresh, None).map(|_| ())
    }

    /// Sets the velocity and checks it by reading XSPEED back.
    pub fn set_velocity(&mut self, v: Velocity) -> Result<(), Error> {
        let cmd = Command::SetVelocity(v.word());
        self.exchange(cmd, None)?;
        self.velocity = Some(v);
        let st = self.status()?;
        if st.xspeed != v.word() {
            return Err(Error::Protocol {
                exchange: self.exchange_record(Command::Status),
                reason: format!(
                    "XSPEED reads back 0x{:04x} after setting 0x{:04x}",
                    st.xspeed,
                    v.word()
                ),
                resync: Box::default(),
            });
        }
        Ok(())
    }

    /// Sets the velocity in um/s: fine resolution up to its maximum, coarse above.
    pub fn set_velocity_um_s(&mut self, v: f64) -> Result<(), Error> {
        let vel = Velocity::from_um_s(v).ok_or_else(|| Error::InvalidArgument {
            what: "velocity (um/s)",
            value: numfmt::Num(v).to_string(),
        })?;
        self.set_velocity(vel)
    }

    /// Checks `target` against the envelope without sending anything
    /// (see [`Config::check_envelope`]).
    pub fn check_envelope(&self, target: [f64; 3]) -> Result<(), Error> {
        self.cfg.check_envelope(target)
    }

    /// The microsteps to command for `target`, each inside the envelope.
    fn target_steps(&self, target: [f64; 3]) -> Result<[i32; 3], Error> {
        let mut steps = [0i32; 3];
        for (axis, s) in steps.iter_mut().enumerate() {
            let (lo, hi) = self.cfg.envelope_um[axis];
            *s = self
                .scale
                .to_steps_within(target[axis], lo, hi)
                .ok_or(Error::OutOfEnvelope {
                    target_um: target,
                    axis,
                    envelope_um: self.cfg.envelope_um,
                })?;
        }
        Ok(steps)
    }

    /// Moves to `target` um (absolute) and returns when the controller reports it done.
    pub fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), Error> {
        self.start_move_um(target)?;
        self.finish_move()
    }

    /// True while a move started by [`Driver::start_move_um`] has not been finished.
    pub fn is_moving(&self) -> bool {
        self.pending.is_some()
    }

    /// Sends a move to `target` um (absolute) and returns at once, so the
    /// host can work other devices while the pipette moves; the controller
    /// answers nothing else until the move is done, so
    /// [`Driver::finish_move`] (or any other command, which finishes it
    /// first) waits for its CR. A move started while another is on its way
    /// starts after that one is done. The envelope is checked first, as
    /// for every move.
    pub fn start_move_um(&mut self, target: [f64; 3]) -> Result<(), Error> {
        self.finish_move()?;
        self.check_envelope(target)?;
        // Microsteps mean micrometres only with the controller's STEP_DIV, and
        // an absolute position only in absolute mode: make sure of both first.
        if self.status.is_none() {
            self.status()?;
        }
        if !self.absolute {
            self.set_absolute()?;
        }
        let steps = self.target_steps(target)?;
        let from = match self.last_position {
            Some(p) => p,
            None => self.position_steps()?,
        };
        let timeout = self.move_timeout_ns(from, steps);
        // Checked as late as possible: a stop that came during the position read still counts.
        if self.stop.take() {
            let found_um = self.query_position_quietly();
            return Err(Error::Interrupted {
                resync: Box::new(Resync {
                    target_um: Some(target),
                    interrupt_sent: false,
                    position_read: true,
                    found_um,
                }),
            });
        }
        let cmd = Command::Move(steps);
        self.last_position = None;
        self.position_read = None;
        self.send(cmd)?;
        self.pending = Some(PendingMove {
            cmd,
            target,
            sent_ns: self.clock.now_ns(),
            timeout_ns: timeout,
        });
        Ok(())
    }

    /// Waits for the move started last to be reported done (at once when
    /// none is on its way). Its timeout runs from when it was sent.
    pub fn finish_move(&mut self) -> Result<(), Error> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        let (cmd, target) = (p.cmd, p.target);
        let Command::Move(steps) = cmd else {
            return Ok(());
        };
        // Time spent on other devices counts; a CR that came meanwhile is
        // still read (within one reply timeout).
        let spent = self.clock.now_ns().saturating_sub(p.sent_ns);
        let left = p.timeout_ns.saturating_sub(spent).max(self.cfg.reply_timeout_ns);
        let wait = self.wait_reply(cmd, left, true);
        match wait {
            Wait::Reply(Reply::Done) => {
                self.log_received(cmd, "move done");
                self.settle(cmd)?;
                if self.cfg.verify_moves {
                    let p = self.position_steps()?;
                    let found = self.scale.to_um3(p);
                    let off = (0..3).map(|i| (found[i] - target[i]).abs()).fold(0.0, f64::max);
                    if off > self.cfg.position_tolerance_um {
                        return Err(Error::Protocol {
                            exchange: self.exchange_record(cmd),
                            reason: format!("move reported done but the position is {off:.2} um off target"),
                            resync: Box::new(Resync {
                                target_um: Some(target),
                                interrupt_sent: false,
                                position_read: true,
                                found_um: Some(found),
                            }),
                        });
                    }
                } else {
                    self.last_position = Some(steps);
                }
                Ok(())
            }
            Wait::Reply(Reply::Error(code)) => {
                self.log_received(cmd, &format!("error {code}"));
                let exchange = self.exchange_record(cmd);
                let resync = self.resync(target);
                Err(Error::Controller {
                    code,
                    exchange,
                    resync,
                })
            }
            Wait::Reply(other) => {
                self.log_received(cmd, "unexpected reply");
                let exchange = self.exchange_record(cmd);
                let resync = self.resync(target);
                Err(Error::Protocol {
                    exchange,
                    reason: format!("unexpected reply {other:?}"),
                    resync,
                })
            }
            Wait::Garbled(e) => {
                self.log_received(cmd, &format!("garbled: {}", e.reason));
                let exchange = self.exchange_record(cmd);
                let resync = self.resync(target);
                Err(Error::from_decode(e, exchange, resync))
            }
            Wait::TimedOut { waited_ns } => {
                self.log_received(cmd, "timeout");
                self.unanswered += 1;
                let exchange = self.exchange_record(cmd);
                let resync = self.resync(target);
                Err(Error::Timeout {
                    exchange,
                    waited_ms: waited_ns / 1_000_000,
                    resync,
                })
            }
            Wait::Stopped => {
                self.log_received(cmd, "e-stop requested");
                self.stop.take();
                let resync = self.estop(target);
                Err(Error::Interrupted { resync })
            }
            Wait::Port(e) => Err(self.port_error(cmd, Some(target), e)),
        }
    }

    /// Timeout for a move: path length (sum over axes, an upper bound whether
    /// the axes move together or in turn) over velocity, times the slack, plus the margin.
    fn move_timeout_ns(&self, from: [i32; 3], to: [i32; 3]) -> u64 {
        let path_um: f64 = (0..3)
            .map(|i| self.scale.to_um(to[i]) - self.scale.to_um(from[i]))
            .map(f64::abs)
            .sum();
        let v = self.velocity.map(|v| v.um_s()).unwrap_or(1).max(1);
        let secs = path_um / f64::from(v) * self.cfg.move_slack;
        let ns = (secs * 1e9).min(1e15) as u64; // ok: finite, non-negative, capped
        ns.saturating_add(self.cfg.move_margin_ns)
    }

    /// Sends `cmd` and waits for its reply, retrying read-only commands.
    fn exchange(&mut self, cmd: Command, target: Option<[f64; 3]>) -> Result<Reply, Error> {
        let attempts = if cmd.is_read_only() {
            1 + self.cfg.read_retries
        } else {
            1
        };
        let mut last = None;
        for attempt in 0..attempts {
            // A slow controller gets more time on each retry.
            let timeout = self.cfg.reply_timeout_ns.saturating_mul(1 << attempt.min(4));
            match self.exchange_once(cmd, target, timeout) {
                Ok(r) => return Ok(r),
                Err(e @ (Error::Disconnected { .. } | Error::Io { .. })) => return Err(e),
                Err(mut e) => {
                    // The message says how often the bytes went out.
                    if let Error::Timeout { exchange, .. }
                    | Error::Protocol { exchange, .. }
                    | Error::Controller { exchange, .. } = &mut e
                    {
                        exchange.attempts = attempt + 1;
                    }
                    last = Some(e);
                }
            }
        }
        Err(last.unwrap_or(Error::Io {
            command: cmd,
            source: io::Error::other("no attempt made"),
        }))
    }

    fn exchange_once(
        &mut self,
        cmd: Command,
        target: Option<[f64; 3]>,
        timeout: u64,
    ) -> Result<Reply, Error> {
        self.send(cmd)?;
        let wait = self.wait_reply(cmd, timeout, false);
        let res = Box::new(Resync {
            target_um: target,
            ..Resync::default()
        });
        match wait {
            Wait::Reply(Reply::Error(code)) => {
                self.log_received(cmd, &format!("error {code}"));
                let exchange = self.exchange_record(cmd);
                self.drain_quietly(cmd);
                Err(Error::Controller {
                    code,
                    exchange,
                    resync: res,
                })
            }
            Wait::Reply(r) => {
                if let Reply::Position(p) = r {
                    let um = self.scale.to_um3(p);
                    if um.iter().any(|v| v.abs() > PLAUSIBLE_UM) {
                        self.log_received(cmd, "implausible position");
                        let exchange = self.exchange_record(cmd);
                        self.drain_quietly(cmd);
                        return Err(Error::Protocol {
                            exchange,
                            reason: format!("implausible position {}", Um(um)),
                            resync: res,
                        });
                    }
                    self.last_position = Some(p);
                    self.position_read = Some((self.clock.now_ns(), p));
                }
                let note = describe(&r, self.scale);
                self.log_received(cmd, &note);
                self.settle(cmd)?;
                Ok(r)
            }
            Wait::Garbled(e) => {
                self.log_received(cmd, &format!("garbled: {}", e.reason));
                let exchange = self.exchange_record(cmd);
                self.drain_quietly(cmd);
                Err(Error::from_decode(e, exchange, res))
            }
            Wait::TimedOut { waited_ns } => {
                self.log_received(cmd, "timeout");
                self.unanswered += 1;
                let exchange = self.exchange_record(cmd);
                self.drain_quietly(cmd);
                Err(Error::Timeout {
                    exchange,
                    waited_ms: waited_ns / 1_000_000,
                    resync: res,
                })
            }
            Wait::Stopped => Err(Error::Interrupted { resync: res }),
            Wait::Port(e) => Err(self.port_error(cmd, target, e)),
        }
    }

    /// After a failed move to `target`: stop any motion, drain, read the position.
    fn resync(&mut self, target: [f64; 3]) -> Box<Resync> {
        // Whatever comes back to the 0x03 ('8' CR, or nothing) is drained.
        self.stop_motion(target, false)
    }

    /// Sends 0x03 during a move to `target`, takes its '8' CR, drains, reads the position.
    fn estop(&mut self, target: [f64; 3]) -> Box<Resync> {
        self.stop_motion(target, true)
    }

    /// Sends 0x03, waits for its acknowledgement if `take_ack`, drains the
    /// line and reads the position; the result says which of these happened.
    fn stop_motion(&mut self, target: [f64; 3], take_ack: bool) -> Box<Resync> {
        self.last_position = None;
        self.position_read = None;
        let mut r = Box::new(Resync {
            target_um: Some(target),
            ..Resync::default()
        });
        if self.send(Command::Interrupt).is_err() {
            return r;
        }
        r.interrupt_sent = true;
        if take_ack && !self.take_interrupt_ack() {
            return r;
        }
        self.drain_quietly(Command::Interrupt);
        r.position_read = true;
        r.found_um = self.query_position_quietly();
        r
    }

    /// Waits for the reply to 0x03 and logs it; false if the port failed.
    fn take_interrupt_ack(&mut self) -> bool {
        let note = match self.wait_reply(Command::Interrupt, self.cfg.reply_timeout_ns, false) {
            Wait::Reply(Reply::Error(c)) if c.interrupted() => format!("interrupt acknowledged {c}"),
            // The move finished just before the interrupt arrived.
            Wait::Reply(Reply::Done) => "move done before the interrupt".to_string(),
            Wait::Reply(r) => format!("unexpected reply to interrupt {r:?}"),
            Wait::Garbled(e) => format!("garbled reply to interrupt: {}", e.reason),
            Wait::TimedOut { .. } => "no reply to interrupt".to_string(),
            Wait::Stopped => "stopped".to_string(),
            Wait::Port(_) => return false,
        };
        self.log_received(Command::Interrupt, &note);
        true
    }

    fn query_position_quietly(&mut self) -> Option<[f64; 3]> {
        self.position_um().ok()
    }

    fn drain_quietly(&mut self, cmd: Command) {
        let _ = self.drain(cmd);
    }

    /// Reads until the line has been quiet for `drain_quiet_ns`.
    fn drain(&mut self, cmd: Command) -> Result<(), Error> {
        self.drain_for(cmd, self.cfg.drain_quiet_ns).map(|_| ())
    }

    /// After a reply while earlier replies were missing: if nothing else
    /// follows, the line is clean again.
    fn settle(&mut self, cmd: Command) -> Result<(), Error> {
        if self.unanswered > 0 && self.drain_for(cmd, self.cfg.drain_quiet_ns)? == 0 {
            self.unanswered = 0;
        }
        Ok(())
    }

    /// Reads until the line has been quiet for `quiet_ns`; returns the bytes drained.
    fn drain_for(&mut self, cmd: Command, quiet_ns: u64) -> Result<usize, Error> {
        self.decoder.reset();
        let start = self.clock.now_ns();
        let mut quiet_since = start;
        let mut junk = Vec::new();
        let mut buf = [0u8; 64];
        let result = loop {
            let now = self.clock.now_ns();
            if now.saturating_sub(quiet_since) >= quiet_ns {
                break Ok(junk.len());
            }
            if now.saturating_sub(start) >= self.cfg.drain_max_ns.max(quiet_ns.saturating_mul(2)) {
                break Err(Error::Protocol {
                    exchange: Box::new(Exchange {
                        command: cmd,
                        sent: Vec::new(),
                        attempts: 0,
                        received: junk.clone(),
                    }),
                    reason: "the line does not go quiet".into(),
                    resync: Box::default(),
                });
            }
            match self.port.read(&mut buf) {
                Ok(0) => break Err(self.port_error(cmd, None, io::ErrorKind::UnexpectedEof.into())),
                Ok(n) => {
                    junk.extend_from_slice(&buf[..n]);
                    quiet_since = self.clock.now_ns();
                }
                Err(e) if is_wait(&e) => {}
                Err(e) => break Err(self.port_error(cmd, None, e)),
            }
        };
        if !junk.is_empty() {
            let t = self.clock.now_ns();
            self.record(t, false, junk, "drained".into());
        }
        self.last_io_ns = Some(self.clock.now_ns());
        result
    }

    /// Writes a command after the inter-command gap (and after the move on
    /// its way is done: the controller answers nothing else meanwhile; the
    /// interrupt excepted).
    fn send(&mut self, cmd: Command) -> Result<(), Error> {
        if cmd != Command::Interrupt {
            self.finish_move()?;
        }
        if !cmd.is_read_only() && !matches!(cmd, Command::SetVelocity(_)) {
            // It may move the pipette or what its coordinates mean.
            self.position_read = None;
        }
        // Bytes that came after the last reply are not this command's answer.
        let mut stale = false;
        while self.decoder.poll_reply().is_some() {
            stale = true;
        }
        if stale {
            self.unanswered += 1;
        }
        if self.unanswered > 0 && cmd != Command::Interrupt {
            // Late replies to earlier commands would be read as this one's:
            // wait for the line to stay quiet for a whole reply timeout first.
            // The count is cleared only by a clean exchange (see `settle`).
            self.drain_for(cmd, self.cfg.reply_timeout_ns)?;
        }
        if let Some(last) = self.last_io_ns {
            let ready = last.saturating_add(self.cfg.command_gap_ns);
            let now = self.clock.now_ns();
            if now < ready {
                self.clock.sleep_ns(ready - now);
            }
        }
        let bytes = cmd.encode();
        self.received.clear();
        if let Some(e) = cmd.expects() {
            self.decoder.expect(e);
        }
        let now = self.clock.now_ns();
        let note = self.describe_command(cmd);
        self.record(now, true, bytes.clone(), note);
        let r = self.port.write_all(&bytes).and_then(|_| self.port.flush());
        self.last_io_ns = Some(self.clock.now_ns());
        r.map_err(|e| self.port_error(cmd, None, e))
    }

    /// Waits for the decoder to produce the reply to `cmd`.
    fn wait_reply(&mut self, _cmd: Command, timeout_ns: u64, watch_stop: bool) -> Wait {
        let start = self.clock.now_ns();
        let mut buf = [0u8; 64];
        loop {
            if let Some(r) = self.decoder.poll_reply() {
                self.last_io_ns = Some(self.clock.now_ns());
                return match r {
                    Ok(rep) => Wait::Reply(rep),
                    Err(e) => Wait::Garbled(e),
                };
            }
            if watch_stop && self.stop.is_triggered() {
                return Wait::Stopped;
            }
            let now = self.clock.now_ns();
            self.decoder.handle_timeout(now);
            if self.decoder.poll_timeout().is_none() && now.saturating_sub(start) >= timeout_ns {
                return Wait::TimedOut {
                    waited_ns: now.saturating_sub(start),
                };
            }
            match self.port.read(&mut buf) {
                Ok(0) => return Wait::Port(io::ErrorKind::UnexpectedEof.into()),
                Ok(n) => {
                    let t = self.clock.now_ns();
                    self.received.extend_from_slice(&buf[..n]);
                    self.decoder.handle_bytes(t, &buf[..n]);
                }
                Err(e) if is_wait(&e) => {}
                Err(e) => return Wait::Port(e),
            }
        }
    }

    fn port_error(&mut self, command: Command, target_um: Option<[f64; 3]>, source: io::Error) -> Error {
        self.last_position = None;
        self.position_read = None;
        if is_disconnect(&source) {
            Error::Disconnected {
                command,
                target_um,
                cause: source,
            }
        } else {
            Error::Io { command, source }
        }
    }

    fn unexpected(&mut self, cmd: Command, r: &Reply) -> Error {
        Error::Protocol {
            exchange: self.exchange_record(cmd),
            reason: format!("unexpected reply {r:?}"),
            resync: Box::default(),
        }
    }

    fn exchange_record(&self, cmd: Command) -> Box<Exchange> {
        Box::new(Exchange {
            command: cmd,
            sent: cmd.encode(),
            attempts: 1,
            received: self.received.clone(),
        })
    }

    fn log_received(&mut self, _cmd: Command, note: &str) {
        let t = self.clock.now_ns();
        let bytes = self.received.clone();
        self.record(t, false, bytes, note.to_string());
    }

    fn record(&mut self, t_ns: u64, sent: bool, bytes: Vec<u8>, note: String) {
        if self.cfg.wire_capacity == 0 {
            return;
        }
        while self.wire.len() >= self.cfg.wire_capacity {
            self.wire.pop_front();
        }
        self.wire.push_back(WireEvent {
            t_ns,
            sent,
            bytes,
            note,
        });
    }

    fn describe_command(&self, cmd: Command) -> String {
        match cmd {
            Command::Move(s) => format!("move to {}", Um(self.scale.to_um3(s))),
            Command::SetVelocity(w) => {
                let v = Velocity::from_word(w);
                format!("velocity {} um/s {:?}", v.um_s(), v.resolution())
            }
            Command::Interrupt => "interrupt".into(),
            other => other.to_string(),
        }
    }
}

/// True for read results that only mean "nothing yet".
fn is_wait(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

fn describe(r: &Reply, scale: Scale) -> String {
    match r {
        Reply::Position(p) => format!("position {}", Um(scale.to_um3(*p))),
        Reply::Status(s) => {
            format!(
                "status STEP_DIV {} XSPEED 0x{:04x} v{}",
                s.step_div,
                s.xspeed,
                s.version_string()
            )
        }
        Reply::Done => "done".into(),
        Reply::Error(c) => format!("error {c}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interrupt_latches_until_taken() {
        let i = Interrupt::default();
        let j = i.clone();
        assert!(!i.is_triggered());
        j.trigger();
        assert!(i.is_triggered());
        assert!(i.take());
        assert!(!j.is_triggered());
    }

    #[test]
    fn default_envelope_is_the_travel_range() {
        let c = Config::default();
        assert_eq!(c.envelope_um, [(-12_500.0, 12_500.0); 3]);
        assert_eq!(c.command_gap_ns, 2_000_000);
    }
}
