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
    let o = Command::new(BIN)
        .args(["mp285", "--port", "/dev/does-not-exist-mp285", "position"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("/dev/does-not-exist-mp285"), "{}", stderr(&o));
    let o = Command::new(BIN)
        .args(["mp285-sim", "--fault", "explode:1"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown fault kind"), "{}", stderr(&o));
}
