//! Errors are said once and true: no cause repeated, no 300-digit numbers,
//! across the binary's commands (one test per kind of repetition found).

use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_microinject");

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run {args:?}: {e}"))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Fails if any ": "-separated part of any line is said twice.
fn assert_said_once(args: &[&str], e: &str) {
    for line in e.lines() {
        let parts: Vec<&str> = line.split(": ").map(str::trim).filter(|p| p.len() > 3).collect();
        for (i, p) in parts.iter().enumerate() {
            assert!(
                !parts[i + 1..].contains(p),
                "{args:?}: {p:?} said twice in {line:?}"
            );
        }
        assert!(
            !line.contains("(os error 21): Is a directory"),
            "{args:?}: {line}"
        );
    }
}

fn temp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap_or_else(|e| panic!("temp dir: {e}"))
}

#[test]
fn a_library_error_that_shows_its_source_is_not_followed_by_it_again() {
    // "DIR: Is a directory (os error 21): Is a directory (os error 21)" before.
    let dir = temp();
    let d = dir.path().to_string_lossy().into_owned();
    let missing = dir.path().join("no-stack").to_string_lossy().into_owned();
    for args in [
        vec!["tip", &d, "--template", &d, "--tip-offset", "1,1"],
        vec!["focus", &d],
        vec!["autofocus", "--stack", &missing],
    ] {
        let o = run(&args);
        assert!(!o.status.success(), "{args:?}");
        let e = stderr(&o);
        assert!(e.contains(&d), "{args:?} names the path: {e}");
        assert_said_once(&args, &e);
    }
}

#[test]
fn a_context_that_repeats_its_causes_file_name_is_merged() {
    // "--log F: F: No such file" and "F: F: Is a directory" before.
    let dir = temp();
    let d = dir.path().to_string_lossy().into_owned();
    let log = dir
        .path()
        .join("no-such-dir/run.mcap")
        .to_string_lossy()
        .into_owned();
    for args in [vec!["replay", &d], vec!["run", "--embryos", "1", "--log", &log]] {
        let o = run(&args);
        assert!(!o.status.success(), "{args:?}");
        let e = stderr(&o);
        assert_said_once(&args, &e);
        assert!(e.contains("microinject: error: "), "{args:?}: {e}");
    }
    for (args, path) in [
        (vec!["replay", &d], &d),
        (vec!["run", "--embryos", "1", "--log", &log], &log),
    ] {
        let e = stderr(&run(&args));
        assert_eq!(e.matches(path.as_str()).count(), 1, "{args:?}: {e}");
    }
}

#[test]
fn a_number_from_the_user_is_echoed_in_a_few_characters() {
    for (args, want) in [
        (
            &[
                "mp285",
                "--port",
                "/dev/null",
                "--envelope-um",
                "1e308",
                "position",
            ][..],
            "--envelope-um 1e308",
        ),
        (
            &["mp285", "--port", "/dev/null", "velocity", "1e-300"],
            "velocity 1e-300",
        ),
        (
            &["mp285", "--port", "/dev/null", "move", "1e300", "0", "0"],
            "(1e300, 0, 0) um",
        ),
        (&["serve", "--speed=-1e300"], "got -1e300"),
    ] {
        let o = run(args);
        assert!(!o.status.success(), "{args:?}");
        let e = stderr(&o);
        assert!(e.contains(want), "{args:?}: {e}");
        assert!(e.len() < 300, "{args:?}: {} bytes", e.len());
    }
}
