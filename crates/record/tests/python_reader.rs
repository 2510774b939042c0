//! The sample log read by an independent reader: `tests/check_mcap.py`
//! (the Python `mcap` package plus a record walker of its own). Nothing is
//! skipped: without python3 or its `mcap` package the test fails and says so.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use record::topics;

fn checker() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/check_mcap.py")
}

fn run_checker(file: &Path, expect: &serde_json::Value) -> std::process::Output {
    let out = Command::new("python3")
        .arg(checker())
        .arg(file)
        .arg("--expect")
        .arg(expect.to_string())
        .arg("--json")
        .output();
    match out {
        Ok(o) => o,
        Err(e) => panic!(
            "cannot run python3 for the independent MCAP check ({e}); install python3 and `pip install mcap`"
        ),
    }
}

fn expectations() -> serde_json::Value {
    let counts: serde_json::Map<String, serde_json::Value> = expected_counts()
        .into_iter()
        .map(|(t, n)| (t.to_owned(), n.into()))
        .collect();
    serde_json::json!({
        "counts": counts,
        "schemas": {
            topics::CAMERA_IMAGE: "foxglove.RawImage",
            topics::VISION_ANNOTATIONS: "foxglove.ImageAnnotations",
            topics::LOG: "foxglove.Log",
            topics::FOCUS_SCORE: "microinject.FocusScore",
            topics::MP285_WIRE: "microinject.Wire",
        }
    })
}

#[test]
fn python_mcap_reads_the_sample_log_with_matching_counts_schemas_and_crcs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("sample.mcap");
    std::fs::write(&path, sample_bytes()).expect("write");
    let small = dir.path().join("small_chunks.mcap");
    std::fs::write(&small, small_chunk_bytes()).expect("write");
    let out = run_checker(&small, &expectations());
    assert!(
        out.status.success(),
        "check_mcap.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("checker prints JSON");
    assert!(summary["chunks"].as_u64().is_some_and(|n| n > 1), "{summary}");
    let out = run_checker(&path, &expectations());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("No module named"),
        "the Python `mcap` package is missing (pip install mcap): {stderr}"
    );
    assert!(out.status.success(), "check_mcap.py failed:\n{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("checker prints JSON");
    assert_eq!(summary["library"], record::LIBRARY);
    assert_eq!(summary["messages"], 5 * FRAMES + 2 * FRAMES + 8);
    assert_eq!(summary["topics"][topics::CAMERA_IMAGE]["count"], FRAMES);
}

#[test]
fn python_check_fails_on_a_wrong_expectation_and_a_damaged_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("sample.mcap");
    let mut bytes = sample_bytes();
    std::fs::write(&path, &bytes).expect("write");
    let mut wrong = expectations();
    wrong["counts"][topics::MP285_WIRE] = (2 * FRAMES + 1).into();
    let out = run_checker(&path, &wrong);
    assert!(!out.status.success(), "a wrong count must fail the check");
    assert!(String::from_utf8_lossy(&out.stderr).contains("/mp285/wire: 10 messages, expected 11"));

    let at = bytes.len() / 3;
    bytes[at] ^= 0x40;
    std::fs::write(&path, &bytes).expect("write");
    let out = run_checker(&path, &expectations());
    assert!(!out.status.success(), "a damaged file must fail the check");
}
