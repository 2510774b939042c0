//! `microinject doctor` end to end: the simulated rig, a bad config, a missing
//! port, an MP-285 simulator behind a pseudo-terminal, the injector on ptys,
//! a sequence camera from files, and the calibration age.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_microinject")
}

fn doctor(args: &[&str]) -> (Output, String) {
    let out = Command::new(bin())
        .arg("doctor")
        .args(args)
        .output()
        .expect("run microinject");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    (out, text)
}

fn line<'a>(text: &'a str, check: &str) -> &'a str {
    text.lines()
        .find(|l| {
            l.get(5..)
                .is_some_and(|rest| rest.starts_with(&format!("{check}:")))
        })
        .unwrap_or_else(|| panic!("no '{check}' line in:\n{text}"))
}

fn write_config(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("rig.toml");
    std::fs::write(&path, text).expect("write config");
    path
}

#[test]
fn the_simulated_rig_passes_every_check() {
    let (out, text) = doctor(&[]);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(line(&text, "config").contains("simulated rig"), "{text}");
    let status = line(&text, "manipulator status");
    assert!(status.starts_with("ok"), "{status}");
    assert!(
        status.contains("STEP_DIV 25") && status.contains("version 3.40"),
        "{status}"
    );
    assert!(line(&text, "manipulator position").starts_with("ok"), "{text}");
    let cam = line(&text, "camera frame");
    assert!(
        cam.contains("1280x1024 px as configured") && cam.contains("25.0 fps"),
        "{cam}"
    );
    assert!(line(&text, "injector").starts_with("ok"), "{text}");
    assert!(text.trim_end().ends_with("every check passed"), "{text}");
}

#[test]
fn a_bad_config_fails_naming_the_key() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = write_config(dir.path(), "[optics]\num_per_px = -2.0\n");
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let l = line(&text, "config");
    assert!(
        l.starts_with("FAIL") && l.contains("optics.um_per_px") && l.contains("-- fix:"),
        "{l}"
    );

    let cfg = write_config(dir.path(), "[camera]\nwidht = 1280\n");
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1));
    assert!(line(&text, "config").contains("camera.widht"), "{text}");
}

#[test]
fn a_missing_port_fails_with_a_hint() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = write_config(
        dir.path(),
        "[manipulator]\nkind = \"mp285\"\nport = \"/dev/ttyMISSING9\"\n",
    );
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let l = line(&text, "manipulator port");
    assert!(
        l.starts_with("FAIL") && l.contains("/dev/ttyMISSING9") && l.contains("fix:"),
        "{l}"
    );
    assert!(
        line(&text, "camera frame").starts_with("ok"),
        "the other checks still run:\n{text}"
    );
    assert!(text.contains("check(s) failed"), "{text}");
}

#[test]
fn an_mp285_simulator_on_a_pty_reads_like_a_controller() {
    // The simulated controller the `mp285-sim` command serves, behind a real pty.
    let sim = mp285::sim::PtySim::start(mp285::sim::SimConfig::default()).expect("pty sim");
    let path = sim.path().to_string();
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = write_config(
        dir.path(),
        &format!("[manipulator]\nkind = \"mp285\"\nport = \"{path}\"\nenvelope_x_um = [-5000.0, 5000.0]\n"),
    );
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    let sent = sim.handle().commands();
    let _ = sim.shutdown();
    assert!(
        sent.contains(&b's') && sent.contains(&b'c'),
        "status and position were asked: {sent:?}"
    );
    assert!(
        !sent.contains(&b'm'),
        "doctor never moves the manipulator: {sent:?}"
    );
    assert!(line(&text, "manipulator port").starts_with("ok"), "{text}");
    let status = line(&text, "manipulator status");
    assert!(
        status.starts_with("ok") && status.contains("STEP_DIV 25") && status.contains("version 3.40"),
        "{status}"
    );
    assert!(
        line(&text, "manipulator position").contains("inside the envelope [-5000, 5000]"),
        "{text}"
    );
    // No calibration in a fresh file: a warning, not a failure.
    assert!(line(&text, "calibration").starts_with("warn"), "{text}");
    assert!(out.status.success(), "{text}");
}

#[test]
fn a_trigger_injector_on_a_pty_reports_the_missing_modem_lines() {
    let (_master, slave) = TTYPort::pair().expect("pty");
    let path = slave.name().expect("pty name");
    drop(slave);
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = write_config(
        dir.path(),
        &format!("[injector]\nkind = \"trigger\"\nport = \"{path}\"\nline = \"rts\"\n"),
    );
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(line(&text, "injector port").starts_with("ok"), "{text}");
    let l = line(&text, "injector line");
    assert!(
        l.starts_with("FAIL") && l.contains("RTS") && l.contains("modem lines"),
        "{l}"
    );
}

#[test]
fn a_command_injector_on_a_pty_gets_one_pulse_with_pulse() {
    let (mut master, slave) = TTYPort::pair().expect("pty");
    let path = slave.name().expect("pty name");
    let box_thread = std::thread::spawn(move || {
        master.set_timeout(Duration::from_secs(20)).expect("timeout");
        let mut got = Vec::new();
        let mut b = [0u8; 1];
        while master.read(&mut b).is_ok_and(|n| n == 1) {
            got.push(b[0]);
            if b[0] == b'\n' {
                let _ = master.write_all(b"OK\n");
                break;
            }
        }
        // Keep the master open until the doctor has read the reply and closed its end.
        std::thread::sleep(Duration::from_millis(500));
        got
    });
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = write_config(
        dir.path(),
        &format!("[injector]\nkind = \"command\"\nport = \"{path}\"\n\n[injection]\nduration_ms = 35.0\n"),
    );
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8"), "--pulse"]);
    drop(slave);
    let got = box_thread.join().expect("box");
    assert_eq!(got, b"P 35\n", "{text}");
    assert!(
        line(&text, "injector").contains("acknowledged a 35 ms pulse"),
        "{text}"
    );
    assert!(out.status.success(), "{text}");
}

#[test]
fn a_sequence_camera_is_checked_against_the_configured_size() {
    let dir = tempfile::tempdir().expect("temp dir");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("dir");
    for i in 0..3u8 {
        let img = image::GrayImage::from_pixel(64, 48, image::Luma([i * 40]));
        img.save(frames.join(format!("f{i}.png"))).expect("png");
    }
    let text = "[camera]\nkind = \"sequence\"\npath = \"frames\"\nwidth = 64\nheight = 48\nfps = 50.0\n";
    let cfg = write_config(dir.path(), text);
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8"), "--frames", "3"]);
    let cam = line(&text, "camera frame");
    assert!(
        cam.starts_with("ok") && cam.contains("(3 files) 64x48 px as configured"),
        "{cam}"
    );
    assert!(out.status.success(), "{text}");

    let cfg = write_config(dir.path(), "[camera]\nkind = \"sequence\"\npath = \"frames\"\n");
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8"), "--frames", "2"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        line(&text, "camera frame").contains("64x48 px but camera.width x height is 1280x1024"),
        "{text}"
    );
}

#[test]
fn the_calibration_age_is_reported() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = "[calibration]\nwritten_at = 2020-01-01T00:00:00Z\na = [[0.5, 0.0], [0.0, 0.5]]\nt = [640.0, 512.0]\nrms_px = 0.4\nmax_px = 0.8\nsamples = 9\n";
    let cfg = write_config(dir.path(), text);
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    let l = line(&text, "calibration");
    assert!(
        l.starts_with("warn") && l.contains("2020-01-01T00:00:00Z") && l.contains("days old"),
        "{l}"
    );
    assert!(
        out.status.success(),
        "an old calibration warns but does not fail:\n{text}"
    );
}

#[test]
fn an_mcap_log_plays_as_the_camera() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("run.mcap");
    let mut rec = record::create_file(&log).expect("create log");
    for i in 0..4u64 {
        rec.frame(
            record::topics::CAMERA_IMAGE,
            i * 40_000_000,
            32,
            24,
            &[i as u8; 32 * 24],
        )
        .expect("frame");
    }
    rec.finish().expect("finish");
    let cfg = write_config(
        dir.path(),
        "[camera]\nkind = \"mcap\"\npath = \"run.mcap\"\nwidth = 32\nheight = 24\n",
    );
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8"), "--frames", "4"]);
    let cam = line(&text, "camera frame");
    assert!(
        cam.starts_with("ok") && cam.contains("32x24 px as configured"),
        "{cam}"
    );
    assert!(
        cam.contains("fps over 4 frames"),
        "recorded pace, about 25 fps: {cam}"
    );
    assert!(out.status.success(), "{text}");

    let cfg = write_config(dir.path(), "[camera]\nkind = \"mcap\"\npath = \"missing.mcap\"\n");
    let (out, text) = doctor(&["--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1));
    assert!(line(&text, "camera").contains("missing.mcap"), "{text}");
}
