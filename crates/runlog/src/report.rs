//! The run's results for people: the paper's Table 4 on stdout, and in
//! `--out` the table as CSV and JSON, one annotated PNG per embryo and the
//! focus curves as SVG.

use std::fmt::Write as _;
use std::path::Path;

use control::{EmbryoReport, JobReport};

use vision::{ImageView, TipMatch};

use crate::annotate::{Canvas, GREEN, RED, YELLOW};
use crate::RunLogError;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

fn pair(v: Option<(f64, f64)>) -> String {
    v.map_or_else(|| "-".into(), |(x, y)| format!("({x:.0}, {y:.0})"))
}

/// The table, one row per embryo, aligned for a terminal.
pub fn table(report: &JobReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>3} {:>5} {:>5} {:>7} {:>7} {:>9} {:>8} {:>6} {:>12} {:>12} {:>12} {:>8} {:>8}  outcome",
        "#",
        "field",
        "focus",
        "major",
        "minor",
        "(b,p1)",
        "det ms",
        "aim",
        "target px",
        // Where the servo started (the paper's "Injection Tip Location").
        "tip start px",
        // The last tip actually seen.
        "tip px",
        "injected",
        // The rig's clock: simulated time on the simulator, wall time on a real rig.
        "time s"
    );
    for r in &report.rows {
        let bp = match (r.block, r.param1) {
            (Some(b), Some(p)) => format!("({b},{p})"),
            _ => "-".into(),
        };
        let _ = writeln!(
            s,
            "{:>3} {:>5} {:>5} {:>7} {:>7} {:>9} {:>8} {:>6} {:>12} {:>12} {:>12} {:>8} {:>8.2}  {}",
            r.index,
            r.field,
            if r.autofocus_ok { "yes" } else { "no" },
            opt(r.axes_px.map(|a| a.0), 1),
            opt(r.axes_px.map(|a| a.1), 1),
            bp,
            opt(r.detect_ms, 1),
            r.target.name(),
            pair(r.target_px),
            pair(r.tip_start_px),
            pair(r.tip_px),
            match (r.injected, r.fired) {
                (true, _) => "yes",
                // Fired with the tip unseen at the target: not counted.
                (false, true) => "unseen",
                (false, false) => "no",
            },
            r.elapsed_s,
            match r.outcome.reason() {
                ref why if why.is_empty() => r.outcome.word().to_string(),
                why => format!("{}: {why}", r.outcome.word()),
            }
        );
    }
    if let Some(line) = report.nothing_found_line() {
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(
        s,
        "{} of {} injected in {:.1} s on the rig clock{}",
        report.injected(),
        report.rows.len(),
        report.elapsed_ns as f64 * 1e-9,
        report
            .stop_reason
            .as_ref()
            .map(|r| format!("; stopped safely: {r}"))
            .unwrap_or_default()
    );
    s
}

/// One results row as JSON (the `--out` table and the console's report).
pub fn row_json(r: &EmbryoReport) -> serde_json::Value {
    serde_json::json!({
        "embryo": r.index,
        "field": r.field,
        "autofocus": r.autofocus_ok,
        "focus_z_um": r.focus_z_um,
        "autofocus_frames": r.autofocus_frames,
        "major_px": r.axes_px.map(|a| a.0),
        "minor_px": r.axes_px.map(|a| a.1),
        "block": r.block,
        "param1": r.param1,
        "detect_ms": r.detect_ms,
        "target": r.target.name(),
        "target_px": r.target_px.map(|p| [p.0, p.1]),
        "tip_start_px": r.tip_start_px.map(|p| [p.0, p.1]),
        "tip_px": r.tip_px.map(|p| [p.0, p.1]),
        "tip_seen": r.tip_seen,
        "fired": r.fired,
        "injected": r.injected,
        "elapsed_s": r.elapsed_s,
        "outcome": r.outcome.word(),
        "reason": r.outcome.reason(),
    })
}

/// The whole report as JSON.
pub fn json(report: &JobReport) -> serde_json::Value {
    serde_json::json!({
        "rows": report.rows.iter().map(row_json).collect::<Vec<_>>(),
        "injected": report.injected(),
        "searched": report.searched.iter().map(|f| serde_json::json!({
            "field": f.field,
            "stage_um": f.stage_um,
            "focus_z_um": f.focus.as_ref().ok(),
            "no_focus": f.focus.as_ref().err(),
            "focus_by": f.focus_source.as_ref().map(|s| s.word()),
            "focus_predicted_um": f.focus_source.as_ref().and_then(|s| s.predicted_um()),
            "embryos": f.embryos,
        })).collect::<Vec<_>>(),
        "no_embryos_found": report.nothing_found(),
        "safe_stopped": report.safe_stopped,
        "stop_reason": report.stop_reason,
        "elapsed_s": report.elapsed_ns as f64 * 1e-9,
    })
}

fn csv_field(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => String::new(),
        serde_json::Value::String(s) => format!("\"{}\"", s.replace('"', "\"\"")),
        serde_json::Value::Array(a) => {
            let parts: Vec<String> = a.iter().map(|x| x.to_string()).collect();
            format!("\"{}\"", parts.join(" "))
        }
        other => other.to_string(),
    }
}

/// The table as CSV, with a header line.
pub fn csv(report: &JobReport) -> String {
    const COLS: [&str; 20] = [
        "embryo",
        "field",
        "autofocus",
        "focus_z_um",
        "autofocus_frames",
        "major_px",
        "minor_px",
        "block",
        "param1",
        "detect_ms",
        "target",
        "target_px",
        "tip_start_px",
        "tip_px",
        "tip_seen",
        "fired",
        "injected",
        "elapsed_s",
        "outcome",
        "reason",
    ];
    let mut s = COLS.join(",");
    s.push('\n');
    for r in &report.rows {
        let j = row_json(r);
        let line: Vec<String> = COLS.iter().map(|c| csv_field(&j[*c])).collect();
        s.push_str(&line.join(","));
        s.push('\n');
    }
    s
}

/// The focus curves (score normalised per field) as an SVG plot.
pub fn focus_svg(curves: &[Vec<(f64, f64)>]) -> String {
    let (w, h, m) = (640.0, 400.0, 50.0);
    let pts: Vec<&(f64, f64)> = curves.iter().flatten().collect();
    let zmin = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let zmax = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let zspan = if zmax > zmin { zmax - zmin } else { 1.0 };
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"24\" font-family=\"sans-serif\" font-size=\"16\" text-anchor=\"middle\">Autofocus: Brenner score against focus z</text>\n\
         <line x1=\"{m}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"black\"/>\n\
         <line x1=\"{m}\" y1=\"{m}\" x2=\"{m}\" y2=\"{}\" stroke=\"black\"/>\n\
         <text x=\"{}\" y=\"{}\" font-family=\"sans-serif\" font-size=\"12\" text-anchor=\"middle\">z (um): {zmin:.0} to {zmax:.0}</text>\n\
         <text x=\"14\" y=\"{}\" font-family=\"sans-serif\" font-size=\"12\" transform=\"rotate(-90 14 {})\" text-anchor=\"middle\">score (normalised per field)</text>\n",
        w / 2.0,
        h - m,
        w - m,
        h - m,
        h - m,
        w / 2.0,
        h - 15.0,
        h / 2.0,
        h / 2.0
    );
    const COLOURS: [&str; 6] = ["#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b"];
    for (i, c) in curves.iter().enumerate() {
        let smax = c.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let smin = c.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let sspan = if smax > smin { smax - smin } else { 1.0 };
        let mut sorted = c.clone();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let xy: Vec<String> = sorted
            .iter()
            .map(|&(z, sc)| {
                let x = m + (z - zmin) / zspan * (w - 2.0 * m);
                let y = h - m - (sc - smin) / sspan * (h - 2.0 * m);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let col = COLOURS[i % COLOURS.len()];
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{col}\" stroke-width=\"2\" points=\"{}\"/>",
            xy.join(" ")
        );
        for p in &xy {
            let (x, y) = p.split_once(',').unwrap_or(("0", "0"));
            let _ = writeln!(s, "<circle cx=\"{x}\" cy=\"{y}\" r=\"3\" fill=\"{col}\"/>");
        }
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" font-family=\"sans-serif\" font-size=\"12\" fill=\"{col}\">field {i}</text>",
            w - m - 60.0,
            m + 16.0 * i as f64
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Writes the table (CSV, JSON) and the focus SVG into `dir` (the sink
/// wrote each embryo's PNG as its row came).
///
/// # Errors
/// When the directory or a file cannot be written (named in the message).
pub fn write_out(dir: &Path, report: &JobReport, curves: &[Vec<(f64, f64)>]) -> Result<(), RunLogError> {
    std::fs::create_dir_all(dir).map_err(|e| RunLogError::io("cannot create", dir, e))?;
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| RunLogError::io("cannot write", &p, e))
    };
    write("table.csv", csv(report))?;
    let mut j = serde_json::to_string_pretty(&json(report)).map_err(|e| RunLogError::Json {
        what: "the results table",
        reason: e.to_string(),
    })?;
    j.push('\n');
    write("table.json", j)?;
    write("focus.svg", focus_svg(curves))?;
    Ok(())
}

/// Writes `dir/embryoNN.png`: `frame` with row `r`'s embryo, target and
/// the tip match `tip` (template `tw` px) drawn on it.
///
/// # Errors
/// When the file cannot be written (named in the message).
pub fn embryo_png(
    dir: &Path,
    r: &EmbryoReport,
    frame: &ImageView<'_>,
    tip: Option<&TipMatch>,
    tw: (f64, f64),
) -> Result<(), RunLogError> {
    let mut c = Canvas::from_gray(frame);
    if let (Some(t), Some(axes), Some(angle)) = (r.target_px, r.axes_px, r.angle_deg) {
        c.ellipse(t.0, t.1, axes.0, axes.1, angle, 3.0, GREEN);
        c.dot(t.0, t.1, 6.0, RED);
        c.cross(t.0, t.1, 14.0, 2.0, YELLOW);
    }
    if let Some(m) = tip {
        c.rect(m.top_left.0, m.top_left.1, tw.0, tw.1, 2.0, RED);
        c.dot(m.tip.0, m.tip.1, 4.0, GREEN);
    }
    let p = dir.join(format!("embryo{:02}.png", r.index));
    devices::imagefile::save_rgb_png(&p, &c.rgb, c.width, c.height).map_err(|e| RunLogError::Picture {
        path: p.clone(),
        reason: e.to_string(),
    })
}
