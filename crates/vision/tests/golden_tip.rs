//! The tip finder against OpenCV on scenes of the independent `altsim`
//! model: clear field, tips over yolk and cells, self-similar shafts, 3:1
//! gradients and full 1280 x 1024 frames (`tests/tip_scenes`).
//!
//! `testdata/golden/tip/tip.txt` holds OpenCV's `TM_CCOEFF_NORMED` argmax, its
//! score, the best non-overlapping rival and the 5x5 map around the argmax for
//! every case (made by `testdata/golden/make_tip.py` from the frames that
//! `cargo run -p vision --example tip_frames` writes). The frames are rendered
//! again here; their hashes tie them to the goldens.

mod tip_scenes;

use std::path::PathBuf;

use vision::{match_template_zncc_into, ImageView, TipFinder, TipTemplate};

/// One line of the golden file.
struct Golden {
    frame_fnv: u64,
    templ_fnv: u64,
    best: (usize, usize),
    best_score: f64,
    rival: (usize, usize),
    rival_score: f64,
    patch: Vec<Option<f64>>,
}

fn goldens() -> Vec<(String, Golden)> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata/golden/tip/tip.txt");
    let text = std::fs::read_to_string(&path).expect("golden file present");
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let hex = |s: &str| u64::from_str_radix(s, 16).expect("hash");
            let num = |s: &str| s.parse::<f64>().expect("number");
            let int = |s: &str| s.parse::<usize>().expect("position");
            let g = Golden {
                frame_fnv: hex(f[1]),
                templ_fnv: hex(f[2]),
                best: (int(f[3]), int(f[4])),
                best_score: num(f[5]),
                rival: (int(f[6]), int(f[7])),
                rival_score: num(f[8]),
                patch: f[9..34].iter().map(|v| (*v != "nan").then(|| num(v))).collect(),
            };
            (f[0].to_string(), g)
        })
        .collect()
}

#[test]
fn the_tip_is_opencvs_global_maximum_on_every_altsim_frame() {
    let goldens = goldens();
    let cases = tip_scenes::cases();
    assert_eq!(goldens.len(), cases.len(), "one golden per case");
    let mut worst_truth_err: f64 = 0.0;
    for (c, (name, g)) in cases.iter().zip(&goldens) {
        assert_eq!(&c.name, name);
        assert_eq!(
            (tip_scenes::fnv(&c.frame), tip_scenes::fnv(&c.templ)),
            (g.frame_fnv, g.templ_fnv),
            "{name}: the scenes changed; rerun the tip_frames example and make_tip.py"
        );
        let frame = ImageView::packed(&c.frame, c.w, c.h).expect("frame fits");
        let templ = ImageView::packed(&c.templ, c.tw, c.th).expect("template fits");
        let mut finder = TipFinder::new(TipTemplate::new(&templ, c.offset).expect("valid template"));
        let m = finder
            .find(&frame, f64::NEG_INFINITY)
            .expect("valid")
            .expect("a best position");
        // Within a pixel of OpenCV's argmax (float32 near-ties may differ by one), and the
        // subpixel peak within a pixel of ours.
        let near = |a: usize, b: usize| a.abs_diff(b) <= 1;
        assert!(
            near(m.peak.0, g.best.0) && near(m.peak.1, g.best.1),
            "{name}: peak {:?}, OpenCV {:?}",
            m.peak,
            g.best
        );
        let d = (m.top_left.0 - m.peak.0 as f64)
            .abs()
            .max((m.top_left.1 - m.peak.1 as f64).abs());
        assert!(d <= 1.0, "{name}: subpixel {:?} from {:?}", m.top_left, m.peak);
        // The same score, to OpenCV's float32 precision.
        assert!(
            (m.score - g.best_score).abs() < 2e-4,
            "{name}: {} vs {}",
            m.score,
            g.best_score
        );
        // Ambiguous exactly when OpenCV's rival is within the margin (outside a rounding band).
        let gap = g.best_score - g.rival_score;
        let margin = finder.margin();
        if gap < margin - 2e-3 {
            let r = m
                .rival
                .unwrap_or_else(|| panic!("{name}: OpenCV's rival is {gap:.4} below"));
            let dr =
                (r.tip.0 - (g.rival.0 + c.offset.0) as f64).hypot(r.tip.1 - (g.rival.1 + c.offset.1) as f64);
            assert!(
                dr <= 1.0 && (r.score - g.rival_score).abs() < 2e-4,
                "{name}: {r:?}"
            );
        } else if gap > margin + 2e-3 {
            assert!(!m.is_ambiguous(), "{name}: {m:?}, OpenCV's rival {gap:.4} below");
        }
        // The map around the peak, position by position.
        let (x0, y0) = (g.best.0.saturating_sub(2), g.best.1.saturating_sub(2));
        let nx = (g.best.0 + 3).min(c.w - c.tw + 1) - x0;
        let ny = (g.best.1 + 3).min(c.h - c.th + 1) - y0;
        let region = frame.sub(x0, y0, nx + c.tw - 1, ny + c.th - 1).expect("inside");
        let mut map = vec![0.0f32; nx * ny];
        match_template_zncc_into(&region, &templ, &mut map).expect("sizes fit");
        for (k, want) in g.patch.iter().enumerate() {
            let (x, y) = (
                g.best.0 as isize + k as isize % 5 - 2,
                g.best.1 as isize + k as isize / 5 - 2,
            );
            if let Some(want) = want {
                let got = map[(y as usize - y0) * nx + (x as usize - x0)] as f64;
                assert!((got - want).abs() < 2e-4, "{name} at ({x}, {y}): {got} vs {want}");
            }
        }
        if !m.is_ambiguous() {
            worst_truth_err = worst_truth_err.max((m.tip.0 - c.tip.0).hypot(m.tip.1 - c.tip.1));
        }
    }
    // The model's own truth: where the apex really is (a template is never a perfect match).
    assert!(
        worst_truth_err < 4.0,
        "tip {worst_truth_err:.2} px from altsim's truth"
    );
    eprintln!("worst distance to altsim's apex (unambiguous cases): {worst_truth_err:.2} px");
}

#[test]
fn tracking_agrees_with_the_full_search_inside_its_window() {
    for c in tip_scenes::cases().iter().step_by(3) {
        let frame = ImageView::packed(&c.frame, c.w, c.h).expect("frame fits");
        let templ = ImageView::packed(&c.templ, c.tw, c.th).expect("template fits");
        let mut finder = TipFinder::new(TipTemplate::new(&templ, c.offset).expect("valid template"));
        let full = finder
            .find(&frame, f64::NEG_INFINITY)
            .expect("valid")
            .expect("found");
        let from = (full.tip.0 + 7.0, full.tip.1 - 5.0);
        let t = finder
            .track(&frame, from, 12, f64::NEG_INFINITY)
            .expect("valid")
            .expect("tracked");
        assert_eq!((t.tip, t.score), (full.tip, full.score), "{}", c.name);
    }
}
