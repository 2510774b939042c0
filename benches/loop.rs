//! One visual-servo iteration as a run takes it: control's own
//! `Job::servo_step` on the simulated rig (the move commanded through the
//! calibrated map with the envelope checked, sent by the real MP-285 driver
//! to the in-memory simulated controller; the frame grabbed, which on the
//! simulator means rendered; the tip tracked; the map corrected), with
//! every event the step emits written to an MCAP log (the frame as
//! `foxglove.RawImage`, zstd level 1, into a discarding writer so the disk
//! is not measured). The same step without the log, and the render alone,
//! are measured too, to tell the parts apart.
//!
//! Criterion reports the mean; each step's p50 and p99 over every timed
//! iteration are printed after it.
//!
//! `cargo bench --bench loop`

use std::cell::RefCell;
use std::hint::black_box;
use std::io::Sink as Discard;
use std::rc::Rc;
use std::time::{Duration, Instant};

use control::calibrate::{Affine, Calibration};
use control::{Event, Job, JobConfig, Rig, Sink};
use criterion::{criterion_group, criterion_main, Criterion};
use record::json::{Position, ServoError};
use record::{palette, topics, Annotations, Recorder};
use rig::{Camera, FocusDrive, Frame, Manipulator, Stage};
use sim::{SimOptions, SimRig};
use vision::TipFinder;

/// What a run logs of the events a servo step emits (the frame, the tip
/// match, the servo error, the commanded position, the MP-285 bytes).
struct LogSink {
    rec: Recorder<Discard>,
    template_px: (f64, f64),
}

impl Sink for LogSink {
    fn event(&mut self, t: u64, e: &Event<'_>) {
        let r = match *e {
            Event::Frame(f) => self.rec.frame_seq(
                topics::CAMERA_IMAGE,
                t,
                f.seq,
                f.width as u32,
                f.height as u32,
                &f.data,
            ),
            Event::Tip { tip: Some(m), .. } => {
                let mut a = Annotations::new();
                let (w, h) = self.template_px;
                a.rect(m.top_left.0, m.top_left.1, w, h, palette::TEMPLATE)
                    .point(m.tip, 6.0, palette::TIP);
                self.rec.annotations(topics::VISION_ANNOTATIONS, t, &a)
            }
            Event::ServoError {
                target_px, tip_px, ..
            } => self.rec.publish(
                t,
                &ServoError::new(target_px.0 - tip_px.0, target_px.1 - tip_px.1, 0),
            ),
            Event::Manipulator { position_um: p } => self.rec.publish(
                t,
                &Position {
                    x_um: p[0],
                    y_um: p[1],
                    z_um: p[2],
                },
            ),
            Event::Wire(w) => self.rec.wire(w.t_ns, w.device, w.sent, &w.bytes, &w.note),
            _ => Ok(()),
        };
        r.expect("the log takes every event");
    }
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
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
    let tip0 = map.to_px([start[0], start[1]]);
    let cfg = JobConfig {
        um_per_px: sim::UM_PER_PX,
        fields_um: sim.fields_um(),
        focus_range_um: sim::FOCUS_RANGE_UM,
        ..JobConfig::default()
    };
    let template = sim::tip_template().expect("the simulated tip template renders");
    let (w, h) = sim::TIP_TEMPLATE_SIZE;
    let mut sink = LogSink {
        rec: Recorder::new(std::io::sink()).expect("recorder"),
        template_px: (w as f64, h as f64),
    };
    let mut render = Frame::new();
    let mut g = c.benchmark_group("servo");
    g.sample_size(30).measurement_time(Duration::from_secs(8));
    g.bench_function("sim_render_only", |b| {
        b.iter(|| {
            sim.camera.grab(&mut render).expect("grab");
            black_box(render.seq)
        })
    });
    // The same step with the log (what a run does) and without it (its share).
    let mut null = control::NullSink;
    let sinks: [(&str, &mut dyn Sink); 2] = [
        ("servo_step_with_log", &mut sink),
        ("servo_step_no_log", &mut null),
    ];
    for (name, sink) in sinks {
        let steps: Rc<RefCell<Vec<Duration>>> = Rc::default();
        {
            let rig = Rig {
                camera: &mut sim.camera,
                focus: &mut sim.focus,
                manipulator: &mut sim.manipulator,
                stage: &mut sim.stage,
                injector: &mut sim.injector,
                clock: sim.clock.clone(),
            };
            let finder = TipFinder::new(template.clone());
            let mut job = Job::new(rig, cfg.clone(), finder, sink).expect("valid job");
            job.set_calibration(Calibration {
                map,
                rms_px: 0.0,
                max_px: 0.0,
                samples: 0,
            });
            let mut flip = 1.0;
            let times = steps.clone();
            g.bench_function(name, |b| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        flip = -flip;
                        let target = (tip0[0] + flip, tip0[1]);
                        let t0 = Instant::now();
                        let tip = job.servo_step(1, 0, target, z).expect("servo step");
                        let dt = t0.elapsed();
                        black_box(tip);
                        total += dt;
                        times.borrow_mut().push(dt);
                    }
                    total
                })
            });
        }
        let mut all = steps.borrow().clone();
        all.sort();
        if !all.is_empty() {
            println!(
                "{name} over {} iterations: p50 {:.2} ms, p99 {:.2} ms",
                all.len(),
                percentile(&all, 0.50).as_secs_f64() * 1e3,
                percentile(&all, 0.99).as_secs_f64() * 1e3
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench_loop);
criterion_main!(benches);
