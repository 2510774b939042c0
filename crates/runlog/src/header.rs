//! The first message of every log: the whole configuration of the run
//! (`record::json::RunConfig`), built from the very values the job is given,
//! so that `replay` re-runs a log with its own settings.
//!
//! Log time starts at a real epoch: simulated runs use [`SIM_EPOCH_NS`], a
//! fixed date, so the same seed still gives the same bytes; real runs use
//! the wall-clock time at their start.

use std::path::Path;

use control::{JobConfig, Optics};
use record::json::{RunConfig, SimDish, TipTemplateInfo};
use sha2::{Digest, Sha256};
use vision::TipTemplate;

use crate::RunLogError;

/// What a simulated run is made from; logged first so `replay` can run it again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimRun {
    /// Dish seed.
    pub seed: u64,
    /// Embryos in the dish.
    pub embryos: usize,
    /// The manipulator envelope of a rig file, controller coordinates
    /// (None: the driver's default), kept as a real rig keeps it.
    pub envelope_um: Option<[(f64, f64); 3]>,
    /// The simulated pipette's elevation above the dish, degrees.
    pub pipette_elevation_deg: f64,
}

/// Log time of a simulated run's start: 2025-01-01T00:00:00Z, ns since the Unix epoch.
pub const SIM_EPOCH_NS: u64 = 1_735_689_600_000_000_000;

/// Which command wrote a log: `run` logs can be re-run by `replay`.
pub const COMMAND_RUN: &str = "run";
/// The console's logs (`serve`): operator actions, not one job.
pub const COMMAND_SERVE: &str = "serve";

/// The wall-clock time now, ns since the Unix epoch (a real run's epoch).
pub fn wall_epoch_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The template as logged: its size, tip offset and SHA-256 (see
/// [`TipTemplateInfo::sha256`] for what is hashed).
pub fn template_info(t: &TipTemplate, source: String) -> TipTemplateInfo {
    let (w, h) = (t.width() as u32, t.height() as u32);
    let (ox, oy) = t.tip_offset();
    let (ox, oy) = (ox as u32, oy as u32);
    let mut hash = Sha256::new();
    for v in [w, h, ox, oy] {
        hash.update(v.to_le_bytes());
    }
    let view = t.view();
    for row in view.rows() {
        hash.update(row);
    }
    let sha256 = hash
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>();
    TipTemplateInfo {
        sha256,
        width: w,
        height: h,
        offset_px: [ox, oy],
        source,
    }
}

/// The simulated rig's optics: the rig's 4x microscope (NA of the
/// synthetic optics) at the simulator's pixel size.
pub fn sim_optics() -> Optics {
    Optics {
        na: sim::NA,
        um_per_px: sim::UM_PER_PX,
        ..Optics::default()
    }
}

fn to_value<T: serde::Serialize>(v: &T, what: &'static str) -> Result<serde_json::Value, RunLogError> {
    serde_json::to_value(v).map_err(|e| RunLogError::Json {
        what,
        reason: e.to_string(),
    })
}

/// The header of a simulated run (`run` or the console): the dish, the
/// job's settings and the rendered template.
///
/// # Errors
/// When a setting cannot be written as JSON (a bug).
pub fn sim_config(
    command: &str,
    run: SimRun,
    job: &JobConfig,
    template: &TipTemplate,
    config_file: Option<&Path>,
) -> Result<RunConfig, RunLogError> {
    Ok(RunConfig {
        version: env!("CARGO_PKG_VERSION").into(),
        command: command.into(),
        rig: "sim".into(),
        sim: Some(SimDish {
            seed: run.seed,
            embryos: run.embryos as u64,
            envelope_um: run.envelope_um.map(|e| e.map(|(lo, hi)| [lo, hi])),
            pipette_elevation_deg: Some(run.pipette_elevation_deg),
        }),
        config_file: config_file.map(|p| p.display().to_string()),
        epoch_ns: SIM_EPOCH_NS,
        optics: to_value(&sim_optics(), "optics")?,
        job: to_value(job, "job settings")?,
        tip_template: template_info(template, "sim".into()),
    })
}

/// The optics of a real rig as its header logs them: the microscope, its
/// depth of field and the embryo sizes looked for.
pub fn real_optics(microscope: &Optics, embryo_diameter_um: (f64, f64)) -> serde_json::Value {
    serde_json::json!({
        "na": microscope.na,
        "magnification": microscope.magnification,
        "wavelength_um": microscope.wavelength_um,
        "um_per_px": microscope.um_per_px,
        "depth_of_field_um": microscope.depth_of_field_um(),
        "embryo_diameter_um": [embryo_diameter_um.0, embryo_diameter_um.1],
    })
}

/// The header of a run on real devices, whose log starts at `epoch_ns`.
///
/// # Errors
/// When a setting cannot be written as JSON (a bug).
pub fn real_config(
    job: &JobConfig,
    optics: serde_json::Value,
    template: &TipTemplate,
    template_path: &Path,
    config_file: Option<&Path>,
    epoch_ns: u64,
) -> Result<RunConfig, RunLogError> {
    Ok(RunConfig {
        version: env!("CARGO_PKG_VERSION").into(),
        command: COMMAND_RUN.into(),
        rig: "real".into(),
        sim: None,
        config_file: config_file.map(|p| p.display().to_string()),
        epoch_ns,
        optics,
        job: to_value(job, "job settings")?,
        tip_template: template_info(template, template_path.display().to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_template_hash_changes_with_any_pixel_or_the_offset() {
        let px: Vec<u8> = (0..48u8).collect();
        let view = vision::ImageView::packed(&px, 8, 6).expect("view");
        let a = template_info(&TipTemplate::new(&view, (2, 3)).expect("t"), "a".into());
        assert_eq!(a.sha256.len(), 64);
        assert_eq!((a.width, a.height, a.offset_px), (8, 6, [2, 3]));
        let b = template_info(&TipTemplate::new(&view, (3, 3)).expect("t"), "b".into());
        assert_ne!(a.sha256, b.sha256);
        let mut px2 = px.clone();
        px2[47] ^= 1;
        let view2 = vision::ImageView::packed(&px2, 8, 6).expect("view");
        let c = template_info(&TipTemplate::new(&view2, (2, 3)).expect("t"), "c".into());
        assert_ne!(a.sha256, c.sha256);
        // SHA-256 of the same bytes, computed another way: header then pixels.
        let mut h = Sha256::new();
        h.update([8, 0, 0, 0, 6, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0]);
        h.update(&px);
        let want: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(a.sha256, want);
    }

    #[test]
    fn the_sim_epoch_is_the_first_of_january_2025() {
        // 55 years of 365 days plus the 14 leap days from 1972 to 2024.
        let days = 55 * 365 + 14;
        assert_eq!(SIM_EPOCH_NS, days * 86_400 * 1_000_000_000);
    }
}
