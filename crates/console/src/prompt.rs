//! Questions the rig asks the operator through the page: a manual stage's
//! "move the dish to field N, then Continue". The job's thread waits in
//! [`ConsolePrompt::ask`] with the pipette raised; the operator in control
//! answers with Continue, STOP answers Stop, and so does a shutdown.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use devices::stage::{Answer, Prompt};

use crate::Shutdown;

/// How often a waiting question looks at the shutdown flag.
const WAIT_SLICE: Duration = Duration::from_millis(100);

#[derive(Debug, Default)]
struct Pending {
    question: Option<String>,
    answer: Option<Answer>,
}

/// The console's side of a question: shown by `/api/state`, answered by
/// `/api/action/continue` or STOP. Cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct ConsolePrompt {
    inner: Arc<(Mutex<Pending>, Condvar)>,
    shutdown: Shutdown,
}

impl ConsolePrompt {
    /// A prompt that answers Stop once `shutdown` is requested.
    pub fn new(shutdown: Shutdown) -> Self {
        Self {
            inner: Arc::default(),
            shutdown,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Pending> {
        self.inner.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The question waiting for an answer, if any.
    pub fn question(&self) -> Option<String> {
        self.lock().question.clone()
    }

    /// Answers the waiting question; false when there is none.
    pub fn answer(&self, a: Answer) -> bool {
        let mut p = self.lock();
        if p.question.is_none() {
            return false;
        }
        p.answer = Some(a);
        self.inner.1.notify_all();
        true
    }
}

impl Prompt for ConsolePrompt {
    fn ask(&mut self, message: &str) -> std::io::Result<Answer> {
        let mut p = self.lock();
        p.question = Some(message.to_string());
        p.answer = None;
        let answer = loop {
            if let Some(a) = p.answer.take() {
                break a;
            }
            if self.shutdown.requested() {
                break Answer::Stop;
            }
            p = self
                .inner
                .1
                .wait_timeout(p, WAIT_SLICE)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        };
        p.question = None;
        Ok(answer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_question_waits_for_its_answer_and_a_shutdown_stops_it() {
        let prompt = ConsolePrompt::new(Shutdown::new());
        assert!(!prompt.answer(Answer::Continue), "nothing to answer yet");
        let mut asker = prompt.clone();
        let t = std::thread::spawn(move || asker.ask("move the dish").expect("answer"));
        while prompt.question().is_none() {
            std::thread::sleep(Duration::from_millis(2));
        }
        assert_eq!(prompt.question().as_deref(), Some("move the dish"));
        assert!(prompt.answer(Answer::Continue));
        assert_eq!(t.join().expect("thread"), Answer::Continue);
        assert_eq!(prompt.question(), None, "answered questions go away");

        let shutdown = Shutdown::new();
        let mut asker = ConsolePrompt::new(shutdown.clone());
        let t = std::thread::spawn(move || asker.ask("move the dish").expect("answer"));
        shutdown.request();
        assert_eq!(t.join().expect("thread"), Answer::Stop);
    }
}
