//! AVX-512BW row kernels of the adaptive mean threshold: the running column
//! sums, the prefix sums along a row, and the comparison of each pixel with
//! its window. The portable code in `threshold` does the same steps with a
//! 256-entry bound table, which the compiler cannot vectorise (a gather per
//! pixel); here the bound is computed per lane as `2 n v + n (2 d - 1)`.
//!
//! Exact for `n * 1024 < 2^31` (blocks up to [`MAX_SIMD_BLOCK`]), where every
//! quantity fits an `i32` lane; the portable code serves larger blocks.
//! Callers check `is_x86_feature_detected!("avx512bw")` first.

use std::arch::x86_64::*;

/// Largest block these kernels serve: `1447^2 * 1024 < 2^31`.
pub(crate) const MAX_SIMD_BLOCK: usize = 1447;

/// Lanes of `0..len` that a group of `lanes` starting at `x` covers.
#[inline(always)]
fn lanes_left(len: usize, x: usize, lanes: usize) -> u64 {
    let left = len - x;
    if left >= lanes {
        if lanes == 64 {
            u64::MAX
        } else {
            (1u64 << lanes) - 1
        }
    } else {
        (1u64 << left) - 1
    }
}

/// `cols[i] += add[i] - sub[i]` for every column (the window moving down one row).
///
/// # Safety
/// The CPU must support AVX-512BW; `add` and `sub` are at least as long as `cols`.
#[target_feature(enable = "avx512bw")]
pub(crate) unsafe fn slide_columns(cols: &mut [u32], add: &[u8], sub: &[u8]) {
    let n = cols.len();
    debug_assert!(add.len() >= n && sub.len() >= n);
    let c = cols.as_mut_ptr();
    let mut x = 0;
    while x < n {
        let m = lanes_left(n, x, 64);
        // SAFETY: masked to the first `n - x` bytes of both rows, which are at least `n` long.
        let (a, s) = unsafe {
            (
                _mm512_maskz_loadu_epi8(m, add.as_ptr().add(x) as *const i8),
                _mm512_maskz_loadu_epi8(m, sub.as_ptr().add(x) as *const i8),
            )
        };
        macro_rules! quarter {
            ($q:literal) => {
                let base = x + 16 * $q;
                if base < n {
                    let k = lanes_left(n, base, 16) as __mmask16;
                    let av = _mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32::<$q>(a));
                    let sv = _mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32::<$q>(s));
                    // SAFETY: masked to the columns left from `base`.
                    unsafe {
                        let cv = _mm512_maskz_loadu_epi32(k, c.add(base) as *const i32);
                        let nv = _mm512_sub_epi32(_mm512_add_epi32(cv, av), sv);
                        _mm512_mask_storeu_epi32(c.add(base) as *mut i32, k, nv);
                    }
                }
            };
        }
        quarter!(0);
        quarter!(1);
        quarter!(2);
        quarter!(3);
        x += 64;
    }
}

/// `pre[0] = 0`, `pre[k + 1] = pre[k] + cols[k]` (wrapping: only differences are used).
///
/// # Safety
/// The CPU must support AVX-512BW; `pre.len() == cols.len() + 1`.
#[target_feature(enable = "avx512bw")]
pub(crate) unsafe fn prefix_sums(cols: &[u32], pre: &mut [u32]) {
    let n = cols.len();
    debug_assert_eq!(pre.len(), n + 1);
    pre[0] = 0;
    let zero = _mm512_setzero_si512();
    let last = _mm512_set1_epi32(15);
    let mut carry = zero;
    let mut k = 0;
    while k < n {
        let m = lanes_left(n, k, 16) as __mmask16;
        // SAFETY: masked to the `n - k` entries left in `cols`, and in `pre[1..]`.
        let mut v = unsafe { _mm512_maskz_loadu_epi32(m, cols.as_ptr().add(k) as *const i32) };
        v = _mm512_add_epi32(v, _mm512_alignr_epi32::<15>(v, zero));
        v = _mm512_add_epi32(v, _mm512_alignr_epi32::<14>(v, zero));
        v = _mm512_add_epi32(v, _mm512_alignr_epi32::<12>(v, zero));
        v = _mm512_add_epi32(v, _mm512_alignr_epi32::<8>(v, zero));
        v = _mm512_add_epi32(v, carry);
        // SAFETY: as above.
        unsafe { _mm512_mask_storeu_epi32(pre.as_mut_ptr().add(k + 1) as *mut i32, m, v) };
        carry = _mm512_permutexvar_epi32(last, v);
        k += 16;
    }
}

/// `dst[x] = 255` when `2 (pre[x + block] - pre[x]) < 2 n row[x] + bias`, else 0.
///
/// With `bias = n (2 d - 1)` this is `row[x] > round(mean) - d` (see `threshold`).
///
/// # Safety
/// The CPU must support AVX-512BW; `pre.len() >= dst.len() + block`, `row.len() >= dst.len()`,
/// and `block <= MAX_SIMD_BLOCK` so that no lane overflows.
#[target_feature(enable = "avx512bw")]
pub(crate) unsafe fn compare_row(
    pre: &[u32],
    block: usize,
    row: &[u8],
    two_n: i32,
    bias: i32,
    dst: &mut [u8],
) {
    let w = dst.len();
    debug_assert!(pre.len() >= w + block && row.len() >= w);
    let two_n = _mm512_set1_epi32(two_n);
    let bias = _mm512_set1_epi32(bias);
    let p = pre.as_ptr();
    let mut x = 0;
    while x < w {
        let m = lanes_left(w, x, 64);
        // SAFETY: masked to the pixels left in the row.
        let v = unsafe { _mm512_maskz_loadu_epi8(m, row.as_ptr().add(x) as *const i8) };
        let mut bright: u64 = 0;
        macro_rules! quarter {
            ($q:literal) => {
                let base = x + 16 * $q;
                if base < w {
                    let k = lanes_left(w, base, 16) as __mmask16;
                    // SAFETY: masked to the pixels left; `pre` holds `block` more entries.
                    let (hi, lo) = unsafe {
                        (
                            _mm512_maskz_loadu_epi32(k, p.add(base + block) as *const i32),
                            _mm512_maskz_loadu_epi32(k, p.add(base) as *const i32),
                        )
                    };
                    let twice = _mm512_slli_epi32::<1>(_mm512_sub_epi32(hi, lo));
                    let px = _mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32::<$q>(v));
                    let bound = _mm512_add_epi32(_mm512_mullo_epi32(px, two_n), bias);
                    let lit = _mm512_mask_cmplt_epi32_mask(k, twice, bound);
                    bright |= (lit as u64) << (16 * $q);
                }
            };
        }
        quarter!(0);
        quarter!(1);
        quarter!(2);
        quarter!(3);
        let out = _mm512_movm_epi8(bright);
        // SAFETY: masked to the pixels left in `dst`.
        unsafe { _mm512_mask_storeu_epi8(dst.as_mut_ptr().add(x) as *mut i8, m, out) };
        x += 64;
    }
}
