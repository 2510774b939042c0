//! AVX-512BW versions of the two focus sums the autofocus calls most:
//! Brenner's squared differences and the pixel sums behind the normalised
//! variance (and every NCC window).
//!
//! The compiler's own vectorisation of the portable loops widens through
//! 16-bit lanes one byte group at a time; written out, a row of 64 pixels is
//! one load, an unsigned absolute difference, two unpacks and two
//! `vpmaddwd` squaring-adds, and a plain sum is one `vpsadbw`. The results
//! are exact integers, the same as the portable code's on every input
//! (the tests below compare the two).
//!
//! Callers check `is_x86_feature_detected!("avx512bw")` first.

use std::arch::x86_64::*;

use crate::ImageView;

/// 64-byte groups whose squared terms an `i32` lane can add before it must be
/// widened: each group adds at most `4 * 255^2 = 260100` to a lane. Lanes
/// are widened after whole rows, so rows may be at most [`MAX_WIDTH`] wide.
const FLUSH_GROUPS: usize = 8000;

/// Widest row these kernels take (one row must not overflow a lane); the
/// callers use the portable code beyond it.
pub(crate) const MAX_WIDTH: usize = 64 * FLUSH_GROUPS;

/// Lanes of `0..len` that a 64-byte group starting at `x` covers.
#[inline(always)]
fn tail_mask(len: usize, x: usize) -> __mmask64 {
    let left = len - x;
    if left >= 64 {
        u64::MAX
    } else {
        (1u64 << left) - 1
    }
}

/// Squared terms gathered in two `i32` accumulators (two chains, so that
/// consecutive groups do not wait on each other) and widened into `u64`.
struct SquareSums {
    wide: __m512i,
    acc: [__m512i; 2],
}

impl SquareSums {
    #[inline]
    #[target_feature(enable = "avx512bw")]
    fn new() -> Self {
        Self {
            wide: _mm512_setzero_si512(),
            acc: [_mm512_setzero_si512(); 2],
        }
    }

    /// Adds the `i32` lanes (all non-negative) into the `u64` lanes and clears them.
    #[inline]
    #[target_feature(enable = "avx512bw")]
    fn flush(&mut self) {
        for a in &mut self.acc {
            let lo = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(*a));
            let hi = _mm512_cvtepu32_epi64(_mm512_extracti64x4_epi64::<1>(*a));
            self.wide = _mm512_add_epi64(self.wide, _mm512_add_epi64(lo, hi));
            *a = _mm512_setzero_si512();
        }
    }

    /// Everything added so far.
    #[inline]
    #[target_feature(enable = "avx512bw")]
    fn total(mut self) -> u64 {
        self.flush();
        _mm512_reduce_add_epi64(self.wide) as u64
    }
}

/// `sum (a - b)^2` over 64 lanes of bytes, added into `acc` as 16 `i32` lanes.
#[inline]
#[target_feature(enable = "avx512bw")]
fn add_sq_diff(acc: __m512i, a: __m512i, b: __m512i) -> __m512i {
    let zero = _mm512_setzero_si512();
    let d = _mm512_or_si512(_mm512_subs_epu8(a, b), _mm512_subs_epu8(b, a));
    let lo = _mm512_unpacklo_epi8(d, zero);
    let hi = _mm512_unpackhi_epi8(d, zero);
    _mm512_add_epi32(
        acc,
        _mm512_add_epi32(_mm512_madd_epi16(lo, lo), _mm512_madd_epi16(hi, hi)),
    )
}

/// Brenner's sum `sum_y sum_{x < w-2} (f(x+2, y) - f(x, y))^2`, exact.
///
/// # Safety
/// The CPU must support AVX-512BW; the view is at most [`MAX_WIDTH`] wide.
#[target_feature(enable = "avx512bw")]
pub(crate) unsafe fn brenner(view: &ImageView) -> u64 {
    let (w, h) = (view.width(), view.height());
    if w < 3 {
        return 0;
    }
    let n = w - 2;
    // Whole groups per row, and how many rows fit one flush of the i32 lanes.
    let per_row = n.div_ceil(64);
    let rows_per_flush = (FLUSH_GROUPS / per_row).max(1);
    let mut sq = SquareSums::new();
    for y in 0..h {
        let p = view.row(y).as_ptr();
        let mut x = 0;
        // Two groups at a time into two accumulators, then the rest masked.
        while x + 128 <= n {
            // SAFETY: bytes x..x+130 lie inside the row (`x + 128 <= n = w - 2`).
            let (a0, b0, a1, b1) = unsafe {
                (
                    _mm512_loadu_si512(p.add(x + 2) as *const __m512i),
                    _mm512_loadu_si512(p.add(x) as *const __m512i),
                    _mm512_loadu_si512(p.add(x + 66) as *const __m512i),
                    _mm512_loadu_si512(p.add(x + 64) as *const __m512i),
                )
            };
            sq.acc[0] = add_sq_diff(sq.acc[0], a0, b0);
            sq.acc[1] = add_sq_diff(sq.acc[1], a1, b1);
            x += 128;
        }
        while x < n {
            let m = tail_mask(n, x);
            // SAFETY: the mask keeps both loads inside the row: lanes x..x+64 of `row[..n]`
            // and of `row[2..]`, and `n + 2 == row.len()`.
            let (a, b) = unsafe {
                (
                    _mm512_maskz_loadu_epi8(m, p.add(x + 2) as *const i8),
                    _mm512_maskz_loadu_epi8(m, p.add(x) as *const i8),
                )
            };
            sq.acc[0] = add_sq_diff(sq.acc[0], a, b);
            x += 64;
        }
        if (y + 1) % rows_per_flush == 0 {
            sq.flush();
        }
    }
    sq.total()
}

/// `(sum f, sum f^2)` over every pixel of the view, exact.
///
/// # Safety
/// The CPU must support AVX-512BW; the view is at most [`MAX_WIDTH`] wide.
#[target_feature(enable = "avx512bw")]
pub(crate) unsafe fn pixel_sums(view: &ImageView) -> (u64, u64) {
    let w = view.width();
    let per_row = w.div_ceil(64).max(1);
    let rows_per_flush = (FLUSH_GROUPS / per_row).max(1);
    let mut sum = _mm512_setzero_si512();
    let mut sq = SquareSums::new();
    for y in 0..view.height() {
        let p = view.row(y).as_ptr();
        let mut x = 0;
        while x + 128 <= w {
            // SAFETY: bytes x..x+128 lie inside the row.
            let (v0, v1) = unsafe {
                (
                    _mm512_loadu_si512(p.add(x) as *const __m512i),
                    _mm512_loadu_si512(p.add(x + 64) as *const __m512i),
                )
            };
            (sum, sq.acc[0]) = add_sum_sq(sum, sq.acc[0], v0);
            (sum, sq.acc[1]) = add_sum_sq(sum, sq.acc[1], v1);
            x += 128;
        }
        while x < w {
            let m = tail_mask(w, x);
            // SAFETY: the mask keeps the load inside the row's `w` bytes.
            let v = unsafe { _mm512_maskz_loadu_epi8(m, p.add(x) as *const i8) };
            (sum, sq.acc[0]) = add_sum_sq(sum, sq.acc[0], v);
            x += 64;
        }
        if (y + 1) % rows_per_flush == 0 {
            sq.flush();
        }
    }
    (_mm512_reduce_add_epi64(sum) as u64, sq.total())
}

/// Adds 64 bytes into the `u64` lanes of `sum` and their squares into the `i32` lanes of `sq`.
#[inline]
#[target_feature(enable = "avx512bw")]
fn add_sum_sq(sum: __m512i, sq: __m512i, v: __m512i) -> (__m512i, __m512i) {
    let zero = _mm512_setzero_si512();
    let lo = _mm512_unpacklo_epi8(v, zero);
    let hi = _mm512_unpackhi_epi8(v, zero);
    (
        _mm512_add_epi64(sum, _mm512_sad_epu8(v, zero)),
        _mm512_add_epi32(
            sq,
            _mm512_add_epi32(_mm512_madd_epi16(lo, lo), _mm512_madd_epi16(hi, hi)),
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn has_avx512() -> bool {
        std::arch::is_x86_feature_detected!("avx512bw")
    }

    proptest! {
        #[test]
        fn same_sums_as_the_portable_code(
            w in 1usize..300, h in 1usize..6, pad in 0usize..70, seed in any::<u64>(), levels in 1u16..=256,
        ) {
            if !has_avx512() {
                return Ok(());
            }
            let stride = w + pad;
            let mut s = seed | 1;
            let data: Vec<u8> = (0..(h - 1) * stride + w)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    ((s >> 24) % levels as u64) as u8
                })
                .collect();
            let v = ImageView::new(&data, w, h, stride).expect("fits");
            // SAFETY: AVX-512BW checked above.
            let (b, p) = unsafe { (brenner(&v), pixel_sums(&v)) };
            prop_assert_eq!(b, crate::focus::brenner_portable(&v));
            prop_assert_eq!(p, crate::focus::pixel_sums_portable(&v));
        }
    }

    #[test]
    fn long_rows_of_extremes_flush_before_overflow() {
        if !has_avx512() {
            return;
        }
        // 0/255 pairs maximise every Brenner term; 600k pixels cross FLUSH_GROUPS.
        let (w, h) = (3000, 200);
        let data: Vec<u8> = (0..w * h)
            .map(|i| if (i % w) % 4 < 2 { 0 } else { 255 })
            .collect();
        let v = ImageView::packed(&data, w, h).expect("fits");
        // SAFETY: AVX-512BW checked above.
        let (b, (s1, s2)) = unsafe { (brenner(&v), pixel_sums(&v)) };
        assert_eq!(b, (h * (w - 2)) as u64 * 255 * 255);
        assert_eq!(s1, (w * h / 2) as u64 * 255);
        assert_eq!(s2, (w * h / 2) as u64 * 255 * 255);
    }
}
