//! `microinject detect`: embryos in image files, as a table or JSON lines,
//! optionally with the paper's annotated picture (green membrane ellipse,
//! red centre; yellow yolk, cyan cell cap) for each file.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use vision::{DetectConfig, DetectMethod, Detector, Ellipse, Embryo, ImageView, PaperRun};

use runlog::annotate::{Canvas, CYAN, GREEN, RED, YELLOW};

/// Arguments of `microinject detect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Image files (PNG, JPEG, TIFF; colour and 16-bit are converted to 8-bit grey).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// One JSON object per image on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Object-space pixel size in micrometres per pixel.
    #[arg(long, default_value_t = 2.0)]
    pub um_per_px: f64,
    /// Expected embryo diameter range in micrometres, as MIN,MAX.
    #[arg(long, default_value = "1000,1400", value_name = "MIN,MAX")]
    pub diameter_um: String,
    /// Write DIR/<stem>.png with the detections drawn on each image.
    #[arg(long, value_name = "DIR")]
    pub annotate: Option<PathBuf>,
    /// fast (the default: downscaled loop, touching embryos apart) or paper (the paper's
    /// Figure 8 at full resolution: the first pair, block upward, with a fit in range).
    #[arg(long, default_value = "fast", value_parser = parse_method)]
    pub method: DetectMethod,
}

fn parse_method(s: &str) -> Result<DetectMethod, String> {
    DetectMethod::parse(s).ok_or_else(|| format!("unknown method '{s}' (fast or paper)"))
}

/// Parses `MIN,MAX` into two numbers with `0 < MIN <= MAX`.
fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("'{s}': expected MIN,MAX"))?;
    let lo: f64 = a.trim().parse().map_err(|_| format!("'{a}' is not a number"))?;
    let hi: f64 = b.trim().parse().map_err(|_| format!("'{b}' is not a number"))?;
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
        return Err(format!("'{s}': need 0 < MIN <= MAX"));
    }
    Ok((lo, hi))
}

/// Runs the subcommand: every file is tried; a bad one is reported and skipped.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // Parsed here rather than by clap so that a bad value is one line on stderr.
    let diameter_um =
        parse_range(&args.diameter_um).map_err(|e| anyhow::anyhow!("detect: --diameter-um {e}"))?;
    // The microscope's range of pixel sizes: 1e-300 would make every embryo a trillion pixels wide.
    let optics = control::Optics {
        um_per_px: args.um_per_px,
        ..control::Optics::default()
    };
    if let Err(control::ControlError::InvalidConfig { what }) = optics.validate() {
        let rule = what.strip_prefix("optics.um_per_px ").unwrap_or(&what);
        anyhow::bail!("detect: --um-per-px {rule}");
    }
    let cfg = DetectConfig {
        um_per_px: args.um_per_px,
        diameter_um,
        method: args.method,
        ..DetectConfig::default()
    };
    cfg.validate().context("detect: bad options")?;
    if let Some(dir) = &args.annotate {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create directory", dir.display()))?;
    }
    let mut detector = Detector::new();
    let mut failed = false;
    let stdout = std::io::stdout();
    for path in &args.images {
        match detect_one(&mut detector, path, &cfg, &args) {
            Ok(line) => {
                let mut out = stdout.lock();
                out.write_all(line.as_bytes())?;
                out.flush()?;
            }
            Err(e) => {
                failed = true;
                eprintln!("microinject: detect: {}", crate::error_line::one_line(&e));
            }
        }
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Detects in one file and renders its output (a JSON line or a table).
fn detect_one(
    detector: &mut Detector,
    path: &Path,
    cfg: &DetectConfig,
    args: &Args,
) -> anyhow::Result<String> {
    // The file error already names the file and the reason; no chain to repeat.
    let frame = devices::imagefile::load_gray(path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let view = frame
        .view()
        .with_context(|| format!("{}: bad frame", path.display()))?;
    let start = Instant::now();
    let embryos = detector
        .detect(&view, cfg)
        .with_context(|| format!("{}", path.display()))?;
    let elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
    if let Some(dir) = &args.annotate {
        annotate(dir, path, &view, &embryos)?;
    }
    let run = detector.last_paper_run();
    Ok(if args.json {
        json_line(path, &view, &embryos, elapsed_ms, run)
    } else {
        table(path, &view, &embryos, elapsed_ms, run)
    })
}

/// A number rounded to 3 decimals, as JSON.
fn num(v: f64) -> String {
    serde_json::to_string(&((v * 1000.0).round() / 1000.0)).unwrap_or_else(|_| "null".into())
}

/// `{"center": [x, y], "axes": [a, b], "angle_deg": t}` of an inner region, or `null`.
fn region(e: Option<Ellipse>) -> String {
    match e {
        Some(e) => format!(
            "{{\"center\": [{}, {}], \"axes\": [{}, {}], \"angle_deg\": {}}}",
            num(e.center.0),
            num(e.center.1),
            num(e.axes.0),
            num(e.axes.1),
            num(e.angle_deg)
        ),
        None => "null".into(),
    }
}

/// The line `{"file": ..., "width": W, "height": H, "embryos": [...], "elapsed_ms": t}`, with
/// `"method": "paper", "iterations": n` after a run of the paper's loop.
fn json_line(
    path: &Path,
    view: &ImageView,
    embryos: &[Embryo],
    elapsed_ms: f64,
    run: Option<PaperRun>,
) -> String {
    let file = serde_json::to_string(&path.display().to_string()).unwrap_or_else(|_| "\"?\"".into());
    let items: Vec<String> = embryos
        .iter()
        .map(|e| {
            format!(
                "{{\"center\": [{}, {}], \"axes\": [{}, {}], \"angle_deg\": {}, \"block\": {}, \"param1\": {}, \"confidence\": {}, \"dead\": {}, \"reproduces\": {}, \"yolk\": {}, \"cell\": {}}}",
                num(e.center.0),
                num(e.center.1),
                num(e.axes.0),
                num(e.axes.1),
                num(e.angle_deg),
                e.block,
                num(e.param1),
                num(e.confidence),
                e.dead,
                e.reproduces,
                region(e.yolk),
                region(e.cell)
            )
        })
        .collect();
    let paper = run.map_or(String::new(), |r| {
        format!(", \"method\": \"paper\", \"iterations\": {}", r.iterations)
    });
    format!(
        "{{\"file\": {file}, \"width\": {}, \"height\": {}, \"embryos\": [{}], \"elapsed_ms\": {}{paper}}}\n",
        view.width(),
        view.height(),
        items.join(", "),
        num(elapsed_ms)
    )
}

/// A readable table, one row per embryo.
fn table(
    path: &Path,
    view: &ImageView,
    embryos: &[Embryo],
    elapsed_ms: f64,
    run: Option<PaperRun>,
) -> String {
    let paper = run.map_or(String::new(), |r| {
        format!(" (paper's loop: {} pairs tried)", r.iterations)
    });
    let mut s = format!(
        "{} ({}x{}): {} embryo{} in {:.1} ms{paper}\n",
        path.display(),
        view.width(),
        view.height(),
        embryos.len(),
        if embryos.len() == 1 { "" } else { "s" },
        elapsed_ms
    );
    if !embryos.is_empty() {
        s.push_str("   #  centre x  centre y    major    minor  angle  block  param1  conf  dead\n");
    }
    for (i, e) in embryos.iter().enumerate() {
        s.push_str(&format!(
            "  {:>2}  {:>8.1}  {:>8.1}  {:>7.1}  {:>7.1}  {:>5.1}  {:>5}  {:>6.1}  {:.2}  {}\n",
            i + 1,
            e.center.0,
            e.center.1,
            e.axes.0,
            e.axes.1,
            e.angle_deg,
            e.block,
            e.param1,
            e.confidence,
            if e.dead { "yes" } else { "no" }
        ));
    }
    s
}

/// Writes DIR/<stem>.png: the grey frame with a green ellipse and a red centre per embryo.
fn annotate(dir: &Path, path: &Path, view: &ImageView, embryos: &[Embryo]) -> anyhow::Result<()> {
    let mut canvas = Canvas::from_gray(view);
    let thick = (view.width().max(view.height()) as f64 / 400.0).clamp(1.0, 4.0);
    for e in embryos {
        canvas.ellipse(
            e.center.0,
            e.center.1,
            e.axes.0,
            e.axes.1,
            e.angle_deg,
            thick,
            GREEN,
        );
        canvas.dot(e.center.0, e.center.1, 2.0 * thick, RED);
        for (inner, colour) in [(e.yolk, YELLOW), (e.cell, CYAN)] {
            if let Some(r) = inner {
                canvas.ellipse(
                    r.center.0,
                    r.center.1,
                    r.axes.0,
                    r.axes.1,
                    r.angle_deg,
                    thick,
                    colour,
                );
                canvas.dot(r.center.0, r.center.1, 1.5 * thick, colour);
            }
        }
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    let out = dir.join(format!("{stem}.png"));
    devices::imagefile::save_rgb_png(&out, &canvas.rgb, canvas.width, canvas.height)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
