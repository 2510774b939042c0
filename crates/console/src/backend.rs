//! The seam between the console and the rig: what the worker thread asks
//! of the devices and the control code. The console itself decides nothing
//! about the rig; a backend delegates every action to `control` and logs
//! it to the run's MCAP.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use rig::StopHandle;

use super::state::{Event, Shot};

/// Where a backend sends what the operator should see.
pub trait Publish {
    /// Shows an event on the page.
    fn publish(&self, event: Event);
}

impl Publish for super::state::Shared {
    fn publish(&self, event: Event) {
        super::state::Shared::publish(self, event)
    }
}

/// Asks a running action to stop at the next safe point (between steps).
#[derive(Debug, Clone, Default)]
pub struct Finish(Arc<AtomicBool>);

impl Finish {
    /// Not asked yet.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks for the finish.
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// Clears an old request before a new action starts.
    pub fn reset(&self) {
        self.0.store(false, Ordering::SeqCst);
    }
    /// Whether the finish was asked for.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// The rig and its control code as the console uses them.
///
/// Each long action returns a one-line summary for the status line, or an
/// error that the console shows as is.
pub trait Backend: Send {
    /// Pixel size, um/px.
    fn um_per_px(&self) -> f64;
    /// Camera frames per second (the live view's pace).
    fn fps(&self) -> f64;
    /// Interrupts manipulator motion from any thread.
    fn stop_handle(&self) -> Arc<dyn StopHandle>;
    /// The last known focus z and manipulator position (no device is polled
    /// for the manipulator: that is read only around moves).
    fn positions(&mut self) -> (Option<f64>, Option<[f64; 3]>);
    /// Grabs one live frame with the positions at that time.
    fn grab(&mut self) -> anyhow::Result<Shot>;
    /// Cell Autofocus, publishing each focus sample as it comes.
    fn autofocus(&mut self, out: &dyn Publish, finish: &Finish) -> anyhow::Result<String>;
    /// Image Process: detects the embryos and the tip in a fresh frame.
    fn image_process(&mut self, out: &dyn Publish) -> anyhow::Result<String>;
    /// Cell Auto Microinject: the whole sequence on every embryo.
    fn microinject(&mut self, out: &dyn Publish, finish: &Finish) -> anyhow::Result<String>;
    /// Logs that the operator saved `shot` to `image` (for the MCAP).
    fn note_saved(&mut self, shot: &Shot, image: &Path) -> anyhow::Result<()>;
    /// The questions this rig may ask the operator (a manual stage), if any.
    fn prompt(&self) -> Option<super::prompt::ConsolePrompt> {
        None
    }
    /// Closes the log cleanly and writes the report into `run_dir`; returns the report's path.
    fn finish(self: Box<Self>, run_dir: &Path) -> anyhow::Result<std::path::PathBuf>;
}
