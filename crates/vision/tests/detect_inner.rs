//! The yolk and the cell cap inside each detected embryo, against the truth
//! of two independent renderers: `synth` (the simulator's) and `altsim`
//! (another optics, light and embryo model).

use vision::{DetectConfig, Detector, Ellipse, ImageView};

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// Errors of one embryo: yolk centre and axes (fractions of the true yolk's minor axis),
/// and cell centre (fraction of the true yolk's minor axis), or None where not found.
#[derive(Debug, Default)]
struct Tally {
    embryos: usize,
    yolk_found: usize,
    cells: usize,
    cell_found: usize,
    yolk_centre: Vec<f64>,
    yolk_axes: Vec<f64>,
    cell_centre: Vec<f64>,
    /// Cells found on synth, and those whose centre lies in synth's cap.
    cell_aims: usize,
    cell_aims_in_cap: usize,
}

impl Tally {
    fn add(
        &mut self,
        yolk: Option<Ellipse>,
        cell: Option<Ellipse>,
        true_yolk: (f64, f64, f64, f64),
        true_cell: Option<(f64, f64)>,
    ) {
        let (yx, yy, ya, yb) = true_yolk;
        self.embryos += 1;
        if let Some(y) = yolk {
            self.yolk_found += 1;
            self.yolk_centre.push(dist(y.center, (yx, yy)) / yb);
            self.yolk_axes
                .push(((y.axes.0 - ya).abs()).max((y.axes.1 - yb).abs()) / yb);
        }
        if let Some(t) = true_cell {
            self.cells += 1;
            if let Some(c) = cell {
                self.cell_found += 1;
                self.cell_centre.push(dist(c.center, t) / yb);
            }
        }
    }

    /// Checks the figures and prints them under `name`.
    fn check(&self, name: &str) {
        let (yc, ya, cc) = (
            Self::worst(&self.yolk_centre),
            Self::worst(&self.yolk_axes),
            Self::worst(&self.cell_centre),
        );
        eprintln!(
            "{name}: yolk {}/{} found, centre error median {:.4} max {:.4}, axes error max {:.4} (of the yolk's minor axis); \
             cell {}/{} found, centre error median {:.3} max {:.3}",
            self.yolk_found,
            self.embryos,
            Self::median(&self.yolk_centre),
            yc,
            ya,
            self.cell_found,
            self.cells,
            Self::median(&self.cell_centre),
            cc
        );
        eprintln!(
            "{name}: cell centres in the cap {}/{}",
            self.cell_aims_in_cap, self.cell_aims
        );
        assert!(
            self.embryos >= 8,
            "{name}: too few embryos detected to judge: {self:?}"
        );
        assert!(self.yolk_found * 10 >= self.embryos * 9, "{name}: {self:?}");
        assert!(yc <= 0.02 && ya <= 0.04, "{name}: {self:?}");
        assert!(self.cell_found * 10 >= self.cells * 7, "{name}: {self:?}");
        assert!(cc <= 0.15, "{name}: {self:?}");
        // The centroid of a cap showing as a crescent round the yolk can lie
        // off it: 1 of 8 on altsim today (none of 10 on synth). Aiming at
        // the detected region's deepest point instead was tried and did
        // worse: the region leaks past the cap.
        assert!(
            self.cell_aims_in_cap * 5 >= self.cell_aims * 4,
            "{name}: cell centres in the cap {}/{}",
            self.cell_aims_in_cap,
            self.cell_aims
        );
    }

    fn worst(v: &[f64]) -> f64 {
        v.iter().copied().fold(0.0, f64::max)
    }

    fn median(v: &[f64]) -> f64 {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
    }
}

#[test]
fn yolk_and_cell_on_altsim_dishes() {
    let mut t = Tally::default();
    let mut detector = Detector::new();
    for seed in 0..8u64 {
        let opts = altsim::SceneOptions {
            width: 960,
            height: 800,
            um_per_px: 3.0,
            embryos: 2,
        };
        let scene = altsim::Scene::random(100 + seed, &opts);
        let truth = scene.truth();
        let scene_embryos = scene.embryos.clone();
        let frame = altsim::Microscope::new(scene).render(0.0, seed);
        let view = ImageView::packed(&frame, 960, 800).expect("frame fits");
        let cfg = DetectConfig {
            um_per_px: 3.0,
            ..DetectConfig::default()
        };
        let found = detector.detect(&view, &cfg).expect("valid config");
        for (e, spec) in truth.embryos.iter().zip(&scene_embryos) {
            let Some(d) = found
                .iter()
                .find(|d| dist(d.center, e.chorion.center) < 0.1 * e.chorion.axes.1)
            else {
                continue;
            };
            // Where a pipette aimed at the cell goes: into the cap, never the
            // yolk (where enough of the cap shows to be a target).
            let big = e.cell.axes.1 > 0.15 * e.yolk.axes.1;
            if let Some(c) = d.cell.filter(|_| big) {
                let ((cx, cy), r) = spec.cap;
                t.cell_aims += 1;
                t.cell_aims_in_cap +=
                    usize::from(dist(c.center, (cx, cy)) <= r && !spec.yolk.contains(c.center));
            }
            let cell = (e.cell.axes.1 > 0.15 * e.yolk.axes.1).then_some(e.cell.center);
            t.add(
                d.yolk,
                d.cell,
                (e.yolk.center.0, e.yolk.center.1, e.yolk.axes.0, e.yolk.axes.1),
                cell,
            );
        }
    }
    t.check("altsim");
}

#[test]
fn yolk_and_cell_on_synth_dishes() {
    let mut t = Tally::default();
    let mut detector = Detector::new();
    for seed in 0..6u64 {
        let opts = synth::SceneOptions {
            embryos: 3,
            pipette: false,
            ..synth::SceneOptions::default()
        };
        let scene = synth::Scene::random(200 + seed, &opts);
        let mut frame = Vec::new();
        synth::render(&scene, 0.0, &mut frame);
        let view = ImageView::packed(&frame, scene.width, scene.height).expect("frame fits");
        let cfg = DetectConfig {
            um_per_px: scene.um_per_px,
            ..DetectConfig::default()
        };
        let found = detector.detect(&view, &cfg).expect("valid config");
        for e in scene.embryos.iter().filter(|e| !e.dead) {
            let Some(d) = found.iter().find(|d| dist(d.center, e.center_px) < 30.0) else {
                continue;
            };
            let y = e.yolk_center_px();
            let r = e.yolk_diameter_px;
            t.add(d.yolk, d.cell, (y.0, y.1, r, r), synth_cap_centroid(e));
            // Where a pipette aimed at the cell goes: into the cap, never the
            // yolk (where enough of the cap shows to be a target).
            if let Some(c) = d.cell.filter(|_| synth_cap_centroid(e).is_some()) {
                t.cell_aims += 1;
                t.cell_aims_in_cap += usize::from(e.region_at(c.center, 0.0) == synth::Region::Cap);
            }
        }
    }
    t.check("synth");
}

/// The centroid of synth's cell cap where it shows beside the yolk: the cap's disc (radius
/// 0.62 of the yolk's, centred that far along the cap direction) minus the yolk's disc.
fn synth_cap_centroid(e: &synth::EmbryoSpec) -> Option<(f64, f64)> {
    let (yx, yy) = e.yolk_center_px();
    let ry = 0.5 * e.yolk_diameter_px;
    let (rc, a) = (0.62 * ry, e.cap_angle_deg.to_radians());
    let (cx, cy) = (yx + rc * a.cos(), yy + rc * a.sin());
    let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
    let step = 0.5;
    let k = (2.0 * rc / step) as i64;
    for j in -k..=k {
        for i in -k..=k {
            let p = (cx + i as f64 * step, cy + j as f64 * step);
            if dist(p, (cx, cy)) <= rc && dist(p, (yx, yy)) > ry {
                n += 1.0;
                sx += p.0;
                sy += p.1;
            }
        }
    }
    // Too little of the cap shows to be a target.
    (n * step * step > 0.05 * std::f64::consts::PI * ry * ry).then(|| (sx / n, sy / n))
}
