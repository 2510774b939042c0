//! Embryos cut by the frame's border, reported apart from the whole ones
//! (`Detector::partial`), on scenes of two independent renderers: `synth`
//! (the simulator's renderer) and `altsim` (other optics, light, pipette
//! and sensor; it shares no code with synth). Each test names its model.
//!
//! A cut embryo must be reported with a bound that holds every part of its
//! chorion inside the frame, and not absurdly larger; nothing else at the
//! border (the pipette coming in, a glass edge) may be reported; and the
//! whole embryos are what `detect` gives without the partial search
//! (checked by the golden and scene tests, which are unchanged).

use vision::{DetectConfig, Detector, ImageView, PartialEmbryo};

/// A chorion in the frame's pixels: centre, semi-axes (major, minor), angle.
#[derive(Debug, Clone, Copy)]
struct Chorion {
    center: (f64, f64),
    semi: (f64, f64),
    angle_deg: f64,
}

impl Chorion {
    /// Points of the outline (every degree) inside a `w x h` frame.
    fn in_frame(&self, w: usize, h: usize) -> Vec<(f64, f64)> {
        let (c, s) = (
            self.angle_deg.to_radians().cos(),
            self.angle_deg.to_radians().sin(),
        );
        (0..360)
            .map(|k| {
                let t = (k as f64).to_radians();
                let (u, v) = (self.semi.0 * t.cos(), self.semi.1 * t.sin());
                (self.center.0 + u * c - v * s, self.center.1 + u * s + v * c)
            })
            .filter(|p| p.0 >= 0.0 && p.1 >= 0.0 && p.0 <= w as f64 - 1.0 && p.1 <= h as f64 - 1.0)
            .collect()
    }

    /// True when the outline leaves the frame.
    fn cut(&self, w: usize, h: usize) -> bool {
        self.in_frame(w, h).len() < 360
    }
}

/// Detects on `px` and returns the partial embryos.
fn partial_of(px: &[u8], w: usize, h: usize, um_per_px: f64) -> (usize, Vec<PartialEmbryo>) {
    let view = ImageView::packed(px, w, h).expect("fits");
    let cfg = DetectConfig {
        um_per_px,
        ..DetectConfig::default()
    };
    let mut det = Detector::new();
    let whole = det.detect(&view, &cfg).expect("valid config").len();
    (whole, det.partial().to_vec())
}

/// Checks the partial embryos `found` against the chorions of a scene:
/// each cut chorion with at least `min_seen` of its outline in the frame is
/// held by one bound (within 3 px), every bound is a cut chorion's (its
/// fitted centre near that chorion's), and no bound is larger than the
/// largest accepted chorion (700 px across at 2 um/px) needs. Returns how
/// many cut chorions were required to be found.
fn check(
    found: &[PartialEmbryo],
    chorions: &[Chorion],
    (w, h): (usize, usize),
    shaft: Option<((f64, f64), f64)>,
    what: &str,
) -> usize {
    let cut: Vec<&Chorion> = chorions.iter().filter(|c| c.cut(w, h)).collect();
    let mut required = 0;
    for c in &cut {
        let seen = c.in_frame(w, h);
        if (seen.len() as f64) < 0.25 * 360.0 || shaft.is_some_and(|s| crosses(s, &seen)) {
            continue;
        }
        required += 1;
        let holds = |p: &PartialEmbryo| {
            let ((bx, by), br) = p.bound;
            seen.iter().all(|q| (q.0 - bx).hypot(q.1 - by) <= br + 3.0)
        };
        assert!(
            found.iter().any(holds),
            "{what}: cut chorion {c:?} not held by {found:?}"
        );
    }
    for p in found {
        let near = cut
            .iter()
            .any(|c| (p.center.0 - c.center.0).hypot(p.center.1 - c.center.1) < 0.25 * c.semi.0);
        assert!(near, "{what}: {p:?} is no cut chorion's: {cut:?}");
        assert!(p.bound.1 <= 1.2 * 350.0, "{what}: bound too large: {p:?}");
        assert!((0.0..=1.0).contains(&p.support) && (0.0..=1.0).contains(&p.visible));
    }
    required
}

/// Whether a pipette whose tip is at `tip` and whose shaft goes off along
/// `angle_deg` passes within 40 px of any of `seen`: its border then splits
/// a sliver's arc into pieces too short to fit (a known limit).
fn crosses((tip, angle_deg): ((f64, f64), f64), seen: &[(f64, f64)]) -> bool {
    let (c, s) = (angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
    seen.iter().any(|q| {
        let (dx, dy) = (q.0 - tip.0, q.1 - tip.1);
        dx * c + dy * s > 0.0 && (dy * c - dx * s).abs() < 40.0
    })
}

/// A synth scene drawn from `seed` and `opts` with the pipette in view, and its frame in focus.
fn synth_frame(seed: u64, opts: synth::SceneOptions) -> (synth::Scene, Vec<u8>) {
    let scene = synth::Scene::random(
        seed,
        &synth::SceneOptions {
            pipette: true,
            ..opts
        },
    );
    let mut px = Vec::new();
    synth::render(&scene, 0.0, &mut px);
    (scene, px)
}

fn synth_chorions(scene: &synth::Scene) -> Vec<Chorion> {
    scene
        .embryos
        .iter()
        .map(|e| {
            let (a, b) = e.semi_axes_px();
            Chorion {
                center: e.center_px,
                semi: (a, b),
                angle_deg: e.angle_deg,
            }
        })
        .collect()
}

fn altsim_chorions(scene: &altsim::Scene) -> Vec<Chorion> {
    scene
        .embryos
        .iter()
        .map(|e| Chorion {
            center: e.chorion.center,
            semi: (0.5 * e.chorion.axes.0, 0.5 * e.chorion.axes.1),
            angle_deg: e.chorion.angle_deg,
        })
        .collect()
}

#[test]
fn synth_embryos_cut_by_the_border_are_held_by_their_bounds() {
    // Model: synth. Scenes with one or two embryos beyond a border, a whole
    // one, the pipette in view and uneven light.
    let mut required = 0;
    for seed in 0..24u64 {
        let (scene, px) = synth_frame(
            700 + seed,
            synth::SceneOptions {
                embryos: 1,
                partial_neighbours: true,
                ..synth::SceneOptions::default()
            },
        );
        let (_, found) = partial_of(&px, scene.width, scene.height, scene.um_per_px);
        let what = format!("synth seed {}", 700 + seed);
        let shaft = scene.pipette.as_ref().map(|p| (p.tip_px, p.angle_deg));
        required += check(
            &found,
            &synth_chorions(&scene),
            (scene.width, scene.height),
            shaft,
            &what,
        );
    }
    assert!(required >= 16, "only {required} cut embryos were checked");
}

#[test]
fn altsim_embryos_cut_by_the_border_are_held_by_their_bounds() {
    // Model: altsim. A random dish, then an embryo placed across each of
    // two borders; a pipette comes in from a third side.
    let mut required = 0;
    for seed in 0..16u64 {
        let mut scene = altsim::Scene::random(
            900 + seed,
            &altsim::SceneOptions {
                embryos: 1,
                ..altsim::SceneOptions::default()
            },
        );
        let mut rng = altsim::rng::Stream::new(seed, 0xED6E);
        let (w, h) = (scene.width as f64, scene.height as f64);
        let sides = [
            altsim::Side::Right,
            altsim::Side::Top,
            altsim::Side::Left,
            altsim::Side::Bottom,
        ];
        let cut_sides = [sides[seed as usize % 4], sides[(seed as usize + 1) % 4]];
        for side in cut_sides {
            // A chorion of about 600 px, its centre 0.3-0.7 of a radius beyond the border.
            let out = rng.range(0.3, 0.7) * 300.0;
            let along = rng.range(0.3, 0.7);
            let c = match side {
                altsim::Side::Right => (w + out, along * h),
                altsim::Side::Left => (-out, along * h),
                altsim::Side::Top => (along * w, -out),
                altsim::Side::Bottom => (along * w, h + out),
            };
            let e = altsim::random_embryo(&mut rng, c, scene.optics.um_per_px);
            let clear = scene.embryos.iter().all(|o| {
                (o.chorion.center.0 - c.0).hypot(o.chorion.center.1 - c.1)
                    > 0.5 * (o.chorion.axes.0 + e.chorion.axes.0) + 4.0
            });
            if clear {
                scene.embryos.push(e);
            }
        }
        let entry = sides[(seed as usize + 2) % 4];
        let tip = match entry {
            altsim::Side::Right => (0.7 * w, 0.5 * h),
            altsim::Side::Left => (0.3 * w, 0.5 * h),
            altsim::Side::Top => (0.5 * w, 0.3 * h),
            altsim::Side::Bottom => (0.5 * w, 0.7 * h),
        };
        scene.pipette = Some(altsim::Pipette::from_side(entry, tip, rng.range(-6.0, 6.0)));
        let chorions = altsim_chorions(&scene);
        let shaft = scene.pipette.as_ref().map(|p| (p.tip_px, p.angle_deg));
        let (sw, sh) = (scene.width, scene.height);
        let um = scene.optics.um_per_px;
        let px = altsim::Microscope::new(scene).render(0.0, seed);
        let (_, found) = partial_of(&px, sw, sh, um);
        required += check(
            &found,
            &chorions,
            (sw, sh),
            shaft,
            &format!("altsim seed {}", 900 + seed),
        );
    }
    assert!(required >= 20, "only {required} cut embryos were checked");
}

#[test]
fn a_pipette_or_a_glass_edge_at_the_border_is_no_partial_embryo() {
    // Model: synth (pipette from the right, glass edges) and altsim
    // (pipette from every side). No embryo is cut by the border.
    for seed in 0..6u64 {
        let (scene, px) = synth_frame(
            800 + seed,
            synth::SceneOptions {
                embryos: 2,
                glass_edge_probability: 1.0,
                ..synth::SceneOptions::default()
            },
        );
        let (_, found) = partial_of(&px, scene.width, scene.height, scene.um_per_px);
        assert_eq!(found, [], "synth seed {}", 800 + seed);
    }
    let sides = [
        altsim::Side::Right,
        altsim::Side::Top,
        altsim::Side::Left,
        altsim::Side::Bottom,
    ];
    for (k, side) in sides.into_iter().enumerate() {
        let mut scene = altsim::Scene::random(
            950 + k as u64,
            &altsim::SceneOptions {
                embryos: 2,
                ..altsim::SceneOptions::default()
            },
        );
        let (w, h) = (scene.width as f64, scene.height as f64);
        scene.pipette = Some(altsim::Pipette::from_side(side, (0.5 * w, 0.5 * h), 4.0));
        let (sw, sh) = (scene.width, scene.height);
        let um = scene.optics.um_per_px;
        let px = altsim::Microscope::new(scene).render(0.0, k as u64);
        let (_, found) = partial_of(&px, sw, sh, um);
        assert_eq!(found, [], "altsim pipette from {side:?}");
    }
}

#[test]
fn altsim_slivers_as_shallow_as_the_dish_memory_assumes_are_reported() {
    // Model: altsim, no pipette in view (the job parks it out of view for
    // its detections). The dish memory (control's `dish::unlooked`) counts
    // a chorion that reaches 0.15 of its radius into a view as one the
    // detector reported there; here chorions cut 0.15-0.3 of a radius deep
    // must each be held by a partial embryo's bound.
    let (mut found, mut tried) = (0, 0);
    for seed in 0..24u64 {
        let mut scene = altsim::Scene::random(
            950 + seed,
            &altsim::SceneOptions {
                embryos: 1,
                ..altsim::SceneOptions::default()
            },
        );
        let mut rng = altsim::rng::Stream::new(seed, 0x51EE);
        let (w, h) = (scene.width as f64, scene.height as f64);
        let mut e = altsim::random_embryo(&mut rng, (0.0, 0.0), scene.optics.um_per_px);
        let r = 0.5 * e.chorion.axes.0;
        let out = r - rng.range(0.15, 0.3) * r;
        let along = rng.range(0.3, 0.7);
        e.chorion.center = match seed % 4 {
            0 => (w + out, along * h),
            1 => (along * w, -out),
            2 => (-out, along * h),
            _ => (along * w, h + out),
        };
        let c = e.chorion.center;
        let clear = scene.embryos.iter().all(|o| {
            (o.chorion.center.0 - c.0).hypot(o.chorion.center.1 - c.1)
                > 0.5 * (o.chorion.axes.0 + e.chorion.axes.0) + 4.0
        });
        if !clear {
            continue;
        }
        scene.embryos.push(e);
        scene.pipette = None;
        let sliver = altsim_chorions(&scene)[scene.embryos.len() - 1];
        let (sw, sh, um) = (scene.width, scene.height, scene.optics.um_per_px);
        let px = altsim::Microscope::new(scene).render(0.0, seed);
        let (_, partial) = partial_of(&px, sw, sh, um);
        let seen = sliver.in_frame(sw, sh);
        tried += 1;
        let held = partial.iter().any(|p| {
            let ((bx, by), br) = p.bound;
            seen.iter().all(|q| (q.0 - bx).hypot(q.1 - by) <= br + 3.0)
        });
        assert!(
            held,
            "altsim seed {}: sliver {sliver:?} not held by {partial:?}",
            950 + seed
        );
        found += 1;
    }
    assert!(tried >= 18, "only {tried} slivers placed");
    assert_eq!(found, tried);
}
