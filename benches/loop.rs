//! Frame-to-command latency of one visual-servo iteration on the simulated
//! rig: with a frame in hand, track the tip in its window, turn the pixel
//! error into a manipulator target through the calibrated map, check the
//! envelope and send the move through the real MP-285 driver (to the
//! in-memory simulated controller: simulated time, no real waiting).
//! Also the same with the camera grab (the synthetic microscope's render).

use std::hint::black_box;
use std::time::Duration;

use control::calibrate::Affine;
use criterion::{criterion_group, criterion_main, Criterion};
use rig::{Camera, FocusDrive, Frame, Manipulator, Stage};
use sim::{SimOptions, SimRig};
use vision::TipFinder;

fn finder() -> TipFinder {
    TipFinder::new(sim::tip_template().expect("the simulated tip template renders"))
}

fn bench_loop(c: &mut Criterion) {
    let mut sim = SimRig::new(3, &SimOptions::default()).expect("sim");
    let field = sim.fields()[0].clone();
    sim.stage.move_to_um(field.center_um).expect("stage");
    sim.focus.move_z_um(field.focal_z_um).expect("focus");
    let m = sim.mapping();
    let map = Affine {
        a: m.matrix,
        t: m.offset_px,
    };
    // The tip in the focal plane, in view.
    let start = sim.manipulator.position_um().expect("position");
    let z = field.focal_z_um - m.z_offset_um;
    sim.manipulator
        .move_to_um([start[0], start[1], z])
        .expect("lower");
    let mut frame = Frame::new();
    sim.camera.grab(&mut frame).expect("grab");
    let tip0 = map.to_px([start[0], start[1]]);
    let mut finder = finder();
    let env = sim.manipulator.envelope_um();
    let mut flip = 1.0;
    let iteration = |frame: &Frame, sim: &mut SimRig, finder: &mut TipFinder, flip: f64| {
        let view = frame.view().expect("frame");
        let tip = finder
            .track(&view, (tip0[0], tip0[1]), 60, 0.5)
            .expect("track")
            .map_or((tip0[0], tip0[1]), |t| t.tip);
        let target_px = [tip.0 + flip, tip.1];
        let xy = map.to_um(target_px).expect("invertible");
        let target = [xy[0], xy[1], z];
        let inside = target
            .iter()
            .zip(env.iter())
            .all(|(v, (lo, hi))| v >= lo && v <= hi);
        if inside {
            sim.manipulator.move_to_um(target).expect("move");
        }
        black_box(target)
    };
    let mut g = c.benchmark_group("servo");
    g.sample_size(30).measurement_time(Duration::from_secs(8));
    g.bench_function("frame_to_command", |b| {
        b.iter(|| {
            flip = -flip;
            iteration(&frame, &mut sim, &mut finder, flip)
        })
    });
    g.bench_function("grab_track_command", |b| {
        b.iter(|| {
            flip = -flip;
            sim.camera.grab(&mut frame).expect("grab");
            iteration(&frame, &mut sim, &mut finder, flip)
        })
    });
    g.finish();
}

criterion_group!(benches, bench_loop);
criterion_main!(benches);
