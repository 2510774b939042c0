//! The console's backend over any rig: its devices (the seeded simulated
//! rig of plain `serve`, or the devices of a rig file with `serve
//! --config`) driven only through `control` (the autofocus, the whole
//! sequence) and `vision` (Image Process), every event logged to the MCAP
//! through run's own log sink. The console adds no rig logic of its own,
//! and nothing here knows which kind of rig it drives.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;

use anyhow::Context as _;
use control::{Event as Ce, JobConfig, JobReport, Rig, Sink};
use rig::{Camera, FocusDrive, Frame, Injector, Manipulator, Stage, StopHandle};
use rig::{Clock, SystemClock};
use vision::{Detector, TipFinder};

use super::backend::{Backend, Finish, Publish};
use super::guard::{Flags, GuardCamera, GuardManipulator, HaltingStop};
use super::sink::{ConsoleSink, Pace};
use super::state::{Event, Shot};
use runlog::sink::RunSink;

/// The run's log sink (the same adapter `microinject run` uses).
pub(crate) type LogSink = RunSink<BufWriter<File>>;

/// The devices as the console holds them: Stop and Exit reach into the camera and the manipulator.
pub(crate) type GuardedRig<C, F, M, S, I, K> = Rig<GuardCamera<C>, F, GuardManipulator<M>, S, I, K>;

/// A rig behind the console.
pub struct RigBackend<C, F, M, S, I, K> {
    rig: Option<GuardedRig<C, F, M, S, I, K>>,
    cfg: JobConfig,
    finder: TipFinder,
    detector: Detector,
    log: LogSink,
    template_px: (f64, f64),
    flags: Arc<Flags>,
    stop: Arc<dyn StopHandle>,
    speed: f64,
    embryos: usize,
    frame: Frame,
    manip_um: Option<[f64; 3]>,
    reports: Vec<JobReport>,
    /// What report.json says about the rig (`{"seed": 1}`, `{"config": "rig.toml"}`).
    about: serde_json::Map<String, serde_json::Value>,
    fps: f64,
    prompt: Option<crate::prompt::ConsolePrompt>,
}

impl<C, F, M, S, I, K> std::fmt::Debug for RigBackend<C, F, M, S, I, K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigBackend")
            .field("about", &self.about)
            .finish_non_exhaustive()
    }
}

/// What a backend is built from, besides its devices.
pub(crate) struct Parts {
    /// The job's settings.
    pub cfg: JobConfig,
    /// The tip finder for this rig's pipette.
    pub finder: TipFinder,
    /// The log, its header already written.
    pub log: LogSink,
    /// Simulated seconds per wall second (0: no pacing; a real rig's clock is the wall's).
    pub speed: f64,
    /// How many embryos the dish is expected to hold (for "embryo k of N").
    pub embryos: usize,
    /// The camera's frame rate.
    pub fps: f64,
    /// What report.json says about the rig.
    pub about: serde_json::Map<String, serde_json::Value>,
}

impl<C, F, M, S, I, K> RigBackend<C, F, M, S, I, K>
where
    C: Camera,
    F: FocusDrive,
    M: Manipulator,
    S: Stage,
    I: Injector,
    K: Clock,
{
    /// The console over `rig` with `parts`: the positions read once, the session's start logged.
    pub(crate) fn from_parts(rig: Rig<C, F, M, S, I, K>, parts: Parts) -> Self {
        let Parts {
            cfg,
            finder,
            mut log,
            speed,
            embryos,
            fps,
            about,
        } = parts;
        let flags = Arc::new(Flags::default());
        let stop: Arc<dyn StopHandle> = Arc::new(HaltingStop {
            inner: rig.manipulator.stop_handle(),
            flags: flags.clone(),
        });
        let Rig {
            camera,
            focus,
            manipulator,
            stage,
            injector,
            clock,
        } = rig;
        let mut rig = Rig {
            camera: GuardCamera {
                inner: camera,
                flags: flags.clone(),
            },
            focus,
            manipulator: GuardManipulator {
                inner: manipulator,
                flags: flags.clone(),
            },
            stage,
            injector,
            clock,
        };
        // One position read at start; the live view never polls the MP-285
        // (a query while the hand wheel turns can crash a real one).
        let manip_um = rig.manipulator.position_um().ok();
        drain(&mut log, &mut rig);
        let about_text = serde_json::Value::Object(about.clone()).to_string();
        note(
            &mut log,
            rig.clock.now_ns(),
            &format!("session start: {about_text}, {embryos} embryos"),
        );
        let (tw, th) = (finder.template().width(), finder.template().height());
        RigBackend {
            rig: Some(rig),
            cfg,
            finder,
            template_px: (tw as f64, th as f64),
            detector: Detector::new(),
            log,
            flags,
            stop,
            speed,
            embryos: embryos.max(1),
            frame: Frame::new(),
            manip_um,
            reports: Vec::new(),
            about,
            fps,
            prompt: None,
        }
    }

    /// Shows this rig's questions (a manual stage's) on the page through `prompt`.
    pub fn with_prompt(mut self, prompt: crate::prompt::ConsolePrompt) -> Self {
        self.prompt = Some(prompt);
        self
    }

    /// Clears an emergency stop: a new action is the operator's decision to move again.
    fn start_action(&mut self) {
        self.flags.halted.store(false, Ordering::SeqCst);
        // Only Exit sets `closing`, and no action starts after Exit.
        self.flags.closing.store(false, Ordering::SeqCst);
    }

    /// What an action's sink starts from (the focus z unknown until read).
    fn sink_start(&self) -> Start {
        Start {
            flags: self.flags.clone(),
            speed: self.speed,
            of: self.embryos,
            z_um: None,
            manip_um: self.manip_um,
        }
    }
}

/// Logs the devices' byte-level exchanges since the last call, oldest
/// first: each device read outside the control sequence is logged at once,
/// so log time never goes back.
fn drain<C, F, M, S, I, K>(log: &mut dyn Sink, rig: &mut GuardedRig<C, F, M, S, I, K>)
where
    F: FocusDrive,
    M: Manipulator,
    I: Injector,
{
    let mut wire = Vec::new();
    rig.manipulator.drain_wire(&mut wire);
    rig.focus.drain_wire(&mut wire);
    rig.injector.drain_wire(&mut wire);
    wire.sort_by_key(|w| w.t_ns);
    for w in &wire {
        log.event(w.t_ns, &Ce::Wire(w));
    }
}

/// What a new [`ConsoleSink`] starts from.
struct Start {
    flags: Arc<Flags>,
    speed: f64,
    of: usize,
    z_um: Option<f64>,
    manip_um: Option<[f64; 3]>,
}

/// Logs an operator action, in the run's log topic.
fn note(log: &mut LogSink, t_ns: rig::Nanos, what: &str) {
    let message = format!("console: {what}");
    log.event(
        t_ns,
        &Ce::Log {
            level: control::Level::Info,
            message: &message,
        },
    );
}

fn sink<'a>(
    out: &'a dyn Publish,
    log: &'a mut LogSink,
    finish: &'a Finish,
    template_px: (f64, f64),
    start: Start,
) -> ConsoleSink<'a> {
    ConsoleSink {
        out,
        log,
        pace: Pace::new(start.speed),
        finish,
        flags: start.flags,
        template_px,
        of: start.of,
        z_um: start.z_um,
        manip_um: start.manip_um,
        rows: 0,
        embryo: 0,
        frame_seq: None,
    }
}

impl<C, F, M, S, I, K> Backend for RigBackend<C, F, M, S, I, K>
where
    C: Camera + Send,
    F: FocusDrive + Send,
    M: Manipulator + Send,
    S: Stage + Send,
    I: Injector + Send,
    K: Clock + Send,
{
    fn um_per_px(&self) -> f64 {
        self.cfg.um_per_px
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn stop_handle(&self) -> Arc<dyn StopHandle> {
        self.stop.clone()
    }

    fn positions(&mut self) -> (Option<f64>, Option<[f64; 3]>) {
        let z = self.rig.as_mut().and_then(|r| r.focus.z_um().ok());
        if let Some(rig) = self.rig.as_mut() {
            drain(&mut self.log, rig);
        }
        (z, self.manip_um)
    }

    fn grab(&mut self) -> anyhow::Result<Shot> {
        let rig = self.rig.as_mut().context("the rig is busy")?;
        rig.camera.inner.grab(&mut self.frame)?;
        let z_um = rig.focus.z_um().ok();
        drain(&mut self.log, rig);
        Ok(Shot {
            frame: self.frame.clone(),
            z_um,
            manip_um: self.manip_um,
        })
    }

    fn autofocus(&mut self, out: &dyn Publish, finish: &Finish) -> anyhow::Result<String> {
        self.start_action();
        let (lo, hi) = self.cfg.focus_range_um;
        let mut af = control::autofocus::AutofocusConfig::new(lo, hi);
        af.coarse_um = self.cfg.coarse_um;
        af.fine_um = self.cfg.fine_um;
        af.frame_budget = self.cfg.focus_frame_budget;
        out.publish(Event::FocusStart);
        let mut start = self.sink_start();
        let rig = self.rig.as_mut().context("the rig is busy")?;
        let z0 = rig.focus.z_um().ok();
        drain(&mut self.log, rig);
        // Upward from where the drive stands, as the sequence's own field autofocus does.
        if let Some(z) = z0 {
            af.start_um = z.clamp(lo, hi);
        }
        note(&mut self.log, rig.clock.now_ns(), "Cell Autofocus");
        start.z_um = z0;
        let mut sink = sink(out, &mut self.log, finish, self.template_px, start);
        let run = control::run_autofocus(
            &mut rig.camera,
            &mut rig.focus,
            &rig.clock,
            af,
            None,
            &mut self.frame,
            &mut sink,
        );
        let run = match run {
            Ok(r) => r,
            Err(e) => {
                out.publish(Event::FocusDone { best_z_um: None });
                return Err(e.into());
            }
        };
        let best = run.outcome.z_um();
        out.publish(Event::FocusDone { best_z_um: best });
        sink.z_um = rig.focus.z_um().ok();
        drain(&mut sink, rig);
        out.publish(Event::Positions {
            z_um: sink.z_um,
            manip_um: None,
        });
        // Show the image at the chosen focus.
        if rig.camera.grab(&mut self.frame).is_ok() {
            let t = rig.clock.now_ns();
            sink.event(t, &Ce::Frame(&self.frame));
        }
        Ok(match best {
            Some(z) => format!("best z {z:.1} um in {} frames", run.curve.len()),
            None => format!("no focus found in {} frames", run.curve.len()),
        })
    }

    fn image_process(&mut self, out: &dyn Publish) -> anyhow::Result<String> {
        self.start_action();
        let finish = Finish::new();
        let mut start = self.sink_start();
        let rig = self.rig.as_mut().context("the rig is busy")?;
        let z0 = rig.focus.z_um().ok();
        drain(&mut self.log, rig);
        note(&mut self.log, rig.clock.now_ns(), "Image Process");
        start.z_um = z0;
        let mut sink = sink(out, &mut self.log, &finish, self.template_px, start);
        rig.camera.grab(&mut self.frame)?;
        let t = rig.clock.now_ns();
        sink.event(t, &Ce::Frame(&self.frame));
        let view = self.frame.view()?;
        // The detection time shown is compute time, measured at the edge.
        let watch = SystemClock::new();
        let seen = control::image_process(
            &mut self.detector,
            &mut self.finder,
            &view,
            &self.cfg,
            Some(&watch),
        )?;
        let (embryos, tip) = (&seen.embryos, seen.tip);
        let detect_ms = seen.detect_ms.unwrap_or(0.0);
        let seq = self.frame.seq;
        sink.event(
            t,
            &Ce::Detections {
                frame_seq: seq,
                embryos,
            },
        );
        sink.event(
            t,
            &Ce::Tip {
                frame_seq: seq,
                tip: tip.as_ref(),
            },
        );
        let alive = embryos.iter().filter(|e| !e.dead).count();
        out.publish(Event::Detections {
            frame_seq: seq,
            embryos: sink_embryos(embryos),
            elapsed_ms: Some(detect_ms),
        });
        // Where the sequence would inject first, by the job's own aim.
        let target = seen
            .first
            .and_then(|i| control::geometry::aim_point(&embryos[i], self.cfg.target))
            .map(|(p, _)| ([p.0, p.1], seq));
        out.publish(Event::Target(target));
        Ok(format!(
            "{} embryo(s) ({} dead) in {:.0} ms; tip {}",
            embryos.len(),
            embryos.len() - alive,
            detect_ms,
            match tip {
                Some(m) => format!("at ({:.1}, {:.1}) px, score {:.3}", m.tip.0, m.tip.1, m.score),
                None => "not found".into(),
            }
        ))
    }

    fn microinject(&mut self, out: &dyn Publish, finish: &Finish) -> anyhow::Result<String> {
        self.start_action();
        let rig = self.rig.take().context("the rig is busy")?;
        let start = self.sink_start();
        let t = rig.clock.now_ns();
        note(&mut self.log, t, "Cell Auto Microinject");
        let mut sink = sink(out, &mut self.log, finish, self.template_px, start);
        let finder = self.finder.clone();
        let job = control::Job::new(rig, self.cfg.clone(), finder, &mut sink);
        let mut job = match job {
            Ok(j) => j.with_stopwatch(Box::new(SystemClock::new())),
            Err(e) => return Err(e.into()),
        };
        let report = job.run();
        let mut rig = job.into_rig();
        self.manip_um = sink.manip_um;
        drop(sink);
        self.manip_um = rig.manipulator.position_um().ok().or(self.manip_um);
        let z_um = rig.focus.z_um().ok();
        drain(&mut self.log, &mut rig);
        out.publish(Event::Positions {
            z_um,
            manip_um: self.manip_um,
        });
        self.rig = Some(rig);
        let summary = format!(
            "{} of {} injected{}",
            report.injected(),
            report.rows.len(),
            report
                .stop_reason
                .as_ref()
                .map(|r| format!("; stopped safely: {r}"))
                .unwrap_or_default()
        );
        let stopped = report.safe_stopped;
        self.reports.push(report);
        if stopped {
            anyhow::bail!("{summary}");
        }
        Ok(summary)
    }

    fn prompt(&self) -> Option<crate::prompt::ConsolePrompt> {
        self.prompt.clone()
    }

    fn note_saved(&mut self, shot: &Shot, image: &Path) -> anyhow::Result<()> {
        note(
            &mut self.log,
            shot.frame.t_ns,
            &format!("Save Image: {}", image.display()),
        );
        Ok(())
    }

    fn finish(mut self: Box<Self>, run_dir: &Path) -> anyhow::Result<PathBuf> {
        let t = self.rig.as_ref().map(|r| r.clock.now_ns()).unwrap_or(0);
        note(&mut self.log, t, "Exit");
        let report = run_dir.join("report.json");
        let runs: Vec<serde_json::Value> = self.reports.iter().map(report_json).collect();
        let mut value = self.about.clone();
        value.insert("runs".into(), serde_json::Value::Array(runs));
        let value = serde_json::Value::Object(value);
        let text = serde_json::to_string_pretty(&value)?;
        std::fs::write(&report, text).with_context(|| format!("cannot write {}", report.display()))?;
        self.log.finish()?;
        Ok(report)
    }
}

fn sink_embryos(embryos: &[vision::Embryo]) -> Vec<super::state::EmbryoInfo> {
    embryos
        .iter()
        .map(|e| super::state::EmbryoInfo {
            center: [e.center.0, e.center.1],
            axes: [e.axes.0, e.axes.1],
            angle_deg: e.angle_deg,
            block: e.block,
            param1: e.param1,
            dead: e.dead,
        })
        .collect()
}

/// One run of Cell Auto Microinject as the report's JSON: the results table.
fn report_json(r: &JobReport) -> serde_json::Value {
    let rows: Vec<serde_json::Value> = r.rows.iter().map(runlog::report::row_json).collect();
    serde_json::json!({
        "rows": rows,
        "injected": r.injected(),
        "safe_stopped": r.safe_stopped,
        "stop_reason": r.stop_reason,
        "elapsed_s": r.elapsed_ns as f64 * 1e-9,
    })
}
