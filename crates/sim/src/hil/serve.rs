//! The hardware-in-the-loop rig: one [`HilWorld`] behind real interfaces,
//! each with its device's own wire protocol and nothing of the simulator
//! on the client's side:
//!
//! - the manipulator, the focus drive and the stage: simulated MP-285
//!   controllers, each on its own pseudo-terminal (the MP-285 codec's
//!   simulated controller on the wall clock);
//! - the injector: a command box on a pseudo-terminal (`P <ms>` answered
//!   `OK` once the pulse is over);
//! - the camera: a `stream` camera on 127.0.0.1 (the devices crate's
//!   protocol), rendering the world at the instant of each request, no
//!   faster than 25 frames a second.
//!
//! The world reads the controllers' positions as they are at each render
//! and each injection, so a frame taken during a move shows the pipette
//! where it is along the way.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mp285::sim::{PtySim, SimConfig, SimHandle};
use serialport::{SerialPort, TTYPort};
use synth::Region;

use super::HilWorld;
use crate::options::SimOptions;
use crate::world::{Field, TipSource};
use crate::FRAME_NS;

/// How long a server thread waits for bytes before looking at its quit flag.
const SLICE: Duration = Duration::from_millis(5);
/// The injector box's pressure when the command carries none, kPa.
const BOX_PRESSURE_KPA: f64 = 100.0;
/// The longest command line the injector box reads.
const LINE_MAX: usize = 64;

/// What really happened, counted at the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HilTruth {
    /// Injector pulses.
    pub shots: usize,
    /// Pulses that put the sample into a yolk.
    pub into_yolk: usize,
    /// Pulses into a cell (the blastodisc).
    pub into_cell: usize,
    /// Pulses anywhere else (medium, chorion, perivitelline space).
    pub missed: usize,
    /// Embryos the tip went into without injecting them, and contacts of
    /// the tip or the shaft with embryos it was not working on.
    pub collisions: usize,
    /// The contacts among the collisions.
    pub contacts: usize,
    /// Moves of the manipulator checked for contacts.
    pub moves_checked: usize,
}

impl HilTruth {
    /// The one JSON line `rig-sim` prints at exit.
    pub fn json_line(&self) -> String {
        format!(
            "{{\"shots\": {}, \"into_yolk\": {}, \"into_cell\": {}, \"missed\": {}, \"collisions\": {}, \"contacts\": {}, \"moves_checked\": {}}}",
            self.shots,
            self.into_yolk,
            self.into_cell,
            self.missed,
            self.collisions,
            self.contacts,
            self.moves_checked
        )
    }
}

/// The world and the positions of the devices that move it.
struct Shared {
    world: Mutex<HilWorld>,
    focus: SimHandle,
    stage: SimHandle,
    quit: AtomicBool,
    epoch: Instant,
}

impl Shared {
    /// The world with the focus and the stage where their controllers are now.
    fn world_now(&self) -> MutexGuard<'_, HilWorld> {
        let mut w = self.world.lock().unwrap_or_else(|p| p.into_inner());
        w.set_focus_z_um(self.focus.position_um()[2]);
        let s = self.stage.position_um();
        w.set_stage_um([s[0], s[1]]);
        w
    }

    fn now_ns(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// A running hardware-in-the-loop rig.
pub struct HilRig {
    shared: Arc<Shared>,
    manipulator: PtySim,
    focus: PtySim,
    stage: PtySim,
    injector_path: String,
    camera_addr: SocketAddr,
    threads: Vec<JoinHandle<()>>,
    fields: Vec<Field>,
}

impl std::fmt::Debug for HilRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HilRig")
            .field("manipulator", &self.manipulator.path())
            .field("camera", &self.camera_addr)
            .finish_non_exhaustive()
    }
}

/// An MP-285 simulator on a pseudo-terminal, powered up at `start_um`.
fn controller(start_um: [f64; 3]) -> io::Result<PtySim> {
    PtySim::start(controller_config(start_um))
}

/// The controller of the in-process simulated rig (the timing table's
/// serial timing and acceleration ramp, which the pty's wall clock keeps),
/// powered up at `start_um`.
fn controller_config(start_um: [f64; 3]) -> SimConfig {
    let cfg = crate::timing::mp285_config();
    let div = f64::from(cfg.status.step_div.max(1));
    // ok: every start lies within the controller's +-12.5 mm, far inside i32 microsteps.
    let start_steps = start_um.map(|v| (v * div).round() as i32);
    SimConfig { start_steps, ..cfg }
}

impl HilRig {
    /// Builds the world of `seed` and starts every device server.
    ///
    /// # Errors
    /// When a pseudo-terminal, the camera's port or a thread cannot be had,
    /// or the dish does not fit the MP-285 stage's travel.
    pub fn start(seed: u64, opts: &SimOptions) -> io::Result<HilRig> {
        opts.validate()
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))?;
        let manipulator = controller(super::manipulator_start_um(seed))?;
        let h = manipulator.handle().clone();
        let tip: TipSource = Arc::new(move || h.position_um());
        let world = HilWorld::new(seed, opts, tip, Some(manipulator.handle().clone()));
        let fields = world.fields().to_vec();
        let travel = f64::from(SimConfig::default().limit_steps) / 25.0;
        if let Some(f) = fields
            .iter()
            .find(|f| f.center_um.iter().any(|v| v.abs() > travel))
        {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "the dish's field at ({:.0}, {:.0}) um is beyond the MP-285 stage's +-{travel:.0} um: use fewer embryos",
                    f.center_um[0], f.center_um[1]
                ),
            ));
        }
        let focus = controller([0.0, 0.0, world.focus_z_um()])?;
        let s = world.stage_um();
        let stage = controller([s[0], s[1], 0.0])?;
        let shared = Arc::new(Shared {
            world: Mutex::new(world),
            focus: focus.handle().clone(),
            stage: stage.handle().clone(),
            quit: AtomicBool::new(false),
            epoch: Instant::now(),
        });
        let listener = TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let camera_addr = listener.local_addr()?;
        let (mut master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        let injector_path = slave
            .name()
            .ok_or_else(|| io::Error::other("the injector's pseudo-terminal has no name"))?;
        // Clients open the slave by its path; while none has it open, reads report a hang-up.
        drop(slave);
        master.set_timeout(SLICE).map_err(io::Error::from)?;
        let cam = shared.clone();
        let inj = shared.clone();
        let threads = vec![
            std::thread::Builder::new()
                .name("hil-camera".into())
                .spawn(move || serve_camera(&listener, &cam))?,
            std::thread::Builder::new()
                .name("hil-injector".into())
                .spawn(move || serve_injector(master, &inj))?,
        ];
        Ok(HilRig {
            shared,
            manipulator,
            focus,
            stage,
            injector_path,
            camera_addr,
            threads,
            fields,
        })
    }

    /// The manipulator's pseudo-terminal.
    pub fn manipulator_port(&self) -> &str {
        self.manipulator.path()
    }

    /// The focus drive's pseudo-terminal (its z axis moves the objective).
    pub fn focus_port(&self) -> &str {
        self.focus.path()
    }

    /// The stage's pseudo-terminal (its x and y axes move the dish).
    pub fn stage_port(&self) -> &str {
        self.stage.path()
    }

    /// The injector box's pseudo-terminal.
    pub fn injector_port(&self) -> &str {
        &self.injector_path
    }

    /// Where the stream camera listens.
    pub fn camera_address(&self) -> SocketAddr {
        self.camera_addr
    }

    /// The stage positions of the dish's fields, in order (a lab knows its dish layout).
    pub fn fields_um(&self) -> Vec<[f64; 2]> {
        self.fields.iter().map(|f| f.center_um).collect()
    }

    /// The ground truth so far.
    pub fn truth(&self) -> HilTruth {
        let truth = self.shared.world_now().truth();
        let injections = &truth.injections;
        let count = |r: Region| injections.iter().filter(|i| i.site == r).count();
        let (into_yolk, into_cell) = (count(Region::Yolk), count(Region::Cap));
        HilTruth {
            shots: injections.len(),
            into_yolk,
            into_cell,
            missed: injections.len() - into_yolk - into_cell,
            collisions: truth.collisions(),
            contacts: truth.contacts.len(),
            moves_checked: truth.moves_checked,
        }
    }

    /// Stops every server and gives the ground truth.
    pub fn finish(mut self) -> HilTruth {
        let truth = self.truth();
        self.shared.quit.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        truth
    }
}

impl Drop for HilRig {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Serves the stream camera to one client at a time until told to quit.
fn serve_camera(listener: &TcpListener, shared: &Shared) {
    let mut frame = Vec::new();
    let mut seq = 0u64;
    let mut next = Instant::now();
    while !shared.quit.load(Ordering::SeqCst) {
        let mut conn = match listener.accept() {
            Ok((c, _)) => c,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(SLICE);
                continue;
            }
            Err(_) => return,
        };
        if conn.set_nonblocking(false).is_err() || conn.set_read_timeout(Some(SLICE)).is_err() {
            continue;
        }
        let _ = conn.set_nodelay(true);
        // One client: until it leaves or we quit.
        while !shared.quit.load(Ordering::SeqCst) {
            match wait_request(&mut conn, shared) {
                Ok(true) => {}
                _ => break,
            }
            // A camera gives at most 25 frames a second.
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
            next = Instant::now() + Duration::from_nanos(FRAME_NS);
            shared.world_now().grab(seq, &mut frame);
            let (w, h) = (crate::WIDTH as u32, crate::HEIGHT as u32);
            if devices::stream::write_frame(&mut conn, w, h, seq, &frame).is_err() {
                break;
            }
            seq += 1;
        }
    }
}

/// Reads one GRAB, looking at the quit flag between read slices; false when the client left.
fn wait_request(conn: &mut TcpStream, shared: &Shared) -> io::Result<bool> {
    let mut req = [0u8; 4];
    let mut got = 0;
    while got < 4 {
        if shared.quit.load(Ordering::SeqCst) {
            return Ok(false);
        }
        match conn.read(&mut req[got..]) {
            Ok(0) => return Ok(false),
            Ok(n) => got += n,
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
            Err(e) => return Err(e),
        }
    }
    if &req != devices::stream::GRAB {
        let _ = devices::stream::write_fail(conn, "expected GRAB");
        return Ok(false);
    }
    Ok(true)
}

/// Serves the injector box: `P <ms>` fires a pulse into the world and is
/// answered `OK` when it is over; anything else is answered `ERR`.
fn serve_injector(mut master: TTYPort, shared: &Shared) {
    let mut line = Vec::new();
    let mut buf = [0u8; 64];
    while !shared.quit.load(Ordering::SeqCst) {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::TimedOut => continue,
            // No client has the slave open (a hang-up): wait for one.
            Err(_) => {
                std::thread::sleep(SLICE);
                continue;
            }
        };
        for &b in &buf[..n] {
            if b != b'\n' && b != b'\r' {
                if line.len() < LINE_MAX {
                    line.push(b);
                }
                continue;
            }
            if line.is_empty() {
                continue;
            }
            let reply = pulse(&line, shared);
            line.clear();
            let _ = master.write_all(reply.as_bytes());
        }
    }
}

/// Runs one injector command; the reply line.
fn pulse(line: &[u8], shared: &Shared) -> String {
    let text = String::from_utf8_lossy(line);
    let ms = text
        .trim()
        .strip_prefix("P ")
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|ms| ms.is_finite() && (0.0..=crate::MAX_PULSE_MS).contains(ms));
    let Some(ms) = ms else {
        return format!("ERR bad command {:?}\r\n", text.trim());
    };
    let t = shared.now_ns();
    shared.world_now().inject(t, BOX_PRESSURE_KPA, ms);
    std::thread::sleep(Duration::from_secs_f64(ms / 1000.0));
    "OK\r\n".into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hil_controllers_move_with_the_in_process_simulators_physics() {
        let hil = controller_config([100.0, -50.0, 0.0]);
        let table = crate::timing::mp285_config();
        assert_eq!(hil.accel_um_s2, table.accel_um_s2);
        assert!(hil.accel_um_s2.is_some(), "the moves ramp");
        assert_eq!((hil.byte_ns, hil.latency_ns), (table.byte_ns, table.latency_ns));
        let div = i32::from(table.status.step_div);
        assert_eq!(hil.start_steps, [100 * div, -50 * div, 0]);
    }
}
