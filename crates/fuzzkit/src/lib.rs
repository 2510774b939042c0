//! Bounded fuzz runs inside `cargo test`: every input kept under
//! `testdata/fuzz/<target>/` is replayed, then a seeded mutation run grows
//! new inputs from it. A broken invariant or a panic fails the test naming
//! the input, and the input is written out with its hex so that it can join
//! the corpus with its fix. [`Watch`] remembers the largest allocation, for
//! harnesses that promise none beyond a limit.
//!
//! No I/O beyond reading the corpus and writing a failing input; no clock:
//! the same run on every machine.
//!
//! ```
//! // Ok(true): the input got somewhere; Ok(false): refused cleanly; Err: a broken invariant.
//! let out = fuzzkit::Campaign::new("rigfile")
//!     .tokens(&[b"[", b"]"])
//!     .run(|bytes| Ok(std::str::from_utf8(bytes).is_ok()), 100, vec![b"[camera]\n".to_vec()]);
//! assert!(out.corpus > 0 && out.productive > 0);
//! ```
#![warn(missing_docs)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// What a harness made of one input: `Ok(true)` when it got somewhere
/// (parsed, decoded), `Ok(false)` when it was refused cleanly, `Err` with
/// the broken invariant.
pub type Verdict = Result<bool, String>;

/// A target's corpus and the settings of its mutation run.
#[derive(Debug, Clone)]
pub struct Campaign {
    target: String,
    dir: PathBuf,
    max_len: usize,
    tokens: Vec<Vec<u8>>,
    seed: u64,
}

/// The counts of a finished run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// Corpus files replayed.
    pub corpus: usize,
    /// Mutated inputs tried.
    pub mutations: usize,
    /// Mutated inputs the harness got somewhere with.
    pub productive: usize,
}

impl Campaign {
    /// The campaign of `target`, its corpus in `testdata/fuzz/<target>/` of the workspace.
    pub fn new(target: &str) -> Self {
        Self {
            target: target.to_string(),
            dir: Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../testdata/fuzz")
                .join(target),
            max_len: 4096,
            tokens: Vec::new(),
            seed: 0x5EED_F022_0000_0001,
        }
    }

    /// Mutated inputs are cut to this many bytes.
    pub fn max_len(mut self, n: usize) -> Self {
        self.max_len = n.max(1);
        self
    }

    /// Byte strings that matter to the format, preferred when something is inserted.
    pub fn tokens(mut self, tokens: &[&[u8]]) -> Self {
        self.tokens = tokens.iter().map(|t| t.to_vec()).collect();
        self
    }

    /// The corpus directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The corpus: every file of the directory, by name.
    ///
    /// # Panics
    /// When the directory or a file cannot be read (a broken checkout).
    pub fn corpus(&self) -> Vec<(String, Vec<u8>)> {
        let dir = &self.dir;
        let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|f| {
                let p = f.unwrap_or_else(|e| panic!("{}: {e}", dir.display())).path();
                let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                (p.display().to_string(), bytes)
            })
            .collect();
        out.sort();
        out
    }

    /// Replays the corpus, then runs `iterations` mutations of it and of `seeds`.
    ///
    /// `FUZZKIT_ITERATIONS` and `FUZZKIT_SEED` in the environment override
    /// the count and the generator's seed, for a longer or a different run
    /// by hand; CI runs the committed count and seed.
    ///
    /// # Panics
    /// On the first input that breaks an invariant or panics, naming it and
    /// where its bytes were written; when the corpus is empty.
    pub fn run(&self, harness: impl Fn(&[u8]) -> Verdict, iterations: usize, seeds: Vec<Vec<u8>>) -> Outcome {
        let kept = self.corpus();
        assert!(!kept.is_empty(), "the {} corpus is empty", self.target);
        for (name, input) in &kept {
            self.check(name, &harness, input);
        }
        let corpus = kept.len();
        let mut pool: Vec<Vec<u8>> = kept.into_iter().map(|(_, b)| b).collect();
        pool.extend(seeds);
        let from_env = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
        let iterations = from_env("FUZZKIT_ITERATIONS").map_or(iterations, |n| n as usize);
        let mut rng = Rng(from_env("FUZZKIT_SEED").map_or(self.seed, |s| s | 1));
        let mut productive = 0;
        for i in 0..iterations {
            let a = rng.below(pool.len());
            let b = rng.below(pool.len());
            let input = self.mutate(&mut rng, &pool[a], &pool[b]);
            if self.check(&format!("mutation {i}"), &harness, &input) {
                productive += 1;
                // Children that still get somewhere join the pool, so edits accumulate.
                if i % 8 == 0 && pool.len() < 512 {
                    pool.push(input);
                }
            }
        }
        Outcome {
            corpus,
            mutations: iterations,
            productive,
        }
    }

    /// Runs the harness on one input; a broken invariant or a panic fails, keeping the input.
    fn check(&self, name: &str, harness: &impl Fn(&[u8]) -> Verdict, input: &[u8]) -> bool {
        let why = match catch_unwind(AssertUnwindSafe(|| harness(input))) {
            Ok(Ok(got_somewhere)) => return got_somewhere,
            Ok(Err(why)) => why,
            Err(p) => format!(
                "panic: {}",
                p.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default()
            ),
        };
        let keep = std::env::temp_dir().join(format!(
            "fuzz-{}-{}",
            self.target.replace('/', "-"),
            hex(&input[..input.len().min(8)])
        ));
        let _ = std::fs::write(&keep, input);
        panic!(
            "{} harness, input {name}: {why}\ninput (hex) {}\nwritten to {} (add it to {})",
            self.target,
            hex(input),
            keep.display(),
            self.dir.display()
        );
    }

    /// One to four random edits of `input`, sometimes spliced with `other`.
    fn mutate(&self, rng: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let mut v = input.to_vec();
        for _ in 0..1 + rng.below(4) {
            let at = rng.below(v.len() + 1);
            match rng.below(8) {
                0 if !v.is_empty() => {
                    let i = at.min(v.len() - 1);
                    v[i] ^= 1 << rng.below(8);
                }
                1 if !v.is_empty() => {
                    let i = at.min(v.len() - 1);
                    v[i] = rng.next() as u8;
                }
                2 if !self.tokens.is_empty() => {
                    let t = &self.tokens[rng.below(self.tokens.len())];
                    v.splice(at..at, t.iter().copied());
                }
                3 if at < v.len() => {
                    let n = 1 + rng.below(16).min(v.len() - at - 1);
                    v.drain(at..at + n);
                }
                4 if at < v.len() => {
                    let n = 1 + rng.below(64).min(v.len() - at - 1);
                    let piece = v[at..at + n].to_vec();
                    let to = rng.below(v.len() + 1);
                    v.splice(to..to, piece);
                }
                5 if !other.is_empty() => {
                    let from = rng.below(other.len());
                    let n = 1 + rng.below(other.len() - from);
                    v.splice(at..at, other[from..from + n.min(256)].iter().copied());
                }
                6 => v.truncate(at),
                7 if v.len() >= at + 4 => {
                    // A length or size field that claims something extreme.
                    let big = [u32::MAX, 0x7FFF_FFFF, 1 << 16, 0, 20_000][rng.below(5)];
                    v[at..at + 4].copy_from_slice(&big.to_be_bytes());
                }
                _ => v.insert(at, rng.next() as u8),
            }
        }
        v.truncate(self.max_len);
        v
    }
}

/// Lower-case hex of `b`.
pub fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// A seeded xorshift: the same run on every machine.
#[derive(Debug, Clone)]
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

/// The system allocator, remembering the largest single request since
/// [`Watch::reset`]. Install it in a test binary with
/// `#[global_allocator] static A: fuzzkit::Watch = fuzzkit::Watch;`.
#[derive(Debug, Clone, Copy)]
pub struct Watch;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

impl Watch {
    /// Forgets the requests so far.
    pub fn reset() {
        LARGEST.store(0, Ordering::Relaxed);
    }

    /// The largest request since the last reset, bytes.
    pub fn largest() -> usize {
        LARGEST.load(Ordering::Relaxed)
    }
}

// SAFETY: every call is passed on unchanged to the system allocator; only
// the requested sizes are looked at.
unsafe impl GlobalAlloc for Watch {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), Ordering::Relaxed);
        // SAFETY: the caller's contract is System's.
        unsafe { System.alloc(l) }
    }

    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(l) }
    }

    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(p, l) }
    }

    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LARGEST.fetch_max(new, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(p, l, new) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_are_the_same_every_run_and_stay_within_the_length() {
        let c = Campaign::new("none").max_len(64).tokens(&[b"[", b"]"]);
        let (mut a, mut b) = (Rng(7), Rng(7));
        for _ in 0..200 {
            let x = c.mutate(&mut a, b"[camera]\nfps = 25\n", b"other");
            assert_eq!(x, c.mutate(&mut b, b"[camera]\nfps = 25\n", b"other"));
            assert!(x.len() <= 64);
        }
    }

    #[test]
    #[should_panic(expected = "panic: boom")]
    fn a_panicking_harness_fails_naming_the_input() {
        Campaign::new("none").check("x", &|_: &[u8]| -> Verdict { panic!("boom") }, b"abc");
    }
}
