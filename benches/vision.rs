//! Criterion benchmarks of the vision crate on 1280x1024 frames, one core:
//! focus metrics, adaptive threshold at three block sizes, the paper's
//! Table 2 (the three metrics over a 23-frame focus series), detection (the
//! fast default and the paper's loop), and the tip finder (full frame and
//! tracked) on a `synth` frame and on an independent `altsim` frame.
//!
//! The frames are rendered from fixed seeds and also written as PNG to
//! `<target>/bench-frames/` (with the templates and loop settings), so that
//! `benches/opencv_peer.py` times OpenCV on exactly the same pixels, in the
//! same run as the binary's own `--repeat` timings.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use vision::{
    DetectConfig, DetectMethod, Detector, FocusMetric, ImageView, Thresholder, TipFinder, TipTemplate,
};

const W: usize = 1280;
const H: usize = 1024;
/// Template around the tip: columns tip-TL..tip-TL+TW, rows tip-TH..tip-TH+TT.
const TEMPLATE: (usize, usize, usize, usize) = (16, 24, 96, 48);
/// Tracking window half-size in pixels.
const TRACK_RADIUS: usize = 24;

/// The embryo frame with a pipette, and the tip position.
fn scene_frame() -> (Vec<u8>, (f64, f64)) {
    let opts = synth::SceneOptions {
        embryos: 1,
        pipette: false,
        ..synth::SceneOptions::default()
    };
    let mut scene = synth::Scene::random(7, &opts);
    let tip = (1010.0, 380.0);
    scene.pipette = Some(synth::Pipette {
        angle_deg: -4.0,
        ..synth::Pipette::typical(tip, scene.um_per_px)
    });
    let mut out = Vec::new();
    synth::render(&scene, 0.0, &mut out);
    (out, tip)
}

/// A template cut from a different rendering (other seed, other place) of the same pipette.
fn template() -> (Vec<u8>, (usize, usize)) {
    let mut scene = synth::Scene {
        seed: 99,
        ..synth::Scene::default()
    };
    let tip = (700usize, 500usize);
    scene.pipette = Some(synth::Pipette {
        angle_deg: -4.0,
        ..synth::Pipette::typical((tip.0 as f64, tip.1 as f64), scene.um_per_px)
    });
    let mut frame = Vec::new();
    synth::render(&scene, 0.0, &mut frame);
    let (l, h, tw, th) = TEMPLATE;
    let mut templ = Vec::with_capacity(tw * th);
    for y in tip.1 - h..tip.1 - h + th {
        templ.extend_from_slice(&frame[y * W + tip.0 - l..y * W + tip.0 - l + tw]);
    }
    (templ, (l, h))
}

/// The 23 planes of the paper's Table 2: the bench scene from 550 um below to 550 um above focus.
fn focus_series() -> Vec<Vec<u8>> {
    let opts = synth::SceneOptions {
        embryos: 1,
        pipette: false,
        ..synth::SceneOptions::default()
    };
    let mut renderer = synth::Renderer::new(synth::Scene::random(7, &opts));
    (0..23)
        .map(|k| {
            let mut out = Vec::new();
            renderer.render(-550.0 + 50.0 * k as f64, k, &mut out);
            out
        })
        .collect()
}

/// An altsim frame with its pipette's tip over a yolk, and a template from another rendering.
struct AltTip {
    frame: Vec<u8>,
    templ: Vec<u8>,
    offset: (usize, usize),
    tip: (f64, f64),
}

/// An altsim frame (another optics, pipette and light) with its tip over a yolk, and a
/// template cut from another rendering of the same pipette.
fn altsim_tip() -> AltTip {
    let mut scene = altsim::Scene::random(
        21,
        &altsim::SceneOptions {
            embryos: 1,
            ..altsim::SceneOptions::default()
        },
    );
    let tip = scene
        .truth()
        .embryos
        .first()
        .map_or((640.0, 512.0), |e| e.yolk.center);
    let pipette = altsim::Pipette::from_side(altsim::Side::Right, tip, -6.0);
    let mut clear = altsim::Scene::empty(400, 300, 5);
    clear.pipette = Some(altsim::Pipette {
        tip_px: (150.0, 150.0),
        ..pipette.clone()
    });
    let templ_frame = altsim::Microscope::new(clear).render(0.0, 1);
    let (l, h, tw, th) = TEMPLATE;
    let mut templ = Vec::with_capacity(tw * th);
    for y in 150 - h..150 - h + th {
        templ.extend_from_slice(&templ_frame[y * 400 + 150 - l..y * 400 + 150 - l + tw]);
    }
    scene.pipette = Some(pipette);
    AltTip {
        frame: altsim::Microscope::new(scene).render(5.0, 2),
        templ,
        offset: (l, h),
        tip,
    }
}

fn frames_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| PathBuf::from("target"), PathBuf::from);
    target.join("bench-frames")
}

/// Writes the inputs for the OpenCV peer; a failure only costs the comparison.
fn write_frames(
    frame: &[u8],
    templ: &[u8],
    offset: (usize, usize),
    tip: (f64, f64),
    alt: &AltTip,
    cfg: &DetectConfig,
) {
    let dir = frames_dir();
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("bench-frames: {}: {e}", dir.display());
        return;
    }
    let save = |name: &str, data: &[u8], w: usize, h: usize| {
        let path = dir.join(name);
        let written = ImageView::packed(data, w, h)
            .map_err(|e| e.to_string())
            .and_then(|v| devices::imagefile::save_gray_png(&path, &v).map_err(|e| e.to_string()));
        if let Err(e) = written {
            eprintln!("bench-frames: {e}");
        }
    };
    save("frame.png", frame, W, H);
    save("template.png", templ, TEMPLATE.2, TEMPLATE.3);
    save("alt_frame.png", &alt.frame, W, H);
    save("alt_template.png", &alt.templ, TEMPLATE.2, TEMPLATE.3);
    let blocks: Vec<String> = cfg.blocks.iter().map(|b| b.to_string()).collect();
    let param1s: Vec<String> = cfg.param1s.iter().map(|p| p.to_string()).collect();
    let info = format!(
        "tip_offset {} {}\ntip {} {}\nalt_tip_offset {} {}\nalt_tip {} {}\ntrack_radius {TRACK_RADIUS}\nblocks {}\nparam1s {}\n",
        offset.0,
        offset.1,
        tip.0,
        tip.1,
        alt.offset.0,
        alt.offset.1,
        alt.tip.0,
        alt.tip.1,
        blocks.join(" "),
        param1s.join(" ")
    );
    if let Err(e) = std::fs::write(dir.join("settings.txt"), info) {
        eprintln!("bench-frames: {e}");
    }
}

fn benches(c: &mut Criterion) {
    let (frame, tip) = scene_frame();
    let (templ, offset) = template();
    let cfg = DetectConfig::default();
    let alt = altsim_tip();
    write_frames(&frame, &templ, offset, tip, &alt, &cfg);
    let view = ImageView::packed(&frame, W, H).expect("frame fits");

    let mut focus = c.benchmark_group("focus");
    for metric in FocusMetric::ALL {
        focus.bench_function(metric.name(), |b| {
            b.iter(|| vision::focus_score(black_box(&view), metric))
        });
    }
    focus.finish();

    // The paper's Table 2: each metric over the 23 planes of a focus series.
    let series = focus_series();
    let planes: Vec<ImageView> = series
        .iter()
        .map(|f| ImageView::packed(f, W, H).expect("frame fits"))
        .collect();
    let mut table2 = c.benchmark_group("table2_23_frames");
    for metric in FocusMetric::PAPER {
        table2.bench_function(metric.name(), |b| {
            b.iter(|| {
                planes
                    .iter()
                    .map(|p| vision::focus_score(black_box(p), metric))
                    .fold(0.0, f64::max)
            })
        });
    }
    table2.finish();

    let mut threshold = c.benchmark_group("threshold");
    let mut out = vec![0u8; W * H];
    let mut th = Thresholder::new();
    for block in [7usize, 47, 99] {
        threshold.bench_function(format!("b{block}"), |b| {
            b.iter(|| {
                th.apply_into(black_box(&view), block, 5.0, &mut out)
                    .expect("valid block")
            })
        });
    }
    threshold.finish();

    let mut detect = c.benchmark_group("detect");
    let mut detector = Detector::new();
    detect.bench_function("default", |b| {
        b.iter(|| detector.detect(black_box(&view), &cfg).expect("valid config"))
    });
    let paper = DetectConfig {
        method: DetectMethod::Paper,
        ..cfg.clone()
    };
    detect.bench_function("paper", |b| {
        b.iter(|| detector.detect(black_box(&view), &paper).expect("valid config"))
    });
    detect.finish();

    let tview = ImageView::packed(&templ, TEMPLATE.2, TEMPLATE.3).expect("template fits");
    let mut finder = TipFinder::new(TipTemplate::new(&tview, offset).expect("valid template"));
    let found = finder
        .find(&view, 0.5)
        .expect("valid")
        .expect("the tip is in the frame");
    eprintln!(
        "tip at {:?} (rendered at {tip:?}), score {:.4}",
        found.tip, found.score
    );
    let mut ncc = c.benchmark_group("ncc");
    ncc.bench_function("find_full_frame", |b| {
        b.iter(|| finder.find(black_box(&view), f64::NEG_INFINITY).expect("valid"))
    });
    // The last tip a few pixels off, as between two frames of a servo move.
    let last = (found.tip.0 + 6.0, found.tip.1 - 4.0);
    ncc.bench_function("track", |b| {
        b.iter(|| {
            finder
                .track(black_box(&view), last, TRACK_RADIUS, f64::NEG_INFINITY)
                .expect("valid")
        })
    });
    let alt_view = ImageView::packed(&alt.frame, W, H).expect("frame fits");
    let alt_templ = ImageView::packed(&alt.templ, TEMPLATE.2, TEMPLATE.3).expect("template fits");
    let mut alt_finder = TipFinder::new(TipTemplate::new(&alt_templ, alt.offset).expect("valid template"));
    if let Ok(Some(m)) = alt_finder.find(&alt_view, f64::NEG_INFINITY) {
        eprintln!(
            "altsim tip at {:?} (apex at {:?}), score {:.4}, {} positions scored",
            m.tip,
            alt.tip,
            m.score,
            alt_finder.positions_scored()
        );
    }
    ncc.bench_function("find_full_frame_altsim", |b| {
        b.iter(|| {
            alt_finder
                .find(black_box(&alt_view), f64::NEG_INFINITY)
                .expect("valid")
        })
    });
    ncc.finish();
}

criterion_group! {
    name = vision_benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = benches
}
criterion_main!(vision_benches);
