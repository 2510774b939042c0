//! The simulated controller behind a real pseudo-terminal, on the wall clock,
//! so any MP-285 client (this driver included, on its hardware code path)
//! can be pointed at the slave device (`/dev/pts/N`).
//!
//! The slave end is closed after the pair is made; clients open it by path.
//! While no client has it open the master reports a hang-up, which the
//! serving thread waits out.

use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use clock::{Clock, SystemClock};
use serialport::{SerialPort, TTYPort};

use crate::sim::controller::{Controller, SimConfig};
use crate::sim::mem::{Shared, SimHandle};

/// How long the serving loop waits for bytes before checking for due replies.
const SLICE: Duration = Duration::from_millis(1);

/// A simulated controller served on a pseudo-terminal by a thread.
#[derive(Debug)]
pub struct PtySim {
    path: String,
    handle: SimHandle,
    quit: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
}

impl PtySim {
    /// Creates the pseudo-terminal and starts serving `cfg` on it.
    pub fn start(cfg: SimConfig) -> io::Result<PtySim> {
        let (mut master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        let path = slave
            .name()
            .ok_or_else(|| io::Error::other("the pseudo-terminal has no slave device name"))?;
        drop(slave);
        master.set_timeout(SLICE).map_err(io::Error::from)?;
        let clock = SystemClock::new();
        let shared = Shared::new(Controller::new(cfg));
        let handle = SimHandle::new(shared.clone(), Arc::new(clock.clone()));
        let quit = Arc::new(AtomicBool::new(false));
        let q = quit.clone();
        let thread = std::thread::Builder::new()
            .name("mp285-sim".into())
            .spawn(move || serve(master, &shared, &clock, &q))?;
        Ok(PtySim {
            path,
            handle,
            quit,
            thread: Some(thread),
        })
    }

    /// The slave device path clients open.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The handle to watch and disturb the controller.
    pub fn handle(&self) -> &SimHandle {
        &self.handle
    }

    /// True once the serving thread has ended (a disconnect fault, or an error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Serves until the thread ends; returns its outcome.
    pub fn wait(mut self) -> io::Result<()> {
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("the mp285-sim thread panicked"))),
            None => Ok(()),
        }
    }

    /// Stops serving and closes the pseudo-terminal.
    pub fn shutdown(mut self) -> io::Result<()> {
        self.quit.store(true, Ordering::SeqCst);
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("the mp285-sim thread panicked"))),
            None => Ok(()),
        }
    }
}

impl Drop for PtySim {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(mut master: TTYPort, shared: &Shared, clock: &SystemClock, quit: &AtomicBool) -> io::Result<()> {
    let mut buf = [0u8; 256];
    let mut out = Vec::new();
    while !quit.load(Ordering::SeqCst) {
        match master.read(&mut buf) {
            Ok(n) => shared.ctl().handle_bytes(clock.now_ns(), &buf[..n]),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
            // No client has the slave open (hang-up): wait for one.
            Err(_) => clock.sleep(Duration::from_millis(5)),
        }
        out.clear();
        let dead = {
            let mut ctl = shared.ctl();
            ctl.poll_transmit(clock.now_ns(), &mut out);
            ctl.is_disconnected()
        };
        if !out.is_empty() {
            // A client that went away loses its reply, as on a real line.
            let _ = master.write_all(&out);
        }
        if dead {
            // Closing the master hangs up the slave: the client sees the link die.
            return Ok(());
        }
    }
    Ok(())
}
