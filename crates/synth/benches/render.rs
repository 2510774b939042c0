//! How fast the synthetic microscope makes 1280 x 1024 frames: building a
//! field (shading the sharp sample), a frame at a new focus (blur), and a
//! frame at the same focus (light, pipette, noise only).

use criterion::{criterion_group, criterion_main, Criterion};
use synth::{Renderer, Scene, SceneOptions};

fn scene() -> Scene {
    let opts = SceneOptions {
        embryos: 2,
        touching: true,
        partial_neighbours: true,
        max_gradient_ratio: 3.0,
        max_vignetting: 0.3,
        glass_edge_probability: 1.0,
        max_shadows: 3,
        pipette: true,
        ..SceneOptions::default()
    };
    Scene::random(1, &opts)
}

fn bench(c: &mut Criterion) {
    let s = scene();
    c.bench_function("field build 1280x1024 (shade sharp sample)", |b| {
        b.iter(|| Renderer::new(std::hint::black_box(s.clone())))
    });
    let mut r = Renderer::new(s);
    let mut out = Vec::new();
    let mut z = 0.0;
    c.bench_function("frame at a new defocus (blur + composite)", |b| {
        b.iter(|| {
            z += 7.25;
            if z > 600.0 {
                z = -600.0;
            }
            r.render(z, 0, &mut out);
        })
    });
    let mut n = 0u64;
    c.bench_function("frame at the same defocus (composite + noise)", |b| {
        b.iter(|| {
            n += 1;
            r.render(100.0, n, &mut out);
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
