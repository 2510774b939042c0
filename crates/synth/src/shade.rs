//! The sharp (in-focus) transmittance of the sample, pixel by pixel:
//! medium, glass edge, shadows and embryos, with the chorion dented where the
//! pipette presses it. Light and blur are applied later by the renderer.

use crate::rng::{mix64, value_noise};
use crate::scene::{EmbryoSpec, Scene};

/// A dent in one embryo's chorion, pushed in by the pipette tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Dent {
    /// Index of the embryo in the scene.
    pub embryo: usize,
    /// Angle of the contact point in the embryo's local frame, radians.
    pub angle: f64,
    /// How far the ring is pushed in at the contact point, pixels.
    pub depth_px: f64,
    /// Gaussian half-width of the dent along the ring, pixels.
    pub width_px: f64,
}

/// An inclusive-exclusive pixel rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Area {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Area {
    /// The rectangle [x0, x1) x [y0, y1) in real coordinates, clipped to a w x h frame.
    pub fn clipped(x0: f64, y0: f64, x1: f64, y1: f64, w: usize, h: usize) -> Area {
        let c = |v: f64, max: usize| -> usize {
            if v.is_nan() || v <= 0.0 {
                0
            } else {
                (v.ceil() as usize).min(max)
            }
        };
        let f = |v: f64, max: usize| -> usize {
            if v.is_nan() || v <= 0.0 {
                0
            } else {
                (v.floor() as usize).min(max)
            }
        };
        Area {
            x0: f(x0, w),
            y0: f(y0, h),
            x1: c(x1, w),
            y1: c(y1, h),
        }
    }

    /// True when the area has no pixels.
    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// The smallest area holding both.
    pub fn union(&self, o: &Area) -> Area {
        if self.is_empty() {
            return *o;
        }
        if o.is_empty() {
            return *self;
        }
        Area {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }
}

/// Per-embryo constants, computed once per shading call.
struct Prepared<'a> {
    spec: &'a EmbryoSpec,
    cos: f64,
    sin: f64,
    a: f64,
    b: f64,
    t: f64,
    yolk: (f64, f64),
    yolk_r: f64,
    cap: (f64, f64),
    cap_r: f64,
    bolus: (f64, f64),
    bolus_r: f64,
    seed: u64,
    reach: f64,
    dent: Option<Dent>,
}

fn prepare<'a>(i: usize, e: &'a EmbryoSpec, dents: &[Dent]) -> Prepared<'a> {
    let (a, b) = e.semi_axes_px();
    let (a, b) = (a.max(1.0), b.max(1.0));
    let ang = e.angle_deg.to_radians();
    let yolk = e.yolk_center_px();
    let yolk_r = 0.5 * e.yolk_diameter_px.max(0.0);
    let cap_dir = e.cap_angle_deg.to_radians();
    let cap_r = 0.62 * yolk_r;
    let t = e.chorion_thickness_px.max(1.0);
    Prepared {
        spec: e,
        cos: ang.cos(),
        sin: ang.sin(),
        a,
        b,
        t,
        yolk,
        yolk_r,
        cap: (yolk.0 + cap_r * cap_dir.cos(), yolk.1 + cap_r * cap_dir.sin()),
        cap_r,
        bolus: (yolk.0 + e.bolus_offset_px.0, yolk.1 + e.bolus_offset_px.1),
        bolus_r: 0.5 * e.bolus_diameter_px.max(0.0),
        seed: mix64(e.texture_seed ^ 0xE3B0_C442),
        reach: a + 4.0 * t + 2.0,
        dent: dents.iter().copied().find(|d| d.embryo == i),
    }
}

/// The area an embryo (ring and halo) can change.
pub(crate) fn embryo_area(e: &EmbryoSpec, w: usize, h: usize) -> Area {
    let (a, _) = e.semi_axes_px();
    let reach = a.max(1.0) + 4.0 * e.chorion_thickness_px.max(1.0) + 2.0;
    let (cx, cy) = e.center_px;
    Area::clipped(cx - reach, cy - reach, cx + reach + 1.0, cy + reach + 1.0, w, h)
}

/// The area a dent changes.
pub(crate) fn dent_area(scene: &Scene, d: &Dent) -> Area {
    let Some(e) = scene.embryos.get(d.embryo) else {
        return Area {
            x0: 0,
            y0: 0,
            x1: 0,
            y1: 0,
        };
    };
    let (a, b) = e.semi_axes_px();
    let ang = e.angle_deg.to_radians();
    // The contact point on the undented outline, back in image coordinates.
    let (u, v) = (a * d.angle.cos(), b * d.angle.sin());
    let x = e.center_px.0 + u * ang.cos() - v * ang.sin();
    let y = e.center_px.1 + u * ang.sin() + v * ang.cos();
    let r = 3.2 * d.width_px + d.depth_px + 5.0 * e.chorion_thickness_px + 4.0;
    Area::clipped(x - r, y - r, x + r + 1.0, y + r + 1.0, scene.width, scene.height)
}

#[inline]
fn smooth01(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Transmittance of one embryo at pixel (x, y): 1 where it has no effect.
fn embryo_t(p: &Prepared<'_>, x: f64, y: f64, um_per_px: f64) -> f64 {
    let dx = x - p.spec.center_px.0;
    let dy = y - p.spec.center_px.1;
    if dx.abs() > p.reach || dy.abs() > p.reach {
        return 1.0;
    }
    let u = dx * p.cos + dy * p.sin;
    let v = -dx * p.sin + dy * p.cos;
    let rho = ((u / p.a).powi(2) + (v / p.b).powi(2)).sqrt();
    let r = (u * u + v * v).sqrt();
    let mut boundary = if rho > 1e-9 { r / rho } else { p.a };
    if let Some(d) = p.dent {
        let theta = v.atan2(u);
        let mut dth = (theta - d.angle).rem_euclid(std::f64::consts::TAU);
        if dth > std::f64::consts::PI {
            dth -= std::f64::consts::TAU;
        }
        let arc = dth * boundary / d.width_px.max(1.0);
        if arc.abs() < 4.0 {
            boundary -= d.depth_px * (-arc * arc).exp();
        }
    }
    let dist = r - boundary;
    let t = p.t;
    if dist > 4.0 * t + 1.0 {
        return 1.0;
    }
    // The membrane: a dark ring a little thinner than its nominal thickness at
    // half depth, with a faint bright halo outside from refraction.
    // Deep inside, both are 1 to far below a grey level: skip the exponentials.
    let (ring, halo) = if dist < -3.0 * t {
        (1.0, 1.0)
    } else {
        let xr = dist / (0.55 * t);
        let xh = (dist - 1.6 * t) / (1.1 * t);
        (1.0 - 0.58 * (-xr * xr).exp(), 1.0 + 0.07 * (-xh * xh).exp())
    };
    // Inside the ring: content fades in over a pixel past the ring's inner edge.
    let w_in = smooth01(-dist - 0.55 * t);
    if w_in <= 0.0 {
        return ring * halo;
    }
    // The chorion is a shell: seen through, its path is longest near the rim,
    // so the whole disc is a little darker than the medium and darkest at the edge.
    let q = (r / boundary.max(1.0)).min(1.0);
    let shell = 0.94 - 0.08 * q.powi(6);
    let content = shell
        * if p.spec.dead {
            dead_content(p, x, y, um_per_px)
        } else {
            live_content(p, x, y, um_per_px)
        };
    ring * halo * (1.0 + (content - 1.0) * w_in)
}

fn dead_content(p: &Prepared<'_>, x: f64, y: f64, um: f64) -> f64 {
    // Coagulated: opaque and nearly uniform.
    let (x, y) = (x - p.spec.center_px.0, y - p.spec.center_px.1);
    let s = (12.0 / um) as f32;
    let n = value_noise(p.seed ^ 0xDEAD, (x as f32) / s, (y as f32) / s) as f64;
    0.27 * (1.0 + 0.05 * n)
}

fn live_content(p: &Prepared<'_>, x: f64, y: f64, um: f64) -> f64 {
    // Textures are fixed to the embryo, so they move with it.
    let (xf, yf) = ((x - p.spec.center_px.0) as f32, (y - p.spec.center_px.1) as f32);
    // Perivitelline space: clear fluid, nearly the medium.
    let mut c = 0.985;
    // Cell cap (blastodisc): lighter, finely granular, between yolk and chorion.
    let dcx = x - p.cap.0;
    let dcy = y - p.cap.1;
    let dc = (dcx * dcx + dcy * dcy).sqrt();
    let w_cap = smooth01((p.cap_r - dc) / 3.0 + 0.5);
    if w_cap > 0.0 {
        let s = (7.0 / um) as f32;
        let n = value_noise(p.seed ^ 0xCA9, xf / s, yf / s) as f64;
        let cap = 0.70 * (1.0 + 0.07 * n);
        c += (cap - c) * w_cap;
    }
    // Yolk: dark and coarsely granular, darkest at the centre where it is thickest.
    let dyx = x - p.yolk.0;
    let dyy = y - p.yolk.1;
    let dy = (dyx * dyx + dyy * dyy).sqrt();
    let w_yolk = smooth01((p.yolk_r - dy) / 2.5 + 0.5);
    if w_yolk > 0.0 {
        let q = (dy / p.yolk_r.max(1.0)).min(1.0);
        let thick = (1.0 - q * q).max(0.0).sqrt();
        let s1 = (16.0 / um) as f32;
        let s2 = (6.0 / um) as f32;
        let n1 = value_noise(p.seed ^ 0x701C, xf / s1, yf / s1) as f64;
        let n2 = value_noise(p.seed ^ 0x702C, xf / s2, yf / s2) as f64;
        let yolk = (0.52 - 0.22 * thick) * (1.0 + 0.16 * n1 + 0.10 * n2);
        c += (yolk - c) * w_yolk;
    }
    // The yolk's own membrane: a thin dark outline.
    let e = (dy - p.yolk_r) / (3.0 / um).max(1.2);
    if e.abs() < 4.0 {
        c *= 1.0 - 0.3 * (-e * e).exp();
    }
    // Bolus: a clear drop with a dark rim, inside the yolk.
    if p.spec.injected && p.bolus_r > 0.5 {
        let bx = x - p.bolus.0;
        let by = y - p.bolus.1;
        let db = (bx * bx + by * by).sqrt();
        let w_b = smooth01((p.bolus_r - db) / 1.5 + 0.5);
        if w_b > 0.0 {
            let rim = (db - 0.8 * p.bolus_r) / (0.18 * p.bolus_r).max(1.0);
            let bolus = 0.82 - 0.6 * (-rim * rim).exp();
            c += (bolus - c) * w_b;
        }
    }
    c
}

/// Transmittance of the medium, glass edge and shadows at (x, y).
fn background_t(scene: &Scene, glass: Option<(f64, f64, f64, f64, f64)>, x: f64, y: f64) -> f64 {
    let s = (30.0 / scene.um_per_px) as f32;
    let n = value_noise(scene.seed ^ 0xB6, (x as f32) / s, (y as f32) / s) as f64;
    let mut t = 1.0 + 0.015 * n;
    if let Some((px, py, nx, ny, ge)) = glass {
        let sd = (x - px) * nx + (y - py) * ny;
        let step = glass_step(scene);
        t *= 1.0 + (step - 1.0) * smooth01(sd / 2.0 + 0.5);
        t *= 1.0 - ge * (-(sd / 1.8).powi(2)).exp();
    }
    for sh in &scene.shadows {
        let dx = x - sh.center_px.0;
        let dy = y - sh.center_px.1;
        let r2 = (dx * dx + dy * dy) / sh.radius_px.max(1.0).powi(2);
        // Past three radii a shadow darkens by less than 1e-4.
        if r2 < 9.0 {
            t *= 1.0 - sh.depth.clamp(0.0, 1.0) * (-r2).exp();
        }
    }
    t
}

fn glass_step(scene: &Scene) -> f64 {
    scene
        .glass_edge
        .as_ref()
        .map(|g| g.step.clamp(0.0, 1.0))
        .unwrap_or(1.0)
}

/// Writes the sharp transmittance of `area` into `out` (a full frame, row-major).
pub(crate) fn shade(scene: &Scene, area: Area, dents: &[Dent], out: &mut [f32]) {
    let w = scene.width;
    if area.is_empty() || out.len() < w * scene.height {
        return;
    }
    let prepared: Vec<Prepared<'_>> = scene
        .embryos
        .iter()
        .enumerate()
        .map(|(i, e)| prepare(i, e, dents))
        .collect();
    let glass = scene.glass_edge.as_ref().map(|g| {
        let a = g.angle_deg.to_radians();
        // Normal pointing to the glass side (left of the edge direction in image coordinates).
        (
            g.point_px.0,
            g.point_px.1,
            a.sin(),
            -a.cos(),
            g.line_darkness.clamp(0.0, 1.0),
        )
    });
    for y in area.y0..area.y1 {
        let yf = y as f64;
        // Only embryos whose reach covers this row.
        let row: Vec<&Prepared<'_>> = prepared
            .iter()
            .filter(|p| (yf - p.spec.center_px.1).abs() <= p.reach)
            .collect();
        let line = &mut out[y * w..(y + 1) * w];
        for (x, px) in line.iter_mut().enumerate().take(area.x1).skip(area.x0) {
            let xf = x as f64;
            let mut t = background_t(scene, glass, xf, yf);
            for p in &row {
                t *= embryo_t(p, xf, yf, scene.um_per_px);
            }
            *px = t as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_embryo() -> Scene {
        let mut s = Scene {
            width: 400,
            height: 400,
            um_per_px: 4.0,
            ..Scene::default()
        };
        s.embryos.push(EmbryoSpec::typical((200.0, 200.0), 4.0));
        s
    }

    #[test]
    fn structures_have_the_expected_transmittance() {
        let s = one_embryo();
        let mut t = vec![0f32; 400 * 400];
        shade(
            &s,
            Area {
                x0: 0,
                y0: 0,
                x1: 400,
                y1: 400,
            },
            &[],
            &mut t,
        );
        let at = |x: usize, y: usize| t[y * 400 + x];
        let e = &s.embryos[0];
        let (a, _) = e.semi_axes_px();
        // Medium near 1, ring dark, yolk dark, perivitelline clear.
        assert!((at(5, 5) - 1.0).abs() < 0.05);
        assert!(at((200.0 + a) as usize, 200) < 0.6);
        let (yx, yy) = e.yolk_center_px();
        assert!(at(yx as usize, yy as usize) < 0.5);
        assert!(at((200.0 + 0.5 * (a + 0.5 * e.yolk_diameter_px + 7.5)) as usize, 200) > 0.9);
    }

    #[test]
    fn dead_embryo_is_uniformly_dark_inside() {
        let mut s = one_embryo();
        s.embryos[0].dead = true;
        let mut t = vec![0f32; 400 * 400];
        shade(
            &s,
            Area {
                x0: 0,
                y0: 0,
                x1: 400,
                y1: 400,
            },
            &[],
            &mut t,
        );
        let inner: Vec<f32> = (150..250).map(|x| t[200 * 400 + x]).collect();
        let max = inner.iter().copied().fold(0.0f32, f32::max);
        let min = inner.iter().copied().fold(1.0f32, f32::min);
        assert!(max < 0.35 && max - min < 0.05, "dead interior {min}..{max}");
    }

    #[test]
    fn a_dent_moves_the_ring_inward_at_the_contact() {
        let s = one_embryo();
        let (a, _) = s.embryos[0].semi_axes_px();
        let dent = Dent {
            embryo: 0,
            angle: 0.0,
            depth_px: 10.0,
            width_px: 8.0,
        };
        let mut plain = vec![0f32; 400 * 400];
        let mut dented = vec![0f32; 400 * 400];
        let full = Area {
            x0: 0,
            y0: 0,
            x1: 400,
            y1: 400,
        };
        shade(&s, full, &[], &mut plain);
        shade(&s, full, &[dent], &mut dented);
        let ring_x = (200.0 + a).round() as usize;
        let in_x = (200.0 + a - 10.0).round() as usize;
        assert!(dented[200 * 400 + in_x] < 0.6 && plain[200 * 400 + in_x] > 0.8);
        assert!(dented[200 * 400 + ring_x] > 0.9);
        // Far from the contact the dent changes nothing.
        assert_eq!(
            plain[(200 - a as usize + 1) * 400 + 200],
            dented[(200 - a as usize + 1) * 400 + 200]
        );
        let area = dent_area(&s, &dent);
        assert!(area.x0 <= in_x && area.x1 > ring_x);
    }
}
