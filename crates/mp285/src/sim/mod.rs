//! The simulated MP-285: the controller state machine ([`Controller`]), its
//! faults ([`Fault`]), and two ways to reach it: in memory on a simulated
//! clock ([`MemPort`], [`in_memory`]) and behind a pseudo-terminal on the wall
//! clock ([`PtySim`]). [`Ramp`] is the speed profile of its moves (and of
//! the simulated rig's other motorised axes).

mod controller;
mod fault;
mod mem;
#[cfg(unix)]
mod pty;
mod ramp;

pub use controller::{Controller, EndedMove, Motion, SimConfig};
pub use fault::{Fault, FaultKind, FaultParseError};
pub use mem::{in_memory, in_memory_with, MemPort, SimHandle, MEM_READ_TIMEOUT_NS};
#[cfg(unix)]
pub use pty::PtySim;
pub use ramp::Ramp;
