//! `microinject threshold`: the adaptive mean threshold of one image file,
//! written as a 0/255 PNG (OpenCV's MEAN_C / THRESH_BINARY, bit for bit).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use vision::ImageView;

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
    /// Output PNG path.
    #[arg(short = 'o', long = "output", value_name = "OUT.png")]
    pub output: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // The file errors already name the file and the reason; no chain to repeat.
    let frame = devices::imagefile::load_gray(&args.image).map_err(|e| anyhow::anyhow!("{e}"))?;
    let view = frame
        .view()
        .with_context(|| format!("{}: bad frame", args.image.display()))?;
    let binary = vision::adaptive_threshold(&view, args.block, args.param1)
        .with_context(|| format!("{}: threshold", args.image.display()))?;
    let out = ImageView::packed(&binary, view.width(), view.height())
        .with_context(|| format!("{}: output", args.output.display()))?;
    devices::imagefile::save_gray_png(&args.output, &out).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}
