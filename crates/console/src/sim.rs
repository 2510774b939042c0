//! The console on the simulated rig (plain `serve`, or `serve --config` on
//! a rig file whose devices are all `sim`): the seeded `sim::SimRig` with
//! the settings `microinject run` uses on it.

use std::path::Path;

use anyhow::Context as _;
use config::RigConfig;
use control::{Rig, Target};
use rig::SimClock;
use runlog::header::{self, SimRun};
use runlog::simrun;
use sim::{SimCamera, SimFocusDrive, SimInjector, SimManipulator, SimRig, SimStage};
use vision::TipFinder;

use crate::rig_backend::{LogSink, Parts, RigBackend};

/// The simulated rig behind the console.
pub type SimBackend = RigBackend<SimCamera, SimFocusDrive, SimManipulator, SimStage, SimInjector, SimClock>;

impl SimBackend {
    /// The simulated dish of `run` with the job settings of `rig` (a rig
    /// file of `sim` devices; `None`: the simulator's own; either way the
    /// fields are the dish's), aiming at `target` when given (else the
    /// settings' own), logging to `log_path`; actions run at `speed`
    /// simulated seconds per wall second (0: flat out).
    ///
    /// # Errors
    /// When the settings are refused, the log cannot be created or the
    /// simulated rig cannot start.
    pub fn new(
        run: SimRun,
        rig: Option<&RigConfig>,
        target: Option<Target>,
        speed: f64,
        log_path: &Path,
    ) -> anyhow::Result<Self> {
        let run = SimRun {
            embryos: run.embryos.max(1),
            ..run
        };
        let sim = simrun::dish(run).context("the simulated rig did not start")?;
        // The same settings as `microinject run` on the simulated rig.
        let mut cfg = simrun::job_config(&sim, rig.map(RigConfig::job_config));
        if let Some(t) = target {
            cfg.target = t;
        }
        cfg.validate()?;
        let finder = TipFinder::new(sim::tip_template().context("cannot build the tip template")?);
        let rec =
            record::create_file(log_path).with_context(|| format!("cannot create {}", log_path.display()))?;
        let (tw, th) = sim::TIP_TEMPLATE_SIZE;
        let mut log = LogSink::new(Some(rec), (tw as f64, th as f64), false);
        log.start(&header::sim_config(
            header::COMMAND_SERVE,
            run,
            &cfg,
            finder.template(),
            rig.and_then(|c| c.path.as_deref()),
        )?);
        let SimRig {
            camera,
            focus,
            stage,
            manipulator,
            injector,
            clock,
            ..
        } = sim;
        let rig = Rig {
            camera,
            focus,
            manipulator,
            stage,
            injector,
            clock,
        };
        let mut about = serde_json::Map::new();
        about.insert("seed".into(), run.seed.into());
        Ok(RigBackend::from_parts(
            rig,
            Parts {
                cfg,
                finder,
                log,
                speed,
                embryos: run.embryos,
                fps: 1e9 / sim::FRAME_NS as f64,
                about,
            },
        ))
    }
}
