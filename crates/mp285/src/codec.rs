//! The MP-285 wire format: command encoding and an incremental reply decoder.
//!
//! This module owns the bytes. It does no I/O and reads no clock: the decoder
//! is handed bytes with the time they arrived (`now`) and tells the caller when
//! it next needs to be woken ([`Decoder::poll_timeout`]).
//!
//! The one ambiguity of the protocol lives here. When a position (13 bytes) or
//! a status block (33 bytes) is expected, an error reply (`code`, CR) looks like
//! the first two bytes of a valid block whose first bytes happen to be, say,
//! `0x34 0x0D`. The decoder therefore decides "error" only once no further byte
//! has arrived for [`ERROR_GAP_NS`]; any further byte keeps the block going.

use std::collections::VecDeque;
use std::fmt;

use crate::status::Status;

/// The terminator of every command and every reply.
pub const CR: u8 = 0x0D;
/// The interrupt byte (ETX, Ctrl-C): stops a move in flight.
pub const INTERRUPT: u8 = 0x03;
/// Length of a position reply: three int32 LE and CR.
pub const POSITION_REPLY_LEN: usize = 13;
/// Length of a status reply: the 32-byte block and CR.
pub const STATUS_REPLY_LEN: usize = 33;
/// Silence after `code CR` that turns an ambiguous start of a block into an
/// error reply. Long enough for USB-serial adapters that deliver in 16 ms
/// chunks, short enough not to matter on the rare error path.
pub const ERROR_GAP_NS: u64 = 50_000_000;

/// One command to the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// `c`: read the position (microsteps).
    GetPosition,
    /// `m`: move to (x, y, z) microsteps (absolute mode) or by them (relative mode).
    Move([i32; 3]),
    /// `V`: set the velocity; the raw word (bits 0-14 speed, bit 15 fine resolution).
    SetVelocity(u16),
    /// `s`: read the 32-byte status block.
    Status,
    /// `o`: make the current position the origin.
    SetOrigin,
    /// `n`: refresh the front-panel display.
    Refresh,
    /// `a`: absolute coordinates for `m`.
    Absolute,
    /// `b`: relative coordinates for `m`.
    Relative,
    /// `r`: soft reset; the controller does not answer.
    Reset,
    /// 0x03: interrupt a move; answered with error `8`.
    Interrupt,
}

impl Command {
    /// The command's letter (0x03 for the interrupt).
    pub fn letter(&self) -> u8 {
        match self {
            Command::GetPosition => b'c',
            Command::Move(_) => b'm',
            Command::SetVelocity(_) => b'V',
            Command::Status => b's',
            Command::SetOrigin => b'o',
            Command::Refresh => b'n',
            Command::Absolute => b'a',
            Command::Relative => b'b',
            Command::Reset => b'r',
            Command::Interrupt => INTERRUPT,
        }
    }

    /// Appends the command's bytes to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        out.push(self.letter());
        match self {
            Command::Interrupt => return,
            Command::Move(p) => {
                for v in p {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Command::SetVelocity(raw) => out.extend_from_slice(&raw.to_le_bytes()),
            _ => {}
        }
        out.push(CR);
    }

    /// The command's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(14);
        self.encode_into(&mut v);
        v
    }

    /// The reply this command expects, `None` for a soft reset.
    pub fn expects(&self) -> Option<Expect> {
        match self {
            Command::GetPosition => Some(Expect::Position),
            Command::Status => Some(Expect::Status),
            Command::Reset => None,
            Command::Interrupt => Some(Expect::Done),
            _ => Some(Expect::Done),
        }
    }

    /// True for commands that change nothing on the controller (safe to retry).
    pub fn is_read_only(&self) -> bool {
        matches!(self, Command::GetPosition | Command::Status | Command::Refresh)
    }
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Command::GetPosition => write!(f, "'c' (get position)"),
            Command::Move([x, y, z]) => write!(f, "'m' (move to {x} {y} {z} usteps)"),
            Command::SetVelocity(raw) => write!(
                f,
                "'V' (velocity {} {})",
                raw & 0x7FFF,
                if raw & 0x8000 != 0 { "fine" } else { "coarse" }
            ),
            Command::Status => write!(f, "'s' (status)"),
            Command::SetOrigin => write!(f, "'o' (set origin)"),
            Command::Refresh => write!(f, "'n' (refresh display)"),
            Command::Absolute => write!(f, "'a' (absolute mode)"),
            Command::Relative => write!(f, "'b' (relative mode)"),
            Command::Reset => write!(f, "'r' (soft reset)"),
            Command::Interrupt => write!(f, "0x03 (interrupt)"),
        }
    }
}

/// The shape of reply the decoder is waiting for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// 12 bytes of position, then CR (or an error reply).
    Position,
    /// 32 bytes of status, then CR (or an error reply).
    Status,
    /// A lone CR (or an error reply).
    Done,
}

impl Expect {
    /// Length of the successful reply including CR.
    pub fn reply_len(&self) -> usize {
        match self {
            Expect::Position => POSITION_REPLY_LEN,
            Expect::Status => STATUS_REPLY_LEN,
            Expect::Done => 1,
        }
    }
}

/// Error bits of an error reply; the controller ORs several into one byte.
///
/// The byte is ASCII `'0'` (0x30) plus bits: 1 framing error, 2 buffer
/// overrun, 4 bad command, 8 move interrupted. `'0'` alone is a serial
/// overrun; ORed with others it cannot be told apart, so it is only reported
/// when no other bit is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorCodes(pub u8);

impl ErrorCodes {
    /// Serial overrun (`'0'` alone).
    pub const SERIAL_OVERRUN: u8 = b'0';
    /// Framing error bit.
    pub const FRAMING: u8 = 0x01;
    /// Buffer overrun bit.
    pub const BUFFER_OVERRUN: u8 = 0x02;
    /// Bad command bit.
    pub const BAD_COMMAND: u8 = 0x04;
    /// Move interrupted bit.
    pub const INTERRUPTED: u8 = 0x08;

    /// True when `b` can be an error code byte (`'0'`..=`'?'`).
    pub fn is_code_byte(b: u8) -> bool {
        (0x30..=0x3F).contains(&b)
    }
    /// The raw code byte.
    pub fn raw(&self) -> u8 {
        self.0
    }
    /// Serial overrun reported (only recognisable alone).
    pub fn serial_overrun(&self) -> bool {
        self.0 == Self::SERIAL_OVERRUN
    }
    /// Framing error reported.
    pub fn framing(&self) -> bool {
        self.0 & Self::FRAMING != 0
    }
    /// Buffer overrun reported.
    pub fn buffer_overrun(&self) -> bool {
        self.0 & Self::BUFFER_OVERRUN != 0
    }
    /// Bad (unknown) command reported.
    pub fn bad_command(&self) -> bool {
        self.0 & Self::BAD_COMMAND != 0
    }
    /// Move interrupted reported.
    pub fn interrupted(&self) -> bool {
        self.0 & Self::INTERRUPTED != 0
    }
    /// Only "move interrupted" is set.
    pub fn is_interrupt_only(&self) -> bool {
        self.0 == b'8'
    }
    /// Transmission problems (overrun, framing), after which a read may be retried.
    pub fn is_transmission(&self) -> bool {
        self.serial_overrun() || self.framing() || self.buffer_overrun()
    }
}

impl fmt::Display for ErrorCodes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut names = Vec::new();
        if self.serial_overrun() {
            names.push("serial overrun");
        }
        if self.framing() {
            names.push("framing error");
        }
        if self.buffer_overrun() {
            names.push("buffer overrun");
        }
        if self.bad_command() {
            names.push("bad command");
        }
        if self.interrupted() {
            names.push("move interrupted");
        }
        write!(f, "'{}' ({})", char::from(self.0), names.join(" + "))
    }
}

/// One decoded reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// Position in microsteps (x, y, z).
    Position([i32; 3]),
    /// The status block, parsed.
    Status(Status),
    /// A lone CR: the command is done.
    Done,
    /// An error code reply.
    Error(ErrorCodes),
}

/// Bytes that cannot be the expected reply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{reason} (expected {expected:?}, bytes {})", Hex(.bytes))]
pub struct DecodeError {
    /// What the decoder was waiting for (`None`: nothing was asked).
    pub expected: Option<Expect>,
    /// The bytes that were collected for this reply, the offending one last.
    pub bytes: Vec<u8>,
    /// Why they were rejected.
    pub reason: &'static str,
}

/// Hex dump of bytes for messages: `63 0d`.
#[derive(Debug, Clone, Copy)]
pub struct Hex<'a>(pub &'a [u8]);

impl fmt::Display for Hex<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return write!(f, "(none)");
        }
        for (i, b) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, " ")?;
            }
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

/// Incremental reply decoder: bytes in any split, typed replies out.
///
/// Call [`Decoder::expect`] after sending a command, feed received bytes with
/// [`Decoder::handle_bytes`], wake it at [`Decoder::poll_timeout`] with
/// [`Decoder::handle_timeout`], and pull results with [`Decoder::poll_reply`].
/// Bytes that arrive while nothing is expected are reported as a
/// [`DecodeError`] and dropped.
#[derive(Debug, Default)]
pub struct Decoder {
    expected: Option<Expect>,
    buf: Vec<u8>,
    last_byte_ns: u64,
    out: VecDeque<Result<Reply, DecodeError>>,
}

impl Decoder {
    /// A decoder waiting for nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Waits for a reply of shape `e`, discarding any half-collected reply.
    pub fn expect(&mut self, e: Expect) {
        self.expected = Some(e);
        self.buf.clear();
    }

    /// Stops waiting and forgets collected bytes and pending results.
    pub fn reset(&mut self) {
        self.expected = None;
        self.buf.clear();
        self.out.clear();
    }

    /// What the decoder is waiting for.
    pub fn expected(&self) -> Option<Expect> {
        self.expected
    }

    /// The bytes collected so far for the pending reply.
    pub fn partial(&self) -> &[u8] {
        &self.buf
    }

    /// Feeds bytes received at `now`.
    pub fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        for &b in bytes {
            self.push(now, b);
        }
    }

    /// Decides an ambiguous `code CR` once the line has been quiet long enough.
    pub fn handle_timeout(&mut self, now: u64) {
        if let Some(t) = self.poll_timeout() {
            if now >= t {
                let code = ErrorCodes(self.buf[0]); // ok: poll_timeout is Some only when buf is [code, CR]
                self.finish(Ok(Reply::Error(code)));
            }
        }
    }

    /// When [`Decoder::handle_timeout`] has something to decide.
    pub fn poll_timeout(&self) -> Option<u64> {
        match self.expected {
            Some(Expect::Position | Expect::Status) if self.is_code_then_cr() => {
                Some(self.last_byte_ns.saturating_add(ERROR_GAP_NS))
            }
            _ => None,
        }
    }

    /// The next decoded reply or error, oldest first.
    pub fn poll_reply(&mut self) -> Option<Result<Reply, DecodeError>> {
        self.out.pop_front()
    }

    fn is_code_then_cr(&self) -> bool {
        self.buf.len() == 2 && ErrorCodes::is_code_byte(self.buf[0]) && self.buf[1] == CR
    }

    fn finish(&mut self, r: Result<Reply, DecodeError>) {
        self.out.push_back(r);
        self.expected = None;
        self.buf.clear();
    }

    fn fail(&mut self, reason: &'static str) {
        let err = DecodeError {
            expected: self.expected,
            bytes: std::mem::take(&mut self.buf),
            reason,
        };
        self.finish(Err(err));
    }

    fn push(&mut self, now: u64, b: u8) {
        // A byte after the quiet gap belongs to no block: settle the error first.
        self.handle_timeout(now);
        self.last_byte_ns = now;
        let Some(exp) = self.expected else {
            self.buf.push(b);
            self.fail("byte received while no reply was expected");
            return;
        };
        self.buf.push(b);
        match exp {
            Expect::Done => match self.buf.as_slice() {
                [CR] => self.finish(Ok(Reply::Done)),
                [c] if ErrorCodes::is_code_byte(*c) => {}
                [c, CR] => {
                    let code = ErrorCodes(*c);
                    self.finish(Ok(Reply::Error(code)));
                }
                [_] => self.fail("reply starts with a byte that is neither CR nor an error code"),
                _ => self.fail("error code not followed by CR"),
            },
            Expect::Position | Expect::Status => {
                let n = exp.reply_len();
                if self.buf.len() < n {
                    return;
                }
                if self.buf[n - 1] != CR {
                    self.fail("reply of the expected length does not end with CR");
                    return;
                }
                let body = &self.buf[..n - 1];
                let reply = if exp == Expect::Position {
                    Reply::Position(decode_position(body))
                } else {
                    match Status::parse(body) {
                        Some(s) => Reply::Status(s),
                        None => {
                            self.fail("status block could not be parsed");
                            return;
                        }
                    }
                };
                self.finish(Ok(reply));
            }
        }
    }
}

/// Three int32 LE from 12 bytes (shorter input reads as zero-padded).
fn decode_position(body: &[u8]) -> [i32; 3] {
    let mut p = [0i32; 3];
    for (i, v) in p.iter_mut().enumerate() {
        let mut w = [0u8; 4];
        if let Some(s) = body.get(i * 4..i * 4 + 4) {
            w.copy_from_slice(s);
        }
        *v = i32::from_le_bytes(w);
    }
    p
}

/// The bytes of a position reply (for the simulated controller and tests).
pub fn encode_position_reply(p: [i32; 3], out: &mut Vec<u8>) {
    for v in p {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.push(CR);
}

#[cfg(test)]
#[path = "codec_tests.rs"]
mod tests;
