//! Lending a device: `&mut T` is a device whenever `T` is (embedded-hal
//! style), so a caller can hand a sequence its devices for a while and keep
//! the rest of its rig (a simulator's ground truth, say) in hand.

use crate::{Camera, FocusDrive, Frame, Injector, Manipulator, Stage, StopHandle, WireRecord};

impl<T: Camera + ?Sized> Camera for &mut T {
    type Error = T::Error;
    fn size(&self) -> (usize, usize) {
        (**self).size()
    }
    fn grab(&mut self, frame: &mut Frame) -> Result<(), Self::Error> {
        (**self).grab(frame)
    }
}

impl<T: FocusDrive + ?Sized> FocusDrive for &mut T {
    type Error = T::Error;
    fn z_um(&mut self) -> Result<f64, Self::Error> {
        (**self).z_um()
    }
    fn move_z_um(&mut self, z: f64) -> Result<(), Self::Error> {
        (**self).move_z_um(z)
    }
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        (**self).drain_wire(out)
    }
}

impl<T: Manipulator + ?Sized> Manipulator for &mut T {
    type Error = T::Error;
    fn position_um(&mut self) -> Result<[f64; 3], Self::Error> {
        (**self).position_um()
    }
    fn recent_position_um(&self) -> Option<[f64; 3]> {
        (**self).recent_position_um()
    }
    fn move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        (**self).move_to_um(target)
    }
    fn start_move_to_um(&mut self, target: [f64; 3]) -> Result<(), Self::Error> {
        (**self).start_move_to_um(target)
    }
    fn wait(&mut self) -> Result<(), Self::Error> {
        Manipulator::wait(&mut **self)
    }
    fn set_velocity_um_s(&mut self, v: f64) -> Result<(), Self::Error> {
        (**self).set_velocity_um_s(v)
    }
    fn envelope_um(&self) -> [(f64, f64); 3] {
        (**self).envelope_um()
    }
    fn stop_handle(&self) -> std::sync::Arc<dyn StopHandle> {
        (**self).stop_handle()
    }
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        (**self).drain_wire(out)
    }
}

impl<T: Stage + ?Sized> Stage for &mut T {
    type Error = T::Error;
    fn position_um(&mut self) -> Result<[f64; 2], Self::Error> {
        (**self).position_um()
    }
    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), Self::Error> {
        (**self).move_to_um(target)
    }
    fn start_move_um(&mut self, target: [f64; 2]) -> Result<(), Self::Error> {
        (**self).start_move_um(target)
    }
    fn wait(&mut self) -> Result<(), Self::Error> {
        (**self).wait()
    }
}

impl<T: Injector + ?Sized> Injector for &mut T {
    type Error = T::Error;
    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), Self::Error> {
        (**self).pulse(pressure_kpa, duration_ms)
    }
    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        (**self).drain_wire(out)
    }
}
