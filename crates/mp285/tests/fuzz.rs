//! The fuzz harnesses, bounded, in `cargo test`: every input kept under
//! `testdata/fuzz/mp285/{decoder,driver}/` is replayed, then a seeded
//! mutation run (a few seconds) grows new inputs from them. A failing input
//! is written out with its hex; add it to the corpus with the fix.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use mp285::codec::{encode_position_reply, CR};
use mp285::fuzzing;
use mp285::Status;

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../testdata/fuzz/mp285")
        .join(target)
}

fn corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = corpus_dir(target);
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|f| {
            let p = f.unwrap_or_else(|e| panic!("{e}")).path();
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p.display().to_string(), bytes)
        })
        .collect();
    out.sort();
    out
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// A harness: what it achieved (replies decoded, moves sent), or the broken invariant.
type Harness = fn(&[u8]) -> Result<usize, String>;

/// Runs `h` on `input`; a broken invariant or a panic fails the test, naming the input.
fn check(name: &str, target: &str, h: Harness, input: &[u8]) -> usize {
    let r = catch_unwind(AssertUnwindSafe(|| h(input)));
    let why = match r {
        Ok(Ok(n)) => return n,
        Ok(Err(why)) => why,
        Err(p) => format!(
            "panic: {}",
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        ),
    };
    let keep = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("mp285-{target}-{}", hex(&input[..input.len().min(8)])));
    let _ = std::fs::write(&keep, input);
    panic!(
        "{target} harness, input {name}: {why}\ninput (hex) {}\nwritten to {} (add it to {})",
        hex(input),
        keep.display(),
        corpus_dir(target).display()
    );
}

/// A seeded xorshift: the same run on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Bytes that matter to the protocol, preferred when a byte is inserted.
const INTERESTING: [u8; 8] = [CR, b'0', b'4', b'8', b'?', 0x03, 0x00, 0xff];

/// One random edit of `input`, sometimes spliced with `other`.
fn mutate(rng: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(v.len() + 1);
        match rng.below(7) {
            0 if !v.is_empty() => {
                let i = at.min(v.len() - 1);
                v[i] ^= 1 << rng.below(8);
            }
            1 if !v.is_empty() => {
                let i = at.min(v.len() - 1);
                v[i] = rng.next() as u8;
            }
            2 => v.insert(at, INTERESTING[rng.below(INTERESTING.len())]),
            3 if at < v.len() => {
                let n = 1 + rng.below(4).min(v.len() - at - 1);
                v.drain(at..at + n);
            }
            4 if at < v.len() => {
                let n = 1 + rng.below(16).min(v.len() - at - 1);
                let piece = v[at..at + n].to_vec();
                v.splice(at..at, piece);
            }
            5 if !other.is_empty() => {
                let from = rng.below(other.len());
                let n = 1 + rng.below(other.len() - from);
                v.splice(at..at, other[from..from + n].iter().copied());
            }
            6 => v.truncate(at),
            // An arm whose input was too short: insert instead.
            _ => v.insert(at, rng.next() as u8),
        }
    }
    v.truncate(512);
    v
}

/// Valid replies and the ambiguous error-or-block start, as wire bytes, each
/// with the control bytes whose first expectation (byte 0 mod 3: position,
/// status, done) fits it, at several splits and timings.
fn reply_seeds() -> Vec<Vec<u8>> {
    let mut pos = Vec::new();
    encode_position_reply([2500, -1250, 0x0D34], &mut pos);
    let mut status = Status::typical().to_bytes().to_vec();
    status.push(CR);
    let mut ambiguous = vec![b'4', CR];
    ambiguous.extend_from_slice(&pos[2..]);
    let replies = [
        (pos, [3u8, 48, 102]),
        (ambiguous, [0, 60, 201]),
        (status, [1, 13, 205]),
        (vec![CR], [2, 17, 200]),
        (vec![b'8', CR], [5, 38, 98]),
    ];
    replies
        .iter()
        .flat_map(|(r, ctls)| ctls.map(|c| [vec![c], r.clone(), r.clone()].concat()))
        .collect()
}

/// Replays the corpus, then mutates; returns how many mutated inputs achieved something.
fn run(target: &str, h: Harness, iterations: usize, seeds: Vec<Vec<u8>>) -> usize {
    let kept = corpus(target);
    assert!(!kept.is_empty(), "the {target} corpus is empty");
    for (name, input) in &kept {
        check(name, target, h, input);
    }
    let mut productive = 0;
    let mut pool: Vec<Vec<u8>> = kept.into_iter().map(|(_, b)| b).collect();
    pool.extend(seeds);
    let mut rng = Rng(0x2850_2850_2850_2851);
    for i in 0..iterations {
        let a = rng.below(pool.len());
        let b = rng.below(pool.len());
        let input = mutate(&mut rng, &pool[a], &pool[b]);
        if check(&format!("mutation {i}"), target, h, &input) > 0 {
            productive += 1;
            // Keep some children that still get somewhere, so that edits accumulate.
            if i % 8 == 0 && pool.len() < 512 {
                pool.push(input);
            }
        }
    }
    productive
}

#[test]
fn the_decoder_survives_its_corpus_and_mutations_of_it() {
    let seeds = reply_seeds();
    for s in &seeds {
        assert_eq!(fuzzing::decoder(s).map(|n| n > 0), Ok(true), "seed {}", hex(s));
    }
    let n = 200_000;
    let productive = run("decoder", fuzzing::decoder, n, seeds);
    // Mutations of valid replies must mostly still decode something, or the run tests little.
    assert!(
        productive > n / 4,
        "only {productive} of {n} inputs decoded a reply"
    );
    eprintln!("decoder: {productive} of {n} inputs decoded a reply");
}

#[test]
fn the_driver_never_commands_outside_the_envelope_whatever_it_hears() {
    // Bytes 0-1 pick chunks and targets; then a plausible conversation:
    // status, CR for `a`, a position, CR for the move, a position.
    let mut talk = Vec::new();
    let mut status = Status::typical().to_bytes().to_vec();
    status.push(CR);
    talk.extend_from_slice(&status);
    talk.push(CR);
    encode_position_reply([0, 0, 0], &mut talk);
    talk.push(CR);
    encode_position_reply([2500, 0, 2500], &mut talk);
    let seeds = [3u8, 9, 77]
        .iter()
        .map(|&s| [vec![7, s], talk.clone(), talk.clone()].concat())
        .collect();
    let n = 10_000;
    let productive = run("driver", fuzzing::driver, n, seeds);
    assert!(productive > n / 5, "only {productive} of {n} runs reached a move");
    eprintln!("driver: {productive} of {n} runs sent a move");
}
