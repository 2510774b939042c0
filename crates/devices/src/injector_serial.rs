//! Real injectors on a serial port: a trigger pulse on a modem control line
//! (DTR or RTS, for pico-pumps gated by TTL or a foot-switch input), and a
//! line-based command protocol (`P <ms>\n`, answered by `OK`) for
//! microcontroller valve boxes.
//!
//! Both wait through a [`Clock`], so a simulated run never sleeps, and both
//! log every pulse as [`WireRecord`]s with the time it started and ended.
//!
//! A Linux pseudo-terminal has no modem lines: setting DTR or RTS on one
//! fails with `ENOTTY`. [`LineTrigger`] turns that into
//! [`InjectorError::LineUnsupported`] instead of pretending to have pulsed.

use std::io::{Read, Write};

use clock::{Clock, Nanos};
use thiserror::Error;

use rig::{ErrorKind, Injector, WireRecord};

/// Longest pulse either backend accepts unless configured otherwise, in ms.
pub const DEFAULT_MAX_PULSE_MS: f64 = 10_000.0;

/// Why an injector pulse failed.
#[derive(Debug, Error)]
pub enum InjectorError {
    /// The duration is not a positive finite number within the allowed maximum.
    #[error("injector on {port}: pulse of {duration_ms} ms refused (allowed: above 0 up to {max_ms} ms)")]
    BadDuration {
        /// The port name.
        port: String,
        /// The requested duration.
        duration_ms: f64,
        /// The configured maximum.
        max_ms: f64,
    },
    /// The port does not support setting modem control lines (a pseudo-terminal, a USB adapter without them).
    #[error("injector on {port}: cannot set {line}: {reason} (a pseudo-terminal has no modem lines; use a real RS-232 port or adapter)")]
    LineUnsupported {
        /// The port name.
        port: String,
        /// The line.
        line: Line,
        /// The OS's reason.
        reason: String,
    },
    /// Setting the control line failed.
    #[error("injector on {port}: setting {line} {level} failed: {reason}")]
    Line {
        /// The port name.
        port: String,
        /// The line.
        line: Line,
        /// The level that was being set ("active" or "idle").
        level: &'static str,
        /// The OS's reason.
        reason: String,
    },
    /// The line could not be returned to idle after a pulse: the valve may still be open.
    #[error("injector on {port}: {line} stuck active after a pulse ({reason}); close the valve by hand")]
    Stuck {
        /// The port name.
        port: String,
        /// The line.
        line: Line,
        /// The OS's reason.
        reason: String,
    },
    /// Writing the command or reading the reply failed.
    #[error("injector on {port}: {command:?}: {source}")]
    Io {
        /// The port name.
        port: String,
        /// The command being sent.
        command: String,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// No complete reply line came in time.
    #[error("injector on {port}: {command:?}: no reply within {waited_ms} ms (got {partial:?})")]
    Timeout {
        /// The port name.
        port: String,
        /// The command sent.
        command: String,
        /// How long it waited.
        waited_ms: f64,
        /// Bytes received before giving up.
        partial: String,
    },
    /// The box answered with an error line.
    #[error("injector on {port}: {command:?} refused: {reply:?}")]
    Refused {
        /// The port name.
        port: String,
        /// The command sent.
        command: String,
        /// The reply line.
        reply: String,
    },
    /// The port closed while waiting for the reply.
    #[error("injector on {port}: {command:?}: the port closed")]
    Disconnected {
        /// The port name.
        port: String,
        /// The command sent.
        command: String,
    },
}

impl rig::Error for InjectorError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::BadDuration { .. } => ErrorKind::OutOfRange,
            Self::LineUnsupported { .. } => ErrorKind::InvalidInput,
            Self::Line { .. } | Self::Stuck { .. } | Self::Refused { .. } => ErrorKind::Device,
            Self::Io { .. } => ErrorKind::Other,
            Self::Timeout { .. } => ErrorKind::Timeout,
            Self::Disconnected { .. } => ErrorKind::Disconnected,
        }
    }
}

/// A modem control line that can gate an injector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Line {
    /// Data Terminal Ready.
    Dtr,
    /// Request To Send.
    Rts,
}

impl std::fmt::Display for Line {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Dtr => "DTR",
            Self::Rts => "RTS",
        })
    }
}

/// A port whose modem control lines can be set (a serial port, or a test double).
pub trait ControlLines {
    /// Sets `line` to `level` (true: asserted).
    ///
    /// # Errors
    /// The OS error when the port cannot set the line.
    fn set_line(&mut self, line: Line, level: bool) -> std::io::Result<()>;
}

fn set_on_serial<P: serialport::SerialPort + ?Sized>(
    port: &mut P,
    line: Line,
    level: bool,
) -> std::io::Result<()> {
    let r = match line {
        Line::Dtr => port.write_data_terminal_ready(level),
        Line::Rts => port.write_request_to_send(level),
    };
    r.map_err(|e| {
        // serialport turns ENOTTY into an `Unknown` kind with only a description
        // ("Not a typewriter" from nix, "Inappropriate ioctl" from libc).
        let d = e.description.to_ascii_lowercase();
        if d.contains("typewriter") || d.contains("inappropriate ioctl") {
            std::io::Error::new(std::io::ErrorKind::Unsupported, e.description)
        } else {
            std::io::Error::from(e)
        }
    })
}

impl ControlLines for serialport::TTYPort {
    fn set_line(&mut self, line: Line, level: bool) -> std::io::Result<()> {
        set_on_serial(self, line, level)
    }
}

impl ControlLines for Box<dyn serialport::SerialPort> {
    fn set_line(&mut self, line: Line, level: bool) -> std::io::Result<()> {
        set_on_serial(self.as_mut(), line, level)
    }
}

/// How a [`LineTrigger`] drives its line.
#[derive(Debug, Clone, PartialEq)]
pub struct LineTriggerConfig {
    /// The line wired to the injector's trigger input.
    pub line: Line,
    /// True when the pulse asserts the line (the usual case); false for inverted inputs.
    pub active_high: bool,
    /// Longest pulse accepted, in ms.
    pub max_pulse_ms: f64,
}

impl Default for LineTriggerConfig {
    fn default() -> Self {
        Self {
            line: Line::Dtr,
            active_high: true,
            max_pulse_ms: DEFAULT_MAX_PULSE_MS,
        }
    }
}

/// An injector gated by a pulse on DTR or RTS.
///
/// The pressure is set on the injector itself; the requested pressure is
/// only written to the log so that a run says what it expected.
#[derive(Debug)]
pub struct LineTrigger<P: ControlLines, C: Clock> {
    port: P,
    name: String,
    cfg: LineTriggerConfig,
    clock: C,
    wire: Vec<WireRecord>,
    pulses: u64,
}

impl<P: ControlLines, C: Clock> LineTrigger<P, C> {
    /// Takes the port and sets the line to idle at once, so the valve starts closed.
    ///
    /// # Errors
    /// [`InjectorError::LineUnsupported`] when the port has no such line
    /// (a pseudo-terminal), [`InjectorError::Line`] for other failures.
    pub fn new(mut port: P, name: &str, cfg: LineTriggerConfig, clock: C) -> Result<Self, InjectorError> {
        let idle = !cfg.active_high;
        port.set_line(cfg.line, idle)
            .map_err(|e| line_error(name, cfg.line, "idle", &e))?;
        let mut me = Self {
            port,
            name: name.to_string(),
            cfg,
            clock,
            wire: Vec::new(),
            pulses: 0,
        };
        let note = format!("{} idle ({}) at open", me.cfg.line, level_name(idle));
        me.log(note);
        Ok(me)
    }

    /// The control line it drives.
    pub fn line(&self) -> Line {
        self.cfg.line
    }

    /// How many pulses were fired.
    pub fn pulses(&self) -> u64 {
        self.pulses
    }

    /// Sets the line to idle again (a check that the line can be driven, without a pulse).
    ///
    /// # Errors
    /// As [`LineTrigger::new`].
    pub fn set_idle(&mut self) -> Result<(), InjectorError> {
        let idle = !self.cfg.active_high;
        self.port
            .set_line(self.cfg.line, idle)
            .map_err(|e| line_error(&self.name, self.cfg.line, "idle", &e))
    }

    /// The port, for tests that look at the line states.
    pub fn port(&self) -> &P {
        &self.port
    }

    fn log(&mut self, note: String) {
        self.wire.push(WireRecord {
            t_ns: self.clock.now_ns(),
            device: "injector",
            sent: true,
            bytes: Vec::new(),
            note,
        });
    }
}

fn level_name(level: bool) -> &'static str {
    if level {
        "high"
    } else {
        "low"
    }
}

fn line_error(port: &str, line: Line, level: &'static str, e: &std::io::Error) -> InjectorError {
    // ENOTTY: the device has no modem lines (a pseudo-terminal).
    if e.raw_os_error() == Some(25) || e.kind() == std::io::ErrorKind::Unsupported {
        InjectorError::LineUnsupported {
            port: port.to_string(),
            line,
            reason: e.to_string(),
        }
    } else {
        InjectorError::Line {
            port: port.to_string(),
            line,
            level,
            reason: e.to_string(),
        }
    }
}

fn check_duration(port: &str, duration_ms: f64, max_ms: f64) -> Result<Nanos, InjectorError> {
    if !(duration_ms.is_finite() && duration_ms > 0.0 && duration_ms <= max_ms) {
        return Err(InjectorError::BadDuration {
            port: port.to_string(),
            duration_ms,
            max_ms,
        });
    }
    Ok((duration_ms * 1e6).round() as Nanos)
}

impl<P: ControlLines, C: Clock> Injector for LineTrigger<P, C> {
    type Error = InjectorError;

    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), InjectorError> {
        let ns = check_duration(&self.name, duration_ms, self.cfg.max_pulse_ms)?;
        let (line, active) = (self.cfg.line, self.cfg.active_high);
        self.port
            .set_line(line, active)
            .map_err(|e| line_error(&self.name, line, "active", &e))?;
        let t0 = self.clock.now_ns();
        self.pulses += 1;
        self.log(format!(
            "pulse {} start: {line} {} for {duration_ms} ms (pressure {pressure_kpa} kPa is set on the injector)",
            self.pulses,
            level_name(active)
        ));
        self.clock.sleep_ns(ns);
        // A line left active keeps the valve open: try twice before giving up.
        let off = self
            .port
            .set_line(line, !active)
            .or_else(|_| self.port.set_line(line, !active));
        let t1 = self.clock.now_ns();
        if let Err(e) = off {
            self.log(format!(
                "pulse {} end FAILED: {line} still active: {e}",
                self.pulses
            ));
            return Err(InjectorError::Stuck {
                port: self.name.clone(),
                line,
                reason: e.to_string(),
            });
        }
        self.log(format!(
            "pulse {} end: {line} {} after {:.3} ms",
            self.pulses,
            level_name(!active),
            t1.saturating_sub(t0) as f64 / 1e6
        ));
        Ok(())
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        out.append(&mut self.wire);
    }
}

impl<P: ControlLines, C: Clock> Drop for LineTrigger<P, C> {
    fn drop(&mut self) {
        // Leave the valve closed whatever happened before.
        let _ = self.port.set_line(self.cfg.line, !self.cfg.active_high);
    }
}

/// How a [`CommandInjector`] talks to its box.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandConfig {
    /// How long to wait for the reply line beyond the pulse itself, in ms.
    pub reply_timeout_ms: f64,
    /// The start of a reply that means success (compared without case), e.g. "OK".
    pub ok_reply: String,
    /// Longest pulse accepted, in ms.
    pub max_pulse_ms: f64,
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self {
            reply_timeout_ms: 500.0,
            ok_reply: "OK".into(),
            max_pulse_ms: DEFAULT_MAX_PULSE_MS,
        }
    }
}

/// An injector behind a line-based serial protocol: sends `P <ms>\n` and
/// expects a line starting with the configured OK reply.
///
/// It returns when the pulse is over, whether the box answers at the start
/// or at the end of the pulse. The port should have a short read timeout
/// (tens of ms): the deadline is kept by the clock, not by the port.
#[derive(Debug)]
pub struct CommandInjector<T: Read + Write, C: Clock> {
    port: T,
    name: String,
    cfg: CommandConfig,
    clock: C,
    wire: Vec<WireRecord>,
    pulses: u64,
}

impl<T: Read + Write, C: Clock> CommandInjector<T, C> {
    /// Takes the port; `name` is used in errors and logs.
    pub fn new(port: T, name: &str, cfg: CommandConfig, clock: C) -> Self {
        Self {
            port,
            name: name.to_string(),
            cfg,
            clock,
            wire: Vec::new(),
            pulses: 0,
        }
    }

    /// How many pulses were acknowledged.
    pub fn pulses(&self) -> u64 {
        self.pulses
    }

    fn record(&mut self, sent: bool, bytes: &[u8], note: String) {
        self.wire.push(WireRecord {
            t_ns: self.clock.now_ns(),
            device: "injector",
            sent,
            bytes: bytes.to_vec(),
            note,
        });
    }

    /// Reads one reply line (without its end), keeping the deadline with the clock.
    fn read_line(&mut self, command: &str, deadline: Nanos, started: Nanos) -> Result<String, InjectorError> {
        let mut line = Vec::new();
        let mut byte = [0u8; 1];
        loop {
            match self.port.read(&mut byte) {
                Ok(0) => {
                    return Err(InjectorError::Disconnected {
                        port: self.name.clone(),
                        command: command.to_string(),
                    })
                }
                Ok(_) => match byte[0] {
                    b'\n' => break,
                    b'\r' => {}
                    b => line.push(b),
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    if self.clock.now_ns() >= deadline {
                        return Err(InjectorError::Timeout {
                            port: self.name.clone(),
                            command: command.to_string(),
                            waited_ms: self.clock.now_ns().saturating_sub(started) as f64 / 1e6,
                            partial: String::from_utf8_lossy(&line).into_owned(),
                        });
                    }
                    // A port without its own timeout: poll gently.
                    if e.kind() == std::io::ErrorKind::WouldBlock {
                        self.clock.sleep_ns(1_000_000);
                    }
                }
                // serialport reports a hung-up line (adapter unplugged) as a broken pipe.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                    return Err(InjectorError::Disconnected {
                        port: self.name.clone(),
                        command: command.to_string(),
                    })
                }
                Err(source) => {
                    return Err(InjectorError::Io {
                        port: self.name.clone(),
                        command: command.to_string(),
                        source,
                    })
                }
            }
        }
        let text = String::from_utf8_lossy(&line).trim().to_string();
        let mut raw = line;
        raw.push(b'\n');
        self.record(false, &raw, format!("reply {text:?}"));
        Ok(text)
    }
}

impl<T: Read + Write, C: Clock> Injector for CommandInjector<T, C> {
    type Error = InjectorError;

    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), InjectorError> {
        let ns = check_duration(&self.name, duration_ms, self.cfg.max_pulse_ms)?;
        // Valve boxes parse whole milliseconds; never round a pulse down to nothing.
        let ms = (duration_ms.round() as u64).max(1);
        let command = format!("P {ms}\n");
        let shown = command.trim_end().to_string();
        let io = |source| InjectorError::Io {
            port: self.name.clone(),
            command: shown.clone(),
            source,
        };
        self.port.write_all(command.as_bytes()).map_err(io)?;
        self.port.flush().map_err(|source| InjectorError::Io {
            port: self.name.clone(),
            command: shown.clone(),
            source,
        })?;
        let t0 = self.clock.now_ns();
        self.record(
            true,
            command.as_bytes(),
            format!(
                "pulse {ms} ms (requested {duration_ms} ms; pressure {pressure_kpa} kPa is set on the box)"
            ),
        );
        let wait = ns + (self.cfg.reply_timeout_ms.max(0.0) * 1e6) as Nanos;
        let reply = self.read_line(&shown, t0 + wait, t0)?;
        let want = self.cfg.ok_reply.as_bytes();
        let ok = reply
            .as_bytes()
            .get(..want.len())
            .is_some_and(|p| p.eq_ignore_ascii_case(want));
        if !ok {
            return Err(InjectorError::Refused {
                port: self.name.clone(),
                command: shown,
                reply,
            });
        }
        // A box that acknowledges at the start is still pulsing: wait for the end.
        let end = t0 + ns;
        let now = self.clock.now_ns();
        if now < end {
            self.clock.sleep_ns(end - now);
        }
        self.pulses += 1;
        Ok(())
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        out.append(&mut self.wire);
    }
}

#[cfg(test)]
#[path = "injector_serial_tests.rs"]
mod tests;
