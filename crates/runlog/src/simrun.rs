//! A simulated run's dish and settings, shared by `run`, `replay` and the
//! console on the simulated rig: the dish built from its [`SimRun`], the
//! job settings (a rig file's, with the fields and focus range always the
//! simulated dish's), and the ground truth scored against the job's target.

use std::io::Write;

use control::{JobConfig, Target};
use rig::Clock as _;
use sim::{Aim, SimOptions, SimRig, Tally, FOCUS_RANGE_UM, UM_PER_PX};

use crate::header::SimRun;
use crate::sink::RunSink;

/// The simulated dish of `run`.
///
/// # Errors
/// When the simulator refuses the options (an envelope it cannot keep).
pub fn dish(run: SimRun) -> Result<SimRig, sim::SimError> {
    let defaults = SimOptions::default();
    let opts = SimOptions {
        embryos: run.embryos,
        envelope_um: run.envelope_um.unwrap_or(defaults.envelope_um),
        pipette_elevation_deg: run.pipette_elevation_deg,
        ..defaults
    };
    SimRig::new(run.seed, &opts)
}

/// The job settings of a simulated run: `base` (a rig file's; `None`: the
/// simulator's own), with the fields always from the simulated dish.
pub fn job_config(sim: &SimRig, base: Option<JobConfig>) -> JobConfig {
    match base {
        // A rig file's focus range describes a real drive's travel (0-3 mm
        // by default); the simulated drive searches its own, where the dish is.
        // The simulated stage is motorised whatever the file's [stage] says.
        Some(c) => JobConfig {
            fields_um: sim.fields_um(),
            focus_range_um: FOCUS_RANGE_UM,
            dish_memory: true,
            ..c
        },
        None => JobConfig {
            um_per_px: UM_PER_PX,
            fields_um: sim.fields_um(),
            focus_range_um: FOCUS_RANGE_UM,
            ..JobConfig::default()
        },
    }
}

/// The ground truth's scoring aim for a job's target.
pub fn aim(t: Target) -> Aim {
    match t {
        Target::Yolk => Aim::Yolk,
        Target::Cell => Aim::Cell,
        Target::Center => Aim::Center,
    }
}

/// Logs the simulator's ground truth, scored against `aim`, at the end of a simulated run.
pub fn log_truth<W: Write>(sim: &SimRig, aim: Aim, sink: &mut RunSink<W>) {
    sink.truth(sim.clock.now_ns(), &truth_json(&sim.truth(), aim));
}

/// The simulator's ground truth of a run: every shot and where it went,
/// scored against the job's target; every contact of the pipette with an
/// embryo it was not working on; and the collisions (contacts and embryos
/// pierced without a sample), each a failure.
pub fn truth_json(truth: &sim::Truth, aim: Aim) -> serde_json::Value {
    let tally = Tally::of(&truth.injections, aim);
    let shots: Vec<serde_json::Value> = truth
        .injections
        .iter()
        .map(|i| {
            serde_json::json!({
                "t_ns": i.t_ns,
                "embryo_id": i.embryo,
                "site": format!("{:?}", i.site).to_lowercase(),
                "hit": i.hit(aim),
                "tip_px": i.tip_px,
                "height_um": i.height_um,
            })
        })
        .collect();
    let contacts: Vec<serde_json::Value> = truth
        .contacts
        .iter()
        .map(|c| {
            serde_json::json!({
                "t_ns": c.t_ns,
                "embryo_id": c.embryo,
                "part": format!("{:?}", c.part).to_lowercase(),
                "mover": format!("{:?}", c.mover).to_lowercase(),
                "manipulator_um": c.manipulator_um,
                "tip_dish_um": c.tip_dish_um,
                "height_um": c.height_um,
            })
        })
        .collect();
    serde_json::json!({
        "aim": format!("{aim:?}").to_lowercase(),
        "shots": tally.shots,
        "into_yolk": tally.into_yolk,
        "into_cell": tally.into_cell,
        "into_target": tally.into_target,
        "missed": tally.missed,
        "injections": shots,
        "collisions": truth.collisions(),
        "pierced_without_sample": truth.pierced_without_sample,
        "contacts": truth.contacts.len(),
        "moves_checked": truth.moves_checked,
        "moves_unchecked": truth.moves_unchecked,
        "contact_events": contacts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig::Manipulator as _;

    #[test]
    fn the_truth_carries_every_contact_among_the_collisions() {
        let run = SimRun {
            seed: 5,
            embryos: 1,
            envelope_um: None,
            pipette_elevation_deg: sim::PIPETTE_ELEVATION_DEG,
        };
        let mut sim = dish(run).expect("the simulated rig");
        let t = sim.truth();
        let e = t
            .embryos
            .iter()
            .find(|e| e.target)
            .cloned()
            .expect("a target in view");
        let m = &t.mapping;
        // Beside the embryo above the tops, down to its plane, then straight through it.
        let a = 0.5 * e.axes_px[0] + 40.0;
        for (dx, h) in [(a, 700.0), (a, 0.0), (-a, 0.0)] {
            let xy = m
                .manipulator_xy_for([e.center_px[0] + dx, e.center_px[1]])
                .expect("an invertible mapping");
            let z = t.focal_z_um + h - m.z_offset_um;
            sim.manipulator.move_to_um([xy[0], xy[1], z]).expect("move");
        }
        let v = truth_json(&sim.truth(), Aim::Yolk);
        assert_eq!(v["contacts"], 1, "{v}");
        assert_eq!(v["collisions"], 1, "{v}");
        assert_eq!(v["pierced_without_sample"], 0, "{v}");
        assert!(v["moves_checked"].as_u64() >= Some(3), "{v}");
        let c = &v["contact_events"][0];
        assert_eq!(
            (c["embryo_id"].as_u64(), c["part"].as_str()),
            (Some(e.id as u64), Some("tip")),
            "{v}"
        );
        assert_eq!(c["mover"], "manipulator", "{v}");
    }
}
