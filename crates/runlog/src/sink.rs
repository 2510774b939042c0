//! The run's sink: control events to the MCAP log (the record crate's
//! topics and schemas, as the console writes them), progress lines on
//! stderr, one annotated picture per finished embryo (written as the row
//! arrives, so no frame is kept per row) and the focus curves.
//!
//! The log opens with the run's whole configuration ([`RunSink::start`]);
//! every step boundary closes the open chunk, so a crash loses at most the
//! step under way (and never more than a second of log time). Log writing
//! errors do not stop the rig mid-step: the first is kept and reported when
//! the log is closed.

use std::io::Write;
use std::path::PathBuf;

use control::{EmbryoReport, Event as Ce, FocusAxis, Sink};
use record::json::{
    Detection, Detections, Event as LogEvent, FocusScore, Injection, Position, Region, RunConfig, ServoError,
};
use record::{palette, topics, Annotations, Level, Recorder};
use rig::{Frame, Nanos};
use vision::{Embryo, TipMatch};

use crate::RunLogError;

/// Control events to a recorder, stderr and pictures.
pub struct RunSink<W: Write> {
    rec: Option<Recorder<W>>,
    started: bool,
    error: Option<String>,
    template_px: (f64, f64),
    progress: bool,
    /// Where each finished embryo's picture goes (`run --out`).
    pictures: Option<PathBuf>,
    /// The first picture that could not be written: its file and why.
    picture_error: Option<(PathBuf, String)>,
    /// The latest frame, copied only when pictures are wanted.
    last_frame: Frame,
    last_tip: Option<TipMatch>,
    /// Objective focus samples per field: (z um, score).
    pub focus_curves: Vec<Vec<(f64, f64)>>,
    in_focus_run: bool,
}

impl<W: Write> std::fmt::Debug for RunSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunSink")
            .field("logging", &self.rec.is_some())
            .field("pictures", &self.pictures)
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

/// The detections of frame `frame_seq` as logged on
/// [`topics::VISION_DETECTIONS`] (and recomputed by `replay`).
pub fn detections(frame_seq: u64, embryos: &[Embryo]) -> Detections {
    Detections {
        frame_seq,
        embryos: embryos
            .iter()
            .map(|e| Detection {
                center_px: [e.center.0, e.center.1],
                axes_px: [e.axes.0, e.axes.1],
                angle_deg: e.angle_deg,
                block: e.block as u64,
                param1: e.param1,
                confidence: e.confidence,
                dead: e.dead,
                yolk: e.yolk.as_ref().map(region),
                cell: e.cell.as_ref().map(region),
            })
            .collect(),
    }
}

/// An ellipse inside an embryo as logged.
fn region(e: &vision::Ellipse) -> Region {
    Region {
        center_px: [e.center.0, e.center.1],
        axes_px: [e.axes.0, e.axes.1],
        angle_deg: e.angle_deg,
    }
}

impl<W: Write> RunSink<W> {
    /// A sink writing to `rec` (none: no log), with progress lines when
    /// `progress`; call [`RunSink::start`] before the first event.
    pub fn new(rec: Option<Recorder<W>>, template_px: (f64, f64), progress: bool) -> Self {
        Self {
            rec,
            started: false,
            error: None,
            template_px,
            progress,
            pictures: None,
            picture_error: None,
            last_frame: Frame::new(),
            last_tip: None,
            focus_curves: Vec::new(),
            in_focus_run: false,
        }
    }

    /// Writes each finished embryo's annotated picture into `dir` as its row arrives.
    pub fn with_pictures(mut self, dir: PathBuf) -> Self {
        self.pictures = Some(dir);
        self
    }

    /// Logs the run's configuration as the log's first message, at the
    /// run's epoch, and puts it on disk at once.
    pub fn start(&mut self, config: &RunConfig) {
        self.started = true;
        if let Some(rec) = self.rec.as_mut() {
            rec.set_epoch_ns(config.epoch_ns);
            let r = rec.publish(0, config).and_then(|()| rec.flush());
            self.keep(r);
        }
    }

    /// Logs the simulator's ground truth on [`topics::SIM_TRUTH`] at `t_ns`.
    pub fn truth(&mut self, t_ns: Nanos, truth: &serde_json::Value) {
        if let Some(rec) = self.rec.as_mut() {
            let r = rec.json(topics::SIM_TRUTH, t_ns, truth);
            self.keep(r);
        }
    }

    fn keep(&mut self, r: Result<(), record::RecordError>) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(e.to_string());
        }
    }

    /// The first picture that could not be written, if any.
    ///
    /// # Errors
    /// The file and the reason.
    pub fn pictures_result(&self) -> Result<(), RunLogError> {
        match &self.picture_error {
            Some(e) => Err(RunLogError::Picture {
                path: e.0.clone(),
                reason: e.1.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Writes the log's summary and footer and gives the writer back.
    ///
    /// # Errors
    /// The first write error of the run, or one from closing.
    pub fn finish(&mut self) -> Result<Option<W>, RunLogError> {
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
            Some(e) => Err(RunLogError::Incomplete { reason: e.clone() }),
            None => Ok(w),
        }
    }

    fn write(&mut self, t_ns: Nanos, event: &Ce<'_>) -> Result<(), record::RecordError> {
        let Some(rec) = self.rec.as_mut() else {
            return Ok(());
        };
        match *event {
            Ce::Frame(f) => rec.frame_seq(
                topics::CAMERA_IMAGE,
                t_ns,
                f.seq,
                f.width as u32,
                f.height as u32,
                &f.data,
            ),
            Ce::State { state, embryo } => {
                let ev = LogEvent::new("state", embryo.map(|e| e as u32), state.name());
                rec.publish(t_ns, &ev)?;
                // A step boundary: what the last step logged goes to disk now.
                rec.flush()
            }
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
                    let c = if e.dead {
                        palette::DEAD_EMBRYO
                    } else {
                        palette::EMBRYO
                    };
                    a.ellipse(e.center, e.axes, e.angle_deg, c)
                        .point(e.center, 6.0, palette::TARGET);
                }
                rec.annotations(topics::VISION_ANNOTATIONS, t_ns, &a)?;
                rec.publish(t_ns, &detections(frame_seq, embryos))
            }
            Ce::Tip { tip: Some(m), .. } => {
                let mut a = Annotations::new();
                let (w, h) = self.template_px;
                a.rect(m.top_left.0, m.top_left.1, w, h, palette::TEMPLATE)
                    .point(m.tip, 6.0, palette::TIP);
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
                target_px,
                tip_px,
                iteration,
                ..
            } => rec.publish(
                t_ns,
                &ServoError::new(
                    target_px.0 - tip_px.0,
                    target_px.1 - tip_px.1,
                    u32::try_from(iteration).unwrap_or(u32::MAX),
                ),
            ),
            Ce::Injection {
                embryo,
                pressure_kpa,
                duration_ms,
                ok,
                tip_seen,
                tip_px,
                target,
            } => rec.publish(
                t_ns,
                &Injection {
                    // From 1, as on /events and in the table.
                    embryo: embryo as u32,
                    pressure_kpa,
                    duration_ms,
                    ok,
                    tip_seen,
                    tip_px: tip_px.map(|p| [p.0, p.1]),
                    target: target.name().into(),
                },
            ),
            Ce::Row(r) => {
                let mut ev = LogEvent::new("row", Some(r.index as u32), r.outcome.word());
                ev.detail = crate::report::row_json(r);
                // Detection time is wall-clock time: in the table, never in
                // the log, which must be the same bytes for the same seed.
                if let Some(d) = ev.detail.as_object_mut() {
                    d.remove("detect_ms");
                }
                rec.publish(t_ns, &ev)?;
                rec.flush()
            }
            Ce::Calibration(c) => {
                let mut ev = LogEvent::new("calibration", None, "calibrate");
                ev.detail = serde_json::json!({
                    "px_per_um": c.map.px_per_um(),
                    "rotation_deg": c.map.rotation_deg(),
                    "rms_px": c.rms_px,
                    "max_px": c.max_px,
                    "samples": c.samples,
                });
                rec.publish(t_ns, &ev)
            }
            Ce::Log { level: l, message } => rec.log(t_ns, level(l), "control", message),
            _ => Ok(()),
        }
    }

    /// Writes row `r`'s picture from the latest frame and tip.
    fn picture(&mut self, r: &EmbryoReport) {
        let Some(dir) = &self.pictures else { return };
        let Ok(view) = self.last_frame.view() else { return };
        if view.is_empty() || self.picture_error.is_some() {
            return;
        }
        if let Err(e) = crate::report::embryo_png(dir, r, &view, self.last_tip.as_ref(), self.template_px) {
            self.picture_error = Some(match e {
                RunLogError::Picture { path, reason } => (path, reason),
                other => (dir.clone(), other.to_string()),
            });
        }
    }

    fn observe(&mut self, t_ns: Nanos, event: &Ce<'_>) {
        match *event {
            Ce::Frame(f) if self.pictures.is_some() => self.last_frame.clone_from(f),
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
            Ce::Row(r) => self.picture(r),
            Ce::Log { level, message } if self.progress && level != control::Level::Info => {
                eprintln!("[{:9.3} s] {message}", t_ns as f64 * 1e-9);
            }
            _ => {}
        }
    }
}

impl<W: Write> Sink for RunSink<W> {
    fn event(&mut self, t_ns: Nanos, event: &Ce<'_>) {
        if !self.started && self.error.is_none() && self.rec.is_some() {
            // The configuration must come first; an event before it is a bug
            // of the caller, reported when the log closes.
            self.error = Some("an event came before the run's configuration was logged".into());
        }
        self.observe(t_ns, event);
        let r = self.write(t_ns, event);
        self.keep(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use record::{LogReader, Message};
    use std::io::Cursor;

    fn config() -> RunConfig {
        let px: Vec<u8> = (0..72 * 40).map(|i| (i % 72 * 3) as u8).collect();
        let view = vision::ImageView::packed(&px, 72, 40).expect("view");
        let t = vision::TipTemplate::new(&view, (24, 20)).expect("template");
        let run = crate::header::SimRun {
            seed: 1,
            embryos: 1,
            envelope_um: None,
            pipette_elevation_deg: sim::PIPETTE_ELEVATION_DEG,
        };
        crate::header::sim_config("run", run, &control::JobConfig::default(), &t, None).expect("config")
    }

    fn frame(seq: u64) -> Frame {
        Frame {
            data: vec![seq as u8; 64 * 48],
            width: 64,
            height: 48,
            t_ns: seq * 40_000_000,
            seq,
        }
    }

    fn row(index: usize) -> EmbryoReport {
        let mut r = EmbryoReport::new(index, 0);
        r.target_px = Some((30.0, 20.0));
        r.axes_px = Some((20.0, 16.0));
        r.angle_deg = Some(10.0);
        r
    }

    #[test]
    fn each_picture_is_written_as_its_row_arrives_from_the_latest_frame() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut sink: RunSink<Cursor<Vec<u8>>> =
            RunSink::new(None, (72.0, 40.0), false).with_pictures(dir.path().to_path_buf());
        sink.start(&config());
        for k in 1..=3u64 {
            sink.event(k, &Ce::Frame(&frame(k)));
            sink.event(k, &Ce::Row(&row(k as usize)));
            // On disk now, not at the end of the run: no frame waits per row.
            let png =
                devices::imagefile::load_gray(&dir.path().join(format!("embryo{k:02}.png"))).expect("png");
            assert_eq!((png.width, png.height), (64, 48));
            // The corner is far from every drawing: it is the row's own frame.
            assert_eq!(png.data[0], k as u8);
        }
        sink.pictures_result().expect("all written");
    }

    #[test]
    fn the_configuration_comes_first_at_the_epoch_and_frames_keep_their_numbers() {
        let rec = Recorder::new(Cursor::new(Vec::new())).expect("recorder");
        let mut sink = RunSink::new(Some(rec), (72.0, 40.0), false);
        let cfg = config();
        sink.start(&cfg);
        sink.event(40_000_000, &Ce::Frame(&frame(7)));
        let embryo = Embryo {
            center: (30.0, 20.0),
            axes: (20.0, 16.0),
            angle_deg: 10.0,
            block: 7,
            param1: 5.0,
            confidence: 0.9,
            dead: false,
            yolk: Some(vision::Ellipse {
                center: (31.0, 22.0),
                axes: (12.0, 9.0),
                angle_deg: 15.0,
            }),
            cell: None,
            reproduces: true,
        };
        sink.event(
            40_000_001,
            &Ce::Detections {
                frame_seq: 7,
                embryos: std::slice::from_ref(&embryo),
            },
        );
        let bytes = sink.finish().expect("closes").expect("a writer").into_inner();
        let log = LogReader::from_bytes("sink", bytes).expect("reads");
        let msgs: Vec<Message> = log.messages().collect::<Result<_, _>>().expect("decodes");
        let Message::Json(first) = &msgs[0] else {
            panic!("{:?}", msgs[0])
        };
        assert_eq!(first.topic, topics::RUN_CONFIG);
        assert_eq!(first.t_ns, cfg.epoch_ns);
        let back: RunConfig = first.parse().expect("a RunConfig").expect("parses");
        assert_eq!(back, cfg);
        let job: control::JobConfig = serde_json::from_value(back.job).expect("job settings read back");
        assert_eq!(job, control::JobConfig::default());
        let Message::Frame(f) = &msgs[1] else {
            panic!("{:?}", msgs[1])
        };
        assert_eq!((f.seq, f.t_ns), (7, cfg.epoch_ns + 40_000_000));
        let d = msgs
            .iter()
            .find_map(|m| match m {
                Message::Json(j) => j.parse::<Detections>(),
                _ => None,
            })
            .expect("detections")
            .expect("parse");
        assert_eq!(d.frame_seq, u64::from(f.seq));
        assert_eq!(d.embryos[0].center_px, [30.0, 20.0]);
        let yolk = d.embryos[0].yolk.expect("the yolk is logged");
        assert_eq!(
            (yolk.center_px, yolk.axes_px, yolk.angle_deg),
            ([31.0, 22.0], [12.0, 9.0], 15.0)
        );
        assert_eq!(d.embryos[0].cell, None, "no cell found: null");
    }

    #[test]
    fn an_event_before_the_configuration_is_an_error_when_the_log_closes() {
        let rec = Recorder::new(Cursor::new(Vec::new())).expect("recorder");
        let mut sink = RunSink::new(Some(rec), (72.0, 40.0), false);
        sink.event(0, &Ce::Frame(&frame(0)));
        let err = sink.finish().expect_err("refused");
        assert!(
            err.to_string().contains("before the run's configuration"),
            "{err}"
        );
    }
}
