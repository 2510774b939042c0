//! Detection on synthetic frames from `synth`: each hard case of issue 2,
//! checked against the scene's ground truth (centres within a few pixels,
//! axes within a few percent, no false positives, the dead flag right).

use synth::{render, GlassEdge, Illumination, Pipette, Scene, SceneOptions, Shadow};
use vision::{detect_embryos, DetectConfig, Embryo, ImageView};

/// Whole embryos of a scene (partial ones at the border are not expected).
fn whole(scene: &Scene) -> Vec<&synth::EmbryoSpec> {
    scene
        .embryos
        .iter()
        .filter(|e| {
            let a = e.chorion_diameter_px / 2.0 + e.chorion_thickness_px;
            e.center_px.0 - a >= 0.0
                && e.center_px.1 - a >= 0.0
                && e.center_px.0 + a <= scene.width as f64
                && e.center_px.1 + a <= scene.height as f64
        })
        .collect()
}

/// Renders, detects and checks every whole embryo is found once, nothing else.
fn check(scene: &Scene) -> Vec<Embryo> {
    let mut px = Vec::new();
    render(scene, 0.0, &mut px);
    let view = ImageView::packed(&px, scene.width, scene.height).expect("fits");
    let cfg = DetectConfig {
        um_per_px: scene.um_per_px,
        ..DetectConfig::default()
    };
    let found = detect_embryos(&view, &cfg).expect("valid config");
    let truth = whole(scene);
    let describe = || {
        format!(
            "seed {}: found {:?}\ntruth {:?}",
            scene.seed,
            found
                .iter()
                .map(|e| (e.center, e.axes, e.dead, e.confidence))
                .collect::<Vec<_>>(),
            truth
                .iter()
                .map(|t| (t.center_px, t.chorion_diameter_px, t.aspect, t.dead))
                .collect::<Vec<_>>()
        )
    };
    assert_eq!(found.len(), truth.len(), "{}", describe());
    for t in &truth {
        let e = found
            .iter()
            .find(|e| (e.center.0 - t.center_px.0).hypot(e.center.1 - t.center_px.1) < 6.0)
            .unwrap_or_else(|| panic!("no detection near {:?}: {}", t.center_px, describe()));
        let major = t.chorion_diameter_px;
        let minor = major * t.aspect;
        assert!(
            (e.axes.0 - major).abs() < 0.04 * major,
            "major {:?} vs {major}: {}",
            e.axes,
            describe()
        );
        assert!(
            (e.axes.1 - minor).abs() < 0.04 * major,
            "minor {:?} vs {minor}: {}",
            e.axes,
            describe()
        );
        assert_eq!(e.dead, t.dead, "dead flag at {:?}: {}", t.center_px, describe());
        assert!((0.0..=1.0).contains(&e.confidence));
    }
    found
}

fn one_embryo(seed: u64) -> Scene {
    Scene::random(
        seed,
        &SceneOptions {
            max_gradient_ratio: 1.0,
            max_vignetting: 0.0,
            ..SceneOptions::default()
        },
    )
}

#[test]
fn one_embryo_even_light() {
    let found = check(&one_embryo(1));
    assert!(found[0].confidence > 0.7, "{found:?}");
}

#[test]
fn gradient_three_to_one_and_vignetting() {
    let mut s = one_embryo(2);
    s.illumination = Illumination {
        gradient_ratio: 3.5,
        gradient_angle_deg: 30.0,
        vignetting: 0.3,
        level: 170.0,
    };
    check(&s);
}

#[test]
fn shadows_and_strong_noise() {
    let mut s = one_embryo(3);
    let c = s.embryos[0].center_px;
    s.shadows = vec![
        Shadow {
            center_px: (c.0 + 250.0, c.1 - 100.0),
            radius_px: 150.0,
            depth: 0.35,
        },
        Shadow {
            center_px: (150.0, 850.0),
            radius_px: 120.0,
            depth: 0.3,
        },
    ];
    s.noise_sigma = 8.0;
    check(&s);
}

#[test]
fn glass_edge_across_the_embryo() {
    let mut s = one_embryo(4);
    let c = s.embryos[0].center_px;
    s.glass_edge = Some(GlassEdge {
        point_px: (c.0 + 60.0, c.1),
        angle_deg: 75.0,
        step: 0.75,
        line_darkness: 0.5,
    });
    check(&s);
}

#[test]
fn pipette_next_to_the_embryo() {
    let mut s = one_embryo(5);
    let c = s.embryos[0].center_px;
    let r = s.embryos[0].chorion_diameter_px / 2.0;
    s.pipette = Some(Pipette::typical((c.0 + r + 40.0, c.1 + 30.0), s.um_per_px));
    check(&s);
}

fn coarse(seed: u64, embryos: usize, touching: bool, dead: f64) -> Scene {
    Scene::random(
        seed,
        &SceneOptions {
            um_per_px: 4.0,
            embryos,
            touching,
            dead_fraction: dead,
            max_gradient_ratio: 3.0,
            max_vignetting: 0.25,
            ..SceneOptions::default()
        },
    )
}

#[test]
fn three_embryos_coarse_optics() {
    let s = coarse(6, 3, false, 0.0);
    assert_eq!(s.embryos.len(), 3);
    check(&s);
}

#[test]
fn touching_embryos_are_split() {
    for seed in [7, 8, 9] {
        let s = coarse(seed, 3, true, 0.0);
        check(&s);
    }
}

#[test]
fn a_dead_embryo_is_flagged() {
    let mut s = coarse(10, 2, false, 0.0);
    s.embryos[1].dead = true;
    let found = check(&s);
    assert_eq!(found.iter().filter(|e| e.dead).count(), 1);
}

#[test]
fn empty_frame_with_clutter_has_no_embryos() {
    let mut s = coarse(11, 0, false, 0.0);
    s.glass_edge = Some(GlassEdge {
        point_px: (600.0, 500.0),
        angle_deg: 20.0,
        step: 0.7,
        line_darkness: 0.5,
    });
    s.shadows = vec![Shadow {
        center_px: (300.0, 300.0),
        radius_px: 70.0,
        depth: 0.35,
    }];
    s.pipette = Some(Pipette::typical((900.0, 400.0), 4.0));
    assert!(s.embryos.is_empty());
    check(&s);
}

#[test]
fn partial_neighbours_at_the_border_are_not_reported() {
    for seed in [12, 13] {
        let s = Scene::random(
            seed,
            &SceneOptions {
                um_per_px: 4.0,
                embryos: 2,
                partial_neighbours: true,
                ..SceneOptions::default()
            },
        );
        assert!(
            s.embryos.len() > whole(&s).len(),
            "seed {seed} has a partial embryo"
        );
        check(&s);
    }
}

#[test]
fn random_hard_scenes() {
    // Unseen seeds with every difficulty switched on at once.
    for seed in 100..106 {
        let s = Scene::random(
            seed,
            &SceneOptions {
                um_per_px: 4.0,
                embryos: 3,
                touching: seed % 2 == 0,
                dead_fraction: 0.3,
                partial_neighbours: seed % 3 == 0,
                max_gradient_ratio: 3.0,
                max_vignetting: 0.3,
                glass_edge_probability: 0.5,
                max_shadows: 2,
                noise_sigma: 4.0,
                pipette: seed % 2 == 1,
                ..SceneOptions::default()
            },
        );
        check(&s);
    }
}

#[test]
fn same_frame_same_answer() {
    let s = coarse(14, 3, true, 0.3);
    let mut px = Vec::new();
    render(&s, 0.0, &mut px);
    let view = ImageView::packed(&px, s.width, s.height).expect("fits");
    let cfg = DetectConfig {
        um_per_px: 4.0,
        ..DetectConfig::default()
    };
    let mut det = vision::Detector::new();
    let a = det.detect(&view, &cfg).expect("ok");
    let b = det.detect(&view, &cfg).expect("ok");
    assert_eq!(a, b);
    assert_eq!(a, detect_embryos(&view, &cfg).expect("ok"));
}

#[test]
fn a_region_of_interest_gives_coordinates_in_the_region() {
    let s = coarse(15, 3, false, 0.0);
    let mut px = Vec::new();
    render(&s, 0.0, &mut px);
    let view = ImageView::packed(&px, s.width, s.height).expect("fits");
    let cfg = DetectConfig {
        um_per_px: 4.0,
        ..DetectConfig::default()
    };
    let t = &s.embryos[0];
    let half = t.chorion_diameter_px * 0.75;
    let x0 = (t.center_px.0 - half).max(0.0) as usize;
    let y0 = (t.center_px.1 - half).max(0.0) as usize;
    let w = ((2.0 * half) as usize).min(s.width - x0);
    let h = ((2.0 * half) as usize).min(s.height - y0);
    let roi = view.sub(x0, y0, w, h).expect("inside");
    let found = detect_embryos(&roi, &cfg).expect("ok");
    // Neighbours are cut by the region's border, so only this embryo is whole.
    let near: Vec<_> = found
        .iter()
        .filter(|e| {
            (e.center.0 + x0 as f64 - t.center_px.0).hypot(e.center.1 + y0 as f64 - t.center_px.1) < 5.0
        })
        .collect();
    assert_eq!(near.len(), 1, "{found:?}");
}
