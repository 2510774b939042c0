//! The dish beyond the view: on the simulated rig (sim), embryos lying
//! beyond the frame's edge on the pipette's side, which the shaft used to
//! press, are seen first in their own field and kept clear of; on altsim
//! (another optics, light and embryo model, with a stage turned and
//! mirrored against the camera), the stage map is measured from the
//! embryos' detections.

mod common;

use common::{config, run_with};
use control::dish::{matched_shift, pipette_side_first, StageMap};
use control::sink::Recorded;
use control::{Cancel, MemorySink};
use sim::{SimOptions, SimRig};
use vision::{DetectConfig, Detector, ImageView};

fn run(seed: u64, memory: bool) -> (SimRig, control::JobReport, MemorySink) {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(seed, &opts).expect("sim opens");
    let mut cfg = config(&sim);
    cfg.dish_memory = memory;
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    (sim, report, sink)
}

fn logs(sink: &MemorySink) -> Vec<String> {
    sink.events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Log { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn embryos_beyond_the_frame_on_the_pipette_s_side_are_seen_first_and_never_pressed() {
    // Seeds where the shaft, working near the frame's edge on its side,
    // pressed embryos of the next field that the camera had not seen.
    let mut all_off_centre = 0;
    for seed in [31000u64, 31002] {
        let (sim, _, _) = run(seed, false);
        let blind = sim.truth().contacts.len();
        assert!(blind > 0, "seed {seed}: the case this test is about");

        let (sim, report, sink) = run(seed, true);
        let truth = sim.truth();
        assert_eq!(
            truth.contacts,
            [],
            "seed {seed}: {blind} contacts without the memory"
        );
        assert!(!report.safe_stopped, "seed {seed}: {:?}", report.stop_reason);
        let lines = logs(&sink);
        let map = lines
            .iter()
            .find(|l| l.starts_with("stage map"))
            .unwrap_or_else(|| panic!("seed {seed}: no stage map: {lines:?}"));
        // The simulator's image axes are the stage's, reversed.
        let deg: f64 = map
            .split("x axis at ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|d| d.parse().ok())
            .unwrap_or_else(|| panic!("no angle in {map:?}"));
        assert!((deg.abs() - 180.0).abs() < 0.5, "{map}");
        assert!(
            map.starts_with("stage map (field 0)"),
            "measured on the first field: {map}"
        );
        assert!(!map.contains("mirrored"), "{map}");
        // Each field is worked (its last visit) after its neighbour on the
        // pipette's side (+x in the simulator) was first seen.
        let plan = sim.fields_um();
        let first = |f: usize| report.searched.iter().position(|s| s.field == f);
        let last = |f: usize| report.searched.iter().rposition(|s| s.field == f);
        for (f, p) in plan.iter().enumerate() {
            for (g, q) in plan.iter().enumerate() {
                let beside = (q[0] - p[0] - 3000.0).abs() < 1.0 && (q[1] - p[1]).abs() < 1.0;
                if beside {
                    assert!(
                        first(g) < last(f),
                        "seed {seed}: field {f} worked before field {g} was seen"
                    );
                }
            }
        }
        // Every embryo is accounted for, and all shots went into the yolk.
        assert!(truth.injections.iter().all(|i| i.site == sim::Region::Yolk));
        let fired = report.rows.iter().filter(|r| r.fired).count();
        assert_eq!(truth.injections.len(), fired);
        // What is not injected is skipped, saying what it would press. The
        // memory changed something: an embryo only it knew of was kept
        // clear of by a skip, by an aim off the yolk's centre, or by going
        // in down the pipette's line, whose low end lies over ground
        // another field's view showed.
        let mut remembered = lines
            .iter()
            .filter(|l| {
                l.contains("the embryo seen in field") && l.contains("down the pipette's own line instead")
            })
            .count();
        let off_centre = lines
            .iter()
            .filter(|l| l.contains("off the yolk's centre"))
            .count();
        for r in report.rows.iter().filter(|r| !r.fired) {
            let control::Outcome::Skipped { reason } = &r.outcome else {
                panic!("seed {seed}: embryo {}: {:?}", r.index, r.outcome);
            };
            assert!(reason.contains("would touch"), "seed {seed}: {reason}");
            assert!(
                !reason.contains("the embryo seen in field"),
                "seed {seed}: the way down the line over ground another field showed was not taken: {reason}"
            );
            remembered += usize::from(reason.contains("the embryo seen in field"));
        }
        assert!(remembered + off_centre > 0, "seed {seed}: {:?}", report.rows);
        // An embryo aimed off its yolk's centre, where the way in is clear,
        // is injected there.
        for line in lines.iter().filter(|l| l.contains("off the yolk's centre")) {
            let k: usize = line
                .strip_prefix("embryo ")
                .and_then(|m| m.split(':').next())
                .and_then(|k| k.parse().ok())
                .unwrap_or_else(|| panic!("{line}"));
            assert!(
                report.rows[k - 1].injected,
                "seed {seed}: {line}: {:?}",
                report.rows[k - 1]
            );
        }
        all_off_centre += off_centre;
    }
    assert!(all_off_centre > 0, "no embryo was aimed off its yolk's centre");
}

#[test]
fn the_same_seed_gives_the_same_commands_with_the_memory() {
    let (_, a, sa) = run(31004, true);
    let (_, b, sb) = run(31004, true);
    assert_eq!(sa.events, sb.events);
    assert_eq!(a.elapsed_ns, b.elapsed_ns);
}

/// An altsim scene with every embryo moved by `d` px.
fn shifted(scene: &altsim::Scene, d: (f64, f64)) -> altsim::Scene {
    let mut s = scene.clone();
    for e in &mut s.embryos {
        e.chorion.center = (e.chorion.center.0 + d.0, e.chorion.center.1 + d.1);
        e.yolk.center = (e.yolk.center.0 + d.0, e.yolk.center.1 + d.1);
        e.cap.0 = (e.cap.0 .0 + d.0, e.cap.0 .1 + d.1);
    }
    s
}

#[test]
fn a_stage_turned_and_mirrored_against_the_camera_is_measured_on_altsim() {
    let um_per_px = 2.0;
    let cfg = DetectConfig {
        um_per_px,
        ..DetectConfig::default()
    };
    let mut detector = Detector::new();
    let mut centres = |scene: &altsim::Scene, frame: u64| -> Vec<(f64, f64)> {
        let mut m = altsim::Microscope::new(scene.clone());
        let img = m.render(0.0, frame);
        let view = ImageView::packed(&img, scene.width, scene.height).expect("frame fits");
        detector
            .detect(&view, &cfg)
            .expect("valid config")
            .iter()
            .map(|e| (e.center.0 * um_per_px, e.center.1 * um_per_px))
            .collect()
    };
    let mut measured = 0;
    for (seed, deg, mirror) in [(700u64, 90.0f64, true), (701, -35.0, false), (702, 180.0, false)] {
        let (sn, cs) = deg.to_radians().sin_cos();
        // The rig's truth: image um moved per stage um.
        let truth = |d: [f64; 2]| {
            let y = if mirror { -d[1] } else { d[1] };
            [cs * d[0] - sn * y, sn * d[0] + cs * y]
        };
        let base = altsim::Scene::random(seed, &altsim::SceneOptions::default());
        let before = centres(&base, 0);
        assert!(!before.is_empty(), "seed {seed}: no embryo");
        let mut pairs = Vec::new();
        for (k, axis) in [[250.0, 0.0], [0.0, 250.0]].into_iter().enumerate() {
            for sign in [1.0, -1.0] {
                let d = [sign * axis[0], sign * axis[1]];
                let i = truth(d);
                let after = centres(
                    &shifted(&base, (i[0] / um_per_px, i[1] / um_per_px)),
                    1 + k as u64,
                );
                if let Some(shift) = matched_shift(&before, &after, 250.0, 6.0) {
                    pairs.push((d, shift));
                    break;
                }
            }
        }
        let Ok(map) = StageMap::fit(&pairs) else {
            continue;
        };
        measured += 1;
        for d in [[3000.0, 0.0], [0.0, 2600.0], [-3000.0, 2600.0]] {
            let (got, want) = (map.image_shift(d), truth(d));
            let err = (got[0] - want[0]).hypot(got[1] - want[1]);
            assert!(
                err < 30.0,
                "seed {seed}, {deg} deg: {d:?} -> {got:?}, truly {want:?}"
            );
        }
        assert_eq!(map.describe().contains("mirrored"), mirror, "{}", map.describe());
        // The field order built on it sees the pipette's side first: with
        // the shaft along +x in the image, the fields whose content lies
        // there come first.
        let shaft = map.stage_dir((-1.0, 0.0)).expect("invertible");
        let grid: Vec<[f64; 2]> = (0..6)
            .map(|i| [f64::from(i % 3) * 3000.0, f64::from(i / 3) * 2600.0])
            .collect();
        let order = pipette_side_first(&grid, shaft, 1280.0, grid[0]);
        let image_x = |f: usize| truth(grid[f])[0];
        // Seen from the first field, a field's content lies at image offset
        // -truth(field): the field furthest along +x has the least image x,
        // and no later field lies further along +x by a band (1280 um) or more.
        for (k, &a) in order.iter().enumerate() {
            for &b in &order[k + 1..] {
                assert!(image_x(a) < image_x(b) + 1280.0, "seed {seed}: {order:?}");
            }
        }
    }
    assert!(measured >= 2, "only {measured} of 3 rigs measured");
}
