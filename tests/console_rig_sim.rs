//! `serve --config` on the hardware-in-the-loop rig: the console's Cell Auto
//! Microinject runs the control code on the real drivers (MP-285s on ptys,
//! the stream camera, the command injector) and injects every embryo into
//! the yolk; then SIGTERM ends the session like Exit: the log closed whole,
//! report.json written, exit status 130. SIGINT in the middle of a move
//! interrupts the MP-285 on its pty and ends the session the same way.

mod console_support;

mod rig_sim_support;

use std::time::Duration;

use console_support::{numbers, request, wait_for, Console};
use rig_sim_support::{sigterm, start, stop, RigSim};

/// A HIL rig of `embryos` from `seed` with its rig file in `dir`, the console
/// on it, and Cell Auto Microinject pressed.
fn microinject_on_hil(seed: u64, embryos: usize, dir: &std::path::Path) -> (RigSim, Console) {
    let cfg = dir.join("rig.toml");
    let sim = start(seed, embryos, &cfg);
    let c = Console::start_config(&cfg, &[]);
    let lease = post(&c, "/api/claim", None, r#"{"name":"op"}"#).json()["lease"]
        .as_str()
        .expect("lease")
        .to_string();
    let r = post(&c, "/api/action/microinject", Some(&lease), "{}");
    assert_eq!(r.status, 202, "{}", String::from_utf8_lossy(&r.body));
    (sim, c)
}

/// The MP-285 wire records of a log: (sent, hex, note) in order, with the
/// sequence's state when each was logged.
fn mp285_wire(log: &record::LogReader) -> Vec<(String, bool, String, String)> {
    let mut state = String::new();
    let mut out = Vec::new();
    for m in log.messages() {
        if let record::Message::Json(j) = m.expect("decodes") {
            if j.topic == record::topics::EVENTS && j.value["kind"] == "state" {
                state = j.value["state"].as_str().unwrap_or("").to_string();
            }
            if j.topic == record::topics::MP285_WIRE {
                let text = |k: &str| j.value[k].as_str().unwrap_or("").to_string();
                out.push((
                    state.clone(),
                    text("direction") == "tx",
                    text("hex"),
                    text("note"),
                ));
            }
        }
    }
    out
}

fn state(c: &Console) -> serde_json::Value {
    let r = request(c.addr, "GET", "/api/state", &[], None);
    assert_eq!(r.status, 200);
    r.json()
}

fn post(c: &Console, path: &str, lease: Option<&str>, body: &str) -> console_support::Reply {
    let mut h = vec![("Content-Type", "application/json")];
    if let Some(l) = lease {
        h.push(("X-Lease", l));
    }
    request(c.addr, "POST", path, &h, Some(body))
}

#[test]
fn the_console_injects_the_hil_rig_through_the_real_drivers_and_sigterm_ends_it_like_exit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let embryos = 2;
    let (sim, mut c) = microinject_on_hil(11, embryos, dir.path());
    let done = wait_for(
        Duration::from_secs(180),
        "Cell Auto Microinject to finish",
        || {
            let s = state(&c);
            (s["busy"].is_null() && s["status"].as_str().is_some_and(|t| t.contains("injected"))).then_some(s)
        },
    );
    let status = done["status"].as_str().unwrap_or_default().to_string();
    assert!(
        status.contains(&format!("{embryos} of {embryos} injected")),
        "{status}"
    );

    sigterm(c.child.id());
    let exit = c
        .wait_exit(Duration::from_secs(20))
        .expect("serve ends on SIGTERM");
    assert_eq!(exit.code(), Some(130), "{exit:?}");
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(c.run_dir.join("report.json")).expect("report.json written"),
    )
    .expect("JSON");
    assert_eq!(report["runs"][0]["injected"], embryos, "{report}");
    for r in report["runs"][0]["rows"].as_array().expect("rows") {
        assert_eq!(r["target"], "yolk", "the rig file's default target: {r}");
    }
    let log = record::LogReader::open(c.run_dir.join("console.mcap")).expect("log");
    assert!(log.is_complete(), "the log was closed with its summary");
    let mut last = (0, String::new());
    for m in log.messages() {
        let m = m.expect("decodes");
        let t = m.t_ns();
        assert!(
            t >= last.0,
            "log time goes back: {t} ({}) after {} ({})",
            m.topic(),
            last.0,
            last.1
        );
        last = (t, format!("{} {m:?}", m.topic()).chars().take(300).collect());
    }

    let truth = stop(sim);
    assert_eq!(truth["into_yolk"], embryos, "{truth}");
    assert_eq!(truth["shots"], embryos, "{truth}");
    assert_eq!(truth["collisions"], 0, "{truth}");
}

#[test]
fn sigint_during_a_move_interrupts_the_mp285_on_its_pty_and_ends_like_exit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let embryos = 2;
    let (sim, mut c) = microinject_on_hil(12, embryos, dir.path());
    // Calibration moves the pipette most of the time: signal while it runs.
    wait_for(Duration::from_secs(180), "the calibration", || {
        let s = state(&c);
        (s["progress"]["step"] == "calibrate").then_some(())
    });
    std::thread::sleep(Duration::from_millis(300));
    let pid = c.child.id();
    let ok = std::process::Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
    let exit = c
        .wait_exit(Duration::from_secs(30))
        .expect("serve ends on SIGINT");
    assert_eq!(exit.code(), Some(130), "{exit:?}");
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(c.run_dir.join("report.json")).expect("report.json written"),
    )
    .expect("JSON");
    assert_eq!(report["runs"][0]["safe_stopped"], true, "{report}");
    let log = record::LogReader::open(c.run_dir.join("console.mcap")).expect("log");
    assert!(log.is_complete(), "the log was closed with its summary");
    let wire = mp285_wire(&log);
    let tail = || format!("{:?}", &wire[wire.len().saturating_sub(12)..]);
    let is_move = |w: &(String, bool, String, String)| w.1 && w.2.starts_with("6d");
    let stopped = wire.iter().position(|w| w.0 == "safe-stop").unwrap_or(wire.len());
    assert!(
        !wire[stopped..].iter().any(is_move),
        "a move after the safe stop: {}",
        tail()
    );
    // The last move either finished before the signal, or was cut short by
    // the interrupt (0x03) on the manipulator's line, acknowledged.
    let last = wire[..stopped]
        .iter()
        .rposition(is_move)
        .expect("moves were made");
    let after: Vec<&(String, bool, String, String)> = wire[last + 1..stopped].iter().collect();
    let done = after.first().is_some_and(|w| !w.1 && w.3 == "move done");
    let interrupted = after.iter().position(|w| w.1 && w.2 == "03");
    match interrupted {
        Some(i) => {
            assert!(!done, "a finished move interrupted: {}", tail());
            assert!(
                after
                    .get(i + 1)
                    .is_some_and(|w| !w.1 && w.3.contains("interrupt")),
                "the interrupt's acknowledgement: {}",
                tail()
            );
            // Acknowledged as an interrupt (not "done before"): the pipette
            // stands short of where the move was going.
            if after[i + 1].3.starts_with("interrupt acknowledged") {
                let target = numbers(&wire[last].3);
                let found = after[i + 1..]
                    .iter()
                    .find(|w| !w.1 && w.3.starts_with("position"))
                    .map(|w| numbers(&w.3))
                    .unwrap_or_else(|| panic!("no position read after the interrupt: {}", tail()));
                assert_ne!(found, target, "the interrupted move still arrived: {}", tail());
            }
            eprintln!("SIGINT came during a move: 0x03 sent and acknowledged");
        }
        None => {
            assert!(
                done,
                "the last move neither finished nor was interrupted: {}",
                tail()
            );
            eprintln!("SIGINT came between moves: the next move was refused");
        }
    }
    let truth = stop(sim);
    assert!(truth["shots"].as_u64() < Some(embryos as u64), "{truth}");
    assert_eq!(truth["collisions"], 0, "{truth}");
}
