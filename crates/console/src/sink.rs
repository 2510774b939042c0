//! The console's view of a control sequence: a `control::Sink` that shows
//! each event on the page and passes it on, unchanged, to the run's log
//! sink, so the console logs exactly what `run` logs.
//!
//! It also paces a simulated rig to the wall clock (the page then shows
//! the run at the camera's rate rather than in a blur), and turns an Exit
//! request into a refusal of the next step (see [`super::guard`]).

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use control::{Event as Ce, FocusAxis, Level, Sink, State};
use rig::Nanos;

use super::backend::{Finish, Publish};
use super::guard::Flags;
use super::state::{EmbryoInfo, Event, Progress, ResultRow, Shot, TipInfo};

/// The steps of one embryo, in order, for the progress bar.
const EMBRYO_STEPS: [State; 5] = [
    State::LocateTip,
    State::Approach,
    State::Penetrate,
    State::Inject,
    State::Withdraw,
];

/// Keeps simulated time from running ahead of the wall clock by more than a factor.
#[derive(Debug)]
pub struct Pace {
    /// Simulated seconds per wall second; 0 for no pacing.
    speed: f64,
    start: Option<(Instant, Nanos)>,
}

impl Pace {
    /// Pacing at `speed` (0: none).
    pub fn new(speed: f64) -> Self {
        Self { speed, start: None }
    }

    /// Waits until the wall clock has caught up with simulated time `t_ns`.
    fn wait(&mut self, t_ns: Nanos) {
        if self.speed <= 0.0 {
            return;
        }
        let (w0, t0) = *self.start.get_or_insert((Instant::now(), t_ns));
        let due = w0 + Duration::from_secs_f64(t_ns.saturating_sub(t0) as f64 * 1e-9 / self.speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

/// Shows a sequence's events on the page and forwards them to `log`.
pub struct ConsoleSink<'a> {
    /// Where the page's state goes.
    pub out: &'a dyn Publish,
    /// The run's log sink (the same adapter `run` uses).
    pub log: &'a mut dyn Sink,
    /// Wall-clock pacing.
    pub pace: Pace,
    /// Exit asked for.
    pub finish: &'a Finish,
    /// The guards' flags.
    pub flags: Arc<Flags>,
    /// The tip template's size (w, h) px, for the template rectangle.
    pub template_px: (f64, f64),
    /// Embryos expected in all (0 when unknown).
    pub of: usize,
    /// The latest known positions.
    pub z_um: Option<f64>,
    /// The latest known manipulator position.
    pub manip_um: Option<[f64; 3]>,
    /// Rows so far.
    pub rows: usize,
    /// The current embryo, from 1.
    pub embryo: usize,
    /// The latest frame grabbed, the one the next overlays belong to.
    pub frame_seq: Option<u64>,
}

impl std::fmt::Debug for ConsoleSink<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConsoleSink")
            .field("rows", &self.rows)
            .finish_non_exhaustive()
    }
}

fn pair(p: (f64, f64)) -> [f64; 2] {
    [p.0, p.1]
}

impl Sink for ConsoleSink<'_> {
    fn event(&mut self, t_ns: Nanos, event: &Ce<'_>) {
        self.log.event(t_ns, event);
        match *event {
            Ce::State { state, embryo } => {
                if self.finish.requested() {
                    // A step boundary: the step about to start must not run.
                    self.flags.closing.store(true, Ordering::SeqCst);
                }
                if let Some(e) = embryo {
                    self.embryo = e;
                }
                if state == State::Autofocus {
                    // Each field's focus search draws its own curve.
                    self.out.publish(Event::FocusStart);
                }
                let step_index = EMBRYO_STEPS.iter().position(|s| *s == state);
                let next = match state {
                    State::Done | State::SafeStop => self.rows.max(1),
                    _ => self.rows + 1,
                };
                self.out.publish(Event::Progress(Progress {
                    embryo: embryo.unwrap_or(next),
                    of: self.of.max(self.rows),
                    step: state.name().to_string(),
                    step_index,
                    steps: EMBRYO_STEPS.len(),
                }));
            }
            Ce::Frame(frame) => {
                self.pace.wait(t_ns);
                self.frame_seq = Some(frame.seq);
                self.out.publish(Event::Frame(Box::new(Shot {
                    frame: frame.clone(),
                    z_um: self.z_um,
                    manip_um: self.manip_um,
                })));
            }
            Ce::FocusSample {
                axis: FocusAxis::Objective,
                z_um,
                score,
                ..
            } => {
                self.z_um = Some(z_um);
                self.out.publish(Event::FocusSample { z_um, score });
            }
            Ce::Detections { frame_seq, embryos } => {
                let embryos = embryos
                    .iter()
                    .map(|e| EmbryoInfo {
                        center: pair(e.center),
                        axes: pair(e.axes),
                        angle_deg: e.angle_deg,
                        block: e.block,
                        param1: e.param1,
                        dead: e.dead,
                    })
                    .collect();
                self.out.publish(Event::Detections {
                    frame_seq,
                    embryos,
                    elapsed_ms: None,
                });
            }
            Ce::Tip { frame_seq, tip } => {
                let (w, h) = self.template_px;
                self.out.publish(Event::Tip(tip.map(|m| TipInfo {
                    tip: pair(m.tip),
                    rect: [m.top_left.0, m.top_left.1, w, h],
                    score: m.score,
                    frame_seq,
                })));
            }
            Ce::Manipulator { position_um } => {
                self.manip_um = Some(position_um);
                self.out.publish(Event::Positions {
                    z_um: None,
                    manip_um: Some(position_um),
                });
            }
            // The servo aims at its target in the frame its tip was just seen in.
            Ce::ServoError { target_px, .. } => {
                if let Some(seq) = self.frame_seq {
                    self.out.publish(Event::Target(Some((pair(target_px), seq))));
                }
            }
            Ce::Injection {
                embryo,
                tip_px,
                ok,
                target,
                ..
            } => self.out.publish(Event::Status(match (ok, tip_px) {
                (false, _) => format!("embryo {embryo}: the injector failed"),
                (true, Some(p)) => format!(
                    "embryo {embryo}: injected into the {target}, tip seen at ({:.1}, {:.1}) px",
                    p.0, p.1
                ),
                (true, None) => {
                    format!("embryo {embryo}: fired with the tip not seen at the {target}: unverified")
                }
            })),
            Ce::Row(r) => {
                self.rows += 1;
                if r.autofocus_ok {
                    self.out.publish(Event::FocusDone {
                        best_z_um: r.focus_z_um,
                    });
                }
                let outcome = match r.outcome.reason() {
                    reason if reason.is_empty() => r.outcome.word().to_string(),
                    reason => format!("{}: {reason}", r.outcome.word()),
                };
                self.out.publish(Event::Row(ResultRow {
                    embryo: r.index,
                    autofocus_ok: r.autofocus_ok,
                    major_px: r.axes_px.map(|a| a.0),
                    minor_px: r.axes_px.map(|a| a.1),
                    block: r.block,
                    param1: r.param1,
                    detect_s: r.detect_ms.map(|ms| ms * 1e-3),
                    target: r.target.name(),
                    target_px: r.target_px.map(pair),
                    tip_start_px: r.tip_start_px.map(pair),
                    tip_px: r.tip_px.map(pair),
                    tip_seen: r.tip_seen,
                    injected: r.injected,
                    elapsed_s: r.elapsed_s,
                    outcome,
                }));
            }
            // The page shows a fallback or a failure as what it is, as the log's level does.
            Ce::Log { level, message } => self.out.publish(Event::Status(match level {
                Level::Info => message.to_string(),
                Level::Warn => format!("WARNING: {message}"),
                Level::Error => format!("ERROR: {message}"),
            })),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::Shared;

    fn frame(seq: u64) -> rig::Frame {
        let mut f = rig::Frame::new();
        f.reshape(8, 4);
        f.seq = seq;
        f
    }

    #[test]
    fn overlays_carry_their_frame_and_warnings_say_so() {
        let shared = Shared::new("d".into(), "d/l.mcap".into(), 2.0);
        let mut log = control::NullSink;
        let finish = Finish::new();
        let mut sink = ConsoleSink {
            out: &shared,
            log: &mut log,
            pace: Pace::new(0.0),
            finish: &finish,
            flags: Arc::new(Flags::default()),
            template_px: (4.0, 2.0),
            of: 1,
            z_um: None,
            manip_um: None,
            rows: 0,
            embryo: 0,
            frame_seq: None,
        };
        let embryo = vision::Embryo {
            center: (4.0, 2.0),
            axes: (3.0, 2.0),
            angle_deg: 0.0,
            block: 7,
            param1: 5.0,
            confidence: 0.9,
            dead: false,
            yolk: None,
            cell: None,
            reproduces: true,
        };
        // A servo error before any frame names no frame, so no target is shown.
        let servo = Ce::ServoError {
            embryo: 1,
            iteration: 0,
            target_px: (4.0, 2.0),
            tip_px: (5.0, 2.0),
            error_px: 1.0,
        };
        sink.event(0, &servo);
        assert_eq!(shared.lock().target, None);
        sink.event(1, &Ce::Frame(&frame(5)));
        sink.event(
            2,
            &Ce::Detections {
                frame_seq: 5,
                embryos: std::slice::from_ref(&embryo),
            },
        );
        sink.event(3, &Ce::Frame(&frame(6)));
        let tip = vision::TipMatch {
            tip: (5.0, 2.0),
            top_left: (1.0, 1.0),
            peak: (1, 1),
            score: 0.9,
            rival: None,
        };
        sink.event(
            4,
            &Ce::Tip {
                frame_seq: 6,
                tip: Some(&tip),
            },
        );
        sink.event(5, &servo);
        let warn = Ce::Log {
            level: Level::Warn,
            message: "embryo 1: approach point out of view, placed by the map",
        };
        sink.event(6, &warn);
        let s = shared.lock();
        assert_eq!(s.embryos_frame_seq, Some(5));
        assert_eq!(s.tip.as_ref().map(|t| t.frame_seq), Some(6));
        assert_eq!((s.target, s.target_frame_seq), (Some([4.0, 2.0]), Some(6)));
        assert_eq!(
            s.messages.back().map(String::as_str),
            Some("WARNING: embryo 1: approach point out of view, placed by the map")
        );
    }
}
