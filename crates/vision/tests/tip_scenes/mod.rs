//! Pipette-tip scenes from the independent `altsim` model, shared by the
//! golden test (`tests/golden_tip.rs`) and the example that writes them for
//! OpenCV (`examples/tip_frames.rs`, then `testdata/golden/make_tip.py`).
//!
//! Each case is a frame with a pipette whose apex is known, and a template
//! cut from a *different* rendering of the same pipette (other light, other
//! noise, clear field, in focus), as a user would cut one from their rig.

#![allow(dead_code)] // each includer uses a different part

use altsim::rng::Stream;
use altsim::{Lighting, Microscope, Pipette, Scene, Side};

/// One test frame and its template.
pub struct TipCase {
    /// A short name: the kind and the index.
    pub name: String,
    /// What the case exercises: clear, yolk, cell, shaft, gradient or full.
    pub kind: &'static str,
    /// The frame, `w x h`.
    pub frame: Vec<u8>,
    /// Frame width.
    pub w: usize,
    /// Frame height.
    pub h: usize,
    /// The template, `tw x th`.
    pub templ: Vec<u8>,
    /// Template width.
    pub tw: usize,
    /// Template height.
    pub th: usize,
    /// The apex inside the template.
    pub offset: (usize, usize),
    /// The apex in the frame (altsim's truth).
    pub tip: (f64, f64),
}

/// FNV-1a of a byte string: ties the committed goldens to the frames they were made from.
pub fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

const SIDES: [Side; 4] = [Side::Right, Side::Left, Side::Top, Side::Bottom];

/// The template box around the apex: along the shaft 52 px, 12 px ahead, 20 px to each side.
fn template_box(side: Side) -> (usize, usize, (usize, usize)) {
    match side {
        Side::Right => (64, 40, (12, 20)),
        Side::Left => (64, 40, (52, 20)),
        Side::Top => (40, 64, (20, 52)),
        Side::Bottom => (40, 64, (20, 12)),
    }
}

fn pipette(rng: &mut Stream, side: Side, tip: (f64, f64), shaft: bool) -> Pipette {
    let mut p = Pipette::from_side(side, tip, rng.range(-15.0, 15.0));
    p.tip_radius_um = rng.range(4.0, 8.0);
    p.shaft_radius_um = rng.range(35.0, 60.0);
    // A self-similar shaft: the taper is over within a few tip widths, then parallel.
    p.taper_um = if shaft {
        rng.range(20.0, 40.0)
    } else {
        rng.range(150.0, 300.0)
    };
    p.bevel_deg = rng.range(0.0, 45.0);
    p.wall_fraction = rng.range(0.2, 0.4);
    p.wall_darkness = rng.range(0.4, 0.7);
    p
}

/// The template: the same pipette on a clear, evenly lit field, in focus, other noise.
fn template(p: &Pipette, side: Side, seed: u64) -> (Vec<u8>, usize, usize, (usize, usize)) {
    let (tw, th, off) = template_box(side);
    let um_per_px = altsim::Optics::default().um_per_px;
    let t = p
        .template(um_per_px, (tw, th), off, seed ^ 0x7E57)
        .expect("the template box fits");
    (t, tw, th, off)
}

/// The frame of case `k` of `kind`, `w x h`.
fn case(k: usize, kind: &'static str, w: usize, h: usize) -> TipCase {
    let seed = 1000 + k as u64;
    let mut rng = Stream::new(seed, 7);
    let side = SIDES[k % 4];
    let mut scene = Scene::empty(w, h, seed);
    scene.lighting = Lighting {
        level: rng.range(150.0, 220.0),
        gradient_ratio: if kind == "gradient" {
            3.0
        } else {
            rng.range(1.0, 2.5)
        },
        gradient_angle_deg: rng.range(0.0, 360.0),
        hot_spot: Some(altsim::HotSpot {
            center_px: (rng.range(0.0, w as f64), rng.range(0.0, h as f64)),
            radius_px: rng.range(0.2, 0.5) * w as f64,
            gain: rng.range(0.05, 0.3),
        }),
        vignetting: rng.range(0.0, 0.3),
    };
    let (fw, fh) = (w as f64, h as f64);
    let margin = 70.0;
    let mut tip = (rng.range(margin, fw - margin), rng.range(margin, fh - margin));
    if kind == "yolk" || kind == "cell" || kind == "full" {
        // An embryo whose target (the yolk, or a cell cap of some size) is well inside the frame.
        let inside = |p: (f64, f64)| p.0 > margin && p.0 < fw - margin && p.1 > margin && p.1 < fh - margin;
        let mut target = (0.5 * fw, 0.5 * fh);
        for _ in 0..50 {
            let centre = (rng.range(0.4, 0.6) * fw, rng.range(0.4, 0.6) * fh);
            let e = altsim::random_embryo(&mut rng, centre, scene.optics.um_per_px);
            scene.embryos = vec![e];
            let t = scene.truth();
            let (yolk, cell) = (&t.embryos[0].yolk, &t.embryos[0].cell);
            target = if kind == "cell" { cell.center } else { yolk.center };
            if inside(target) && (kind != "cell" || cell.axes.1 > 0.2 * yolk.axes.1) {
                break;
            }
        }
        let t = scene.truth();
        let r = 0.25 * t.embryos[0].yolk.axes.1;
        tip = (
            (target.0 + rng.range(-r, r)).clamp(margin, fw - margin),
            (target.1 + rng.range(-r, r)).clamp(margin, fh - margin),
        );
    }
    let mut p = pipette(&mut rng, side, tip, kind == "shaft");
    p.height_um = rng.range(-20.0, 20.0);
    let (templ, tw, th, offset) = template(&p, side, seed);
    scene.pipette = Some(p);
    let defocus = rng.range(-15.0, 15.0);
    let frame = Microscope::new(scene).render(defocus, k as u64);
    TipCase {
        name: format!("{kind}_{k:02}"),
        kind,
        frame,
        w,
        h,
        templ,
        tw,
        th,
        offset,
        tip,
    }
}

/// Every case, rendered once per test binary.
pub fn cases() -> &'static [TipCase] {
    static CASES: std::sync::OnceLock<Vec<TipCase>> = std::sync::OnceLock::new();
    CASES.get_or_init(render_cases)
}

/// Every case: 640 x 480 frames of clear field, tips over yolk and cells, self-similar
/// shafts and 3:1 gradients, and two full 1280 x 1024 frames over yolk.
fn render_cases() -> Vec<TipCase> {
    let mut out = Vec::new();
    let plan: [(&'static str, usize); 5] = [
        ("clear", 12),
        ("yolk", 8),
        ("cell", 6),
        ("shaft", 6),
        ("gradient", 4),
    ];
    let mut k = 0;
    for (kind, n) in plan {
        for _ in 0..n {
            out.push(case(k, kind, 640, 480));
            k += 1;
        }
    }
    for _ in 0..2 {
        out.push(case(k, "full", 1280, 1024));
        k += 1;
    }
    out
}
