//! End-to-end tests of `microinject detect` and `microinject threshold` on
//! the bundled synthetic frames in `testdata/embryos/`.
//!
//! The frames and their ground truth (`truth.json`) come from the `synth`
//! renderer; `MICROINJECT_REGEN_EMBRYOS=1 cargo test --test cli_detect`
//! rewrites them from the scenes below.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use synth::{render, EmbryoSpec, GlassEdge, Illumination, Scene, Shadow};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_microinject"))
}

fn data() -> PathBuf {
    static REGEN: std::sync::Once = std::sync::Once::new();
    REGEN.call_once(regenerate_if_asked);
    dir()
}

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/embryos")
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

/// The bundled scenes: small frames at 4 um/px with low noise, so the PNGs stay small.
fn scenes() -> Vec<(&'static str, Scene)> {
    let um = 4.0;
    let base = |w: usize, h: usize, seed: u64| Scene {
        width: w,
        height: h,
        um_per_px: um,
        noise_sigma: 1.5,
        seed,
        illumination: Illumination {
            gradient_ratio: 2.0,
            gradient_angle_deg: 200.0,
            vignetting: 0.15,
            level: 185.0,
        },
        ..Scene::default()
    };
    let embryo = |c: (f64, f64), seed: u64| {
        let mut e = EmbryoSpec::typical(c, um);
        e.texture_seed = seed;
        e.angle_deg = (seed * 37 % 180) as f64;
        e.aspect = 0.96;
        e
    };
    // Three embryos, two of them touching, a glass edge in one corner.
    let mut three = base(720, 640, 3);
    three.embryos = vec![
        embryo((180.0, 175.0), 1),
        embryo((475.0, 190.0), 2),
        embryo((360.0, 470.0), 3),
    ];
    three.glass_edge = Some(GlassEdge {
        point_px: (700.0, 560.0),
        angle_deg: 120.0,
        step: 0.8,
        line_darkness: 0.4,
    });
    // One live and one dead embryo, with a shadow.
    let mut dead = base(720, 400, 5);
    dead.embryos = vec![embryo((190.0, 200.0), 4), embryo((530.0, 205.0), 5)];
    dead.embryos[1].dead = true;
    dead.shadows = vec![Shadow {
        center_px: (380.0, 330.0),
        radius_px: 60.0,
        depth: 0.3,
    }];
    // Nothing but clutter.
    let mut none = base(400, 320, 7);
    none.shadows = vec![Shadow {
        center_px: (150.0, 150.0),
        radius_px: 50.0,
        depth: 0.3,
    }];
    none.glass_edge = Some(GlassEdge {
        point_px: (200.0, 160.0),
        angle_deg: 60.0,
        step: 0.75,
        line_darkness: 0.5,
    });
    vec![("three", three), ("dead", dead), ("none", none)]
}

/// Rewrites the bundled frames and truth when asked; a no-op otherwise.
fn regenerate_if_asked() {
    if std::env::var_os("MICROINJECT_REGEN_EMBRYOS").is_none() {
        return;
    }
    std::fs::create_dir_all(dir()).expect("testdata/embryos");
    let mut truth = serde_json::Map::new();
    for (name, scene) in scenes() {
        let mut px = Vec::new();
        render(&scene, 0.0, &mut px);
        let path = dir().join(format!("{name}.png"));
        image::save_buffer(
            &path,
            &px,
            scene.width as u32,
            scene.height as u32,
            image::ExtendedColorType::L8,
        )
        .expect("write png");
        let list: Vec<Value> = scene
            .embryos
            .iter()
            .map(|e| {
                serde_json::json!({"center": [e.center_px.0, e.center_px.1],
                    "axes": [e.chorion_diameter_px, e.chorion_diameter_px * e.aspect], "dead": e.dead})
            })
            .collect();
        truth.insert(format!("{name}.png"), Value::Array(list));
    }
    let text = serde_json::to_string_pretty(&Value::Object(truth)).expect("json");
    std::fs::write(dir().join("truth.json"), text + "\n").expect("write truth");
}

fn truth(name: &str) -> Vec<Value> {
    let text = std::fs::read_to_string(data().join("truth.json")).expect("truth.json");
    let v: Value = serde_json::from_str(&text).expect("truth parses");
    v[name].as_array().cloned().expect("entry")
}

fn run(cmd: &mut Command) -> (Output, String, String) {
    let out = cmd.output().expect("binary runs");
    let so = String::from_utf8_lossy(&out.stdout).into_owned();
    let se = String::from_utf8_lossy(&out.stderr).into_owned();
    (out, so, se)
}

fn xy(v: &Value) -> (f64, f64) {
    (v[0].as_f64().expect("x"), v[1].as_f64().expect("y"))
}

/// Every truth embryo is matched by exactly one detection within 5 px, with axes within 4 %.
fn assert_matches(found: &[Value], want: &[Value]) {
    assert_eq!(found.len(), want.len(), "found {found:?}\nwant {want:?}");
    for t in want {
        let (tx, ty) = xy(&t["center"]);
        let e = found
            .iter()
            .find(|e| {
                let (x, y) = xy(&e["center"]);
                (x - tx).hypot(y - ty) < 5.0
            })
            .unwrap_or_else(|| panic!("nothing near ({tx}, {ty}) in {found:?}"));
        let (ta, tb) = xy(&t["axes"]);
        let (a, b) = xy(&e["axes"]);
        assert!(
            (a - ta).abs() < 0.04 * ta && (b - tb).abs() < 0.04 * ta,
            "axes {a},{b} vs {ta},{tb}"
        );
        assert_eq!(e["dead"], t["dead"], "{e} vs {t}");
    }
}

#[test]
fn detect_json_finds_the_three_embryos() {
    let file = data().join("three.png");
    let (out, so, se) = run(bin().args(["detect", "--json", "--um-per-px", "4"]).arg(&file));
    assert!(out.status.success(), "stderr: {se}");
    let lines: Vec<&str> = so.lines().collect();
    assert_eq!(lines.len(), 1, "{so}");
    assert!(lines[0].starts_with("{\"file\": "), "{}", lines[0]);
    let v: Value = serde_json::from_str(lines[0]).expect("one JSON object");
    assert_eq!(v["file"], file.display().to_string());
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(720), Some(640))
    );
    assert!(v["elapsed_ms"].as_f64().is_some_and(|t| t >= 0.0));
    let found = v["embryos"].as_array().expect("list");
    for e in found {
        for key in [
            "center",
            "axes",
            "angle_deg",
            "block",
            "param1",
            "confidence",
            "dead",
        ] {
            assert!(e.get(key).is_some(), "{key} missing in {e}");
        }
        assert!(e["block"].as_u64().is_some_and(|b| b % 2 == 1 && b >= 3));
        assert!(e["confidence"].as_f64().is_some_and(|c| (0.0..=1.0).contains(&c)));
    }
    assert_matches(found, &truth("three.png"));
}

#[test]
fn detect_flags_the_dead_embryo_and_finds_nothing_in_clutter() {
    let (out, so, se) = run(bin()
        .args(["detect", "--json", "--um-per-px", "4"])
        .arg(data().join("dead.png"))
        .arg(data().join("none.png")));
    assert!(out.status.success(), "stderr: {se}");
    let lines: Vec<Value> = so
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect();
    assert_eq!(lines.len(), 2);
    assert_matches(lines[0]["embryos"].as_array().expect("list"), &truth("dead.png"));
    assert_eq!(
        lines[1]["embryos"].as_array().map(Vec::len),
        Some(0),
        "{}",
        lines[1]
    );
}

#[test]
fn detect_table_and_annotation() {
    let dir = tmp();
    let ann = dir.path().join("ann");
    let (out, so, se) = run(bin()
        .args(["detect", "--um-per-px", "4", "--annotate"])
        .arg(&ann)
        .arg(data().join("three.png")));
    assert!(out.status.success(), "stderr: {se}");
    assert!(so.contains("3 embryos"), "{so}");
    assert!(so.contains("centre x"), "{so}");
    let img = image::open(ann.join("three.png"))
        .expect("annotation written")
        .into_rgb8();
    assert_eq!(img.dimensions(), (720, 640));
    let t = truth("three.png");
    let (cx, cy) = xy(&t[0]["center"]);
    assert_eq!(
        img.get_pixel(cx.round() as u32, cy.round() as u32).0,
        [230, 0, 0],
        "red centre"
    );
    // Green on the membrane: somewhere on the row through the centre, left of it.
    let (a, _) = xy(&t[0]["axes"]);
    let green = (0..20).any(|d| {
        let x = (cx - a / 2.0).round() as i64 - 10 + d;
        x >= 0 && img.get_pixel(x as u32, cy.round() as u32).0 == [0, 220, 0]
    });
    assert!(green, "green ellipse on the membrane");
}

#[test]
fn bad_files_are_reported_and_the_rest_processed() {
    let dir = tmp();
    let truncated = dir.path().join("truncated.png");
    let bytes = std::fs::read(data().join("none.png")).expect("read");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).expect("write");
    let garbage = dir.path().join("garbage.jpg");
    std::fs::write(&garbage, b"not an image at all").expect("write");
    let missing = dir.path().join("missing.png");
    let (out, so, se) = run(bin()
        .args(["detect", "--json", "--um-per-px", "4"])
        .arg(&missing)
        .arg(&truncated)
        .arg(data().join("none.png"))
        .arg(&garbage));
    assert!(!out.status.success());
    assert_eq!(so.lines().count(), 1, "the good file is still processed: {so}");
    let errs: Vec<&str> = se.lines().collect();
    assert_eq!(errs.len(), 3, "{se}");
    assert!(errs[0].contains("missing.png"), "{se}");
    assert!(errs[1].contains("truncated.png"), "{se}");
    assert!(errs[2].contains("garbage.jpg"), "{se}");
    assert!(!se.contains("panicked"), "{se}");
}

#[test]
fn detect_rejects_bad_options() {
    let f = data().join("none.png");
    for args in [
        ["--diameter-um", "1400,1000"],
        ["--diameter-um", "abc"],
        ["--um-per-px", "0"],
    ] {
        let (out, _, se) = run(bin().arg("detect").args(args).arg(&f));
        assert!(!out.status.success(), "{args:?}");
        assert_eq!(se.lines().count(), 1, "{args:?}: {se}");
        assert!(!se.contains("panicked"), "{se}");
    }
}

#[test]
fn threshold_writes_the_binary_image() {
    let dir = tmp();
    let out_png = dir.path().join("bin.png");
    let src = data().join("dead.png");
    let (out, _, se) = run(bin()
        .args(["threshold", "--block", "15", "--param1", "2.5", "-o"])
        .arg(&out_png)
        .arg(&src));
    assert!(out.status.success(), "{se}");
    let got = image::open(&out_png).expect("written").into_luma8();
    let gray = image::open(&src).expect("source").into_luma8();
    let (w, h) = gray.dimensions();
    let view = vision::ImageView::packed(gray.as_raw(), w as usize, h as usize).expect("fits");
    let want = vision::adaptive_threshold(&view, 15, 2.5).expect("valid");
    assert_eq!(got.as_raw(), &want);
    assert!(got.as_raw().iter().all(|&v| v == 0 || v == 255));
    // Negative param1 is accepted as a value.
    let (out, _, se) = run(bin()
        .args(["threshold", "--block", "7", "--param1", "-3", "-o"])
        .arg(&out_png)
        .arg(&src));
    assert!(out.status.success(), "{se}");
}

#[test]
fn threshold_bad_input_is_one_line_naming_the_file() {
    let dir = tmp();
    let out_png = dir.path().join("bin.png");
    let src = data().join("none.png");
    for block in ["4", "1"] {
        let (out, _, se) = run(bin()
            .args(["threshold", "--block", block, "--param1", "5", "-o"])
            .arg(&out_png)
            .arg(&src));
        assert!(!out.status.success());
        assert_eq!(se.lines().count(), 1, "{se}");
        assert!(se.contains("none.png") && se.contains("block"), "{se}");
    }
    let missing = dir.path().join("nope.png");
    let (out, _, se) = run(bin()
        .args(["threshold", "--block", "5", "--param1", "5", "-o"])
        .arg(&out_png)
        .arg(&missing));
    assert!(!out.status.success());
    assert!(se.contains("nope.png"), "{se}");
}

#[test]
fn threshold_json_times_the_kernel_and_refuses_lossy_outputs() {
    let dir = tmp();
    let src = data().join("three.png");
    let (out, so, se) = run(bin()
        .args([
            "threshold",
            "--block",
            "47",
            "--param1",
            "5",
            "--json",
            "--repeat",
            "7",
        ])
        .arg(&src));
    assert!(out.status.success(), "{se}");
    let v: Value = serde_json::from_str(so.trim()).expect("one JSON object");
    assert_eq!(v["file"], src.display().to_string());
    assert_eq!((v["block"].as_u64(), v["param1"].as_f64()), (Some(47), Some(5.0)));
    assert!(v["elapsed_us"].as_f64().is_some_and(|t| t > 0.0), "{v}");
    // A lossy or unnamed output format is refused before anything is written.
    for name in ["mask.jpg", "mask.JPEG", "mask"] {
        let target = dir.path().join(name);
        let (out, _, se) = run(bin()
            .args(["threshold", "--block", "7", "--param1", "5", "-o"])
            .arg(&target)
            .arg(&src));
        assert!(!out.status.success(), "{name}");
        assert_eq!(se.lines().count(), 1, "{se}");
        assert!(se.contains(name) && se.contains("PNG"), "{se}");
        assert!(!target.exists(), "{name} written");
    }
    // Upper-case PNG is fine; neither -o nor --json is a usage error.
    let (out, _, se) = run(bin()
        .args(["threshold", "--block", "7", "--param1", "5", "-o"])
        .arg(dir.path().join("MASK.PNG"))
        .arg(&src));
    assert!(out.status.success(), "{se}");
    let (out, _, se) = run(bin()
        .args(["threshold", "--block", "7", "--param1", "5"])
        .arg(&src));
    assert!(!out.status.success() && se.contains("-o"), "{se}");
}

#[test]
fn detect_reports_the_yolk_and_the_cell_of_each_live_embryo() {
    for (name, scene) in scenes().into_iter().filter(|(n, _)| *n != "none") {
        let file = data().join(format!("{name}.png"));
        let (out, so, se) = run(bin().args(["detect", "--json", "--um-per-px", "4"]).arg(&file));
        assert!(out.status.success(), "{se}");
        let v: Value = serde_json::from_str(so.trim()).expect("one JSON object");
        let found = v["embryos"].as_array().expect("list");
        for spec in &scene.embryos {
            let e = found
                .iter()
                .find(|e| {
                    let (x, y) = xy(&e["center"]);
                    (x - spec.center_px.0).hypot(y - spec.center_px.1) < 5.0
                })
                .unwrap_or_else(|| panic!("{name}: no embryo at {:?}", spec.center_px));
            assert!(e.get("cell").is_some(), "{e}");
            if spec.dead {
                assert!(e["yolk"].is_null() && e["cell"].is_null(), "{name}: dead {e}");
                continue;
            }
            let (yx, yy) = xy(&e["yolk"]["center"]);
            let t = spec.yolk_center_px();
            assert!(
                (yx - t.0).hypot(yy - t.1) < 3.0,
                "{name}: yolk at ({yx}, {yy}), truth {t:?}"
            );
            let (a, b) = xy(&e["yolk"]["axes"]);
            let d = spec.yolk_diameter_px;
            assert!(
                (a - d).abs() < 0.05 * d && (b - d).abs() < 0.05 * d,
                "{name}: axes {a} {b} vs {d}"
            );
            assert!(e["cell"]["center"].is_array(), "{name}: the cap shows: {e}");
        }
    }
}

#[test]
fn detect_method_paper_reports_the_first_pair_in_range_and_its_iterations() {
    let file = data().join("dead.png");
    let (out, so, se) = run(bin()
        .args(["detect", "--json", "--um-per-px", "4", "--method", "paper"])
        .arg(&file));
    assert!(out.status.success(), "{se}");
    let v: Value = serde_json::from_str(so.trim()).expect("one JSON object");
    assert_eq!(v["method"], "paper");
    let n = v["iterations"].as_u64().expect("iterations");
    let found = v["embryos"].as_array().expect("list");
    assert!(!found.is_empty() && n >= 1, "{v}");
    // One pair for every embryo: where the loop stopped.
    let pair = (found[0]["block"].clone(), found[0]["param1"].clone());
    assert!(
        found
            .iter()
            .all(|e| (e["block"].clone(), e["param1"].clone()) == pair),
        "{v}"
    );
    assert!(found.iter().all(|e| e["reproduces"].is_boolean()));
    assert_matches(found, &truth("dead.png"));
    // The fast default stays the default, without the loop's fields.
    let (_, so, _) = run(bin().args(["detect", "--json", "--um-per-px", "4"]).arg(&file));
    let v: Value = serde_json::from_str(so.trim()).expect("one JSON object");
    assert!(v.get("method").is_none() && v.get("iterations").is_none(), "{v}");
    assert!(
        v["embryos"]
            .as_array()
            .is_some_and(|l| l.iter().all(|e| e["reproduces"] == true)),
        "{v}"
    );
    let (out, _, se) = run(bin().args(["detect", "--method", "slow"]).arg(&file));
    assert!(!out.status.success() && se.contains("fast or paper"), "{se}");
}
