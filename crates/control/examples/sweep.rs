//! Figures over many seeds of the simulated rig: injection success (the
//! ground truth's injection site), contacts of the pipette with embryos it
//! was not working on (each a failure of its run), simulated embryos per
//! minute, and the autofocus frames and error against the true focal plane.
//!
//! `cargo run --release -p control --example sweep -- FIRST_SEED COUNT [EMBRYOS [ELEVATION_DEG [EDGE]]]`
//!
//! ELEVATION_DEG is the simulated pipette's elevation above the dish (the
//! simulator's default when absent); the job is told the same. EDGE `edge`
//! puts a partial neighbour at a border of every field, the right border
//! (the pipette's side, where the shaft passes over it) among them.

use control::{Event, FocusAxis, Job, JobConfig, Rig, Sink, State};
use sim::{Region, SimOptions, SimRig, FOCUS_RANGE_UM, UM_PER_PX};
use vision::TipFinder;

fn finder() -> Result<TipFinder, vision::VisionError> {
    Ok(TipFinder::new(sim::tip_template()?))
}

/// Counts objective focus frames per autofocus run, and rig time per state.
#[derive(Default)]
struct Count {
    in_af: bool,
    af_frames: Vec<usize>,
    /// The state under way and when it began.
    current: Option<(State, u64)>,
    /// Rig time spent in each state, ns, in the order first seen.
    by_state: Vec<(State, u64)>,
    /// Every state and when it began, to say what the job was doing at a contact.
    timeline: Vec<(u64, State)>,
}

impl Count {
    fn close(&mut self, t: u64) {
        if let Some((s, t0)) = self.current.take() {
            let d = t.saturating_sub(t0);
            match self.by_state.iter_mut().find(|(k, _)| *k == s) {
                Some((_, v)) => *v += d,
                None => self.by_state.push((s, d)),
            }
        }
    }
}

impl Sink for Count {
    fn event(&mut self, t: u64, e: &Event<'_>) {
        match *e {
            Event::State { state, .. } => {
                self.close(t);
                self.current = Some((state, t));
                self.timeline.push((t, state));
                self.in_af = state == State::Autofocus;
                if self.in_af {
                    self.af_frames.push(0);
                }
            }
            Event::FocusSample {
                axis: FocusAxis::Objective,
                ..
            } if self.in_af => {
                if let Some(n) = self.af_frames.last_mut() {
                    *n += 1;
                }
            }
            _ => {}
        }
    }
}

/// What a sweep runs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Args {
    first: u64,
    count: u64,
    embryos: usize,
    elevation_deg: f64,
    /// Partial neighbours at every field's border, the pipette's side included.
    edge: bool,
}

/// `FIRST_SEED COUNT [EMBRYOS [ELEVATION_DEG [edge]]]`, the first three whole
/// numbers; EMBRYOS 1..=MAX_EMBRYOS; ELEVATION_DEG within the simulator's range.
fn parse_args(args: &[String]) -> Result<Args, String> {
    if args.len() > 5 {
        return Err(format!(
            "{} arguments: expected FIRST_SEED COUNT [EMBRYOS [ELEVATION_DEG [edge]]]",
            args.len()
        ));
    }
    let num = |i: usize, name: &str, default: u64| -> Result<u64, String> {
        args.get(i).map_or(Ok(default), |a| {
            a.parse()
                .map_err(|_| format!("{name} '{a}' is not a whole number >= 0"))
        })
    };
    let first = num(0, "FIRST_SEED", 0)?;
    let count = num(1, "COUNT", 20)?;
    let embryos = num(2, "EMBRYOS", 4)?;
    if !(1..=control::MAX_EMBRYOS as u64).contains(&embryos) {
        return Err(format!(
            "EMBRYOS {embryos}: must be between 1 and {}",
            control::MAX_EMBRYOS
        ));
    }
    if first.checked_add(count).is_none() {
        return Err(format!("FIRST_SEED {first} + COUNT {count} overflows"));
    }
    let elevation_deg = match args.get(3) {
        None => sim::PIPETTE_ELEVATION_DEG,
        Some(a) => a
            .parse::<f64>()
            .map_err(|_| format!("ELEVATION_DEG '{a}' is not a number"))?,
    };
    let (lo, hi) = sim::PIPETTE_ELEVATION_RANGE_DEG;
    if !(lo..=hi).contains(&elevation_deg) {
        return Err(format!(
            "ELEVATION_DEG {elevation_deg}: must be between {lo} and {hi}"
        ));
    }
    let edge = match args.get(4).map(String::as_str) {
        None => false,
        Some("edge") => true,
        Some(a) => return Err(format!("'{a}': the fifth argument can only be 'edge'")),
    };
    Ok(Args {
        first,
        count,
        embryos: embryos as usize,
        elevation_deg,
        edge,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Args {
        first,
        count,
        embryos,
        elevation_deg,
        edge,
    } = parse_args(&args).map_err(|e| format!("sweep: {e}"))?;
    let (mut targets, mut yolk, mut fired, mut skipped_dead, mut failed) =
        (0usize, 0usize, 0usize, 0usize, 0usize);
    // Embryos not injected because the pipette would have touched another.
    let mut skipped_clearance = 0usize;
    let mut sim_s = 0.0;
    let mut failed_runs = 0usize;
    let (mut af_n, mut af_frames_max, mut af_frames_sum) = (0usize, 0usize, 0usize);
    let (mut af_err_sum, mut af_err_max) = (0.0f64, 0.0f64);
    let mut stops = 0;
    // Contacts of the pipette with embryos it was not working on, the runs
    // and the distinct embryos they hit, and the moves checked.
    let (mut contacts, mut contact_runs, mut contact_embryos, mut moves_checked) =
        (0usize, 0usize, 0usize, 0usize);
    let mut pierced_without_sample = 0usize;
    // Fields focused by the map's check, by the full search, by the search after a failed check.
    let mut focus_by: Vec<(&'static str, usize)> = Vec::new();
    let mut by_state: Vec<(State, u64)> = Vec::new();
    for seed in first..first + count {
        let mut opts = SimOptions {
            embryos,
            pipette_elevation_deg: elevation_deg,
            ..SimOptions::default()
        };
        if edge {
            opts.partial_neighbours = 1.0;
            opts.partial_on_pipette_side = true;
        }
        let mut sim = SimRig::new(seed, &opts)?;
        let fields = sim.fields();
        let mut cfg = JobConfig {
            um_per_px: UM_PER_PX,
            fields_um: sim.fields_um(),
            focus_range_um: FOCUS_RANGE_UM,
            ..JobConfig::default()
        };
        // The rig's settings name its own pipette.
        cfg.pipette.elevation_deg = elevation_deg;
        let mut sink = Count::default();
        let report = {
            let rig = Rig {
                camera: &mut sim.camera,
                focus: &mut sim.focus,
                manipulator: &mut sim.manipulator,
                stage: &mut sim.stage,
                injector: &mut sim.injector,
                clock: sim.clock.clone(),
            };
            Job::new(rig, cfg, finder()?, &mut sink)?.run()
        };
        sink.close(report.elapsed_ns);
        for f in &report.searched {
            if let Some(control::FocusSource::SearchAfterCheck { predicted_um, why }) = &f.focus_source {
                let truth = fields.get(f.field).map_or(f64::NAN, |t| t.focal_z_um);
                eprintln!(
                    "seed {seed}: field {}: check of z {predicted_um:.1} um failed (true focus {truth:.1} um): {why}",
                    f.field
                );
            }
            let word = f.focus_source.as_ref().map_or("not focused", |s| s.word());
            match focus_by.iter_mut().find(|(k, _)| *k == word) {
                Some((_, n)) => *n += 1,
                None => focus_by.push((word, 1)),
            }
        }
        for (s, d) in &sink.by_state {
            match by_state.iter_mut().find(|(k, _)| k == s) {
                Some((_, v)) => *v += d,
                None => by_state.push((*s, *d)),
            }
        }
        let truth = sim.truth();
        contacts += truth.contacts.len();
        contact_runs += usize::from(!truth.contacts.is_empty());
        let mut touched: Vec<usize> = truth.contacts.iter().map(|c| c.embryo).collect();
        touched.sort_unstable();
        touched.dedup();
        contact_embryos += touched.len();
        moves_checked += truth.moves_checked;
        pierced_without_sample += truth.pierced_without_sample;
        for c in &truth.contacts {
            let state = sink
                .timeline
                .iter()
                .rev()
                .find(|(t, _)| *t <= c.t_ns)
                .map_or("start", |(_, s)| s.name());
            eprintln!(
                "seed {seed}: contact in {state}: embryo {} by the {:?} during a {:?} move at t {:.3} s, tip at ({:.0}, {:.0}) um, {:.0} um above its centre at ({:.0}, {:.0}) um",
                c.embryo,
                c.part,
                c.mover,
                c.t_ns as f64 * 1e-9,
                c.tip_dish_um[0],
                c.tip_dish_um[1],
                c.height_um,
                c.embryo_dish_um[0],
                c.embryo_dish_um[1]
            );
        }
        targets += embryos;
        yolk += truth.injections.iter().filter(|i| i.site == Region::Yolk).count();
        fired += truth.injections.len();
        skipped_dead += report
            .rows
            .iter()
            .filter(|r| r.outcome.reason().contains("dead"))
            .count();
        skipped_clearance += report
            .rows
            .iter()
            .filter(|r| r.outcome.word() == "skipped" && r.outcome.reason().contains("would touch"))
            .count();
        failed += report.rows.iter().filter(|r| r.outcome.is_failure()).count();
        stops += usize::from(report.safe_stopped);
        failed_runs += usize::from(
            !truth.contacts.is_empty() || truth.pierced_without_sample > 0 || report.safe_stopped,
        );
        sim_s += report.elapsed_ns as f64 * 1e-9;
        for (k, curve_frames) in sink.af_frames.iter().enumerate() {
            af_n += 1;
            af_frames_sum += curve_frames;
            af_frames_max = af_frames_max.max(*curve_frames);
            let z = report
                .rows
                .iter()
                .find(|r| r.field == k)
                .and_then(|r| r.focus_z_um);
            if let (Some(z), Some(f)) = (z, fields.get(k)) {
                let e = (z - f.focal_z_um).abs();
                af_err_sum += e;
                af_err_max = af_err_max.max(e);
            }
        }
        if report.stop_reason.is_some() || truth.injections.iter().any(|i| i.site != Region::Yolk) {
            eprintln!(
                "seed {seed}: {:?} {:?}",
                report.stop_reason,
                truth.injections.iter().map(|i| i.site).collect::<Vec<_>>()
            );
        }
        for r in report
            .rows
            .iter()
            .filter(|r| r.outcome.is_failure() || r.outcome.word() == "skipped")
        {
            eprintln!(
                "seed {seed}: embryo {}: {} {}",
                r.index,
                r.outcome.word(),
                r.outcome.reason()
            );
        }
    }
    println!(
        "seeds {first}..{} with {embryos} embryos each, pipette at {elevation_deg} degrees: {targets} targets",
        first + count
    );
    println!(
        "injections fired {fired}, into the yolk {yolk} ({:.1} % of targets, {:.1} % of shots)",
        100.0 * yolk as f64 / targets.max(1) as f64,
        100.0 * yolk as f64 / fired.max(1) as f64
    );
    println!(
        "skipped as dead by the detector {skipped_dead}, skipped for clearance {skipped_clearance}, failed {failed}, safe stops {stops}"
    );
    println!(
        "contacts with embryos not being worked on {contacts} (failures: {contact_runs} runs, {contact_embryos} embryos touched), pierced without a sample {pierced_without_sample}, over {moves_checked} moves checked"
    );
    println!(
        "failed runs (a contact, a pierced embryo without a sample, or a safe stop) {}",
        failed_runs
    );
    println!(
        "simulated time {sim_s:.1} s: {:.1} injected embryos per simulated minute",
        yolk as f64 / (sim_s / 60.0)
    );
    let per = |ns: u64| ns as f64 * 1e-9 / yolk.max(1) as f64;
    let total: u64 = by_state.iter().map(|(_, d)| d).sum();
    println!(
        "rig time per injected embryo by step ({:.2} s in all):",
        per(total)
    );
    for (s, d) in &by_state {
        println!("  {:<13} {:>6.3} s", s.name(), per(*d));
    }
    let by: Vec<String> = focus_by.iter().map(|(k, n)| format!("{k} {n}")).collect();
    println!("fields focused by: {}", by.join(", "));
    println!("autofocus: {af_n} runs, frames mean {:.1} max {af_frames_max}, |error| vs true focal plane mean {:.1} um max {af_err_max:.1} um",
        af_frames_sum as f64 / af_n.max(1) as f64, af_err_sum / af_n.max(1) as f64);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{parse_args, Args};

    fn args(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn arguments_are_whole_numbers_and_the_dish_holds_1_to_200() {
        let a = |first, count, embryos, elevation_deg| Args {
            first,
            count,
            embryos,
            elevation_deg,
            edge: false,
        };
        assert_eq!(parse_args(&args(&[])), Ok(a(0, 20, 4, 30.0)));
        assert_eq!(parse_args(&args(&["5", "2", "200"])), Ok(a(5, 2, 200, 30.0)));
        assert_eq!(parse_args(&args(&["5", "2", "3", "60"])), Ok(a(5, 2, 3, 60.0)));
        assert_eq!(
            parse_args(&args(&["5", "2", "3", "60", "edge"])),
            Ok(Args {
                edge: true,
                ..a(5, 2, 3, 60.0)
            })
        );
        for (bad, want) in [
            (&["0", "1", "0"][..], "EMBRYOS 0: must be between 1 and 200"),
            (
                &["0", "1", "100000000"][..],
                "EMBRYOS 100000000: must be between 1 and 200",
            ),
            (&["0", "ten"][..], "COUNT 'ten' is not a whole number"),
            (&["-1"][..], "FIRST_SEED '-1' is not a whole number"),
            (&["1", "2", "3", "4", "5", "6"][..], "6 arguments"),
            (&["1", "2", "3", "30", "left"][..], "can only be 'edge'"),
            (
                &["1", "2", "3", "4"][..],
                "ELEVATION_DEG 4: must be between 5 and 85",
            ),
            (
                &["1", "2", "3", "steep"][..],
                "ELEVATION_DEG 'steep' is not a number",
            ),
            (&["18446744073709551615", "2"][..], "overflows"),
        ] {
            let err = parse_args(&args(bad)).expect_err("refused");
            assert!(err.contains(want), "{bad:?}: {err}");
        }
    }
}
