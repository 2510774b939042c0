//! End to end: `microinject mp285` against `microinject mp285-sim` on a pseudo-terminal.
#![cfg(unix)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Output, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_microinject");

/// A running `mp285-sim`, killed when dropped.
struct Sim {
    child: Child,
    path: String,
}

impl Sim {
    fn start(faults: &[&str]) -> Sim {
        let mut cmd = Command::new(BIN);
        cmd.arg("mp285-sim");
        for f in faults {
            cmd.args(["--fault", f]);
        }
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn mp285-sim: {e}"));
        let stdout = child.stdout.take().unwrap_or_else(|| panic!("no stdout"));
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .unwrap_or_else(|e| panic!("read path: {e}"));
        let path = line.trim().to_string();
        assert!(
            path.starts_with("/dev/"),
            "first line is the device path, got {line:?}"
        );
        Sim { child, path }
    }

    fn mp285(&self, args: &[&str]) -> Output {
        Command::new(BIN)
            .args(["mp285", "--port", &self.path])
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("run mp285: {e}"))
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs the binary with `args` to the end.
fn microinject(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run {args:?}: {e}"))
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn position_move_velocity_status_against_the_simulator() {
    let sim = Sim::start(&[]);
    let o = sim.mp285(&["position"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o), "0.00 0.00 0.00\n");

    let o = sim.mp285(&["velocity", "1000", "--fine"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("1000 um/s fine"), "{}", stdout(&o));

    let o = sim.mp285(&["move", "250.5", "-1200", "40"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o), "250.52 -1200.00 40.00\n");

    let o = sim.mp285(&["position"]);
    assert_eq!(stdout(&o), "250.52 -1200.00 40.00\n");

    let o = sim.mp285(&["status"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = stdout(&o);
    for want in [
        "STEP_DIV 25",
        "STEP_MUL 4",
        "VERSION 340 (v3.40)",
        "XSPEED 0x83e8 (1000 um/s Fine)",
        "absolute mode",
    ] {
        assert!(s.contains(want), "{want:?} missing from\n{s}");
    }
}

#[test]
fn out_of_envelope_and_bad_arguments_fail_clearly() {
    let sim = Sim::start(&[]);
    let o = sim.mp285(&["--envelope-um", "1000", "move", "0", "1000.5", "0"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("outside the travel envelope on axis y"), "{e}");
    assert_eq!(e.lines().count(), 1, "one clear line: {e}");
    let o = sim.mp285(&["position"]);
    assert_eq!(stdout(&o), "0.00 0.00 0.00\n", "nothing moved");

    let o = sim.mp285(&["velocity", "2000", "--fine"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("1310"), "{}", stderr(&o));
    let o = sim.mp285(&["--envelope-um", "20000", "position"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("12500"), "{}", stderr(&o));
}

#[test]
fn a_stalled_move_exits_non_zero_with_the_position_found() {
    // Open sends s, a; the move sends c, m: the first move stalls halfway.
    let sim = Sim::start(&["stall-move:1"]);
    let o = sim.mp285(&["velocity", "2000"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = sim.mp285(&["move", "2000", "0", "0"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("timeout"), "{e}");
    assert!(e.contains("target was (2000.00, 0.00, 0.00) um"), "{e}");
    assert!(
        e.contains("position after resync (1000.00, 0.00, 0.00) um"),
        "{e}"
    );
    let o = sim.mp285(&["position"]);
    assert_eq!(stdout(&o), "1000.00 0.00 0.00\n");
}

#[test]
fn a_controller_error_code_is_reported() {
    // Commands: s a (open), c m (move): the 4th command is the move.
    let sim = Sim::start(&["error-code:4:4"]);
    let o = sim.mp285(&["move", "10", "10", "10"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("reported error '4' (bad command)"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_disconnect_mid_move_exits_non_zero() {
    let sim = Sim::start(&["disconnect:1"]);
    let o = sim.mp285(&["move", "500", "0", "0"]);
    assert!(!o.status.success(), "a lost link must not pass for success");
    assert!(stderr(&o).contains("disconnected"), "{}", stderr(&o));
}

#[test]
fn unknown_ports_and_faults_fail_with_one_line() {
    let o = microinject(&["mp285", "--port", "/dev/does-not-exist-mp285", "position"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("/dev/does-not-exist-mp285"), "{}", stderr(&o));
    let o = microinject(&["mp285-sim", "--fault", "explode:1"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown fault kind"), "{}", stderr(&o));
}

/// Parses "x y z" as printed by `mp285 position`.
fn xyz(s: &str) -> [f64; 3] {
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|t| t.parse().unwrap_or_else(|e| panic!("{t:?} in {s:?}: {e}")))
        .collect();
    assert_eq!(v.len(), 3, "{s:?}");
    [v[0], v[1], v[2]]
}

fn send_signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap_or_else(|e| panic!("kill: {e}"))
        .success();
    assert!(ok, "kill {sig} failed");
}

/// Starts `mp285 move` and returns once it says the move is starting.
fn start_move(sim: &Sim, target: [&str; 3]) -> Child {
    let mut child = Command::new(BIN)
        .args(["mp285", "--port", &sim.path, "move"])
        .args(target)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn mp285 move: {e}"));
    let err = child.stderr.take().unwrap_or_else(|| panic!("no stderr"));
    let mut err = BufReader::new(err);
    let mut line = String::new();
    err.read_line(&mut line)
        .unwrap_or_else(|e| panic!("read stderr: {e}"));
    assert!(line.contains("moving to"), "{line:?}");
    // Give the rest of stderr back to the child's output.
    child.stderr = Some(err.into_inner());
    child
}

fn stopped_by(sig: &str) {
    let sim = Sim::start(&[]);
    let o = sim.mp285(&["velocity", "500"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // 12 mm at 500 um/s takes 24 s: the signal comes well before the end.
    let child = start_move(&sim, ["12000", "0", "0"]);
    std::thread::sleep(std::time::Duration::from_millis(700));
    send_signal(&child, sig);
    let o = child.wait_with_output().unwrap_or_else(|e| panic!("wait: {e}"));
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "exit status; stderr: {e}");
    let name = sig.trim_start_matches('-');
    assert!(
        e.contains(&format!("SIG{name}: stopped the move to (12000, 0, 0) um")),
        "{e}"
    );
    assert!(e.contains("sent 0x03 (interrupt)"), "{e}");
    assert!(e.contains("position after resync ("), "{e}");
    // The controller answers, short of the target, and is no longer moving.
    let o = sim.mp285(&["position"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let first = xyz(&stdout(&o));
    assert!(first[0] > 0.0 && first[0] < 2_000.0, "stopped at {first:?}");
    assert!(e.contains(&format!("({:.2}, 0.00, 0.00) um", first[0])), "{e}");
    std::thread::sleep(std::time::Duration::from_millis(300));
    let again = xyz(&stdout(&sim.mp285(&["position"])));
    assert_eq!(again, first, "still moving after the stop");
}

#[test]
fn sigint_during_a_move_stops_the_controller_and_exits_130() {
    stopped_by("-INT");
}

#[test]
fn sigterm_during_a_move_stops_the_controller_and_exits_130() {
    stopped_by("-TERM");
}

#[test]
fn a_target_outside_the_envelope_is_refused_before_the_port_opens() {
    // /dev/ptmx opens as a terminal that nobody answers: a dead link.
    for port in ["/dev/ptmx", "/dev/does-not-exist-mp285"] {
        let o = microinject(&["mp285", "--port", port, "move", "20000", "0", "0"]);
        assert_eq!(o.status.code(), Some(2));
        let e = stderr(&o);
        assert!(e.contains("outside the travel envelope on axis x"), "{e}");
        assert!(e.contains(&format!("refused before {port} was opened")), "{e}");
        assert!(!e.contains("timeout"), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    }
}

#[test]
fn huge_and_tiny_numbers_are_echoed_short() {
    for args in [
        &["--envelope-um", "1e308", "position"][..],
        &["velocity", "1e300"],
        &["velocity", "1e-300"],
        &["move", "1e300", "0", "0"],
        &["move", "0", "-1e-300", "nan"],
    ] {
        let o = microinject(&[&["mp285", "--port", "/dev/does-not-exist-mp285"][..], args].concat());
        assert!(!o.status.success(), "{args:?}");
        let e = stderr(&o);
        assert!(e.len() < 300, "{args:?}: {} bytes: {e}", e.len());
        assert!(!e.contains("00000000"), "{args:?}: {e}");
        assert!(
            e.contains("e300") || e.contains("e308") || e.contains("e-300"),
            "{args:?}: {e}"
        );
        assert!(
            !e.contains("/dev/does-not-exist-mp285:"),
            "refused before opening: {e}"
        );
    }
}

#[test]
fn a_failed_read_says_how_often_its_bytes_went_out() {
    let o = microinject(&["mp285", "--port", "/dev/ptmx", "position"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("opening the MP-285 on /dev/ptmx: MP-285 timeout"),
        "{e}"
    );
    assert!(e.contains("command 's' (status) sent [73 0d] 3 times"), "{e}");
    assert!(!e.contains("position unknown"), "no read-back was tried: {e}");
    assert_eq!(e.lines().count(), 1, "{e}");
}
