use super::*;

/// A tiny seeded generator for measurement noise in the curves.
struct Lcg(u64);
impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn search(cfg: AutofocusConfig, mut score: impl FnMut(f64) -> f64) -> AutofocusSearch {
    let mut s = AutofocusSearch::new(cfg).expect("valid");
    let mut guard = 0;
    while let Some(z) = s.next_z() {
        s.feed(score(z));
        guard += 1;
        assert!(guard < 100, "the search never ends");
    }
    s
}

/// A defocus curve like Brenner's: a floor plus a peak that falls off over a few hundred um.
fn lorentz(focus: f64, width: f64) -> impl Fn(f64) -> f64 {
    move |z| 2.0e6 + 3.0e7 / (1.0 + ((z - focus) / width).powi(2))
}

#[test]
fn finds_peaks_anywhere_in_range_within_10_um_and_20_frames() {
    for focus in [250.0, 640.0, 1000.0, 1234.5, 1777.0, 2410.0] {
        for start in [0.0, 130.0, 310.0] {
            for width in [90.0, 160.0, 300.0] {
                let mut cfg = AutofocusConfig::new(0.0, 3000.0);
                cfg.start_um = start;
                let s = search(cfg, lorentz(focus, width));
                let out = s.outcome().expect("done");
                let z = out
                    .z_um()
                    .unwrap_or_else(|| panic!("focus {focus} start {start}: {out:?}"));
                assert!(
                    (z - focus).abs() <= 10.0,
                    "focus {focus} width {width} start {start}: got {z}"
                );
                assert!(out.frames() <= 20, "{} frames", out.frames());
            }
        }
    }
}

#[test]
fn noisy_gaussian_curves_still_focus() {
    let mut rng = Lcg(7);
    for k in 0..40 {
        let focus = 300.0 + 47.3 * k as f64;
        let cfg = AutofocusConfig::new(0.0, 2600.0);
        let s = search(cfg, |z| {
            let clean = 5.0e5 + 8.0e6 * (-((z - focus) / 180.0).powi(2)).exp();
            clean * (1.0 + 0.01 * rng.unit())
        });
        let z = s.outcome().and_then(|o| o.z_um()).expect("focused");
        assert!((z - focus).abs() <= 10.0, "focus {focus}: got {z}");
        assert!(s.frames() <= 20);
    }
}

#[test]
fn coarse_phase_steps_upward_then_fine_steps_back_down() {
    let cfg = AutofocusConfig::new(0.0, 3000.0);
    let s = search(cfg, lorentz(1000.0, 150.0));
    let zs: Vec<f64> = s.curve().iter().map(|&(z, _)| z).collect();
    // Coarse: 0, 200, ... until two values fall below the peak's neighbours.
    let coarse: Vec<f64> = zs.iter().copied().take_while(|z| z % 200.0 == 0.0).collect();
    assert!(coarse.windows(2).all(|w| w[1] - w[0] == 200.0), "{zs:?}");
    assert_eq!(
        coarse.last().copied(),
        Some(1400.0),
        "stops two steps past the peak: {zs:?}"
    );
    let fine = &zs[coarse.len()..];
    assert!(
        fine.windows(2).all(|w| w[0] > w[1]),
        "fine pass goes down: {zs:?}"
    );
    assert!(fine.iter().all(|z| (z - 1000.0).abs() < 200.0), "{zs:?}");
}

#[test]
fn flat_or_noise_only_curve_is_no_focus() {
    let mut rng = Lcg(3);
    let s = search(AutofocusConfig::new(0.0, 3000.0), |_| {
        1.0e6 * (1.0 + 0.005 * rng.unit())
    });
    assert_eq!(
        s.outcome(),
        Some(&AutofocusOutcome::NoFocus {
            reason: NoFocusReason::Flat,
            frames: s.frames()
        })
    );
    assert!(s.frames() <= 20);
    let zero = search(AutofocusConfig::new(0.0, 3000.0), |_| 0.0);
    assert!(matches!(
        zero.outcome(),
        Some(AutofocusOutcome::NoFocus {
            reason: NoFocusReason::Flat,
            ..
        })
    ));
}

#[test]
fn still_rising_at_the_top_is_peak_at_edge() {
    let s = search(AutofocusConfig::new(0.0, 1000.0), lorentz(1500.0, 200.0));
    assert!(
        matches!(
            s.outcome(),
            Some(AutofocusOutcome::NoFocus {
                reason: NoFocusReason::PeakAtEdge,
                ..
            })
        ),
        "{:?}",
        s.outcome()
    );
    // Highest at the bottom of the range too.
    let s = search(AutofocusConfig::new(0.0, 1000.0), lorentz(-400.0, 150.0));
    assert!(
        matches!(
            s.outcome(),
            Some(AutofocusOutcome::NoFocus {
                reason: NoFocusReason::PeakAtEdge,
                ..
            })
        ),
        "{:?}",
        s.outcome()
    );
}

#[test]
fn a_start_above_the_focus_probes_below() {
    let mut cfg = AutofocusConfig::new(0.0, 3000.0);
    cfg.start_um = 1500.0;
    let s = search(cfg, lorentz(1100.0, 150.0));
    let z = s.outcome().and_then(|o| o.z_um()).expect("focused");
    assert!((z - 1100.0).abs() <= 10.0, "{z} {:?}", s.curve());
    assert!(s.curve().iter().any(|&(z, _)| z < 1500.0));
    assert!(s.frames() <= 20);
}

#[test]
fn phase_object_dip_at_focus_lands_between_the_humps() {
    // Contrast with a local minimum exactly at focus (bright-field phase
    // object), humps 40 um either side: the fit must not pick one hump.
    let focus = 1210.0;
    let curve = |z: f64| {
        let d = z - focus;
        let hump = |c: f64| (-((d - c) / 90.0).powi(2)).exp();
        1.0e6 + 6.0e6 * (hump(-40.0) + hump(40.0))
    };
    let s = search(AutofocusConfig::new(0.0, 3000.0), curve);
    let z = s.outcome().and_then(|o| o.z_um()).expect("focused");
    assert!((z - focus).abs() <= 10.0, "{z}");
}

#[test]
fn budget_is_never_exceeded() {
    for budget in 3..12 {
        let mut cfg = AutofocusConfig::new(0.0, 5000.0);
        cfg.frame_budget = budget;
        let s = search(cfg, lorentz(1500.0, 150.0));
        assert!(s.frames() <= budget, "budget {budget}: {} frames", s.frames());
        let out = s.outcome().expect("done");
        if let AutofocusOutcome::NoFocus { reason, .. } = out {
            assert_ne!(*reason, NoFocusReason::Flat, "budget {budget}");
        }
    }
}

#[test]
fn a_small_stack_with_small_steps() {
    // Like a real z-stack: planes every um, focus somewhere between planes.
    let mut cfg = AutofocusConfig::new(-8.0, 8.0);
    cfg.coarse_um = 4.0;
    cfg.fine_um = 1.0;
    let s = search(cfg, |z| {
        let plane = z.round();
        100.0 + 900.0 * (-((plane - 1.3) / 3.0).powi(2)).exp()
    });
    let z = s.outcome().and_then(|o| o.z_um()).expect("focused");
    assert!((z - 1.3).abs() <= 1.0, "{z}");
}

#[test]
fn non_finite_scores_count_as_no_contrast_and_extra_feeds_are_ignored() {
    let mut s = AutofocusSearch::new(AutofocusConfig::new(0.0, 400.0)).expect("valid");
    while s.next_z().is_some() {
        s.feed(f64::NAN);
    }
    let frames = s.frames();
    s.feed(5.0);
    assert_eq!(s.frames(), frames);
    assert!(matches!(s.outcome(), Some(AutofocusOutcome::NoFocus { .. })));
}

#[test]
fn bad_settings_are_refused_with_the_rule() {
    let good = AutofocusConfig::new(0.0, 1000.0);
    let cases: Vec<(AutofocusConfig, &str)> = vec![
        (
            AutofocusConfig {
                coarse_um: 0.0,
                ..good.clone()
            },
            "positive",
        ),
        (
            AutofocusConfig {
                fine_um: 300.0,
                ..good.clone()
            },
            "fine step",
        ),
        (
            AutofocusConfig {
                start_um: 2000.0,
                ..good.clone()
            },
            "start_um",
        ),
        (
            AutofocusConfig {
                min_um: 5000.0,
                ..good.clone()
            },
            "min_um",
        ),
        (
            AutofocusConfig {
                frame_budget: 2,
                ..good.clone()
            },
            "budget",
        ),
        (
            AutofocusConfig {
                fine_um: f64::NAN,
                ..good.clone()
            },
            "finite",
        ),
        (
            AutofocusConfig {
                min_rise: 1.5,
                ..good.clone()
            },
            "min_rise",
        ),
    ];
    for (cfg, word) in cases {
        let err = AutofocusSearch::new(cfg).expect_err("invalid");
        assert!(err.to_string().contains(word), "{err} lacks {word}");
    }
}

#[test]
fn peak_fit_is_exact_on_a_gaussian_and_refuses_a_valley() {
    let g = |z: f64| 10.0 + 100.0 * (-((z - 3.3) / 20.0).powi(2)).exp();
    let curve: Vec<(f64, f64)> = [-100.0, -20.0, -10.0, 0.0, 10.0, 20.0, 100.0]
        .iter()
        .map(|&z| (z, g(z)))
        .collect();
    let z = peak_fit(&curve, 0.0, 50.0).expect("fits");
    assert!((z - 3.3).abs() < 0.5, "{z}");
    let valley: Vec<(f64, f64)> = [-2.0, -1.0, 0.0, 1.0, 2.0]
        .iter()
        .map(|&z: &f64| (z, 1.0 + z * z))
        .collect();
    assert_eq!(peak_fit(&valley, 2.0, 0.5), None);
}

/// A Brenner-like curve: a floor, a core peak of half-width `w` at `focus` and a broad skirt
/// (large structures stay visible far from focus), with multiplicative noise up to `noise`.
fn cored(focus: f64, w: f64, noise: f64, seed: u64) -> impl FnMut(f64) -> f64 {
    let mut rng = Lcg(seed | 1);
    let skirt = (4.0 * w).max(400.0);
    move |z| {
        let d = z - focus;
        let clean = 2.0e6 + 3.0e7 / (1.0 + (d / w).powi(2)) + 0.75e7 / (1.0 + (d / skirt).powi(2));
        clean * (1.0 + noise * rng.unit())
    }
}

#[test]
fn a_peak_narrower_than_the_fine_step_is_refined_not_missed() {
    // Half-width 15 um against a 50 um fine step: the fine samples next to the best one have
    // lost most of the peak, so the best plane alone was all the old fit had.
    for focus in [412.0, 1234.5, 1777.0] {
        let s = search(AutofocusConfig::new(0.0, 2600.0), cored(focus, 15.0, 0.01, 5));
        let out = s.outcome().expect("done");
        let z = out.z_um().unwrap_or_else(|| panic!("{focus}: {out:?}"));
        assert!((z - focus).abs() <= 10.0, "focus {focus}: {z}, {:?}", s.curve());
        assert!(s.frames() <= 20);
        // Samples closer together than the fine step were taken near the peak.
        let mut zs: Vec<f64> = s.curve().iter().map(|&(z, _)| z).collect();
        zs.sort_by(f64::total_cmp);
        assert!(zs.windows(2).any(|w| w[1] - w[0] < 50.0 - 1e-9), "{zs:?}");
    }
}

#[test]
fn tiny_fine_steps_and_huge_budgets_are_refused_and_plans_stay_bounded() {
    let base = AutofocusConfig::new(0.0, 3000.0);
    for fine in [1e-300, 1e-6, 0.09] {
        let cfg = AutofocusConfig {
            fine_um: fine,
            ..base.clone()
        };
        let e = AutofocusSearch::new(cfg).expect_err("too fine");
        assert!(e.to_string().contains("below 0.1 um"), "{e}");
    }
    let big = AutofocusConfig {
        frame_budget: 1_000_000,
        ..base.clone()
    };
    assert!(AutofocusSearch::new(big).is_err());
    // The finest step accepted, with a coarse step a million times larger: the fine plan
    // is cut to the frames left, and the search ends within its budget.
    let cfg = AutofocusConfig {
        fine_um: 0.1,
        coarse_um: 100_000.0,
        max_um: 300_000.0,
        ..base
    };
    let s = search(cfg, lorentz(150_000.0, 40_000.0));
    assert!(s.frames() <= 20, "{}", s.frames());
}

#[test]
fn the_fine_step_must_be_below_the_depth_of_field() {
    let optics = crate::optics::Optics::default(); // 63.2 um
    let mut cfg = AutofocusConfig::new(0.0, 3000.0);
    cfg.validate_for(&optics).expect("50 um is below 63.2 um");
    cfg.fine_um = 70.0;
    let e = cfg.validate_for(&optics).expect_err("70 um is not");
    assert!(e.to_string().contains("depth of field 63.2143 um"), "{e}");
    let wide = crate::optics::Optics { na: 0.3, ..optics };
    cfg.fine_um = 20.0;
    assert!(
        cfg.validate_for(&wide).is_err(),
        "NA 0.3: DoF {}",
        wide.depth_of_field_um()
    );
}

#[test]
fn three_point_fit_finds_the_vertex_or_refuses() {
    let g = |z: f64| 5.0 + 100.0 * (-((z - 2.0) / 10.0).powi(2)).exp();
    let z = three_point_fit((-5.0, g(-5.0)), (0.0, g(0.0)), (5.0, g(5.0)), 5.0).expect("concave");
    assert!((z - 2.0).abs() < 1e-9, "{z}");
    assert_eq!(
        three_point_fit((-1.0, 3.0), (0.0, 2.0), (1.0, 3.0), 0.0),
        None,
        "a valley"
    );
    assert_eq!(
        three_point_fit((-1.0, 1.0), (0.0, 2.0), (1.0, 3.0), 0.0),
        None,
        "still rising"
    );
}

mod property {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        /// Peaks from 0.3x to 5x the 50 um fine step, anywhere in 2.6 mm, from any start in the
        /// lowest 0.3 mm, with up to 2 % noise: within 10 um and 20 frames.
        #[test]
        fn any_width_within_10_um_and_20_frames(
            focus in 250.0f64..2350.0,
            width_steps in 0.3f64..5.0,
            noise in 0.0f64..0.02,
            start in 0.0f64..300.0,
            seed in any::<u64>(),
        ) {
            let mut cfg = AutofocusConfig::new(0.0, 2600.0);
            cfg.start_um = start;
            let s = search(cfg, cored(focus, width_steps * 50.0, noise, seed));
            let out = s.outcome().expect("done");
            let z = out.z_um();
            prop_assert!(z.is_some(), "no focus: {:?} {:?}", out, s.curve());
            let z = z.unwrap_or(f64::NAN);
            prop_assert!((z - focus).abs() <= 10.0, "got {} for {}: {:?}", z, focus, s.curve());
            prop_assert!(s.frames() <= 20);
        }
    }
}
