//! Prints how many bytes a logged 1280x1024 synthetic frame takes after
//! zstd, for the default options and a few other levels, and a whole
//! simulated-minute estimate at 30 frames/s.
//!
//! `cargo run --release -p record --example log_size`

use record::{topics, Options, Recorder};

fn main() -> Result<(), record::RecordError> {
    let (w, h, n) = (1280u32, 1024u32, 30u64);
    for pipette in [false, true] {
        let opts = synth::SceneOptions {
            pipette,
            ..Default::default()
        };
        let mut renderer = synth::Renderer::new(synth::Scene::random(7, &opts));
        let frames: Vec<Vec<u8>> = (0..n)
            .map(|i| {
                let mut px = Vec::new();
                // A focus sweep: sharp and blurred frames both occur in a run.
                renderer.render((i as f64 - 15.0) * 20.0, i, &mut px);
                px
            })
            .collect();
        for (label, opts) in [
            (
                "stored",
                Options {
                    zstd: false,
                    ..Options::default()
                },
            ),
            ("zstd 1 (default)", Options::default()),
            (
                "zstd 3",
                Options {
                    zstd_level: 3,
                    ..Options::default()
                },
            ),
            (
                "zstd 9",
                Options {
                    zstd_level: 9,
                    ..Options::default()
                },
            ),
        ] {
            let mut rec = Recorder::with_options(std::io::Cursor::new(Vec::new()), opts)?;
            for (i, px) in frames.iter().enumerate() {
                rec.frame(topics::CAMERA_IMAGE, i as u64 * 33_333_333, w, h, px)?;
            }
            let len = rec.finish()?.into_inner().len() as u64;
            let per_frame = len / n;
            println!(
                "pipette={pipette:<5} {label:<17} {per_frame:>8} bytes/frame ({:.1}% of raw), {:.0} MB per minute at 30 fps",
                100.0 * per_frame as f64 / f64::from(w * h),
                per_frame as f64 * 30.0 * 60.0 / 1e6
            );
        }
    }
    Ok(())
}
