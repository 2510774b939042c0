//! `microinject threshold`: the adaptive mean threshold of one image file,
//! written as a 0/255 PNG (OpenCV's MEAN_C / THRESH_BINARY, bit for bit).
//!
//! With `--json` it prints `{"file", "block", "param1", "elapsed_us"}`, where
//! `elapsed_us` times the threshold alone on the decoded frame (no decoding,
//! no encoding): the median of `--repeat N` runs, so that a peer script can
//! time OpenCV on the same pixels in the same run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use vision::{ImageView, Thresholder};

use super::focus::timing;

/// Arguments of `microinject threshold`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The image file to threshold.
    pub image: PathBuf,
    /// Block size in pixels (odd, at least 3).
    #[arg(long)]
    pub block: usize,
    /// Offset subtracted from the local mean (grey levels; may be negative or fractional).
    #[arg(long, allow_negative_numbers = true)]
    pub param1: f64,
    /// Output PNG path (the binary image is lossless: PNG only).
    #[arg(short = 'o', long = "output", value_name = "OUT.png")]
    pub output: Option<PathBuf>,
    /// Print {"file", "block", "param1", "elapsed_us"} on stdout.
    #[arg(long)]
    pub json: bool,
    /// Run the threshold N times on the decoded frame; elapsed_us is the median.
    #[arg(long, default_value_t = 1, value_parser = timing::parse_repeat)]
    pub repeat: usize,
}

/// Refuses an output name that is not `.png`: a lossy format would change the 0/255 mask.
fn check_png(path: &Path) -> anyhow::Result<()> {
    let png = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !png {
        anyhow::bail!(
            "{}: the threshold is written as PNG only (a lossy format would change the mask); name the output .png",
            path.display()
        );
    }
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.output.is_none() && !args.json {
        anyhow::bail!("threshold: give -o OUT.png for the binary image, or --json for the timing");
    }
    if let Some(path) = &args.output {
        check_png(path)?;
    }
    // The file errors already name the file and the reason; no chain to repeat.
    let frame = devices::imagefile::load_gray(&args.image).map_err(|e| anyhow::anyhow!("{e}"))?;
    let view = frame
        .view()
        .with_context(|| format!("{}: bad frame", args.image.display()))?;
    let mut binary = vec![0u8; view.width() * view.height()];
    let mut th = Thresholder::new();
    let mut times = Vec::with_capacity(args.repeat);
    for _ in 0..args.repeat {
        let t0 = Instant::now();
        th.apply_into(&view, args.block, args.param1, &mut binary)
            .with_context(|| format!("{}: threshold", args.image.display()))?;
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    if let Some(path) = &args.output {
        let out = ImageView::packed(&binary, view.width(), view.height())
            .with_context(|| format!("{}: output", path.display()))?;
        devices::imagefile::save_gray_png(path, &out).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if args.json {
        let line = serde_json::json!({
            "file": args.image.display().to_string(),
            "block": args.block,
            "param1": args.param1,
            "elapsed_us": timing::round1(timing::median(&mut times)),
        });
        println!("{line}");
    }
    Ok(ExitCode::SUCCESS)
}
