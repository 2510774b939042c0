//! Fuzzes the reply decoder: any bytes, any split, any expectation, any timing.
//! It must never panic, and a position it yields must be 12 bytes + CR that
//! were in the input.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mp285::codec::CR;
use mp285::{Decoder, Expect, Reply};

fuzz_target!(|data: &[u8]| {
    let Some((&ctl, bytes)) = data.split_first() else { return };
    let mut d = Decoder::new();
    let mut t = 0u64;
    let mut k = u32::from(ctl);
    for chunk in bytes.chunks(usize::from(ctl % 17) + 1) {
        if d.expected().is_none() {
            d.expect(match k % 3 {
                0 => Expect::Position,
                1 => Expect::Status,
                _ => Expect::Done,
            });
            k = k.wrapping_mul(7).wrapping_add(1);
        }
        d.handle_bytes(t, chunk);
        t += u64::from(ctl) * 1_000_000;
        d.handle_timeout(t);
        while let Some(r) = d.poll_reply() {
            if let Ok(Reply::Position(p)) = r {
                let mut want = Vec::new();
                for v in p {
                    want.extend_from_slice(&v.to_le_bytes());
                }
                want.push(CR);
                assert!(bytes.windows(13).any(|w| w == want.as_slice()), "invented position {p:?}");
            }
        }
    }
});
