//! The console on the simulated rig (plain `serve`): the seeded
//! `sim::SimRig` with the settings `microinject run` uses on it.

use std::path::Path;

use anyhow::Context as _;
use control::{JobConfig, Rig};
use rig::SimClock;
use runlog::header::{self, SimRun};
use sim::{SimCamera, SimFocusDrive, SimInjector, SimManipulator, SimOptions, SimRig, SimStage};
use vision::TipFinder;

use crate::rig_backend::{LogSink, Parts, RigBackend};

/// The simulated rig behind the console.
pub type SimBackend = RigBackend<SimCamera, SimFocusDrive, SimManipulator, SimStage, SimInjector, SimClock>;

impl SimBackend {
    /// A simulated dish of `embryos` from `seed`, logging to `log_path`;
    /// actions run at `speed` simulated seconds per wall second (0: flat out).
    ///
    /// # Errors
    /// When the log cannot be created or the simulated rig cannot start.
    pub fn new(seed: u64, embryos: usize, speed: f64, log_path: &Path) -> anyhow::Result<Self> {
        let embryos = embryos.max(1);
        let opts = SimOptions {
            embryos,
            ..SimOptions::default()
        };
        let sim = SimRig::new(seed, &opts).context("the simulated rig did not start")?;
        // The same settings as `microinject run` on the simulated rig.
        let cfg = JobConfig {
            um_per_px: sim::UM_PER_PX,
            fields_um: sim.fields_um(),
            focus_range_um: sim::FOCUS_RANGE_UM,
            ..JobConfig::default()
        };
        cfg.validate()?;
        let finder = TipFinder::new(sim::tip_template().context("cannot build the tip template")?);
        let rec =
            record::create_file(log_path).with_context(|| format!("cannot create {}", log_path.display()))?;
        let (tw, th) = sim::TIP_TEMPLATE_SIZE;
        let mut log = LogSink::new(Some(rec), (tw as f64, th as f64), false);
        let run = SimRun {
            seed,
            embryos,
            envelope_um: None,
        };
        log.start(&header::sim_config(
            header::COMMAND_SERVE,
            run,
            &cfg,
            finder.template(),
            None,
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
        about.insert("seed".into(), seed.into());
        Ok(RigBackend::from_parts(
            rig,
            Parts {
                cfg,
                finder,
                log,
                speed,
                embryos,
                fps: 1e9 / sim::FRAME_NS as f64,
                about,
            },
        ))
    }
}
