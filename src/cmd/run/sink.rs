//! The run's sink: control events to the MCAP log (the record crate's
//! topics and schemas, as the console writes them), progress lines on
//! stderr, and what the `--out` pictures need (the frame and tip at each
//! embryo's end, the focus curves).
//!
//! Log writing errors do not stop the rig mid-step: the first is kept and
//! reported when the log is closed.

use std::io::{Seek, Write};

use control::{EmbryoReport, Event as Ce, FocusAxis, Sink};
use record::json::{Event as LogEvent, FocusScore, Injection, Position, ServoError};
use record::{topics, Annotations, Level, Recorder, Rgba};
use rig::{Frame, Nanos};
use vision::{Embryo, TipMatch};

/// The topic carrying each detection's exact numbers (for `replay`).
pub const DETECTIONS: &str = "/vision/detections";

/// A finished embryo's picture: the last frame, and what was seen in it.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// The row.
    pub row: EmbryoReport,
    /// The last frame before the row (after the injection when there was one).
    pub frame: Frame,
    /// The last tip match seen.
    pub tip: Option<TipMatch>,
}

/// Control events to a recorder, stderr and pictures.
pub struct RunSink<W: Write + Seek> {
    rec: Option<Recorder<W>>,
    error: Option<String>,
    template_px: (f64, f64),
    progress: bool,
    last_frame: Frame,
    last_tip: Option<TipMatch>,
    /// One picture per finished row.
    pub snapshots: Vec<Snapshot>,
    /// Objective focus samples per field: (z um, score).
    pub focus_curves: Vec<Vec<(f64, f64)>>,
    in_focus_run: bool,
}

impl<W: Write + Seek> std::fmt::Debug for RunSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunSink")
            .field("snapshots", &self.snapshots.len())
            .finish_non_exhaustive()
    }
}

fn level(l: control::Level) -> Level {
    match l {
        control::Level::Info => Level::Info,
        control::Level::Warn => Level::Warning,
        control::Level::Error => Level::Error,
    }
}

/// The detection list as logged on [`DETECTIONS`] (and recomputed by `replay`).
pub fn detections_json(frame_seq: u64, embryos: &[Embryo]) -> serde_json::Value {
    let list: Vec<serde_json::Value> = embryos
        .iter()
        .map(|e| {
            serde_json::json!({
                "center": [e.center.0, e.center.1],
                "axes": [e.axes.0, e.axes.1],
                "angle_deg": e.angle_deg,
                "block": e.block,
                "param1": e.param1,
                "confidence": e.confidence,
                "dead": e.dead,
            })
        })
        .collect();
    serde_json::json!({ "frame_seq": frame_seq, "embryos": list })
}

impl<W: Write + Seek> RunSink<W> {
    /// A sink writing to `rec` (none: no log), with progress lines when `progress`.
    pub fn new(rec: Option<Recorder<W>>, template_px: (f64, f64), progress: bool) -> Self {
        Self {
            rec,
            error: None,
            template_px,
            progress,
            last_frame: Frame::new(),
            last_tip: None,
            snapshots: Vec::new(),
            focus_curves: Vec::new(),
            in_focus_run: false,
        }
    }

    /// Logs the run's parameters first, so `replay` can run it again.
    pub fn header(&mut self, detail: &serde_json::Value) {
        let ev = LogEvent {
            kind: "run".into(),
            embryo: None,
            state: "prepare".into(),
            detail: detail.to_string(),
        };
        if let Some(rec) = self.rec.as_mut() {
            let r = rec.publish(0, &ev);
            self.keep(r);
        }
    }

    fn keep(&mut self, r: Result<(), record::RecordError>) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(e.to_string());
        }
    }

    /// Writes the log's summary and footer and gives the writer back.
    ///
    /// # Errors
    /// The first write error of the run, or one from closing.
    pub fn finish(&mut self) -> anyhow::Result<Option<W>> {
        let w = match self.rec.take() {
            Some(rec) => match rec.finish() {
                Ok(w) => Some(w),
                Err(e) => {
                    self.keep(Err(e));
                    None
                }
            },
            None => None,
        };
        match &self.error {
            Some(e) => anyhow::bail!("the log is incomplete: {e}"),
            None => Ok(w),
        }
    }

    fn write(&mut self, t_ns: Nanos, event: &Ce<'_>) -> Result<(), record::RecordError> {
        let Some(rec) = self.rec.as_mut() else {
            return Ok(());
        };
        match *event {
            Ce::Frame(f) => rec.frame(
                topics::CAMERA_IMAGE,
                t_ns,
                f.width as u32,
                f.height as u32,
                &f.data,
            ),
            Ce::State { state, embryo } => rec.publish(
                t_ns,
                &LogEvent {
                    kind: "state".into(),
                    embryo: embryo.map(|e| e as u32),
                    state: state.name().into(),
                    detail: String::new(),
                },
            ),
            Ce::FocusSample {
                axis, z_um, score, ..
            } => rec.publish(
                t_ns,
                &FocusScore {
                    z_um,
                    score,
                    metric: "brenner".into(),
                    phase: match axis {
                        FocusAxis::Objective => "objective".into(),
                        FocusAxis::Pipette => "pipette".into(),
                    },
                },
            ),
            Ce::Detections { frame_seq, embryos } => {
                let mut a = Annotations::new();
                for e in embryos {
                    let c = if e.dead { Rgba::CYAN } else { Rgba::GREEN };
                    a.ellipse(e.center, e.axes, e.angle_deg, c)
                        .point(e.center, 6.0, Rgba::RED);
                }
                rec.annotations(topics::VISION_ANNOTATIONS, t_ns, &a)?;
                rec.json(DETECTIONS, t_ns, &detections_json(frame_seq, embryos))
            }
            Ce::Tip { tip: Some(m), .. } => {
                let mut a = Annotations::new();
                let (w, h) = self.template_px;
                a.rect(m.top_left.0, m.top_left.1, w, h, Rgba::RED)
                    .point(m.tip, 6.0, Rgba::GREEN);
                rec.annotations(topics::VISION_ANNOTATIONS, t_ns, &a)
            }
            Ce::Wire(w) => rec.wire(w.t_ns, w.device, w.sent, &w.bytes, &w.note),
            Ce::Manipulator { position_um: p } => rec.publish(
                t_ns,
                &Position {
                    x_um: p[0],
                    y_um: p[1],
                    z_um: p[2],
                },
            ),
            Ce::ServoError {
                target_px, tip_px, ..
            } => rec.publish(
                t_ns,
                &ServoError::new(target_px.0 - tip_px.0, target_px.1 - tip_px.1, 0),
            ),
            Ce::Injection {
                embryo,
                pressure_kpa,
                duration_ms,
                ..
            } => rec.publish(
                t_ns,
                &Injection {
                    embryo: embryo.saturating_sub(1) as u32,
                    pressure_kpa,
                    duration_ms,
                    ok: true,
                },
            ),
            Ce::Row(r) => rec.publish(
                t_ns,
                &LogEvent {
                    kind: "row".into(),
                    embryo: Some(r.index as u32),
                    state: r.outcome.word().into(),
                    detail: r.outcome.reason(),
                },
            ),
            Ce::Calibration(c) => rec.publish(
                t_ns,
                &LogEvent {
                    kind: "calibration".into(),
                    embryo: None,
                    state: "calibrate".into(),
                    detail: format!(
                        "{:.4} px/um, rotation {:.2} deg, residual {:.3} px RMS over {} points",
                        c.map.px_per_um(),
                        c.map.rotation_deg(),
                        c.rms_px,
                        c.samples
                    ),
                },
            ),
            Ce::Log { level: l, message } => rec.log(t_ns, level(l), "control", message),
            _ => Ok(()),
        }
    }

    fn observe(&mut self, t_ns: Nanos, event: &Ce<'_>) {
        match *event {
            Ce::Frame(f) => self.last_frame.clone_from(f),
            Ce::Tip { tip: Some(m), .. } => self.last_tip = Some(*m),
            Ce::State { state, embryo } => {
                self.in_focus_run = state == control::State::Autofocus;
                if self.in_focus_run {
                    self.focus_curves.push(Vec::new());
                }
                if self.progress {
                    let who = embryo.map(|e| format!(" embryo {e}")).unwrap_or_default();
                    eprintln!("[{:9.3} s] {}{who}", t_ns as f64 * 1e-9, state.name());
                }
            }
            Ce::FocusSample {
                axis: FocusAxis::Objective,
                z_um,
                score,
                ..
            } if self.in_focus_run => {
                if let Some(c) = self.focus_curves.last_mut() {
                    c.push((z_um, score));
                }
            }
            Ce::Row(r) => self.snapshots.push(Snapshot {
                row: r.clone(),
                frame: self.last_frame.clone(),
                tip: self.last_tip,
            }),
            Ce::Log { level, message } if self.progress && level != control::Level::Info => {
                eprintln!("[{:9.3} s] {message}", t_ns as f64 * 1e-9);
            }
            _ => {}
        }
    }
}

impl<W: Write + Seek> Sink for RunSink<W> {
    fn event(&mut self, t_ns: Nanos, event: &Ce<'_>) {
        self.observe(t_ns, event);
        let r = self.write(t_ns, event);
        self.keep(r);
    }
}
