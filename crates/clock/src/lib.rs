//! Time for the rig, injected: control code and drivers read time only
//! through [`Clock`], so a simulated run can replace the wall clock with
//! [`SimClock`], which moves only when someone waits on it.
//!
//! ```
//! use clock::{Clock, SimClock};
//! let clock = SimClock::new();
//! clock.sleep_ns(2_000_000);
//! assert_eq!(clock.now_ns(), 2_000_000);
//! ```
#![warn(missing_docs)]

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Nanoseconds since the clock was started (the run's start).
pub type Nanos = u64;

/// A source of time that can also wait.
pub trait Clock: Send + Sync {
    /// Nanoseconds since this clock's start.
    fn now_ns(&self) -> Nanos;
    /// Waits `ns` nanoseconds (a simulated clock just moves forward).
    fn sleep_ns(&self, ns: Nanos);

    /// [`Clock::now_ns`] as a [`Duration`].
    fn now(&self) -> Duration {
        Duration::from_nanos(self.now_ns())
    }
    /// [`Clock::sleep_ns`] with a [`Duration`].
    fn sleep(&self, d: Duration) {
        self.sleep_ns(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now_ns(&self) -> Nanos {
        (**self).now_ns()
    }
    fn sleep_ns(&self, ns: Nanos) {
        (**self).sleep_ns(ns)
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now_ns(&self) -> Nanos {
        (**self).now_ns()
    }
    fn sleep_ns(&self, ns: Nanos) {
        (**self).sleep_ns(ns)
    }
}

/// Wall-clock time for a real rig: monotonic, from construction.
#[derive(Debug, Clone)]
pub struct SystemClock {
    start: Instant,
}

impl SystemClock {
    /// A clock whose zero is now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn now_ns(&self) -> Nanos {
        u64::try_from(self.start.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
    fn sleep_ns(&self, ns: Nanos) {
        std::thread::sleep(Duration::from_nanos(ns));
    }
}

/// Simulated time shared by every clone: it advances only through
/// [`Clock::sleep_ns`] or [`SimClock::advance_to`], never by itself.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    now: Arc<AtomicU64>,
}

impl SimClock {
    /// A simulated clock at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward to `t` (never backward).
    pub fn advance_to(&self, t: Nanos) {
        self.now.fetch_max(t, Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> Nanos {
        self.now.load(Ordering::SeqCst)
    }
    fn sleep_ns(&self, ns: Nanos) {
        self.now.fetch_add(ns, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_moves_only_when_asked_and_is_shared() {
        let a = SimClock::new();
        let b = a.clone();
        assert_eq!(a.now_ns(), 0);
        b.sleep(Duration::from_millis(3));
        assert_eq!(a.now_ns(), 3_000_000);
        a.advance_to(1_000);
        assert_eq!(b.now_ns(), 3_000_000, "advance_to never goes back");
        a.advance_to(5_000_000);
        assert_eq!(b.now(), Duration::from_millis(5));
    }

    #[test]
    fn system_clock_is_monotonic() {
        let c = SystemClock::new();
        let t0 = c.now_ns();
        c.sleep_ns(1_000_000);
        assert!(c.now_ns() >= t0 + 1_000_000);
    }
}
