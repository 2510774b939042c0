//! The Sutter MP-285 micromanipulator: wire protocol, driver and simulated controller.
//!
//! - [`codec`]: commands to bytes and an incremental reply [`Decoder`]. No I/O,
//!   no clock: `now` is an argument, the next deadline is [`Decoder::poll_timeout`].
//! - [`Driver`]: a blocking driver over any `Read + Write` port that waits only
//!   through a [`clock::Clock`]. It checks every move target against the travel
//!   envelope before a byte is sent, times moves out from distance and
//!   velocity, stops moves from another thread ([`Interrupt`]), resynchronises
//!   after any fault instead of repeating a move, and retries read-only commands only.
//! - [`sim`]: the controller's end of the protocol as a sans-IO state machine
//!   with fault injection, served in memory on a [`clock::SimClock`]
//!   ([`sim::in_memory`]) or behind a pseudo-terminal ([`sim::PtySim`]).
//! - [`serial::open`]: the real port (9600 8N1) through `serialport`.
//!
//! Positions are micrometres at the API; microsteps exist only inside this
//! crate, converted with STEP_DIV from the status block.
//!
//! ```
//! use clock::SimClock;
//! use mp285::sim::{in_memory, SimConfig};
//!
//! let (mut arm, sim) = in_memory(SimClock::new(), SimConfig::default())?;
//! arm.set_velocity_um_s(500.0)?;
//! arm.move_to_um([100.0, -250.0, 40.0])?;
//! assert_eq!(arm.position_um()?, [100.0, -250.0, 40.0]);
//! assert_eq!(sim.position_um(), [100.0, -250.0, 40.0]);
//! // Outside the envelope: refused before a byte is sent.
//! assert!(arm.move_to_um([20_000.0, 0.0, 0.0]).is_err());
//! # Ok::<(), mp285::Error>(())
//! ```
#![warn(missing_docs)]

pub mod codec;
mod driver;
mod error;
#[doc(hidden)]
pub mod fuzzing;
pub mod serial;
pub mod sim;
mod status;
mod units;

pub use codec::{Command, DecodeError, Decoder, ErrorCodes, Expect, Reply};
pub use driver::{Config, Driver, Interrupt, WireEvent};
pub use error::{Error, ErrorKind, Exchange, Resync, Um};
pub use status::{Status, STATUS_LEN};
pub use units::{Resolution, Scale, Velocity, DEFAULT_STEP_DIV, FINE_BIT, MAX_COARSE_UM_S, MAX_FINE_UM_S};
