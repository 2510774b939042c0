//! `microinject focus`: focus scores of image files or of a z-stack, whole
//! frame or a region, for one metric or the paper's three.
//!
//! One line per image (JSON with `--json`); a file that cannot be scored is
//! reported on stderr with its reason, the others are still scored, and the
//! exit status is then non-zero. `elapsed_us` times the metric alone on the
//! decoded frame: the median of `--repeat N` runs. `--stack DIR` scores the
//! planes of `DIR/stack.csv` in z order; `--svg OUT` plots each metric's
//! curve divided by its maximum (the paper's Figure 4 with `--metric all`).

mod plot;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use vision::{FocusMetric, ImageView, Rect};

/// Arguments of `microinject focus`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Image files (PNG, JPEG or TIFF; colour is converted to grey).
    pub images: Vec<PathBuf>,
    /// A z-stack directory with `stack.csv` (`file,z_um`) instead of image files.
    #[arg(long, value_name = "DIR", conflicts_with = "images")]
    pub stack: Option<PathBuf>,
    /// Focus metric: brenner, tenengrad, normvar, laplacian, or all (the paper's first three).
    #[arg(long, default_value = "brenner", value_parser = parse_metrics)]
    pub metric: Metrics,
    /// Score only this region: left, top, width, height in pixels.
    #[arg(long, value_name = "X,Y,W,H", value_parser = parse_roi)]
    pub roi: Option<Rect>,
    /// One JSON object per image: {"file", "metric", "score", "elapsed_us"} ("z_um" with
    /// --stack; with --metric all, "scores": {metric: {"score", "elapsed_us"}}).
    #[arg(long)]
    pub json: bool,
    /// Run each metric N times on the decoded frame; elapsed_us is the median.
    #[arg(long, default_value_t = 1, value_parser = timing::parse_repeat)]
    pub repeat: usize,
    /// Write the curves, each divided by its maximum, as an SVG chart.
    #[arg(long, value_name = "OUT.svg")]
    pub svg: Option<PathBuf>,
}

/// The metrics to compute.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics(Vec<FocusMetric>);

fn parse_metrics(s: &str) -> Result<Metrics, String> {
    if s.trim().eq_ignore_ascii_case("all") {
        return Ok(Metrics(FocusMetric::PAPER.to_vec()));
    }
    FocusMetric::parse(s)
        .map(|m| Metrics(vec![m]))
        .ok_or_else(|| format!("unknown metric '{s}' (brenner, tenengrad, normvar, laplacian or all)"))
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

/// Timing of a kernel on a decoded frame, shared by `focus`, `threshold` and `tip`.
pub(crate) mod timing {
    /// Most repetitions accepted.
    const MAX_REPEAT: usize = 100_000;

    /// Parses `--repeat N`: 1 to 100000.
    pub fn parse_repeat(s: &str) -> Result<usize, String> {
        match s.trim().parse::<usize>() {
            Ok(n) if (1..=MAX_REPEAT).contains(&n) => Ok(n),
            _ => Err(format!(
                "'{s}': the repeat count is a whole number from 1 to {MAX_REPEAT}"
            )),
        }
    }

    /// The median of `times` (sorted in place); 0 for none.
    pub fn median(times: &mut [f64]) -> f64 {
        if times.is_empty() {
            return 0.0;
        }
        times.sort_by(f64::total_cmp);
        let n = times.len();
        if n % 2 == 1 {
            times[n / 2]
        } else {
            0.5 * (times[n / 2 - 1] + times[n / 2])
        }
    }

    /// Rounded to a tenth, for printing.
    pub fn round1(v: f64) -> f64 {
        (v * 10.0).round() / 10.0
    }
}

/// One metric of one image.
struct Scored {
    metric: FocusMetric,
    /// The exact value, as JSON (an integer for Brenner and Tenengrad).
    score: serde_json::Value,
    elapsed_us: f64,
}

fn score_view(view: &ImageView, metric: FocusMetric, repeat: usize) -> Scored {
    let mut times = Vec::with_capacity(repeat);
    let mut score = serde_json::Value::Null;
    for _ in 0..repeat {
        let t0 = Instant::now();
        score = match metric {
            FocusMetric::Brenner => serde_json::Value::from(vision::brenner(view)),
            FocusMetric::Tenengrad => serde_json::Value::from(vision::tenengrad(view)),
            other => serde_json::Value::from(vision::focus_score(view, other)),
        };
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    Scored {
        metric,
        score,
        elapsed_us: timing::median(&mut times),
    }
}

fn score_file(path: &Path, args: &Args) -> anyhow::Result<Vec<Scored>> {
    let frame = devices::imagefile::load_gray(path)?;
    let view = frame.view()?;
    let view = match args.roi {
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
    Ok(args
        .metric
        .0
        .iter()
        .map(|&m| score_view(&view, m, args.repeat))
        .collect())
}

/// The line printed for one image.
fn line(file: &str, z: Option<f64>, scored: &[Scored], json: bool) -> String {
    if json {
        let mut obj = serde_json::json!({ "file": file });
        if let Some(z) = z {
            obj["z_um"] = serde_json::json!(z);
        }
        match scored {
            [one] => {
                obj["metric"] = one.metric.name().into();
                obj["score"] = one.score.clone();
                obj["elapsed_us"] = timing::round1(one.elapsed_us).into();
            }
            many => {
                obj["metric"] = "all".into();
                let scores: serde_json::Map<String, serde_json::Value> = many
                    .iter()
                    .map(|s| {
                        let v =
                            serde_json::json!({"score": s.score, "elapsed_us": timing::round1(s.elapsed_us)});
                        (s.metric.name().to_string(), v)
                    })
                    .collect();
                obj["scores"] = scores.into();
            }
        }
        obj.to_string()
    } else {
        let z = z.map(|z| format!("\tz {z} um")).unwrap_or_default();
        scored
            .iter()
            .map(|s| {
                format!(
                    "{file}{z}\t{}\t{}\t{:.1} us",
                    s.metric.name(),
                    s.score,
                    s.elapsed_us
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // (file, z) in order: the stack's planes by z, or the files given.
    let inputs: Vec<(PathBuf, Option<f64>)> = match &args.stack {
        Some(dir) => devices::zstack::open(dir)
            .context("cannot open the z-stack")?
            .planes()
            .iter()
            .map(|p| (p.path.clone(), Some(p.z_um)))
            .collect(),
        None if args.images.is_empty() => anyhow::bail!("focus: give image files or --stack DIR"),
        None => args.images.iter().map(|p| (p.clone(), None)).collect(),
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut failed = 0usize;
    let mut curves: Vec<Vec<(f64, f64)>> = vec![Vec::new(); args.metric.0.len()];
    for (k, (path, z)) in inputs.iter().enumerate() {
        match score_file(path, &args) {
            Ok(scored) => {
                writeln!(
                    out,
                    "{}",
                    line(&path.display().to_string(), *z, &scored, args.json)
                )?;
                for (curve, s) in curves.iter_mut().zip(&scored) {
                    curve.push((z.unwrap_or(k as f64), s.score.as_f64().unwrap_or(0.0)));
                }
            }
            Err(e) => {
                failed += 1;
                out.flush()?;
                eprintln!("microinject focus: {}", super::tip::with_file(path, &e));
            }
        }
    }
    if let Some(svg) = &args.svg {
        write_svg(svg, &args, &curves, args.stack.is_some())?;
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The curves, each divided by its maximum, as an SVG chart at `path`.
fn write_svg(path: &Path, args: &Args, curves: &[Vec<(f64, f64)>], by_z: bool) -> anyhow::Result<()> {
    let series: Vec<plot::Series> = args
        .metric
        .0
        .iter()
        .zip(curves)
        .map(|(m, c)| {
            let top = c.iter().map(|p| p.1).fold(0.0f64, f64::max);
            let points = c
                .iter()
                .map(|&(x, y)| (x, if top > 0.0 { y / top } else { 0.0 }))
                .collect();
            plot::Series {
                name: m.name().to_string(),
                points,
            }
        })
        .collect();
    let x_label = if by_z { "z (um)" } else { "image" };
    let svg = plot::line_chart(
        "Focus measures, each divided by its maximum",
        x_label,
        "normalised focus measure",
        &series,
    );
    std::fs::write(path, svg).with_context(|| format!("{}: cannot write the chart", path.display()))
}
