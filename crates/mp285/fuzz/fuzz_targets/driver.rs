//! Fuzzes the driver against a controller that says anything: no move outside
//! the envelope, none repeated. The invariants are `mp285::fuzzing::driver`'s,
//! which `cargo test` also runs (bounded) over `testdata/fuzz/mp285/driver/`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(why) = mp285::fuzzing::driver(data) {
        panic!("{why}");
    }
});
