//! The (block, param1) each detected embryo reports reproduces it at full
//! resolution (the rule of `vision::reproduces_pair`, which
//! `testdata/golden/check_detect_pairs.py` applies with OpenCV), for the fast
//! default and for the paper's loop, on `altsim` and `synth` dishes.

use vision::{reproduces_pair, DetectConfig, DetectMethod, Detector, Ellipse, ImageView};

fn altsim_dish(seed: u64) -> (Vec<u8>, altsim::Truth) {
    let opts = altsim::SceneOptions {
        width: 960,
        height: 800,
        um_per_px: 3.0,
        embryos: 3,
    };
    let scene = altsim::Scene::random(seed, &opts);
    let truth = scene.truth();
    (altsim::Microscope::new(scene).render(0.0, seed), truth)
}

fn cfg(method: DetectMethod) -> DetectConfig {
    DetectConfig {
        um_per_px: 3.0,
        method,
        ..DetectConfig::default()
    }
}

#[test]
fn every_fast_pair_reproduces_its_ellipse_and_a_wrong_ellipse_is_not_reproduced() {
    let mut detector = Detector::new();
    let mut scratch = vision::PairScratch::default();
    let mut n = 0;
    for seed in [301u64, 302, 303] {
        let (frame, truth) = altsim_dish(seed);
        let view = ImageView::packed(&frame, 960, 800).expect("fits");
        let found = detector.detect(&view, &cfg(DetectMethod::Fast)).expect("valid");
        assert_eq!(found.len(), truth.embryos.len(), "seed {seed}");
        for e in &found {
            n += 1;
            assert!(e.reproduces, "seed {seed}: {e:?}");
            let ok = reproduces_pair(&view, &e.ellipse(), e.block, e.param1, &mut scratch).expect("valid");
            assert!(ok, "{e:?}");
            // The same pair does not vouch for an ellipse 12 px off, nor one 8 % too large.
            let shifted = Ellipse {
                center: (e.center.0 + 12.0, e.center.1),
                ..e.ellipse()
            };
            let larger = Ellipse {
                axes: (e.axes.0 * 1.08, e.axes.1 * 1.08),
                ..e.ellipse()
            };
            for (name, bad) in [("shifted", shifted), ("larger", larger)] {
                let ok = reproduces_pair(&view, &bad, e.block, e.param1, &mut scratch).expect("valid");
                assert!(!ok, "{name}: {e:?}");
            }
        }
    }
    assert!(n >= 6, "{n} embryos");
    let data = [0u8; 100];
    let tiny = ImageView::packed(&data, 10, 10).expect("fits");
    let e = Ellipse {
        center: (5.0, 5.0),
        axes: (6.0, 6.0),
        angle_deg: 0.0,
    };
    assert!(
        reproduces_pair(&tiny, &e, 4, 5.0, &mut scratch).is_err(),
        "even block"
    );
    assert!(reproduces_pair(&tiny, &e, 5, f64::NAN, &mut scratch).is_err());
}

#[test]
fn the_papers_loop_stops_at_the_first_pair_in_range() {
    let mut detector = Detector::new();
    for seed in [311u64, 312] {
        let (frame, truth) = altsim_dish(seed);
        let view = ImageView::packed(&frame, 960, 800).expect("fits");
        let config = cfg(DetectMethod::Paper);
        let found = detector.detect(&view, &config).expect("valid");
        let run = detector.last_paper_run().expect("the paper's loop ran");
        let (block, param1) = run.pair.expect("stopped at a pair");
        // The pair is where the loop stopped: blocks upward, each param1 in turn.
        let mut blocks = config.blocks.clone();
        blocks.sort_unstable();
        let at = blocks
            .iter()
            .position(|&b| b == block)
            .expect("a configured block")
            * config.param1s.len()
            + config
                .param1s
                .iter()
                .position(|&p| p == param1)
                .expect("a configured param1")
            + 1;
        assert_eq!(run.iterations, at, "seed {seed}");
        assert!(!found.is_empty());
        for e in &found {
            assert_eq!((e.block, e.param1), (block, param1));
            assert!(e.reproduces, "{e:?}");
            // Each ellipse is one of the true chorions (the fit of a ring's outer border).
            let t = truth
                .embryos
                .iter()
                .find(|t| (t.chorion.center.0 - e.center.0).hypot(t.chorion.center.1 - e.center.1) < 4.0)
                .unwrap_or_else(|| panic!("seed {seed}: {e:?} is no chorion"));
            assert!(
                (e.axes.0 - t.chorion.axes.0).abs() < 0.03 * t.chorion.axes.0,
                "{e:?} vs {t:?}"
            );
        }
        // The fast default is unchanged by the paper's run.
        let fast = detector.detect(&view, &cfg(DetectMethod::Fast)).expect("valid");
        assert!(detector.last_paper_run().is_none());
        assert_eq!(fast.len(), truth.embryos.len());
    }
}
