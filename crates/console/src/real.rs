//! The console on the devices of a rig file (`serve --config rig.toml`):
//! opened by `config::open` on one wall clock, as `run --config` opens
//! them, with the file's settings and its `[tip]` template, so every button
//! runs the same control code on the same devices as the automatic job.
//! STOP interrupts the real MP-285 through its driver's interrupt.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context as _;
use config::open;
use config::real::{RealCamera, RealFocus, RealInjector, RealManipulator, RealStage};
use config::RigConfig;
use control::Target;
use devices::stage::Prompt;
use rig::SystemClock;
use runlog::header;
use vision::TipFinder;

use crate::rig_backend::{LogSink, Parts, RigBackend};

/// The job's one clock on a real rig.
pub type WallClock = Arc<SystemClock>;

/// The devices of a rig file behind the console.
pub type RealBackend = RigBackend<
    RealCamera<WallClock>,
    RealFocus<WallClock>,
    RealManipulator<WallClock>,
    RealStage<WallClock>,
    RealInjector<WallClock>,
    WallClock,
>;

impl RealBackend {
    /// Opens every device of `cfg` (a manual stage asks `prompt` before each
    /// field), aiming at `target` when given (else the file's `[target]`),
    /// and starts the log at `log_path`.
    ///
    /// # Errors
    /// When a device is simulated or does not open (naming its key), `[tip]`
    /// is missing, or the log cannot be created.
    pub fn open(
        cfg: &RigConfig,
        target: Option<Target>,
        log_path: &Path,
        prompt: Box<dyn Prompt>,
    ) -> anyhow::Result<Self> {
        // Checks that need no device come first, so a mistake costs no port.
        open::refuse_sim_kinds(cfg)?;
        let template = open::tip_template(cfg)?;
        let mut job = cfg.job_config();
        if let Some(t) = target {
            job.target = t;
        }
        job.validate()?;
        let clock: WallClock = Arc::new(SystemClock::new());
        let epoch_ns = header::wall_epoch_ns();
        let devices = open::real_devices(cfg, clock.clone(), prompt)?;
        let rec =
            record::create_file(log_path).with_context(|| format!("cannot create {}", log_path.display()))?;
        let size = (template.width() as f64, template.height() as f64);
        let mut log = LogSink::new(Some(rec), size, false);
        let template_path = cfg
            .tip
            .as_ref()
            .map(|t| t.template_path.clone())
            .unwrap_or_default();
        let mut first = header::real_config(
            &job,
            header::real_optics(&cfg.optics.microscope, cfg.optics.embryo_diameter_um),
            &template,
            &template_path,
            cfg.path.as_deref(),
            epoch_ns,
        )?;
        first.command = header::COMMAND_SERVE.into();
        log.start(&first);
        let rig = devices.into_rig(clock);
        let mut about = serde_json::Map::new();
        if let Some(p) = &cfg.path {
            about.insert("config".into(), p.display().to_string().into());
        }
        Ok(RigBackend::from_parts(
            rig,
            Parts {
                embryos: job.fields_um.len(),
                cfg: job,
                finder: TipFinder::new(template),
                log,
                speed: 0.0,
                fps: cfg.camera.fps,
                about,
            },
        ))
    }
}
