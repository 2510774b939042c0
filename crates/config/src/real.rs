//! The real devices a rig file can name, one enum per device so a job is
//! built once whatever the mix of backends. Each forwards to its backend
//! and keeps the backend's typed error.

use devices::focus_mp285::{FocusError, Mp285Focus};
use devices::injector_serial::{CommandInjector, InjectorError, LineTrigger};
use devices::mcap::{McapCamera, McapError};
use devices::mp285::Mp285Manipulator;
use devices::sequence::{SequenceCamera, SequenceError};
use devices::stage::{FixedStage, ManualStage, ManualStageError, Mp285Stage, Mp285StageError, NoStage};
use devices::stream::{StreamCamera, StreamError};
use devices::v4l2::V4l2Error;
use devices::zstack::{ZStackCamera, ZStackError, ZStackFocus};
use rig::oriented::Oriented;
use rig::{Camera, Clock, ErrorKind, FocusDrive, Frame, Injector, Stage, WireRecord};

/// An open serial port.
pub type Port = Box<dyn serialport::SerialPort>;

/// The manipulator of a rig file: an MP-285 on its port, axes flipped by `axis_sign`.
pub type RealManipulator<C> = Oriented<Mp285Manipulator<Port, C>>;

/// Why a camera of a rig file failed.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The image-sequence camera.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// The z-stack camera.
    #[error(transparent)]
    Zstack(#[from] ZStackError),
    /// The MCAP replay camera.
    #[error(transparent)]
    Mcap(#[from] McapError),
    /// The V4L2 camera.
    #[error(transparent)]
    V4l2(#[from] V4l2Error),
    /// The stream camera.
    #[error(transparent)]
    Stream(#[from] StreamError),
}

impl rig::Error for CameraError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Sequence(e) => rig::Error::kind(e),
            Self::Zstack(e) => rig::Error::kind(e),
            Self::Mcap(e) => rig::Error::kind(e),
            Self::V4l2(e) => rig::Error::kind(e),
            Self::Stream(e) => rig::Error::kind(e),
        }
    }
}

/// The camera of a rig file.
#[derive(Debug)]
pub enum RealCamera<C: Clock> {
    /// Image files at a rate.
    Sequence(SequenceCamera<C>),
    /// The planes of a z-stack (with [`RealFocus::Zstack`]).
    Zstack(ZStackCamera<C>),
    /// The frames of a recorded log.
    Mcap(McapCamera<C>),
    /// A V4L2 camera.
    #[cfg(target_os = "linux")]
    V4l2(devices::v4l2::V4l2Camera<C>),
    /// Frames from a bridge process.
    Stream(StreamCamera<C>),
}

impl<C: Clock> RealCamera<C> {
    /// What this camera is, for `doctor` ("(12 files) ").
    pub fn label(&self) -> String {
        match self {
            Self::Sequence(c) => format!("({} files) ", c.files().len()),
            Self::Zstack(c) => format!("(z-stack of {} planes) ", c.planes().len()),
            Self::Mcap(c) => c.label(),
            #[cfg(target_os = "linux")]
            Self::V4l2(v) => format!("({:?}, driver rate {:.1} fps) ", v.format(), v.fps()),
            Self::Stream(s) => format!("(stream bridge at {}) ", s.address()),
        }
    }

    /// How many frames can be grabbed before the source runs out (None: no end).
    pub fn frames_left(&self) -> Option<usize> {
        match self {
            Self::Sequence(c) if !c.looped() => Some(c.files().len()),
            _ => None,
        }
    }
}

impl<C: Clock> Camera for RealCamera<C> {
    type Error = CameraError;

    fn size(&self) -> (usize, usize) {
        match self {
            Self::Sequence(c) => c.size(),
            Self::Zstack(c) => c.size(),
            Self::Mcap(c) => c.size(),
            #[cfg(target_os = "linux")]
            Self::V4l2(c) => c.size(),
            Self::Stream(c) => c.size(),
        }
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        match self {
            Self::Sequence(c) => Ok(c.grab(frame)?),
            Self::Zstack(c) => Ok(c.grab(frame)?),
            Self::Mcap(c) => Ok(c.grab(frame)?),
            #[cfg(target_os = "linux")]
            Self::V4l2(c) => Ok(c.grab(frame)?),
            Self::Stream(c) => Ok(c.grab(frame)?),
        }
    }
}

/// Why the focus drive of a rig file failed.
#[derive(Debug, thiserror::Error)]
pub enum FocusDriveError {
    /// The MP-285 focus drive.
    #[error(transparent)]
    Mp285(#[from] FocusError),
    /// The z-stack's focus.
    #[error(transparent)]
    Zstack(#[from] ZStackError),
}

impl rig::Error for FocusDriveError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Mp285(e) => rig::Error::kind(e),
            Self::Zstack(e) => rig::Error::kind(e),
        }
    }
}

/// The focus drive of a rig file.
#[derive(Debug)]
pub enum RealFocus<C: Clock> {
    /// An axis of an MP-285.
    Mp285(Box<Mp285Focus<Port, C>>),
    /// The planes of the z-stack camera.
    Zstack(ZStackFocus),
}

impl<C: Clock> FocusDrive for RealFocus<C> {
    type Error = FocusDriveError;

    fn z_um(&mut self) -> Result<f64, FocusDriveError> {
        match self {
            Self::Mp285(f) => Ok(f.z_um()?),
            Self::Zstack(f) => Ok(f.z_um()?),
        }
    }

    fn move_z_um(&mut self, z: f64) -> Result<(), FocusDriveError> {
        match self {
            Self::Mp285(f) => Ok(f.move_z_um(z)?),
            Self::Zstack(f) => Ok(f.move_z_um(z)?),
        }
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        match self {
            Self::Mp285(f) => f.drain_wire(out),
            Self::Zstack(f) => f.drain_wire(out),
        }
    }
}

/// The injector of a rig file.
#[derive(Debug)]
pub enum RealInjector<C: Clock> {
    /// A pulse on DTR or RTS.
    Trigger(LineTrigger<Port, C>),
    /// A `P <ms>` command box.
    Command(CommandInjector<Port, C>),
}

impl<C: Clock> Injector for RealInjector<C> {
    type Error = InjectorError;

    fn pulse(&mut self, pressure_kpa: f64, duration_ms: f64) -> Result<(), InjectorError> {
        match self {
            Self::Trigger(t) => t.pulse(pressure_kpa, duration_ms),
            Self::Command(c) => c.pulse(pressure_kpa, duration_ms),
        }
    }

    fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        match self {
            Self::Trigger(t) => t.drain_wire(out),
            Self::Command(c) => c.drain_wire(out),
        }
    }
}

/// Why the stage of a rig file failed.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The fixed stage was asked to move.
    #[error(transparent)]
    Fixed(#[from] NoStage),
    /// The operator stopped, or the prompt went unanswered.
    #[error(transparent)]
    Manual(#[from] ManualStageError),
    /// The MP-285 stage.
    #[error(transparent)]
    Mp285(#[from] Mp285StageError),
}

impl rig::Error for StageError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Fixed(e) => rig::Error::kind(e),
            Self::Manual(e) => rig::Error::kind(e),
            Self::Mp285(e) => rig::Error::kind(e),
        }
    }
}

/// The dish stage of a rig file.
#[derive(Debug)]
pub enum RealStage<C: Clock> {
    /// One field of view.
    Fixed(FixedStage),
    /// Moved by the operator, prompted field by field.
    Manual(ManualStage),
    /// The x and y axes of an MP-285.
    Mp285(Box<Mp285Stage<Port, C>>),
}

impl<C: Clock> Stage for RealStage<C> {
    type Error = StageError;

    fn position_um(&mut self) -> Result<[f64; 2], StageError> {
        match self {
            Self::Fixed(s) => Ok(s.position_um()?),
            Self::Manual(s) => Ok(s.position_um()?),
            Self::Mp285(s) => Ok(s.position_um()?),
        }
    }

    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), StageError> {
        match self {
            Self::Fixed(s) => Ok(s.move_to_um(target)?),
            Self::Manual(s) => Ok(s.move_to_um(target)?),
            Self::Mp285(s) => Ok(s.move_to_um(target)?),
        }
    }
}
