//! The rig file's limits: arrays of exactly their length, every step, rate
//! and count in a sane range, numbers echoed short, files read with a cap.

use super::*;

fn refusal(text: &str) -> String {
    match RigConfig::from_toml(text, Path::new("rig.toml")) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("{text:?} was taken"),
    }
}

#[test]
fn arrays_of_the_wrong_length_are_refused_not_cut() {
    let cases = [
        ("[manipulator]\nenvelope_z_um = [0.0, 1.0, 2.0]\n", "manipulator.envelope_z_um", 3, 2),
        ("[manipulator]\nenvelope_x_um = [0.0]\n", "manipulator.envelope_x_um", 1, 2),
        ("[manipulator]\naxis_sign = [1, 1, 1, -1]\n", "manipulator.axis_sign", 4, 3),
        ("[focus]\nrange_um = [0.0, 100.0, 3000.0]\n", "focus.range_um", 3, 2),
        ("[optics]\nembryo_diameter_um = [900, 1000, 1400]\n", "optics.embryo_diameter_um", 3, 2),
        (
            "[calibration]\nwritten_at = 2026-12-14T10:00:00Z\na = [[1, 0, 0], [0, 1]]\nt = [0, 0]\nrms_px = 0.1\nmax_px = 0.1\nsamples = 9\n",
            "calibration.a",
            3,
            2,
        ),
        (
            "[calibration]\nwritten_at = 2026-12-14T10:00:00Z\na = [[1, 0], [0, 1]]\nt = [0, 0, 0]\nrms_px = 0.1\nmax_px = 0.1\nsamples = 9\n",
            "calibration.t",
            3,
            2,
        ),
        ("[tip]\ntemplate = \"t.png\"\noffset = [1, 2, 3]\n", "tip.offset", 3, 2),
    ];
    for (text, key, got, want) in cases {
        let err = refusal(text);
        assert!(err.contains(&format!(": {key}: ")), "{text}: {err}");
        assert!(
            err.contains(&format!(
                "invalid length {got}, expected an array of exactly {want} values"
            )),
            "{text}: {err}"
        );
    }
}

#[test]
fn steps_rates_and_counts_outside_their_range_are_refused() {
    let cases: &[(&str, &str, &str)] = &[
        (
            "[autofocus]\nfine_um = 1e-300\n",
            "autofocus.fine_um",
            "1e-300 is below 0.1 um",
        ),
        (
            "[autofocus]\nfine_um = 0.05\n",
            "autofocus.fine_um",
            "below 0.1 um",
        ),
        (
            "[autofocus]\nfine_um = 63.3\n",
            "autofocus.fine_um",
            "depth of field",
        ),
        (
            "[autofocus]\ncoarse_um = 1e308\n",
            "autofocus.coarse_um",
            "1e308 must be at most 3000 um",
        ),
        (
            "[autofocus]\nframe_budget = 1000000\n",
            "autofocus.frame_budget",
            "between 3 and 1000",
        ),
        (
            "[servo]\nmax_iterations = 100000\n",
            "servo.max_iterations",
            "between 1 and 100",
        ),
        (
            "[servo]\nmax_iterations = 0\n",
            "servo.max_iterations",
            "between 1 and 100",
        ),
        (
            "[camera]\nfps = -1.0\n",
            "camera.fps",
            "-1 must be a positive number",
        ),
        (
            "[camera]\nfps = 1e308\n",
            "camera.fps",
            "1e308 must be at most 1000 frames per second",
        ),
        ("[camera]\nfps = 0.0\n", "camera.fps", "positive"),
        (
            "[camera]\nkind = \"sequence\"\npath = \"f\"\nfps = 1000.5\n",
            "camera.fps",
            "at most 1000",
        ),
        (
            "[camera]\nkind = \"v4l2\"\ndevice = \"/dev/video0\"\nfps = nan\n",
            "camera.fps",
            "NaN must be a positive number",
        ),
        ("[camera]\nwidth = 8193\n", "camera.width", "1..=8192"),
        (
            "[pipette]\npenetration_step_um = 5000.0\n",
            "pipette.penetration_step_um",
            "5000 must be between 1 and 1000 um",
        ),
        (
            "[injector]\nmax_pulse_ms = 1e308\n",
            "injector.max_pulse_ms",
            "at most 60000 ms",
        ),
        (
            "[injector]\nkind = \"command\"\nport = \"/dev/ttyS0\"\nreply_timeout_ms = 1e12\n",
            "injector.reply_timeout_ms",
            "1000000000000 must be at most 60000 ms",
        ),
        (
            "[focus]\nspeed_um_s = 1e9\n",
            "focus.speed_um_s",
            "at most 6550 um/s",
        ),
    ];
    for &(text, key, why) in cases {
        let err = refusal(text);
        // Named at the line the key is written on.
        let name = key.rsplit('.').next().unwrap_or(key);
        let line = text
            .lines()
            .position(|l| l.starts_with(name))
            .map_or(0, |i| i + 1);
        assert!(
            err.contains(&format!("rig.toml:{line}: {key}: ")),
            "{text}: {err}"
        );
        assert!(err.contains(why), "{text}: {err} lacks {why}");
    }
    // Zero still means one file per grab for a sequence.
    RigConfig::from_toml(
        "[camera]\nkind = \"sequence\"\npath = \"f\"\nfps = 0.0\n",
        Path::new("rig.toml"),
    )
    .expect("a sequence at rate 0");
}

#[test]
fn numbers_come_back_in_a_few_characters() {
    for text in [
        "[optics]\num_per_px = -1e-300\n",
        "[manipulator]\nenvelope_x_um = [-1e300, 1e300]\n",
        "[manipulator]\nspeed_um_s = 1e300\n",
        "[optics]\nembryo_diameter_um = [1e300, 1e-300]\n",
        "[injection]\npressure_kpa = 1e300\n",
        "[injection]\nduration_ms = 1e300\n",
        "[calibration]\nwritten_at = 2026-12-14T10:00:00Z\na = [[1, 0], [0, 1]]\nt = [0, 0]\nrms_px = -1e300\nmax_px = 0.1\nsamples = 9\n",
        "[calibration]\nwritten_at = 2026-12-14T10:00:00Z\na = [[1e-300, 0], [0, 1e-300]]\nt = [0, 0]\nrms_px = 0.1\nmax_px = 0.1\nsamples = 9\n",
    ] {
        let err = refusal(text);
        assert!(err.contains("e300") || err.contains("e-300"), "{text}: {err}");
        assert!(err.len() < 160, "{} characters: {err}", err.len());
    }
}

#[test]
fn a_value_of_the_wrong_type_is_quoted_short() {
    let err = refusal("[camera]\nwidth = 1E80\n");
    assert!(
        err.contains("camera.width: invalid type: floating point `1e80`"),
        "{err}"
    );
    assert!(err.len() < 120, "{err}");
}

#[test]
fn a_rig_file_is_read_with_a_cap() {
    let dir = tempfile::tempdir().expect("temp dir");
    let big = dir.path().join("rig.toml");
    std::fs::write(&big, "# padding\n".repeat(110_000)).expect("write");
    let err = RigConfig::load(&big).expect_err("too large").to_string();
    assert!(
        err.ends_with("rig.toml: cannot read: larger than the 1 MiB allowed"),
        "{err}"
    );
    let err = RigConfig::load(Path::new("/dev/zero"))
        .expect_err("endless")
        .to_string();
    assert_eq!(err, "/dev/zero: cannot read: larger than the 1 MiB allowed");
}

#[test]
fn a_truncated_tip_template_is_refused_naming_the_file_once() {
    let dir = tempfile::tempdir().expect("temp dir");
    let px: Vec<u8> = (0..16 * 12).map(|i| if i % 16 < 8 { 40 } else { 200 }).collect();
    let view = vision::ImageView::new(&px, 16, 12, 16).expect("view");
    let png = dir.path().join("tip.png");
    devices::imagefile::save_gray_png(&png, &view).expect("png");
    let whole = std::fs::read(&png).expect("read");
    // Cut before IEND: every pixel is there, but the file is not whole.
    std::fs::write(&png, &whole[..whole.len() - 12]).expect("cut");
    let rig = dir.path().join("rig.toml");
    let err = RigConfig::from_toml("[tip]\ntemplate = \"tip.png\"\noffset = [8, 6]\n", &rig)
        .expect_err("truncated")
        .to_string();
    assert!(err.contains(": tip.template: "), "{err}");
    assert!(err.contains("truncated"), "{err}");
    assert_eq!(err.matches("tip.png").count(), 1, "the file is named once: {err}");
}
