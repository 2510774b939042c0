//! The tip's focus found with the objective, on a second, independent
//! microscope model (`altsim`: pillbox defocus with a diffraction core,
//! phase contrast, its own bevelled pipette, gradient light, shot noise;
//! none of the simulator's optics). The job's search
//! ([`JobConfig::tip_focus_search`]) runs with each frame scored by the
//! tip's template match as the job scores it, and its frames are judged by
//! the job's own rule ([`control::tip_focus::judge`]): a tip standing at a
//! known height over an embryo's yolk is found in its plane, not on the
//! textured sample under it; a dish without a pipette gives no tip.

use altsim::{Microscope, Pipette, Scene, SceneOptions, Side};
use control::autofocus::{AutofocusOutcome, AutofocusSearch};
use control::tip_focus::{judge, TipSample};
use control::JobConfig;
use vision::{ImageView, TipFinder, TipTemplate};

const W: usize = 640;
const H: usize = 480;
/// The objective z that focuses the sample.
const FOCUS_UM: f64 = 4000.0;

/// The job's settings with a focus range around the sample's focus.
fn job() -> JobConfig {
    JobConfig {
        focus_range_um: (0.0, 12_000.0),
        ..JobConfig::default()
    }
}

/// A template of `p` cut from a clear, evenly lit field with the tip in focus.
fn finder(p: &Pipette, um_per_px: f64) -> TipFinder {
    let (size, apex) = ((64, 40), (12, 20));
    let t = p
        .template(um_per_px, size, apex, 77)
        .expect("the template box fits");
    let view = ImageView::new(&t, size.0, size.1, size.0).expect("template view");
    TipFinder::new(TipTemplate::new(&view, apex).expect("template"))
}

/// The job's search and judgement on `scope` with `finder`: the objective
/// z of the tip, or why there is none; and the frames taken.
fn find_tip_plane(
    scope: &mut Microscope,
    finder: &mut TipFinder,
) -> (Result<f64, control::StepError>, usize) {
    let cfg = job();
    let mut s = AutofocusSearch::new(cfg.tip_focus_search(FOCUS_UM)).expect("valid search");
    let mut buf = vec![0u8; W * H];
    let mut samples: Vec<TipSample> = Vec::new();
    while let Some(z) = s.next_z() {
        // altsim's defocus counts the sample's plane from the focal plane:
        // a tip h um above the sample is sharp at FOCUS_UM + h.
        scope
            .render_into(FOCUS_UM - z, samples.len() as u64, &mut buf)
            .expect("sized for the scene");
        let view = ImageView::new(&buf, W, H, W).expect("a whole frame");
        let best = finder.find(&view, -1.0).expect("template fits");
        let score = best.as_ref().map_or(0.0, |m| (1.0 + m.score) / 2.0);
        samples.push((z, score, best.map(|m| m.tip)));
        s.feed(score);
    }
    let outcome = match s.outcome() {
        Some(AutofocusOutcome::Focused { z_um, .. }) => Ok(*z_um),
        Some(AutofocusOutcome::NoFocus { reason, .. }) => Err(*reason),
        None => Err(control::autofocus::NoFocusReason::BudgetSpent),
    };
    let n = samples.len();
    (judge(outcome, &samples, FOCUS_UM, cfg.tip_fine_um), n)
}

fn options(embryos: usize) -> SceneOptions {
    SceneOptions {
        width: W,
        height: H,
        um_per_px: 4.0,
        embryos,
    }
}

#[test]
fn the_objective_finds_the_tip_above_a_textured_yolk() {
    let fine = job().tip_fine_um;
    for (seed, height) in [
        (1, 120.0),
        (2, 260.0),
        (3, 430.0),
        (4, 610.0),
        (5, 880.0),
        (6, 1340.0),
    ] {
        let mut scene = Scene::random(seed, &options(1));
        let yolk = scene.truth().embryos[0].yolk.center;
        let mut p = Pipette::from_side(Side::Right, yolk, 8.0);
        p.height_um = height;
        let mut finder = finder(&p, 4.0);
        scene.pipette = Some(p);
        let (found, frames) = find_tip_plane(&mut Microscope::new(scene), &mut finder);
        let z = found.unwrap_or_else(|e| panic!("scene {seed}: a tip {height} um up: {e}"));
        let err = z - (FOCUS_UM + height);
        println!("scene {seed}: tip {height} um up, found {err:.1} um off in {frames} frames");
        assert!(err.abs() <= fine / 2.0, "scene {seed}: {err:.1} um off");
    }
}

#[test]
fn without_a_pipette_no_tip_is_found() {
    for seed in [9, 10, 11, 12, 13] {
        let mut scope = Microscope::new(Scene::random(seed, &options(2)));
        let mut finder = finder(&Pipette::from_side(Side::Right, (300.0, 200.0), 0.0), 4.0);
        let (found, _) = find_tip_plane(&mut scope, &mut finder);
        assert!(found.is_err(), "scene {seed}: a tip 'found' at {found:?}");
    }
}
