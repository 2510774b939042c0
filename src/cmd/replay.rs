//! `microinject replay FILE.mcap`: re-runs the vision on every logged frame
//! that has logged detections and checks they are the same; for a log of a
//! simulated run (its header names the seed), runs the same job again and
//! checks every message, commands to the MP-285 byte for byte included.
//! Exits non-zero at the first divergence and names it.

use std::io::Cursor;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use record::{replay, topics, LogReader, Message};
use vision::{DetectConfig, Detector, ImageView};

use super::run::sink::{detections_json, RunSink, DETECTIONS};
use super::run::{run_sim, SimRun};

/// JSON equality where numbers may differ in the last bits (the JSON
/// parser does not round-trip every float exactly).
fn same(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => match (x.as_f64(), y.as_f64()) {
            (Some(p), Some(q)) => (p - q).abs() <= 1e-9 * p.abs().max(q.abs()).max(1.0),
            _ => x == y,
        },
        (V::Array(x), V::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q)),
        (V::Object(x), V::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => a == b,
    }
}

/// Arguments of `microinject replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log of a run (`run --log`).
    pub file: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let log = LogReader::open(&args.file).map_err(|e| anyhow::anyhow!("{}: {e}", args.file.display()))?;
    let mut header: Option<SimRun> = None;
    let mut detector = Detector::new();
    let cfg = DetectConfig::default();
    let (mut frames, mut checked) = (0u64, 0u64);
    for step in replay::steps(&log, topics::CAMERA_IMAGE) {
        let step = step.map_err(|e| anyhow::anyhow!("{}: {e}", args.file.display()))?;
        if step.frame.is_some() {
            frames += 1;
        }
        for m in &step.messages {
            let Message::Json(j) = m else { continue };
            if j.topic == topics::EVENTS && j.value["kind"] == "run" {
                let detail = j.value["detail"].as_str().unwrap_or("");
                header = serde_json::from_str(detail)
                    .ok()
                    .and_then(|v| SimRun::from_header(&v));
            }
            if j.topic != DETECTIONS {
                continue;
            }
            let Some(f) = &step.frame else {
                println!("divergence: detections at {} ns come before any frame", j.t_ns);
                return Ok(ExitCode::from(1));
            };
            let view = ImageView::packed(&f.data, f.width as usize, f.height as usize)
                .with_context(|| format!("frame at {} ns", f.t_ns))?;
            let found = detector
                .detect(&view, &cfg)
                .with_context(|| format!("frame at {} ns", f.t_ns))?;
            let seq = j.value["frame_seq"].as_u64().unwrap_or(0);
            let now = detections_json(seq, &found);
            if !same(&now, &j.value) {
                println!(
                    "divergence: detections on the frame at {} ns: logged {}, re-run gives {}",
                    f.t_ns, j.value, now
                );
                return Ok(ExitCode::from(1));
            }
            checked += 1;
        }
    }
    eprintln!("{frames} frames, {checked} detection sets re-run: identical");
    let Some(sim) = header else {
        println!("vision matches; no simulated-run header, so commands were not re-derived");
        return Ok(ExitCode::SUCCESS);
    };
    // The same job again, logged in memory, compared message by message.
    let rec =
        record::Recorder::new(Cursor::new(Vec::new())).map_err(|e| anyhow::anyhow!("in-memory log: {e}"))?;
    let mut sink = RunSink::new(Some(rec), super::run::template::size_px(), false);
    run_sim(sim, &mut sink, false)?;
    let bytes = sink.finish()?.map(Cursor::into_inner).unwrap_or_default();
    let again = LogReader::from_bytes("re-run", bytes).map_err(|e| anyhow::anyhow!("re-run log: {e}"))?;
    match replay::first_divergence(&log, &again).map_err(|e| anyhow::anyhow!("comparing logs: {e}"))? {
        Some(d) => {
            println!("divergence: {d}");
            Ok(ExitCode::from(1))
        }
        None => {
            println!(
                "replay matches: {} messages, seed {} with {} embryos re-run identically",
                log.summary().message_count,
                sim.seed,
                sim.embryos
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
