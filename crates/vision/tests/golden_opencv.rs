//! Golden tests against OpenCV: outputs made by
//! `testdata/golden/make_threshold_ellipse.py` (cv2.adaptiveThreshold and
//! cv2.fitEllipseDirect) on committed inputs.

use std::path::{Path, PathBuf};

use vision::{adaptive_threshold, fit_ellipse, ImageView};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/golden/threshold_ellipse")
}

/// A binary PGM (P5, maxval 255) as (pixels, width, height).
fn read_pgm(path: &Path) -> (Vec<u8>, usize, usize) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 {
        while bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        let start = i;
        while !bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..i]).into_owned());
    }
    assert_eq!(fields[0], "P5", "{}", path.display());
    let w: usize = fields[1].parse().expect("width");
    let h: usize = fields[2].parse().expect("height");
    let data = bytes[i + 1..].to_vec();
    assert_eq!(data.len(), w * h, "{}", path.display());
    (data, w, h)
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn threshold_is_bit_identical_to_opencv() {
    let rows = csv_rows(&dir().join("threshold.csv"));
    assert!(rows.len() >= 30, "index has {} cases", rows.len());
    for row in rows {
        let (input, block, param1, output) = (&row[0], &row[1], &row[2], &row[3]);
        let (src, w, h) = read_pgm(&dir().join(input));
        let (want, ww, wh) = read_pgm(&dir().join(output));
        assert_eq!((w, h), (ww, wh));
        let view = ImageView::packed(&src, w, h).expect("fits");
        let block: usize = block.parse().expect("block");
        let param1: f64 = param1.parse().expect("param1");
        let got = adaptive_threshold(&view, block, param1).expect("valid block");
        let diff = got.iter().zip(&want).filter(|(a, b)| a != b).count();
        assert_eq!(
            diff, 0,
            "{input} block {block} param1 {param1}: {diff} pixels differ"
        );
    }
}

#[test]
fn ellipse_matches_fit_ellipse_direct() {
    for row in csv_rows(&dir().join("ellipse.csv")) {
        let pts: Vec<(f64, f64)> = csv_rows(&dir().join(&row[0]))
            .iter()
            .map(|r| (r[0].parse().expect("x"), r[1].parse().expect("y")))
            .collect();
        let num = |i: usize| -> f64 { row[i].parse().expect("number") };
        let (cx, cy, w, h) = (num(1), num(2), num(3), num(4));
        let e = fit_ellipse(&pts).expect("fits");
        assert!(
            (e.center.0 - cx).abs() < 0.5 && (e.center.1 - cy).abs() < 0.5,
            "{}: {e:?} vs centre ({cx}, {cy})",
            row[0]
        );
        // OpenCV reports (width, height) in either order; compare sorted full axes.
        let (big, small) = (w.max(h), w.min(h));
        assert!(
            (e.axes.0 - big).abs() < 0.01 * big + 0.5,
            "{}: {e:?} vs {big}",
            row[0]
        );
        assert!(
            (e.axes.1 - small).abs() < 0.01 * small + 0.5,
            "{}: {e:?} vs {small}",
            row[0]
        );
    }
}
