//! The dish stage, three ways:
//!
//! - [`FixedStage`]: a rig without a motorised stage, one field of view at
//!   (0, 0). It refuses any other position rather than pretending to move,
//!   so a job planned over several fields stops safely instead of injecting
//!   the same field twice.
//! - [`ManualStage`]: the operator moves the dish by hand. Each move after
//!   the first asks a [`Prompt`] ("move to the next field, then Continue")
//!   and waits for the answer; the job raises the pipette before it moves a
//!   stage, so it waits with the pipette clear of the dish.
//! - [`Mp285Stage`]: the x and y axes of a second MP-285 (or an MPC-200
//!   speaking its protocol) carrying the dish; z is held where it was found.

use std::io::{BufRead, Read, Write};

use clock::Clock;
use rig::{ErrorKind, Stage, WireRecord};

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

/// How the operator answered a prompt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// The dish is in place: go on.
    Continue,
    /// Stop the job here.
    Stop,
}

/// Asks the operator to do something by hand and waits for the answer.
pub trait Prompt: Send {
    /// Shows `message` and blocks until the operator answers.
    ///
    /// # Errors
    /// When the prompt cannot be shown or answered (stdin closed, the console gone).
    fn ask(&mut self, message: &str) -> std::io::Result<Answer>;
}

/// Why a manual stage did not reach the next field.
#[derive(Debug, thiserror::Error)]
pub enum ManualStageError {
    /// The operator chose to stop.
    #[error("the operator stopped at field {field} instead of moving the dish")]
    Stopped {
        /// The field (from 1) that was asked for.
        field: usize,
    },
    /// The prompt could not be shown or answered.
    #[error("no answer to the prompt for field {field}: {reason}")]
    NoAnswer {
        /// The field (from 1) that was asked for.
        field: usize,
        /// Why.
        reason: String,
    },
}

impl rig::Error for ManualStageError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Stopped { .. } => ErrorKind::Interrupted,
            Self::NoAnswer { .. } => ErrorKind::Disconnected,
        }
    }
}

/// A stage the operator moves by hand, field by field.
pub struct ManualStage {
    prompt: Box<dyn Prompt>,
    fields: usize,
    moves: usize,
    at: [f64; 2],
}

impl std::fmt::Debug for ManualStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ManualStage")
            .field("fields", &self.fields)
            .field("moves", &self.moves)
            .finish_non_exhaustive()
    }
}

impl ManualStage {
    /// A stage over `fields` fields of view, asking `prompt` before each one after the first
    /// (the job starts on the field in view).
    pub fn new(prompt: Box<dyn Prompt>, fields: usize) -> Self {
        Self {
            prompt,
            fields,
            moves: 0,
            at: [0.0, 0.0],
        }
    }

    /// The text shown before field `n` (from 1).
    pub fn message(n: usize, of: usize) -> String {
        format!("move the dish to field {n} of {of} (the pipette is raised), then Continue")
    }
}

impl Stage for ManualStage {
    type Error = ManualStageError;

    fn position_um(&mut self) -> Result<[f64; 2], ManualStageError> {
        Ok(self.at)
    }

    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), ManualStageError> {
        self.moves += 1;
        let field = self.moves;
        if field > 1 {
            let message = Self::message(field, self.fields);
            match self.prompt.ask(&message) {
                Ok(Answer::Continue) => {}
                Ok(Answer::Stop) => return Err(ManualStageError::Stopped { field }),
                Err(e) => {
                    return Err(ManualStageError::NoAnswer {
                        field,
                        reason: e.to_string(),
                    })
                }
            }
        }
        self.at = target;
        Ok(())
    }
}

/// Answers prompts on a terminal: the message on `out`, an empty line (Enter)
/// or "c" to continue and "s" or "stop" to stop, read from `input`.
#[derive(Debug)]
pub struct LinePrompt<R, W> {
    input: R,
    out: W,
}

impl<R: BufRead + Send, W: Write + Send> LinePrompt<R, W> {
    /// A prompt reading answers from `input` and writing questions to `out`.
    pub fn new(input: R, out: W) -> Self {
        Self { input, out }
    }
}

/// The longest answer line read (an answer is a word).
const ANSWER_MAX: u64 = 256;

impl<R: BufRead + Send, W: Write + Send> Prompt for LinePrompt<R, W> {
    fn ask(&mut self, message: &str) -> std::io::Result<Answer> {
        loop {
            write!(self.out, "{message} [Enter = Continue, s = Stop]: ")?;
            self.out.flush()?;
            let mut line = String::new();
            let n = (&mut self.input).take(ANSWER_MAX).read_line(&mut line)?;
            if n == 0 {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "the terminal closed (end of input)",
                ));
            }
            match line.trim().to_ascii_lowercase().as_str() {
                "" | "c" | "continue" => return Ok(Answer::Continue),
                "s" | "stop" => return Ok(Answer::Stop),
                other => writeln!(self.out, "{other:?}: press Enter to continue or type s to stop")?,
            }
        }
    }
}

/// Why the MP-285 stage refused or failed a move.
#[derive(Debug, thiserror::Error)]
pub enum Mp285StageError {
    /// The controller or its link failed, or the target is outside its envelope.
    #[error("stage: {0}")]
    Driver(#[from] mp285::Error),
}

impl rig::Error for Mp285StageError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Driver(e) => crate::mp285::kind_of(e),
        }
    }
}

/// The dish stage on the x and y axes of an MP-285; each axis' sign flips its direction.
#[derive(Debug)]
pub struct Mp285Stage<T: Read + Write, C: Clock> {
    driver: mp285::Driver<T, C>,
    sign: [f64; 2],
    /// The controller's z, held through every move.
    z: Option<f64>,
}

impl<T: Read + Write, C: Clock> Mp285Stage<T, C> {
    /// Drives the dish on `driver`'s x and y; stage x = `sign[0]` * controller x, alike for y.
    pub fn new(driver: mp285::Driver<T, C>, sign: [i8; 2]) -> Self {
        Self {
            driver,
            sign: sign.map(|s| if s < 0 { -1.0 } else { 1.0 }),
            z: None,
        }
    }

    /// The driver, for status and velocity.
    pub fn driver_mut(&mut self) -> &mut mp285::Driver<T, C> {
        &mut self.driver
    }

    /// Moves the driver's wire records into `out` as the stage's.
    pub fn drain_wire(&mut self, out: &mut Vec<WireRecord>) {
        crate::mp285::drain_driver(&mut self.driver, "stage", out);
    }
}

impl<T: Read + Write, C: Clock> Stage for Mp285Stage<T, C> {
    type Error = Mp285StageError;

    fn position_um(&mut self) -> Result<[f64; 2], Mp285StageError> {
        let p = self.driver.position_um()?;
        self.z = Some(p[2]);
        Ok([p[0] * self.sign[0], p[1] * self.sign[1]])
    }

    fn move_to_um(&mut self, target: [f64; 2]) -> Result<(), Mp285StageError> {
        let z = match self.z {
            Some(z) => z,
            None => self.driver.position_um()?[2],
        };
        self.z = Some(z);
        let t = [target[0] * self.sign[0], target[1] * self.sign[1], z];
        Ok(self.driver.move_to_um(t)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;
    use std::sync::{Arc, Mutex};

    #[test]
    fn the_fixed_stage_stays_at_its_one_field_and_refuses_others() {
        let mut s = FixedStage;
        assert_eq!(s.position_um().expect("position"), [0.0, 0.0]);
        s.move_to_um([0.0, 0.0]).expect("the one field");
        let err = s.move_to_um([100.0, 0.0]).expect_err("no stage");
        assert_eq!(rig::Error::kind(&err), ErrorKind::OutOfRange);
        assert!(err.to_string().contains("no motorised stage"), "{err}");
    }

    /// Answers from a list and keeps what it was asked.
    struct Scripted {
        answers: Vec<std::io::Result<Answer>>,
        asked: Arc<Mutex<Vec<String>>>,
    }

    impl Prompt for Scripted {
        fn ask(&mut self, message: &str) -> std::io::Result<Answer> {
            self.asked.lock().expect("lock").push(message.to_string());
            if self.answers.is_empty() {
                return Err(std::io::Error::other("no more answers"));
            }
            self.answers.remove(0)
        }
    }

    #[test]
    fn the_manual_stage_asks_before_every_field_but_the_first_and_stops_when_told() {
        let asked = Arc::new(Mutex::new(Vec::new()));
        let prompt = Scripted {
            answers: vec![Ok(Answer::Continue), Ok(Answer::Stop)],
            asked: asked.clone(),
        };
        let mut s = ManualStage::new(Box::new(prompt), 3);
        s.move_to_um([0.0, 0.0]).expect("first field, no question");
        assert!(asked.lock().expect("lock").is_empty());
        s.move_to_um([3000.0, 0.0]).expect("continued");
        assert_eq!(s.position_um().expect("at"), [3000.0, 0.0]);
        let err = s.move_to_um([6000.0, 0.0]).expect_err("stopped");
        assert_eq!(rig::Error::kind(&err), ErrorKind::Interrupted);
        assert!(err.to_string().contains("field 3"), "{err}");
        let asked = asked.lock().expect("lock").clone();
        assert_eq!(asked.len(), 2);
        assert!(
            asked[0].contains("field 2 of 3") && asked[0].contains("Continue"),
            "{asked:?}"
        );
    }

    #[test]
    fn the_terminal_prompt_reads_enter_stop_and_end_of_input() {
        let mut out = Vec::new();
        let mut p = LinePrompt::new(Cursor::new(b"\nwhat\nstop\n".to_vec()), &mut out);
        assert_eq!(p.ask("move").expect("enter"), Answer::Continue);
        assert_eq!(p.ask("move").expect("stop after a retry"), Answer::Stop);
        let err = p.ask("move").expect_err("end of input");
        assert_eq!(err.kind(), std::io::ErrorKind::UnexpectedEof);
        let shown = String::from_utf8(out).expect("utf8");
        assert!(shown.contains("\"what\": press Enter"), "{shown}");
    }

    #[test]
    fn the_mp285_stage_moves_x_and_y_and_holds_z() {
        let (mut driver, sim) =
            mp285::sim::in_memory(clock::SimClock::new(), Default::default()).expect("sim");
        driver.move_to_um([0.0, 0.0, 700.0]).expect("place z");
        let mut stage = Mp285Stage::new(driver, [1, -1]);
        stage.move_to_um([3000.0, 2600.0]).expect("move");
        assert_eq!(sim.position_um(), [3000.0, -2600.0, 700.0]);
        assert_eq!(stage.position_um().expect("pos"), [3000.0, 2600.0]);
        let err = stage.move_to_um([20_000.0, 0.0]).expect_err("beyond the travel");
        assert_eq!(rig::Error::kind(&err), ErrorKind::OutOfRange);
        let mut wire = Vec::new();
        stage.drain_wire(&mut wire);
        assert!(!wire.is_empty() && wire.iter().all(|w| w.device == "stage"));
    }
}
