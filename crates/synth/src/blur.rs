//! Defocus blur: three passes of an extended box filter per axis, a close
//! Gaussian whose cost does not grow with the radius and whose width varies
//! continuously with sigma (so focus curves have no steps).

/// One extended box: radius `r` plus weight `alpha` on the two taps just outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BoxKernel {
    pub r: usize,
    pub alpha: f32,
}

impl BoxKernel {
    /// The box that, applied three times, has variance `sigma^2`.
    pub fn for_sigma(sigma: f64) -> BoxKernel {
        let var1 = (sigma * sigma / 3.0).max(0.0);
        // Largest plain box whose variance r(r+1)/3 does not exceed var1.
        let mut r = (((1.0 + 12.0 * var1).sqrt() - 1.0) / 2.0).floor().max(0.0) as usize;
        while (r * (r + 1)) as f64 / 3.0 > var1 && r > 0 {
            r -= 1;
        }
        let rf = r as f64;
        let num = (2.0 * rf + 1.0) * var1 - rf * (rf + 1.0) * (2.0 * rf + 1.0) / 3.0;
        let den = 2.0 * (rf + 1.0).powi(2) - 2.0 * var1;
        let alpha = if den > 0.0 {
            (num / den).clamp(0.0, 1.0)
        } else {
            0.0
        };
        BoxKernel {
            r,
            alpha: alpha as f32,
        }
    }

    /// The kernel's variance.
    #[cfg(test)]
    pub fn variance(&self) -> f64 {
        let r = self.r as f64;
        let a = f64::from(self.alpha);
        (r * (r + 1.0) * (2.0 * r + 1.0) / 3.0 + 2.0 * a * (r + 1.0).powi(2)) / (2.0 * r + 1.0 + 2.0 * a)
    }
}

/// Rows blurred together in one horizontal strip (one SIMD-friendly lane each).
const LANES: usize = 8;

/// Reusable buffers for [`gaussian`].
#[derive(Debug, Default, Clone)]
pub(crate) struct Scratch {
    tmp: Vec<f32>,
    strip_a: Vec<[f32; LANES]>,
    strip_b: Vec<[f32; LANES]>,
    acc: Vec<f32>,
}

/// Blurs `src` (w x h, row-major) with a Gaussian-like kernel of `sigma` px
/// into `dst`, with replicated borders.
pub(crate) fn gaussian(src: &[f32], w: usize, h: usize, sigma: f64, dst: &mut Vec<f32>, s: &mut Scratch) {
    let n = w * h;
    dst.clear();
    dst.extend_from_slice(&src[..n.min(src.len())]);
    dst.resize(n, 1.0);
    if sigma < 0.05 || w == 0 || h == 0 {
        return;
    }
    let k = BoxKernel::for_sigma(sigma);
    horizontal(dst, w, h, k, s);
    s.tmp.resize(n, 0.0);
    for _ in 0..3 {
        vertical(dst, &mut s.tmp, w, h, k, &mut s.acc);
        std::mem::swap(dst, &mut s.tmp);
    }
}

/// Three horizontal passes, in place, on strips of [`LANES`] rows stored
/// interleaved so the running sums of all rows advance together.
fn horizontal(img: &mut [f32], w: usize, h: usize, k: BoxKernel, s: &mut Scratch) {
    let p = k.r + 1;
    let len = w + 2 * p;
    s.strip_a.resize(len, [0.0; LANES]);
    s.strip_b.resize(len, [0.0; LANES]);
    let norm = (1.0 / (2.0 * k.r as f64 + 1.0 + 2.0 * f64::from(k.alpha))) as f32;
    let alpha = k.alpha;
    for y0 in (0..h).step_by(LANES) {
        let rows = LANES.min(h - y0);
        // Gather: lanes past the image's last row repeat it and are not written back.
        for l in 0..LANES {
            let y = y0 + l.min(rows - 1);
            for (x, v) in img[y * w..(y + 1) * w].iter().enumerate() {
                s.strip_a[p + x][l] = *v;
            }
        }
        for _ in 0..3 {
            let first = s.strip_a[p];
            let last = s.strip_a[p + w - 1];
            s.strip_a[..p].fill(first);
            s.strip_a[p + w..].fill(last);
            let (src, dst) = (&s.strip_a, &mut s.strip_b);
            let mut sum = [0.0f32; LANES];
            for v in &src[p - k.r..=p + k.r] {
                for l in 0..LANES {
                    sum[l] += v[l];
                }
            }
            for x in 0..w {
                let c = x + p;
                let (lo, hi, leave) = (src[c - k.r - 1], src[c + k.r + 1], src[c - k.r]);
                let o = &mut dst[c];
                for l in 0..LANES {
                    o[l] = (sum[l] + alpha * (lo[l] + hi[l])) * norm;
                    sum[l] += hi[l] - leave[l];
                }
            }
            std::mem::swap(&mut s.strip_a, &mut s.strip_b);
        }
        for l in 0..rows {
            let y = y0 + l;
            for (x, v) in img[y * w..(y + 1) * w].iter_mut().enumerate() {
                *v = s.strip_a[p + x][l];
            }
        }
    }
}

fn vertical(src: &[f32], dst: &mut [f32], w: usize, h: usize, k: BoxKernel, acc: &mut Vec<f32>) {
    let row = |y: isize| -> &[f32] {
        let y = y.clamp(0, h as isize - 1) as usize;
        &src[y * w..(y + 1) * w]
    };
    let r = k.r as isize;
    let norm = (1.0 / (2.0 * k.r as f64 + 1.0 + 2.0 * f64::from(k.alpha))) as f32;
    let alpha = k.alpha;
    acc.clear();
    acc.resize(w, 0.0);
    for j in -r..=r {
        for (a, &v) in acc.iter_mut().zip(row(j)) {
            *a += v;
        }
    }
    for y in 0..h as isize {
        let above = row(y - r - 1);
        let below = row(y + r + 1);
        let leaving = row(y - r);
        let out = &mut dst[y as usize * w..(y as usize + 1) * w];
        // One sweep per row: emit, then slide the window; zipped slices let it vectorise.
        for ((((o, a), &up), &down), &gone) in out
            .iter_mut()
            .zip(acc.iter_mut())
            .zip(above)
            .zip(below)
            .zip(leaving)
        {
            *o = (*a + alpha * (up + down)) * norm;
            *a += down - gone;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_variance_matches_sigma_continuously() {
        let mut prev = BoxKernel::for_sigma(0.1).variance();
        for i in 1..400 {
            let sigma = 0.1 + i as f64 * 0.1;
            let k = BoxKernel::for_sigma(sigma);
            let v = 3.0 * k.variance();
            assert!(
                (v - sigma * sigma).abs() < 1e-6 * sigma * sigma + 1e-9,
                "sigma {sigma}: var {v}"
            );
            assert!(k.variance() >= prev);
            prev = k.variance();
        }
    }

    /// The blur against a naive 1-D reference: three extended boxes, replicated border.
    #[test]
    fn blur_matches_a_naive_reference_and_keeps_mass() {
        let (w, h) = (37, 23);
        let src: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 97) as f32 / 97.0).collect();
        for sigma in [0.7, 2.3, 6.0, 30.0] {
            let k = BoxKernel::for_sigma(sigma);
            let naive_1d = |line: &[f32]| -> Vec<f32> {
                let n = line.len() as isize;
                let at = |i: isize| f64::from(line[i.clamp(0, n - 1) as usize]);
                let r = k.r as isize;
                let a = f64::from(k.alpha);
                let norm = 2.0 * k.r as f64 + 1.0 + 2.0 * a;
                (0..n)
                    .map(|i| {
                        let inner: f64 = (-r..=r).map(|j| at(i + j)).sum();
                        ((inner + a * (at(i - r - 1) + at(i + r + 1))) / norm) as f32
                    })
                    .collect()
            };
            let mut img = src.clone();
            for _ in 0..3 {
                for y in 0..h {
                    let out = naive_1d(&img[y * w..(y + 1) * w]);
                    img[y * w..(y + 1) * w].copy_from_slice(&out);
                }
            }
            for _ in 0..3 {
                for x in 0..w {
                    let col: Vec<f32> = (0..h).map(|y| img[y * w + x]).collect();
                    for (y, v) in naive_1d(&col).into_iter().enumerate() {
                        img[y * w + x] = v;
                    }
                }
            }
            let mut got = Vec::new();
            gaussian(&src, w, h, sigma, &mut got, &mut Scratch::default());
            for (g, e) in got.iter().zip(&img) {
                assert!((g - e).abs() < 1e-4, "sigma {sigma}: {g} vs {e}");
            }
        }
        let flat = vec![0.5f32; w * h];
        let mut got = Vec::new();
        gaussian(&flat, w, h, 4.0, &mut got, &mut Scratch::default());
        assert!(got.iter().all(|&v| (v - 0.5).abs() < 1e-5));
    }
}
