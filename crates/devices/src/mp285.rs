//! The Sutter MP-285 as the rig's [`Manipulator`]: the `mp285` driver behind
//! the device trait, its error kinds mapped to [`ErrorKind`], its interrupt
//! as the [`StopHandle`], its wire events as [`WireRecord`]s.
//!
//! The same adaptor serves the real controller (`mp285::serial::open`) and
//! the simulated one (`mp285::sim::in_memory`), so the control sequence
//! cannot tell them apart.
//!
//! ```
//! use devices::mp285::Mp285Manipulator;
//! use rig::{Manipulator, SimClock};
//! let (driver, sim) = mp285::sim::in_memory(SimClock::new(), Default::default())?;
//! let mut arm = Mp285Manipulator::new(driver);
//! arm.move_to_um([10.0, 20.0, 30.0])?;
//! assert_eq!(sim.position_um(), [10.0, 20.0, 30.0]);
//! # Ok::<(), devices::mp285::Mp285Error>(())
//! ```

use std::io::{Read, Write};
use std::sync::Arc;

use clock::Clock;
use mp285::{Driver, Interrupt};

use rig::{ErrorKind, Manipulator, StopHandle, WireRecord};

/// The rig's kind of an MP-285 driver error.
pub fn kind_of(e: &mp285::Error) -> ErrorKind {
    match mp285::Error::kind(e) {
        mp285::ErrorKind::Timeout => ErrorKind::Timeout,
        mp285::ErrorKind::Protocol => ErrorKind::Protocol,
        mp285::ErrorKind::Controller(_) => ErrorKind::Device,
        mp285::ErrorKind::OutOfEnvelope => ErrorKind::OutOfRange,
        mp285::ErrorKind::InvalidArgument => ErrorKind::InvalidInput,
        mp285::ErrorKind::Interrupted => ErrorKind::Interrupted,
        mp285::ErrorKind::Disconnected => ErrorKind::Disconnected,
        _ => ErrorKind::Other,
    }
}

/// An MP-285 driver error, as a rig device error.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct Mp285Error(#[from] pub mp285::Error);

impl rig::Error for Mp285Error {
    fn kind(&self) -> ErrorKind {
        kind_of(&self.0)
    }
}

/// The driver's interrupt as the rig's stop handle.
#[derive(Debug)]
struct Mp285Stop(Interrupt);

impl StopHandle for Mp285Stop {
    fn stop(&self) {
        self.0.trigger();
    }
}

/// An MP-285 on any port, as the rig's [`Manipulator`].
#[derive(Debug)]
pub struct Mp285Manipulator<T, C> {
    driver: Driver<T, C>,
}

impl<T: Read + Write, C: Clock> Mp285Manipulator<T, C> {
    /// Wraps an opened driver.
    pub fn new(driver: Driver<T, C>) -> Self {
        Self { driver }
    }

    /// The driver, for what the trait does not cover (status, fine mode).
    pub fn driver_mut(&mut self) -> &mut Driver<T, C> {
        &mut self.driver
    }
}

impl<T: Read + Write, C: Clock> Manipulator for Mp285Manipulator<T, C> {
    type Error = Mp285Error;

    fn position_um(&mut self) -> Result<[f64; 3], Self::Error> {
        Ok(self.driver.position_um()?)
    }

    fn recent_position_um(&self) -> Option<[f64; 3]> {
        self.driver.recent_position_um()
    }

    fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        Ok(self.driver.move_to_um(target)?)
    }

    fn start_move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        Ok(self.driver.start_move_um(target)?)
    }

    fn wait(&mut self) -> Result<(), Self::Error> {
        Ok(self.driver.finish_move()?)
    }

    fn set_velocity_um_s(&mut self, v: f64) -> Result<(), Self::Error> {
        Ok(self.driver.set_velocity_um_s(v)?)
    }

    fn envelope_um(&self) -> [(f64, f64); 3] {
        self.driver.envelope_um()
    }

    fn stop_handle(&self) -> Arc<dyn StopHandle> {
        Arc::new(Mp285Stop(self.driver.interrupt_handle()))
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        drain_driver(&mut self.driver, "mp285", out);
    }
}

/// Moves a driver's wire events into `out` as the rig's records of `device`.
pub(crate) fn drain_driver<T: Read + Write, C: Clock>(
    driver: &mut Driver<T, C>,
    device: &'static str,
    out: &mut Vec<WireRecord>,
) {
    let mut events = Vec::new();
    driver.drain_wire(&mut events);
    out.extend(events.into_iter().map(|e| WireRecord {
        t_ns: e.t_ns,
        device,
        sent: e.sent,
        bytes: e.bytes,
        note: e.note,
    }));
}

#[cfg(test)]
mod tests {
    use super::*;
    use clock::SimClock;
    use mp285::sim::{in_memory, SimConfig};

    /// Generic code that sees only the trait.
    fn visit<M: Manipulator>(m: &mut M, targets: &[[f64; 3]]) -> Result<Vec<[f64; 3]>, M::Error> {
        targets
            .iter()
            .map(|&t| {
                m.move_to_um(t)?;
                m.position_um()
            })
            .collect()
    }

    #[test]
    fn the_driver_is_a_manipulator() {
        let (driver, sim) =
            in_memory(SimClock::new(), SimConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let mut arm = Mp285Manipulator::new(driver);
        arm.set_velocity_um_s(800.0).unwrap_or_else(|e| panic!("{e}"));
        let got = visit(&mut arm, &[[1.0, 2.0, 3.0], [-400.0, 0.0, 12.0]]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(got, vec![[1.0, 2.0, 3.0], [-400.0, 0.0, 12.0]]);
        assert_eq!(sim.position_um(), [-400.0, 0.0, 12.0]);
        assert_eq!(Manipulator::envelope_um(&arm), [(-12_500.0, 12_500.0); 3]);

        let e = Manipulator::move_to_um(&mut arm, [0.0, 0.0, 99_999.0])
            .err()
            .unwrap_or_else(|| panic!("accepted"));
        assert_eq!(rig::Error::kind(&e), ErrorKind::OutOfRange);

        let mut wire = Vec::new();
        Manipulator::drain_wire(&mut arm, &mut wire);
        assert!(wire.iter().all(|w| w.device == "mp285"));
        let moves = wire
            .iter()
            .filter(|w| w.sent && w.bytes.first() == Some(&b'm'))
            .count();
        assert_eq!(moves, 2, "the refused move never reached the wire");
    }

    #[test]
    fn the_stop_handle_interrupts_the_next_move() {
        let (driver, _sim) =
            in_memory(SimClock::new(), SimConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let mut arm = Mp285Manipulator::new(driver);
        let stop = Manipulator::stop_handle(&arm);
        stop.stop();
        let e = Manipulator::move_to_um(&mut arm, [5.0, 5.0, 5.0])
            .err()
            .unwrap_or_else(|| panic!("moved"));
        assert_eq!(rig::Error::kind(&e), ErrorKind::Interrupted);
        Manipulator::move_to_um(&mut arm, [5.0, 5.0, 5.0]).unwrap_or_else(|e| panic!("{e}"));
    }
}
