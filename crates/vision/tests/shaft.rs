//! The pipette's shaft direction measured from two frames with the pipette
//! moved across its axis between them, on two independent renderers:
//! `synth` (the simulator's: a dark tapered wedge) and `altsim` (a bevelled
//! tube with a wall, phase contrast and shot noise), each with embryos in
//! the frame, uneven light, and the guess off by up to 8 degrees.

use vision::{shaft_direction, ImageView, ShaftSearch};

fn search(guess_deg: f64) -> ShaftSearch {
    ShaftSearch {
        guess_deg,
        ..ShaftSearch::default()
    }
}

/// `tip` moved by `px` across the direction `angle_deg`.
fn across(tip: (f64, f64), angle_deg: f64, px: f64) -> (f64, f64) {
    let a = angle_deg.to_radians();
    (tip.0 - px * a.sin(), tip.1 + px * a.cos())
}

#[test]
fn the_shaft_s_angle_is_measured_on_synth_frames() {
    let mut worst: f64 = 0.0;
    for (seed, angle, guess, tip) in [
        (300u64, 4.0f64, 0.0, (850.0, 500.0)),
        (301, -6.0, 0.0, (900.0, 420.0)),
        (302, 0.0, 5.0, (800.0, 600.0)),
        (303, 187.0, 180.0, (400.0, 500.0)),
        (304, 92.0, 90.0, (640.0, 420.0)),
        (305, -2.5, -8.0, (950.0, 300.0)),
    ] {
        let opts = synth::SceneOptions {
            embryos: 2,
            pipette: true,
            ..synth::SceneOptions::default()
        };
        let mut scene = synth::Scene::random(seed, &opts);
        // The tip over clear medium, as it is raised for the measurement
        // (synth draws a chorion dented under a tip that stands in it).
        let clear = |t: (f64, f64)| {
            scene.embryos.iter().all(|e| {
                let r = 0.5 * e.semi_axes_px().0.max(e.semi_axes_px().1) * 2.0;
                (t.0 - e.center_px.0).hypot(t.1 - e.center_px.1) > r + 30.0
            })
        };
        let (w, h) = (scene.width as f64, scene.height as f64);
        let a = angle.to_radians();
        let room = |t: (f64, f64)| {
            let end = (t.0 + 420.0 * a.cos(), t.1 + 420.0 * a.sin());
            (60.0..w - 60.0).contains(&end.0) && (60.0..h - 60.0).contains(&end.1)
        };
        // The clear place nearest the one asked for.
        let mut places: Vec<(f64, f64)> = (0..23 * 17)
            .map(|k| (f64::from(100 + 48 * (k % 23)), f64::from(100 + 48 * (k / 23))))
            .collect();
        places.sort_by(|p, q| {
            (p.0 - tip.0)
                .hypot(p.1 - tip.1)
                .total_cmp(&(q.0 - tip.0).hypot(q.1 - tip.1))
        });
        let tip = std::iter::once(tip)
            .chain(places)
            .find(|&t| clear(t) && clear(across(t, guess, 40.0)) && room(t))
            .unwrap_or_else(|| panic!("seed {seed}: no clear place for the tip"));
        let (mut fa, mut fb) = (Vec::new(), Vec::new());
        let moved = across(tip, guess, 40.0);
        for (t, out) in [(tip, &mut fa), (moved, &mut fb)] {
            let mut p = synth::Pipette::typical(t, scene.um_per_px);
            p.angle_deg = angle;
            scene.pipette = Some(p);
            synth::render(&scene, 0.0, out);
        }
        let a = ImageView::packed(&fa, scene.width, scene.height).expect("frame fits");
        let b = ImageView::packed(&fb, scene.width, scene.height).expect("frame fits");
        let got = shaft_direction(&a, &b, (tip, moved), &search(guess))
            .unwrap_or_else(|| panic!("seed {seed}: no shaft"));
        worst = worst.max((got - angle).abs());
    }
    eprintln!("synth: worst angle error {worst:.2} deg");
    assert!(worst < 1.5, "worst {worst:.2} deg");
}

#[test]
fn the_shaft_s_angle_is_measured_on_altsim_frames_and_a_still_pipette_gives_none() {
    let mut worst: f64 = 0.0;
    for (seed, side, tilt, guess_off, tip) in [
        (400u64, altsim::Side::Right, 5.0, -5.0, (850.0, 520.0)),
        (401, altsim::Side::Right, -7.0, 0.0, (900.0, 400.0)),
        (402, altsim::Side::Left, 3.0, 4.0, (380.0, 560.0)),
        (403, altsim::Side::Top, -4.0, 2.0, (640.0, 380.0)),
        (404, altsim::Side::Right, 0.0, 8.0, (820.0, 640.0)),
    ] {
        let scene = altsim::Scene::random(seed, &altsim::SceneOptions::default());
        let mut m = altsim::Microscope::new(scene.clone());
        let angle = altsim::Pipette::from_side(side, tip, tilt).angle_deg;
        let guess = angle + guess_off;
        let moved = across(tip, guess, 40.0);
        m.set_pipette(Some(altsim::Pipette::from_side(side, tip, tilt)));
        let fa = m.render(0.0, 2 * seed);
        m.set_pipette(Some(altsim::Pipette::from_side(side, moved, tilt)));
        let fb = m.render(0.0, 2 * seed + 1);
        let a = ImageView::packed(&fa, scene.width, scene.height).expect("frame fits");
        let b = ImageView::packed(&fb, scene.width, scene.height).expect("frame fits");
        let got = shaft_direction(&a, &b, (tip, moved), &search(guess))
            .unwrap_or_else(|| panic!("seed {seed}: no shaft"));
        worst = worst.max((got - angle).abs());
    }
    eprintln!("altsim: worst angle error {worst:.2} deg");
    assert!(worst < 1.5, "worst {worst:.2} deg");
    // The pipette did not move (or is not there): two frames of noise give nothing.
    let mut none = 0;
    for seed in 410..415u64 {
        let scene = altsim::Scene::random(seed, &altsim::SceneOptions::default());
        let mut m = altsim::Microscope::new(scene.clone());
        m.set_pipette(None);
        let (fa, fb) = (m.render(0.0, 1), m.render(0.0, 2));
        let a = ImageView::packed(&fa, scene.width, scene.height).expect("frame fits");
        let b = ImageView::packed(&fb, scene.width, scene.height).expect("frame fits");
        let tips = ((850.0, 500.0), (850.0, 540.0));
        none += usize::from(shaft_direction(&a, &b, tips, &search(0.0)).is_none());
    }
    assert_eq!(none, 5, "{none} of 5 frame pairs without a pipette gave no shaft");
}
