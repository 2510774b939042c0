//! The world of a hardware-in-the-loop rig (`microinject rig-sim`): the same
//! seeded dish, optics and pipette as [`crate::SimRig`], but with no
//! simulated devices and no simulated clock. The caller serves real device
//! interfaces (MP-285 controllers on pseudo-terminals, a stream camera) on
//! the wall clock and tells the world where the focus and the stage are at
//! the instant it renders or injects; the manipulator is read through the
//! [`TipSource`] whenever the world needs the tip. Positions are functions
//! of time while moves run, because the controllers interpolate them.

use mp285::sim::SimHandle;

use crate::options::SimOptions;
use crate::world::{Field, Injection, TipSource, Truth, World};
use rig::Nanos;

/// The simulated world behind real interfaces.
#[derive(Debug)]
pub struct HilWorld {
    world: World,
}

/// Where the manipulator powers up for `seed`, um (the same as [`crate::SimRig`]'s).
pub fn manipulator_start_um(seed: u64) -> [f64; 3] {
    let mut rng = synth::rng::Rng::stream(seed, 0x4D50);
    [
        rng.range(-1500.0, 1500.0).round(),
        rng.range(-1500.0, 1500.0).round(),
        rng.range(-1000.0, 1000.0).round(),
    ]
}

impl HilWorld {
    /// The world of `seed`; `tip` reads the manipulator's position now, um,
    /// and must start at [`manipulator_start_um`]`(seed)`; `moves` is the
    /// manipulator's simulated controller, whose every move the world checks
    /// for contacts with the embryos (none: no move is checked).
    pub fn new(seed: u64, opts: &SimOptions, tip: TipSource, moves: Option<SimHandle>) -> HilWorld {
        HilWorld {
            world: World::new(seed, opts, manipulator_start_um(seed), tip, moves),
        }
    }

    /// The focus-drive z at power-up, um.
    pub fn focus_z_um(&self) -> f64 {
        self.world.focus_z_um
    }

    /// The stage position at power-up, um.
    pub fn stage_um(&self) -> [f64; 2] {
        self.world.stage_um
    }

    /// Where the focus drive is now, um.
    pub fn set_focus_z_um(&mut self, z: f64) {
        self.world.focus_z_um = z;
    }

    /// Where the stage is now, um.
    pub fn set_stage_um(&mut self, xy: [f64; 2]) {
        self.world.stage_um = xy;
    }

    /// Renders frame number `seq` as the microscope shows it now into `out` (1280 x 1024 mono8).
    pub fn grab(&mut self, seq: u64, out: &mut Vec<u8>) {
        self.world.grab(seq, out);
    }

    /// Fires the injector at `t_ns`: where the sample really went.
    pub fn inject(&mut self, t_ns: Nanos, pressure_kpa: f64, duration_ms: f64) -> Injection {
        self.world.inject(t_ns, pressure_kpa, duration_ms)
    }

    /// The ground truth now.
    pub fn truth(&mut self) -> Truth {
        self.world.truth()
    }

    /// The fields of the dish with their stage positions.
    pub fn fields(&self) -> &[Field] {
        self.world.fields()
    }

    /// Embryos whose chorion the tip pierced but that never received a
    /// sample: the tip went into an embryo it was not injecting.
    pub fn pierced_without_sample(&self) -> usize {
        self.world.pierced_without_sample()
    }
}

mod serve;
pub use serve::{HilRig, HilTruth};
