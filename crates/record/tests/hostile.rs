//! Files whose lengths lie: every length is checked against its record and
//! the file before anything is allocated, so each is a clear error naming
//! the byte and the reason (never an abort under a memory cap, never a
//! panic), from `open`, `open_partial` and `recover` alike.

#[path = "common/craft.rs"]
mod craft;

use record::{recover, LogReader, RecordError};

#[test]
fn lying_lengths_are_clear_errors_not_allocations() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (name, bytes, words) in craft::hostile() {
        let err = LogReader::from_bytes(name, bytes.clone()).expect_err(name);
        let text = err.to_string();
        assert!(matches!(err, RecordError::Corrupt { .. }), "{name}: {text}");
        assert!(text.starts_with(&format!("{name}: corrupt MCAP")), "{text}");
        assert!(text.contains(words), "{name}: {text} lacks {words:?}");
        assert!(text.contains("byte"), "{name}: {text} names no byte");

        // Without its footer the same file is read as far as it is whole.
        let cut = &bytes[..bytes.len() - 37];
        let log = LogReader::from_bytes_partial(name, cut.to_vec()).expect(name);
        assert!(!log.is_complete());
        let n = log.messages().filter(|m| m.is_ok()).count() as u64;
        assert!(n <= log.summary().message_count.max(1), "{name}");

        let path = dir.path().join(name);
        std::fs::write(&path, &bytes).expect("write");
        let out = dir.path().join(format!("{name}.recovered"));
        let r = recover(&path, &out).expect(name);
        assert!(LogReader::open(&out).is_ok(), "{name}: recovered file opens");
        assert!(r.messages <= 1, "{name}: {r:?}");
    }
}

#[test]
fn the_kept_corpus_holds_every_hostile_file() {
    // The crafted files are kept under testdata/fuzz/mcap/ so the fuzz run
    // starts from them; this keeps the copies honest.
    let corpus = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/fuzz/mcap");
    for (name, bytes, _) in craft::hostile() {
        let path = corpus.join(name);
        if std::env::var_os("RECORD_WRITE_CORPUS").is_some() {
            std::fs::write(&path, &bytes).expect("write corpus");
        }
        let kept = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "{}: {e} (RECORD_WRITE_CORPUS=1 cargo test -p record --test hostile writes it)",
                path.display()
            )
        });
        assert!(kept == bytes, "{} differs from its recipe", path.display());
    }
}
