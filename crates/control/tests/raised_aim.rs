//! When the pipette's line to a yolk's centre in the working plane meets
//! a neighbour, the job aims higher in the same yolk, where the shaft
//! down that line keeps clear above the neighbour, instead of skipping
//! the embryo (sim, seed 31002: embryo 8's neighbour lies up the line in
//! view). The simulator's referee checks the tip and the tapered shaft
//! along every move against every embryo and says where the tip fired.

mod common;

use common::{config, run_with};
use control::sink::Recorded;
use control::{Cancel, MemorySink};
use sim::{SimOptions, SimRig};

#[test]
fn a_yolk_whose_line_in_the_plane_is_blocked_is_injected_higher_up_without_contact() {
    let opts = SimOptions {
        embryos: 12,
        ..SimOptions::default()
    };
    let mut sim = SimRig::new(31002, &opts).expect("sim opens");
    let cfg = config(&sim);
    let mut sink = MemorySink::new();
    let (report, _) = run_with(&mut sim, cfg, &mut sink, Cancel::new());
    // (embryo, rise um) from the job's warnings.
    let raised: Vec<(usize, f64)> = sink
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Recorded::Log { message, .. } if message.contains("above the working plane") => {
                let rest = message.strip_prefix("embryo ")?;
                let (k, rest) = rest.split_once(": aimed ")?;
                let rise = rest.split(' ').next()?;
                Some((k.parse().ok()?, rise.parse().ok()?))
            }
            _ => None,
        })
        .collect();
    assert_eq!(raised.len(), 1, "the case this test is about: {raised:?}");
    let (k, rise) = raised[0];
    assert!(rise > 0.0, "{raised:?}");
    let row = &report.rows[k - 1];
    assert!(row.injected && row.tip_seen, "embryo {k}: {row:?}");
    assert!(report.rows.iter().all(|r| r.injected), "{:?}", report.rows);

    let truth = sim.truth();
    assert_eq!(truth.contacts, []);
    assert_eq!(truth.pierced_without_sample, 0);
    assert_eq!(truth.injections.len(), 12);
    assert!(truth.injections.iter().all(|i| i.site == sim::Region::Yolk));
    // The raised shot really fired up in the yolk, the others in the plane.
    let mut heights: Vec<f64> = truth.injections.iter().map(|i| i.height_um).collect();
    heights.sort_by(f64::total_cmp);
    let (top, rest) = heights.split_last().expect("injections");
    assert!(
        (top - rise).abs() < 0.25 * rise,
        "fired {top:.0} um up, aimed {rise:.0}"
    );
    assert!(rest.iter().all(|h| h.abs() < 0.25 * rise), "{heights:?}");
}
