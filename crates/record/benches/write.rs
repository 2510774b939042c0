//! Write and read speed of camera frames: a 1280x1024 synthetic microscope
//! frame (crate `synth`, one embryo and the pipette, sensor noise) logged as
//! `foxglove.RawImage` through zstd, at the default level and at level 3.
//!
//! `cargo bench -p record --bench write`; the bytes per frame are printed by
//! `cargo run --release -p record --example log_size`.

use std::io::{Seek, SeekFrom, Write};

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use record::{topics, LogReader, Options, Recorder};

/// A writer that keeps nothing: it only tracks the position, so an
/// endless benchmark does not fill memory.
struct Discard {
    pos: u64,
    len: u64,
}

impl Write for Discard {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.pos += buf.len() as u64;
        self.len = self.len.max(self.pos);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Discard {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = match to {
            SeekFrom::Start(p) => p,
            SeekFrom::End(d) => self.len.saturating_add_signed(d),
            SeekFrom::Current(d) => self.pos.saturating_add_signed(d),
        };
        Ok(self.pos)
    }
}

/// Eight noisy frames of one scene, as a camera would deliver them.
fn frames() -> Vec<Vec<u8>> {
    let opts = synth::SceneOptions {
        pipette: true,
        ..Default::default()
    };
    let mut renderer = synth::Renderer::new(synth::Scene::random(42, &opts));
    (0..8)
        .map(|i| {
            let mut px = Vec::new();
            renderer.render(0.0, i, &mut px);
            px
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let (w, h) = (1280, 1024);
    let mut g = c.benchmark_group("record");
    g.throughput(Throughput::Bytes((w * h) as u64));
    for (name, level) in [("frame_zstd1", 1), ("frame_zstd3", 3)] {
        let opts = Options {
            zstd_level: level,
            ..Options::default()
        };
        let mut rec = Recorder::with_options(Discard { pos: 0, len: 0 }, opts).expect("recorder");
        let mut i = 0u64;
        g.bench_function(name, |b| {
            b.iter(|| {
                let px = &frames[(i % 8) as usize];
                rec.frame(topics::CAMERA_IMAGE, i * 33_000_000, w, h, px)
                    .expect("frame");
                i += 1;
            })
        });
    }
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    for (i, px) in frames.iter().enumerate() {
        rec.frame(topics::CAMERA_IMAGE, i as u64, w, h, px)
            .expect("frame");
    }
    let bytes = rec.finish().expect("finish").into_inner();
    g.throughput(Throughput::Bytes((w * h * 8) as u64));
    g.bench_function("open_and_read_8_frames", |b| {
        b.iter_batched(
            || bytes.clone(),
            |bytes| {
                let log = LogReader::from_bytes("bench.mcap", bytes).expect("reads");
                let mut pixels = 0;
                for m in log.messages() {
                    if let record::Message::Frame(f) = m.expect("decodes") {
                        pixels += f.data.len();
                    }
                }
                pixels
            },
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
