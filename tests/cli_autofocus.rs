//! End-to-end tests of `microinject autofocus --stack DIR` on synthetic
//! z-stacks written by the synth renderer into a temporary directory.

use std::path::Path;
use std::process::Command;

use synth::{Renderer, Scene, SceneOptions};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_microinject"))
}

/// Writes planes every `step` um over `[lo, hi]` with the focal plane at `focus` um.
fn write_stack(dir: &Path, seed: u64, focus: f64, lo: f64, hi: f64, step: f64) {
    let opts = SceneOptions {
        width: 320,
        height: 256,
        um_per_px: 8.0,
        embryos: 1,
        ..SceneOptions::default()
    };
    let scene = Scene::random(seed, &opts);
    let mut renderer = Renderer::new(scene);
    let mut csv = String::from("file,z_um\n");
    let mut buf = Vec::new();
    let n = ((hi - lo) / step).round() as usize;
    for k in 0..=n {
        let z = lo + k as f64 * step;
        renderer.render(z - focus, k as u64, &mut buf);
        let name = format!("plane{k:03}.png");
        let view = vision::ImageView::packed(&buf, 320, 256).expect("frame fits");
        devices::imagefile::save_gray_png(&dir.join(&name), &view).expect("write plane");
        csv.push_str(&format!("{name},{z}\n"));
    }
    std::fs::write(dir.join("stack.csv"), csv).expect("write csv");
}

fn run_json(dir: &Path, extra: &[&str]) -> (serde_json::Value, i32) {
    let out = bin()
        .arg("autofocus")
        .arg("--stack")
        .arg(dir)
        .arg("--json")
        .args(extra)
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {text} / {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (v, out.status.code().unwrap_or(-1))
}

#[test]
fn focuses_synthetic_stacks_at_several_depths_within_10_um_and_20_frames() {
    for (seed, focus) in [(1u64, 730.0), (2, 1415.0), (3, 2260.0)] {
        let dir = tempfile::tempdir().expect("temp dir");
        // Planes every 10 um, so the nearest plane is at most 5 um off.
        write_stack(dir.path(), seed, focus, 0.0, 3000.0, 10.0);
        let (v, code) = run_json(dir.path(), &[]);
        assert_eq!(code, 0, "{v}");
        let z = v["z_um"].as_f64().unwrap_or_else(|| panic!("no z: {v}"));
        let frames = v["frames"].as_u64().expect("frames");
        assert!((z - focus).abs() <= 10.0, "seed {seed}: focus {focus}, got {z}");
        assert!(frames <= 20, "{frames} frames");
        let curve = v["curve"].as_array().expect("curve");
        assert_eq!(curve.len() as u64, frames);
        assert!(curve.iter().all(|p| p[0].is_f64() && p[1].is_f64()));
    }
}

#[test]
fn start_and_roi_are_honoured_and_text_output_works() {
    let dir = tempfile::tempdir().expect("temp dir");
    write_stack(dir.path(), 5, 1200.0, 0.0, 2000.0, 25.0);
    let (v, code) = run_json(dir.path(), &["--start-um", "500", "--roi", "40,40,240,180"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["curve"][0][0].as_f64(), Some(500.0));
    let z = v["z_um"].as_f64().expect("z");
    assert!((z - 1200.0).abs() <= 15.0, "{z}");
    let out = bin()
        .arg("autofocus")
        .arg("--stack")
        .arg(dir.path())
        .output()
        .expect("runs");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("focus at z ="));
}

#[test]
fn an_empty_field_is_no_focus_with_a_reason() {
    let dir = tempfile::tempdir().expect("temp dir");
    let flat = vec![128u8; 64 * 48];
    let view = vision::ImageView::packed(&flat, 64, 48).expect("fits");
    let mut csv = String::from("file,z_um\n");
    for k in 0..12 {
        let name = format!("p{k}.png");
        devices::imagefile::save_gray_png(&dir.path().join(&name), &view).expect("write");
        csv.push_str(&format!("{name},{}\n", k * 100));
    }
    std::fs::write(dir.path().join("stack.csv"), csv).expect("csv");
    let (v, code) = run_json(dir.path(), &[]);
    assert_eq!(code, 1);
    assert!(v["z_um"].is_null(), "{v}");
    assert!(v["reason"].as_str().is_some_and(|r| r.contains("flat")), "{v}");
}

#[test]
fn bad_input_is_one_clear_line_and_non_zero() {
    let dir = tempfile::tempdir().expect("temp dir");
    let check = |args: &[&str], word: &str| {
        let out = bin().args(args).output().expect("runs");
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(word), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    };
    let d = dir.path().to_str().expect("utf8 path");
    check(&["autofocus", "--stack", d], "stack.csv");
    std::fs::write(dir.path().join("stack.csv"), "file,z_um\nmissing.png,0\n").expect("csv");
    check(&["autofocus", "--stack", d], "missing.png");
    std::fs::write(dir.path().join("stack.csv"), "name,z\n").expect("csv");
    check(&["autofocus", "--stack", d], "file,z_um");
    write_stack(dir.path(), 9, 500.0, 0.0, 1000.0, 100.0);
    check(&["autofocus", "--stack", d, "--roi", "1,2,3"], "X,Y,W,H");
    check(&["autofocus", "--stack", d, "--roi", "300,200,100,100"], "leaves");
    check(&["autofocus", "--stack", d, "--fine-um", "500"], "fine");
}

#[test]
fn tiny_or_too_large_fine_steps_are_refused_at_once_with_the_limit() {
    let dir = tempfile::tempdir().expect("temp dir");
    write_stack(dir.path(), 9, 500.0, 0.0, 1000.0, 100.0);
    let d = dir.path().to_str().expect("utf8 path");
    let refused = |extra: &[&str], words: &[&str]| {
        let t0 = std::time::Instant::now();
        let out = bin()
            .args(["autofocus", "--stack", d])
            .args(extra)
            .output()
            .expect("runs");
        assert!(t0.elapsed().as_secs() < 10, "{extra:?} took {:?}", t0.elapsed());
        assert!(!out.status.success(), "{extra:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
        for w in words {
            assert!(err.contains(w), "{extra:?}: {err}");
        }
        assert!(
            !err.contains("panicked") && !err.contains("invalid setting: invalid"),
            "{err}"
        );
    };
    // Used to spin forever (1e-300) or take gigabytes (1e-6) building the fine plan.
    refused(&["--fine-um", "1e-300"], &["1.000e-300", "below 0.1 um"]);
    refused(&["--fine-um", "1e-6"], &["below 0.1 um"]);
    // Not below the depth of field: 63.2 um for the rig's optics, 7.6 um at NA 0.3.
    refused(&["--fine-um", "63.5"], &["depth of field 63.2143 um"]);
    refused(&["--fine-um", "20", "--na", "0.3"], &["depth of field", "NA 0.3"]);
    refused(&["--budget", "100000"], &["1000"]);
    // Within the limits it runs.
    let out = bin()
        .args([
            "autofocus",
            "--stack",
            d,
            "--fine-um",
            "0.1",
            "--coarse-um",
            "200",
        ])
        .output()
        .expect("runs");
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A z-stack of the independent altsim model (disc PSF, NA 0.1, 2 um/px: a narrow Brenner
/// peak): planes every 100 um over the range and every 2.5 um within 50 um of focus.
fn write_altsim_stack(dir: &Path, seed: u64, focus: f64, hi: f64) {
    let (w, h) = (256, 192);
    let mut scene = altsim::Scene::empty(w, h, seed);
    let mut rng = altsim::rng::Stream::new(seed, 3);
    // Part of an embryo: its granular yolk fills much of the frame.
    let centre = (rng.range(80.0, 180.0), rng.range(60.0, 130.0));
    scene.embryos.push(altsim::random_embryo(&mut rng, centre, 2.0));
    scene.focus_z_um = focus;
    scene.lighting.gradient_ratio = 2.0;
    let mut scope = altsim::Microscope::new(scene);
    let mut zs: Vec<f64> = (0..=(hi / 100.0) as usize).map(|k| k as f64 * 100.0).collect();
    zs.extend((-20..=20).map(|k| focus + 2.5 * k as f64));
    zs.sort_by(f64::total_cmp);
    zs.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let mut csv = String::from("file,z_um\n");
    let mut frame = vec![0u8; w * h];
    for (k, &z) in zs.iter().enumerate() {
        scope.render_at_z(z, k as u64, &mut frame).expect("sized");
        let name = format!("plane{k:03}.png");
        let view = vision::ImageView::packed(&frame, w, h).expect("frame fits");
        devices::imagefile::save_gray_png(&dir.join(&name), &view).expect("write plane");
        csv.push_str(&format!("{name},{z}\n"));
    }
    std::fs::write(dir.join("stack.csv"), csv).expect("write csv");
}

#[test]
fn a_narrow_altsim_focus_peak_is_found_within_10_um_and_20_frames() {
    for (seed, focus) in [(21u64, 873.7), (22, 1461.2)] {
        let dir = tempfile::tempdir().expect("temp dir");
        write_altsim_stack(dir.path(), seed, focus, 2000.0);
        let (v, code) = run_json(dir.path(), &[]);
        assert_eq!(code, 0, "{v}");
        let z = v["z_um"].as_f64().unwrap_or_else(|| panic!("no z: {v}"));
        let frames = v["frames"].as_u64().expect("frames");
        eprintln!("altsim seed {seed}: focus {focus}, found {z:.2} in {frames} frames");
        assert!(
            (z - focus).abs() <= 10.0,
            "seed {seed}: focus {focus}, got {z}: {v}"
        );
        assert!(frames <= 20, "{frames} frames");
    }
}
