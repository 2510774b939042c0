//! `recover`: a log cut anywhere or with a damaged chunk rewritten into a
//! complete one holding every intact message, in order, with its times.

mod common;

use common::*;
use record::{recover, LogReader, Message, RecordError};

fn messages(log: &LogReader) -> Vec<Message> {
    log.messages().collect::<Result<_, _>>().expect("decodes")
}

#[test]
fn a_log_cut_anywhere_recovers_every_readable_message() {
    let full = small_chunk_bytes();
    let all = messages(&LogReader::from_bytes("full", full.clone()).expect("reads"));
    let dir = tempfile::tempdir().expect("tempdir");
    let (input, output) = (dir.path().join("cut.mcap"), dir.path().join("whole.mcap"));
    let mut kept_counts = Vec::new();
    for cut in (17..full.len()).step_by(97).chain([full.len() - 1, full.len()]) {
        std::fs::write(&input, &full[..cut]).expect("write");
        let partial = LogReader::open_partial(&input).expect("partial");
        let r = recover(&input, &output).expect("recovers");
        assert_eq!(r.messages, partial.summary().message_count, "cut at {cut}");
        // The data section ends with the data-end record just before the summary.
        assert_eq!(r.input_complete, cut >= summary_start(&full), "cut at {cut}");
        let back = LogReader::open(&output).expect("complete");
        let got = messages(&back);
        assert_eq!(
            got.as_slice(),
            &all[..got.len()],
            "cut at {cut}: not a prefix of the log"
        );
        kept_counts.push(r.messages);
    }
    assert_eq!(*kept_counts.last().expect("runs"), all.len() as u64);
    assert!(kept_counts.windows(2).all(|w| w[0] <= w[1]), "{kept_counts:?}");
    assert!(kept_counts.iter().any(|&k| k > 0 && k < all.len() as u64));
}

#[test]
fn a_damaged_chunk_is_skipped_and_the_rest_is_kept() {
    let mut bytes = small_chunk_bytes();
    let all = messages(&LogReader::from_bytes("full", bytes.clone()).expect("reads")).len() as u64;
    // Flip bits in the payload of the third chunk (past its 40-odd byte header).
    let chunks = chunk_offsets(&bytes);
    assert!(chunks.len() > 4, "{chunks:?}");
    let (start, len) = chunks[2];
    assert!(len > 200);
    bytes[start + 120] ^= 0x55;
    let dir = tempfile::tempdir().expect("tempdir");
    let (input, output) = (dir.path().join("damaged.mcap"), dir.path().join("whole.mcap"));
    std::fs::write(&input, &bytes).expect("write");
    assert!(LogReader::open(&input).is_err(), "the damage is seen on opening");
    let r = recover(&input, &output).expect("recovers");
    assert_eq!(r.dropped_chunks, 1, "{r:?}");
    // The summary repeats every channel, so none of the later messages is orphaned.
    assert_eq!(r.orphans, 0, "{r:?}");
    assert!(r.input_complete, "{r:?}");
    assert!(r.messages < all && r.messages + 12 > all, "{r:?} of {all}");
    let back = LogReader::open(&output).expect("complete");
    assert_eq!(back.summary().message_count, r.messages);
}

#[test]
fn recover_refuses_to_overwrite_its_input_and_non_mcap_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("run.mcap");
    std::fs::write(&input, sample_bytes()).expect("write");
    let err = recover(&input, &input).expect_err("same file");
    assert!(matches!(err, RecordError::SameFile { .. }), "{err}");
    assert_eq!(
        std::fs::read(&input).expect("read"),
        sample_bytes(),
        "input untouched"
    );
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap at all").expect("write");
    let err = recover(&junk, &dir.path().join("out.mcap")).expect_err("not mcap");
    assert!(matches!(err, RecordError::NotMcap { .. }), "{err}");
    let err = recover(&dir.path().join("missing.mcap"), &dir.path().join("out.mcap")).expect_err("missing");
    assert!(matches!(err, RecordError::Io { .. }), "{err}");
}

/// (offset, length) of every top-level chunk record.
fn chunk_offsets(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= summary_start(b) {
        let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().expect("8 bytes")) as usize;
        if b[at] == 0x06 {
            out.push((at, len));
        }
        at += 9 + len;
    }
    out
}
