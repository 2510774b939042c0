//! End-to-end tests of `microinject focus` and `microinject tip` on files
//! written to a temporary directory.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use vision::ImageView;

const BIN: &str = env!("CARGO_BIN_EXE_microinject");

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("the binary runs")
}

fn stdout_lines(out: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect()
}

fn save(path: &Path, data: &[u8], w: usize, h: usize) {
    let view = ImageView::packed(data, w, h).expect("fits");
    devices::imagefile::save_gray_png(path, &view).expect("write png");
}

/// A seeded textured test picture.
fn texture(w: usize, h: usize, seed: u32) -> Vec<u8> {
    let mut s = seed | 1;
    (0..w * h)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 24) as u8
        })
        .collect()
}

fn naive_brenner(data: &[u8], w: usize, rect: (usize, usize, usize, usize)) -> u64 {
    let (x0, y0, rw, rh) = rect;
    let mut s = 0u64;
    for y in y0..y0 + rh {
        for x in x0..x0 + rw - 2 {
            let d = data[y * w + x + 2] as i64 - data[y * w + x] as i64;
            s += (d * d) as u64;
        }
    }
    s
}

#[test]
fn focus_prints_exact_brenner_per_file_and_roi() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (w, h) = (64, 40);
    let data = texture(w, h, 7);
    let a = dir.path().join("a.png");
    save(&a, &data, w, h);
    let a_s = a.to_str().expect("utf-8 path");
    let out = run(&["focus", a_s, a_s, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = stdout_lines(&out);
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["file"], a_s);
    assert_eq!(lines[0]["metric"], "brenner");
    assert_eq!(
        lines[0]["score"].as_u64(),
        Some(naive_brenner(&data, w, (0, 0, w, h)))
    );
    assert!(lines[0]["elapsed_us"].as_f64().is_some_and(|t| t >= 0.0));

    let out = run(&["focus", a_s, "--json", "--roi", "5,6,20,10"]);
    assert!(out.status.success());
    assert_eq!(
        stdout_lines(&out)[0]["score"].as_u64(),
        Some(naive_brenner(&data, w, (5, 6, 20, 10)))
    );

    for metric in ["tenengrad", "normvar", "laplacian"] {
        let out = run(&["focus", a_s, "--json", "--metric", metric]);
        assert!(out.status.success(), "{metric}");
        let line = &stdout_lines(&out)[0];
        assert_eq!(line["metric"], metric);
        assert!(
            line["score"].as_f64().is_some_and(|s| s > 0.0),
            "{metric}: {line}"
        );
    }
}

#[test]
fn focus_reports_bad_files_and_keeps_going() {
    let dir = tempfile::tempdir().expect("temp dir");
    let good = dir.path().join("good.png");
    save(&good, &texture(32, 32, 3), 32, 32);
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"\x89PNG\r\n\x1a\n not really").expect("write");
    let missing = dir.path().join("missing.png");
    let paths: Vec<&str> = [&missing, &junk, &good]
        .iter()
        .map(|p| p.to_str().expect("utf-8"))
        .collect();
    let out = run(&["focus", paths[0], paths[1], paths[2], "--json"]);
    assert!(!out.status.success());
    let lines = stdout_lines(&out);
    assert_eq!(lines.len(), 1, "the good file is still scored");
    assert_eq!(lines[0]["file"], paths[2]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 2, "one line per bad file: {err}");
    assert!(err.contains("missing.png") && err.contains("junk.png"), "{err}");

    // A region outside the image is that file's error, named.
    let out = run(&["focus", paths[2], "--roi", "20,20,20,20"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("good.png") && err.contains("does not fit"), "{err}");
    // A malformed region or metric is a usage error.
    assert!(!run(&["focus", paths[2], "--roi", "1,2,3"]).status.success());
    assert!(!run(&["focus", paths[2], "--metric", "sharpness"])
        .status
        .success());
    assert!(!run(&["focus", paths[2], "--roi", "0,0,0,5"]).status.success());
}

/// A synthetic 640x480 frame with a pipette whose tip is at `tip`.
fn pipette_frame(tip: Option<(f64, f64)>, seed: u64) -> Vec<u8> {
    let mut scene = synth::Scene {
        width: 640,
        height: 480,
        seed,
        ..synth::Scene::default()
    };
    scene.pipette = tip.map(|t| synth::Pipette {
        angle_deg: -3.0,
        ..synth::Pipette::typical(t, scene.um_per_px)
    });
    let mut out = Vec::new();
    synth::render(&scene, 0.0, &mut out);
    out
}

/// Writes the template (cut around a tip at (400, 200)) and returns its path; offset (16, 20).
fn write_template(dir: &Path) -> PathBuf {
    let frame = pipette_frame(Some((400.0, 200.0)), 1);
    let (x0, y0, tw, th) = (400 - 16, 200 - 20, 80, 40);
    let mut templ = Vec::new();
    for y in y0..y0 + th {
        templ.extend_from_slice(&frame[y * 640 + x0..y * 640 + x0 + tw]);
    }
    let path = dir.join("template.png");
    save(&path, &templ, tw, th);
    path
}

#[test]
fn tip_finds_the_tip_and_says_null_when_absent() {
    let dir = tempfile::tempdir().expect("temp dir");
    let templ = write_template(dir.path());
    let tips = [(250.3, 320.6), (150.0, 100.0)];
    let mut files = Vec::new();
    for (i, &t) in tips.iter().enumerate() {
        let p = dir.path().join(format!("tip{i}.png"));
        save(&p, &pipette_frame(Some(t), 10 + i as u64), 640, 480);
        files.push(p);
    }
    let empty = dir.path().join("empty.png");
    save(&empty, &pipette_frame(None, 20), 640, 480);
    files.push(empty);
    let ann = dir.path().join("ann");
    let mut args: Vec<String> = vec!["tip".into()];
    args.extend(files.iter().map(|p| p.display().to_string()));
    args.extend(
        [
            "--template",
            &templ.display().to_string(),
            "--tip-offset",
            "16,20",
            "--json",
            "--annotate",
        ]
        .map(String::from),
    );
    args.push(ann.display().to_string());
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run(&argv);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = stdout_lines(&out);
    assert_eq!(lines.len(), 3);
    for (line, t) in lines.iter().zip(tips) {
        let tip = line["tip"].as_array().expect("a tip");
        let (x, y) = (tip[0].as_f64().expect("x"), tip[1].as_f64().expect("y"));
        assert!((x - t.0).hypot(y - t.1) < 1.0, "{line} vs {t:?}");
        assert!(line["score"].as_f64().is_some_and(|s| s > 0.8), "{line}");
        assert!(line["elapsed_ms"].as_f64().is_some());
    }
    assert!(lines[2]["tip"].is_null(), "{}", lines[2]);
    // The annotated picture has the red rectangle and the green dot.
    let pic = image::open(ann.join("tip1.png"))
        .expect("annotation written")
        .into_rgb8();
    let (tx, ty) = (150u32, 100u32);
    assert_eq!(pic.get_pixel(tx, ty).0, [0, 220, 0], "green dot on the tip");
    assert_eq!(pic.get_pixel(tx - 16, ty).0, [230, 0, 0], "red template edge");

    // --min-score above the best score turns the tip into null.
    let out = run(&[
        "tip",
        &files[1].display().to_string(),
        "--template",
        &templ.display().to_string(),
        "--tip-offset",
        "16,20",
        "--json",
        "--min-score",
        "0.9999",
    ]);
    assert!(out.status.success());
    assert!(stdout_lines(&out)[0]["tip"].is_null());
}

#[test]
fn tip_reports_bad_input_clearly() {
    let dir = tempfile::tempdir().expect("temp dir");
    let templ = write_template(dir.path());
    let t = templ.display().to_string();
    let small = dir.path().join("small.png");
    save(&small, &texture(40, 30, 5), 40, 30);
    let good = dir.path().join("good.png");
    save(&good, &pipette_frame(Some((300.0, 240.0)), 3), 640, 480);
    let missing = dir.path().join("missing.png");
    let (s, g, m) = (
        small.display().to_string(),
        good.display().to_string(),
        missing.display().to_string(),
    );
    let out = run(&[
        "tip",
        &s,
        &m,
        &g,
        "--template",
        &t,
        "--tip-offset",
        "16,20",
        "--json",
    ]);
    assert!(!out.status.success());
    let lines = stdout_lines(&out);
    assert_eq!(lines.len(), 1, "the good file is still searched");
    assert_eq!(lines[0]["file"], g.as_str());
    let err = String::from_utf8_lossy(&out.stderr);
    let err_lines: Vec<&str> = err.lines().collect();
    assert_eq!(err_lines.len(), 2, "{err}");
    assert!(
        err_lines[0].contains("small.png") && err_lines[0].contains("smaller than the template"),
        "{err}"
    );
    assert!(err_lines[1].contains("missing.png"), "{err}");

    // An offset outside the template, or a template that is not an image: one line, non-zero.
    let out = run(&["tip", &g, "--template", &t, "--tip-offset", "80,5"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("template.png") && err.contains("outside"), "{err}");
    assert_eq!(err.lines().count(), 1);
    let out = run(&["tip", &g, "--template", &m, "--tip-offset", "1,1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.png"));
    assert!(!run(&["tip", &g, "--template", &t, "--tip-offset", "1"])
        .status
        .success());
}

#[test]
fn tip_says_ambiguous_rather_than_pick_one_of_two_tips() {
    let dir = tempfile::tempdir().expect("temp dir");
    let templ = write_template(dir.path());
    // Two identical pipettes: the darker of two renderings, pixel by pixel.
    let a = pipette_frame(Some((200.0, 150.0)), 31);
    let b = pipette_frame(Some((420.0, 360.0)), 31);
    let both: Vec<u8> = a.iter().zip(&b).map(|(&p, &q)| p.min(q)).collect();
    let two = dir.path().join("two.png");
    save(&two, &both, 640, 480);
    let one = dir.path().join("one.png");
    save(&one, &a, 640, 480);
    let t = templ.display().to_string();
    let out = run(&[
        "tip",
        &two.display().to_string(),
        &one.display().to_string(),
        "--template",
        &t,
        "--tip-offset",
        "16,20",
        "--json",
        "--repeat",
        "3",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = stdout_lines(&out);
    assert_eq!(lines[0]["ambiguous"], true, "{}", lines[0]);
    assert!(lines[0]["tip"].is_null(), "no tip picked: {}", lines[0]);
    let rival = lines[0]["rival"]["tip"].as_array().expect("the other candidate");
    let r = (rival[0].as_f64().unwrap_or(0.0), rival[1].as_f64().unwrap_or(0.0));
    let near = |p: (f64, f64), q: (f64, f64)| (p.0 - q.0).hypot(p.1 - q.1) < 2.0;
    assert!(near(r, (200.0, 150.0)) || near(r, (420.0, 360.0)), "{r:?}");
    assert!(lines[0]["peak"].as_array().is_some_and(|p| p.len() == 2));
    assert_eq!(lines[1]["ambiguous"], false, "{}", lines[1]);
    assert!(
        lines[1]["rival"].is_null() && lines[1]["tip"].is_array(),
        "{}",
        lines[1]
    );
    // The text form says so too.
    let out = run(&[
        "tip",
        &two.display().to_string(),
        "--template",
        &t,
        "--tip-offset",
        "16,20",
    ]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("ambiguous"));
    assert!(!run(&[
        "tip",
        &t,
        "--template",
        &t,
        "--tip-offset",
        "1,1",
        "--repeat",
        "0"
    ])
    .status
    .success());
}

#[test]
fn focus_all_metrics_repeat_and_the_figure_4_chart_from_a_stack() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A stack: the same texture blurred more and more, planes at z = -20, -10, 0, 10, 20.
    let (w, h) = (48, 32);
    let base = texture(w, h, 11);
    let mut csv = String::from("file,z_um\n");
    for (k, z) in [-20i32, -10, 0, 10, 20].iter().enumerate() {
        let passes = z.unsigned_abs() / 10;
        let mut img = base.clone();
        for _ in 0..passes {
            img = (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let at = |xx: usize, yy: usize| img[yy.min(h - 1) * w + xx.min(w - 1)] as u32;
                    ((at(x, y) + at(x + 1, y) + at(x, y + 1) + at(x + 1, y + 1) + 2) / 4) as u8
                })
                .collect();
        }
        let name = format!("p{k}.png");
        save(&dir.path().join(&name), &img, w, h);
        csv.push_str(&format!("{name},{z}\n"));
    }
    std::fs::write(dir.path().join("stack.csv"), csv).expect("csv");
    let svg = dir.path().join("fig4.svg");
    let out = run(&[
        "focus",
        "--stack",
        &dir.path().display().to_string(),
        "--metric",
        "all",
        "--json",
        "--repeat",
        "5",
        "--svg",
        &svg.display().to_string(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = stdout_lines(&out);
    assert_eq!(lines.len(), 5);
    let zs: Vec<f64> = lines.iter().map(|l| l["z_um"].as_f64().expect("z")).collect();
    assert_eq!(zs, vec![-20.0, -10.0, 0.0, 10.0, 20.0]);
    for metric in ["brenner", "tenengrad", "normvar"] {
        let scores: Vec<f64> = lines
            .iter()
            .map(|l| l["scores"][metric]["score"].as_f64().expect("score"))
            .collect();
        assert!(
            scores[2] > scores[1] && scores[2] > scores[3],
            "{metric}: {scores:?}"
        );
        assert!(lines
            .iter()
            .all(|l| l["scores"][metric]["elapsed_us"].as_f64().is_some()));
    }
    // Brenner stays exact.
    assert_eq!(
        lines[2]["scores"]["brenner"]["score"].as_u64(),
        Some(naive_brenner(&base, w, (0, 0, w, h)))
    );
    let chart = std::fs::read_to_string(&svg).expect("chart written");
    assert_eq!(chart.matches("<polyline").count(), 3);
    assert!(chart.contains(">tenengrad</text>") && chart.contains("z (um)"));
    // A single metric on files keeps its fields; images and --stack together are refused.
    let p0 = dir.path().join("p0.png").display().to_string();
    let out = run(&["focus", &p0, "--json", "--repeat", "3"]);
    let l = &stdout_lines(&out)[0];
    assert_eq!(l["metric"], "brenner");
    assert!(
        l["elapsed_us"].as_f64().is_some() && l.get("z_um").is_none(),
        "{l}"
    );
    assert!(
        !run(&["focus", &p0, "--stack", &dir.path().display().to_string()])
            .status
            .success()
    );
    assert!(!run(&["focus"]).status.success());
    assert!(!run(&["focus", &p0, "--repeat", "0"]).status.success());
}
