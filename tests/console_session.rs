//! `microinject serve` on the simulated rig, a session end to end over HTTP:
//! the target it aims at (`--target`, or a rig file's `[target]` under
//! `--config`) in every results row, the report and the log's settings;
//! the overlays named by the frame they were computed from; and SIGINT in
//! the middle of Cell Auto Microinject: the manipulator stopped, the session
//! ended as Exit ends it, the log closed, exit status 130.

mod console_support;

use std::path::Path;
use std::time::Duration;

use console_support::{request, wait_for, Console};

const LONG: Duration = Duration::from_secs(180);

/// A one-embryo dish, run flat out.
const ONE_EMBRYO: [&str; 6] = ["--embryos", "1", "--speed", "0", "--seed", "4"];

/// `ONE_EMBRYO` after `extra`.
fn one_embryo(extra: &[&'static str]) -> Vec<&'static str> {
    [extra, &ONE_EMBRYO[..]].concat()
}

fn state(c: &Console) -> serde_json::Value {
    let r = request(c.addr, "GET", "/api/state", &[], None);
    assert_eq!(r.status, 200);
    r.json()
}

fn post(c: &Console, path: &str, lease: Option<&str>) -> console_support::Reply {
    let mut h = vec![("Content-Type", "application/json")];
    if let Some(l) = lease {
        h.push(("X-Lease", l));
    }
    request(c.addr, "POST", path, &h, Some("{}"))
}

fn claim(c: &Console) -> String {
    let h = [("Content-Type", "application/json")];
    let r = request(c.addr, "POST", "/api/claim", &h, Some(r#"{"name":"op"}"#));
    r.json()["lease"].as_str().expect("a lease").to_string()
}

/// Presses `action` and waits until the worker is idle again; gives the state.
fn press(c: &Console, lease: &str, action: &str) -> serde_json::Value {
    let r = post(c, &format!("/api/action/{action}"), Some(lease));
    assert_eq!(r.status, 202, "{action}: {}", String::from_utf8_lossy(&r.body));
    wait_for(LONG, action, || {
        let s = state(c);
        (s["busy"].is_null()).then_some(s)
    })
}

fn signal(pid: u32, sig: &str) {
    let ok = std::process::Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
}

/// Exit, then the report and the log's first message (the run's settings).
fn exit_and_read(c: &mut Console, lease: &str) -> (serde_json::Value, serde_json::Value) {
    assert_eq!(post(c, "/api/action/exit", Some(lease)).status, 202);
    let status = c
        .wait_exit(Duration::from_secs(60))
        .expect("serve ends after Exit");
    assert!(status.success(), "{status:?}");
    read_run(&c.run_dir)
}

fn read_run(run_dir: &Path) -> (serde_json::Value, serde_json::Value) {
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("report.json")).expect("report.json"))
            .expect("JSON");
    let log = record::LogReader::open(run_dir.join("console.mcap")).expect("the log opens");
    assert!(log.is_complete(), "the log was closed with its summary");
    let first = match log.messages().next() {
        Some(Ok(record::Message::Json(j))) if j.topic == record::topics::RUN_CONFIG => j.value,
        other => panic!("the log starts with its settings, not {other:?}"),
    };
    (report, first)
}

/// Runs Cell Auto Microinject and checks that every row aims at `target`,
/// on the page, in report.json and in the log's settings.
fn injects_aiming_at(c: &mut Console, target: &str) {
    let lease = claim(c);
    let s = press(c, &lease, "microinject");
    let rows = s["results"].as_array().expect("results");
    assert!(!rows.is_empty(), "{s}");
    for r in rows {
        assert_eq!(r["target"], target, "page row {r}");
        assert!(
            r["tip_seen"].is_boolean() && r.get("tip_start_px").is_some(),
            "{r}"
        );
    }
    let (report, first) = exit_and_read(c, &lease);
    for r in report["runs"][0]["rows"].as_array().expect("report rows") {
        assert_eq!(r["target"], target, "report row {r}");
    }
    assert_eq!(first["job"]["target"], target, "the logged settings: {first}");
}

#[test]
fn serve_target_cell_aims_every_row_at_the_cell() {
    let mut c = Console::start(&one_embryo(&["--target", "cell"]));
    injects_aiming_at(&mut c, "cell");
}

#[test]
fn serve_config_takes_the_rig_files_target_and_target_overrides_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, "[target]\nregion = \"center\"\n").expect("write the rig file");
    let mut c = Console::start_config(&cfg, &ONE_EMBRYO);
    injects_aiming_at(&mut c, "center");
    let mut c = Console::start_config(&cfg, &one_embryo(&["--target", "yolk"]));
    injects_aiming_at(&mut c, "yolk");
}

#[test]
fn an_unknown_target_is_refused_before_listening() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_microinject"))
        .args(["serve", "--target", "heart", "--bind", "127.0.0.1:0"])
        .output()
        .expect("runs");
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("\"heart\" is not a target: use one of yolk, cell, center"),
        "{e}"
    );
}

#[test]
fn overlays_name_the_frame_they_were_computed_from() {
    let mut c = Console::start(&ONE_EMBRYO);
    let lease = claim(&c);
    assert_eq!(post(&c, "/api/action/start-live", Some(&lease)).status, 202);
    wait_for(LONG, "a live frame", || state(&c)["frame"]["seq"].as_u64());
    // In focus first, so the dish's embryo is found.
    press(&c, &lease, "autofocus");
    assert_eq!(
        post(&c, "/api/action/start-live", Some(&lease)).status,
        409,
        "still live"
    );
    let s = press(&c, &lease, "image-process");
    assert!(!s["embryos"].as_array().expect("embryos").is_empty(), "{s}");
    assert_eq!(
        s["live"], false,
        "Image Process pauses the live view on its frame: {s}"
    );
    let seq = s["frame"]["seq"].as_u64().expect("a frame");
    assert_eq!(s["embryos_frame_seq"].as_u64(), Some(seq), "{s}");
    assert_eq!(s["tip"]["frame_seq"].as_u64(), Some(seq), "{s}");
    assert_eq!(s["target_frame_seq"].as_u64(), Some(seq), "{s}");
    // The JPEG says which frame it is, so the page can match the overlays to it.
    let jpeg = request(c.addr, "GET", "/api/frame.jpg", &[], None);
    assert_eq!(jpeg.status, 200);
    assert_eq!(jpeg.header("x-frame-seq"), Some(seq.to_string().as_str()));
    // Live again: new frames, and the detections still name the frame they came from.
    assert_eq!(post(&c, "/api/action/start-live", Some(&lease)).status, 202);
    let later = wait_for(LONG, "a newer live frame", || {
        let s = state(&c);
        (s["frame"]["seq"].as_u64() > Some(seq)).then_some(s)
    });
    assert_eq!(later["embryos_frame_seq"].as_u64(), Some(seq), "{later}");
    // Through the whole sequence every overlay keeps naming a frame the rig grabbed.
    assert_eq!(post(&c, "/api/action/stop-live", Some(&lease)).status, 202);
    let s = press(&c, &lease, "microinject");
    let last = s["frame"]["seq"].as_u64().expect("frames");
    for key in ["embryos_frame_seq", "target_frame_seq"] {
        let k = s[key].as_u64().unwrap_or_else(|| panic!("{key} in {s}"));
        assert!(k > seq && k <= last, "{key} {k}: after {seq}, at most {last}");
    }
    let _ = exit_and_read(&mut c, &lease);
}

#[test]
fn sigint_mid_microinject_stops_the_manipulator_and_ends_like_exit_with_130() {
    let mut c = Console::start(&["--embryos", "2", "--speed", "1", "--seed", "2"]);
    let lease = claim(&c);
    assert_eq!(post(&c, "/api/action/microinject", Some(&lease)).status, 202);
    wait_for(LONG, "the sequence to drive the pipette", || {
        let s = state(&c);
        let step = s["progress"]["step"].as_str().unwrap_or("").to_string();
        ["approach", "penetrate"].contains(&step.as_str()).then_some(())
    });
    signal(c.child.id(), "-INT");
    let status = c
        .wait_exit(Duration::from_secs(60))
        .expect("serve ends on SIGINT");
    assert_eq!(status.code(), Some(130), "{status:?}");
    let (report, _) = read_run(&c.run_dir);
    let run = &report["runs"][0];
    assert_eq!(
        run["safe_stopped"], true,
        "the run stopped where it was: {report}"
    );
    assert!(
        run["injected"].as_u64().is_some_and(|n| n < 2),
        "the signal came before the second embryo: {report}"
    );
    // The sequence's last state is the safe stop, and no move was commanded after it.
    let log = record::LogReader::open(c.run_dir.join("console.mcap")).expect("the log");
    let mut states = Vec::new();
    let mut moves_after_stop = 0;
    for m in log.messages() {
        if let record::Message::Json(j) = m.expect("decodes") {
            if j.topic == record::topics::EVENTS && j.value["kind"] == "state" {
                states.push(j.value["state"].as_str().unwrap_or("").to_string());
            }
            let is_move = j.topic == record::topics::MP285_WIRE
                && j.value["direction"] == "tx"
                && j.value["hex"].as_str().is_some_and(|h| h.starts_with("6d"));
            if is_move && states.last().is_some_and(|s| s == "safe-stop") {
                moves_after_stop += 1;
            }
        }
    }
    assert_eq!(states.last().map(String::as_str), Some("safe-stop"), "{states:?}");
    assert!(!states.iter().any(|s| s == "done"), "{states:?}");
    assert_eq!(moves_after_stop, 0, "moves were sent after the stop");
}
