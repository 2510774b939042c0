//! `microinject focus`: focus scores of image files, whole frame or a region.
//!
//! One line per image (JSON with `--json`); a file that cannot be scored is
//! reported on stderr with its reason, the others are still scored, and the
//! exit status is then non-zero.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use vision::{FocusMetric, Rect};

/// Arguments of `microinject focus`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Image files (PNG, JPEG or TIFF; colour is converted to grey).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Focus metric: brenner, tenengrad, normvar or laplacian.
    #[arg(long, default_value = "brenner", value_parser = parse_metric)]
    pub metric: FocusMetric,
    /// Score only this region: left, top, width, height in pixels.
    #[arg(long, value_name = "X,Y,W,H", value_parser = parse_roi)]
    pub roi: Option<Rect>,
    /// One JSON object per image: {"file", "metric", "score", "elapsed_us"}.
    #[arg(long)]
    pub json: bool,
}

fn parse_metric(s: &str) -> Result<FocusMetric, String> {
    FocusMetric::parse(s)
        .ok_or_else(|| format!("unknown metric '{s}' (brenner, tenengrad, normvar or laplacian)"))
}

/// Parses `X,Y,W,H` (non-negative integers, W and H at least 1).
pub fn parse_roi(s: &str) -> Result<Rect, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, w, h] = parts.as_slice() else {
        return Err(format!("'{s}' is not X,Y,W,H (four integers)"));
    };
    let num = |v: &str, what: &str| {
        v.parse::<usize>()
            .map_err(|_| format!("{what} '{v}' in '{s}' is not a non-negative integer"))
    };
    let rect = Rect::new(num(x, "X")?, num(y, "Y")?, num(w, "W")?, num(h, "H")?);
    if rect.width == 0 || rect.height == 0 {
        return Err(format!("region '{s}' is empty"));
    }
    Ok(rect)
}

/// One scored image.
struct Scored {
    /// The exact metric value, as JSON (an integer for Brenner and Tenengrad).
    score: serde_json::Value,
    elapsed_us: f64,
}

fn score_file(path: &Path, metric: FocusMetric, roi: Option<Rect>) -> anyhow::Result<Scored> {
    let frame = devices::imagefile::load_gray(path)?;
    let view = frame.view()?;
    let view = match roi {
        Some(r) => view.sub_rect(r).map_err(|_| {
            anyhow::anyhow!(
                "{}: region {},{},{},{} does not fit the {}x{} image",
                path.display(),
                r.x,
                r.y,
                r.width,
                r.height,
                view.width(),
                view.height()
            )
        })?,
        None => view,
    };
    let t0 = Instant::now();
    let score = match metric {
        FocusMetric::Brenner => serde_json::Value::from(vision::brenner(&view)),
        FocusMetric::Tenengrad => serde_json::Value::from(vision::tenengrad(&view)),
        other => serde_json::Value::from(vision::focus_score(&view, other)),
    };
    let elapsed_us = t0.elapsed().as_secs_f64() * 1e6;
    Ok(Scored { score, elapsed_us })
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut failed = 0usize;
    for path in &args.images {
        match score_file(path, args.metric, args.roi) {
            Ok(s) => {
                let file = path.display().to_string();
                if args.json {
                    let line = serde_json::json!({
                        "file": file,
                        "metric": args.metric.name(),
                        "score": s.score,
                        "elapsed_us": (s.elapsed_us * 10.0).round() / 10.0,
                    });
                    writeln!(out, "{line}")?;
                } else {
                    writeln!(
                        out,
                        "{file}\t{}\t{}\t{:.1} us",
                        args.metric.name(),
                        s.score,
                        s.elapsed_us
                    )?;
                }
            }
            Err(e) => {
                failed += 1;
                out.flush()?;
                eprintln!("microinject focus: {}", super::tip::with_file(path, &e));
            }
        }
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
