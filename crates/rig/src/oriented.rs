//! A manipulator whose axes are flipped to match the rig: program
//! coordinates are the controller's times a sign per axis, so a controller
//! mounted the other way round still moves +x where the program means +x.
//! The envelope is reported in program coordinates too, so the control
//! code's own envelope check agrees with the driver's.

use std::sync::Arc;

use crate::{Manipulator, StopHandle, WireRecord};

/// A [`Manipulator`] seen through one sign (+1 or -1) per axis.
#[derive(Debug)]
pub struct Oriented<M> {
    inner: M,
    sign: [f64; 3],
}

impl<M: Manipulator> Oriented<M> {
    /// Wraps `inner`; a sign that is not -1 counts as +1.
    pub fn new(inner: M, sign: [i8; 3]) -> Self {
        Self {
            inner,
            sign: sign.map(|s| if s == -1 { -1.0 } else { 1.0 }),
        }
    }

    /// The controller underneath.
    pub fn inner_mut(&mut self) -> &mut M {
        &mut self.inner
    }

    fn flip(&self, p: [f64; 3]) -> [f64; 3] {
        [p[0] * self.sign[0], p[1] * self.sign[1], p[2] * self.sign[2]]
    }
}

impl<M: Manipulator> Manipulator for Oriented<M> {
    type Error = M::Error;

    fn position_um(&mut self) -> Result<[f64; 3], M::Error> {
        let p = self.inner.position_um()?;
        Ok(self.flip(p))
    }

    fn recent_position_um(&self) -> Option<[f64; 3]> {
        self.inner.recent_position_um().map(|p| self.flip(p))
    }

    fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), M::Error> {
        let t = self.flip(target);
        self.inner.move_to_um(t)
    }

    fn start_move_to_um(&mut self, target: [f64; 3]) -> Result<(), M::Error> {
        let t = self.flip(target);
        self.inner.start_move_to_um(t)
    }

    fn wait(&mut self) -> Result<(), M::Error> {
        self.inner.wait()
    }

    fn set_velocity_um_s(&mut self, v: f64) -> Result<(), M::Error> {
        self.inner.set_velocity_um_s(v)
    }

    fn envelope_um(&self) -> [(f64, f64); 3] {
        let env = self.inner.envelope_um();
        let mut out = env;
        for (axis, (lo, hi)) in env.into_iter().enumerate() {
            out[axis] = if self.sign[axis] < 0.0 {
                (-hi, -lo)
            } else {
                (lo, hi)
            };
        }
        out
    }

    fn stop_handle(&self) -> Arc<dyn StopHandle> {
        self.inner.stop_handle()
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        self.inner.drain_wire(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ErrorKind;

    #[derive(Debug)]
    struct Refused;

    impl std::fmt::Display for Refused {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("refused")
        }
    }

    impl std::error::Error for Refused {}

    impl crate::Error for Refused {
        fn kind(&self) -> ErrorKind {
            ErrorKind::OutOfRange
        }
    }

    struct NoStop;

    impl StopHandle for NoStop {
        fn stop(&self) {}
    }

    /// A controller that goes where it is told inside an asymmetric envelope.
    #[derive(Debug, Default)]
    struct Controller {
        at: [f64; 3],
        moves: usize,
    }

    impl Manipulator for Controller {
        type Error = Refused;
        fn position_um(&mut self) -> Result<[f64; 3], Refused> {
            Ok(self.at)
        }
        fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), Refused> {
            self.moves += 1;
            self.at = target;
            Ok(())
        }
        fn set_velocity_um_s(&mut self, _v: f64) -> Result<(), Refused> {
            Ok(())
        }
        fn envelope_um(&self) -> [(f64, f64); 3] {
            [(-100.0, 900.0), (-200.0, 800.0), (-300.0, 700.0)]
        }
        fn stop_handle(&self) -> Arc<dyn StopHandle> {
            Arc::new(NoStop)
        }
        fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
            out.push(WireRecord {
                t_ns: 0,
                device: "mp285",
                sent: true,
                bytes: vec![b'm'],
                note: format!("{} moves", self.moves),
            });
        }
    }

    #[test]
    fn flipped_axes_move_the_controller_the_other_way() {
        let mut arm = Oriented::new(Controller::default(), [1, -1, -1]);
        arm.move_to_um([100.0, 200.0, 30.0]).expect("move");
        assert_eq!(arm.inner_mut().at, [100.0, -200.0, -30.0]);
        assert_eq!(arm.position_um().expect("position"), [100.0, 200.0, 30.0]);
        assert_eq!(
            arm.envelope_um(),
            [(-100.0, 900.0), (-800.0, 200.0), (-700.0, 300.0)]
        );
        let mut wire = Vec::new();
        arm.drain_wire(&mut wire);
        assert_eq!(wire.len(), 1, "the wire records pass through");
    }
}
