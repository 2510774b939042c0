//! The real-rig path end to end on the hardware-in-the-loop rig:
//! `microinject rig-sim` serves the simulated world on pseudo-terminals
//! (manipulator, focus, stage: MP-285 protocol; injector: command box) and
//! a stream camera on 127.0.0.1, and writes a rig file; `run --config` then
//! injects every embryo through the real drivers, and rig-sim's ground
//! truth, printed on SIGTERM, says where every shot went. The log's time
//! must never go back, across every topic and device. A manual stage waits
//! at the terminal while the operator moves the dish.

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
    // The referee saw the manipulator's moves through its pseudo-terminal.
    assert!(truth["moves_checked"].as_u64() > Some(20), "{truth}");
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

/// The rig-sim file with its motorised stage replaced by `[stage]` text.
fn with_stage(text: &str, stage: &str) -> String {
    let start = text.find("[stage]").expect("a [stage] table");
    let end = text[start..].find("\n\n").map_or(text.len(), |i| start + i + 2);
    format!("{}{stage}\n{}", &text[..start], &text[end..])
}

#[test]
fn a_manual_stage_waits_at_the_terminal_while_the_operator_moves_the_dish() {
    use std::io::{Read as _, Write as _};
    let dir = tempfile::tempdir().expect("temp dir");
    let hil = dir.path().join("hil.toml");
    let sim = start(3, 2, &hil);
    let hil_cfg = config::RigConfig::load(&hil).expect("rig-sim's file");
    let fields = hil_cfg.stage.fields_um();
    assert_eq!(fields.len(), 2, "two fields of one embryo each: {fields:?}");
    let stage_port = hil_cfg.stage.port.clone().expect("the stage's pty");
    // The same rig, but the dish is moved by hand.
    let text = std::fs::read_to_string(&hil).expect("read");
    let cfg = dir.path().join("rig.toml");
    std::fs::write(
        &cfg,
        with_stage(&text, "[stage]\nkind = \"manual\"\nfields = 2\n"),
    )
    .expect("write");
    let out = dir.path().join("out");
    let mut run = Command::new(BIN)
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run");
    let mut stderr = run.stderr.take().expect("stderr");
    let mut seen = Vec::new();
    let mut buf = [0u8; 4096];
    while !String::from_utf8_lossy(&seen).contains("field 2 of 2") {
        let n = stderr.read(&mut buf).expect("read stderr");
        assert!(
            n > 0,
            "run ended without asking: {}",
            String::from_utf8_lossy(&seen)
        );
        seen.extend_from_slice(&buf[..n]);
    }
    // The first field is done and nothing more happens until the answer.
    assert!(String::from_utf8_lossy(&seen).contains("inject embryo 1"));
    // The operator moves the dish (here: the stage controller, by hand) ...
    let mut stage = mp285::serial::open(
        &stage_port,
        9600,
        mp285::Config::default(),
        rig::SystemClock::new(),
    )
    .expect("the stage's pty opens");
    let z = stage.position_um().expect("position")[2];
    stage
        .move_to_um([fields[1][0], fields[1][1], z])
        .expect("move the dish");
    drop(stage);
    // ... and presses Enter.
    run.stdin.take().expect("stdin").write_all(b"\n").expect("answer");
    std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    let status = run.wait().expect("run ends");
    assert!(status.success(), "{status:?}");
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).expect("table")).expect("JSON");
    assert_eq!(table["injected"], 2, "{table}");
    let truth = stop(sim);
    assert_eq!(truth["into_yolk"], 2, "{truth}");
    assert_eq!(truth["collisions"], 0, "{truth}");
}
