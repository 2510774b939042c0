//! Validation cases of the rig file and the calibration write-back.

use super::*;

fn parse(text: &str) -> Result<RigConfig, ConfigError> {
    RigConfig::from_toml(text, Path::new("rig.toml"))
}

fn invalid_key(text: &str) -> (String, String) {
    match parse(text) {
        Err(ConfigError::Invalid { key, reason, .. }) => (key, reason),
        other => panic!("expected a validation error for {text:?}, got {other:?}"),
    }
}

fn parse_key(text: &str) -> (String, usize, String) {
    match parse(text) {
        Err(ConfigError::Parse {
            key, line, message, ..
        }) => (key, line, message),
        other => panic!("expected a parse error for {text:?}, got {other:?}"),
    }
}

const REAL_PORTS: &str = "[manipulator]\nkind = \"mp285\"\nport = \"/dev/ttyUSB0\"\n";

#[test]
fn an_empty_file_is_the_simulated_rig_with_the_published_figures() {
    let cfg = parse("").expect("empty is valid");
    assert!(cfg.is_simulated());
    assert_eq!(cfg.optics.um_per_px(), 2.0);
    assert_eq!((cfg.autofocus.coarse_um, cfg.autofocus.fine_um), (200.0, 50.0));
    assert_eq!(cfg.camera.width * cfg.camera.height, 1280 * 1024);
    assert!(cfg.calibration.is_none());
    assert_eq!(RigConfig::default().optics, cfg.optics);
    cfg.job_config()
        .validate()
        .expect("the defaults make a valid job");
}

#[test]
fn the_committed_example_is_valid_and_says_what_it_says() {
    let cfg = parse(include_str!("../../../rig.example.toml")).expect("example valid");
    assert_eq!(cfg.camera.kind, CameraKind::V4l2);
    assert_eq!(cfg.camera.device.as_deref(), Some("/dev/video0"));
    assert_eq!(cfg.manipulator.port.as_deref(), Some("/dev/ttyUSB0"));
    assert_eq!(cfg.focus.kind, FocusKind::Mp285);
    assert_eq!(cfg.injector.kind, InjectorKind::Trigger);
    assert_eq!(cfg.injector.line, Some(LineName::Dtr));
    assert_eq!(cfg.stage.kind, StageKind::Fixed);
    assert_eq!(cfg.pipette, PipetteSection::default());
    assert_eq!(cfg.target.region, control::Target::Yolk);
    assert!((cfg.optics.depth_of_field_um() - 63.2).abs() < 0.05);
    assert!(!cfg.is_simulated());
    let job = cfg.job_config();
    job.validate().expect("job valid");
    assert_eq!(job.inject_duration_ms, 100.0);
    assert_eq!(job.detect.diameter_um, (1000.0, 1400.0));
    assert_eq!(
        cfg.manipulator_driver_config().envelope_um,
        [(-9500.0, 9500.0); 3]
    );
}

#[test]
fn unknown_keys_are_refused_with_the_key_and_line() {
    let (key, line, msg) = parse_key("[camera]\nwidth = 640\ncolour = true\n");
    assert_eq!((key.as_str(), line), ("camera.colour", 3), "{msg}");
    assert!(msg.contains("unknown field"), "{msg}");
    let (key, _, _) = parse_key("[camra]\nkind = \"sim\"\n");
    assert_eq!(key, "camra");
    let (key, line, msg) = parse_key("[optics]\num_per_px = \"two\"\n");
    assert_eq!((key.as_str(), line), ("optics.um_per_px", 2), "{msg}");
    let (key, _, msg) = parse_key("[camera]\nkind = \"webcam\"\n");
    assert_eq!(key, "camera.kind", "{msg}");
    assert!(msg.contains("webcam"), "{msg}");
    let (_, line, _) = parse_key("[servo]\ntolerance_px = = 3\n");
    assert_eq!(line, 2, "syntax errors give their line");
    let (key, _, _) = parse_key("[calibration]\nwritten_at = 2026-12-14T10:00:00Z\n");
    assert_eq!(
        key, "calibration.a",
        "a half-written calibration names what is missing"
    );
}

#[test]
fn missing_ports_are_refused_per_kind() {
    let (key, reason) = invalid_key("[manipulator]\nkind = \"mp285\"\n");
    assert_eq!(key, "manipulator.port");
    assert!(reason.contains("mp285"), "{reason}");
    let (key, _) = invalid_key("[manipulator]\nkind = \"mp285\"\nport = \"  \"\n");
    assert_eq!(key, "manipulator.port");
    let (key, _) = invalid_key("[focus]\nkind = \"mp285\"\n");
    assert_eq!(key, "focus.port");
    let (key, _) = invalid_key("[injector]\nkind = \"trigger\"\nline = \"rts\"\n");
    assert_eq!(key, "injector.port");
    let (key, _) = invalid_key("[injector]\nkind = \"trigger\"\nport = \"/dev/ttyS0\"\n");
    assert_eq!(key, "injector.line");
    let (key, _) = invalid_key("[camera]\nkind = \"v4l2\"\n");
    assert_eq!(key, "camera.device");
    let (key, _) = invalid_key("[camera]\nkind = \"sequence\"\n");
    assert_eq!(key, "camera.path");
}

#[test]
fn impossible_values_are_refused_with_the_reason() {
    let cases: &[(&str, &str, &str)] = &[
        ("[optics]\num_per_px = -2.0\n", "optics.um_per_px", "positive"),
        ("[optics]\num_per_px = nan\n", "optics.um_per_px", "positive"),
        (
            "[optics]\nembryo_diameter_um = [1400.0, 1000.0]\n",
            "optics.embryo_diameter_um",
            "min <= max",
        ),
        (
            "[manipulator]\nenvelope_x_um = [-13000.0, 9500.0]\n",
            "manipulator.envelope_x_um",
            "12500",
        ),
        (
            "[manipulator]\nenvelope_z_um = [100.0, -100.0]\n",
            "manipulator.envelope_z_um",
            "low < high",
        ),
        (
            "[manipulator]\naxis_sign = [1, 0, 1]\n",
            "manipulator.axis_sign",
            "1 or -1",
        ),
        (
            "[manipulator]\nspeed_um_s = 9000.0\n",
            "manipulator.speed_um_s",
            "6550",
        ),
        ("[manipulator]\nbaud = 7\n", "manipulator.baud", "baud"),
        (
            "[autofocus]\nfine_um = 80.0\n",
            "autofocus.fine_um",
            "depth of field",
        ),
        ("[autofocus]\ncoarse_um = 40.0\n", "autofocus.fine_um", "coarse"),
        (
            "[autofocus]\nframe_budget = 2\n",
            "autofocus.frame_budget",
            "between 3 and 1000",
        ),
        (
            "[servo]\nmax_iterations = 0\n",
            "servo.max_iterations",
            "between 1 and 100",
        ),
        (
            "[injection]\nduration_ms = 5000.0\n",
            "injection.duration_ms",
            "max_pulse_ms",
        ),
        (
            "[injection]\npressure_kpa = -5.0\n",
            "injection.pressure_kpa",
            "between",
        ),
        ("[camera]\nwidth = 0\n", "camera.width", "1..=8192"),
        (
            "[camera]\nkind = \"v4l2\"\ndevice = \"/dev/video0\"\nfps = 0.0\n",
            "camera.fps",
            "positive",
        ),
        (
            "[camera]\ndevice = \"/dev/video0\"\n",
            "camera.device",
            "only for",
        ),
        ("[focus]\naxis = \"w\"\n", "focus.axis", "\"x\""),
        (
            "[focus]\nrange_um = [10.0, 5.0]\n",
            "focus.range_um",
            "low < high",
        ),
        ("[focus]\nkind = \"zstack\"\n", "focus.kind", "camera.kind"),
        (
            "[camera]\nkind = \"zstack\"\npath = \"stack\"\n",
            "focus.kind",
            "zstack",
        ),
    ];
    for (text, want_key, want_reason) in cases {
        let (key, reason) = invalid_key(text);
        assert_eq!(&key, want_key, "{text}: {reason}");
        assert!(
            reason.contains(want_reason),
            "{text}: {reason} lacks {want_reason}"
        );
    }
}

#[test]
fn one_port_serves_one_device() {
    let text = format!("{REAL_PORTS}[focus]\nkind = \"mp285\"\nport = \"/dev/ttyUSB0\"\n");
    let (key, reason) = invalid_key(&text);
    assert_eq!(key, "focus.port");
    assert!(reason.contains("second controller"), "{reason}");
    let text = format!("{REAL_PORTS}[injector]\nkind = \"command\"\nport = \"/dev/ttyUSB0\"\n");
    let (key, _) = invalid_key(&text);
    assert_eq!(key, "injector.port");
    let text = "[focus]\nkind = \"mp285\"\nport = \"/dev/ttyUSB1\"\nsign = -1\nrange_um = [0.0, 13000.0]\n";
    let (key, reason) = invalid_key(text);
    assert_eq!(key, "focus.range_um", "{reason}");
}

#[test]
fn the_error_line_names_file_key_and_reason() {
    let err =
        RigConfig::from_toml("[optics]\num_per_px = -1.0\n", Path::new("/etc/rig.toml")).expect_err("bad");
    assert_eq!(
        err.to_string(),
        "/etc/rig.toml:2: optics.um_per_px: -1 must be a positive number"
    );
    let err = RigConfig::load(Path::new("/nonexistent/rig.toml")).expect_err("missing");
    assert!(
        err.to_string().starts_with("/nonexistent/rig.toml: cannot read"),
        "{err}"
    );
    let err = parse("[camera]\nfoo = 1\n").expect_err("unknown");
    assert!(
        err.to_string()
            .starts_with("rig.toml:2:1: camera.foo: unknown field"),
        "{err}"
    );
    assert!(!err.to_string().contains('\n'), "one line: {err}");
}

#[test]
fn relative_paths_are_taken_from_the_file_directory() {
    let cfg = RigConfig::from_toml(
        "[camera]\nkind = \"sequence\"\npath = \"frames/*.png\"\n",
        Path::new("/data/rig/rig.toml"),
    )
    .expect("valid");
    let p = cfg.camera.path.clone().unwrap_or_default();
    assert_eq!(cfg.resolve(&p), Path::new("/data/rig/frames/*.png"));
    assert_eq!(cfg.resolve(Path::new("/abs/x")), Path::new("/abs/x"));
}

#[test]
fn utc_time_stamps_round_trip() {
    assert_eq!(format_utc(0), "1970-01-01T00:00:00Z");
    assert_eq!(format_utc(951_868_800), "2000-03-01T00:00:00Z");
    assert_eq!(format_utc(1_709_210_096), "2024-02-29T12:34:56Z");
    for t in [0, 1, 86_399, 951_782_400, 1_709_210_096, 4_102_444_800] {
        let dt: Datetime = format_utc(t).parse().expect("toml datetime");
        assert_eq!(calibration_unix(&dt), Some(t), "{dt}");
    }
    let dt: Datetime = "2026-12-14T12:00:00+02:00".parse().expect("offset");
    let z: Datetime = "2026-12-14T10:00:00Z".parse().expect("utc");
    assert_eq!(calibration_unix(&dt), calibration_unix(&z));
    let local: Datetime = "2026-12-14T10:00:00".parse().expect("local");
    assert_eq!(
        calibration_unix(&local),
        None,
        "no offset: the age would be a guess"
    );
}

use toml::value::Datetime;

fn calibration_unix(dt: &Datetime) -> Option<i64> {
    let text = format!(
        "[calibration]\nwritten_at = {dt}\na = [[0.5, 0.0], [0.0, 0.5]]\nt = [1.0, 2.0]\nrms_px = 0.1\nmax_px = 0.2\nsamples = 9\n"
    );
    parse(&text).ok()?.calibration.map(|c| c.written_unix_s)
}

#[test]
fn calibration_write_back_keeps_the_rest_of_the_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("rig.toml");
    let original = "# my rig, do not lose this comment\n[optics]\num_per_px = 2.1  # measured 2026-11\n\n[servo]\ntolerance_px = 2.5\n";
    std::fs::write(&path, original).expect("write");
    let cal = control::calibrate::Calibration {
        map: control::calibrate::Affine {
            a: [[0.49, 0.01], [-0.01, 0.5]],
            t: [612.5, 498.0],
        },
        rms_px: 0.42,
        max_px: 0.9,
        samples: 9,
    };
    write_calibration(&path, &CalibrationRecord::new(&cal, 1_765_000_000)).expect("write back");
    let text = std::fs::read_to_string(&path).expect("read");
    assert!(
        text.starts_with(original),
        "the rest is kept byte for byte:\n{text}"
    );
    let cfg = RigConfig::load(&path).expect("still valid");
    let rec = cfg.calibration.clone().expect("calibration present");
    assert_eq!(rec.to_control(), cal);
    assert_eq!(rec.written_unix_s, 1_765_000_000);
    assert_eq!(rec.age_s(1_765_003_600), 3600);
    assert_eq!(cfg.optics.um_per_px(), 2.1);

    // A second calibration replaces the table instead of adding one.
    let newer = control::calibrate::Calibration { rms_px: 0.3, ..cal };
    write_calibration(&path, &CalibrationRecord::new(&newer, 1_765_100_000)).expect("again");
    let text = std::fs::read_to_string(&path).expect("read");
    assert_eq!(text.matches("[calibration]").count(), 1, "{text}");
    assert!(text.starts_with(original));
    let rec = RigConfig::load(&path)
        .expect("valid")
        .calibration
        .expect("present");
    assert_eq!((rec.rms_px, rec.written_unix_s), (0.3, 1_765_100_000));
}

#[test]
fn a_bad_calibration_is_refused_and_does_not_touch_the_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("rig.toml");
    std::fs::write(&path, "[servo]\ntolerance_px = 2.5\n").expect("write");
    let singular = control::calibrate::Calibration {
        map: control::calibrate::Affine {
            a: [[1.0, 2.0], [2.0, 4.0]],
            t: [0.0, 0.0],
        },
        rms_px: 0.1,
        max_px: 0.1,
        samples: 9,
    };
    let err = write_calibration(&path, &CalibrationRecord::new(&singular, 0)).expect_err("singular");
    assert!(err.to_string().contains("calibration.a"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&path).expect("read"),
        "[servo]\ntolerance_px = 2.5\n"
    );
    let err = write_calibration(
        &dir.path().join("none.toml"),
        &CalibrationRecord::new(&singular, 0),
    )
    .expect_err("missing file");
    assert!(matches!(err, ConfigError::Read { .. }), "{err}");
}

/// A rig file in a temp dir with `tip.png` (a dark wedge, 16 x 12 px) beside it.
fn with_tip_png(body: &str) -> (tempfile::TempDir, Result<RigConfig, ConfigError>) {
    let dir = tempfile::tempdir().expect("temp dir");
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
    devices::imagefile::save_gray_png(&dir.path().join("tip.png"), &view).expect("png");
    let cfg = dir.path().join("rig.toml");
    let parsed = RigConfig::from_toml(body, &cfg);
    (dir, parsed)
}

#[test]
fn a_tip_table_reads_its_template_beside_the_file() {
    let (_dir, cfg) = with_tip_png("[tip]\ntemplate = \"tip.png\"\noffset = [8, 6]\nmin_score = 0.7\n");
    let cfg = cfg.expect("valid [tip]");
    let tip = cfg.tip.as_ref().expect("tip");
    assert_eq!((tip.image.width, tip.image.height), (16, 12));
    assert_eq!(tip.offset, (8, 6));
    assert_eq!(tip.template().expect("template").tip_offset(), (8, 6));
    assert_eq!(cfg.job_config().tip_min_score, 0.7);
}

#[test]
fn a_tip_table_with_a_missing_file_or_a_bad_offset_is_refused_naming_the_key() {
    let key = |body: &str| match with_tip_png(body).1 {
        Err(ConfigError::Invalid { key, reason, .. }) => (key, reason),
        other => panic!("expected a refusal for {body:?}, got {other:?}"),
    };
    let (k, why) = key("[tip]\ntemplate = \"gone.png\"\noffset = [8, 6]\n");
    assert_eq!(k, "tip.template");
    assert!(why.contains("gone.png"), "{why}");
    let (k, why) = key("[tip]\ntemplate = \"tip.png\"\noffset = [16, 6]\n");
    assert_eq!(k, "tip.offset");
    assert!(why.contains("outside"), "{why}");
    assert_eq!(
        key("[tip]\ntemplate = \"tip.png\"\noffset = [8, 6]\nmin_score = 1.5\n").0,
        "tip.min_score"
    );
    // An undecodable file.
    let (dir, _) = with_tip_png("");
    std::fs::write(dir.path().join("junk.png"), b"not a png").expect("write");
    let junk = RigConfig::from_toml(
        "[tip]\ntemplate = \"junk.png\"\noffset = [1, 1]\n",
        &dir.path().join("rig.toml"),
    );
    assert!(
        matches!(&junk, Err(ConfigError::Invalid { key, .. }) if key == "tip.template"),
        "{junk:?}"
    );
}

#[test]
fn the_pipette_target_and_stage_tables_reach_the_job() {
    let cfg = parse(
        "[optics]\num_per_px = 2.5\n\n[pipette]\nentry = \"left\"\nangle_deg = -10.0\nlift_um = 600.0\n\
         approach_margin_um = 50.0\npenetration_step_um = 80.0\n\n[target]\nregion = \"cell\"\n",
    )
    .expect("valid");
    let job = cfg.job_config();
    assert_eq!(job.pipette.axis_deg, 170.0, "left is 180, turned by -10");
    assert_eq!(job.pipette.lift_um, 600.0);
    assert_eq!(job.pipette.approach_margin_px, 20.0, "50 um at 2.5 um/px");
    assert_eq!(job.pipette.penetrate_step_um, Some(80.0));
    assert_eq!(job.target, control::Target::Cell);
    assert_eq!(job.fields_um, vec![[0.0, 0.0]], "a fixed stage has one field");
    job.validate().expect("job valid");
    assert_eq!(
        parse("").expect("empty").job_config().target,
        control::Target::Yolk
    );
}

#[test]
fn the_depth_of_field_comes_from_the_optics() {
    let cfg = parse("").expect("empty");
    assert!((cfg.optics.depth_of_field_um() - 63.2).abs() < 0.05);
    // A 10x NA 0.3 objective focuses thinner: the 50 um fine step no longer fits.
    let (key, reason) = invalid_key("[optics]\nna = 0.3\nmagnification = 100.0\n");
    assert_eq!(key, "autofocus.fine_um", "{reason}");
    assert!(reason.contains("depth of field (7.8 um"), "{reason}");
    let (key, reason) = invalid_key("[optics]\nna = 0.0\n");
    assert_eq!(key, "optics.na", "{reason}");
    let (key, reason) = invalid_key("[optics]\ndepth_of_field_um = 63.2\n");
    assert_eq!(key, "optics.depth_of_field_um");
    assert!(reason.contains("computed"), "{reason}");
    let (key, reason) = invalid_key("[injection]\ndepth_um = 150.0\n");
    assert_eq!(key, "injection.depth_um");
    assert!(reason.contains("penetration_step_um"), "{reason}");
}

#[test]
fn refused_values_name_their_line() {
    let text = "# my rig\n[servo]\ntolerance_px = 3.0\n\n[pipette]\nentry = \"top\"\nangle_deg = 75.0\n";
    match parse(text) {
        Err(e @ ConfigError::Invalid { line: Some(7), .. }) => {
            assert!(
                e.to_string().starts_with("rig.toml:7: pipette.angle_deg: 75"),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
    // A value left out is reported on its table's header.
    match parse("[autofocus]\nframe_budget = 20\n\n[optics]\nna = 0.3\nmagnification = 100.0\n") {
        Err(ConfigError::Invalid { line, key, .. }) => {
            assert_eq!((key.as_str(), line), ("autofocus.fine_um", Some(1)))
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn stage_kinds_take_only_their_keys_and_sane_fields() {
    let manual = parse(&format!("{REAL_PORTS}[stage]\nkind = \"manual\"\nfields = 3\n")).expect("valid");
    assert_eq!(manual.stage.kind, StageKind::Manual);
    assert_eq!(manual.job_config().fields_um.len(), 3);
    let mp = parse(&format!(
        "{REAL_PORTS}[stage]\nkind = \"mp285\"\nport = \"/dev/ttyUSB3\"\nfields_um = [[0.0, 0.0], [3000.0, -2600.0]]\n"
    ))
    .expect("valid");
    assert_eq!(mp.job_config().fields_um, vec![[0.0, 0.0], [3000.0, -2600.0]]);
    let cases: &[(&str, &str, &str)] = &[
        ("[stage]\nkind = \"mp285\"\n", "stage.port", "missing"),
        (
            "[stage]\nkind = \"manual\"\nfields = 0\n",
            "stage.fields",
            "1..=200",
        ),
        ("[stage]\nfields = 2\n", "stage.fields", "manual"),
        (
            "[stage]\nkind = \"manual\"\nfields_um = [[0.0, 0.0]]\n",
            "stage.fields_um",
            "mp285",
        ),
        (
            "[stage]\nkind = \"mp285\"\nport = \"/dev/ttyUSB0\"\n",
            "stage.port",
            "manipulator.port",
        ),
        (
            "[stage]\nkind = \"mp285\"\nport = \"/dev/ttyS9\"\nfields_um = [[20000.0, 0.0]]\n",
            "stage.fields_um",
            "outside",
        ),
        (
            "[stage]\nkind = \"mp285\"\nport = \"/dev/ttyS9\"\nfields_um = []\n",
            "stage.fields_um",
            "0 fields",
        ),
    ];
    for (section, key, word) in cases {
        let (k, reason) = invalid_key(&format!("{REAL_PORTS}{section}"));
        assert_eq!(&k, key, "{section}: {reason}");
        assert!(reason.contains(word), "{section}: {reason}");
    }
    let (k, reason) = invalid_key("[stage]\nkind = \"manual\"\n");
    assert_eq!(k, "stage.kind", "the simulated rig has its own stage: {reason}");
}

#[test]
fn a_stream_camera_needs_a_local_address() {
    let cfg = parse(&format!(
        "{REAL_PORTS}[camera]\nkind = \"stream\"\naddress = \"127.0.0.1:7070\"\n"
    ))
    .expect("valid");
    assert_eq!(cfg.camera.kind, CameraKind::Stream);
    let (k, _) = invalid_key("[camera]\nkind = \"stream\"\n");
    assert_eq!(k, "camera.address");
    let (k, reason) = invalid_key("[camera]\nkind = \"stream\"\naddress = \"192.0.2.1:7070\"\n");
    assert_eq!(k, "camera.address");
    assert!(reason.contains("loopback"), "{reason}");
    let (k, _) = invalid_key("[camera]\nkind = \"sequence\"\npath = \"f\"\naddress = \"127.0.0.1:1\"\n");
    assert_eq!(k, "camera.address");
}
