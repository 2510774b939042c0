//! The dish's layout: embryos spread over fields of view, partial
//! neighbours at field borders, the plane each embryo sits in, and a clear
//! start for the tip.

use synth::rng::Rng;
use synth::EmbryoSpec;

use super::{DishEmbryo, Field, DISH_Z_UM, HEIGHT, MAX_EMBRYOS, UM_PER_PX, WIDTH};
use crate::contact::SHAFT_MAX_RADIUS_UM;
use crate::options::SimOptions;

/// Focus-drive z of the dish's embryo plane under `p` (dish um): the focal
/// plane of the nearest field within a frame of `p` (partial neighbours sit
/// just beyond their field's border), or of the tilted dish far from any.
pub(super) fn plane_under(fields: &[Field], p: [f64; 2], tilt: [f64; 2]) -> f64 {
    let (hw, hh) = (WIDTH as f64 * UM_PER_PX, HEIGHT as f64 * UM_PER_PX);
    let nearest = fields
        .iter()
        .filter(|f| (f.center_um[0] - p[0]).abs() <= hw && (f.center_um[1] - p[1]).abs() <= hh)
        .min_by(|a, b| {
            let d = |f: &Field| (f.center_um[0] - p[0]).hypot(f.center_um[1] - p[1]);
            d(a).total_cmp(&d(b))
        });
    match nearest {
        Some(f) => f.focal_z_um,
        // A neighbour beyond every field's frame: the plane the fields were drawn on.
        None => DISH_Z_UM + tilt[0] * p[0] + tilt[1] * p[1],
    }
}

/// Bounding box (min x, min y, max x, max y) of the dish's fields, um.
pub(super) fn dish_extent(fields: &[Field]) -> [f64; 4] {
    let (hw, hh) = (0.5 * WIDTH as f64 * UM_PER_PX, 0.5 * HEIGHT as f64 * UM_PER_PX);
    let mut e = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    for f in fields {
        e[0] = e[0].min(f.center_um[0] - hw);
        e[1] = e[1].min(f.center_um[1] - hh);
        e[2] = e[2].max(f.center_um[0] + hw);
        e[3] = e[3].max(f.center_um[1] + hh);
    }
    if fields.is_empty() {
        [-hw, -hh, hw, hh]
    } else {
        e
    }
}

/// A start for the tip on the right of the first field (x 800-1000 px), over
/// clear medium so that lowering it to the focal plane touches nothing,
/// with the shaft (rising at `elevation_deg` along +x, within the
/// [`PIPETTE_SPREAD_DEG`] the pipette is drawn at, from the lowest start
/// height) clear of every embryo too: an operator does not set the pipette
/// down on one.
pub(super) fn clear_start(
    rng: &mut Rng,
    embryos: &[DishEmbryo],
    field_um: [f64; 2],
    elevation_deg: f64,
) -> [f64; 2] {
    let to_um = |p: [f64; 2]| {
        [
            field_um[0] + (p[0] - 0.5 * WIDTH as f64) * UM_PER_PX,
            field_um[1] + (p[1] - 0.5 * HEIGHT as f64) * UM_PER_PX,
        ]
    };
    let el = elevation_deg.to_radians();
    let shaft_clear = |q: [f64; 2], e: &DishEmbryo| {
        let r = (e.spec.semi_axes_px().0 + e.spec.chorion_thickness_px) * UM_PER_PX
            + SHAFT_MAX_RADIUS_UM
            + START_MARGIN_UM;
        let w = [e.center_um[0] - q[0], e.center_um[1] - q[1], -START_HEIGHT_MIN_UM];
        (-6..=6).all(|k| {
            let a = (f64::from(k) / 6.0 * PIPETTE_SPREAD_DEG).to_radians();
            let u = [el.cos() * a.cos(), el.cos() * a.sin(), el.sin()];
            let t = (w[0] * u[0] + w[1] * u[1] + w[2] * u[2]).max(0.0);
            let d = [w[0] - t * u[0], w[1] - t * u[1], w[2] - t * u[2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() > r
        })
    };
    let clear = |p: [f64; 2]| {
        let q = to_um(p);
        embryos.iter().all(|e| {
            let d = ((e.center_um[0] - q[0]).powi(2) + (e.center_um[1] - q[1]).powi(2)).sqrt();
            d > (e.spec.semi_axes_px().0 + 2.0 * e.spec.chorion_thickness_px + 30.0) * UM_PER_PX
                && shaft_clear(q, e)
        })
    };
    let mut p = [rng.range(800.0, 1000.0), rng.range(300.0, 700.0)];
    for _ in 0..200 {
        if clear(p) {
            return p;
        }
        p = [rng.range(800.0, 1000.0), rng.range(300.0, 700.0)];
    }
    // Nothing clear in that box: further right, where the first field has no embryo.
    [rng.range(1150.0, 1200.0), p[1]]
}

/// The lowest the tip starts above the first field's focal plane, um.
pub(super) const START_HEIGHT_MIN_UM: f64 = 250.0;

/// How far (degrees) the simulated pipette's direction is drawn from the
/// configured one, either way.
pub(super) const PIPETTE_SPREAD_DEG: f64 = 6.0;

/// How far the start pose's shaft keeps from an embryo, um.
const START_MARGIN_UM: f64 = 30.0;

/// Lays the K target embryos out over fields of one or two, plus partial
/// neighbours at field borders.
pub(super) fn layout(rng: &mut Rng, opts: &SimOptions) -> (Vec<DishEmbryo>, Vec<Field>) {
    let (w, h) = (WIDTH as f64, HEIGHT as f64);
    let pitch = [3000.0, 2600.0];
    // Five fields a row keeps the dish compact; big dishes use more columns so
    // every field stays inside the stage's +/-50 mm.
    let mut remaining = opts.embryos.min(MAX_EMBRYOS);
    let cols = if remaining <= 150 { 5usize } else { 16 };
    // A big dish is centred on the stage's zero, a small one starts there.
    let origin = if cols == 5 {
        [0.0, 0.0]
    } else {
        let rows = MAX_EMBRYOS.div_ceil(cols) as f64;
        [
            -0.5 * (cols as f64 - 1.0) * pitch[0],
            -0.5 * (rows - 1.0) * pitch[1],
        ]
    };
    let mut embryos: Vec<DishEmbryo> = Vec::new();
    let mut fields: Vec<Field> = Vec::new();
    let new_embryo = |rng: &mut Rng, target: bool| -> DishEmbryo {
        let spec = synth::random_embryo(rng, (0.0, 0.0), UM_PER_PX, opts.dead_fraction);
        DishEmbryo {
            spec,
            center_um: [0.0, 0.0],
            target,
            pierce_um: rng.range(40.0, 80.0),
            plane_z_um: 0.0,
        }
    };
    // Field-local pixel position to dish um.
    let to_um = |fc: [f64; 2], p: (f64, f64)| {
        [
            fc[0] + (p.0 - 0.5 * w) * UM_PER_PX,
            fc[1] + (p.1 - 0.5 * h) * UM_PER_PX,
        ]
    };
    let fits = |e: &EmbryoSpec, p: (f64, f64)| {
        let r = e.semi_axes_px().0 + e.chorion_thickness_px + 2.0;
        p.0 - r >= 0.0 && p.0 + r <= w && p.1 - r >= 0.0 && p.1 + r <= h
    };
    if remaining == 0 {
        // An empty dish: one field of medium, nothing in it.
        fields.push(Field {
            center_um: origin,
            focal_z_um: 0.0,
            focusable: true,
            embryos: Vec::new(),
        });
        return (embryos, fields);
    }
    while remaining > 0 {
        let i = fields.len();
        let fc = [
            (i % cols) as f64 * pitch[0] + origin[0],
            (i / cols) as f64 * pitch[1] + origin[1],
        ];
        let mut first = new_embryo(rng, true);
        // The first field holds one embryo, so the tip starts over clear medium beside it.
        let two = i > 0 && remaining >= 2 && rng.chance(opts.two_per_field);
        let mut ids = Vec::new();
        if two {
            let mut second = new_embryo(rng, true);
            let (r1, r2) = (first.spec.semi_axes_px().0, second.spec.semi_axes_px().0);
            let touch = rng.chance(opts.touching);
            let mut placed = None;
            for _ in 0..60 {
                let p1 = (rng.range(r1 + 12.0, r1 + 40.0), rng.range(0.35 * h, 0.65 * h));
                let gap = if touch {
                    (r1 + r2) * rng.range(0.97, 0.995)
                } else {
                    r1 + r2 + rng.range(8.0, 40.0)
                };
                let ang = rng.range(-25.0f64, 25.0).to_radians();
                let p2 = (p1.0 + gap * ang.cos(), p1.1 + gap * ang.sin());
                if fits(&first.spec, p1) && fits(&second.spec, p2) {
                    placed = Some((p1, p2));
                    break;
                }
            }
            if let Some((p1, p2)) = placed {
                first.center_um = to_um(fc, p1);
                second.center_um = to_um(fc, p2);
                embryos.push(first);
                ids.push(embryos.len() - 1);
                embryos.push(second);
                ids.push(embryos.len() - 1);
                remaining -= 2;
            } else {
                // Too big to pair in one frame: this field holds one.
                first.center_um = to_um(fc, (rng.range(330.0, 560.0), rng.range(370.0, 620.0)));
                embryos.push(first);
                ids.push(embryos.len() - 1);
                remaining -= 1;
            }
        } else {
            first.center_um = to_um(fc, (rng.range(330.0, 560.0), rng.range(370.0, 620.0)));
            embryos.push(first);
            ids.push(embryos.len() - 1);
            remaining -= 1;
        }
        fields.push(Field {
            center_um: fc,
            focal_z_um: 0.0,
            focusable: true,
            embryos: ids,
        });
    }
    // Partial neighbours: arcs at the top, bottom or left border (or the
    // right, when asked), never over a target.
    let sides = if opts.partial_on_pipette_side { 4 } else { 3 };
    for f in &fields {
        if !rng.chance(opts.partial_neighbours) {
            continue;
        }
        let mut n = new_embryo(rng, false);
        let a = n.spec.semi_axes_px().0;
        let out = a * rng.range(0.45, 0.75);
        let p = match rng.below(sides) {
            0 => (rng.range(0.1 * w, 0.9 * w), -out),
            1 => (rng.range(0.1 * w, 0.9 * w), h + out),
            3 => (w + out, rng.range(0.1 * h, 0.9 * h)),
            _ => (-out, rng.range(0.1 * h, 0.9 * h)),
        };
        let c = to_um(f.center_um, p);
        let clear = embryos.iter().all(|o| {
            let d = ((o.center_um[0] - c[0]).powi(2) + (o.center_um[1] - c[1]).powi(2)).sqrt();
            d >= (o.spec.semi_axes_px().0 + a) * UM_PER_PX * 0.97
        });
        if clear {
            n.center_um = c;
            embryos.push(n);
        }
    }
    (embryos, fields)
}
