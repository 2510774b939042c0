//! A recorder that dies without closing its log (a `kill -9`, a power cut):
//! the file on disk reads up to its last closed chunk, which is at most one
//! second of log time behind the last message; the Python `mcap` streaming
//! reader reads the same messages; `recover` makes the file whole.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use record::json::Position;
use record::{recover, topics, LogReader, Message, Options, Recorder};

/// Log time step of the messages, ns (100 Hz).
const STEP_NS: u64 = 10_000_000;

fn checker() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/check_mcap.py")
}

/// Writes `n` positions, one every 10 ms, plus a small frame every 40 ms,
/// to `path`, then abandons the recorder as a killed process would: nothing
/// more is written, not even what the recorder still buffers.
fn write_and_die(path: &Path, n: u64) -> u64 {
    let mut rec = record::create_file(path).expect("create");
    rec.set_epoch_ns(1_700_000_000_000_000_000);
    let mut last = 0;
    for i in 0..n {
        let t = i * STEP_NS;
        if i % 4 == 0 {
            rec.frame_seq(topics::CAMERA_IMAGE, t, i / 4, 8, 4, &[i as u8; 32])
                .expect("frame");
        }
        let p = Position {
            x_um: i as f64,
            y_um: 0.0,
            z_um: 1.0,
        };
        rec.publish(t, &p).expect("position");
        last = t;
    }
    // No finish, no drop: the process is gone.
    std::mem::forget(rec);
    last
}

fn python_stream(path: &Path) -> serde_json::Value {
    let out = Command::new("python3")
        .arg(checker())
        .arg(path)
        .arg("--stream")
        .output()
        .expect("python3 runs (CI installs it with the mcap package)");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "check_mcap.py --stream failed: {stderr}");
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"))
}

#[test]
fn a_killed_recorder_loses_less_than_a_second_and_recover_makes_the_file_whole() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("killed.mcap");
    let n = 1000; // ten seconds of log time
    let last = write_and_die(&path, n);
    let epoch = 1_700_000_000_000_000_000u64;

    // Our reader refuses the file as it is, and says what is readable.
    let err = LogReader::open(&path).expect_err("no footer");
    assert!(err.to_string().contains("truncated MCAP"), "{err}");
    let log = LogReader::open_partial(&path).expect("reads what is there");
    assert!(!log.is_complete());
    let readable = log.summary().message_count;
    let mut last_read = 0;
    let mut count = 0;
    for m in log.messages() {
        let m = m.expect("every readable message decodes");
        last_read = m.t_ns();
        count += 1;
    }
    assert_eq!(count, readable);
    let lost_ns = epoch + last - last_read;
    // The open chunk spans less than a second; the last closed one ends
    // within a second of the last message.
    assert!(
        lost_ns <= 1_000_000_000,
        "the crash lost {lost_ns} ns of log time (more than one second)"
    );
    assert!(readable > 0);

    // The Python streaming reader reads the same messages, then stops at the cut.
    let py = python_stream(&path);
    assert_eq!(py["messages"], readable, "{py}");
    assert_eq!(py["last_log_time"], last_read, "{py}");
    assert_eq!(py["complete"], false, "{py}");

    // recover: a complete, indexed file with exactly those messages.
    let whole = dir.path().join("recovered.mcap");
    let r = recover(&path, &whole).expect("recovers");
    assert_eq!(r.messages, readable);
    assert!(!r.input_complete);
    assert_eq!(r.dropped_chunks, 0);
    assert_eq!(r.log_time_ns.map(|s| s.1), Some(last_read));
    let back = LogReader::open(&whole).expect("the recovered log is complete");
    assert_eq!(back.summary().message_count, readable);
    let frames: Vec<u32> = back
        .messages()
        .filter_map(|m| match m.expect("decodes") {
            Message::Frame(f) => Some(f.seq),
            _ => None,
        })
        .collect();
    // The camera's numbers survive as the frames' sequence.
    assert!(
        frames.iter().enumerate().all(|(i, s)| *s == i as u32),
        "{frames:?}"
    );
    let out = Command::new("python3")
        .arg(checker())
        .arg(&whole)
        .arg("--json")
        .arg("--count")
        .arg(format!(
            "{}={}",
            topics::MANIPULATOR_POSITION,
            back.summary().count(topics::MANIPULATOR_POSITION)
        ))
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "the indexed Python reader refused the recovered log: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn chunks_close_by_log_time_even_when_they_are_small() {
    // A chunk size no message stream of this test reaches: only the span closes chunks.
    let opts = Options {
        chunk_size: 64 << 20,
        ..Options::default()
    };
    let mut rec = Recorder::with_options(std::io::Cursor::new(Vec::new()), opts).expect("recorder");
    for i in 0..500u64 {
        let p = Position {
            x_um: i as f64,
            y_um: 0.0,
            z_um: 0.0,
        };
        rec.publish(i * STEP_NS, &p).expect("position");
    }
    let bytes = rec.finish().expect("finish").into_inner();
    let path = std::env::temp_dir().join(format!("record-span-{}.mcap", std::process::id()));
    std::fs::write(&path, &bytes).expect("write");
    let py = python_stream(&path);
    std::fs::remove_file(&path).ok();
    // 5 s of log time in chunks of at most one second: at least five chunks.
    let chunks = py["chunks"].as_u64().expect("chunks");
    assert!((5..=6).contains(&chunks), "{py}");
    assert_eq!(py["complete"], true);
}

#[test]
fn an_explicit_flush_puts_everything_so_far_on_disk() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("flushed.mcap");
    let mut rec = record::create_file(&path).expect("create");
    rec.log(0, record::Level::Info, "test", "first").expect("log");
    rec.log(1, record::Level::Info, "test", "second").expect("log");
    rec.flush().expect("flush");
    std::mem::forget(rec);
    let log = LogReader::open_partial(&path).expect("reads");
    assert_eq!(log.summary().message_count, 2);
}
