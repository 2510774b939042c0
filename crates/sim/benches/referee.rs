//! What the referee costs: the check of one move's path against the dish.

use criterion::{criterion_group, criterion_main, Criterion};
use sim::contact::{check_path, samples_for, Body, Mover, Pose, Shaft};
use synth::EmbryoSpec;

/// A 1.2 mm embryo at dish `(x, y)`, its centre at height 0.
fn embryo(id: usize, x: f64, y: f64) -> Body {
    Body::of_spec(id, &EmbryoSpec::typical((0.0, 0.0), 1.0), [x, y], 0.0, 1.0)
}

/// A move of `len` um along x at height `z`, sampled as the world samples it.
fn path(len: f64, z: f64) -> Vec<Pose> {
    let n = samples_for(len);
    (0..n)
        .map(|k| {
            let p = [1800.0 - len * k as f64 / (n - 1) as f64, 650.0, z];
            Pose {
                t_ns: k as u64,
                manipulator_um: p,
                tip: p,
            }
        })
        .collect()
}

fn check(c: &mut Criterion) {
    // A field of a touching pair and a partial neighbour, and the next field's embryos.
    let dish = [
        embryo(0, 0.0, 0.0),
        embryo(1, 1180.0, 100.0),
        embryo(2, -200.0, -1500.0),
        embryo(3, 3000.0, 0.0),
        embryo(4, 6000.0, 0.0),
    ];
    let shaft = Shaft::new(0.0, 30.0);
    let mut out = Vec::new();
    for (name, z) in [
        ("1 mm move in the embryos' plane", 0.0),
        ("1 mm move 800 um up", 800.0),
    ] {
        let poses = path(1000.0, z);
        c.bench_function(name, |b| {
            b.iter(|| {
                out.clear();
                check_path(
                    std::hint::black_box(&poses),
                    &dish,
                    &shaft,
                    Mover::Manipulator,
                    &mut out,
                );
                out.len()
            })
        });
    }
}

criterion_group!(benches, check);
criterion_main!(benches);
