//! SIGINT and SIGTERM stop motion first.
//!
//! This module owns the process's handling of the two signals a person (or
//! a service manager) uses to end a command. [`watch`] replaces their
//! default action, which would end the process at once and leave a move
//! running on the controller, with the flag pattern: the signal handler
//! only wakes a thread of ours (signal-hook's self-pipe), and that thread,
//! outside signal context, records the signal and calls every stop
//! registered with [`Watch::on_signal`] (the MP-285 driver's
//! [`mp285::Interrupt`], whose driver thread then sends 0x03 within one
//! read slice). The command notices [`Watch::caught`], finishes its bounded
//! stop sequence (read the position, close what it has open) and returns a
//! [`Stopped`] error, which `main` turns into exit status 130.
//!
//! Every later signal calls the stops again (a second Ctrl-C also stops a
//! withdrawal); none of them ends the process by force, because a process
//! that dies before its driver has sent 0x03 leaves the arm moving.

use std::fmt;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// The exit status of a command ended by SIGINT or SIGTERM.
pub const EXIT_STOPPED: u8 = 130;

/// A signal that asks the program to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// Ctrl-C at the terminal.
    Int,
    /// `kill`, or a service manager stopping the program.
    Term,
}

impl fmt::Display for Signal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Signal::Int => "SIGINT",
            Signal::Term => "SIGTERM",
        })
    }
}

/// A stop to call when a signal comes: it must return at once (set a flag).
type Stop = Box<dyn Fn() + Send>;

#[derive(Default)]
struct State {
    caught: Option<Signal>,
    stops: Vec<Stop>,
}

/// The process's watch on SIGINT and SIGTERM (cheap to clone).
#[derive(Clone)]
pub struct Watch {
    state: Arc<Mutex<State>>,
}

impl fmt::Debug for Watch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Watch")
            .field("caught", &self.caught())
            .finish_non_exhaustive()
    }
}

impl Watch {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A stop that panicked must not disable the others.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Calls `stop` at every SIGINT or SIGTERM from now on, and at once if
    /// one has already come (a signal during setup still stops what follows).
    pub fn on_signal(&self, stop: impl Fn() + Send + 'static) {
        let mut st = self.lock();
        if st.caught.is_some() {
            stop();
        }
        st.stops.push(Box::new(stop));
    }

    /// The first signal that came, if any.
    pub fn caught(&self) -> Option<Signal> {
        self.lock().caught
    }

    /// Records `sig` and calls every stop (what the watching thread does).
    fn deliver(&self, sig: Signal) {
        let mut st = self.lock();
        st.caught.get_or_insert(sig);
        for stop in &st.stops {
            stop();
        }
    }
}

static WATCH: OnceLock<Watch> = OnceLock::new();

/// Starts watching SIGINT and SIGTERM (once per process; later calls return
/// the same watch). From then on the signals no longer end the process:
/// the command must check [`Watch::caught`] and return.
///
/// # Errors
/// The signal handlers or the watching thread could not be set up.
pub fn watch() -> std::io::Result<Watch> {
    if let Some(w) = WATCH.get() {
        return Ok(w.clone());
    }
    let mut signals = Signals::new([SIGINT, SIGTERM])?;
    let w = Watch {
        state: Arc::new(Mutex::new(State::default())),
    };
    let mine = w.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                mine.deliver(if sig == SIGTERM { Signal::Term } else { Signal::Int });
            }
        })?;
    // Two threads racing here would both have registered; keep the first.
    Ok(WATCH.get_or_init(|| w).clone())
}

/// The error a command returns once a signal has stopped it; `main` exits
/// with [`EXIT_STOPPED`]. Its text is "SIGINT: stopped WHAT", followed by
/// whatever the command found (where the arm stopped).
#[derive(Debug, Clone, thiserror::Error)]
#[error("{signal}: stopped {what}")]
pub struct Stopped {
    /// The signal.
    pub signal: Signal,
    /// What was stopped, e.g. "the move to (12000, 0, 0) um".
    pub what: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::{Duration, Instant};

    fn fresh() -> Watch {
        Watch {
            state: Arc::new(Mutex::new(State::default())),
        }
    }

    #[test]
    fn every_signal_calls_every_stop_and_the_first_is_kept() {
        let w = fresh();
        let n = Arc::new(AtomicUsize::new(0));
        let m = n.clone();
        w.on_signal(move || {
            m.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(w.caught(), None);
        w.deliver(Signal::Term);
        w.deliver(Signal::Int);
        assert_eq!(n.load(Ordering::SeqCst), 2);
        assert_eq!(w.caught(), Some(Signal::Term));
    }

    #[test]
    fn a_stop_registered_after_the_signal_is_called_at_once() {
        let w = fresh();
        w.deliver(Signal::Int);
        let n = Arc::new(AtomicUsize::new(0));
        let m = n.clone();
        w.on_signal(move || {
            m.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(n.load(Ordering::SeqCst), 1);
    }

    #[test]
    fn a_real_sigterm_reaches_the_stop_and_does_not_end_the_process() {
        let w = watch().unwrap_or_else(|e| panic!("{e}"));
        let n = Arc::new(AtomicUsize::new(0));
        let m = n.clone();
        w.on_signal(move || {
            m.fetch_add(1, Ordering::SeqCst);
        });
        signal_hook::low_level::raise(SIGTERM).unwrap_or_else(|e| panic!("{e}"));
        let t0 = Instant::now();
        while n.load(Ordering::SeqCst) == 0 && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(n.load(Ordering::SeqCst), 1, "the stop was called once");
        assert_eq!(w.caught(), Some(Signal::Term));
    }
}
