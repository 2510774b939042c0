//! How fast the codec and the in-memory simulation run (the simulated rig
//! makes one driver round trip per servo step).

use clock::SimClock;
use criterion::{criterion_group, criterion_main, Criterion};
use mp285::codec::encode_position_reply;
use mp285::sim::{in_memory, SimConfig};
use mp285::{Decoder, Expect};

fn decode_position(c: &mut Criterion) {
    let mut bytes = Vec::new();
    encode_position_reply([123_456, -7_890, 42], &mut bytes);
    c.bench_function("decode position reply", |b| {
        let mut d = Decoder::new();
        b.iter(|| {
            d.expect(Expect::Position);
            d.handle_bytes(0, std::hint::black_box(&bytes));
            d.poll_reply()
        })
    });
}

fn sim_round_trips(c: &mut Criterion) {
    let Ok((mut arm, _sim)) = in_memory(SimClock::new(), SimConfig::default()) else {
        return;
    };
    let mut x = 0.0;
    c.bench_function("in-memory move 10 um + verify", |b| {
        b.iter(|| {
            x = if x > 1000.0 { 0.0 } else { x + 10.0 };
            arm.move_to_um([x, 0.0, 0.0])
        })
    });
    c.bench_function("in-memory position read", |b| b.iter(|| arm.position_um()));
}

criterion_group!(benches, decode_position, sim_round_trips);
criterion_main!(benches);
