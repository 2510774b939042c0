//! Focus metrics and NCC maps against OpenCV's values on small committed
//! images (`testdata/golden/make_focus_ncc.py` produced them).

use std::path::PathBuf;

use vision::{FocusMetric, ImageView, TipFinder, TipTemplate};

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata/golden/focus_ncc")
}

/// A binary 8-bit PGM (P5): width, height, pixels.
fn read_pgm(name: &str) -> (usize, usize, Vec<u8>) {
    let bytes = std::fs::read(golden_dir().join(name)).expect("golden image present");
    // Header: magic, width, height, maxval, separated by whitespace (no comments in ours).
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    assert_eq!(fields[0], "P5");
    assert_eq!(fields[3], "255");
    let (w, h): (usize, usize) = (
        fields[1].parse().expect("width"),
        fields[2].parse().expect("height"),
    );
    let data = bytes[pos + 1..].to_vec();
    assert_eq!(data.len(), w * h, "{name}");
    (w, h, data)
}

fn read_map(name: &str) -> (usize, usize, Vec<f32>) {
    let text = std::fs::read_to_string(golden_dir().join(name)).expect("golden map present");
    let mut lines = text.lines();
    let dims: Vec<usize> = lines
        .next()
        .expect("header")
        .split_whitespace()
        .map(|v| v.parse().expect("size"))
        .collect();
    let values: Vec<f32> = lines
        .flat_map(|l| l.split_whitespace())
        .map(|v| v.parse().expect("score"))
        .collect();
    assert_eq!(values.len(), dims[0] * dims[1]);
    (dims[0], dims[1], values)
}

#[test]
fn focus_values_match_opencv() {
    let text = std::fs::read_to_string(golden_dir().join("focus.txt")).expect("golden values present");
    let mut checked = 0;
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let (w, h, data) = read_pgm(&format!("{}.pgm", f[0]));
        let image = ImageView::packed(&data, w, h).expect("fits");
        let n: Vec<usize> = f[1..5].iter().map(|v| v.parse().expect("roi")).collect();
        let roi = image.sub(n[0], n[1], n[2], n[3]).expect("roi inside");
        let metric = FocusMetric::parse(f[5]).expect("known metric");
        let want: f64 = f[6].parse().expect("value");
        match metric {
            FocusMetric::Brenner => assert_eq!(vision::brenner(&roi) as f64, want, "{line}"),
            FocusMetric::Tenengrad => assert_eq!(vision::tenengrad(&roi) as f64, want, "{line}"),
            _ => {
                let got = vision::focus_score(&roi, metric);
                assert!(
                    (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                    "{line}: got {got}"
                );
            }
        }
        checked += 1;
    }
    assert_eq!(checked, 24);
}

#[test]
fn ncc_maps_match_opencv_within_1e4() {
    for (image, templ) in [("texture", "templ_texture"), ("wedge", "templ_wedge")] {
        let (w, h, data) = read_pgm(&format!("{image}.pgm"));
        let (tw, th, tdata) = read_pgm(&format!("{templ}.pgm"));
        let view = ImageView::packed(&data, w, h).expect("fits");
        let tview = ImageView::packed(&tdata, tw, th).expect("fits");
        for (kind, zero_mean) in [("ccorr", false), ("ccoeff", true)] {
            let (mw, mh, want) = read_map(&format!("ncc_{kind}_{image}.txt"));
            assert_eq!(vision::match_map_size(&view, &tview).expect("fits"), (mw, mh));
            let mut got = vec![0.0f32; mw * mh];
            if zero_mean {
                vision::match_template_zncc_into(&view, &tview, &mut got).expect("ok");
            } else {
                vision::match_template_into(&view, &tview, &mut got).expect("ok");
            }
            let worst = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "{kind} on {image}: worst difference {worst}");
        }
    }
}

#[test]
fn tip_finder_lands_on_opencvs_peak() {
    let (w, h, data) = read_pgm("wedge.pgm");
    let (tw, th, tdata) = read_pgm("templ_wedge.pgm");
    let view = ImageView::packed(&data, w, h).expect("fits");
    let tview = ImageView::packed(&tdata, tw, th).expect("fits");
    let (mw, _, want) = read_map("ncc_ccoeff_wedge.txt");
    let best = (0..want.len())
        .max_by(|&a, &b| want[a].total_cmp(&want[b]))
        .expect("non-empty");
    let peak = ((best % mw) as f64, (best / mw) as f64);
    // The template was cut at (22, 18) with the wedge's apex at column 30, row 30.
    let mut finder = TipFinder::new(TipTemplate::new(&tview, (8, 12)).expect("valid"));
    let m = finder.find(&view, 0.5).expect("valid").expect("found");
    assert!(
        (m.top_left.0 - peak.0).abs() < 1.0 && (m.top_left.1 - peak.1).abs() < 1.0,
        "{m:?} vs {peak:?}"
    );
    assert!((m.score - want[best] as f64).abs() < 1e-4);
    assert!(
        (m.tip.0 - 30.0).abs() < 1.0 && (m.tip.1 - 30.0).abs() < 1.0,
        "{m:?}"
    );
}
