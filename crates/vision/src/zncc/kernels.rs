//! The inner loops of the exact search: the block bound of a row or a tile
//! of 16 positions, and the exact sums `sum t f`, `sum f`, `sum f^2` at one
//! position.
//!
//! Both are plain Rust shaped for the vectoriser (a 16-lane accumulator;
//! 16-bit products summed in 32-bit lanes) and compiled again with AVX-512
//! (`x86`), which the callers pick at run time. The bound is conservative
//! whatever the instruction set (its rounding is covered by the level's
//! slack), and the correlation is an exact integer on every path.

use super::maps::{BlockMap, LANES};
use super::plan::{Level, Plan};
use crate::ImageView;

/// Upper bounds of the zero-mean NCC for the 16 positions `x0..x0 + 16` of row `y`.
///
/// `r` holds the 16 normalisers of those positions; a lane whose `r` is 0 (a flat
/// window, whose score is exactly 0) gets 0.
#[inline]
pub(crate) fn bound_tile(
    level: &Level,
    maps: &[BlockMap],
    offs: &[usize],
    x0: usize,
    y: usize,
    r: &[f32],
    out: &mut [f32; LANES],
) {
    #[cfg(target_arch = "x86_64")]
    if super::avx512() {
        // SAFETY: the CPU has the features `x86::bound_tile` is compiled for.
        return unsafe { x86::bound_tile(level, maps, offs, x0, y, r, out) };
    }
    bound_tile_portable(level, maps, offs, x0, y, r, out)
}

/// Where each block's map entry for position `(0, 0)` lies: `oy * stride + ox` of its map.
pub(crate) fn block_offsets(level: &Level, maps: &[BlockMap], offs: &mut Vec<usize>) {
    offs.clear();
    offs.extend(level.blocks.iter().map(|k| k.oy * maps[k.size].stride + k.ox));
}

/// The 16 map entries from `base`, if they exist.
#[inline(always)]
fn lanes<T: Copy>(map: &[T], base: usize) -> Option<[T; LANES]> {
    map.get(base..base + LANES)?.try_into().ok()
}

/// `acc += tau * b + c * d`, lane by lane.
#[inline(always)]
fn madd(acc: &mut [f32; LANES], b: &[f32; LANES], d: &[f32; LANES], tau: f32, c: f32) {
    for l in 0..LANES {
        acc[l] += tau * b[l] + c * d[l];
    }
}

/// The start of row `y`, column `x0` in each of the level's maps.
#[inline(always)]
fn row_starts(maps: &[BlockMap], x0: usize, y: usize) -> [usize; 4] {
    let mut rows = [0usize; 4];
    for (r, m) in rows.iter_mut().zip(maps) {
        *r = y * m.stride + x0;
    }
    rows
}

/// Upper bounds for every position of row `y` at once: `out` and `r` hold one row of the
/// position stride (a whole number of tiles).
#[inline]
pub(crate) fn bound_row(
    level: &Level,
    maps: &[BlockMap],
    offs: &[usize],
    y: usize,
    r: &[f32],
    out: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if super::avx512() {
        // SAFETY: the CPU has the features `x86::bound_row` is compiled for.
        return unsafe { x86::bound_row(level, maps, offs, y, r, out) };
    }
    bound_row_portable(level, maps, offs, y, r, out)
}

/// `ub = U / R` rounded upward, 0 where `R` is 0 (see the module docs).
#[inline(always)]
fn finish(acc: &mut [f32], r: &[f32], slack: f32) {
    let r = &r[..acc.len()];
    for l in 0..acc.len() {
        let q = (acc[l] + slack) / r[l];
        // The division and the normaliser's own rounding: a relative margin on top.
        let ub = q + 1e-5 * q.abs() + 1e-6;
        acc[l] = if r[l] > 0.0 { ub } else { 0.0 };
    }
}

#[inline(always)]
fn bound_tile_portable(
    level: &Level,
    maps: &[BlockMap],
    offs: &[usize],
    x0: usize,
    y: usize,
    r: &[f32],
    out: &mut [f32; LANES],
) {
    // Four accumulators, so that consecutive blocks do not wait on each other's sums.
    let mut acc = [[0.0f32; LANES]; 4];
    let rows = row_starts(maps, x0, y);
    for (i, (k, &off)) in level.blocks.iter().zip(offs).enumerate() {
        let m = &maps[k.size];
        let base = rows[k.size] + off;
        let entries = if m.float {
            lanes(&m.bf, base).zip(lanes(&m.df, base))
        } else {
            lanes(&m.b, base)
                .zip(lanes(&m.d, base))
                .map(|(b, d)| (b.map(f32::from), d.map(f32::from)))
        };
        let Some((b, d)) = entries else {
            // Cannot happen for a tile inside the positions (maps are padded by a tile);
            // an unbounded lane is still a correct (useless) bound.
            *out = [f32::INFINITY; LANES];
            return;
        };
        match i % 4 {
            0 => madd(&mut acc[0], &b, &d, k.tau, k.c),
            1 => madd(&mut acc[1], &b, &d, k.tau, k.c),
            2 => madd(&mut acc[2], &b, &d, k.tau, k.c),
            _ => madd(&mut acc[3], &b, &d, k.tau, k.c),
        }
    }
    let [a0, a1, a2, a3] = acc;
    for l in 0..LANES {
        out[l] = (a0[l] + a1[l]) + (a2[l] + a3[l]);
    }
    finish(out, r, level.slack);
}

#[inline(always)]
fn bound_row_portable(
    level: &Level,
    maps: &[BlockMap],
    offs: &[usize],
    y: usize,
    r: &[f32],
    out: &mut [f32],
) {
    let n = out.len();
    out.fill(0.0);
    let rows = row_starts(maps, 0, y);
    for (k, &off) in level.blocks.iter().zip(offs) {
        let m = &maps[k.size];
        let base = rows[k.size] + off;
        let (tau, c) = (k.tau, k.c);
        if m.float {
            let (Some(b), Some(d)) = (m.bf.get(base..base + n), m.df.get(base..base + n)) else {
                out.fill(f32::INFINITY);
                return;
            };
            for x in 0..n {
                out[x] += tau * b[x] + c * d[x];
            }
        } else {
            let (Some(b), Some(d)) = (m.b.get(base..base + n), m.d.get(base..base + n)) else {
                out.fill(f32::INFINITY);
                return;
            };
            for x in 0..n {
                out[x] += tau * b[x] as f32 + c * d[x] as f32;
            }
        }
    }
    finish(out, r, level.slack);
}

/// Exact sums at `(x, y)` of `region`: `(sum t f, sum f, sum f^2)` over the template's window.
#[inline]
pub(crate) fn correlate(plan: &Plan, region: &ImageView, x: usize, y: usize) -> (u64, u64, u64) {
    #[cfg(target_arch = "x86_64")]
    if super::avx512() {
        // SAFETY: the CPU has the features `x86::correlate` is compiled for.
        return unsafe { x86::correlate(plan, region, x, y) };
    }
    correlate_portable(plan, region, x, y)
}

/// Largest template row whose products sum within an `i32` (`33025 * 65025 < 2^31`).
const ROW_CHUNK: usize = 33025;

#[inline(always)]
fn correlate_portable(plan: &Plan, region: &ImageView, x: usize, y: usize) -> (u64, u64, u64) {
    let tw = plan.tw;
    let (mut c, mut s1, mut s2) = (0u64, 0u64, 0u64);
    for j in 0..plan.th {
        let t = &plan.pixels[j * tw..(j + 1) * tw];
        let f = &region.row(y + j)[x..x + tw];
        let mut start = 0;
        while start < tw {
            let end = (start + ROW_CHUNK).min(tw);
            let (a, b) = (&t[start..end], &f[start..end]);
            let b = &b[..a.len()];
            // 8-bit values in 16-bit lanes, products in 32-bit: the shape of pmaddwd.
            let (mut cc, mut ss, mut qq) = (0i32, 0u32, 0i32);
            for i in 0..a.len() {
                let v = b[i] as i16 as i32;
                cc += a[i] as i16 as i32 * v;
                ss += b[i] as u32;
                qq += v * v;
            }
            c += cc as u64;
            s1 += ss as u64;
            s2 += qq as u64;
            start = end;
        }
    }
    (c, s1, s2)
}

/// AVX-512 builds: the bound written with intrinsics (the vectoriser gathered the 16-bit map
/// entries one lane at a time), the correlation compiled from the portable source.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;
    use std::arch::x86_64::*;

    /// 16 map entries from `p`, as `f32`.
    ///
    /// # Safety
    /// `p..p + 16` must be inside one map.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
    unsafe fn load16(p: *const u16) -> __m512 {
        // SAFETY: the caller keeps the 32 bytes inside the map.
        let v = unsafe { _mm256_loadu_si256(p as *const __m256i) };
        _mm512_cvtepi32_ps(_mm512_cvtepu16_epi32(v))
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
    pub(super) fn bound_tile(
        level: &Level,
        maps: &[BlockMap],
        offs: &[usize],
        x0: usize,
        y: usize,
        r: &[f32],
        out: &mut [f32; LANES],
    ) {
        let rows = row_starts(maps, x0, y);
        let n = level.blocks.len().min(offs.len());
        // Block `i` added into `acc`; out of the maps (cannot happen for a tile inside the
        // positions) falls back to the checked portable code.
        macro_rules! step {
            ($acc:ident, $i:expr) => {{
                let k = &level.blocks[$i];
                let m = &maps[k.size];
                let base = rows[k.size] + offs[$i];
                let (b, d) = if m.float {
                    if base + LANES > m.bf.len() || base + LANES > m.df.len() {
                        return bound_tile_portable(level, maps, offs, x0, y, r, out);
                    }
                    // SAFETY: both 16-entry reads were checked to lie inside their maps.
                    unsafe {
                        (
                            _mm512_loadu_ps(m.bf.as_ptr().add(base)),
                            _mm512_loadu_ps(m.df.as_ptr().add(base)),
                        )
                    }
                } else {
                    if base + LANES > m.b.len() || base + LANES > m.d.len() {
                        return bound_tile_portable(level, maps, offs, x0, y, r, out);
                    }
                    // SAFETY: both 16-entry reads were checked to lie inside their maps.
                    unsafe {
                        (
                            load16(m.b.as_ptr().add(base)),
                            load16(m.d.as_ptr().add(base)),
                        )
                    }
                };
                $acc = _mm512_fmadd_ps(_mm512_set1_ps(k.tau), b, $acc);
                $acc = _mm512_fmadd_ps(_mm512_set1_ps(k.c), d, $acc);
            }};
        }
        // Four accumulators in registers, so that consecutive blocks do not wait on each other.
        let (mut a0, mut a1, mut a2, mut a3) = (
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
        );
        let mut i = 0;
        while i + 4 <= n {
            step!(a0, i);
            step!(a1, i + 1);
            step!(a2, i + 2);
            step!(a3, i + 3);
            i += 4;
        }
        while i < n {
            step!(a0, i);
            i += 1;
        }
        let acc = [a0, a1, a2, a3];
        let sum = _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3]));
        // SAFETY: `out` holds exactly 16 f32.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), sum) };
        finish(out, r, level.slack);
    }

    /// The coarse bound of a whole row: block by block over the row's tiles, so that each
    /// block's map row and coefficients are looked up once per row, not once per tile.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
    pub(super) fn bound_row(
        level: &Level,
        maps: &[BlockMap],
        offs: &[usize],
        y: usize,
        r: &[f32],
        out: &mut [f32],
    ) {
        let n = out.len();
        let fits = level.blocks.iter().zip(offs).all(|(k, &off)| {
            let m = &maps[k.size];
            let base = y * m.stride + off;
            m.float && base + n <= m.bf.len() && base + n <= m.df.len()
        });
        if !fits || !n.is_multiple_of(LANES) || r.len() < n || offs.len() < level.blocks.len() {
            // Cannot happen for a row of the positions with the coarse (f32) maps.
            return bound_row_portable(level, maps, offs, y, r, out);
        }
        out.fill(0.0);
        let acc = out.as_mut_ptr();
        for (k, &off) in level.blocks.iter().zip(offs) {
            let m = &maps[k.size];
            let base = y * m.stride + off;
            // SAFETY: `base + n` lies inside both maps (checked above for every block) and `out`
            // holds `n` floats, a whole number of 16-lane vectors.
            unsafe {
                let (b, d) = (m.bf.as_ptr().add(base), m.df.as_ptr().add(base));
                let (tau, c) = (_mm512_set1_ps(k.tau), _mm512_set1_ps(k.c));
                let mut x = 0;
                while x < n {
                    let a = _mm512_loadu_ps(acc.add(x));
                    let a = _mm512_fmadd_ps(tau, _mm512_loadu_ps(b.add(x)), a);
                    let a = _mm512_fmadd_ps(c, _mm512_loadu_ps(d.add(x)), a);
                    _mm512_storeu_ps(acc.add(x), a);
                    x += LANES;
                }
            }
        }
        finish(out, r, level.slack);
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
    pub(super) fn correlate(plan: &Plan, region: &ImageView, x: usize, y: usize) -> (u64, u64, u64) {
        correlate_portable(plan, region, x, y)
    }
}
