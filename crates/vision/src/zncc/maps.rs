//! Per-frame maps of the exact search: the window sums of every position
//! (exact integers, and the normaliser `R`), and the block maps `B`, `D`
//! of each bound level (see `plan`).
//!
//! Box sums are running column sums down the region and prefix sums along
//! each row (a box sum is then a difference of two prefixes); everything is
//! plain loops over slices that the compiler vectorises, compiled once more
//! with AVX-512 enabled (`x86`, with the threshold's vector prefix scan)
//! because these passes touch every pixel of the frame several times.

use super::plan::{Level, Plan};
use crate::ImageView;

/// Lanes per tile of positions: the bound kernels work on 16 positions of a row at a time.
pub(crate) const LANES: usize = 16;

/// The normaliser of every template position in a region.
#[derive(Debug, Clone, Default)]
pub(crate) struct Windows {
    /// Positions per row.
    pub nx: usize,
    /// Rows of positions.
    pub ny: usize,
    /// Row stride of `r`: `nx` rounded up to whole tiles.
    pub stride: usize,
    /// `R = sqrt(T2 W2) / n`, 0 for a flat window (`stride` per row, 0 past `nx`).
    pub r: Vec<f32>,
}

/// Largest block the maps take: its sums fit 16 bits (`256 * 255 < 2^16`).
pub(crate) const MAX_BLOCK_AREA: usize = 256;

/// `B` (block sums, exact) and `D = sqrt(n_k Q_k - S_k^2)` (rounded up) of one block size
/// over a region: in `f32` for the coarse level, which is read at every position (no
/// conversion, and the multiply-adds take it from memory), in 16 bits for the finer ones,
/// which are read at few positions (half the memory to write).
#[derive(Debug, Clone, Default)]
pub(crate) struct BlockMap {
    /// Row stride: the block positions per row plus one tile, so that a tile read never
    /// leaves the row.
    pub stride: usize,
    /// True when the maps are the `f32` ones.
    pub float: bool,
    /// Block sums, 16-bit.
    pub b: Vec<u16>,
    /// Block spreads, 16-bit.
    pub d: Vec<u16>,
    /// Block sums, `f32`.
    pub bf: Vec<f32>,
    /// Block spreads, `f32`.
    pub df: Vec<f32>,
    /// Block size this map was laid out for.
    size: (usize, usize),
    /// Which bands of [`BAND`] map rows are filled (the fine levels fill bands on demand).
    bands: Vec<bool>,
}

/// Map rows filled at a time when a fine level's map is filled on demand.
pub(crate) const BAND: usize = 32;

/// Reusable column sums and row prefixes for box sums.
#[derive(Debug, Clone, Default)]
pub(crate) struct BoxScratch {
    col: Vec<u32>,
    colq: Vec<u32>,
    colq64: Vec<u64>,
    pre: Vec<u32>,
    preq: Vec<u32>,
    preq64: Vec<u64>,
}

/// Largest box whose sum of squares fits a `u32`: `66051 * 255^2 < 2^32`.
const MAX_NARROW_AREA: u64 = 66051;

impl Windows {
    /// Fills the window sums of every position of `plan`'s template in `region`.
    pub fn fill(&mut self, plan: &Plan, region: &ImageView, bx: &mut BoxScratch) {
        #[cfg(target_arch = "x86_64")]
        if super::avx512() {
            // SAFETY: the CPU has the features `x86::fill_windows` is compiled for.
            return unsafe { x86::fill_windows(self, plan, region, bx) };
        }
        fill_windows(self, plan, region, bx, false)
    }
}

impl BlockMap {
    /// Lays out the maps of `(bw, bh)` blocks over `region` (as `f32` when `float`), none of
    /// their rows filled yet.
    pub fn prepare(&mut self, region: &ImageView, bw: usize, bh: usize, float: bool) {
        let (mw, mh) = (region.width() + 1 - bw, region.height() + 1 - bh);
        self.stride = mw + LANES;
        self.float = float;
        self.size = (bw, bh);
        if float {
            fit(&mut self.bf, self.stride * mh);
            fit(&mut self.df, self.stride * mh);
        } else {
            fit(&mut self.b, self.stride * mh);
            fit(&mut self.d, self.stride * mh);
        }
        self.bands.clear();
        self.bands.resize(mh.div_ceil(BAND), false);
    }

    /// Fills the map rows `rows` (clipped to the map), the bands not yet filled.
    pub fn fill_rows(&mut self, region: &ImageView, rows: std::ops::Range<usize>, bx: &mut BoxScratch) {
        let mh = region.height() + 1 - self.size.1;
        let (first, last) = (rows.start / BAND, rows.end.min(mh).div_ceil(BAND));
        let mut band = first;
        while band < last.min(self.bands.len()) {
            if self.bands[band] {
                band += 1;
                continue;
            }
            // Consecutive unfilled bands in one pass: the column sums slide on.
            let start = band;
            while band < last.min(self.bands.len()) && !self.bands[band] {
                self.bands[band] = true;
                band += 1;
            }
            let span = start * BAND..(band * BAND).min(mh);
            #[cfg(target_arch = "x86_64")]
            if super::avx512() {
                // SAFETY: the CPU has the features `x86::fill_blocks` is compiled for.
                unsafe { x86::fill_blocks(self, region, span, bx) };
                continue;
            }
            fill_blocks(self, region, span, bx, false);
        }
    }
}

/// Lays out every block map of `level` (one per block size, `f32` when `float`); with `all`,
/// fills them too.
pub(crate) fn fill_level(
    maps: &mut Vec<BlockMap>,
    level: &Level,
    region: &ImageView,
    float: bool,
    all: bool,
    bx: &mut BoxScratch,
) {
    maps.resize_with(level.sizes.len(), BlockMap::default);
    for (m, &(bw, bh)) in maps.iter_mut().zip(&level.sizes) {
        m.prepare(region, bw, bh, float);
        if all {
            m.fill_rows(region, 0..usize::MAX, bx);
        }
    }
}

impl BoxScratch {
    /// Column sums (and sums of squares, 64-bit when `wide`) of rows `0..bh`.
    #[inline(always)]
    fn start(&mut self, region: &ImageView, bh: usize, wide: bool) {
        self.start_at(region, 0, bh, wide)
    }

    /// Column sums (and sums of squares, 64-bit when `wide`) of rows `y0..y0 + bh`.
    #[inline(always)]
    fn start_at(&mut self, region: &ImageView, y0: usize, bh: usize, wide: bool) {
        let w = region.width();
        for v in [&mut self.col, &mut self.colq] {
            v.clear();
            v.resize(w, 0);
        }
        if wide {
            self.colq64.clear();
            self.colq64.resize(w, 0);
        }
        for y in y0..y0 + bh {
            let row = &region.row(y)[..w];
            if wide {
                let (c, q) = (&mut self.col[..w], &mut self.colq64[..w]);
                for i in 0..w {
                    c[i] += row[i] as u32;
                    q[i] += (row[i] as u32 * row[i] as u32) as u64;
                }
            } else {
                let (c, q) = (&mut self.col[..w], &mut self.colq[..w]);
                for i in 0..w {
                    c[i] += row[i] as u32;
                    q[i] += row[i] as u32 * row[i] as u32;
                }
            }
        }
    }

    /// Moves the column sums down one row: adds row `oy + bh - 1`, removes row `oy - 1`.
    #[inline(always)]
    fn down(&mut self, region: &ImageView, oy: usize, bh: usize, wide: bool) {
        let w = region.width();
        let (add, sub) = (&region.row(oy + bh - 1)[..w], &region.row(oy - 1)[..w]);
        let c = &mut self.col[..w];
        if wide {
            let q = &mut self.colq64[..w];
            for i in 0..w {
                let (a, s) = (add[i] as u32, sub[i] as u32);
                c[i] = c[i] + a - s;
                q[i] = q[i] + (a * a) as u64 - (s * s) as u64;
            }
        } else {
            let q = &mut self.colq[..w];
            for i in 0..w {
                let (a, s) = (add[i] as u32, sub[i] as u32);
                c[i] = c[i] + a - s;
                q[i] = q[i] + a * a - s * s;
            }
        }
    }

    /// Prefix sums of the column sums, so that a box sum is a difference of two entries.
    #[inline(always)]
    fn prefixes(&mut self, wide: bool, simd: bool) {
        let w = self.col.len();
        self.pre.resize(w + 1, 0);
        crate::threshold::prefix_sums(&self.col, &mut self.pre, simd);
        if wide {
            self.preq64.resize(w + 1, 0);
            let mut acc = 0u64;
            self.preq64[0] = 0;
            for (p, &c) in self.preq64[1..].iter_mut().zip(&self.colq64) {
                acc += c;
                *p = acc;
            }
        } else {
            self.preq.resize(w + 1, 0);
            crate::threshold::prefix_sums(&self.colq, &mut self.preq, simd);
        }
    }
}

/// Resizes `v` to `len` without rewriting what it already holds (every entry that is read
/// is written first by the callers).
fn fit<T: Copy + Default>(v: &mut Vec<T>, len: usize) {
    if v.len() != len {
        v.resize(len, T::default());
    }
}

#[inline(always)]
fn fill_windows(win: &mut Windows, plan: &Plan, region: &ImageView, bx: &mut BoxScratch, simd: bool) {
    let (tw, th) = (plan.tw, plan.th);
    let (nx, ny) = (region.width() + 1 - tw, region.height() + 1 - th);
    let stride = nx.div_ceil(LANES) * LANES;
    win.nx = nx;
    win.ny = ny;
    win.stride = stride;
    fit(&mut win.r, stride * ny);
    let n = plan.n;
    let wide = n > MAX_NARROW_AREA;
    let t2 = plan.spread as f32;
    let inv_n = 1.0 / n as f32;
    bx.start(region, th, wide);
    for oy in 0..ny {
        if oy > 0 {
            bx.down(region, oy, th, wide);
        }
        bx.prefixes(wide, simd);
        let r_out = &mut win.r[oy * stride..(oy + 1) * stride];
        let (hi, lo) = (&bx.pre[tw..tw + nx], &bx.pre[..nx]);
        if wide {
            let (hq, lq) = (&bx.preq64[tw..tw + nx], &bx.preq64[..nx]);
            for x in 0..nx {
                let s = hi[x].wrapping_sub(lo[x]) as u64;
                // n Q >= S^2 (Cauchy-Schwarz), exact in u64 for templates up to 2048 x 2048.
                let w2 = n * (hq[x] - lq[x]) - s * s;
                r_out[x] = (t2 * w2 as f32).sqrt() * inv_n;
            }
        } else {
            let (hq, lq) = (&bx.preq[tw..tw + nx], &bx.preq[..nx]);
            for x in 0..nx {
                let s = hi[x].wrapping_sub(lo[x]) as u64;
                let w2 = n * hq[x].wrapping_sub(lq[x]) as u64 - s * s;
                r_out[x] = (t2 * w2 as f32).sqrt() * inv_n;
            }
        }
        // Lanes past the last position: no window, no bound.
        r_out[nx..].fill(0.0);
    }
}

/// Fills map rows `rows` of `map` (laid out by [`BlockMap::prepare`]).
#[inline(always)]
fn fill_blocks(
    map: &mut BlockMap,
    region: &ImageView,
    rows: std::ops::Range<usize>,
    bx: &mut BoxScratch,
    simd: bool,
) {
    let (bw, bh) = map.size;
    let mw = region.width() + 1 - bw;
    let stride = map.stride;
    let nk = (bw * bh) as u32;
    debug_assert!(bw * bh <= MAX_BLOCK_AREA);
    bx.start_at(region, rows.start, bh, false);
    for oy in rows.clone() {
        if oy > rows.start {
            bx.down(region, oy, bh, false);
        }
        bx.prefixes(false, simd);
        let (hi, lo) = (&bx.pre[bw..bw + mw], &bx.pre[..mw]);
        let (hq, lq) = (&bx.preq[bw..bw + mw], &bx.preq[..mw]);
        let row = oy * stride..oy * stride + mw;
        if map.float {
            let (b, d) = (&mut map.bf[row.clone()], &mut map.df[row]);
            for x in 0..mw {
                let (s, q) = (hi[x].wrapping_sub(lo[x]), hq[x].wrapping_sub(lq[x]));
                b[x] = s as f32;
                d[x] = spread_root(nk * q - s * s);
            }
        } else {
            let (b, d) = (&mut map.b[row.clone()], &mut map.d[row]);
            for x in 0..mw {
                let (s, q) = (hi[x].wrapping_sub(lo[x]), hq[x].wrapping_sub(lq[x]));
                b[x] = s as u16;
                let root = spread_root(nk * q - s * s);
                // SAFETY: `root` is a whole number within 0..=32641 (`spread_root`), so the
                // conversion is exact; the checked `as` conversion does not vectorise.
                d[x] = unsafe { root.to_int_unchecked::<i32>() } as u16;
            }
        }
    }
}

/// `ceil(sqrt(spread))` plus a hair, never below the true root.
///
/// `n_k Q - S^2 < 2^32` for blocks of at most 256 pixels, and its root at most 32640. The
/// f32 root errs by at most 2^-23 of that (< 0.004): 1/64 more, rounded up, is never below.
#[inline(always)]
fn spread_root(spread: u32) -> f32 {
    ((spread as f32).sqrt() + 1.0 / 64.0).ceil()
}

/// The passes above compiled with AVX-512 enabled; callers check the CPU first.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;

    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
    pub(super) fn fill_windows(win: &mut Windows, plan: &Plan, region: &ImageView, bx: &mut BoxScratch) {
        super::fill_windows(win, plan, region, bx, true)
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
    pub(super) fn fill_blocks(
        map: &mut BlockMap,
        region: &ImageView,
        rows: std::ops::Range<usize>,
        bx: &mut BoxScratch,
    ) {
        super::fill_blocks(map, region, rows, bx, true)
    }
}
