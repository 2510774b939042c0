//! The fuzz harnesses, bounded, in `cargo test`: every input kept under
//! `testdata/fuzz/mp285/{decoder,driver}/` is replayed, then a seeded
//! mutation run (a few seconds) grows new inputs from them. A failing input
//! is written out with its hex; add it to the corpus with the fix.

use mp285::codec::{encode_position_reply, CR};
use mp285::fuzzing;
use mp285::Status;

/// Bytes that matter to the protocol, preferred when a byte is inserted.
const INTERESTING: [u8; 8] = [CR, b'0', b'4', b'8', b'?', 0x03, 0x00, 0xff];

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

/// A harness: what it achieved (replies decoded, moves sent), or the broken invariant.
type Harness = fn(&[u8]) -> Result<usize, String>;

/// Replays `testdata/fuzz/mp285/<target>/`, then mutates; returns how many
/// mutated inputs achieved something.
fn run(target: &str, h: Harness, iterations: usize, seeds: Vec<Vec<u8>>) -> usize {
    let tokens: Vec<&[u8]> = INTERESTING.iter().map(std::slice::from_ref).collect();
    fuzzkit::Campaign::new(&format!("mp285/{target}"))
        .max_len(512)
        .tokens(&tokens)
        .run(|b| h(b).map(|n| n > 0), iterations, seeds)
        .productive
}

#[test]
fn the_decoder_survives_its_corpus_and_mutations_of_it() {
    let seeds = reply_seeds();
    for s in &seeds {
        assert_eq!(
            fuzzing::decoder(s).map(|n| n > 0),
            Ok(true),
            "seed {}",
            fuzzkit::hex(s)
        );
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
