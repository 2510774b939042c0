//! The driver's error: what went wrong, on which command, with which bytes,
//! and where the manipulator was found afterwards.

use std::fmt;

use crate::codec::{Command, DecodeError, ErrorCodes, Hex};

/// What kind of failure, for generic code to act on (embedded-hal style).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No (complete) reply in time.
    Timeout,
    /// Bytes that cannot be the expected reply, or a reply that contradicts the command.
    Protocol,
    /// The controller answered with an error code.
    Controller(ErrorCodes),
    /// A move target outside the configured travel envelope; nothing was sent.
    OutOfEnvelope,
    /// A velocity or other argument the controller cannot take; nothing was sent.
    InvalidArgument,
    /// The move was stopped by an interrupt (e-stop).
    Interrupted,
    /// The port is gone.
    Disconnected,
    /// Any other I/O failure of the port.
    Io,
}

/// The bytes of one failed exchange.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exchange {
    /// The command that was sent.
    pub command: Command,
    /// Its bytes.
    pub sent: Vec<u8>,
    /// How many times those bytes went out (read-only commands are retried; 0: not sent).
    pub attempts: u32,
    /// What came back (possibly partial or garbled) to the last attempt.
    pub received: Vec<u8>,
}

impl fmt::Display for Exchange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.attempts {
            0 => write!(f, "command {} not sent", self.command)?,
            1 => write!(f, "command {} sent [{}]", self.command, Hex(&self.sent))?,
            n => write!(f, "command {} sent [{}] {n} times", self.command, Hex(&self.sent))?,
        }
        write!(f, ", received [{}]", Hex(&self.received))
    }
}

/// What the driver did after a failure to reach a known state, and what it found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Resync {
    /// The commanded move target in um, if the command was a move.
    pub target_um: Option<[f64; 3]>,
    /// True when the driver sent the interrupt (0x03) to stop any motion.
    pub interrupt_sent: bool,
    /// True when the driver sent `c` to read the position back.
    pub position_read: bool,
    /// The position read back, if it could be read.
    pub found_um: Option<[f64; 3]>,
}

impl fmt::Display for Resync {
    /// Each part starts with "; ", so a resync that did nothing prints nothing.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(t) = self.target_um {
            write!(f, "; target was {}", Um(t))?;
        }
        if self.interrupt_sent {
            write!(f, "; sent 0x03 (interrupt) to stop any motion")?;
        }
        match (self.position_read, self.found_um) {
            (_, Some(p)) => write!(f, "; position after resync {}", Um(p)),
            (true, None) => write!(f, "; position unknown (the read-back 'c' failed)"),
            (false, None) => Ok(()),
        }
    }
}

/// Formats a position as `(x, y, z) um`, to 0.01 um (0.25 microstep).
#[derive(Debug, Clone, Copy)]
pub struct Um(pub [f64; 3]);

impl fmt::Display for Um {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.0;
        write!(f, "({}, {}, {}) um", UmValue(x), UmValue(y), UmValue(z))
    }
}

/// One coordinate in um: two decimals within the plausible range, otherwise
/// (a number a person mistyped) short, so a message never runs to 300 digits.
#[derive(Debug, Clone, Copy)]
pub(crate) struct UmValue(pub(crate) f64);

impl fmt::Display for UmValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.abs() < 1e9 {
            write!(f, "{:.2}", self.0)
        } else {
            write!(f, "{}", numfmt::Num(self.0))
        }
    }
}

/// Errors of the MP-285 driver.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// No complete reply within the command's timeout.
    #[error("MP-285 timeout after {waited_ms} ms: {exchange}{resync}")]
    Timeout {
        /// The exchange.
        exchange: Box<Exchange>,
        /// How long the driver waited.
        waited_ms: u64,
        /// The state found afterwards.
        resync: Box<Resync>,
    },
    /// A reply that cannot be right.
    #[error("MP-285 protocol error: {reason}: {exchange}{resync}")]
    Protocol {
        /// The exchange.
        exchange: Box<Exchange>,
        /// Why the reply was rejected.
        reason: String,
        /// The state found afterwards.
        resync: Box<Resync>,
    },
    /// The controller answered with an error code.
    #[error("MP-285 reported error {code}: {exchange}{resync}")]
    Controller {
        /// The decoded code byte.
        code: ErrorCodes,
        /// The exchange.
        exchange: Box<Exchange>,
        /// The state found afterwards.
        resync: Box<Resync>,
    },
    /// A move target outside the envelope; no byte of the move was sent.
    ///
    /// Also returned for a target inside the envelope that no whole microstep
    /// inside it can reach (an envelope narrower than one microstep).
    #[error(
        "move target {} um is outside the travel envelope on axis {} ({}..{} um); the move was not sent",
        numfmt::Num3(*.target_um), ["x", "y", "z"][*.axis], numfmt::Num(.envelope_um[*.axis].0),
        numfmt::Num(.envelope_um[*.axis].1)
    )]
    OutOfEnvelope {
        /// The refused target.
        target_um: [f64; 3],
        /// The first axis (0 x, 1 y, 2 z) outside.
        axis: usize,
        /// The configured envelope.
        envelope_um: [(f64, f64); 3],
    },
    /// An argument the controller cannot take; the command was not sent.
    #[error("invalid {what}: {value}; the command was not sent")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// Its value as given.
        value: String,
    },
    /// A move stopped by an interrupt, or refused because one was pending.
    #[error(
        "{}{resync}",
        if .resync.interrupt_sent {
            "MP-285 move interrupted (e-stop)"
        } else {
            "MP-285 move not started: an e-stop was pending, so 'm' was not sent"
        }
    )]
    Interrupted {
        /// Target and position after the interrupt.
        resync: Box<Resync>,
    },
    /// The port went away.
    ///
    /// The port's error is kept in the message but not exposed as
    /// `source()`: a serial hang-up is an `io::ErrorKind::BrokenPipe`, and
    /// callers that treat a broken pipe in an error chain as "stdout was
    /// closed" must not mistake a lost manipulator for success.
    #[error("MP-285 disconnected during {command}: {cause}; target {}", OptUm(*.target_um))]
    Disconnected {
        /// The command in flight.
        command: Command,
        /// The move target, if it was a move.
        target_um: Option<[f64; 3]>,
        /// The port's error.
        cause: std::io::Error,
    },
    /// The serial port could not be opened or set up; nothing was sent.
    #[error("cannot open MP-285 port {port}: {source}")]
    Open {
        /// The port path.
        port: String,
        /// Why.
        source: serialport::Error,
    },
    /// Another port failure.
    #[error("MP-285 port error during {command}: {source}")]
    Io {
        /// The command in flight.
        command: Command,
        /// The port's error.
        source: std::io::Error,
    },
}

struct OptUm(Option<[f64; 3]>);

impl fmt::Display for OptUm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(p) => write!(f, "{}", Um(p)),
            None => write!(f, "(none)"),
        }
    }
}

impl Error {
    /// The kind of this error.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::Timeout { .. } => ErrorKind::Timeout,
            Error::Protocol { .. } => ErrorKind::Protocol,
            Error::Controller { code, .. } => ErrorKind::Controller(*code),
            Error::OutOfEnvelope { .. } => ErrorKind::OutOfEnvelope,
            Error::InvalidArgument { .. } => ErrorKind::InvalidArgument,
            Error::Interrupted { .. } => ErrorKind::Interrupted,
            Error::Disconnected { .. } => ErrorKind::Disconnected,
            Error::Open { source, .. } if source.kind() == serialport::ErrorKind::NoDevice => {
                ErrorKind::Disconnected
            }
            Error::Open { .. } | Error::Io { .. } => ErrorKind::Io,
        }
    }

    /// The state found after resynchronising, when the error has one.
    pub fn resync(&self) -> Option<&Resync> {
        match self {
            Error::Timeout { resync, .. }
            | Error::Protocol { resync, .. }
            | Error::Controller { resync, .. }
            | Error::Interrupted { resync } => Some(resync.as_ref()),
            _ => None,
        }
    }

    pub(crate) fn from_decode(e: DecodeError, exchange: Box<Exchange>, resync: Box<Resync>) -> Error {
        Error::Protocol {
            exchange,
            reason: e.reason.to_string(),
            resync,
        }
    }
}

/// True for I/O errors that mean the port is gone rather than slow.
pub(crate) fn is_disconnect(e: &std::io::Error) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        e.kind(),
        K::BrokenPipe | K::NotConnected | K::UnexpectedEof | K::ConnectionReset | K::ConnectionAborted
    ) || e.raw_os_error() == Some(5) // EIO: a USB adapter unplugged, or the pty master closed
        || e.raw_os_error() == Some(19) // ENODEV
}
