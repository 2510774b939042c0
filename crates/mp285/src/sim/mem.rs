//! The simulated controller in memory: a [`MemPort`] that is `Read + Write`
//! and a cheap [`SimHandle`] to watch and disturb the controller.
//!
//! Time is a shared [`clock::SimClock`]. A read that finds nothing to
//! deliver moves the clock to the controller's next deadline, or by the read
//! timeout and then returns [`std::io::ErrorKind::TimedOut`]: the simulation
//! advances only while the driver waits, so a 10 s move takes microseconds.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use clock::{Clock, SimClock};

use crate::driver::{Config, Driver};
use crate::error::Error;
use crate::sim::controller::{Controller, EndedMove, Motion, SimConfig};
use crate::sim::fault::Fault;
use crate::status::Status;

/// Default read timeout of a [`MemPort`], simulated: the driver's polling slice.
pub const MEM_READ_TIMEOUT_NS: u64 = 5_000_000;

#[derive(Debug, Default)]
struct Gate {
    pause_at: Option<u64>,
    parked: bool,
}

#[derive(Debug)]
pub(crate) struct Shared {
    ctl: Mutex<Controller>,
    gate: Mutex<Gate>,
    cv: Condvar,
}

impl Shared {
    pub(crate) fn new(ctl: Controller) -> Arc<Shared> {
        Arc::new(Shared {
            ctl: Mutex::new(ctl),
            gate: Mutex::new(Gate::default()),
            cv: Condvar::new(),
        })
    }

    /// The controller; a panic elsewhere while holding it does not make it unusable.
    pub(crate) fn ctl(&self) -> MutexGuard<'_, Controller> {
        self.ctl.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn gate(&self) -> MutexGuard<'_, Gate> {
        self.gate.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Watches and disturbs a simulated controller from any thread.
#[derive(Clone)]
pub struct SimHandle {
    shared: Arc<Shared>,
    clock: Arc<dyn Clock>,
}

impl std::fmt::Debug for SimHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimHandle")
            .field("now_ns", &self.clock.now_ns())
            .finish_non_exhaustive()
    }
}

impl SimHandle {
    pub(crate) fn new(shared: Arc<Shared>, clock: Arc<dyn Clock>) -> SimHandle {
        SimHandle { shared, clock }
    }

    /// Position in microsteps at the clock's current time.
    pub fn position_steps(&self) -> [i32; 3] {
        let now = self.clock.now_ns();
        self.shared.ctl().position_at(now)
    }

    /// Position in um at the clock's current time (interpolated during a move).
    pub fn position_um(&self) -> [f64; 3] {
        let now = self.clock.now_ns();
        let ctl = self.shared.ctl();
        let div = f64::from(ctl.status().step_div.max(1));
        ctl.position_at(now).map(|s| f64::from(s) / div)
    }

    /// Every move that has ended since the last call, oldest first, into
    /// `out`; returns how many the controller dropped unread (its record is
    /// bounded), in all.
    pub fn drain_moves(&self, out: &mut Vec<EndedMove>) -> u64 {
        let now = self.clock.now_ns();
        let mut ctl = self.shared.ctl();
        ctl.drain_moves(now, out);
        ctl.moves_dropped()
    }

    /// The move under way now, if any.
    pub fn current_move(&self) -> Option<Motion> {
        self.shared.ctl().motion().cloned()
    }

    /// True while a move runs (or is stalled).
    pub fn is_moving(&self) -> bool {
        self.shared.ctl().is_moving()
    }

    /// The controller's status block now.
    pub fn status(&self) -> Status {
        self.shared.ctl().status()
    }

    /// Arms a fault for the `nth` matching command from now.
    pub fn inject(&self, f: Fault) {
        self.shared.ctl().arm(f);
    }

    /// Cuts the link now.
    pub fn disconnect(&self) {
        let now = self.clock.now_ns();
        self.shared.ctl().disconnect(now);
    }

    /// True once the link is dead.
    pub fn is_disconnected(&self) -> bool {
        self.shared.ctl().is_disconnected()
    }

    /// The command letters the controller has parsed (0x03 for interrupts, `?` for bad commands).
    pub fn commands(&self) -> Vec<u8> {
        self.shared.ctl().commands().to_vec()
    }

    /// Every byte the controller has received.
    pub fn raw_received(&self) -> Vec<u8> {
        self.shared.ctl().raw_received().to_vec()
    }

    /// Runs `f` on the controller (for inspection and fine-grained control).
    pub fn with_controller<R>(&self, f: impl FnOnce(&mut Controller) -> R) -> R {
        f(&mut self.shared.ctl())
    }

    /// The clock's current time.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// In-memory only: reads will not move the clock past `t`; a reader that
    /// reaches it parks until [`SimHandle::resume`]. Lets a test act at an
    /// exact simulated instant, e.g. an e-stop in the middle of a move.
    pub fn pause_at(&self, t: u64) {
        self.shared.gate().pause_at = Some(t);
    }

    /// Blocks until a reader has parked at the pause point.
    pub fn wait_parked(&self) {
        let mut g = self.shared.gate();
        while !g.parked {
            g = self.shared.cv.wait(g).unwrap_or_else(|p| p.into_inner());
        }
    }

    /// Lifts the pause point.
    pub fn resume(&self) {
        let mut g = self.shared.gate();
        g.pause_at = None;
        g.parked = false;
        self.shared.cv.notify_all();
    }
}

/// A byte port wired to a simulated controller, on a simulated clock.
#[derive(Debug)]
pub struct MemPort {
    shared: Arc<Shared>,
    clock: SimClock,
    inbox: VecDeque<u8>,
    read_timeout_ns: u64,
}

impl MemPort {
    /// A port to a new controller, and a handle to it.
    pub fn new(clock: SimClock, cfg: SimConfig) -> (MemPort, SimHandle) {
        let shared = Shared::new(Controller::new(cfg));
        let handle = SimHandle::new(shared.clone(), Arc::new(clock.clone()));
        let port = MemPort {
            shared,
            clock,
            inbox: VecDeque::new(),
            read_timeout_ns: MEM_READ_TIMEOUT_NS,
        };
        (port, handle)
    }

    /// Sets the simulated read timeout (the driver's polling slice).
    pub fn set_read_timeout_ns(&mut self, ns: u64) {
        self.read_timeout_ns = ns.max(1);
    }

    fn dead() -> io::Error {
        io::Error::new(io::ErrorKind::BrokenPipe, "simulated MP-285 disconnected")
    }

    /// Parks at the pause point if `target` would pass it; true if it parked.
    fn park_if_paused(&self, now: u64, target: u64) -> bool {
        let mut g = self.shared.gate();
        match g.pause_at {
            Some(p) if target > p => {
                self.clock.advance_to(p.max(now));
                g.parked = true;
                self.shared.cv.notify_all();
                while g.pause_at.is_some() {
                    g = self.shared.cv.wait(g).unwrap_or_else(|p| p.into_inner());
                }
                true
            }
            _ => false,
        }
    }
}

impl Read for MemPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let deadline = self.clock.now_ns().saturating_add(self.read_timeout_ns);
        loop {
            let now = self.clock.now_ns();
            let next = {
                let mut ctl = self.shared.ctl();
                let mut due = Vec::new();
                ctl.poll_transmit(now, &mut due);
                self.inbox.extend(due);
                if self.inbox.is_empty() && ctl.is_disconnected() {
                    return Err(Self::dead());
                }
                ctl.poll_timeout()
            };
            if !self.inbox.is_empty() {
                let n = buf.len().min(self.inbox.len());
                for (slot, b) in buf.iter_mut().zip(self.inbox.drain(..n)) {
                    *slot = b;
                }
                return Ok(n);
            }
            if now >= deadline {
                return Err(io::Error::new(io::ErrorKind::TimedOut, "simulated read timeout"));
            }
            let target = next.map_or(deadline, |t| t.min(deadline)).max(now + 1);
            if self.park_if_paused(now, target) {
                continue;
            }
            self.clock.advance_to(target);
        }
    }
}

impl Write for MemPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let now = self.clock.now_ns();
        let mut ctl = self.shared.ctl();
        if ctl.is_disconnected() {
            return Err(Self::dead());
        }
        ctl.handle_bytes(now, buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The driver the simulated rig uses: opened over a [`MemPort`] on `clock`.
pub fn in_memory(clock: SimClock, cfg: SimConfig) -> Result<(Driver<MemPort, SimClock>, SimHandle), Error> {
    in_memory_with(clock, cfg, Config::default())
}

/// [`in_memory`] with a driver configuration.
pub fn in_memory_with(
    clock: SimClock,
    cfg: SimConfig,
    driver_cfg: Config,
) -> Result<(Driver<MemPort, SimClock>, SimHandle), Error> {
    let (port, handle) = MemPort::new(clock.clone(), cfg);
    let driver = Driver::open(port, clock, driver_cfg)?;
    Ok((driver, handle))
}
