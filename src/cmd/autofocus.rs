//! `microinject autofocus --stack DIR`: the loop's two-phase autofocus over a
//! z-stack on disk (`stack.csv`: `file,z_um`); the camera answers each z with
//! the nearest plane.
//!
//! Prints `{"z_um": best, "frames": n, "curve": [[z, score], ...]}` with
//! `--json` (`z_um` is null and `reason` says why when no focus is found;
//! the exit status is then 1).
//!
//! The fine step must be at least 0.1 um and below the depth of field of
//! the optics (paper Eq. 5; the rig's 4x NA 0.1 objective by default, or
//! `--na`, `--magnification`, `--wavelength-um`), and the budget at most
//! 1000 frames: settings outside are refused before any plane is read.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use control::autofocus::{AutofocusConfig, AutofocusOutcome, FocusMethod};
use control::optics::Optics;
use control::{run_autofocus, NullSink};
use rig::Frame;
use rig::SimClock;
use vision::Rect;

/// Arguments of `microinject autofocus`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Directory with the plane images and `stack.csv` (header `file,z_um`).
    #[arg(long)]
    pub stack: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Coarse step, um.
    #[arg(long, default_value_t = 200.0)]
    pub coarse_um: f64,
    /// Fine step, um.
    #[arg(long, default_value_t = 50.0)]
    pub fine_um: f64,
    /// Where the search starts (default: the lowest plane); it moves upward.
    #[arg(long, allow_negative_numbers = true)]
    pub start_um: Option<f64>,
    /// Score only this region of each plane: X,Y,W,H in pixels.
    #[arg(long, value_parser = parse_roi)]
    pub roi: Option<Rect>,
    /// Most frames the search may take (3 to 1000).
    #[arg(long, default_value_t = 20)]
    pub budget: usize,
    /// Numerical aperture of the objective, for the depth of field (Eq. 5).
    #[arg(long, default_value_t = Optics::default().na)]
    pub na: f64,
    /// Total magnification M of Eq. 5 (objective x adapter x eyepiece).
    #[arg(long, default_value_t = Optics::default().magnification)]
    pub magnification: f64,
    /// Wavelength of the illumination, um.
    #[arg(long, default_value_t = Optics::default().wavelength_um)]
    pub wavelength_um: f64,
}

/// Parses `X,Y,W,H` into a rectangle with a non-zero size.
fn parse_roi(s: &str) -> Result<Rect, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        return Err(format!("'{s}': expected X,Y,W,H (four whole numbers)"));
    }
    let mut v = [0usize; 4];
    for (slot, p) in v.iter_mut().zip(&parts) {
        *slot = p
            .parse()
            .map_err(|_| format!("'{s}': '{p}' is not a whole number >= 0"))?;
    }
    if v[2] < 3 || v[3] < 1 {
        return Err(format!(
            "'{s}': the region must be at least 3 px wide and 1 px high"
        ));
    }
    Ok(Rect::new(v[0], v[1], v[2], v[3]))
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let optics = Optics {
        na: args.na,
        magnification: args.magnification,
        wavelength_um: args.wavelength_um,
        ..Optics::default()
    };
    // Checked before the stack is read, with what the planes cannot change: steps, budget, optics.
    let mut check = AutofocusConfig::new(0.0, 1.0);
    check.coarse_um = args.coarse_um;
    check.fine_um = args.fine_um;
    check.frame_budget = args.budget;
    check.validate_for(&optics).map_err(|e| anyhow::anyhow!("{e}"))?;
    let stack = devices::zstack::open(&args.stack).context("cannot open the z-stack")?;
    let (lo, hi) = stack.z_range();
    let (w, h) = stack.size();
    if let Some(r) = args.roi {
        if r.x + r.width > w || r.y + r.height > h {
            anyhow::bail!(
                "--roi {},{},{},{} leaves the {w}x{h} planes of {}",
                r.x,
                r.y,
                r.width,
                r.height,
                args.stack.display()
            );
        }
    }
    let mut cfg = AutofocusConfig::new(lo, hi);
    cfg.coarse_um = args.coarse_um;
    cfg.fine_um = args.fine_um;
    cfg.start_um = args.start_um.unwrap_or(lo);
    cfg.frame_budget = args.budget;
    cfg.validate_for(&optics).map_err(|e| anyhow::anyhow!("{e}"))?;
    let clock = SimClock::new();
    let (mut camera, mut focus) = stack.split(clock.clone());
    let mut frame = Frame::new();
    let run = run_autofocus(
        &mut camera,
        &mut focus,
        &clock,
        cfg,
        args.roi,
        &mut frame,
        &mut NullSink,
    )
    .context("autofocus failed")?;
    let curve: Vec<serde_json::Value> = run
        .curve
        .iter()
        .map(|&(z, s)| serde_json::json!([z, s]))
        .collect();
    let (z, reason, method) = match &run.outcome {
        AutofocusOutcome::Focused { z_um, method, .. } => (Some(*z_um), None, Some(*method)),
        AutofocusOutcome::NoFocus { reason, .. } => (None, Some(reason.describe()), None),
    };
    if args.json {
        let mut obj = serde_json::json!({
            "z_um": z,
            "frames": run.outcome.frames(),
            "curve": curve,
        });
        if let Some(r) = reason {
            obj["reason"] = serde_json::json!(r);
        }
        println!("{obj}");
    } else {
        match z {
            Some(z) => {
                let how = match method {
                    Some(FocusMethod::Interpolated) => "interpolated",
                    _ => "best plane",
                };
                println!("focus at z = {z:.2} um ({how}), {} frames", run.outcome.frames());
            }
            None => println!(
                "no focus: {} ({} frames)",
                reason.unwrap_or(""),
                run.outcome.frames()
            ),
        }
        for (z, s) in &run.curve {
            println!("  z {z:10.2} um  score {s:.0}");
        }
    }
    Ok(if z.is_some() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
