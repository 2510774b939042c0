//! The devices of a microinjection rig, as traits shaped like embedded-hal:
//! each has an associated error whose [`Error::kind`] generic code can match
//! on, while backends keep their rich errors.
//!
//! The control sequence only sees these traits, so the same code drives the
//! simulated rig and real hardware.
#![warn(missing_docs)]

mod frame;
mod lend;
pub mod oriented;

pub use clock::{Clock, Nanos, SimClock, SystemClock};
pub use frame::Frame;

/// What kind of failure a device reported, for generic code to act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device did not answer in time.
    Timeout,
    /// The device is gone (cable, port, file).
    Disconnected,
    /// A requested position or setting is outside what is allowed.
    OutOfRange,
    /// The device answered with bytes that make no sense.
    Protocol,
    /// The operation was stopped on purpose (emergency stop).
    Interrupted,
    /// The device reported an error of its own.
    Device,
    /// The input (file, frame, configuration) is invalid.
    InvalidInput,
    /// Anything else.
    Other,
}

/// A device error that says what kind of failure it is.
pub trait Error: std::error::Error + Send + Sync + 'static {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
}

/// One byte-level exchange with a device, for the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireRecord {
    /// When it happened, from the run's clock.
    pub t_ns: Nanos,
    /// Which device ("mp285", "focus", "injector").
    pub device: &'static str,
    /// Sent to the device (true) or received from it (false).
    pub sent: bool,
    /// The raw bytes.
    pub bytes: Vec<u8>,
    /// A human reading of the bytes ("move 10.0 20.0 30.0 um").
    pub note: String,
}

/// A camera that fills a frame the caller owns.
pub trait Camera {
    /// This backend's error.
    type Error: Error;
    /// The frame size in pixels (width, height).
    fn size(&self) -> (usize, usize);
    /// Grabs the next frame into `frame`, reusing its buffer.
    fn grab(&mut self, frame: &mut Frame) -> Result<(), Self::Error>;
}

/// The microscope focus drive: objective height in micrometres.
pub trait FocusDrive {
    /// This backend's error.
    type Error: Error;
    /// The current focus position in um.
    fn z_um(&mut self) -> Result<f64, Self::Error>;
    /// Moves to `z` um and returns when the move has finished.
    fn move_z_um(&mut self, z: f64) -> Result<(), Self::Error>;
    /// Moves the byte-level exchanges since the last call into `out`.
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        let _ = out;
    }
}

/// Stops a manipulator from any thread, at once, even during a move.
pub trait StopHandle: Send + Sync {
    /// Interrupts any motion; the manipulator's next call reports it.
    fn stop(&self);
}

/// The micromanipulator carrying the pipette, positions in micrometres.
///
/// Every target is checked against the travel envelope before a byte is sent.
pub trait Manipulator {
    /// This backend's error.
    type Error: Error;
    /// The current position (x, y, z) in um.
    fn position_um(&mut self) -> Result<[f64; 3], Self::Error>;
    /// The position (x, y, z) um the controller reported a moment ago, with
    /// nothing sent since that could have moved the pipette (a move checked
    /// on arrival leaves one), so the caller need not ask again; `None`
    /// when there is none (the default), and the caller asks with
    /// [`Manipulator::position_um`].
    fn recent_position_um(&self) -> Option<[f64; 3]> {
        None
    }
    /// Moves to `target` (x, y, z) um and returns when the move has finished.
    fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error>;
    /// Starts a move to `target` (x, y, z) um, so other devices can work
    /// while the pipette moves; [`Manipulator::wait`] returns when it has
    /// finished, and any other call waits for it first. Checked against the
    /// envelope like every move. A backend that cannot move in the
    /// background moves here and returns when done (the default). A stop
    /// during the move is acted on at the latest by the next call.
    fn start_move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        self.move_to_um(target)
    }
    /// Returns when the move started last has finished (at once when none is under way).
    fn wait(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    /// Sets the speed in um/s.
    fn set_velocity_um_s(&mut self, v: f64) -> Result<(), Self::Error>;
    /// The allowed travel per axis: (min, max) um for x, y, z.
    fn envelope_um(&self) -> [(f64, f64); 3];
    /// A handle that interrupts motion from another thread.
    fn stop_handle(&self) -> std::sync::Arc<dyn StopHandle>;
    /// Moves the byte-level exchanges since the last call into `out`.
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        let _ = out;
    }
}

/// The dish stage, moving the sample under the objective (x, y in um).
///
/// A field of view holds one or two chorionated embryos at 2 um/px, so the
/// next embryos are brought into view by moving the dish.
pub trait Stage {
    /// This backend's error.
    type Error: Error;
    /// The current stage position (x, y) in um.
    fn position_um(&mut self) -> Result<[f64; 2], Self::Error>;
    /// Moves to (x, y) um and returns when the move has finished.
    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), Self::Error>;
    /// Starts a move to (x, y) um, so other devices can work while the dish
    /// moves; [`Stage::wait`] returns when it has finished. A backend that
    /// cannot move in the background moves here and returns when done (the
    /// default). A move started while another is under way starts after it.
    fn start_move_um(&mut self, target: [f64; 2]) -> Result<(), Self::Error> {
        self.move_to_um(target)
    }
    /// Returns when the move started last has finished (at once when none is under way).
    fn wait(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// The pressure injector.
pub trait Injector {
    /// This backend's error.
    type Error: Error;
    /// Injects one pulse of `pressure_kpa` for `duration_ms`; returns when done.
    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), Self::Error>;
    /// Moves the byte-level exchanges since the last call into `out`.
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        let _ = out;
    }
}
