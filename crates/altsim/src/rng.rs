//! Seeded randomness: SplitMix64 to derive streams from a seed and a label,
//! xoshiro256** for the streams, Box-Muller for normal deviates, and a
//! hashed value-noise lattice for textures.

/// SplitMix64: one 64-bit mix of `x`.
pub fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// A xoshiro256** stream.
#[derive(Debug, Clone)]
pub struct Stream {
    s: [u64; 4],
    spare: Option<f64>,
}

impl Stream {
    /// The stream of `seed` for the purpose `label` (different labels never share draws).
    pub fn new(seed: u64, label: u64) -> Self {
        let mut k = mix(seed ^ mix(label));
        let mut s = [0u64; 4];
        for v in &mut s {
            k = mix(k);
            *v = k | 1;
        }
        Self { s, spare: None }
    }

    /// 64 random bits.
    pub fn bits(&mut self) -> u64 {
        let out = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        out
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.bits() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// A standard normal deviate (Box-Muller, both halves used).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// Smooth value noise in `[-1, 1]` at `(x, y)` on a lattice of spacing 1, from `seed`.
pub fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (ix, iy) = (xf as i64, yf as i64);
    let (fx, fy) = (x - xf, y - yf);
    // Quintic fade: continuous second derivative, so blurred textures stay smooth.
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (u, v) = (fade(fx), fade(fy));
    let at = |i: i64, j: i64| {
        let h = mix(seed ^ mix((i as u64) ^ mix(j as u64 ^ 0x5bd1_e995)));
        (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
    };
    let top = at(ix, iy) * (1.0 - u) + at(ix + 1, iy) * u;
    let bottom = at(ix, iy + 1) * (1.0 - u) + at(ix + 1, iy + 1) * u;
    top * (1.0 - v) + bottom * v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_repeat_and_differ_by_label() {
        let (mut a, mut b, mut c) = (Stream::new(7, 1), Stream::new(7, 1), Stream::new(7, 2));
        let xs: Vec<u64> = (0..8).map(|_| a.bits()).collect();
        let ys: Vec<u64> = (0..8).map(|_| b.bits()).collect();
        let zs: Vec<u64> = (0..8).map(|_| c.bits()).collect();
        assert_eq!(xs, ys);
        assert_ne!(xs, zs);
    }

    #[test]
    fn normals_have_unit_variance() {
        let mut s = Stream::new(3, 0);
        let n = 20_000;
        let v: Vec<f64> = (0..n).map(|_| s.normal()).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|z| (z - mean) * (z - mean)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
    }

    #[test]
    fn value_noise_is_bounded_and_continuous() {
        let mut last = value_noise(9, 0.0, 0.3);
        for i in 1..2000 {
            let v = value_noise(9, i as f64 * 0.01, 0.3);
            assert!((-1.0..=1.0).contains(&v));
            assert!((v - last).abs() < 0.05, "jump at {i}");
            last = v;
        }
    }
}
