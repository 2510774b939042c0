//! When the pipette's line to a yolk's centre in the working plane meets
//! a neighbour, the job aims higher in the same yolk, where the shaft
//! down that line keeps clear above the neighbour, instead of skipping
//! the embryo (sim, seed 31002: embryo 8's neighbour lies up the line in
//! view). The simulator's referee checks the tip and the tapered shaft
//! along every move against every embryo and says where the tip fired.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, MemorySink};
use sim::{SimOptions, SimRig};

#[test]
fn a_yolk_whose_line_in_the_plane_is_blocked_is_injected_higher_up_without_contact() {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(31002, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    // (embryo, rise um) from the job's warnings.
    let raised: Vec<(usize, f64)> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Log { message, .. } if message.contains("above the working plane") => {
                let rest = message.strip_prefix("embryo ")?;
                let (k, rest) = rest.split_once(": aimed ")?;
                let rise = rest.split(' ').next()?;
                Some((k.parse().ok()?, rise.parse().ok()?))
            }
            _ => None,
        })
        .collect();
    assert_eq!(raised.len(), 1, "the case this test is about: {raised:?}");
    let (k, rise) = raised[0];
    assert!(rise > 0.0, "{raised:?}");
    let row = &report.rows[k - 1];
    assert!(row.injected && row.tip_seen, "embryo {k}: {row:?}");
    assert!(report.rows.iter().all(|r| r.injected), "{:?}", report.rows);

    let truth = sim.truth();
    assert_eq!(truth.contacts, []);
    assert_eq!(truth.pierced_without_sample, 0);
    assert_eq!(truth.injections.len(), 12);
    assert!(truth.injections.iter().all(|i| i.site == sim::Region::Yolk));
    // The raised shot really fired up in the yolk, the others in the plane.
    let mut heights: Vec<f64> = truth.injections.iter().map(|i| i.height_um).collect();
    heights.sort_by(f64::total_cmp);
    let (top, rest) = heights.split_last().expect("injections");
    assert!(
        (top - rise).abs() < 0.25 * rise,
        "fired {top:.0} um up, aimed {rise:.0}"
    );
    assert!(rest.iter().all(|h| h.abs() < 0.25 * rise), "{heights:?}");
}

/// The focus drive, with each move it is asked for and how many stops had
/// been asked for then.
struct Watched<'a, F> {
    inner: &'a mut F,
    cancel: Cancel,
    moves: Vec<(f64, usize)>,
}

impl<F: rig::FocusDrive> rig::FocusDrive for Watched<'_, F> {
    type Error = F::Error;
    fn z_um(&mut self) -> Result<f64, F::Error> {
        self.inner.z_um()
    }
    fn move_z_um(&mut self, z: f64) -> Result<(), F::Error> {
        self.moves.push((z, self.cancel.count()));
        self.inner.move_z_um(z)
    }
}

/// Asks for a stop when the raised aim's approach begins: the objective's
/// rise is then owed to the pipette's move down the line, which the stop
/// refuses.
struct StopAtRaisedApproach {
    inner: MemorySink,
    raised: bool,
    cancel: Cancel,
    stop: std::sync::Arc<dyn rig::StopHandle>,
}

impl control::Sink for StopAtRaisedApproach {
    fn event(&mut self, t: u64, e: &control::Event<'_>) {
        match e {
            control::Event::Log { message, .. } if message.contains("above the working plane") => {
                self.raised = true;
            }
            control::Event::State {
                state: control::State::Approach,
                ..
            } if self.raised && self.cancel.count() == 0 => {
                self.stop.stop();
                self.cancel.request();
            }
            _ => {}
        }
        self.inner.event(t, e);
    }
}

#[test]
fn a_stop_while_a_focus_move_is_owed_moves_only_the_pipette() {
    use rig::Manipulator;
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(31002, &opts).expect("sim opens");
    let cfg = config(&sim);
    let cancel = Cancel::new();
    let mut sink = StopAtRaisedApproach {
        inner: MemorySink::new(),
        raised: false,
        cancel: cancel.clone(),
        stop: sim.manipulator.stop_handle(),
    };
    let mut focus = Watched {
        inner: &mut sim.focus,
        cancel: cancel.clone(),
        moves: Vec::new(),
    };
    let rig = control::Rig {
        camera: &mut sim.camera,
        focus: &mut focus,
        manipulator: &mut sim.manipulator,
        stage: &mut sim.stage,
        injector: &mut sim.injector,
        clock: sim.clock.clone(),
    };
    let mut job = control::Job::new(rig, cfg, common::finder(), &mut sink)
        .expect("valid config")
        .with_cancel(cancel.clone());
    let report = job.run();
    drop(job);
    assert_eq!(cancel.count(), 1, "the raised aim's approach was reached");
    assert!(report.safe_stopped, "{:?}", report.rows);
    let after: Vec<f64> = focus.moves.iter().filter(|m| m.1 > 0).map(|m| m.0).collect();
    assert!(after.is_empty(), "the objective moved after the stop: {after:?}");
    assert!(!focus.moves.is_empty());
    // The withdrawal ran: the pipette went home after the stop.
    let moves = sink
        .inner
        .events
        .iter()
        .rev()
        .take_while(|(_, e)| {
            !matches!(
                e,
                Recorded::State {
                    state: control::State::Approach,
                    ..
                }
            )
        })
        .filter(|(_, e)| matches!(e, Recorded::Manipulator { .. }))
        .count();
    assert!(moves >= 1, "no withdrawal after the stop");
    assert_eq!(sink.inner.states().last(), Some(&control::State::SafeStop));
}
