//! End-to-end tests of the logs of `microinject run`: a run killed with
//! `kill -9` is readable up to its last chunk (by `replay` and by the
//! Python `mcap` streaming reader) and `recover` makes it whole; chunks
//! close often enough that the kill loses at most about a second of log
//! time; `replay` re-runs a log with the settings it records; `replay` and
//! the MCAP replay camera stream an hour-long log in bounded memory; a
//! record that claims a 4 GiB string is refused under a memory cap.

mod capped;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use capped::capped;

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_microinject"))
}

fn checker() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_mcap.py")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn python(args: &[&std::ffi::OsStr]) -> Output {
    Command::new("python3")
        .arg(checker())
        .args(args)
        .output()
        .expect("python3 runs (CI installs it with the mcap package)")
}

/// `replay LOG`, which must exit 0; its stdout and stderr.
fn replay_ok(log: &Path) -> (String, String) {
    let r = Command::new(bin())
        .arg("replay")
        .arg(log)
        .output()
        .expect("replay");
    let (out, err) = text(&r);
    assert!(r.status.success(), "replay {}: {out}\n{err}", log.display());
    (out, err)
}

/// The sim time of a progress line `[   12.345 s] step ...`.
fn progress_s(line: &str) -> Option<f64> {
    let inner = line.strip_prefix('[')?.split(" s]").next()?;
    inner.trim().parse().ok()
}

#[test]
fn a_run_killed_with_kill_9_is_readable_to_its_last_chunk_and_recover_makes_it_whole() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("killed.mcap");
    let mut child = Command::new(bin())
        .args(["run", "--sim", "--seed", "5", "--embryos", "30", "--log"])
        .arg(&log)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let stderr = child.stderr.take().expect("stderr");
    let mut lines = BufReader::new(stderr).lines();
    let mut seen = Vec::new();
    // Let it get well into the job (several embryos), then kill it.
    while seen.iter().filter(|l: &&String| l.contains("] inject")).count() < 3 {
        match lines.next() {
            Some(Ok(l)) => seen.push(l),
            _ => panic!("the run ended before it was killed: {seen:?}"),
        }
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    seen.extend(lines.map_while(Result::ok));
    let last_progress = seen.iter().filter_map(|l| progress_s(l)).fold(0.0, f64::max);

    // The Python streaming reader reads up to the last whole chunk.
    let py = python(&[log.as_os_str(), "--stream".as_ref()]);
    assert!(py.status.success(), "{:?}", text(&py));
    let stream: serde_json::Value = serde_json::from_slice(&py.stdout).expect("json");
    assert_eq!(stream["complete"], false, "{stream}");
    let readable = stream["messages"].as_u64().expect("messages");
    assert!(readable > 100, "{stream}");

    // replay checks what is there, and exits 0.
    let (rout, rerr) = replay_ok(&log);
    assert!(
        rerr.contains("cut short") && rout.contains("up to the cut"),
        "{rout}\n{rerr}"
    );
    assert!(
        rout.contains(&format!("replay matches: {readable} messages")),
        "{rout}"
    );

    // recover keeps exactly those messages; the output has a summary.
    let whole = dir.path().join("whole.mcap");
    let r = Command::new(bin())
        .arg("recover")
        .arg(&log)
        .arg(&whole)
        .output()
        .expect("recover");
    let (out, err) = text(&r);
    assert!(r.status.success(), "{out}\n{err}");
    assert!(out.contains(&format!("recovered {readable} messages")), "{out}");
    let py = python(&[whole.as_os_str(), "--run-log".as_ref(), "--json".as_ref()]);
    assert!(py.status.success(), "the indexed reader: {:?}", text(&py));
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).expect("json");
    assert_eq!(summary["messages"], readable);

    // The kill lost at most about a second of log time.
    let log_reader = record::LogReader::open(&whole).expect("complete");
    let first = log_reader.messages().next().expect("one").expect("decodes");
    let epoch = first.t_ns();
    let last_ns = log_reader.summary().end_ns - epoch;
    let lost_s = last_progress - last_ns as f64 * 1e-9;
    eprintln!("kill -9 at sim time {last_progress:.3} s (last progress line): the log reads to {:.3} s, {lost_s:.3} s lost", last_ns as f64 * 1e-9);
    assert!(lost_s <= 1.0, "the kill lost {lost_s:.3} s of log time");
}

/// A sim rig file whose embryo size range makes the detector find other
/// ellipses than the defaults would.
const NARROW: &str = "[optics]\nembryo_diameter_um = [1192.0, 1400.0]\n";

#[test]
fn replay_uses_the_settings_the_log_records() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, NARROW).expect("write config");
    let log = dir.path().join("run.mcap");
    let o = Command::new(bin())
        .args(["run", "--seed", "4", "--embryos", "2", "--config"])
        .arg(&cfg)
        .arg("--log")
        .arg(&log)
        .output()
        .expect("runs");
    assert!(o.status.code().is_some(), "{:?}", text(&o));

    // The settings matter: the defaults give other detections on a logged frame.
    let reader = record::LogReader::open(&log).expect("reads");
    let mut frame = None;
    let mut differs = false;
    let mut config = None;
    for m in reader.messages() {
        match m.expect("message") {
            record::Message::Frame(f) => frame = Some(f),
            record::Message::Json(j) if j.topic == record::topics::RUN_CONFIG => config = Some(j.value),
            record::Message::Json(j) if j.topic == record::topics::VISION_DETECTIONS => {
                let f = frame.as_ref().expect("a frame first");
                let view =
                    vision::ImageView::packed(&f.data, f.width as usize, f.height as usize).expect("view");
                let mut d = vision::Detector::new();
                let default = d
                    .detect(&view, &vision::DetectConfig::default())
                    .expect("detects");
                let logged = j.value["embryos"].as_array().expect("list").len();
                let first_major = j.value["embryos"][0]["axes_px"][0].as_f64();
                differs |= default.len() != logged || default.first().map(|e| e.axes.0) != first_major;
            }
            _ => {}
        }
    }
    assert!(
        differs,
        "the narrow range did not change any detection; the test proves nothing"
    );
    let config = config.expect("the log records its configuration");
    assert_eq!(
        config["job"]["detect"]["diameter_um"],
        serde_json::json!([1192.0, 1400.0])
    );
    assert_eq!(config["rig"], "sim");
    assert!(config["config_file"]
        .as_str()
        .is_some_and(|p| p.ends_with("rig.toml")));

    let (rout, _) = replay_ok(&log);
    assert!(rout.contains("replay matches"), "{rout}");
}

/// Writes an hour of log time: a 320x240 frame a second, stored without
/// compression so the file is larger than the memory the readers may use,
/// with a detection set (none found, re-run by `replay`) every ten minutes.
fn long_log(path: &Path) -> u64 {
    let opts = record::Options {
        zstd: false,
        ..record::Options::default()
    };
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    let mut rec = record::Recorder::with_options(file, opts).expect("recorder");
    let epoch = 1_700_000_000_000_000_000;
    rec.set_epoch_ns(epoch);
    let config = record::json::RunConfig {
        version: "test".into(),
        command: "run".into(),
        rig: "real".into(),
        sim: None,
        config_file: None,
        epoch_ns: epoch,
        optics: serde_json::json!({}),
        job: serde_json::to_value(control::JobConfig::default()).expect("json"),
        tip_template: record::json::TipTemplateInfo {
            sha256: String::new(),
            width: 1,
            height: 1,
            offset_px: [0, 0],
            source: "none".into(),
        },
    };
    rec.publish(0, &config).expect("config");
    let (w, h) = (320u32, 240u32);
    let mut px = vec![0u8; (w * h) as usize];
    for s in 0..3600u64 {
        for (i, p) in px.iter_mut().enumerate() {
            *p = ((i as u64 * 7 + s * 13) % 251) as u8;
        }
        let t = s * 1_000_000_000;
        rec.frame_seq(record::topics::CAMERA_IMAGE, t, s, w, h, &px)
            .expect("frame");
        if s % 600 == 0 {
            let d = record::json::Detections {
                frame_seq: s,
                embryos: Vec::new(),
            };
            rec.publish(t + 1, &d).expect("detections");
        }
    }
    rec.finish().expect("finish");
    std::fs::metadata(path).expect("log").len()
}

#[test]
fn an_hour_long_log_replays_and_plays_as_a_camera_in_bounded_memory() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("hour.mcap");
    let bytes = long_log(&log);
    let cap_mb = 160;
    assert!(
        bytes > (cap_mb + 100) << 20,
        "the log ({bytes} bytes) must not fit the cap"
    );

    let (o, rss) = capped(&["replay", log.to_str().expect("utf-8")], cap_mb);
    let (out, err) = text(&o);
    eprintln!(
        "replay of a {} MiB, 3600-frame log: peak RSS {rss:.1} MiB",
        bytes >> 20
    );
    assert!(
        o.status.success(),
        "replay under a {cap_mb} MiB cap: {out}\n{err}"
    );
    assert!(
        err.contains("3600 frames, 6 detection sets re-run: identical"),
        "{err}"
    );
    assert!(rss < 64.0, "replay peaked at {rss:.1} MiB");

    // The MCAP replay camera (doctor grabs two frames through it).
    let rig = dir.path().join("rig.toml");
    std::fs::write(
        &rig,
        "[camera]\nkind = \"mcap\"\npath = \"hour.mcap\"\nwidth = 320\nheight = 240\n",
    )
    .expect("rig file");
    let (o, rss) = capped(
        &[
            "doctor",
            "--config",
            rig.to_str().expect("utf-8"),
            "--frames",
            "2",
        ],
        cap_mb,
    );
    let (out, err) = text(&o);
    eprintln!("doctor through the MCAP camera on the same log: peak RSS {rss:.1} MiB");
    assert!(out.contains("320x240"), "the camera played the log: {out}\n{err}");
    assert!(
        !err.contains("memory allocation") && !err.contains("panicked"),
        "{err}"
    );
    assert!(rss < 64.0, "the camera peaked at {rss:.1} MiB");
}

#[test]
fn a_record_claiming_a_4_gib_string_is_refused_under_a_memory_cap() {
    let corpus =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/fuzz/mcap/schema-name-claims-4gib.mcap");
    let (o, _) = capped(&["replay", corpus.to_str().expect("utf-8")], 512);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}\n{err}");
    assert!(err.contains("name claims 4294967295 bytes"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    let out_path = std::env::temp_dir().join(format!("recovered-4gib-{}.mcap", std::process::id()));
    let (o, _) = capped(
        &[
            "recover",
            corpus.to_str().expect("utf-8"),
            out_path.to_str().expect("utf-8"),
        ],
        512,
    );
    let (out, err) = text(&o);
    std::fs::remove_file(&out_path).ok();
    assert!(o.status.success(), "{out}\n{err}");
    assert!(
        out.contains("recovered 0 messages") && out.contains("name claims"),
        "{out}"
    );
}
