//! From intensity to 8-bit grey levels: the illumination across the field
//! and the camera's noise.
//!
//! The light is a linear gradient (brightest over darkest end
//! `gradient_ratio`), an off-centre Gaussian hot spot and a fourth-power
//! corner fall-off. The noise is photon shot noise (variance proportional to
//! the level), read noise and a fixed offset per column, with normal
//! deviates drawn as Irwin-Hall sums of four uniforms (bounded, cheap).

use crate::rng::Stream;
use crate::scene::{Lighting, Scene};

/// The grey level of clear medium at every pixel.
pub fn light_field(light: &Lighting, w: usize, h: usize) -> Vec<f32> {
    let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
    let (s, c) = light.gradient_angle_deg.to_radians().sin_cos();
    // Half the frame's extent along the gradient, so that q runs over [-1, 1].
    let half = (0.5 * (w as f64 * c.abs() + h as f64 * s.abs())).max(1.0);
    let ratio = light.gradient_ratio.max(1.0);
    let corner = (cx * cx + cy * cy).max(1.0);
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let q = ((dx * c + dy * s) / half).clamp(-1.0, 1.0);
            let ramp = 1.0 / ratio + (1.0 - 1.0 / ratio) * 0.5 * (q + 1.0);
            let spot = light.hot_spot.map_or(0.0, |hs| {
                let d2 = (x as f64 - hs.center_px.0).powi(2) + (y as f64 - hs.center_px.1).powi(2);
                hs.gain * (-0.5 * d2 / (hs.radius_px * hs.radius_px).max(1e-9)).exp()
            });
            let rr = (dx * dx + dy * dy) / corner;
            let vig = 1.0 - light.vignetting.clamp(0.0, 1.0) * rr * rr;
            out.push((light.level * ramp * (1.0 + spot) * vig) as f32);
        }
    }
    out
}

/// A cheap approximately normal deviate: the sum of four uniforms, centred and scaled.
fn normalish(rng: &mut Stream) -> f32 {
    let b = rng.bits();
    let u = |k: u32| ((b >> (16 * k)) & 0xffff) as f32 * (1.0 / 65536.0);
    (u(0) + u(1) + u(2) + u(3) - 2.0) * 1.732_050_8
}

/// Grey levels of `intensity` (relative to the light) under `light`, with the noise of
/// frame number `frame`, into `out`.
pub fn expose(scene: &Scene, light: &[f32], intensity: &[f32], frame: u64, out: &mut [u8]) {
    let w = scene.width;
    let sensor = &scene.sensor;
    let mut fixed = Stream::new(scene.seed, 0xC01);
    let columns: Vec<f32> = (0..w)
        .map(|_| normalish(&mut fixed) * sensor.column_noise_dn as f32)
        .collect();
    let mut rng = Stream::new(scene.seed ^ 0x5E45_0000, frame);
    let gain = sensor.dn_per_electron.max(0.0) as f32;
    let read = sensor.read_noise_dn.max(0.0) as f32;
    for (i, (o, (&l, &v))) in out.iter_mut().zip(light.iter().zip(intensity)).enumerate() {
        let level = (l * v).max(0.0);
        let shot = (gain * level).sqrt() * normalish(&mut rng);
        let dn = level + shot + read * normalish(&mut rng) + columns[i % w];
        *o = dn.round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::HotSpot;

    #[test]
    fn the_gradient_spans_its_ratio_and_the_hot_spot_is_off_centre() {
        let light = Lighting {
            level: 210.0,
            gradient_ratio: 3.0,
            gradient_angle_deg: 0.0,
            hot_spot: None,
            vignetting: 0.0,
        };
        let f = light_field(&light, 101, 11);
        let (left, right) = (f[5 * 101], f[5 * 101 + 100]);
        assert!((right / left - 3.0).abs() < 0.1, "{left} {right}");
        let spot = Lighting {
            gradient_ratio: 1.0,
            hot_spot: Some(HotSpot {
                center_px: (80.0, 5.0),
                radius_px: 10.0,
                gain: 0.25,
            }),
            ..light
        };
        let f = light_field(&spot, 101, 11);
        let brightest = (0..f.len()).max_by(|&a, &b| f[a].total_cmp(&f[b])).unwrap_or(0);
        assert_eq!(brightest % 101, 80);
    }

    #[test]
    fn shot_noise_grows_with_the_level() {
        let mut scene = Scene::empty(200, 100, 4);
        scene.sensor.read_noise_dn = 0.0;
        scene.sensor.column_noise_dn = 0.0;
        scene.sensor.dn_per_electron = 0.5;
        let spread = |level: f32| {
            let light = vec![level; 200 * 100];
            let ones = vec![1.0f32; 200 * 100];
            let mut out = vec![0u8; 200 * 100];
            expose(&scene, &light, &ones, 1, &mut out);
            let m = out.iter().map(|&v| v as f64).sum::<f64>() / out.len() as f64;
            (out.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / out.len() as f64).sqrt()
        };
        let (dim, bright) = (spread(20.0), spread(180.0));
        // sqrt(0.5 * 20) ~ 3.2 and sqrt(0.5 * 180) ~ 9.5 grey levels.
        assert!(
            (dim - 3.2).abs() < 0.4 && (bright - 9.5).abs() < 0.8,
            "{dim} {bright}"
        );
    }
}
