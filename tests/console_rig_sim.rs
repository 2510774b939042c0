//! `serve --config` on the hardware-in-the-loop rig: the console's Cell Auto
//! Microinject runs the control code on the real drivers (MP-285s on ptys,
//! the stream camera, the command injector) and injects every embryo into
//! the yolk; then SIGTERM ends the session like Exit: the log closed whole,
//! report.json written, exit status 130.

mod console_support;

mod rig_sim_support;

use std::time::Duration;

use console_support::{request, wait_for, Console};
use rig_sim_support::{sigterm, start, stop};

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
    let cfg = dir.path().join("rig.toml");
    let embryos = 2;
    let sim = start(11, embryos, &cfg);
    let mut c = Console::start_config(&cfg, &[]);
    let lease = post(&c, "/api/claim", None, r#"{"name":"op"}"#).json()["lease"]
        .as_str()
        .expect("lease")
        .to_string();
    let r = post(&c, "/api/action/microinject", Some(&lease), "{}");
    assert_eq!(r.status, 202, "{}", String::from_utf8_lossy(&r.body));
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
