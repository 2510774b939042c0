//! The console's MCAP log: every control event of every action, on the
//! same topics and schemas as `microinject run` (the `record` crate), plus
//! the console's own events (saved images). Log time is the rig clock's.
//!
//! A write error does not stop the rig mid-step: the first one is kept,
//! shown, and reported when the log is closed.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use control::{Event as Ce, FocusAxis, Sink};
use record::json::{Event as LogEvent, FocusScore, Injection, Position, ServoError};
use record::{topics, Annotations, Level, Recorder, Rgba};
use rig::Nanos;

/// The run's recorder as a control sink.
pub struct LogSink {
    rec: Option<Recorder<BufWriter<File>>>,
    path: PathBuf,
    error: Option<String>,
    /// Template size (w, h) px, for the tip's rectangle.
    pub template_px: (f64, f64),
}

impl std::fmt::Debug for LogSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogSink")
            .field("path", &self.path)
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

impl LogSink {
    /// Creates the log file.
    ///
    /// # Errors
    /// When the file cannot be created.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let rec = record::create_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(Self {
            rec: Some(rec),
            path: path.to_path_buf(),
            error: None,
            template_px: (0.0, 0.0),
        })
    }

    fn keep(&mut self, r: Result<(), record::RecordError>) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(e.to_string());
        }
    }

    /// Logs a console event (an operator action) on the events topic.
    pub fn console_event(&mut self, t_ns: Nanos, kind: &str, detail: &str) {
        let ev = LogEvent {
            kind: kind.to_string(),
            embryo: None,
            state: "console".into(),
            detail: detail.to_string(),
        };
        if let Some(rec) = self.rec.as_mut() {
            let r = rec.publish(t_ns, &ev);
            self.keep(r);
        }
    }

    /// Writes the summary and footer.
    ///
    /// # Errors
    /// The first write error of the session, or one from closing.
    pub fn close(&mut self) -> anyhow::Result<()> {
        if let Some(rec) = self.rec.take() {
            let r = rec.finish().map(|_| ());
            self.keep(r);
        }
        match &self.error {
            Some(e) => anyhow::bail!("the log {} is incomplete: {e}", self.path.display()),
            None => Ok(()),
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
            Ce::Detections { embryos, .. } => {
                let mut a = Annotations::new();
                for e in embryos {
                    let c = if e.dead { Rgba::CYAN } else { Rgba::GREEN };
                    a.ellipse(e.center, e.axes, e.angle_deg, c)
                        .point(e.center, 6.0, Rgba::RED);
                }
                rec.annotations(topics::VISION_ANNOTATIONS, t_ns, &a)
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
            Ce::Log { level: l, message } => rec.log(t_ns, level(l), "control", message),
            _ => Ok(()),
        }
    }
}

impl Sink for LogSink {
    fn event(&mut self, t_ns: Nanos, event: &Ce<'_>) {
        let r = self.write(t_ns, event);
        self.keep(r);
    }
}
