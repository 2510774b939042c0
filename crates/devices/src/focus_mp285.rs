//! The microscope focus drive on one axis of an MP-285 (a second controller,
//! or any stage that speaks its protocol), through the `mp285` driver.
//!
//! Focus z is `sign *` the controller axis position. Every target is checked
//! against the configured focus range before a byte is sent, and the driver
//! checks its own travel envelope as well. The other two axes are held where
//! they were found.

use std::io::{Read, Write};

use clock::Clock;
use thiserror::Error;

use rig::{ErrorKind, FocusDrive, WireRecord};

/// Why the MP-285 focus drive refused or failed a move.
#[derive(Debug, Error)]
pub enum FocusError {
    /// The target is outside the configured focus range; nothing was sent.
    #[error("focus: z = {z_um} um is outside the focus range [{min_um}, {max_um}] um; nothing was sent")]
    OutOfRange {
        /// The refused target.
        z_um: f64,
        /// The range's low end.
        min_um: f64,
        /// The range's high end.
        max_um: f64,
    },
    /// The focus drive was set up with an impossible axis, sign or range.
    #[error("focus: {what}")]
    Setup {
        /// What is wrong.
        what: String,
    },
    /// The controller or its link failed.
    #[error("focus: {0}")]
    Driver(#[from] mp285::Error),
}

impl rig::Error for FocusError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::OutOfRange { .. } => ErrorKind::OutOfRange,
            Self::Setup { .. } => ErrorKind::InvalidInput,
            Self::Driver(e) => crate::mp285::kind_of(e),
        }
    }
}

/// A focus drive on one MP-285 axis.
#[derive(Debug)]
pub struct Mp285Focus<T: Read + Write, C: Clock> {
    driver: mp285::Driver<T, C>,
    axis: usize,
    sign: f64,
    range_um: (f64, f64),
    /// The last commanded or read controller position, so the other axes stay put.
    held: Option<[f64; 3]>,
}

impl<T: Read + Write, C: Clock> Mp285Focus<T, C> {
    /// Drives focus on controller `axis` (0 = x, 1 = y, 2 = z) with `sign` +1 or -1,
    /// within `range_um` (low, high) of focus z.
    ///
    /// # Errors
    /// [`FocusError::Setup`] for an axis above 2, a sign other than +-1 or an empty range.
    pub fn new(
        driver: mp285::Driver<T, C>,
        axis: usize,
        sign: i8,
        range_um: (f64, f64),
    ) -> Result<Self, FocusError> {
        if axis > 2 {
            return Err(FocusError::Setup {
                what: format!("axis {axis} does not exist (0, 1 or 2)"),
            });
        }
        if sign.abs() != 1 {
            return Err(FocusError::Setup {
                what: format!("sign {sign} must be 1 or -1"),
            });
        }
        let (lo, hi) = range_um;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(FocusError::Setup {
                what: format!("range [{lo}, {hi}] um must be [low, high] with low < high"),
            });
        }
        Ok(Self {
            driver,
            axis,
            sign: f64::from(sign),
            range_um,
            held: None,
        })
    }

    /// The driver, for status and velocity.
    pub fn driver_mut(&mut self) -> &mut mp285::Driver<T, C> {
        &mut self.driver
    }

    /// Sets the focus speed in um/s.
    ///
    /// # Errors
    /// The driver's error.
    pub fn set_velocity_um_s(&mut self, v: f64) -> Result<(), FocusError> {
        Ok(self.driver.set_velocity_um_s(v)?)
    }
}

impl<T: Read + Write, C: Clock> FocusDrive for Mp285Focus<T, C> {
    type Error = FocusError;

    fn z_um(&mut self) -> Result<f64, FocusError> {
        let p = self.driver.position_um()?;
        self.held = Some(p);
        Ok(p[self.axis] * self.sign)
    }

    fn move_z_um(&mut self, z: f64) -> Result<(), FocusError> {
        let (min_um, max_um) = self.range_um;
        if !(z.is_finite() && (min_um..=max_um).contains(&z)) {
            return Err(FocusError::OutOfRange {
                z_um: z,
                min_um,
                max_um,
            });
        }
        let mut target = match self.held {
            Some(p) => p,
            None => self.driver.position_um()?,
        };
        target[self.axis] = z * self.sign;
        // Whatever happens, the position is no longer known for sure.
        self.held = None;
        self.driver.move_to_um(target)?;
        self.held = Some(target);
        Ok(())
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        crate::mp285::drain_driver(&mut self.driver, "focus", out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clock::SimClock;
    use mp285::sim::{in_memory, SimConfig};
    use rig::Error as _;

    #[test]
    fn moves_one_axis_and_holds_the_others() {
        let (mut driver, sim) = in_memory(SimClock::new(), SimConfig::default()).expect("sim");
        driver.move_to_um([100.0, -200.0, 0.0]).expect("place");
        let mut focus = Mp285Focus::new(driver, 2, -1, (0.0, 3000.0)).expect("focus");
        assert_eq!(focus.z_um().expect("z"), 0.0);
        focus.move_z_um(1250.0).expect("move");
        assert_eq!(
            sim.position_um(),
            [100.0, -200.0, -1250.0],
            "sign -1 flips the axis"
        );
        assert_eq!(focus.z_um().expect("z"), 1250.0);
        let mut wire = Vec::new();
        focus.drain_wire(&mut wire);
        assert!(wire.iter().all(|w| w.device == "focus"));
        assert!(
            wire.iter().any(|w| w.sent && w.bytes.first() == Some(&b'm')),
            "{wire:?}"
        );
    }

    #[test]
    fn out_of_range_targets_send_nothing() {
        let (driver, sim) = in_memory(SimClock::new(), SimConfig::default()).expect("sim");
        let mut focus = Mp285Focus::new(driver, 0, 1, (0.0, 500.0)).expect("focus");
        let before = sim.commands();
        for z in [-1.0, 500.5, f64::NAN] {
            let err = focus.move_z_um(z).expect_err("refused");
            assert_eq!(err.kind(), ErrorKind::OutOfRange, "{err}");
        }
        assert_eq!(sim.commands(), before, "not a byte reached the controller");
        assert!(Mp285Focus::new(
            in_memory(SimClock::new(), SimConfig::default()).expect("sim").0,
            3,
            1,
            (0.0, 1.0)
        )
        .is_err());
    }
}
