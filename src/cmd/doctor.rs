//! `microinject doctor [--config FILE]`: checks every configured device and
//! prints one line per check, with a fix hint where one fails; the exit
//! status is non-zero when any check failed. Without `--config` it checks
//! the simulated rig. It never fires the injector unless `--pulse` is given.
//! Real devices are opened by `config::open`, the code `run --config` uses,
//! on one clock.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use config::open::{self, OpenError};
use config::real::{RealCamera, RealInjector};
use config::{CameraKind, FocusKind, InjectorKind, ManipulatorKind, RigConfig};
use rig::{Camera, Clock, FocusDrive, Frame, Injector, Manipulator, SystemClock};

/// Arguments of `microinject doctor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The rig file to check (default: the simulated rig).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Also fire one injector pulse of the configured duration (ejects sample!).
    #[arg(long)]
    pub pulse: bool,
    /// Frames to grab when measuring the camera's rate.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub frames: usize,
}

/// The outcome of one check.
#[derive(Debug, Clone, PartialEq)]
enum Status {
    Ok,
    Warn,
    Fail,
}

/// One printed line.
#[derive(Debug, Clone)]
struct Line {
    status: Status,
    check: String,
    detail: String,
    hint: Option<String>,
}

fn ok(check: &str, detail: impl Into<String>) -> Line {
    Line {
        status: Status::Ok,
        check: check.into(),
        detail: detail.into(),
        hint: None,
    }
}

fn warn(check: &str, detail: impl Into<String>, hint: impl Into<String>) -> Line {
    Line {
        status: Status::Warn,
        check: check.into(),
        detail: detail.into(),
        hint: Some(hint.into()),
    }
}

fn fail(check: &str, detail: impl Into<String>, hint: impl Into<String>) -> Line {
    Line {
        status: Status::Fail,
        check: check.into(),
        detail: detail.into(),
        hint: Some(hint.into()),
    }
}

impl std::fmt::Display for Line {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let tag = match self.status {
            Status::Ok => "ok  ",
            Status::Warn => "warn",
            Status::Fail => "FAIL",
        };
        write!(f, "{tag} {}: {}", self.check, self.detail)?;
        if let Some(h) = &self.hint {
            write!(f, " -- fix: {h}")?;
        }
        Ok(())
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut out = Report::default();
    let cfg = match &args.config {
        None => {
            out.push(ok("config", "none given: checking the simulated rig"));
            RigConfig::default()
        }
        Some(path) => match RigConfig::load(path) {
            Ok(cfg) => {
                out.push(ok("config", format!("{} is valid", path.display())));
                cfg
            }
            Err(e) => {
                let fix = match &e {
                    config::ConfigError::Read { .. } => "give the path of a rig file (a TOML text file)",
                    _ => "correct the key named above (rig.example.toml documents every key)",
                };
                out.push(fail("config", e.to_string(), fix));
                return out.finish();
            }
        },
    };
    // One clock for every device, as `run` has.
    let clock = Arc::new(SystemClock::new());
    let mut sim = SimDevices::default();
    check_manipulator(&cfg, &clock, &mut sim, &mut out);
    check_focus(&cfg, &clock, &mut sim, &mut out);
    check_camera(&cfg, &clock, &mut sim, args.frames.max(2), &mut out);
    check_injector(&cfg, &clock, &mut sim, args.pulse, &mut out);
    check_calibration(&cfg, args.config.is_some(), config::now_unix_s(), &mut out);
    out.finish()
}

#[derive(Debug, Default)]
struct Report {
    failed: usize,
    /// The first failure to print (a closed pipe): the checks still run, `finish` reports it.
    write_error: Option<std::io::Error>,
}

impl Report {
    fn push(&mut self, line: Line) {
        if line.status == Status::Fail {
            self.failed += 1;
        }
        self.say(&line.to_string());
    }

    fn say(&mut self, text: &str) {
        if self.write_error.is_none() {
            if let Err(e) = writeln!(std::io::stdout(), "{text}") {
                self.write_error = Some(e);
            }
        }
    }

    fn finish(mut self) -> anyhow::Result<ExitCode> {
        let summary = if self.failed == 0 {
            "doctor: every check passed".to_string()
        } else {
            format!("doctor: {} check(s) failed", self.failed)
        };
        self.say(&summary);
        if let Some(e) = self.write_error {
            return Err(e.into());
        }
        Ok(if self.failed == 0 {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        })
    }
}

/// The simulated rig, made on first use for whichever devices are simulated.
#[derive(Debug, Default)]
struct SimDevices {
    rig: Option<Result<sim::SimRig, String>>,
}

impl SimDevices {
    fn get(&mut self) -> Result<&mut sim::SimRig, String> {
        let rig = self.rig.get_or_insert_with(|| {
            sim::SimRig::new(1, &sim::SimOptions::default()).map_err(|e| e.to_string())
        });
        rig.as_mut().map_err(|e| e.clone())
    }
}

/// A hint for a serial port that does not open, from the OS's reason.
fn port_hint(section: &str, reason: &str) -> String {
    let r = reason.to_ascii_lowercase();
    if r.contains("permission") {
        "add your user to the dialout group (sudo usermod -aG dialout $USER) and log in again".into()
    } else if r.contains("busy") || r.contains("locked") {
        "another program holds the port open; close it".into()
    } else {
        format!("is the cable or USB adapter plugged in? list ports with `ls /dev/ttyUSB* /dev/ttyS*` and set {section}.port")
    }
}

fn envelope_text(env: [(f64, f64); 3]) -> String {
    let a: Vec<String> = env.iter().map(|(lo, hi)| format!("[{lo}, {hi}]")).collect();
    a.join(" ")
}

/// The lines of a device that did not open: its port, or (the port open) the device itself.
fn open_failed(
    check: &str,
    section: &str,
    port: &str,
    baud: u32,
    e: &OpenError,
    device_hint: &str,
) -> Vec<Line> {
    if e.is_port() {
        let reason = match e {
            OpenError::Mp285 { error, .. } => match error.as_ref() {
                mp285::Error::Open { source, .. } => source.to_string(),
                other => other.to_string(),
            },
            OpenError::Port { reason, .. } => reason.clone(),
            other => other.to_string(),
        };
        return vec![fail(
            &format!("{check} port"),
            format!("{port} does not open: {reason}"),
            port_hint(section, &reason),
        )];
    }
    vec![
        ok(&format!("{check} port"), format!("{port} opens ({baud} 8N1)")),
        fail(check, e.to_string(), device_hint),
    ]
}

/// What to check when an MP-285 opens but does not answer.
fn mp285_hint(baud: u32) -> String {
    format!(
        "is the controller switched on, at {baud} baud, with a straight RS-232 cable, and not in a front-panel menu?"
    )
}

fn status_line<T: std::io::Read + std::io::Write, C: Clock>(
    check: &str,
    driver: &mut mp285::Driver<T, C>,
) -> Line {
    match driver.status() {
        Ok(s) => {
            let detail = format!(
                "MP-285 status block read: STEP_DIV {} usteps/um, version {}, STEP_MUL {}, XSPEED {}",
                s.step_div,
                s.version_string(),
                s.step_mul,
                s.xspeed
            );
            if s.step_div == 0 {
                fail(
                    check,
                    detail,
                    "STEP_DIV 0 cannot convert positions; reset the controller",
                )
            } else {
                ok(check, detail)
            }
        }
        Err(e) => fail(
            check,
            format!("the status block does not read: {e}"),
            "power-cycle the controller and check the cable",
        ),
    }
}

fn check_manipulator(cfg: &RigConfig, clock: &Arc<SystemClock>, sim: &mut SimDevices, out: &mut Report) {
    let m = &cfg.manipulator;
    match m.kind {
        ManipulatorKind::Sim => match sim.get() {
            Ok(rig) => {
                let line = status_line("manipulator status", rig.manipulator.driver_mut());
                out.push(simulated(line));
                position_line(&mut rig.manipulator, m.envelope_um(), out);
            }
            Err(e) => out.push(fail(
                "manipulator",
                format!("the simulated MP-285 does not open: {e}"),
                "report this bug",
            )),
        },
        ManipulatorKind::Mp285 => {
            let port = m.port.clone().unwrap_or_default();
            match open::manipulator(cfg, clock.clone()) {
                Ok(mut arm) => {
                    out.push(ok("manipulator port", format!("{port} opens ({} 8N1)", m.baud)));
                    out.push(status_line("manipulator status", arm.inner_mut().driver_mut()));
                    // Both in program coordinates: the envelope as flipped by axis_sign.
                    let env = arm.envelope_um();
                    position_line(&mut arm, env, out);
                }
                Err(e) => {
                    for line in open_failed(
                        "manipulator",
                        "manipulator",
                        &port,
                        m.baud,
                        &e,
                        &mp285_hint(m.baud),
                    ) {
                        out.push(line);
                    }
                }
            }
        }
    }
}

fn simulated(mut line: Line) -> Line {
    line.detail = format!("(simulated) {}", line.detail);
    line
}

fn position_line<M: Manipulator>(m: &mut M, env: [(f64, f64); 3], out: &mut Report) {
    match m.position_um() {
        Ok(p) => {
            let inside = p.iter().zip(env).all(|(v, (lo, hi))| (lo..=hi).contains(v));
            let at = format!("at ({:.1}, {:.1}, {:.1}) um", p[0], p[1], p[2]);
            if inside {
                out.push(ok(
                    "manipulator position",
                    format!("{at}, inside the envelope {}", envelope_text(env)),
                ));
            } else {
                out.push(fail(
                    "manipulator position",
                    format!("{at}, outside the envelope {}", envelope_text(env)),
                    "move the pipette into the envelope by hand, or widen manipulator.envelope_*_um",
                ));
            }
        }
        Err(e) => out.push(fail(
            "manipulator position",
            format!("does not read: {e}"),
            "check the controller",
        )),
    }
}

fn check_focus(cfg: &RigConfig, clock: &Arc<SystemClock>, sim: &mut SimDevices, out: &mut Report) {
    let f = &cfg.focus;
    match f.kind {
        // The simulated drive's own travel: the autofocus range is a setting of the run.
        FocusKind::Sim => match sim.get() {
            Ok(rig) => focus_lines(&mut rig.focus, sim::FOCUS_RANGE_UM, true, out),
            Err(e) => out.push(fail("focus", e, "report this bug")),
        },
        FocusKind::Zstack => out.push(ok(
            "focus",
            "the z-stack camera answers each focus position (checked with the camera)",
        )),
        FocusKind::Mp285 => {
            let port = f.port.clone().unwrap_or_default();
            match open::mp285_focus(cfg, clock.clone()) {
                Ok(mut drive) => {
                    out.push(ok("focus port", format!("{port} opens ({} 8N1)", f.baud)));
                    out.push(status_line("focus status", drive.driver_mut()));
                    focus_lines(&mut drive, f.range_um, false, out);
                }
                Err(e @ OpenError::Focus(_)) => out.push(fail(
                    "focus",
                    e.to_string(),
                    "check focus.axis, focus.sign and focus.range_um",
                )),
                Err(e) => {
                    for line in open_failed("focus", "focus", &port, f.baud, &e, &mp285_hint(f.baud)) {
                        out.push(line);
                    }
                }
            }
        }
    }
}

fn focus_lines<F: FocusDrive>(f: &mut F, (lo, hi): (f64, f64), simulated_rig: bool, out: &mut Report) {
    let tag = if simulated_rig { "(simulated) " } else { "" };
    match f.z_um() {
        Ok(z) if (lo..=hi).contains(&z) => out.push(ok(
            "focus position",
            format!("{tag}z = {z:.1} um, inside the range [{lo}, {hi}]"),
        )),
        Ok(z) => out.push(warn(
            "focus position",
            format!("{tag}z = {z:.1} um, outside the range [{lo}, {hi}]"),
            "the first autofocus move will bring it into range; check focus.range_um and focus.sign",
        )),
        Err(e) => out.push(fail(
            "focus position",
            format!("{tag}does not read: {e}"),
            "check the focus controller",
        )),
    }
}

fn check_camera(
    cfg: &RigConfig,
    clock: &Arc<SystemClock>,
    sim: &mut SimDevices,
    frames: usize,
    out: &mut Report,
) {
    let want = (cfg.camera.width, cfg.camera.height);
    if cfg.camera.kind == CameraKind::Sim {
        match sim.get() {
            Ok(rig) => {
                let clock = rig.clock.clone();
                camera_lines(&mut rig.camera, &clock, want, frames, "(simulated) ", out);
            }
            Err(e) => out.push(fail("camera", e, "report this bug")),
        }
        return;
    }
    match open::camera(cfg, clock.clone()) {
        Ok((mut cam, _stack_focus)) => {
            let label = cam.label();
            // A z-stack shows one plane until the focus moves: one frame says it all.
            let frames = match (&cam, cam.frames_left()) {
                (RealCamera::Zstack(_), _) => 1,
                (_, Some(n)) => frames.min(n),
                (_, None) => frames,
            };
            camera_lines(&mut cam, clock, want, frames, &label, out);
        }
        Err(OpenError::Camera { error, hint, .. }) => out.push(fail("camera", error.to_string(), hint)),
        Err(e) => out.push(fail("camera", e.to_string(), open::camera_hint(cfg))),
    }
}

fn camera_lines<Cam: Camera, C: Clock>(
    cam: &mut Cam,
    clock: &C,
    want: (usize, usize),
    frames: usize,
    tag: &str,
    out: &mut Report,
) {
    let mut frame = Frame::new();
    let mut times = Vec::with_capacity(frames);
    for i in 0..frames {
        if let Err(e) = cam.grab(&mut frame) {
            out.push(fail(
                "camera frame",
                format!("{tag}grab {} of {frames} failed: {e}", i + 1),
                "check the camera connection and that no other program uses it",
            ));
            return;
        }
        times.push(frame.t_ns.max(clock.now_ns()));
    }
    let got = (frame.width, frame.height);
    let size = format!("{}x{}", got.0, got.1);
    if got != want {
        out.push(fail(
            "camera frame",
            format!(
                "{tag}frames are {size} px but camera.width x height is {}x{}",
                want.0, want.1
            ),
            "set camera.width and camera.height to what the camera gives, or choose a mode it supports",
        ));
        return;
    }
    let rate = match (times.first(), times.last()) {
        (Some(a), Some(b)) if times.len() > 1 && b > a => {
            format!(
                ", {:.1} fps over {} frames",
                (times.len() - 1) as f64 * 1e9 / (b - a) as f64,
                times.len()
            )
        }
        _ => String::new(),
    };
    out.push(ok("camera frame", format!("{tag}{size} px as configured{rate}")));
}

fn check_injector(
    cfg: &RigConfig,
    clock: &Arc<SystemClock>,
    sim: &mut SimDevices,
    pulse: bool,
    out: &mut Report,
) {
    let (kpa, ms) = (cfg.injection.pressure_kpa, cfg.injection.duration_ms);
    let i = &cfg.injector;
    let port = i.port.clone().unwrap_or_default();
    let opened = match i.kind {
        InjectorKind::Sim => {
            match sim.get() {
                Ok(rig) => match rig.injector.pulse(kpa, ms) {
                    Ok(()) => out.push(ok(
                        "injector",
                        format!("(simulated) pulse of {ms} ms at {kpa} kPa"),
                    )),
                    Err(e) => out.push(fail("injector", format!("(simulated) {e}"), "check injection.*")),
                },
                Err(e) => out.push(fail("injector", e, "report this bug")),
            }
            return;
        }
        _ => open::injector(cfg, clock.clone()),
    };
    let injector = match opened {
        Ok(Some(injector)) => injector,
        Ok(None) => return,
        Err(e) => {
            let hint = "use a port with modem lines (a real RS-232 port or an adapter that wires DTR/RTS)";
            for line in open_failed("injector", "injector", &port, i.baud, &e, hint) {
                // The port opened but its control line cannot be driven.
                let line = if line.check == "injector" {
                    Line {
                        check: "injector line".into(),
                        ..line
                    }
                } else {
                    line
                };
                out.push(line);
            }
            return;
        }
    };
    out.push(ok("injector port", format!("{port} opens ({} 8N1)", i.baud)));
    match injector {
        RealInjector::Trigger(mut trig) => {
            let line = trig.line();
            let toggled = trig.set_idle().and_then(|()| trig.set_idle());
            match (toggled, pulse) {
                (Err(e), _) => out.push(fail(
                    "injector line",
                    e.to_string(),
                    "check the port and the adapter",
                )),
                (Ok(()), false) => out.push(ok(
                    "injector line",
                    format!("{line} on {port} can be driven (held idle; no pulse fired, --pulse fires one)"),
                )),
                (Ok(()), true) => match trig.pulse(kpa, ms) {
                    Ok(()) => out.push(ok(
                        "injector line",
                        format!("{line} on {port} pulsed for {ms} ms"),
                    )),
                    Err(e) => out.push(fail(
                        "injector line",
                        e.to_string(),
                        "check the port and the wiring",
                    )),
                },
            }
        }
        RealInjector::Command(_) if !pulse => out.push(ok(
            "injector",
            "no command sent (--pulse sends one \"P <ms>\" and reads the reply)",
        )),
        RealInjector::Command(mut box_) => match box_.pulse(kpa, ms) {
            Ok(()) => out.push(ok(
                "injector",
                format!("the box on {port} acknowledged a {ms} ms pulse"),
            )),
            Err(e) => out.push(fail(
                "injector",
                e.to_string(),
                format!(
                    "check the box's baud rate (injector.baud = {}) and its reply (injector.ok_reply)",
                    i.baud
                ),
            )),
        },
    }
}

fn age_text(s: i64) -> String {
    match s {
        s if s < 0 => "in the future (is the clock right?)".into(),
        s if s < 3_600 => format!("{} min old", s / 60),
        s if s < 172_800 => format!("{} h {} min old", s / 3_600, s % 3_600 / 60),
        s => format!("{} days old", s / 86_400),
    }
}

/// A calibration older than this is worth redoing (the pipette was probably changed).
const STALE_CALIBRATION_S: i64 = 7 * 86_400;

fn check_calibration(cfg: &RigConfig, from_file: bool, now_unix_s: i64, out: &mut Report) {
    match &cfg.calibration {
        None if !from_file => out.push(ok("calibration", "the simulated rig calibrates at the start of every run")),
        None => out.push(warn(
            "calibration",
            "none in the file yet",
            "`microinject run --config FILE` calibrates before the first embryo and writes [calibration] back",
        )),
        Some(c) => {
            let age = c.age_s(now_unix_s);
            let detail = format!(
                "written {} ({}), RMS {:.2} px over {} points",
                config::format_utc(c.written_unix_s),
                age_text(age),
                c.rms_px,
                c.samples
            );
            if !(0..=STALE_CALIBRATION_S).contains(&age) {
                out.push(warn("calibration", detail, "recalibrate after changing the pipette or moving the rig"));
            } else {
                out.push(ok("calibration", detail));
            }
        }
    }
}
