//! The simulated devices: each holds the shared world and the simulated
//! clock, and moves the clock only by the time its own action takes.

use std::sync::{Arc, Mutex, MutexGuard};

use clock::{Clock, SimClock};
use numfmt::Num;

use crate::timing::{
    focus_ramp, stage_ramp, EXPOSURE_NS, FOCUS_SETTLE_NS, FRAME_NS, INJECTOR_REPLY_NS, READOUT_NS,
    STAGE_SETTLE_NS,
};
use crate::world::{StageMotion, World, FOCUS_RANGE_UM, HEIGHT, STAGE_RANGE_UM, WIDTH};
use rig::{Camera, ErrorKind, FocusDrive, Frame, Injector, Stage, WireRecord};

/// Largest pulse the simulated injector accepts, ms.
pub const MAX_PULSE_MS: f64 = 10_000.0;
/// Largest pressure the simulated injector accepts, kPa.
pub const MAX_PRESSURE_KPA: f64 = 700.0;

/// What a simulated device refused, or what went wrong underneath it.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A target outside the device's travel.
    #[error("{device}: {what} {} is outside the allowed {}..{}", Num(*value), Num(*min), Num(*max))]
    OutOfRange {
        /// Which device.
        device: &'static str,
        /// Which quantity.
        what: &'static str,
        /// The value asked for.
        value: f64,
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
    },
    /// A value that is not a number.
    #[error("{device}: {what} must be a finite number, got {}", Num(*value))]
    NotFinite {
        /// Which device.
        device: &'static str,
        /// Which quantity.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// The simulated valve box answered an error (a fault injected on purpose).
    #[error("injector: pulse {pulse} refused: the box answered \"ERR\"")]
    Refused {
        /// Which pulse, from 1.
        pulse: usize,
    },
    /// The simulated MP-285 could not be opened.
    #[error("simulated MP-285: {source}")]
    Mp285 {
        /// The driver's error.
        #[from]
        source: mp285::Error,
    },
}

impl rig::Error for SimError {
    fn kind(&self) -> ErrorKind {
        match self {
            SimError::OutOfRange { .. } => ErrorKind::OutOfRange,
            SimError::NotFinite { .. } => ErrorKind::InvalidInput,
            SimError::Refused { .. } => ErrorKind::Device,
            SimError::Mp285 { .. } => ErrorKind::Device,
        }
    }
}

/// Locks the world; a panic elsewhere while holding it does not make it unusable.
pub(crate) fn lock(world: &Mutex<World>) -> MutexGuard<'_, World> {
    world.lock().unwrap_or_else(|p| p.into_inner())
}

/// Refuses a `value` of `device` that is not a number or lies outside `range`.
pub(crate) fn check(
    device: &'static str,
    what: &'static str,
    value: f64,
    range: (f64, f64),
) -> Result<(), SimError> {
    if !value.is_finite() {
        return Err(SimError::NotFinite { device, what, value });
    }
    if value < range.0 || value > range.1 {
        return Err(SimError::OutOfRange {
            device,
            what,
            value,
            min: range.0,
            max: range.1,
        });
    }
    Ok(())
}

/// When the exposure of the first frame requested at `now` starts: the
/// sensor runs free at 25 fps, so it is the next frame boundary.
pub(crate) fn next_exposure(now: u64) -> u64 {
    now.div_ceil(FRAME_NS).saturating_mul(FRAME_NS)
}

/// The simulated camera: 1280 x 1024 mono8 at 25 fps.
#[derive(Debug)]
pub struct SimCamera {
    pub(crate) world: Arc<Mutex<World>>,
    pub(crate) clock: SimClock,
    pub(crate) seq: u64,
}

impl Camera for SimCamera {
    type Error = SimError;

    fn size(&self) -> (usize, usize) {
        (WIDTH, HEIGHT)
    }

    /// Waits for the next exposure, renders what the microscope shows then,
    /// stamps the frame with the exposure's start, and returns once it has
    /// been read out.
    fn grab(&mut self, frame: &mut Frame) -> Result<(), SimError> {
        let t = next_exposure(self.clock.now_ns());
        self.clock.advance_to(t + EXPOSURE_NS / 2);
        {
            let mut w = lock(&self.world);
            w.settle_stage(self.clock.now_ns());
            w.grab(self.seq, &mut frame.data);
        }
        frame.width = WIDTH;
        frame.height = HEIGHT;
        frame.t_ns = t;
        frame.seq = self.seq;
        self.seq += 1;
        self.clock.advance_to(t + EXPOSURE_NS + READOUT_NS);
        Ok(())
    }
}

/// The simulated focus drive: objective z in um, 0..12 mm.
#[derive(Debug)]
pub struct SimFocusDrive {
    pub(crate) world: Arc<Mutex<World>>,
    pub(crate) clock: SimClock,
}

impl FocusDrive for SimFocusDrive {
    type Error = SimError;

    fn z_um(&mut self) -> Result<f64, SimError> {
        Ok(lock(&self.world).focus_z_um)
    }

    fn move_z_um(&mut self, z: f64) -> Result<(), SimError> {
        check("focus", "z um", z, FOCUS_RANGE_UM)?;
        let from = {
            let mut w = lock(&self.world);
            let from = w.focus_z_um;
            w.focus_z_um = z;
            from
        };
        self.clock
            .sleep_ns(focus_ramp().duration_ns(z - from) + FOCUS_SETTLE_NS);
        Ok(())
    }
}

/// The simulated dish stage: x, y in um, +/-50 mm.
#[derive(Debug)]
pub struct SimStage {
    pub(crate) world: Arc<Mutex<World>>,
    pub(crate) clock: SimClock,
}

impl Stage for SimStage {
    type Error = SimError;

    fn position_um(&mut self) -> Result<[f64; 2], SimError> {
        let mut w = lock(&self.world);
        w.settle_stage(self.clock.now_ns());
        Ok(w.stage_um)
    }

    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), SimError> {
        self.start_move_um(target)?;
        self.wait()
    }

    /// The dish moves in the background along a straight line (the axes
    /// together, the longer one setting the time); the world shows it where
    /// it is at each moment. A move asked for while one is under way waits
    /// for it: two moves of the stage never overlap.
    fn start_move_um(&mut self, target: [f64; 2]) -> Result<(), SimError> {
        check("stage", "x um", target[0], STAGE_RANGE_UM)?;
        check("stage", "y um", target[1], STAGE_RANGE_UM)?;
        self.wait()?;
        let now = self.clock.now_ns();
        let mut w = lock(&self.world);
        let from = w.stage_um;
        let d = (target[0] - from[0]).abs().max((target[1] - from[1]).abs());
        let end_ns = now + stage_ramp().duration_ns(d);
        w.start_stage_motion(StageMotion {
            from,
            to: target,
            start_ns: now,
            end_ns,
            settled_ns: end_ns + STAGE_SETTLE_NS,
        });
        Ok(())
    }

    fn wait(&mut self) -> Result<(), SimError> {
        let settled = lock(&self.world).stage_motion.map(|m| m.settled_ns);
        if let Some(t) = settled {
            self.clock.advance_to(t);
            lock(&self.world).settle_stage(self.clock.now_ns());
        }
        Ok(())
    }
}

/// The simulated pressure injector; every pulse is recorded as ground truth.
#[derive(Debug)]
pub struct SimInjector {
    pub(crate) world: Arc<Mutex<World>>,
    pub(crate) clock: SimClock,
    pub(crate) wire: Vec<WireRecord>,
    pub(crate) pulses: usize,
    pub(crate) fail_on: Option<usize>,
}

impl Injector for SimInjector {
    type Error = SimError;

    /// Deposits a bolus where the tip really is (only inside a pierced
    /// embryo), then waits out the pulse.
    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), SimError> {
        check("injector", "pressure kPa", pressure_kpa, (0.0, MAX_PRESSURE_KPA))?;
        check("injector", "duration ms", duration_ms, (0.0, MAX_PULSE_MS))?;
        let t = self.clock.now_ns();
        let ms = (duration_ms.round() as u64).max(1); // ok: checked within 0..MAX_PULSE_MS
        self.pulses += 1;
        if self.fail_on == Some(self.pulses) {
            self.wire.push(WireRecord {
                t_ns: t,
                device: "injector",
                sent: true,
                bytes: format!("P {ms}\n").into_bytes(),
                note: format!("pulse {ms} ms"),
            });
            self.clock.sleep_ns(INJECTOR_REPLY_NS);
            self.wire.push(WireRecord {
                t_ns: self.clock.now_ns(),
                device: "injector",
                sent: false,
                bytes: b"ERR\n".to_vec(),
                note: "reply \"ERR\"".into(),
            });
            return Err(SimError::Refused { pulse: self.pulses });
        }
        // The same bytes as the real valve box's line protocol; where the
        // sample really went is ground truth, kept by the world, never in a note.
        {
            let mut w = lock(&self.world);
            w.settle_stage(t);
            w.inject(t, pressure_kpa, duration_ms);
        }
        self.wire.push(WireRecord {
            t_ns: t,
            device: "injector",
            sent: true,
            bytes: format!("P {ms}\n").into_bytes(),
            note: format!(
                "pulse {ms} ms (requested {duration_ms} ms; pressure {pressure_kpa} kPa is set on the box)"
            ),
        });
        self.clock.sleep_ns(INJECTOR_REPLY_NS);
        self.wire.push(WireRecord {
            t_ns: self.clock.now_ns(),
            device: "injector",
            sent: false,
            bytes: b"OK\n".to_vec(),
            note: "reply \"OK\"".into(),
        });
        let end = t + (duration_ms * 1e6).round() as u64;
        self.clock.advance_to(end);
        Ok(())
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        out.append(&mut self.wire);
    }
}
