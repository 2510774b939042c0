//! The referee's geometry on hand-made dishes, and against a second,
//! independent formulation: the pipette as a cloud of points on its surface
//! (tip sphere, shaft rims every 2 um), each asked of the renderer's own
//! `region_at` whether it lies inside a chorion.

use super::*;
use synth::rng::Rng;
use synth::{EmbryoSpec, Region};

/// A typical 1.2 mm embryo (um units) at dish `(x, y)`, its centre at height `z`.
fn embryo(id: usize, x: f64, y: f64, z: f64) -> Body {
    Body::of_spec(id, &EmbryoSpec::typical((0.0, 0.0), 1.0), [x, y], z, 1.0)
}

/// `n` poses along the straight line from `a` to `b` (the manipulator's um
/// taken as the tip's, for the record).
fn line(a: [f64; 3], b: [f64; 3], n: usize) -> Vec<Pose> {
    (0..n)
        .map(|k| {
            let f = k as f64 / (n - 1).max(1) as f64;
            let p = [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * f);
            Pose {
                t_ns: k as u64,
                manipulator_um: p,
                tip: p,
            }
        })
        .collect()
}

fn contacts(poses: &[Pose], bodies: &[Body], shaft: &Shaft) -> Vec<(usize, ContactPart)> {
    let mut out = Vec::new();
    check_path(poses, bodies, shaft, Mover::Manipulator, &mut out);
    out.iter().map(|c| (c.embryo, c.part)).collect()
}

#[test]
fn a_straight_move_through_a_third_embryo_touches_it_and_the_same_move_above_the_tops_does_not() {
    // From beside A to beside C, in the embryos' plane, through B; the shaft
    // points away (+y) so that the tip is what meets B.
    let bodies = [
        embryo(0, 0.0, 0.0, 0.0),
        embryo(1, 1500.0, 500.0, 0.0),
        embryo(2, 3000.0, 0.0, 0.0),
    ];
    let shaft = Shaft::new(90.0, 30.0);
    let n = samples_for(3000.0);
    let low = line([0.0, 650.0, 0.0], [3000.0, 650.0, 0.0], n);
    assert_eq!(contacts(&low, &bodies, &shaft), [(1, ContactPart::Tip)]);
    // The contact says where: the tip entering B's chorion from the left.
    let mut out = Vec::new();
    check_path(&low, &bodies, &shaft, Mover::Manipulator, &mut out);
    let x = out[0].tip_dish_um[0];
    assert!((1500.0 - 600.0..1500.0).contains(&x), "entered at x {x}");
    // The same path above the tops (606 um chorion + the tip's 10 um) is clear.
    let high = line([0.0, 650.0, 700.0], [3000.0, 650.0, 700.0], n);
    assert_eq!(contacts(&high, &bodies, &shaft), []);
    // And just below the top of B it is not.
    let skim = line([0.0, 650.0, 450.0], [3000.0, 650.0, 450.0], n);
    assert_eq!(contacts(&skim, &bodies, &shaft), [(1, ContactPart::Tip)]);
}

#[test]
fn a_tip_held_beside_an_embryo_touches_the_neighbour_with_a_flat_shaft_only() {
    // The tip 4 um outside E's chorion; the shaft leaves along +x over N.
    let bodies = [embryo(0, -620.0, 0.0, 0.0), embryo(1, 1300.0, 0.0, 0.0)];
    let hold = line([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 2);
    assert_eq!(
        contacts(&hold, &bodies, &Shaft::new(0.0, 10.0)),
        [(1, ContactPart::Shaft)]
    );
    assert_eq!(contacts(&hold, &bodies, &Shaft::new(0.0, 60.0)), []);
    // Pointing the shaft sideways clears both at 10 degrees too; pointing it
    // back over E touches E, which the tip itself does not.
    assert_eq!(contacts(&hold, &bodies, &Shaft::new(90.0, 10.0)), []);
    assert_eq!(
        contacts(&hold, &bodies, &Shaft::new(180.0, 10.0)),
        [(0, ContactPart::Shaft)]
    );
}

#[test]
fn going_into_the_embryo_worked_on_is_no_contact_but_going_through_it_is() {
    let bodies = [embryo(0, 0.0, 0.0, 0.0), embryo(1, -1300.0, 0.0, 0.0)];
    let shaft = Shaft::new(0.0, 30.0);
    let n = samples_for(1300.0);
    // Penetration: from the medium to the centre (engaged at the end).
    let into = line([650.0, 0.0, 0.0], [0.0, 0.0, 0.0], n);
    assert_eq!(contacts(&into, &bodies, &shaft), []);
    // Withdrawal: from inside back out (engaged at the start).
    let out: Vec<Pose> = into.iter().rev().copied().collect();
    assert_eq!(contacts(&out, &bodies, &shaft), []);
    // Straight through to the far side: it was never the embryo worked on.
    let through = line([650.0, 0.0, 0.0], [-650.0, 0.0, 0.0], n);
    assert_eq!(contacts(&through, &bodies, &shaft), [(0, ContactPart::Tip)]);
}

#[test]
fn the_shaft_widens_from_the_tip_to_its_shank() {
    let s = Shaft::new(0.0, 30.0);
    assert_eq!(s.radius_at(0.0), TIP_RADIUS_UM);
    assert!((s.radius_at(0.5 * SHAFT_TAPER_UM) - 25.0).abs() < 1e-9);
    assert_eq!(s.radius_at(1e6), SHAFT_MAX_RADIUS_UM);
    let d = s.dir;
    assert!((d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - 1.0).abs() < 1e-12);
    assert!((d[2] - 0.5).abs() < 1e-12, "rises at 30 degrees");
}

/// Unit vectors `u`, `v` perpendicular to unit `d` and to each other.
fn basis(d: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let a = if d[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let cross = |p: [f64; 3], q: [f64; 3]| {
        [
            p[1] * q[2] - p[2] * q[1],
            p[2] * q[0] - p[0] * q[2],
            p[0] * q[1] - p[1] * q[0],
        ]
    };
    let u = cross(d, a);
    let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let u = u.map(|x| x / n);
    (u, cross(d, u))
}

/// The independent check: is any point of the pipette's surface (grown by
/// `grow` um) inside the chorion of `spec` (um units, centred at the origin,
/// its centre plane at z 0) by the renderer's `region_at`?
fn brute(spec: &EmbryoSpec, tip: [f64; 3], shaft: &Shaft, grow: f64) -> bool {
    let inside = |p: [f64; 3]| spec.region_at((p[0], p[1]), p[2]) != Region::Outside;
    let r_tip = shaft.tip_radius + grow;
    // The tip's sphere: 600 points on a Fibonacci spiral, and its centre.
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let n = 600;
    let on_tip = (0..n).any(|k| {
        let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let a = golden * k as f64;
        inside([
            tip[0] + r_tip * r * a.cos(),
            tip[1] + r_tip * r * a.sin(),
            tip[2] + r_tip * z,
        ])
    });
    if on_tip || inside(tip) {
        return true;
    }
    // The shaft: rims of 48 points every 2 um, where its axis comes near
    // enough the embryo's bounding sphere to matter.
    let d = shaft.dir;
    let (u, v) = basis(d);
    let bound = 0.5 * spec.chorion_diameter_px + spec.chorion_thickness_px + shaft.max_radius + grow;
    let mut s = 0.0;
    while s < 30_000.0 {
        let c = [0, 1, 2].map(|i| tip[i] + s * d[i]);
        if (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() <= bound {
            let r = shaft.radius_at(s) + grow;
            let hit = inside(c)
                || (0..48).any(|j| {
                    let (sn, cs) = (j as f64 * std::f64::consts::TAU / 48.0).sin_cos();
                    inside([0, 1, 2].map(|i| c[i] + r * (cs * u[i] + sn * v[i])))
                });
            if hit {
                return true;
            }
        }
        s += 2.0;
    }
    false
}

#[test]
fn the_analytic_check_agrees_with_a_point_cloud_of_the_pipette_on_random_cases() {
    // Tolerance: the grown-ellipsoid shortcut (r (1 - minor/major) <= 3 um
    // for the 40 um shank) and the cloud's gaps.
    const TOL_UM: f64 = 4.0;
    let mut rng = Rng::stream(77, 0xC0);
    let (mut touched, mut clear, mut exact) = (0, 0, 0);
    let cases = 160;
    for case in 0..cases {
        let spec = synth::random_embryo(&mut rng, (0.0, 0.0), 1.0, 0.0);
        let body = Body::of_spec(0, &spec, [0.0, 0.0], 0.0, 1.0);
        // A tip near the chorion (a little inside to 400 um out), above,
        // beside or below the equator, and a pipette from any side.
        let az = rng.range(0.0, std::f64::consts::TAU);
        let el = rng.range(-0.6, 1.3);
        let dist = rng.range(560.0, 1000.0);
        let tip = [
            dist * el.cos() * az.cos(),
            dist * el.cos() * az.sin(),
            dist * el.sin(),
        ];
        let shaft = Shaft::new(rng.range(0.0, 360.0), rng.range(5.0, 85.0));
        let pose = Pose {
            t_ns: 0,
            manipulator_um: tip,
            tip,
        };
        let analytic = touching(&body, &pose, &shaft).is_some();
        if analytic {
            touched += 1;
            assert!(
                brute(&spec, tip, &shaft, TOL_UM),
                "case {case}: analytic contact, the cloud grown by {TOL_UM} um misses"
            );
        } else {
            clear += 1;
            assert!(
                !brute(&spec, tip, &shaft, -TOL_UM),
                "case {case}: analytic clear, the cloud shrunk by {TOL_UM} um touches"
            );
        }
        exact += usize::from(analytic == brute(&spec, tip, &shaft, 0.0));
    }
    // Both answers are common, and without tolerance they nearly always agree.
    assert!(
        touched >= cases / 5 && clear >= cases / 5,
        "touched {touched}, clear {clear}"
    );
    assert!(exact >= cases * 95 / 100, "{exact} of {cases} agree exactly");
}
