//! The worker thread: the one owner of the rig. It paces the live view at
//! the camera's rate, runs one long action at a time through the backend,
//! saves images, and at Exit closes the log and writes the report.
//!
//! The HTTP threads reach it only through a channel of [`Action`]s and the
//! [`Shared`] state; the emergency stop bypasses it (the stop handle).

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::backend::{Backend, Finish};
use super::state::{Action, Event, Saved, Shared, Shot};

/// How often an idle worker looks at its channel.
const IDLE_POLL: Duration = Duration::from_millis(100);

/// Runs the worker until Exit, a shutdown, or until every sender is gone.
pub fn run(
    mut backend: Box<dyn Backend>,
    shared: Arc<Shared>,
    rx: Receiver<Action>,
    finish: Finish,
    shutdown: crate::Shutdown,
) {
    let interval = Duration::from_secs_f64(1.0 / backend.fps().clamp(0.5, 200.0));
    let mut next_grab = Instant::now();
    let (z_um, manip_um) = backend.positions();
    shared.publish(Event::Positions { z_um, manip_um });
    loop {
        if shutdown.requested() {
            shared.lock().exiting = true;
            shared.publish(Event::Status("signal: stopping like Exit".into()));
            break;
        }
        let live = shared.lock().live;
        let wait = if live {
            next_grab.saturating_duration_since(Instant::now())
        } else {
            IDLE_POLL
        };
        match rx.recv_timeout(wait) {
            Ok(Action::Exit) | Err(RecvTimeoutError::Disconnected) => break,
            Ok(action) => handle(backend.as_mut(), &shared, action, &finish),
            Err(RecvTimeoutError::Timeout) => {}
        }
        let live = shared.lock().live;
        if live && Instant::now() >= next_grab {
            match backend.grab() {
                Ok(shot) => shared.publish(Event::Frame(Box::new(shot))),
                Err(e) => {
                    shared.lock().live = false;
                    shared.publish(Event::Status(format!("live video stopped: {e:#}")));
                }
            }
            // A slow grab must not make the next ones pile up.
            next_grab = (next_grab + interval).max(Instant::now());
        }
    }
    close(backend, &shared);
}

fn close(backend: Box<dyn Backend>, shared: &Shared) {
    shared.publish(Event::Status(
        "Exit: closing the log and saving the report".into(),
    ));
    let run_dir = shared.lock().run_dir.clone();
    let outcome = backend.finish(&run_dir);
    let mut s = shared.lock();
    s.live = false;
    s.busy = None;
    match outcome {
        Ok(report) => {
            let line = format!(
                "closed: log {} and report {} saved",
                s.log_path.display(),
                report.display()
            );
            s.report = Some(report);
            s.status = line.clone();
            s.push_message(line);
        }
        Err(e) => {
            let line = format!("closing failed: {e:#}");
            s.status = line.clone();
            s.push_message(line);
        }
    }
    s.exited = true;
}

fn handle(backend: &mut dyn Backend, shared: &Shared, action: Action, finish: &Finish) {
    match action {
        Action::StartLive => shared.publish(Event::Status("live video on".into())),
        Action::StopLive => shared.publish(Event::Status("live video stopped; the image is kept".into())),
        Action::SaveImage => {
            let shot = shared.lock().shot.clone();
            let outcome = match shot {
                Some(shot) => save(backend, shared, &shot),
                None => Err(anyhow::anyhow!("there is no image yet")),
            };
            if let Err(e) = outcome {
                shared.publish(Event::Status(format!("Save Image failed: {e:#}")));
            }
        }
        Action::Autofocus | Action::ImageProcess | Action::Microinject => {
            // An emergency stop of an earlier action must not end this one.
            if !shared.lock().exiting {
                finish.reset();
            }
            // Overlays are drawn only on the frame they were computed from,
            // so the live view pauses on the processed frame.
            let paused = action == Action::ImageProcess && std::mem::take(&mut shared.lock().live);
            let outcome = match action {
                Action::Autofocus => backend.autofocus(shared, finish),
                Action::ImageProcess => backend.image_process(shared),
                _ => backend.microinject(shared, finish),
            };
            if paused {
                shared.publish(Event::Status(
                    "live video paused on the processed frame; Start Live resumes".into(),
                ));
            }
            let stopped = shared.lock().stopped;
            let line = match outcome {
                Ok(summary) => format!("{}: {summary}", action.label()),
                Err(e) if stopped => format!("{} stopped by the operator: {e:#}", action.label()),
                Err(e) => format!("{} failed: {e:#}", action.label()),
            };
            shared.lock().busy = None;
            shared.publish(Event::Status(line));
        }
        Action::Exit | Action::Stop | Action::Continue => {}
    }
}

/// Saves the shot as a lossless PNG with a JSON file of its metadata.
fn save(backend: &mut dyn Backend, shared: &Shared, shot: &Shot) -> anyhow::Result<()> {
    let (run_dir, um_per_px) = {
        let s = shared.lock();
        (s.run_dir.clone(), s.um_per_px)
    };
    let stem = format!("image-{:06}", shot.frame.seq);
    let image = run_dir.join(format!("{stem}.png"));
    let meta = run_dir.join(format!("{stem}.json"));
    let view = shot.frame.view()?;
    devices::imagefile::save_gray_png(&image, &view)?;
    write_meta(&meta, &image, shot, um_per_px)?;
    backend.note_saved(shot, &image)?;
    shared.lock().saved.push(Saved {
        image: image.clone(),
        meta: meta.clone(),
    });
    shared.publish(Event::Status(format!(
        "Save Image: {} (metadata {})",
        image.display(),
        meta.display()
    )));
    Ok(())
}

fn write_meta(meta: &Path, image: &Path, shot: &Shot, um_per_px: f64) -> anyhow::Result<()> {
    let unix_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    let value = serde_json::json!({
        "image": image.file_name().map(|n| n.to_string_lossy().into_owned()),
        "seq": shot.frame.seq,
        "t_ns": shot.frame.t_ns,
        "wall_time_unix_ms": unix_ms,
        "width": shot.frame.width,
        "height": shot.frame.height,
        "z_um": shot.z_um,
        "manipulator_um": shot.manip_um,
        "um_per_px": um_per_px,
    });
    let text = serde_json::to_string_pretty(&value)?;
    std::fs::write(meta, text).map_err(|e| anyhow::anyhow!("{}: {e}", meta.display()))?;
    Ok(())
}

/// The directory a session writes into when `--out` is not given.
pub fn default_run_dir() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from(format!("console-{secs}"))
}
