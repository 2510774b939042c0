//! Whole-renderer behaviour: determinism, focus curve, options, pipette, dents.

use crate::*;

fn brenner(img: &[u8], w: usize) -> u64 {
    img.chunks(w)
        .map(|row| {
            (2..w)
                .map(|x| {
                    let d = i64::from(row[x]) - i64::from(row[x - 2]);
                    (d * d) as u64
                })
                .sum::<u64>()
        })
        .sum()
}

fn small(seed: u64) -> Scene {
    // Quarter-resolution optics keep the tests fast while every structure is present.
    let opts = SceneOptions {
        width: 320,
        height: 256,
        um_per_px: 8.0,
        embryos: 1,
        max_gradient_ratio: 3.0,
        max_vignetting: 0.3,
        glass_edge_probability: 0.5,
        max_shadows: 2,
        ..SceneOptions::default()
    };
    Scene::random(seed, &opts)
}

#[test]
fn same_seed_same_bytes_and_noise_changes_per_frame() {
    let mut a = Renderer::new(small(3));
    let mut b = Renderer::new(small(3));
    let (mut fa, mut fb) = (Vec::new(), Vec::new());
    a.render(37.0, 5, &mut fa);
    b.render(37.0, 5, &mut fb);
    assert_eq!(fa, fb);
    let mut f6 = Vec::new();
    a.render(37.0, 6, &mut f6);
    assert_ne!(fa, f6, "fresh noise each frame");
    // The free function gives the renderer's frame 0.
    let mut g = Vec::new();
    render(&small(3), 37.0, &mut g);
    a.render(37.0, 0, &mut f6);
    assert_eq!(g, f6);
    let mut other = Vec::new();
    render(&small(4), 37.0, &mut other);
    assert_ne!(g, other);
}

#[test]
fn output_has_the_scene_size_and_empty_scenes_do_not_panic() {
    let mut out = vec![9u8; 3];
    render(
        &Scene {
            width: 17,
            height: 5,
            ..Scene::default()
        },
        0.0,
        &mut out,
    );
    assert_eq!(out.len(), 85);
    render(
        &Scene {
            width: 0,
            height: 0,
            ..Scene::default()
        },
        f64::NAN,
        &mut out,
    );
    assert!(out.is_empty());
    let mut s = small(1);
    s.pipette = Some(Pipette {
        tip_px: (f64::NAN, 1e300),
        ..Pipette::typical((0.0, 0.0), 8.0)
    });
    render(&s, f64::INFINITY, &mut out);
    assert_eq!(out.len(), 320 * 256);
}

#[test]
fn brenner_peaks_in_focus_and_falls_smoothly_over_hundreds_of_um() {
    for seed in [1, 2, 3] {
        // Full optics (2 um/px), half a frame, to see the real textures.
        let opts = SceneOptions {
            width: 640,
            height: 640,
            embryos: 1,
            ..SceneOptions::default()
        };
        let mut r = Renderer::new(Scene::random(seed, &opts));
        let mut img = Vec::new();
        let mut curve = Vec::new();
        for i in -8..=8 {
            let d = f64::from(i) * 100.0;
            r.render(d, 0, &mut img);
            curve.push((d, brenner(&img, 640)));
        }
        let best = curve.iter().max_by_key(|c| c.1).map(|c| c.0);
        assert_eq!(best, Some(0.0), "seed {seed}: {curve:?}");
        // Falling on both sides, step by step, out to 800 um.
        for k in 0..8 {
            assert!(
                curve[k].1 < curve[k + 1].1,
                "seed {seed} rising side at {}: {curve:?}",
                curve[k].0
            );
            assert!(
                curve[16 - k].1 < curve[15 - k].1,
                "seed {seed} falling side: {curve:?}"
            );
        }
        // The fine search resolves 50 um around the peak.
        r.render(50.0, 0, &mut img);
        let b50 = brenner(&img, 640);
        r.render(-25.0, 0, &mut img);
        let b25 = brenner(&img, 640);
        assert!(b50 < b25 && b25 < curve[8].1);
    }
}

#[test]
fn dead_embryos_are_darker_inside_than_live_ones() {
    let mut s = Scene {
        width: 320,
        height: 256,
        um_per_px: 8.0,
        noise_sigma: 0.0,
        ..Scene::default()
    };
    s.embryos.push(EmbryoSpec::typical((160.0, 128.0), 8.0));
    let mut live = Vec::new();
    render(&s, 0.0, &mut live);
    s.embryos[0].dead = true;
    let mut dead = Vec::new();
    render(&s, 0.0, &mut dead);
    let mean = |img: &[u8]| -> f64 {
        let px: Vec<f64> = (110..210).map(|x| f64::from(img[128 * 320 + x])).collect();
        px.iter().sum::<f64>() / px.len() as f64
    };
    assert!(mean(&dead) < 0.8 * mean(&live));
    // Clear medium in the corner is about the illumination level.
    assert!((f64::from(live[5 * 320 + 5]) - 180.0 * 0.9).abs() < 20.0);
}

#[test]
fn illumination_gradient_ratio_is_honoured() {
    let mut s = Scene {
        width: 200,
        height: 100,
        noise_sigma: 0.0,
        ..Scene::default()
    };
    s.illumination = Illumination {
        gradient_ratio: 3.0,
        gradient_angle_deg: 0.0,
        vignetting: 0.0,
        level: 120.0,
    };
    let mut img = Vec::new();
    render(&s, 0.0, &mut img);
    let left = f64::from(img[50 * 200]);
    let right = f64::from(img[50 * 200 + 199]);
    assert!((right / left - 3.0).abs() < 0.15, "{left} -> {right}");
}

#[test]
fn pipette_is_drawn_dark_at_its_tip_and_sharp_only_in_its_own_focus() {
    let mut s = Scene {
        width: 320,
        height: 200,
        noise_sigma: 0.0,
        ..Scene::default()
    };
    s.pipette = Some(Pipette::typical((150.0, 100.0), 2.0));
    let mut r = Renderer::new(s.clone());
    let mut img = Vec::new();
    r.render(0.0, 0, &mut img);
    let bg = f64::from(img[100 * 320 + 100]);
    let col: Vec<u8> = (80..120).map(|y| img[y * 320 + 200]).collect();
    let darkest = f64::from(*col.iter().min().unwrap_or(&255));
    assert!(darkest < 0.5 * bg, "shaft walls dark: {col:?}");
    let sharp_b = brenner(&img, 320);
    r.set_pipette(Some(Pipette {
        defocus_um: 300.0,
        ..Pipette::typical((150.0, 100.0), 2.0)
    }));
    r.render(0.0, 0, &mut img);
    assert!(brenner(&img, 320) < sharp_b / 2);
    r.set_pipette(None);
    r.render(0.0, 0, &mut img);
    assert!(img.iter().all(|&v| (f64::from(v) - bg).abs() < 25.0));
}

#[test]
fn pressing_dents_the_ring_until_pierced_and_injection_shows_a_bolus() {
    let mut s = Scene {
        width: 800,
        height: 700,
        noise_sigma: 0.0,
        ..Scene::default()
    };
    s.embryos.push(EmbryoSpec {
        aspect: 1.0,
        angle_deg: 0.0,
        ..EmbryoSpec::typical((350.0, 350.0), 2.0)
    });
    let a = s.embryos[0].semi_axes_px().0;
    let mut r = Renderer::new(s.clone());
    let mut plain = Vec::new();
    r.render(0.0, 0, &mut plain);
    // Tip pushed 20 px into the ring at the right.
    let tip = (350.0 + a - 20.0, 350.0);
    r.set_pipette(Some(Pipette::typical(tip, 2.0)));
    let mut pressed = Vec::new();
    r.render(0.0, 0, &mut pressed);
    let ring_x = (350.0 + a).round() as usize;
    let at = |img: &[u8], x: usize, y: usize| f64::from(img[y * 800 + x]);
    // Just above the tip, the undented ring position is now clear and the ring has moved in.
    let y = 335;
    assert!(
        at(&pressed, ring_x, y) > at(&plain, ring_x, y) + 30.0,
        "ring gone from its place"
    );
    assert!(
        at(&pressed, ring_x - 18, y) < at(&plain, ring_x - 18, y) - 30.0,
        "ring pushed in"
    );
    // Pierced: the ring is back where it was.
    let mut pierced = s.clone();
    pierced.embryos[0].pierced = true;
    pierced.pipette = Some(Pipette::typical(tip, 2.0));
    r.set_scene(pierced.clone());
    let mut after = Vec::new();
    r.render(0.0, 0, &mut after);
    assert_eq!(at(&after, ring_x, y), at(&plain, ring_x, y));
    // Injected: the yolk centre changes, matching a fresh render of the same scene.
    let mut injected = pierced;
    injected.embryos[0].injected = true;
    r.set_scene(injected.clone());
    r.render(0.0, 0, &mut after);
    let mut fresh = Vec::new();
    render(&injected, 0.0, &mut fresh);
    assert_eq!(after, fresh, "incremental update equals a full render");
    let (yx, yy) = injected.embryos[0].yolk_center_px();
    let (yx, yy) = (yx.round() as usize, yy.round() as usize);
    assert!((at(&after, yx, yy) - at(&plain, yx, yy)).abs() > 30.0);
}

#[test]
fn a_renderer_follows_a_change_of_frame_size_with_the_pipette_in_view() {
    let mut s = Scene {
        width: 300,
        height: 200,
        ..Scene::default()
    };
    s.pipette = Some(Pipette::typical((150.0, 100.0), 2.0));
    let mut r = Renderer::new(s.clone());
    let mut out = Vec::new();
    r.render(0.0, 0, &mut out);
    r.set_scene(Scene {
        width: 120,
        height: 90,
        ..s
    });
    r.render(0.0, 1, &mut out);
    assert_eq!(out.len(), 120 * 90);
}
