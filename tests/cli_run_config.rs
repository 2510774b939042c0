//! End-to-end tests of `microinject run --config FILE`: a rig file of the
//! simulated rig runs the job with the file's settings and writes the
//! calibration back (keeping the rest of the file); bad files and missing
//! ports are refused with one line naming the key or the port, exit 2,
//! before any log is written.

use std::path::Path;
use std::process::{Command, Output};

fn run_config(cfg: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_microinject"))
        .arg("run")
        .arg("--config")
        .arg(cfg)
        .args(extra)
        .output()
        .expect("runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Replays `log` and checks that the job ran again identically.
fn assert_replay_matches(log: &Path) {
    let r = Command::new(env!("CARGO_BIN_EXE_microinject"))
        .arg("replay")
        .arg(log)
        .output()
        .expect("replay runs");
    let (rout, rerr) = text(&r);
    assert!(r.status.success(), "{rout}\n{rerr}");
    assert!(rout.contains("replay matches"), "{rout}");
}

/// Writes `tip.png` (a dark wedge on a light field, 16 x 12 px) into `dir`
/// and returns the `[tip]` table naming it, the tip at (8, 6).
fn tip_table(dir: &Path) -> String {
    let (w, h) = (16usize, 12usize);
    let px: Vec<u8> = (0..w * h)
        .map(|i| {
            if i % w <= 8 && (i / w).abs_diff(6) * 2 <= 8 - i % w {
                40
            } else {
                200
            }
        })
        .collect();
    let view = vision::ImageView::new(&px, w, h, w).expect("view");
    devices::imagefile::save_gray_png(&dir.join("tip.png"), &view).expect("png");
    "[tip]\ntemplate = \"tip.png\"\noffset = [8, 6]\n".into()
}

#[test]
fn a_simulated_rig_file_runs_injects_and_gets_its_calibration_written_back() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("rig.toml");
    let original = "# the bench rig\n[servo]\ntolerance_px = 3.0 # arrived within 3 px\n\n[injection]\nduration_ms = 80.0\n";
    std::fs::write(&cfg, original).expect("write config");
    let log = dir.path().join("run.mcap");
    let o = run_config(
        &cfg,
        &[
            "--seed",
            "3",
            "--embryos",
            "2",
            "--log",
            log.to_str().expect("utf-8"),
        ],
    );
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("2 of 2 injected"), "{stdout}");
    assert!(stderr.contains("inject"), "{stderr}");
    assert!(std::fs::metadata(&log).expect("log written").len() > 1000);

    // The log is whole and records the file's settings: replay runs the
    // same job again with them and finds every command the same.
    assert_replay_matches(&log);

    let written = std::fs::read_to_string(&cfg).expect("read back");
    assert!(
        written.starts_with(original),
        "the rest of the file is kept:\n{written}"
    );
    assert!(written.contains("[calibration]"), "{written}");
    assert!(written.contains("written_at = "), "{written}");
    assert!(written.contains("rms_px = "), "{written}");

    // The same rig again: the file's calibration is loaded, checked at 3
    // fresh points and kept (the log says so), not refitted.
    let again = dir.path().join("again.mcap");
    let o = run_config(
        &cfg,
        &[
            "--seed",
            "3",
            "--embryos",
            "2",
            "--log",
            again.to_str().expect("utf-8"),
        ],
    );
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    let said: Vec<String> = record::LogReader::open(&again)
        .expect("reads")
        .messages()
        .filter_map(|m| match m.expect("message") {
            record::Message::Log(l) => Some(l.message),
            _ => None,
        })
        .collect();
    assert!(
        said.iter()
            .any(|m| m.contains("calibration from the rig file kept")),
        "{said:?}"
    );
    assert!(!said.iter().any(|m| m.starts_with("calibrated:")), "{said:?}");

    // Another dish (another mapping): the check fails, it is refitted, and the run goes on.
    let o = run_config(&cfg, &["--seed", "4", "--embryos", "1"]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("1 of 1 injected"), "{stdout}");
    assert!(stderr.contains("failed its 3-point check"), "{stderr}");
}

/// Runs a bad file with --log and checks the refusal: exit 2, one line naming `want`, no log.
/// The manipulator z of every logged position of the run in `log`.
fn logged_z(log: &Path) -> Vec<f64> {
    let reader = record::LogReader::open(log).expect("reads");
    let mut zs = Vec::new();
    for m in reader.messages() {
        if let record::Message::Json(j) = m.expect("message") {
            if j.topic == record::topics::MANIPULATOR_POSITION {
                let p: record::json::Position = j.parse().expect("a position").expect("parses");
                zs.push(p.z_um);
            }
        }
    }
    zs
}

#[test]
fn a_simulated_run_keeps_the_rig_files_envelope_as_a_real_one_does() {
    let dir = tempfile::tempdir().expect("temp dir");
    let args = |log: &Path| {
        [
            "--seed",
            "1",
            "--embryos",
            "1",
            "--log",
            log.to_str().expect("utf-8"),
        ]
        .map(String::from)
    };
    // The file's default envelope: the pipette moves far in z.
    let wide = dir.path().join("wide.toml");
    std::fs::write(&wide, "[servo]\ntolerance_px = 3.0\n").expect("write");
    let wide_log = dir.path().join("wide.mcap");
    let a = args(&wide_log);
    run_config(&wide, &a.iter().map(String::as_str).collect::<Vec<_>>());
    let zs = logged_z(&wide_log);
    // (Beyond the narrow envelope below: the start may lie outside it.)
    assert!(
        zs.iter().any(|z| !(0.0..=1.0).contains(z) && *z != zs[0]),
        "the wide run never left [0, 1] but at its start z {}: {zs:?}",
        zs[0]
    );

    // z narrowed to [0, 1] um: no move beyond it is made.
    let narrow = dir.path().join("narrow.toml");
    std::fs::write(&narrow, "[manipulator]\nenvelope_z_um = [0.0, 1.0]\n").expect("write");
    let log = dir.path().join("narrow.mcap");
    let a = args(&log);
    let o = run_config(&narrow, &a.iter().map(String::as_str).collect::<Vec<_>>());
    let (stdout, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stderr.contains("safe stop"), "{stderr}");
    // The start may lie outside [0, 1]; every other position lies inside.
    let zs = logged_z(&log);
    let start = zs.first().copied().unwrap_or(0.0);
    for z in &zs {
        assert!(
            *z == start || (0.0..=1.0).contains(z),
            "z {z} um (start {start}) in {zs:?}"
        );
    }
    // The envelope is logged: replay runs the same refusals again.
    assert_replay_matches(&log);
}

fn refused(body: &str, want: &[&str]) -> String {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, body).expect("write config");
    let log = dir.path().join("run.mcap");
    let o = run_config(&cfg, &["--log", log.to_str().expect("utf-8")]);
    let (stdout, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{stdout}\n{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    for w in want {
        assert!(stderr.contains(w), "no {w} in {stderr}");
    }
    assert!(stdout.is_empty(), "{stdout}");
    stderr
}

#[test]
fn an_unknown_key_or_a_negative_pixel_size_is_refused_with_the_key_named() {
    let e = refused("[optics]\num_per_pix = 2.0\n", &["optics.um_per_pix", "unknown"]);
    assert!(e.contains("rig.toml"), "{e}");
    refused("[optics]\num_per_px = -2.0\n", &["optics.um_per_px", "positive"]);
    refused(
        "[servo]\ntolerance_px = 3.0\n[stage]\nkind = \"sim\"\n",
        &["stage"],
    );
}

#[test]
fn a_missing_serial_port_fails_with_a_clear_error_naming_the_port() {
    let dir = tempfile::tempdir().expect("temp dir");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("dir");
    let body = format!(
        "[camera]\nkind = \"sequence\"\npath = \"{}\"\n\n[manipulator]\nkind = \"mp285\"\nport = \"/dev/ttyGONE41\"\n\n\
         [focus]\nkind = \"mp285\"\nport = \"/dev/ttyGONE42\"\n\n[injector]\nkind = \"command\"\nport = \"/dev/ttyGONE43\"\n\n{}",
        frames.display(),
        tip_table(dir.path())
    );
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, &body).expect("write config");
    let o = run_config(&cfg, &[]);
    let (stdout, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{stdout}\n{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.contains("manipulator.port"), "{stderr}");
    assert!(stderr.contains("/dev/ttyGONE41"), "{stderr}");
    assert_eq!(
        stderr.matches("/dev/ttyGONE41").count(),
        1,
        "named once: {stderr}"
    );
    // The file is left as it was: nothing was calibrated.
    assert_eq!(std::fs::read_to_string(&cfg).expect("read back"), body);
}

#[test]
fn a_simulated_device_among_real_ones_is_refused_naming_its_key() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("rig.toml");
    std::fs::write(
        &cfg,
        "[injector]\nkind = \"command\"\nport = \"/dev/ttyGONE44\"\n",
    )
    .expect("write");
    let o = run_config(&cfg, &[]);
    let (_, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("manipulator.kind = \"sim\""), "{stderr}");
}

/// Three featureless z-stack planes of 64 x 48 px (nothing to focus on) in `dir/stack`.
fn blank_stack(dir: &Path) -> (usize, usize) {
    let stack = dir.join("stack");
    std::fs::create_dir(&stack).expect("dir");
    let (w, h) = (64usize, 48usize);
    let mut csv = String::from("file,z_um\n");
    for (i, z) in [0.0f64, 100.0, 200.0].iter().enumerate() {
        let px = vec![90 + 10 * i as u8; w * h];
        let view = vision::ImageView::new(&px, w, h, w).expect("view");
        let name = format!("p{i}.png");
        devices::imagefile::save_gray_png(&stack.join(&name), &view).expect("png");
        csv.push_str(&format!("{name},{z}\n"));
    }
    std::fs::write(stack.join("stack.csv"), csv).expect("csv");
    (w, h)
}

/// Runs a real rig file: the blank z-stack's planes as the camera (`camera`
/// says how: `kind = "zstack"` or a looped sequence of its files), the
/// simulated MP-285 behind a pseudo-terminal as the manipulator, a command box
/// on a pty as the injector, and `focus` as the `[focus]` table; checks that the job ran on
/// these devices and failed honestly (nothing to focus on) and that the log's
/// time never goes back. Returns the log.
fn real_rig_run(dir: &Path, camera: &str, focus: &str, topics: &[&str]) -> std::path::PathBuf {
    let (w, h) = blank_stack(dir);
    let arm = mp285::sim::PtySim::start(mp285::sim::SimConfig::default()).expect("pty sim");
    let (_master, slave) = serialport::TTYPort::pair().expect("pty");
    let inj = serialport::SerialPort::name(&slave).expect("pty name");
    let body = format!(
        "[camera]\n{camera}\nwidth = {w}\nheight = {h}\n\n\
         {focus}\n\
         [manipulator]\nkind = \"mp285\"\nport = \"{}\"\n\n\
         [injector]\nkind = \"command\"\nport = \"{inj}\"\n\n{}",
        arm.path(),
        tip_table(dir)
    );
    let cfg = dir.join("rig.toml");
    std::fs::write(&cfg, &body).expect("write config");
    let log = dir.join("run.mcap");
    let o = run_config(&cfg, &["--log", log.to_str().expect("utf-8")]);
    let (stdout, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains("0 of "), "{stdout}");
    assert!(stdout.contains("autofocus"), "{stdout}");
    assert!(!arm.handle().commands().is_empty(), "the MP-285 was spoken to");
    assert!(std::fs::metadata(&log).expect("log").len() > 0);
    // A real rig's log replays with its own settings (vision only) and exits 0.
    let r = Command::new(env!("CARGO_BIN_EXE_microinject"))
        .arg("replay")
        .arg(&log)
        .output()
        .expect("replay runs");
    let (rout, rerr) = text(&r);
    assert!(r.status.success(), "{rout}\n{rerr}");
    assert!(rout.contains("a real run log"), "{rout}");
    // No calibration was accepted, so the file is unchanged.
    assert_eq!(std::fs::read_to_string(&cfg).expect("read back"), body);
    let _ = arm.shutdown();
    log_time_is_monotonic(&log, topics);
    log
}

#[test]
fn a_real_rig_file_opens_its_devices_and_runs_the_job_on_them() {
    let dir = tempfile::tempdir().expect("temp dir");
    real_rig_run(
        dir.path(),
        "kind = \"zstack\"\npath = \"stack\"",
        "[focus]\nkind = \"zstack\"\nrange_um = [0.0, 200.0]\n",
        &["/camera/image", "/mp285/wire", "/events"],
    );
}

#[test]
fn a_second_mp285_as_the_focus_drive_logs_on_the_same_clock() {
    let dir = tempfile::tempdir().expect("temp dir");
    let focus = mp285::sim::PtySim::start(mp285::sim::SimConfig::default()).expect("pty sim");
    real_rig_run(
        dir.path(),
        "kind = \"sequence\"\npath = \"stack/*.png\"\nfps = 0.0\nloop = true",
        &format!(
            "[focus]\nkind = \"mp285\"\nport = \"{}\"\naxis = \"z\"\nrange_um = [0.0, 200.0]\n",
            focus.path()
        ),
        &["/camera/image", "/mp285/wire", "/focus/wire", "/events"],
    );
    assert!(
        focus.handle().commands().contains(&b'm'),
        "the focus controller moved"
    );
    let _ = focus.shutdown();
}

/// Every message of the log, in file order, has a log time no earlier than
/// the one before it, whatever its topic or device: the camera, the drivers
/// and the job all read one clock. Each of `topics` must be in the log.
fn log_time_is_monotonic(log: &Path, topics: &[&str]) {
    let reader = record::LogReader::open(log).expect("the log reads");
    let mut last: Option<(u64, String)> = None;
    let mut seen = std::collections::BTreeSet::new();
    for msg in reader.messages() {
        let msg = msg.expect("message decodes");
        let (t, topic) = (msg.t_ns(), msg.topic().to_string());
        if let Some((t0, topic0)) = &last {
            assert!(
                t >= *t0,
                "log time goes back from {t0} ns ({topic0}) to {t} ns ({topic})"
            );
        }
        seen.insert(topic.clone());
        last = Some((t, topic));
    }
    for t in topics {
        assert!(seen.contains(*t), "no {t} in the log: {seen:?}");
    }
}

/// A real rig with every device named but `tip_section` for its `[tip]`:
/// exit 2, one line, naming `want`, no port opened; `at_load`: refused with
/// the file, before the log is created.
fn real_rig_refused(tip_section: &str, want: &[&str], at_load: bool) -> String {
    let dir = tempfile::tempdir().expect("temp dir");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("dir");
    let body = format!(
        "[camera]\nkind = \"sequence\"\npath = \"frames\"\n\n[manipulator]\nkind = \"mp285\"\nport = \"/dev/ttyGONE45\"\n\n\
         [focus]\nkind = \"mp285\"\nport = \"/dev/ttyGONE46\"\n\n[injector]\nkind = \"command\"\nport = \"/dev/ttyGONE47\"\n\n{tip_section}"
    );
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, &body).expect("write config");
    let log = dir.path().join("run.mcap");
    let o = run_config(&cfg, &["--log", log.to_str().expect("utf-8")]);
    let (stdout, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{stdout}\n{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    for w in want {
        assert!(stderr.contains(w), "no {w} in {stderr}");
    }
    // Refused before any device is opened: no port is named.
    assert!(!stderr.contains("ttyGONE"), "{stderr}");
    assert_eq!(log.exists(), !at_load, "a log only once the file was accepted");
    stderr
}

#[test]
fn a_real_rig_without_a_tip_template_is_refused_naming_tip_template() {
    real_rig_refused("", &["tip.template", "[tip]"], false);
}

#[test]
fn a_tip_template_that_does_not_exist_is_refused_naming_tip_template() {
    real_rig_refused(
        "[tip]\ntemplate = \"no-such-tip.png\"\noffset = [8, 6]\n",
        &["tip.template", "no-such-tip.png"],
        true,
    );
}
