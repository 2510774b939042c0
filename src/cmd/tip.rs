//! `microinject tip`: the pipette tip in image files by template matching.
//!
//! The tip is the global maximum of the zero-mean NCC over the whole frame
//! ([`vision::TipFinder::find`], OpenCV's `TM_CCOEFF_NORMED` argmax) plus
//! the tip's offset inside the template. `score` is the NCC at the peak
//! (see `vision::tip`); below `--min-score` the tip is reported as `null`.
//! When another place at least a template away scores within the finder's
//! margin of the best, the tip is `null` too, `"ambiguous"` is true and
//! `"rival"` says where the other candidate is: two places look like the
//! tip, and picking one would be a guess.
//! A file that cannot be searched is reported on stderr with its reason, the
//! others are still searched, and the exit status is then non-zero.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use vision::{TipFinder, TipMatch, TipTemplate};

use runlog::annotate::{Canvas, GREEN, RED};

/// Arguments of `microinject tip`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Image files (PNG, JPEG or TIFF; colour is converted to grey).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// The pipette template image.
    #[arg(long, value_name = "T.png")]
    pub template: PathBuf,
    /// Where the tip is inside the template: column L, row H (pixels).
    #[arg(long, value_name = "L,H", value_parser = parse_offset)]
    pub tip_offset: (usize, usize),
    /// One JSON object per image: {"file", "tip", "score", "elapsed_ms", "ambiguous", "rival",
    /// "peak"}.
    #[arg(long)]
    pub json: bool,
    /// Search each image N times; elapsed_ms is the median (the search alone, no decoding).
    #[arg(long, default_value_t = 1, value_parser = super::focus::timing::parse_repeat)]
    pub repeat: usize,
    /// Lowest zero-mean NCC score (-1..1) accepted as the tip (a template cut from the same
    /// optics scores 0.9 or more on a clear tip; a different or reversed needle about 0.7).
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true)]
    pub min_score: f64,
    /// Write `<DIR>/<image stem>.png` with the template rectangle (red) and the tip (green).
    #[arg(long, value_name = "DIR")]
    pub annotate: Option<PathBuf>,
}

/// Parses `L,H` (two non-negative integers).
fn parse_offset(s: &str) -> Result<(usize, usize), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [l, h] = parts.as_slice() else {
        return Err(format!("'{s}' is not L,H (two integers)"));
    };
    let num = |v: &str| {
        v.parse::<usize>()
            .map_err(|_| format!("'{v}' in '{s}' is not a non-negative integer"))
    };
    Ok((num(l)?, num(h)?))
}

/// `error` as one line that names `path` (once).
pub(crate) fn with_file(path: &Path, error: &anyhow::Error) -> String {
    let text = crate::error_line::one_line(error);
    let name = path.display().to_string();
    if text.contains(&name) {
        text
    } else {
        format!("{name}: {text}")
    }
}

/// The best match in one file, and how long the search took (median of `repeat`).
fn search_file(
    finder: &mut TipFinder,
    path: &Path,
    repeat: usize,
) -> anyhow::Result<(Option<TipMatch>, f64, rig::Frame)> {
    let frame = devices::imagefile::load_gray(path)?;
    let view = frame.view()?;
    let mut times = Vec::with_capacity(repeat);
    let mut best = None;
    for _ in 0..repeat {
        let t0 = Instant::now();
        // Searched without a threshold so that the best score is reported even when it is too low.
        best = finder.find(&view, f64::NEG_INFINITY)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok((best, super::focus::timing::median(&mut times), frame))
}

fn annotate(
    dir: &Path,
    path: &Path,
    frame: &rig::Frame,
    m: Option<&TipMatch>,
    finder: &TipFinder,
) -> anyhow::Result<()> {
    let view = frame.view()?;
    let mut canvas = Canvas::from_gray(&view);
    if let Some(m) = m {
        let t = finder.template();
        canvas.rect(
            m.top_left.0,
            m.top_left.1,
            t.width() as f64,
            t.height() as f64,
            2.0,
            RED,
        );
        canvas.dot(m.tip.0, m.tip.1, 4.0, GREEN);
    }
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create directory", dir.display()))?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    let out = dir.join(format!("{stem}.png"));
    devices::imagefile::save_rgb_png(&out, &canvas.rgb, canvas.width, canvas.height)?;
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if !(-1.0..=1.0).contains(&args.min_score) {
        anyhow::bail!(
            "--min-score {}: must be between -1 and 1 (a zero-mean NCC score)",
            numfmt::Num(args.min_score)
        );
    }
    let templ = devices::imagefile::load_gray(&args.template)?;
    let tview = templ.view()?;
    let template = TipTemplate::new(&tview, args.tip_offset)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.template.display()))?;
    let mut finder = TipFinder::new(template);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut failed = 0usize;
    for path in &args.images {
        let result = search_file(&mut finder, path, args.repeat).and_then(|(best, elapsed_ms, frame)| {
            let found = best.filter(|m| m.score >= args.min_score && !m.is_ambiguous());
            if let Some(dir) = &args.annotate {
                annotate(dir, path, &frame, found.as_ref(), &finder)?;
            }
            Ok((best, found, elapsed_ms))
        });
        match result {
            Ok((best, found, elapsed_ms)) => {
                let file = path.display().to_string();
                let score = best.map_or(0.0, |m| m.score);
                let rival = best.and_then(|m| m.rival);
                if args.json {
                    let tip = found.map(|m| [round3(m.tip.0), round3(m.tip.1)]);
                    let line = serde_json::json!({
                        "file": file,
                        "tip": tip,
                        "score": (score * 1e6).round() / 1e6,
                        "elapsed_ms": round3(elapsed_ms),
                        "ambiguous": rival.is_some(),
                        "rival": rival.map(|r| serde_json::json!({
                            "tip": [round3(r.tip.0), round3(r.tip.1)],
                            "score": (r.score * 1e6).round() / 1e6,
                        })),
                        "peak": best.map(|m| [m.peak.0, m.peak.1]),
                    });
                    writeln!(out, "{line}")?;
                } else {
                    match (found, best, rival) {
                        (Some(m), _, _) => writeln!(
                            out,
                            "{file}\ttip {:.2} {:.2}\tscore {score:.4}\t{elapsed_ms:.2} ms",
                            m.tip.0, m.tip.1
                        )?,
                        (None, Some(m), Some(r)) => writeln!(
                            out,
                            "{file}\tambiguous: {:.1} {:.1} (score {score:.4}) or {:.1} {:.1} (score {:.4})\t{elapsed_ms:.2} ms",
                            m.tip.0, m.tip.1, r.tip.0, r.tip.1, r.score
                        )?,
                        _ => writeln!(out, "{file}\tno tip\tscore {score:.4}\t{elapsed_ms:.2} ms")?,
                    }
                }
            }
            Err(e) => {
                failed += 1;
                out.flush()?;
                eprintln!("microinject tip: {}", with_file(path, &e));
            }
        }
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Rounds to 3 decimals for printing.
fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}
