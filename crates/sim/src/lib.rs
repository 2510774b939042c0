//! The simulated rig: camera, focus drive, stage and injector sharing one
//! seeded world rendered by the `synth` microscope, and the MP-285 simulator
//! reached through the real driver in memory, all on one [`SimClock`] that
//! moves only when a device waits. Same seed and options, same frames and
//! ground truth.
//!
//! ```no_run
//! use sim::{SimOptions, SimRig};
//! use rig::{Camera, Frame};
//! let mut rig = SimRig::new(1, &SimOptions::default()).expect("the in-memory MP-285 opens");
//! let mut frame = Frame::new();
//! rig.camera.grab(&mut frame).expect("simulated grabs do not fail");
//! let truth = rig.truth();
//! assert!(truth.embryos.iter().any(|e| e.target && e.whole));
//! ```
#![warn(missing_docs)]

pub mod contact;
mod devices;
pub mod hil;
mod options;
mod template;
pub mod timing;
mod world;

use std::sync::{Arc, Mutex};

use clock::SimClock;

pub use contact::{Contact, ContactPart, Mover};
pub use devices::{
    SimCamera, SimError, SimFocusDrive, SimInjector, SimStage, MAX_PRESSURE_KPA, MAX_PULSE_MS,
};
pub use options::{SimFaults, SimOptions, PIPETTE_ELEVATION_DEG, PIPETTE_ELEVATION_RANGE_DEG};
pub use synth::Region;
pub use template::{tip_template, TIP_OFFSET, TIP_TEMPLATE_SIZE};
pub use timing::{
    FOCUS_SETTLE_NS, FOCUS_SPEED_UM_S, FRAME_NS, INJECTOR_REPLY_NS, STAGE_SETTLE_NS, STAGE_SPEED_UM_S,
};
pub use world::{
    Aim, Field, Injection, Mapping, Tally, TipSource, TrueEmbryo, Truth, CENTER_HIT_FRACTION, FOCUS_RANGE_UM,
    HEIGHT, MAX_EMBRYOS, NA, STAGE_RANGE_UM, UM_PER_PX, WIDTH,
};

use devices::lock;
use world::World;

/// The MP-285 driver over the in-memory simulated controller.
pub type SimManipulator = ::devices::mp285::Mp285Manipulator<mp285::sim::MemPort, SimClock>;

/// A whole simulated rig. Use the devices through the rig traits; use
/// [`SimRig::truth`] only in tests and reports.
#[derive(Debug)]
pub struct SimRig {
    /// The camera (25 fps; each grab advances the clock by 40 ms).
    pub camera: SimCamera,
    /// The microscope focus drive.
    pub focus: SimFocusDrive,
    /// The dish stage.
    pub stage: SimStage,
    /// The MP-285 through the real driver, in memory.
    pub manipulator: SimManipulator,
    /// The pressure injector.
    pub injector: SimInjector,
    /// The simulated clock every device waits on.
    pub clock: SimClock,
    world: Arc<Mutex<World>>,
    mp285: mp285::sim::SimHandle,
}

impl SimRig {
    /// A rig drawn from `seed`, its clock at the time the MP-285 driver finished opening.
    ///
    /// # Errors
    /// When the options are refused ([`SimOptions::validate`]), or the
    /// in-memory MP-285 driver fails to open (it does not, unless the
    /// simulator itself is broken).
    pub fn new(seed: u64, opts: &SimOptions) -> Result<SimRig, SimError> {
        opts.validate()?;
        let clock = SimClock::new();
        let start_um = hil::manipulator_start_um(seed);
        let cfg = timing::mp285_config();
        let div = f64::from(cfg.status.step_div.max(1));
        let start_steps = start_um.map(|v| (v * div).round() as i32); // ok: |v| <= 1500 um
        let cfg = mp285::sim::SimConfig { start_steps, ..cfg };
        let driver_cfg = mp285::Config {
            envelope_um: opts.envelope_um,
            ..mp285::Config::default()
        };
        let (manipulator, handle) = mp285::sim::in_memory_with(clock.clone(), cfg, driver_cfg)?;
        for f in &opts.faults.mp285 {
            handle.inject(*f);
        }
        let h = handle.clone();
        let source: TipSource = Arc::new(move || h.position_um());
        let world = Arc::new(Mutex::new(World::new(
            seed,
            opts,
            start_um,
            source,
            Some(handle.clone()),
        )));
        Ok(SimRig {
            camera: SimCamera {
                world: world.clone(),
                clock: clock.clone(),
                seq: 0,
            },
            focus: SimFocusDrive {
                world: world.clone(),
                clock: clock.clone(),
            },
            stage: SimStage {
                world: world.clone(),
                clock: clock.clone(),
            },
            manipulator: ::devices::mp285::Mp285Manipulator::new(manipulator),
            injector: SimInjector {
                world: world.clone(),
                clock: clock.clone(),
                wire: Vec::new(),
                pulses: 0,
                fail_on: opts.faults.injector_fails_on,
            },
            clock,
            world,
            mp285: handle,
        })
    }

    /// The ground truth now (looking changes nothing).
    pub fn truth(&self) -> Truth {
        let mut w = lock(&self.world);
        w.settle_stage(rig::Clock::now_ns(&self.clock));
        w.truth()
    }

    /// The dish plan: the stage position of each field of view, in order.
    /// A real rig knows this too (the dish layout); the focal z does not come with it.
    pub fn fields_um(&self) -> Vec<[f64; 2]> {
        lock(&self.world).fields().iter().map(|f| f.center_um).collect()
    }

    /// The fields with their true focal z and target embryos (ground truth).
    pub fn fields(&self) -> Vec<Field> {
        lock(&self.world).fields().to_vec()
    }

    /// The direction from the tip back up the pipette's shaft in the image,
    /// degrees (ground truth: the job's configuration says 0, the
    /// simulated pipette is drawn within 6 degrees of it).
    pub fn pipette_angle_deg(&self) -> f64 {
        lock(&self.world).pipette_angle_deg()
    }

    /// The hidden image <-> manipulator mapping (ground truth).
    pub fn mapping(&self) -> Mapping {
        lock(&self.world).mapping().clone()
    }

    /// The simulated MP-285 controller: position, fault injection, disconnect.
    pub fn mp285(&self) -> &mp285::sim::SimHandle {
        &self.mp285
    }
}

#[cfg(test)]
mod envelope_tests;
#[cfg(test)]
mod stage_tests;
#[cfg(test)]
mod tests;
