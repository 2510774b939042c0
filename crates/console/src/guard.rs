//! Device wrappers that let the operator's Stop and Exit reach into a
//! running control sequence without changing it.
//!
//! - After the emergency Stop, the manipulator refuses every new move (the
//!   interrupt already stopped the current one), so nothing the sequence
//!   does afterwards, not even its retreat, moves the pipette again until
//!   the operator starts a new action.
//! - After Exit, once the sequence enters its next step, the camera
//!   refuses to grab: the step cannot start, and the sequence's own
//!   fault handling withdraws the pipette and stops safely.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use rig::{Camera, ErrorKind, Frame, Manipulator, StopHandle, WireRecord};

/// The flags the console sets and the wrappers read.
#[derive(Debug, Default)]
pub struct Flags {
    /// The emergency stop was pressed: no more moves.
    pub halted: AtomicBool,
    /// Exit reached a step boundary: no more frames.
    pub closing: AtomicBool,
}

impl Flags {
    fn halted(&self) -> bool {
        self.halted.load(Ordering::SeqCst)
    }
    fn closing(&self) -> bool {
        self.closing.load(Ordering::SeqCst)
    }
}

/// The console's emergency stop: interrupts the move in flight and refuses
/// every move after it until the operator starts a new action.
pub struct HaltingStop {
    /// The manipulator's own interrupt.
    pub inner: Arc<dyn StopHandle>,
    /// The flags the guards read.
    pub flags: Arc<Flags>,
}

impl std::fmt::Debug for HaltingStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HaltingStop")
            .field("flags", &self.flags)
            .finish_non_exhaustive()
    }
}

impl StopHandle for HaltingStop {
    fn stop(&self) {
        // Refuse first, so that nothing queued behind the interrupted move starts.
        self.flags.halted.store(true, Ordering::SeqCst);
        self.inner.stop();
    }
}

/// A device error, or a refusal by the console.
#[derive(Debug)]
pub enum Guarded<E> {
    /// The device's own error.
    Device(E),
    /// Refused: the operator pressed Stop.
    Halted,
    /// Refused: the operator pressed Exit.
    Closing,
}

impl<E: std::fmt::Display> std::fmt::Display for Guarded<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Guarded::Device(e) => e.fmt(f),
            Guarded::Halted => f.write_str("refused: the operator pressed the emergency Stop"),
            Guarded::Closing => f.write_str("refused: the console is closing (Exit)"),
        }
    }
}

impl<E: std::error::Error + 'static> std::error::Error for Guarded<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Guarded::Device(e) => Some(e),
            _ => None,
        }
    }
}

impl<E: rig::Error> rig::Error for Guarded<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            Guarded::Device(e) => e.kind(),
            Guarded::Halted | Guarded::Closing => ErrorKind::Interrupted,
        }
    }
}

/// A camera that stops grabbing once the console is closing.
#[derive(Debug)]
pub struct GuardCamera<C> {
    /// The camera.
    pub inner: C,
    /// The console's flags.
    pub flags: Arc<Flags>,
}

impl<C: Camera> Camera for GuardCamera<C> {
    type Error = Guarded<C::Error>;
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn grab(&mut self, frame: &mut Frame) -> Result<(), Self::Error> {
        if self.flags.closing() {
            return Err(Guarded::Closing);
        }
        self.inner.grab(frame).map_err(Guarded::Device)
    }
}

/// A manipulator that refuses moves after the emergency stop.
#[derive(Debug)]
pub struct GuardManipulator<M> {
    /// The manipulator.
    pub inner: M,
    /// The console's flags.
    pub flags: Arc<Flags>,
}

impl<M: Manipulator> Manipulator for GuardManipulator<M> {
    type Error = Guarded<M::Error>;
    fn position_um(&mut self) -> Result<[f64; 3], Self::Error> {
        self.inner.position_um().map_err(Guarded::Device)
    }
    fn recent_position_um(&self) -> Option<[f64; 3]> {
        self.inner.recent_position_um()
    }
    fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        if self.flags.halted() {
            return Err(Guarded::Halted);
        }
        self.inner.move_to_um(target).map_err(Guarded::Device)
    }
    fn start_move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        if self.flags.halted() {
            return Err(Guarded::Halted);
        }
        self.inner.start_move_to_um(target).map_err(Guarded::Device)
    }
    fn wait(&mut self) -> Result<(), Self::Error> {
        self.inner.wait().map_err(Guarded::Device)
    }
    fn set_velocity_um_s(&mut self, v: f64) -> Result<(), Self::Error> {
        if self.flags.halted() {
            return Err(Guarded::Halted);
        }
        self.inner.set_velocity_um_s(v).map_err(Guarded::Device)
    }
    fn envelope_um(&self) -> [(f64, f64); 3] {
        self.inner.envelope_um()
    }
    fn stop_handle(&self) -> Arc<dyn StopHandle> {
        self.inner.stop_handle()
    }
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        self.inner.drain_wire(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct FakeError;
    impl std::fmt::Display for FakeError {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("fake")
        }
    }
    impl std::error::Error for FakeError {}
    impl rig::Error for FakeError {
        fn kind(&self) -> ErrorKind {
            ErrorKind::Other
        }
    }

    #[derive(Debug, Default)]
    struct FakeArm {
        moves: usize,
    }
    struct NoStop;
    impl StopHandle for NoStop {
        fn stop(&self) {}
    }
    impl Manipulator for FakeArm {
        type Error = FakeError;
        fn position_um(&mut self) -> Result<[f64; 3], FakeError> {
            Ok([0.0; 3])
        }
        fn move_to_um(&mut self, _t: [f64; 3]) -> Result<(), FakeError> {
            self.moves += 1;
            Ok(())
        }
        fn set_velocity_um_s(&mut self, _v: f64) -> Result<(), FakeError> {
            Ok(())
        }
        fn envelope_um(&self) -> [(f64, f64); 3] {
            [(-1.0, 1.0); 3]
        }
        fn stop_handle(&self) -> Arc<dyn StopHandle> {
            Arc::new(NoStop)
        }
    }

    #[derive(Default)]
    struct CountStop(std::sync::atomic::AtomicUsize);
    impl StopHandle for CountStop {
        fn stop(&self) {
            self.0.fetch_add(1, Ordering::SeqCst);
        }
    }

    #[test]
    fn after_stop_no_move_reaches_the_manipulator() {
        let flags = Arc::new(Flags::default());
        let mut arm = GuardManipulator {
            inner: FakeArm::default(),
            flags: flags.clone(),
        };
        arm.move_to_um([0.0; 3]).expect("free to move");
        let interrupt = Arc::new(CountStop::default());
        let stop = HaltingStop {
            inner: interrupt.clone(),
            flags: flags.clone(),
        };
        stop.stop();
        assert_eq!(
            interrupt.0.load(Ordering::SeqCst),
            1,
            "the move in flight is interrupted"
        );
        let e = arm.move_to_um([0.5; 3]).expect_err("halted");
        assert_eq!(rig::Error::kind(&e), ErrorKind::Interrupted);
        assert!(arm.position_um().is_ok(), "reading the position is still fine");
        assert_eq!(arm.inner.moves, 1);
    }
}
