//! The dish stage of a rig without a motorised stage: one field of view at
//! (0, 0). It refuses any other position rather than pretending to move, so
//! a job planned over several fields stops safely instead of injecting the
//! same field twice.

use rig::{ErrorKind, Stage};

/// A move the fixed stage cannot make.
#[derive(Debug, thiserror::Error)]
#[error("this rig has no motorised stage; it cannot move to ({x_um}, {y_um}) um")]
pub struct NoStage {
    /// The refused x, um.
    pub x_um: f64,
    /// The refused y, um.
    pub y_um: f64,
}

impl rig::Error for NoStage {
    fn kind(&self) -> ErrorKind {
        ErrorKind::OutOfRange
    }
}

/// The stage of a rig without a motorised stage: one field at (0, 0).
#[derive(Debug, Default)]
pub struct FixedStage;

impl Stage for FixedStage {
    type Error = NoStage;

    fn position_um(&mut self) -> Result<[f64; 2], NoStage> {
        Ok([0.0, 0.0])
    }

    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), NoStage> {
        // Exact comparison on purpose: the only field is the literal origin.
        if target == [0.0, 0.0] {
            Ok(())
        } else {
            Err(NoStage {
                x_um: target[0],
                y_um: target[1],
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixed_stage_stays_at_its_one_field_and_refuses_others() {
        let mut s = FixedStage;
        assert_eq!(s.position_um().expect("position"), [0.0, 0.0]);
        s.move_to_um([0.0, 0.0]).expect("the one field");
        let err = s.move_to_um([100.0, 0.0]).expect_err("no stage");
        assert_eq!(rig::Error::kind(&err), ErrorKind::OutOfRange);
        assert!(err.to_string().contains("no motorised stage"), "{err}");
    }
}
