//! The real-rig path end to end on the hardware-in-the-loop rig:
//! `microinject rig-sim` serves the simulated world on pseudo-terminals
//! (manipulator, focus, stage: MP-285 protocol; injector: command box) and
//! a stream camera on 127.0.0.1, and writes a rig file; `run --config` then
//! injects every embryo through the real drivers, and rig-sim's ground
//! truth, printed on SIGTERM, says where every shot went. The log's time
//! must never go back, across every topic and device.

mod rig_sim_support;

use std::path::Path;
use std::process::{Command, Stdio};

use rig_sim_support::{start, stop};

const BIN: &str = env!("CARGO_BIN_EXE_microinject");

/// Every message's log time, in file order, never goes back.
fn assert_log_time_monotonic(log: &Path) -> usize {
    let reader = record::LogReader::open(log).expect("log opens");
    assert!(reader.is_complete(), "the log was closed cleanly");
    let mut last = (0u64, String::new());
    let mut n = 0;
    let mut topics = std::collections::BTreeSet::new();
    for m in reader.messages() {
        let m = m.expect("decodes");
        let t = m.t_ns();
        assert!(
            t >= last.0,
            "log time goes back at message {n}: {} ({}) after {} ({})",
            t,
            m.topic(),
            last.0,
            last.1
        );
        topics.insert(m.topic().to_string());
        last = (t, m.topic().to_string());
        n += 1;
    }
    for t in ["/camera/image", "/mp285/wire", "/injector", "/events"] {
        assert!(topics.contains(t), "{t} missing from {topics:?}");
    }
    n
}

#[test]
fn run_config_injects_every_embryo_of_the_hil_rig_into_the_yolk() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("rig.toml");
    let embryos = 2;
    let sim = start(7, embryos, &cfg);
    let text = std::fs::read_to_string(&cfg).expect("rig file");
    assert!(
        !text.contains("\"sim\""),
        "nothing simulated on the client side:\n{text}"
    );
    let out = dir.path().join("out");
    let log = dir.path().join("run.mcap");
    let o = Command::new(BIN)
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--log")
        .arg(&log)
        .stdin(Stdio::null())
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "run --config failed: {stderr}");
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).expect("table.json"))
            .expect("JSON");
    assert_eq!(table["injected"], embryos, "{table}");
    assert_eq!(table["rows"].as_array().map(Vec::len), Some(embryos), "{table}");
    let truth = stop(sim);
    assert_eq!(truth["shots"], embryos, "{truth}");
    assert_eq!(truth["into_yolk"], embryos, "{truth}");
    assert_eq!(truth["collisions"], 0, "{truth}");
    let n = assert_log_time_monotonic(&log);
    assert!(n > 100, "{n} messages");
    // The accepted calibration went back into the file, the rest kept.
    let after = std::fs::read_to_string(&cfg).expect("rig file");
    assert!(
        after.contains("[calibration]") && after.contains("kind = \"stream\""),
        "{after}"
    );
}

#[test]
fn rig_sim_refuses_an_empty_dish_before_writing_anything() {
    let dir = tempfile::tempdir().expect("temp dir");
    let o = Command::new(BIN)
        .args(["rig-sim", "--embryos", "0", "--write-config"])
        .arg(dir.path().join("rig.toml"))
        .output()
        .expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--embryos 0"));
    assert!(!dir.path().join("rig.toml").exists());
}
