//! Criterion benchmarks of the pixel kernels alone, on a 1280x1024 synth frame,
//! for quick iteration inside this crate (`cargo bench -p vision --bench kernels`);
//! `benches/vision.rs` at the top level times the same kernels next to OpenCV.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use vision::{ImageView, Thresholder};

const W: usize = 1280;
const H: usize = 1024;

fn frame() -> Vec<u8> {
    let opts = synth::SceneOptions {
        embryos: 2,
        ..synth::SceneOptions::default()
    };
    let scene = synth::Scene::random(7, &opts);
    let mut out = Vec::new();
    synth::render(&scene, 0.0, &mut out);
    out
}

fn benches(c: &mut Criterion) {
    let data = frame();
    let view = ImageView::packed(&data, W, H).expect("frame fits");
    let mut g = c.benchmark_group("kernels");
    g.bench_function("brenner", |b| b.iter(|| vision::brenner(black_box(&view))));
    g.bench_function("normvar", |b| {
        b.iter(|| vision::normalized_variance(black_box(&view)))
    });
    let mut out = vec![0u8; W * H];
    let mut th = Thresholder::new();
    for block in [7usize, 47, 99] {
        g.bench_function(format!("threshold_b{block}"), |b| {
            b.iter(|| {
                th.apply_into(black_box(&view), block, 5.0, &mut out)
                    .expect("valid block")
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = kernel_benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    targets = benches
}
criterion_main!(kernel_benches);
