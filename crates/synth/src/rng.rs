//! The crate's own small seeded random source and value noise.
//!
//! Everything random in a scene comes from here, so a seed fixes every byte.
//! The generators use only integer arithmetic and IEEE-exact float
//! operations, so the same seed gives the same numbers everywhere.

/// SplitMix64: a tiny, fast, well-mixed generator; one `u64` of state.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator whose whole future is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// A generator for a named sub-stream, so adding draws to one part of a
    /// scene does not shift the numbers of another part.
    pub fn stream(seed: u64, stream: u64) -> Self {
        Self::new(mix64(seed ^ mix64(stream.wrapping_add(0x9E37_79B9_7F4A_7C15))))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.state)
    }

    /// A uniform number in [0, 1).
    pub fn f64(&mut self) -> f64 {
        // 53 random bits scaled into [0, 1): exact in f64.
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform number in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    /// A uniform integer in [0, n); 0 when n is 0.
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            return 0;
        }
        // Multiply-shift keeps it unbiased enough for scene layout and avoids a division.
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    /// An approximately standard normal number (sum of 12 uniforms minus 6),
    /// which needs no transcendental functions and so is the same on every platform.
    pub fn normal(&mut self) -> f64 {
        let mut s = 0.0;
        for _ in 0..12 {
            s += self.f64();
        }
        s - 6.0
    }
}

/// The SplitMix64 finaliser: a bijective 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hash of a lattice point into [-1, 1], for value noise.
fn lattice(seed: u64, x: i64, y: i64) -> f32 {
    let h = mix64(
        seed ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
    );
    // Top 24 bits as a uniform in [-1, 1].
    ((h >> 40) as f32) * (2.0 / (1u64 << 24) as f32) - 1.0
}

/// `x.floor()` as an integer without a libm call (NaN gives 0), for the hot noise loop.
#[inline]
fn floor_i64(x: f32) -> i64 {
    let i = x as i64;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// Smooth value noise in [-1, 1] at (x, y) in lattice units: random values on
/// the integer lattice, blended with a smoothstep so it has no creases.
pub fn value_noise(seed: u64, x: f32, y: f32) -> f32 {
    let (ix, iy) = (floor_i64(x), floor_i64(y));
    let (fx, fy) = (ix as f32, iy as f32);
    let tx = x - fx;
    let ty = y - fy;
    let sx = tx * tx * (3.0 - 2.0 * tx);
    let sy = ty * ty * (3.0 - 2.0 * ty);
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_numbers_and_streams_differ() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<u64> = (0..8).map(|_| a.next_u64()).collect();
        let ys: Vec<u64> = (0..8).map(|_| b.next_u64()).collect();
        assert_eq!(xs, ys);
        let mut s1 = Rng::stream(7, 1);
        let mut s2 = Rng::stream(7, 2);
        assert_ne!(s1.next_u64(), s2.next_u64());
    }

    #[test]
    fn uniform_and_normal_have_the_right_moments() {
        let mut r = Rng::new(42);
        let n = 20_000;
        let mut sum = 0.0;
        let mut sum_n = 0.0;
        let mut sum_n2 = 0.0;
        for _ in 0..n {
            let u = r.f64();
            assert!((0.0..1.0).contains(&u));
            sum += u;
            let g = r.normal();
            sum_n += g;
            sum_n2 += g * g;
        }
        let n = n as f64;
        assert!((sum / n - 0.5).abs() < 0.01);
        assert!((sum_n / n).abs() < 0.03);
        assert!((sum_n2 / n - 1.0).abs() < 0.05);
        for _ in 0..1000 {
            assert!(r.below(5) < 5);
        }
        assert_eq!(r.below(0), 0);
    }

    #[test]
    fn value_noise_is_bounded_continuous_and_matches_the_lattice() {
        let mut max_step = 0.0f32;
        let mut prev = value_noise(3, 0.0, 0.5);
        for i in 1..2000 {
            let x = i as f32 * 0.01;
            let v = value_noise(3, x, 0.5);
            assert!((-1.0..=1.0).contains(&v));
            max_step = max_step.max((v - prev).abs());
            prev = v;
        }
        assert!(max_step < 0.05, "noise jumps by {max_step}");
        assert_eq!(value_noise(3, 2.0, 5.0), lattice(3, 2, 5));
        assert_eq!(value_noise(3, -2.0, -5.0), lattice(3, -2, -5));
        for v in [-3.5f32, -3.0, -0.25, 0.0, 0.75, 7.0] {
            assert_eq!(floor_i64(v), v.floor() as i64);
        }
        assert_ne!(value_noise(3, 2.0, 5.0), value_noise(4, 2.0, 5.0));
    }
}
