//! Settings checked where they are read, end to end: `doctor` refuses a
//! fine step of 1e-300 um, arrays of the wrong length and a rig file that
//! never ends; `tip` and `detect` refuse scores and pixel sizes outside
//! their range; `autofocus` refuses a stack with two planes at one z. Each
//! refusal is one line with the number in a few characters.

use std::path::Path;
use std::process::{Command, Output};

fn microinject(args: &[&str]) -> (Output, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_microinject"))
        .args(args)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    (o, stdout, stderr)
}

fn frame() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("testdata/embryos/three.png")
        .display()
        .to_string()
}

#[test]
fn doctor_calls_a_rig_file_with_a_fine_step_of_1e_300_invalid() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cases = [
        (
            "[autofocus]\nfine_um = 1e-300\n",
            "autofocus.fine_um: 1e-300 is below 0.1 um",
        ),
        (
            "[manipulator]\nenvelope_z_um = [0.0, 1.0, 2.0]\n",
            "manipulator.envelope_z_um: invalid length 3, expected an array of exactly 2 values",
        ),
        (
            "[camera]\nfps = -1.0\n",
            "camera.fps: -1 must be a positive number",
        ),
    ];
    for (text, want) in cases {
        let cfg = dir.path().join("rig.toml");
        std::fs::write(&cfg, text).expect("write");
        let (o, stdout, _) = microinject(&["doctor", "--config", cfg.to_str().expect("utf-8")]);
        assert_eq!(o.status.code(), Some(1), "{text}: {stdout}");
        let line = stdout
            .lines()
            .find(|l| l.starts_with("FAIL config:"))
            .unwrap_or_default();
        assert!(line.contains(want), "{text}: {stdout}");
        assert!(!stdout.contains("is valid"), "{stdout}");
    }
    let (o, stdout, _) = microinject(&["doctor", "--config", "/dev/zero"]);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("/dev/zero: cannot read: larger than the 1 MiB allowed"),
        "{stdout}"
    );
    assert!(stdout.contains("give the path of a rig file"), "{stdout}");
}

#[test]
fn tip_and_detect_refuse_scores_and_pixel_sizes_outside_their_range() {
    let f = frame();
    let (o, _, stderr) = microinject(&[
        "tip",
        &f,
        "--template",
        &f,
        "--tip-offset",
        "5,5",
        "--min-score",
        "7",
    ]);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--min-score 7: must be between -1 and 1"),
        "{stderr}"
    );
    let (o, _, stderr) = microinject(&["detect", &f, "--um-per-px", "1e-300"]);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--um-per-px must be in [0.01, 1000], got 1e-300"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
}

#[test]
fn a_stack_with_two_planes_at_one_z_is_refused_naming_both_lines() {
    let dir = tempfile::tempdir().expect("temp dir");
    let px = vec![128u8; 16 * 8];
    let view = vision::ImageView::packed(&px, 16, 8).expect("view");
    for name in ["a.png", "b.png", "c.png"] {
        devices::imagefile::save_gray_png(&dir.path().join(name), &view).expect("png");
    }
    std::fs::write(
        dir.path().join("stack.csv"),
        "file,z_um\na.png,0\nb.png,50\nc.png,50.0\n",
    )
    .expect("csv");
    let (o, _, stderr) = microinject(&["autofocus", "--stack", dir.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("stack.csv:4: z_um 50 is also on line 3"),
        "{stderr}"
    );
}
