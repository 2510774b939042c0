//! End-to-end tests of `microinject run --sim` and `microinject replay`:
//! the table, the files in --out, byte-identical logs for the same seed,
//! replay passing on a log and failing on a tampered one, the log read back
//! by the independent Python checker (schemas, the configuration first,
//! frame numbers), the annotation colours, and bad input.

use std::path::Path;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_microinject"))
}

fn run(seed: u64, embryos: usize, log: &Path, out: Option<&Path>) -> std::process::Output {
    let mut c = bin();
    c.args([
        "run",
        "--sim",
        "--seed",
        &seed.to_string(),
        "--embryos",
        &embryos.to_string(),
        "--log",
    ])
    .arg(log);
    if let Some(o) = out {
        c.arg("--out").arg(o);
    }
    c.output().expect("runs")
}

#[test]
fn a_simulated_run_injects_every_embryo_and_writes_its_files() {
    let dir = tempfile::tempdir().expect("temp dir");
    for seed in [1u64, 11] {
        let log = dir.path().join(format!("run{seed}.mcap"));
        let out = dir.path().join(format!("out{seed}"));
        let o = run(seed, 3, &log, Some(&out));
        let stdout = String::from_utf8_lossy(&o.stdout);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "seed {seed}: {stdout}\n{stderr}");
        // Every embryo injected, but one the pipette cannot reach without
        // touching its neighbour, in the working plane or down its line.
        let rows: Vec<&str> = stdout
            .lines()
            .filter(|l| l.trim_end().ends_with("injected"))
            .collect();
        let blocked = stdout
            .lines()
            .filter(|l| l.contains("would touch the embryo at"))
            .count();
        assert_eq!(rows.len() + blocked, 3, "{stdout}");
        assert!(rows.len() >= 2, "{stdout}");
        assert!(
            stdout.contains(&format!("{} of 3 injected", rows.len())),
            "{stdout}"
        );
        // Progress lines per step on stderr.
        for step in [
            "autofocus",
            "tip-to-focus",
            "calibrate",
            "detect",
            "approach",
            "penetrate",
            "inject",
            "withdraw",
            "done",
        ] {
            assert!(stderr.contains(step), "no {step} in {stderr}");
        }
        let csv = std::fs::read_to_string(out.join("table.csv")).expect("csv");
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(csv.starts_with("embryo,field,autofocus,"), "{csv}");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).expect("json"))
                .expect("valid json");
        assert_eq!(json["injected"], rows.len());
        for r in json["rows"].as_array().expect("rows") {
            if r["outcome"] == "skipped" {
                continue;
            }
            assert_eq!(r["injected"], true);
            assert_eq!(r["tip_seen"], true, "{r}");
            assert_eq!(r["target"], "yolk", "{r}");
            let major = r["major_px"].as_f64().expect("major");
            assert!((560.0..=680.0).contains(&major), "{r}");
            // Where the servo started (beside the embryo) and the last tip seen (at the target).
            let xy = |k: &str| -> (f64, f64) {
                let a = r[k].as_array().unwrap_or_else(|| panic!("{k} in {r}"));
                (a[0].as_f64().expect("x"), a[1].as_f64().expect("y"))
            };
            let (t, start, tip) = (xy("target_px"), xy("tip_start_px"), xy("tip_px"));
            // Beside the embryo, unless its approach point was out of view
            // (placed by the map) or it went in down the pipette's line (no
            // approach point): then the first sighting is at the target.
            let unseen = format!("embryo {}: approach point out of view", r["embryo"]);
            let axial = format!("embryo {}: in the working plane", r["embryo"]);
            assert!(
                (t.0 - start.0).hypot(t.1 - start.1) > 100.0
                    || stderr.contains(&unseen)
                    || stderr.contains(&axial),
                "{r}"
            );
            assert!((t.0 - tip.0).hypot(t.1 - tip.1) <= 3.0, "{r}");
            assert_ne!(t, tip, "the tip seen, not the target: {r}");
        }
        for k in 1..=3 {
            let png = devices::imagefile::load_gray(&out.join(format!("embryo{k:02}.png"))).expect("png");
            assert_eq!((png.width, png.height), (1280, 1024));
        }
        let svg = std::fs::read_to_string(out.join("focus.svg")).expect("svg");
        assert!(svg.starts_with("<svg") && svg.contains("polyline"));
    }
}

#[test]
fn same_seed_gives_byte_identical_logs_and_replay_passes_then_fails_when_tampered() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    assert!(run(4, 2, &a, None).status.code().is_some());
    assert!(run(4, 2, &b, None).status.code().is_some());
    let (ba, bb) = (std::fs::read(&a).expect("a"), std::fs::read(&b).expect("b"));
    assert!(ba.len() > 1000);
    assert!(ba == bb, "two runs of seed 4 wrote different logs");

    let ok = bin().arg("replay").arg(&a).output().expect("runs");
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success(),
        "{text} {}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(text.contains("replay matches"), "{text}");

    // A log whose logged detections were altered (a centre moved by 5 px)
    // is a divergence, named, found by re-running the vision.
    let t = dir.path().join("tampered.mcap");
    {
        use record::json::{Detections, RunConfig};
        let reader = record::LogReader::open(&a).expect("reads");
        let mut rec = record::create_file(&t).expect("creates");
        let mut done = false;
        for m in reader.messages() {
            match m.expect("message") {
                record::Message::Frame(f) => rec
                    .frame_seq(&f.topic, f.t_ns, f.seq.into(), f.width, f.height, &f.data)
                    .expect("frame"),
                record::Message::Json(j) => {
                    if let Some(c) = j.parse::<RunConfig>() {
                        rec.publish(j.t_ns, &c.expect("config")).expect("config");
                    } else if let Some(d) = j.parse::<Detections>() {
                        let mut d = d.expect("detections");
                        if let (Some(e), false) = (d.embryos.first_mut(), done) {
                            e.center_px[0] += 5.0;
                            done = true;
                        }
                        rec.publish(j.t_ns, &d).expect("detections");
                    } else {
                        rec.json(&j.topic, j.t_ns, &j.value).expect("json")
                    }
                }
                _ => {}
            }
        }
        rec.finish().expect("closes");
        assert!(done, "the log has detections");
    }
    let bad = bin().arg("replay").arg(&t).output().expect("runs");
    assert!(!bad.status.success());
    let said = String::from_utf8_lossy(&bad.stdout);
    assert!(
        said.contains("divergence") && said.contains("detections"),
        "{said}"
    );

    // A flipped byte in the middle of the file is caught too.
    let mut flipped = ba.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x5a;
    let f = dir.path().join("flipped.mcap");
    std::fs::write(&f, &flipped).expect("write");
    let bad = bin().arg("replay").arg(&f).output().expect("runs");
    assert!(!bad.status.success());
    assert!(!String::from_utf8_lossy(&bad.stderr).contains("panicked"));
}

#[test]
fn the_log_reads_back_with_the_independent_python_checker() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("run.mcap");
    let o = run(2, 2, &log, None);
    assert!(o.status.code().is_some());
    // Expected counts from the log's own story: one frame per grab and one
    // wire message per MP-285 exchange, counted by a second reader (ours).
    let reader = record::LogReader::open(&log).expect("reads");
    let mut frames = 0u64;
    let mut wire = 0u64;
    for m in reader.messages() {
        match m.expect("message") {
            record::Message::Frame(_) => frames += 1,
            record::Message::Json(j) if j.topic == record::topics::MP285_WIRE => wire += 1,
            _ => {}
        }
    }
    assert!(frames > 20 && wire > 20, "{frames} frames, {wire} wire");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_mcap.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&log)
        .arg("--count")
        .arg(format!("/camera/image={frames}"))
        .arg("--count")
        .arg(format!("/mp285/wire={wire}"))
        .arg("--schema")
        .arg("/camera/image=foxglove.RawImage")
        .arg("--schema")
        .arg("/log=foxglove.Log")
        .arg("--schema")
        .arg("/vision/detections=microinject.Detections")
        .arg("--schema")
        .arg("/run/config=microinject.RunConfig")
        .arg("--run-log")
        .output()
        .expect("python3 runs (CI installs it with the mcap package)");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn bad_input_is_one_clear_line_and_the_log_is_closed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let o = bin().args(["run", "--embryos", "201"]).output().expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--embryos"));
    let o = bin().args(["run", "--target", "heart"]).output().expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("yolk, cell, center"));
    let o = bin()
        .args(["run", "--log", "/nonexistent-dir/x.mcap"])
        .output()
        .expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("x.mcap"));
    let missing = dir.path().join("missing.mcap");
    let o = bin().arg("replay").arg(&missing).output().expect("runs");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.mcap"));
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").expect("write");
    let o = bin().arg("replay").arg(&junk).output().expect("runs");
    assert!(!o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}

#[test]
fn the_log_draws_with_the_readme_palette_and_numbers_embryos_from_one() {
    use record::{palette, PointsKind};
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("run.mcap");
    assert!(run(4, 2, &log, None).status.success());
    let reader = record::LogReader::open(&log).expect("reads");
    let (mut ellipses, mut rects, mut dots) = (0, 0, 0);
    let mut injected = Vec::new();
    for m in reader.messages() {
        match m.expect("message") {
            record::Message::Annotations(a) => {
                for p in &a.annotations.points {
                    match (p.kind, p.points.len()) {
                        (PointsKind::LineLoop, 4) => {
                            rects += 1;
                            assert_eq!(p.outline, palette::TEMPLATE);
                        }
                        (PointsKind::LineLoop, _) => {
                            ellipses += 1;
                            assert!(p.outline == palette::EMBRYO || p.outline == palette::DEAD_EMBRYO);
                        }
                        (PointsKind::Points, 1) => {
                            dots += 1;
                            assert!(p.outline == palette::TARGET || p.outline == palette::TIP);
                        }
                        other => panic!("unexpected shape {other:?}"),
                    }
                }
            }
            record::Message::Json(j) if j.topic == record::topics::INJECTOR => {
                injected.push(j.value["embryo"].as_u64().expect("embryo"));
            }
            _ => {}
        }
    }
    assert!(ellipses > 0 && rects > 0 && dots > 0, "{ellipses} {rects} {dots}");
    assert_eq!(
        injected,
        vec![1, 2],
        "embryos are numbered from 1 on /injector too"
    );
}

#[test]
fn an_empty_dish_fails_saying_no_embryos_were_found_and_where_it_looked() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let o = bin()
        .args(["run", "--embryos", "0", "--out"])
        .arg(&out)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no embryos found: searched 1 field of view (field 0 at (0, 0) um"),
        "{stderr}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).expect("json"))
            .expect("valid json");
    assert_eq!(json["no_embryos_found"], true, "{json}");
    assert_eq!(json["searched"].as_array().map(Vec::len), Some(1), "{json}");
}

#[test]
fn the_chosen_target_is_in_every_row_the_injector_event_and_the_truth() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (log, out) = (dir.path().join("run.mcap"), dir.path().join("out"));
    let o = bin()
        .args([
            "run",
            "--seed",
            "3",
            "--embryos",
            "1",
            "--target",
            "center",
            "--log",
        ])
        .arg(&log)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(o.status.code().is_some());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).expect("json"))
            .expect("valid json");
    for r in json["rows"].as_array().expect("rows") {
        assert_eq!(r["target"], "center", "{r}");
    }
    let reader = record::LogReader::open(&log).expect("reads");
    let (mut injector, mut truth, mut wire) = (Vec::new(), Vec::new(), Vec::new());
    for m in reader.messages() {
        match m.expect("message") {
            record::Message::Json(j) if j.topic == record::topics::INJECTOR => injector.push(j.value),
            record::Message::Json(j) if j.topic == record::topics::SIM_TRUTH => truth.push(j.value),
            record::Message::Json(j) if j.topic == "/injector/wire" => wire.push(j.value),
            _ => {}
        }
    }
    assert!(!injector.is_empty());
    for i in &injector {
        assert_eq!(i["target"], "center", "{i}");
        assert_eq!(i["ok"], true, "{i}");
        assert_eq!(i["tip_seen"], true, "{i}");
    }
    // The ground truth has its own topic, scored against the chosen target...
    assert_eq!(truth.len(), 1);
    assert_eq!(truth[0]["aim"], "center", "{}", truth[0]);
    assert_eq!(truth[0]["shots"], injector.len(), "{}", truth[0]);
    // ...and the injector's own record says nothing the device did not say.
    assert!(!wire.is_empty());
    for w in &wire {
        let note = w.to_string();
        assert!(!note.contains("Yolk") && !note.contains("tip in"), "{note}");
    }
}

#[test]
fn sigint_during_a_run_withdraws_closes_the_log_writes_the_table_and_exits_130() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let dir = tempfile::tempdir().expect("temp dir");
    let (log, out) = (dir.path().join("run.mcap"), dir.path().join("out"));
    let mut child = bin()
        .args(["run", "--seed", "1", "--embryos", "3", "--log"])
        .arg(&log)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let stderr = child.stderr.take().expect("stderr");
    let mut lines = BufReader::new(stderr).lines();
    let mut seen = Vec::new();
    // Once the first embryo is being approached, press Ctrl-C.
    for line in lines.by_ref() {
        let line = line.expect("utf-8");
        let go = line.contains("approach embryo 1");
        seen.push(line);
        if go {
            break;
        }
    }
    let pid = child.id().to_string();
    let killed = Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .expect("kill runs");
    assert!(killed.success());
    seen.extend(lines.map_while(Result::ok));
    let status = child.wait().expect("exits");
    let said = seen.join("\n");
    assert_eq!(status.code(), Some(130), "{said}");
    assert!(said.contains("SIGINT: stopped the run"), "{said}");
    // The log is whole (its summary readable), and ends in the safe stop.
    let reader = record::LogReader::open(&log).expect("a complete log");
    let mut states = Vec::new();
    for m in reader.messages() {
        if let record::Message::Json(j) = m.expect("message") {
            if j.topic == record::topics::EVENTS && j.value["kind"] == "state" {
                states.push(j.value["state"].as_str().unwrap_or("").to_string());
            }
        }
    }
    assert_eq!(states.last().map(String::as_str), Some("safe-stop"), "{states:?}");
    assert!(!states.iter().any(|s| s == "done"), "{states:?}");
    // The table so far is written.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).expect("json"))
            .expect("valid json");
    assert_eq!(json["safe_stopped"], true, "{json}");
}
