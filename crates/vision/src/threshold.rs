//! Adaptive mean threshold (the paper's Eq. 6), bit-identical to OpenCV's
//! `adaptiveThreshold(ADAPTIVE_THRESH_MEAN_C, THRESH_BINARY)`.
//!
//! For every pixel the mean of the `block x block` window around it is taken
//! with a replicated border and rounded to the nearest integer; the pixel
//! becomes 255 when `src > mean - ceil(param1)` and 0 otherwise. The window
//! sums are running sums (one column pass, one row pass), so the cost does not
//! depend on the block size. This module also owns [`BoxSums`], a padded
//! integral image that answers window sums for many block sizes at once.

use crate::{ImageView, VisionError};

/// The largest block size accepted: window sums must fit in `u32`.
pub const MAX_BLOCK: usize = 2047;

/// Checks that a block size is odd, at least 3 and at most [`MAX_BLOCK`].
///
/// # Errors
/// [`VisionError::InvalidParameter`] naming the rule broken.
pub fn check_block(block: usize) -> Result<(), VisionError> {
    if block < 3 || block.is_multiple_of(2) || block > MAX_BLOCK {
        return Err(VisionError::InvalidParameter {
            what: format!("block size {block}: must be odd, at least 3 and at most {MAX_BLOCK}"),
        });
    }
    Ok(())
}

/// `ceil(param1)` clamped to the range where it still changes the answer.
///
/// Beyond +-256 every pixel is 255 (or 0) anyway, and clamping keeps the
/// integer comparison free of overflow. A NaN is refused by the callers.
fn int_delta(param1: f64) -> i64 {
    param1.ceil().clamp(-256.0, 256.0) as i64
}

/// Per source value `v`, the bound `T[v]` with `dst = 255 <=> 2 * sum < T[v]`.
///
/// `src > round(sum / n) - d` with `round(q) = floor((2 sum + n) / 2n)` is the
/// same as `2 sum < n (2 (v + d) - 1)`; no division is needed per pixel.
/// The bound is clamped into `u32` (sums are at most `255 n < 2^31`).
fn bound_table(n: u64, idelta: i64) -> [u32; 256] {
    let mut t = [0u32; 256];
    for (v, slot) in t.iter_mut().enumerate() {
        let bound = n as i64 * (2 * (v as i64 + idelta) - 1);
        *slot = bound.clamp(0, u32::MAX as i64) as u32;
    }
    t
}

fn check_param1(param1: f64) -> Result<(), VisionError> {
    if param1.is_nan() {
        return Err(VisionError::InvalidParameter {
            what: "param1 is NaN".into(),
        });
    }
    Ok(())
}

/// Reusable scratch for [`adaptive_threshold_into`]: column sums and row prefixes.
///
/// Keeping one of these across calls makes the threshold allocation-free.
#[derive(Debug, Default, Clone)]
pub struct Thresholder {
    cols: Vec<u32>,
    prefix: Vec<u32>,
}

impl Thresholder {
    /// Empty scratch; it grows on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Thresholds `src` into `out` (packed, `width * height` bytes, 0 or 255).
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] for an even, too small or too large
    /// block, a NaN `param1`, or an `out` of the wrong length.
    pub fn apply_into(
        &mut self,
        src: &ImageView,
        block: usize,
        param1: f64,
        out: &mut [u8],
    ) -> Result<(), VisionError> {
        check_block(block)?;
        check_param1(param1)?;
        let (w, h) = (src.width(), src.height());
        if out.len() != w * h {
            return Err(VisionError::InvalidParameter {
                what: format!(
                    "output buffer has {} bytes, the image {w}x{h} needs {}",
                    out.len(),
                    w * h
                ),
            });
        }
        if w == 0 || h == 0 {
            return Ok(());
        }
        self.fill(src, block, param1, out, simd_ok(block));
        Ok(())
    }

    /// The threshold proper, on checked arguments; `simd` picks the AVX-512 row kernels.
    fn fill(&mut self, src: &ImageView, block: usize, param1: f64, out: &mut [u8], simd: bool) {
        let (w, h) = (src.width(), src.height());
        let r = block / 2;
        let n = (block * block) as u64;
        let idelta = int_delta(param1);
        let table = bound_table(n, idelta);
        let clamp_row = |y: isize| src.row(y.clamp(0, h as isize - 1) as usize);

        // Column sums over rows -r..=r around row 0, border replicated, with `r`
        // replicated columns on each side so that every window is a plain run.
        let padded = w + 2 * r;
        self.cols.clear();
        self.cols.resize(padded, 0);
        for dy in -(r as isize)..=(r as isize) {
            for (c, &v) in self.cols[r..r + w].iter_mut().zip(clamp_row(dy)) {
                *c += v as u32;
            }
        }
        self.prefix.clear();
        self.prefix.resize(padded + 1, 0);
        for y in 0..h {
            if y > 0 {
                let add = clamp_row((y + r) as isize);
                let sub = clamp_row(y as isize - 1 - r as isize);
                slide_columns(&mut self.cols[r..r + w], add, sub, simd);
            }
            let (first, last) = (self.cols[r], self.cols[r + w - 1]);
            self.cols[..r].fill(first);
            self.cols[r + w..].fill(last);
            prefix_sums(&self.cols, &mut self.prefix, simd);
            let dst = &mut out[y * w..(y + 1) * w];
            compare_row(&self.prefix, block, src.row(y), n, idelta, &table, dst, simd);
        }
    }
}

/// True when the AVX-512 row kernels can serve this block on this CPU.
fn simd_ok(block: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        block <= crate::threshold_avx512::MAX_SIMD_BLOCK && std::arch::is_x86_feature_detected!("avx512bw")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = block;
        false
    }
}

/// `cols[i] += add[i] - sub[i]`.
fn slide_columns(cols: &mut [u32], add: &[u8], sub: &[u8], simd: bool) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: `simd` comes from `simd_ok`, which checked AVX-512BW; rows are `w` long.
        return unsafe { crate::threshold_avx512::slide_columns(cols, add, sub) };
    }
    let _ = simd;
    for ((c, &a), &s) in cols.iter_mut().zip(add).zip(sub) {
        *c = *c + a as u32 - s as u32;
    }
}

/// `pre[0] = 0`, `pre[k + 1] = pre[k] + cols[k]`, with the AVX-512 scan when `simd`
/// (which the caller sets only on a CPU that has AVX-512BW).
///
/// Wrapping: only differences of prefixes are used, and a window sum (at
/// most 255 * MAX_BLOCK^2) always fits in u32.
#[inline(always)]
pub(crate) fn prefix_sums(cols: &[u32], pre: &mut [u32], simd: bool) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: `simd` is set only where AVX-512BW was detected; `pre` is one longer than `cols`.
        return unsafe { crate::threshold_avx512::prefix_sums(cols, pre) };
    }
    let _ = simd;
    let mut acc = 0u32;
    pre[0] = 0;
    for (p, &c) in pre[1..].iter_mut().zip(cols) {
        acc = acc.wrapping_add(c);
        *p = acc;
    }
}

/// One output row: 255 where `2 * window sum < table[v]`, i.e. `v > round(mean) - d`.
#[allow(clippy::too_many_arguments)] // the row kernel's inputs, each one used
fn compare_row(
    pre: &[u32],
    block: usize,
    row: &[u8],
    n: u64,
    idelta: i64,
    table: &[u32; 256],
    dst: &mut [u8],
    simd: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // Exact in i32 lanes for blocks up to MAX_SIMD_BLOCK (see threshold_avx512).
        let (two_n, bias) = ((2 * n) as i32, (n as i64 * (2 * idelta - 1)) as i32);
        // SAFETY: AVX-512BW and the block limit checked by `simd_ok`; `pre` holds
        // `w + block` entries and the row `w` pixels.
        return unsafe { crate::threshold_avx512::compare_row(pre, block, row, two_n, bias, dst) };
    }
    let _ = (simd, n, idelta);
    let w = dst.len();
    let hi = &pre[block..block + w];
    let lo = &pre[..w];
    for (((d, &v), &a), &b) in dst.iter_mut().zip(row).zip(hi).zip(lo) {
        let twice = 2 * a.wrapping_sub(b);
        *d = if twice < table[v as usize] { 255 } else { 0 };
    }
}

/// Adaptive mean threshold of `src` into `out` (packed, `width * height` bytes).
///
/// `out[y * width + x]` is 255 when the pixel is brighter than the rounded
/// mean of its `block x block` window (border replicated) minus
/// `ceil(param1)`, else 0: OpenCV's `ADAPTIVE_THRESH_MEAN_C`,
/// `THRESH_BINARY`, bit for bit. Allocates two rows of scratch; use
/// [`Thresholder`] to reuse them.
///
/// # Errors
/// [`VisionError::InvalidParameter`] for an even block, a block below 3 or
/// above [`MAX_BLOCK`], a NaN `param1`, or an `out` of the wrong length.
pub fn adaptive_threshold_into(
    src: &ImageView,
    block: usize,
    param1: f64,
    out: &mut [u8],
) -> Result<(), VisionError> {
    Thresholder::new().apply_into(src, block, param1, out)
}

/// As [`adaptive_threshold_into`], returning a new packed buffer.
///
/// # Errors
/// As [`adaptive_threshold_into`].
pub fn adaptive_threshold(src: &ImageView, block: usize, param1: f64) -> Result<Vec<u8>, VisionError> {
    let mut out = vec![0u8; src.width() * src.height()];
    adaptive_threshold_into(src, block, param1, &mut out)?;
    Ok(out)
}

/// An integral image of a view padded by replication, for window sums of
/// any block size up to `2 * pad + 1` in O(1) each.
///
/// The detector thresholds one (downscaled) frame at many block sizes; one
/// integral image serves all of them.
#[derive(Debug, Default, Clone)]
pub struct BoxSums {
    pad: usize,
    width: usize,
    height: usize,
    /// `(width + 2 pad + 1) x (height + 2 pad + 1)` running sums.
    sums: Vec<u32>,
}

impl BoxSums {
    /// Empty sums; call [`BoxSums::build`] before use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds the sums of `src` for blocks up to `2 * pad + 1` (reusing memory).
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] when the padded sums would overflow `u32`.
    pub fn build(&mut self, src: &ImageView, pad: usize) -> Result<(), VisionError> {
        let (w, h) = (src.width(), src.height());
        let pw = w + 2 * pad;
        let ph = h + 2 * pad;
        if (pw as u64) * (ph as u64) * 255 > u32::MAX as u64 {
            return Err(VisionError::InvalidParameter {
                what: format!("image {w}x{h} with padding {pad} is too large for 32-bit sums"),
            });
        }
        self.pad = pad;
        self.width = w;
        self.height = h;
        let stride = pw + 1;
        self.sums.clear();
        self.sums.resize(stride * (ph + 1), 0);
        if w == 0 || h == 0 {
            return Ok(());
        }
        for py in 0..ph {
            let sy = py.saturating_sub(pad).min(h - 1);
            let row = src.row(sy);
            let mut acc = 0u32;
            let (above, here) = self.sums.split_at_mut((py + 1) * stride);
            let above = &above[py * stride..];
            for px in 0..pw {
                let sx = px.saturating_sub(pad).min(w - 1);
                acc += row[sx] as u32;
                here[px + 1] = above[px + 1] + acc;
            }
        }
        Ok(())
    }

    /// Sum of the `block x block` window centred on (x, y), border replicated.
    ///
    /// The caller keeps `x < width`, `y < height` and `block <= 2 pad + 1`, odd.
    #[inline]
    pub fn window(&self, x: usize, y: usize, block: usize) -> u32 {
        let r = block / 2;
        let stride = self.width + 2 * self.pad + 1;
        let (x0, y0) = (x + self.pad - r, y + self.pad - r);
        let (x1, y1) = (x0 + block, y0 + block);
        self.sums[y1 * stride + x1] + self.sums[y0 * stride + x0]
            - self.sums[y0 * stride + x1]
            - self.sums[y1 * stride + x0]
    }

    /// Adaptive threshold of the view these sums were built from, into `out`.
    ///
    /// Same rule and output as [`adaptive_threshold_into`].
    ///
    /// # Errors
    /// As [`adaptive_threshold_into`], and when `block > 2 pad + 1`.
    pub fn threshold_into(
        &self,
        src: &ImageView,
        block: usize,
        param1: f64,
        out: &mut [u8],
    ) -> Result<(), VisionError> {
        check_block(block)?;
        check_param1(param1)?;
        let (w, h) = (self.width, self.height);
        if block > 2 * self.pad + 1 || src.width() != w || src.height() != h {
            return Err(VisionError::InvalidParameter {
                what: format!(
                    "block {block} on a {}x{} view: sums were built for {w}x{h} and blocks up to {}",
                    src.width(),
                    src.height(),
                    2 * self.pad + 1
                ),
            });
        }
        if out.len() != w * h {
            return Err(VisionError::InvalidParameter {
                what: format!(
                    "output buffer has {} bytes, the image {w}x{h} needs {}",
                    out.len(),
                    w * h
                ),
            });
        }
        let table = bound_table((block * block) as u64, int_delta(param1));
        let stride = w + 2 * self.pad + 1;
        let off = self.pad - block / 2;
        for y in 0..h {
            let (y0, y1) = (y + off, y + off + block);
            let top = &self.sums[y0 * stride + off..y0 * stride + off + block + w];
            let bottom = &self.sums[y1 * stride + off..y1 * stride + off + block + w];
            let row = src.row(y);
            let dst = &mut out[y * w..(y + 1) * w];
            for (x, (d, &v)) in dst.iter_mut().zip(row).enumerate() {
                let s = bottom[x + block] + top[x] - top[x + block] - bottom[x];
                *d = if 2 * s < table[v as usize] { 255 } else { 0 };
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The definition, written out naively: O(b^2) per pixel, exact division.
    fn naive(src: &ImageView, block: usize, param1: f64) -> Vec<u8> {
        let (w, h) = (src.width() as isize, src.height() as isize);
        let r = (block / 2) as isize;
        let n = (block * block) as i64;
        let d = param1.ceil() as i64;
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let mut s = 0i64;
                for dy in -r..=r {
                    for dx in -r..=r {
                        let px = (x + dx).clamp(0, w - 1) as usize;
                        let py = (y + dy).clamp(0, h - 1) as usize;
                        s += src.row(py)[px] as i64;
                    }
                }
                let mean = (2 * s + n) / (2 * n);
                let v = src.row(y as usize)[x as usize] as i64;
                out.push(if v > mean - d { 255 } else { 0 });
            }
        }
        out
    }

    #[test]
    fn literal_matrix() {
        // 3x3 window on a 4x3 image; centre pixel (1,1) = 50, window mean of
        // 10,10,10 / 10,50,10 / 10,10,10 is 14.4 -> 14; 50 > 14 - 5.
        let px = [10, 10, 10, 10, 10, 50, 10, 10, 10, 10, 10, 10u8];
        let v = ImageView::packed(&px, 4, 3).expect("fits");
        let out = adaptive_threshold(&v, 3, 5.0).expect("valid");
        assert_eq!(out[5], 255);
        // A flat neighbour: 10 > mean(=10..14) - 5 holds too.
        assert_eq!(out[0], 255);
        // With param1 = -5 flat pixels (10 > 15 false) become 0, the bright one stays.
        let out = adaptive_threshold(&v, 3, -5.0).expect("valid");
        assert_eq!(out, vec![0, 0, 0, 0, 0, 255, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn bad_blocks_and_buffers_are_errors() {
        let px = [0u8; 16];
        let v = ImageView::packed(&px, 4, 4).expect("fits");
        for b in [0, 1, 2, 4, MAX_BLOCK + 2] {
            assert!(adaptive_threshold(&v, b, 5.0).is_err(), "block {b}");
        }
        assert!(adaptive_threshold(&v, 3, f64::NAN).is_err());
        let mut short = [0u8; 15];
        assert!(adaptive_threshold_into(&v, 3, 5.0, &mut short).is_err());
    }

    #[test]
    fn strided_sub_view_matches_a_packed_copy() {
        let data: Vec<u8> = (0..40 * 30).map(|i| ((i * 37) % 251) as u8).collect();
        let v = ImageView::packed(&data, 40, 30).expect("fits");
        let roi = v.sub(5, 4, 23, 17).expect("inside");
        let packed: Vec<u8> = roi.rows().flatten().copied().collect();
        let pv = ImageView::packed(&packed, 23, 17).expect("fits");
        assert_eq!(
            adaptive_threshold(&roi, 7, 2.5).expect("ok"),
            adaptive_threshold(&pv, 7, 2.5).expect("ok")
        );
    }

    proptest! {
        #[test]
        fn simd_rows_equal_the_portable_rows(
            w in 1usize..200, h in 1usize..12, pad in 0usize..40, seed in any::<u64>(),
            half in 1usize..120, param1 in -300.0f64..300.0,
        ) {
            if !simd_ok(2 * half + 1) {
                return Ok(());
            }
            let stride = w + pad;
            let mut state = seed | 1;
            let data: Vec<u8> = (0..(h - 1) * stride + w).map(|_| {
                state ^= state << 13; state ^= state >> 7; state ^= state << 17;
                (state >> 24) as u8
            }).collect();
            let v = ImageView::new(&data, w, h, stride).expect("fits");
            let block = 2 * half + 1;
            let (mut a, mut b) = (vec![7u8; w * h], vec![9u8; w * h]);
            let mut t = Thresholder::new();
            t.fill(&v, block, param1, &mut a, true);
            t.fill(&v, block, param1, &mut b, false);
            prop_assert_eq!(a, b);
        }

        #[test]
        fn matches_naive_reference(
            w in 1usize..40, h in 1usize..40, seed in any::<u64>(),
            half in 1usize..30, param1 in -20.0f64..20.0, smooth in any::<bool>(),
        ) {
            let mut state = seed | 1;
            let mut data: Vec<u8> = (0..w * h).map(|_| {
                state ^= state << 13; state ^= state >> 7; state ^= state << 17;
                (state >> 24) as u8
            }).collect();
            if smooth {
                // Smooth data gives many near-ties between pixel and mean.
                for i in 1..data.len() { data[i] = ((data[i] as u16 + 3 * data[i - 1] as u16) / 4) as u8; }
            }
            let v = ImageView::packed(&data, w, h).expect("fits");
            let block = 2 * half + 1;
            let want = naive(&v, block, param1);
            prop_assert_eq!(&adaptive_threshold(&v, block, param1).expect("ok"), &want);
            let mut sums = BoxSums::new();
            sums.build(&v, half + 2).expect("small");
            let mut out = vec![0u8; w * h];
            sums.threshold_into(&v, block, param1, &mut out).expect("ok");
            prop_assert_eq!(&out, &want);
        }
    }
}
