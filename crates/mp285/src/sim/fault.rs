//! Faults the simulated controller can be told to commit, and their text
//! syntax for the command line: `KIND:N[:ARG]`.
//!
//! N counts from the moment the fault is armed, 1 meaning the next one:
//! commands of any kind for the reply faults, moves (`m`) for `stall-move`
//! and `disconnect`.
//!
//! | syntax | effect |
//! |---|---|
//! | `drop-reply:N` | the reply to command N is never sent |
//! | `drop-byte:N` | the middle byte of that reply is lost |
//! | `delay-reply:N:MS` | that reply starts MS milliseconds late |
//! | `garbage:N` | three junk bytes are sent before that reply |
//! | `error-code:N:C` | command N is not executed; the reply is code C (`0`..`?`) then CR |
//! | `stall-move:N` | move N stops halfway and never answers (until 0x03) |
//! | `disconnect:N` | the link goes dead halfway through move N |

use std::fmt;
use std::str::FromStr;

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// The reply is not sent at all.
    DropReply,
    /// One byte (the middle one) of the reply is lost.
    DropByte,
    /// The reply starts late by this many nanoseconds.
    DelayReply {
        /// The delay.
        ns: u64,
    },
    /// Junk bytes precede the reply.
    Garbage,
    /// The command is refused with this code byte (ASCII '0'..='?').
    ErrorCode {
        /// The code byte.
        code: u8,
    },
    /// The move stops halfway and never reports done.
    StallMove,
    /// The link dies halfway through the move.
    Disconnect,
}

impl FaultKind {
    /// True for faults that apply to moves only (counted over moves).
    pub fn is_move_fault(&self) -> bool {
        matches!(self, FaultKind::StallMove | FaultKind::Disconnect)
    }
}

/// A fault armed to hit the `nth` matching command from now (1 = the next).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Fault {
    /// What goes wrong.
    pub kind: FaultKind,
    /// Which matching command, counting from 1.
    pub nth: u32,
}

/// A `--fault` value that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad fault '{text}': {reason} (expected KIND:N[:ARG], e.g. drop-reply:3, delay-reply:2:800, error-code:1:4, stall-move:1)")]
pub struct FaultParseError {
    /// The text given.
    pub text: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |reason| FaultParseError {
            text: s.to_string(),
            reason,
        };
        let mut parts = s.split(':');
        let name = parts.next().unwrap_or_default();
        let nth: u32 = parts
            .next()
            .ok_or(err("missing N"))?
            .parse()
            .map_err(|_| err("N is not a whole number"))?;
        if nth == 0 {
            return Err(err("N counts from 1"));
        }
        let arg = parts.next();
        if parts.next().is_some() {
            return Err(err("too many ':' fields"));
        }
        let kind = match (name, arg) {
            ("drop-reply", None) => FaultKind::DropReply,
            ("drop-byte", None) => FaultKind::DropByte,
            ("garbage", None) => FaultKind::Garbage,
            ("stall-move", None) => FaultKind::StallMove,
            ("disconnect", None) => FaultKind::Disconnect,
            ("delay-reply", Some(ms)) => {
                let ms: u64 = ms
                    .parse()
                    .map_err(|_| err("the delay is not a whole number of ms"))?;
                FaultKind::DelayReply {
                    ns: ms.saturating_mul(1_000_000),
                }
            }
            ("error-code", Some(c)) => match c.as_bytes() {
                [b] if (b'0'..=b'?').contains(b) => FaultKind::ErrorCode { code: *b },
                _ => return Err(err("the code must be one character '0'..'?'")),
            },
            ("delay-reply" | "error-code", None) => return Err(err("this fault needs an argument")),
            ("drop-reply" | "drop-byte" | "garbage" | "stall-move" | "disconnect", Some(_)) => {
                return Err(err("this fault takes no argument"))
            }
            _ => return Err(err("unknown fault kind")),
        };
        Ok(Fault { kind, nth })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.nth;
        match self.kind {
            FaultKind::DropReply => write!(f, "drop-reply:{n}"),
            FaultKind::DropByte => write!(f, "drop-byte:{n}"),
            FaultKind::DelayReply { ns } => write!(f, "delay-reply:{n}:{}", ns / 1_000_000),
            FaultKind::Garbage => write!(f, "garbage:{n}"),
            FaultKind::ErrorCode { code } => write!(f, "error-code:{n}:{}", char::from(code)),
            FaultKind::StallMove => write!(f, "stall-move:{n}"),
            FaultKind::Disconnect => write!(f, "disconnect:{n}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_parses_and_prints_back() {
        for s in [
            "drop-reply:3",
            "drop-byte:1",
            "delay-reply:2:800",
            "garbage:4",
            "error-code:1:4",
            "stall-move:2",
            "disconnect:1",
        ] {
            let f: Fault = s.parse().unwrap_or_else(|e| panic!("{s}: {e}"));
            assert_eq!(f.to_string(), s);
        }
        let f: Fault = "delay-reply:2:800".parse().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            f,
            Fault {
                kind: FaultKind::DelayReply { ns: 800_000_000 },
                nth: 2
            }
        );
    }

    #[test]
    fn bad_syntax_is_an_error_not_a_panic() {
        for s in [
            "",
            "drop-reply",
            "drop-reply:0",
            "drop-reply:x",
            "nope:1",
            "error-code:1:Z",
            "error-code:1",
            "garbage:1:2",
            "delay-reply:1:2:3",
        ] {
            assert!(s.parse::<Fault>().is_err(), "{s} should not parse");
        }
    }
}
