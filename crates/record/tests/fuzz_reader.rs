//! A short, bounded, deterministic fuzz run over the MCAP reader and
//! `recover` (six thousand mutated logs, a few seconds): no input may
//! panic, and no single allocation may be much larger than the input, since
//! every length is checked against the file before anything is allocated.
//!
//! Every file under `testdata/fuzz/mcap/` is run first; an input that fails
//! is written there (named by its CRC) so it stays in the corpus.

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use record::{recover, LogReader};

/// The system allocator, remembering the largest single request.
#[global_allocator]
static ALLOCATOR: fuzzkit::Watch = fuzzkit::Watch;

/// xorshift64*: a seeded, dependency-free source of mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One mutation of `b`: bit flips, byte stores, lying lengths, cuts, splices.
fn mutate(rng: &mut Rng, b: &mut Vec<u8>) {
    for _ in 0..1 + rng.below(3) {
        let at = rng.below(b.len());
        match rng.below(6) {
            0 => b[at] ^= 1 << rng.below(8),
            1 => b[at] = rng.next() as u8,
            2 => {
                // A length field that claims far more than there is.
                let v = [u64::MAX, 1 << 32, 1 << 40, u32::MAX as u64, rng.next()][rng.below(5)];
                for (i, byte) in v.to_le_bytes().iter().enumerate().take(b.len() - at) {
                    b[at + i] = *byte;
                }
            }
            3 => b.truncate(at.max(1)),
            4 => {
                let n = rng.below(64).min(b.len() - at);
                let piece: Vec<u8> = b[at..at + n].to_vec();
                let to = rng.below(b.len());
                b.splice(to..to, piece);
            }
            _ => {
                let n = rng.below(16).min(b.len() - at);
                b.drain(at..at + n);
            }
        }
        if b.is_empty() {
            b.push(0);
        }
    }
}

/// Reads `bytes` every way there is; the largest allocation it made.
fn exercise(bytes: &[u8], scratch: &Path, with_recover: bool) -> usize {
    fuzzkit::Watch::reset();
    if let Ok(log) = LogReader::from_bytes("fuzz.mcap", bytes.to_vec()) {
        for m in log.messages() {
            if m.is_err() {
                break;
            }
        }
    }
    if let Ok(log) = LogReader::from_bytes_partial("fuzz.mcap", bytes.to_vec()) {
        let _ = log.summary().message_count;
        for m in log.messages() {
            if m.is_err() {
                break;
            }
        }
    }
    if with_recover {
        let input = scratch.join("in.mcap");
        if std::fs::write(&input, bytes).is_ok() {
            if let Ok(r) = recover(&input, &scratch.join("out.mcap")) {
                let _ = LogReader::open(scratch.join("out.mcap"))
                    .unwrap_or_else(|e| panic!("recover wrote a log that does not open: {e} ({r:?})"));
            }
        }
    }
    fuzzkit::Watch::largest()
}

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/fuzz/mcap")
}

/// The sample logs, plus the same without their footer, so the scan of a
/// partial file (which reads every record) is reached past the CRC checks.
fn seeds() -> Vec<Vec<u8>> {
    let mut seeds = vec![common::sample_bytes(), common::small_chunk_bytes()];
    let plain = {
        let opts = record::Options {
            zstd: false,
            chunk_size: 700,
            ..Default::default()
        };
        let mut rec =
            record::Recorder::with_options(std::io::Cursor::new(Vec::new()), opts).expect("recorder");
        common::write_sample(&mut rec);
        rec.finish().expect("finish").into_inner()
    };
    seeds.push(plain);
    let cut: Vec<Vec<u8>> = seeds.iter().map(|s| s[..s.len() - 37].to_vec()).collect();
    seeds.extend(cut);
    let mut files: Vec<_> = std::fs::read_dir(corpus_dir())
        .expect("testdata/fuzz/mcap exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    seeds.extend(files.iter().map(|p| std::fs::read(p).expect("corpus file reads")));
    seeds
}

#[test]
fn mutated_logs_never_panic_nor_allocate_beyond_their_size() {
    let scratch = tempfile::tempdir().expect("tempdir");
    let seeds = seeds();
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut failures = Vec::new();
    // Readers keep a few fixed buffers (a 1 MiB CRC block, a 256 KiB file
    // buffer); anything sized from the input stays within a small multiple
    // of it.
    let allowed = |len: usize| (2 << 20) + 64 * len;
    let run = |input: Vec<u8>, with_recover: bool, failures: &mut Vec<String>| {
        let r = catch_unwind(AssertUnwindSafe(|| {
            exercise(&input, scratch.path(), with_recover)
        }));
        let why = match r {
            // The watch sees the reader's own copy of the input, at least.
            Ok(largest) if largest < input.len() => format!("the allocation watch saw only {largest} bytes"),
            Ok(largest) if largest <= allowed(input.len()) => return,
            Ok(largest) => format!(
                "allocated {largest} bytes at once for a {}-byte input",
                input.len()
            ),
            Err(p) => p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default(),
        };
        let kept = corpus_dir().join(format!("crash-{:08x}.mcap", crc32fast::hash(&input)));
        let _ = std::fs::write(&kept, &input);
        failures.push(format!("{}: {why}", kept.display()));
    };
    for s in &seeds {
        run(s.clone(), true, &mut failures);
    }
    for i in 0..6_000 {
        let mut b = seeds[rng.below(seeds.len())].clone();
        mutate(&mut rng, &mut b);
        run(b, i % 16 == 0, &mut failures);
    }
    assert!(
        failures.is_empty(),
        "inputs that fail, kept in the corpus:\n{}",
        failures.join("\n")
    );
}
