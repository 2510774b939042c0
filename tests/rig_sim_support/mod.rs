//! Shared by the hardware-in-the-loop tests: a running `microinject rig-sim`
//! and its ground truth on SIGTERM.
#![allow(dead_code)] // each test file uses a different part

use std::io::Read as _;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A running `rig-sim`, killed if the test fails before it is stopped.
pub struct RigSim(pub Child);

impl Drop for RigSim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Sends SIGTERM to `pid`.
pub fn sigterm(pid: u32) {
    let ok = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
}

/// Starts `rig-sim` and waits for its rig file at `cfg`.
pub fn start(seed: u64, embryos: usize, cfg: &Path) -> RigSim {
    let child = Command::new(env!("CARGO_BIN_EXE_microinject"))
        .args([
            "rig-sim",
            "--seed",
            &seed.to_string(),
            "--embryos",
            &embryos.to_string(),
        ])
        .arg("--write-config")
        .arg(cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("rig-sim starts");
    let sim = RigSim(child);
    let t0 = Instant::now();
    while !cfg.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "rig-sim wrote no rig file"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    sim
}

/// SIGTERM, then the one JSON line of ground truth.
pub fn stop(mut sim: RigSim) -> serde_json::Value {
    sigterm(sim.0.id());
    let status = sim.0.wait().expect("rig-sim ends");
    let mut out = String::new();
    sim.0
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut out)
        .expect("read");
    assert!(status.success(), "rig-sim: {status:?}, stdout {out}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 1, "one JSON line: {out}");
    serde_json::from_str(lines[0]).expect("JSON truth")
}
