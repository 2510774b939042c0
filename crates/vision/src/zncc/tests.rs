use super::*;
use crate::testutil::{naive_ncc, Rng};
use proptest::prelude::*;

/// A smooth, noisy field with a few dark tapered wedges (pipette-like), some of them
/// copies of each other so that near-ties happen.
fn scene(w: usize, h: usize, seed: u64, wedges: &[(f64, f64, f64)]) -> Vec<u8> {
    let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f64, y as f64);
            let mut v = 150.0 + 60.0 * (fx / w as f64) - 30.0 * (fy / h as f64) + 6.0 * (rng.unit() - 0.5);
            for &(tx, ty, dark) in wedges {
                let along = fx - tx;
                let across = (fy - ty).abs();
                if along > 0.0 && across < 1.5 + 0.15 * along {
                    v *= 1.0 - dark;
                }
            }
            out.push(v.round().clamp(0.0, 255.0) as u8);
        }
    }
    out
}

fn check_against_naive(image: &ImageView, templ: &ImageView, margin: f64) {
    let plan = Plan::new(templ);
    let w = image.width() - templ.width() + 1;
    let map = naive_ncc(image, templ, true);
    let mut s = Scratch::default();
    let found = search(&plan, image, margin, f64::NEG_INFINITY, &mut s).expect("some position");
    let (bi, bs) = map
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |acc, (i, &v)| {
            if v > acc.1 + 1e-12 {
                (i, v)
            } else {
                acc
            }
        });
    // Equal to the definition to rounding; a near-tie may pick the other of two equal peaks.
    assert!(
        (found.best.score - bs).abs() < 1e-9,
        "{} vs {bs}",
        found.best.score
    );
    let at = found.best.y * w + found.best.x;
    assert!(
        (map[at] - bs).abs() < 1e-9,
        "found {:?}, naive best at {}",
        found.best,
        bi
    );
    // The rival: the best non-overlapping position within the margin, if any.
    let (tw, th) = (templ.width(), templ.height());
    let want = map
        .iter()
        .enumerate()
        .filter(|&(i, _)| (i % w).abs_diff(found.best.x) >= tw || (i / w).abs_diff(found.best.y) >= th)
        .map(|(_, &v)| v)
        .fold(f64::NEG_INFINITY, f64::max);
    match found.rival {
        Some(r) => {
            assert!((r.score - want).abs() < 1e-9, "{r:?} vs {want}");
            assert!(r.score >= found.best.score - margin - 1e-12);
        }
        None => assert!(
            want < found.best.score - margin + 1e-9,
            "missed a rival at {want}"
        ),
    }
}

#[test]
fn the_pruned_search_finds_the_naive_maximum_and_rival() {
    let (w, h) = (180, 120);
    let wedges = [(40.0, 30.0, 0.5), (110.0, 80.0, 0.5), (60.0, 95.0, 0.35)];
    let data = scene(w, h, 3, &wedges);
    let image = ImageView::packed(&data, w, h).expect("fits");
    // A template cut around one wedge's tip: the other identical wedge is its rival.
    let templ = image.sub(110 - 8, 80 - 12, 48, 24).expect("inside");
    for margin in [0.0, 0.02, 0.2, 2.0] {
        check_against_naive(&image, &templ, margin);
    }
    // A template from another picture (not an exact crop).
    let other = scene(w, h, 9, &[(50.0, 50.0, 0.45)]);
    let other = ImageView::packed(&other, w, h).expect("fits");
    let templ = other.sub(50 - 10, 50 - 10, 40, 20).expect("inside");
    check_against_naive(&image, &templ, 0.05);
}

#[test]
fn a_floor_above_every_score_finds_nothing() {
    let (w, h) = (120, 90);
    let data = scene(w, h, 5, &[]);
    let image = ImageView::packed(&data, w, h).expect("fits");
    let other = scene(w, h, 6, &[(30.0, 40.0, 0.5)]);
    let other = ImageView::packed(&other, w, h).expect("fits");
    let templ = other.sub(25, 30, 40, 20).expect("inside");
    let plan = Plan::new(&templ);
    let mut s = Scratch::default();
    let all = search(&plan, &image, 0.0, f64::NEG_INFINITY, &mut s).expect("scored");
    assert!(search(&plan, &image, 0.0, all.best.score + 1e-6, &mut s).is_none());
    let again = search(&plan, &image, 0.0, all.best.score - 1e-6, &mut s).expect("at the floor");
    assert_eq!(again.best, all.best);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn equals_scoring_every_position(
        seed in any::<u64>(), tw in 8usize..40, th in 8usize..30, pad in 0usize..5,
        n_wedges in 0usize..4, margin in 0.0f64..0.3, levels in 2u64..=256,
    ) {
        let (w, h) = (tw + 50, th + 40);
        let mut rng = Rng(seed | 1);
        let wedges: Vec<(f64, f64, f64)> = (0..n_wedges)
            .map(|_| (rng.unit() * w as f64, rng.unit() * h as f64, 0.2 + 0.5 * rng.unit()))
            .collect();
        let mut data = scene(w, h, seed, &wedges);
        // Few grey levels give exact ties and flat windows.
        for v in &mut data {
            *v = ((*v as u64 * levels / 256) * (255 / levels.max(1))) as u8;
        }
        let stride = w + pad;
        let mut strided = vec![0u8; (h - 1) * stride + w];
        for y in 0..h {
            strided[y * stride..y * stride + w].copy_from_slice(&data[y * w..(y + 1) * w]);
        }
        let image = ImageView::new(&strided, w, h, stride).expect("fits");
        let tx = (rng.bits() % (w - tw) as u64) as usize;
        let ty = (rng.bits() % (h - th) as u64) as usize;
        let templ_data: Vec<u8> = image.sub(tx, ty, tw, th).expect("inside").rows().flatten()
            .map(|&v| v.saturating_add((rng.bits() % 9) as u8))
            .collect();
        let templ = ImageView::packed(&templ_data, tw, th).expect("fits");
        if Plan::new(&templ).spread == 0 {
            return Ok(());
        }
        check_against_naive(&image, &templ, margin);
    }
}
