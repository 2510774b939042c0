//! Fuzzes the reply decoder: any bytes, any split, any expectation, any timing.
//! The invariants are `mp285::fuzzing::decoder`'s, which `cargo test` also
//! runs (bounded) over the corpus in `testdata/fuzz/mp285/decoder/`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(why) = mp285::fuzzing::decoder(data) {
        panic!("{why}");
    }
});
