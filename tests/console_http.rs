//! `microinject serve` at the HTTP level: the token, one operator at a time,
//! and malformed requests that get a 4xx and change nothing.

mod console_support;

use std::time::Duration;

use console_support::{raw, request, wait_for, Console};

const TOKEN: &str = "test-token-0123456789";

fn auth() -> (&'static str, String) {
    ("Authorization", format!("Bearer {TOKEN}"))
}

fn state(c: &Console, lease: Option<&str>) -> serde_json::Value {
    let (k, v) = auth();
    let mut h = vec![(k, v.as_str())];
    if let Some(l) = lease {
        h.push(("X-Lease", l));
    }
    let r = request(c.addr, "GET", "/api/state", &h, None);
    assert_eq!(r.status, 200);
    r.json()
}

fn post(c: &Console, path: &str, lease: Option<&str>, body: &str) -> console_support::Reply {
    let (k, v) = auth();
    let mut h = vec![(k, v.as_str()), ("Content-Type", "application/json")];
    if let Some(l) = lease {
        h.push(("X-Lease", l));
    }
    request(c.addr, "POST", path, &h, Some(body))
}

/// The parts of the state a refused request must leave alone.
fn fingerprint(s: &serde_json::Value) -> String {
    format!(
        "{} {} {} {} {} {}",
        s["live"], s["busy"], s["exiting"], s["operator"], s["saved"], s["results"]
    )
}

#[test]
fn every_request_needs_the_token_when_one_is_set() {
    let c = Console::start(&["--token", TOKEN]);
    assert!(c.url.ends_with(&format!("/?token={TOKEN}")), "{}", c.url);
    for path in ["/", "/console.js", "/api/state", "/api/frame.jpg"] {
        let r = request(c.addr, "GET", path, &[], None);
        assert_eq!(r.status, 401, "{path} without a token");
        let r = request(
            c.addr,
            "GET",
            &format!("{path}?token=wrong-token-0000"),
            &[],
            None,
        );
        assert_eq!(r.status, 401, "{path} with a wrong token");
    }
    let r = request(
        c.addr,
        "POST",
        "/api/action/stop",
        &[("Content-Type", "application/json")],
        Some("{}"),
    );
    assert_eq!(r.status, 401, "even Stop needs the token");
    let page = request(c.addr, "GET", &format!("/?token={TOKEN}"), &[], None);
    assert_eq!(page.status, 200);
    let html = String::from_utf8_lossy(&page.body);
    assert!(
        html.contains("Cell Auto Microinject") && html.contains("Start Live"),
        "{html}"
    );
    assert!(html.contains(&format!("/console.js?token={TOKEN}")));
    let (k, v) = auth();
    assert_eq!(request(c.addr, "GET", "/api/state", &[(k, &v)], None).status, 200);
    assert_eq!(
        request(
            c.addr,
            "GET",
            "/api/state",
            &[("X-Microinject-Token", TOKEN)],
            None
        )
        .status,
        200
    );
}

#[test]
fn beyond_loopback_a_token_is_generated_and_required() {
    let c = Console::start_bind("0.0.0.0:0", &[]);
    let token = c
        .url
        .split("?token=")
        .nth(1)
        .expect("a generated token in the URL")
        .to_string();
    assert!(token.len() >= 16, "{token}");
    assert_eq!(request(c.addr, "GET", "/api/state", &[], None).status, 401);
    let r = request(c.addr, "GET", &format!("/api/state?token={token}"), &[], None);
    assert_eq!(r.status, 200);
}

#[test]
fn a_bad_token_argument_is_refused_before_listening() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_microinject"))
        .args(["serve", "--bind", "127.0.0.1:0", "--token", "<script>"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--token"), "{err}");
}

#[test]
fn a_foreign_host_header_is_refused_on_loopback() {
    let c = Console::start(&[]);
    let req = format!(
        "GET /api/state HTTP/1.1\r\nHost: evil.example:{}\r\nConnection: close\r\n\r\n",
        c.addr.port()
    );
    let r = raw(c.addr, req.as_bytes()).expect("reply");
    assert_eq!(r.status, 403);
    let r = request(c.addr, "GET", "/api/state", &[], None);
    assert_eq!(r.status, 200, "no token needed on loopback without --token");
}

#[test]
fn a_second_controller_is_refused_and_viewers_are_read_only() {
    let c = Console::start(&["--token", TOKEN]);
    let a = post(&c, "/api/claim", None, r#"{"name":"alice"}"#);
    assert_eq!(a.status, 200);
    let lease_a = a.json()["lease"].as_str().expect("lease").to_string();
    let b = post(&c, "/api/claim", None, r#"{"name":"bob"}"#);
    assert_eq!(b.status, 409, "{}", String::from_utf8_lossy(&b.body));
    assert!(b.json()["error"].as_str().unwrap_or("").contains("alice"));

    let before = fingerprint(&state(&c, None));
    for lease in [None, Some("not-the-lease")] {
        let r = post(&c, "/api/action/start-live", lease, "{}");
        assert_eq!(r.status, 403, "a viewer cannot start live ({lease:?})");
        assert_eq!(post(&c, "/api/release", lease, "{}").status, 403);
    }
    assert_eq!(
        fingerprint(&state(&c, None)),
        before,
        "refused requests changed the state"
    );

    let viewer = state(&c, None);
    assert_eq!(viewer["operator"]["you"], false);
    assert_eq!(viewer["operator"]["name"], "alice");
    assert_eq!(state(&c, Some(&lease_a))["operator"]["you"], true);

    assert_eq!(
        post(&c, "/api/action/start-live", Some(&lease_a), "{}").status,
        202
    );
    let s = wait_for(Duration::from_secs(30), "a live frame", || {
        let s = state(&c, None);
        (s["live"] == true && s["frame"].is_object()).then_some(s)
    });
    assert_eq!(s["frame"]["width"], 1280);
    let (k, v) = auth();
    let jpeg = request(c.addr, "GET", "/api/frame.jpg", &[(k, &v)], None);
    assert_eq!(jpeg.status, 200);
    assert_eq!(jpeg.header("content-type"), Some("image/jpeg"));
    assert_eq!(&jpeg.body[..2], &[0xFF, 0xD8], "a JPEG");

    // Any viewer may press the emergency Stop: stopping is never the unsafe choice.
    assert_eq!(post(&c, "/api/action/stop", None, "{}").status, 202);
    assert_eq!(state(&c, None)["stopped"], true);

    // After a release, the other operator can take control.
    assert_eq!(post(&c, "/api/release", Some(&lease_a), "{}").status, 200);
    let b = post(&c, "/api/claim", None, r#"{"name":"bob"}"#);
    assert_eq!(b.status, 200);
}

#[test]
fn malformed_requests_get_4xx_and_change_nothing() {
    let c = Console::start(&["--token", TOKEN]);
    let lease = post(&c, "/api/claim", None, r#"{"name":"op"}"#).json()["lease"]
        .as_str()
        .expect("lease")
        .to_string();
    let before = fingerprint(&state(&c, Some(&lease)));
    let (k, v) = auth();
    let h = |ct: &'static str| {
        vec![
            (k, v.clone()),
            ("Content-Type", ct.to_string()),
            ("X-Lease", lease.clone()),
        ]
    };
    let send = |method: &str, path: &str, headers: Vec<(&str, String)>, body: Option<&str>| {
        let hs: Vec<(&str, &str)> = headers.iter().map(|(k, v)| (*k, v.as_str())).collect();
        request(c.addr, method, path, &hs, body).status
    };
    let cases: Vec<(&str, u16)> = vec![
        (
            "form content type",
            send(
                "POST",
                "/api/action/start-live",
                h("application/x-www-form-urlencoded"),
                Some("a=1"),
            ),
        ),
        (
            "no content type",
            send(
                "POST",
                "/api/action/start-live",
                vec![(k, v.clone()), ("X-Lease", lease.clone())],
                Some("{}"),
            ),
        ),
        (
            "not JSON",
            send(
                "POST",
                "/api/action/start-live",
                h("application/json"),
                Some("{live: true"),
            ),
        ),
        (
            "JSON array",
            send(
                "POST",
                "/api/action/start-live",
                h("application/json"),
                Some("[]"),
            ),
        ),
        (
            "unexpected fields",
            send(
                "POST",
                "/api/action/start-live",
                h("application/json"),
                Some(r#"{"x":1}"#),
            ),
        ),
        (
            "unknown action",
            send(
                "POST",
                "/api/action/launch-missiles",
                h("application/json"),
                Some("{}"),
            ),
        ),
        (
            "GET on an action",
            send("GET", "/api/action/start-live", h("application/json"), None),
        ),
        (
            "POST on the state",
            send("POST", "/api/state", h("application/json"), Some("{}")),
        ),
        (
            "unknown page",
            send("GET", "/etc/passwd", h("application/json"), None),
        ),
        (
            "junk query",
            send("GET", "/api/state?x=%3Cscript%3E", h("application/json"), None),
        ),
        (
            "stop live when not live",
            send("POST", "/api/action/stop-live", h("application/json"), Some("{}")),
        ),
        (
            "save with no image",
            send(
                "POST",
                "/api/action/save-image",
                h("application/json"),
                Some("{}"),
            ),
        ),
        (
            "bad claim name",
            send(
                "POST",
                "/api/claim",
                h("application/json"),
                Some(r#"{"name":42}"#),
            ),
        ),
        (
            "huge body",
            send(
                "POST",
                "/api/action/start-live",
                h("application/json"),
                Some(&format!("{{\"p\":\"{}\"}}", "x".repeat(10_000))),
            ),
        ),
    ];
    for (what, status) in &cases {
        assert!((400..500).contains(status), "{what}: got {status}");
    }
    let garbage = raw(c.addr, b"\x16\x03\x01garbage that is not HTTP\r\n\r\n");
    if let Ok(r) = garbage {
        assert!((400..500).contains(&r.status), "garbage: {}", r.status);
    }
    assert_eq!(
        fingerprint(&state(&c, Some(&lease))),
        before,
        "a malformed request changed the state"
    );
    // And the console still works.
    assert_eq!(post(&c, "/api/action/start-live", Some(&lease), "{}").status, 202);
    assert_eq!(state(&c, None)["live"], true);
    assert_eq!(
        post(&c, "/api/action/start-live", Some(&lease), "{}").status,
        409,
        "already live"
    );
}

#[test]
fn emergency_stop_mid_run_stops_safely_and_exit_mid_run_closes_the_log() {
    let mut c = Console::start(&["--token", TOKEN, "--speed", "1", "--embryos", "2"]);
    let lease = post(&c, "/api/claim", None, r#"{"name":"op"}"#).json()["lease"]
        .as_str()
        .expect("lease")
        .to_string();
    assert_eq!(
        post(&c, "/api/action/microinject", Some(&lease), "{}").status,
        202
    );
    // Wait until the pipette is being driven (past the focus and calibration).
    wait_for(
        Duration::from_secs(120),
        "the sequence to reach an embryo",
        || {
            let s = state(&c, Some(&lease));
            let step = s["progress"]["step"].as_str().unwrap_or("").to_string();
            ["locate-tip", "approach", "penetrate"]
                .contains(&step.as_str())
                .then_some(())
        },
    );
    assert_eq!(post(&c, "/api/action/stop", None, "{}").status, 202);
    let s = wait_for(Duration::from_secs(60), "the run to end after Stop", || {
        let s = state(&c, Some(&lease));
        s["busy"].is_null().then_some(s)
    });
    let status = s["status"].as_str().unwrap_or("");
    assert!(status.contains("stopped by the operator"), "{status}");
    assert!(
        !s["results"]
            .as_array()
            .is_some_and(|r| r.iter().all(|row| row["injected"] == true)),
        "the stop came before every embryo was injected: {}",
        s["results"]
    );

    // A new run after the stop, then Exit while it runs: the step ends, the log closes.
    assert_eq!(
        post(&c, "/api/action/microinject", Some(&lease), "{}").status,
        202
    );
    wait_for(Duration::from_secs(60), "the second run to start", || {
        state(&c, Some(&lease))["progress"]["step"].as_str().map(|_| ())
    });
    assert_eq!(post(&c, "/api/action/exit", Some(&lease), "{}").status, 202);
    assert_eq!(
        post(&c, "/api/action/autofocus", Some(&lease), "{}").status,
        409,
        "nothing starts while closing"
    );
    let exit = c
        .wait_exit(Duration::from_secs(120))
        .expect("serve ends after Exit");
    assert!(exit.success(), "{exit:?}");
    let log = record::LogReader::open(c.run_dir.join("console.mcap")).expect("the log opens");
    assert!(log.is_complete(), "the log was closed cleanly");
    assert!(log.summary().count(record::topics::MP285_WIRE) > 0);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(c.run_dir.join("report.json")).expect("report")).expect("JSON");
    assert_eq!(report["runs"].as_array().map(Vec::len), Some(2), "{report}");
}

#[test]
fn a_post_from_another_sites_page_is_refused() {
    let c = Console::start(&["--token", TOKEN]);
    let (k, v) = auth();
    let json = ("Content-Type", "application/json");
    for origin in ["http://evil.example", "null", "http://127.0.0.1:1"] {
        let h = [(k, v.as_str()), json, ("Origin", origin)];
        let r = request(c.addr, "POST", "/api/action/stop", &h, Some("{}"));
        assert_eq!(r.status, 403, "Origin {origin}");
        let r = request(c.addr, "POST", "/api/claim", &h, Some(r#"{"name":"mallory"}"#));
        assert_eq!(r.status, 403, "claim from Origin {origin}");
    }
    let s = state(&c, None);
    assert_eq!(s["stopped"], false, "a foreign STOP changed the state");
    assert_eq!(s["operator"]["held"], false, "a foreign claim took control");
    // The console's own page (the Origin a browser sends for it) is served.
    let own = format!("http://{}", c.addr);
    let h = [(k, v.as_str()), json, ("Origin", own.as_str())];
    assert_eq!(
        request(c.addr, "POST", "/api/action/stop", &h, Some("{}")).status,
        202
    );
    assert_eq!(state(&c, None)["stopped"], true);
}

#[test]
fn the_auth_scheme_is_accepted_in_any_case() {
    let c = Console::start(&["--token", TOKEN]);
    for scheme in ["Bearer", "bearer", "BEARER"] {
        let v = format!("{scheme} {TOKEN}");
        let r = request(c.addr, "GET", "/api/state", &[("Authorization", &v)], None);
        assert_eq!(r.status, 200, "{scheme}");
    }
    let v = format!("Basic {TOKEN}");
    let r = request(c.addr, "GET", "/api/state", &[("Authorization", &v)], None);
    assert_eq!(r.status, 401, "another scheme");
    assert_eq!(r.header("www-authenticate"), Some("Bearer"));
}

#[test]
fn the_token_comes_from_a_file_or_the_environment() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("token");
    std::fs::write(&file, format!("{TOKEN}\n")).expect("write the token file");
    let path = file.to_string_lossy().into_owned();
    let from_file = Console::start(&["--token-file", &path]);
    let from_env = Console::start_env("127.0.0.1:0", &[], &[("MICROINJECT_TOKEN", TOKEN)]);
    for c in [&from_file, &from_env] {
        assert!(c.url.ends_with(&format!("/?token={TOKEN}")), "{}", c.url);
        assert_eq!(request(c.addr, "GET", "/api/state", &[], None).status, 401);
        let (k, v) = auth();
        assert_eq!(request(c.addr, "GET", "/api/state", &[(k, &v)], None).status, 200);
    }
}

/// Runs `microinject serve ARGS`, which must refuse to start before
/// listening (it is killed after 20 s if it does start); gives stderr.
fn refused(args: &[&str], env: &[(&str, &str)]) -> String {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_microinject"))
        .args(["serve", "--bind", "127.0.0.1:0", "--out"])
        .arg(std::env::temp_dir().join("microinject-refused-serve"))
        .args(args)
        .env_remove("MICROINJECT_TOKEN")
        .envs(env.iter().copied())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run");
    let t0 = std::time::Instant::now();
    while matches!(child.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    // Still running: it started serving. Kill it; the asserts below say so.
    let _ = child.kill();
    let out = child.wait_with_output().expect("output");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} started: {err}");
    assert!(out.stdout.is_empty(), "{args:?} printed a URL");
    err
}

#[test]
fn bad_token_sources_are_refused_naming_the_source() {
    let dir = tempfile::tempdir().expect("temp dir");
    let short = dir.path().join("short");
    std::fs::write(&short, "abc\n").expect("write");
    let short = short.to_string_lossy().into_owned();
    let missing = dir.path().join("missing").to_string_lossy().into_owned();
    let folder = dir.path().to_string_lossy().into_owned();
    for (args, says) in [
        (vec!["--token-file", short.as_str()], short.as_str()),
        (vec!["--token-file", missing.as_str()], missing.as_str()),
        (vec!["--token-file", folder.as_str()], "not a regular file"),
        (vec!["--token-file", "/dev/zero"], "not a regular file"),
        (
            vec!["--token", TOKEN, "--token-file", short.as_str()],
            "cannot be used with",
        ),
    ] {
        let err = refused(&args, &[]);
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let err = refused(&[], &[("MICROINJECT_TOKEN", "<script>")]);
    assert!(err.contains("MICROINJECT_TOKEN"), "{err}");
}

#[test]
fn help_says_that_a_token_argument_shows_in_ps() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_microinject"))
        .args(["serve", "--help"])
        .output()
        .expect("run");
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(
        help.contains("--token-file") && help.contains("MICROINJECT_TOKEN"),
        "{help}"
    );
    assert!(help.contains("`ps`"), "{help}");
}

#[test]
fn an_embryo_count_outside_1_to_200_is_refused() {
    for n in ["0", "201", "100000000", "-1"] {
        let err = refused(&[&format!("--embryos={n}")], &[]);
        assert!(err.contains("--embryos"), "{n}: {err}");
    }
}
