//! What the exact search knows about a template before it sees a frame:
//! its exact sums, and the block partitions whose Cauchy-Schwarz bounds
//! prune positions.
//!
//! **The bound.** With `t' = t - mean(t)`, the zero-mean NCC numerator is
//! `N = n * sum t' f`. Split the template into blocks `k` of `n_k` pixels;
//! inside a block, for the block mean `tau_k` of `t'` and the block mean
//! `mu_k` of the frame,
//!
//! ```text
//! sum_k t' f = tau_k S_k + sum_k (t' - tau_k)(f - mu_k)
//!            <= tau_k S_k + e_k / sqrt(n_k) * sqrt(n_k Q_k - S_k^2)
//! ```
//!
//! (Cauchy-Schwarz), where `S_k`, `Q_k` are the sum and the sum of squares
//! of the frame under the block and `e_k` the spread of the template inside
//! it. So `N / n <= U = sum_k (tau_k B_k + c_k D_k)`, where `B` (block sums)
//! and `D = sqrt(n_k Q_k - S_k^2)` are maps of the frame computed once per
//! block size, and the score is at most `U / R` with
//! `R = sqrt(T2 W2) / n` (`T2`, `W2`: the template's and window's `n^2`
//! variances). The finer the blocks, the tighter the bound and the more it
//! costs; the search uses a coarse partition on every position and a fine
//! one on the survivors, and computes the exact score only where even the
//! fine bound does not rule a position out.

use crate::ImageView;

/// Largest block sides of the bound levels, coarse to fine (pixels; at most 16, so that a
/// block's sums fit the maps' 16 bits).
const LEVEL_SIDES: [usize; 2] = [16, 4];
/// A level with fewer blocks than this bounds nothing useful.
const MIN_BLOCKS: usize = 4;

/// One block of a partition: where it sits in the template and its coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Block {
    /// Index into the level's block sizes.
    pub size: usize,
    /// Column of the block's left edge in the template.
    pub ox: usize,
    /// Row of the block's top edge in the template.
    pub oy: usize,
    /// `tau_k`: the block mean of the zero-mean template.
    pub tau: f32,
    /// `c_k = e_k / sqrt(n_k)`, rounded up.
    pub c: f32,
}

/// A partition of the template into blocks of at most four sizes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Level {
    /// Distinct block sizes `(width, height)`.
    pub sizes: Vec<(usize, usize)>,
    /// Every block, row by row.
    pub blocks: Vec<Block>,
    /// Bound on the `f32` rounding of `U` at any position (absolute, in `U`'s units).
    pub slack: f32,
}

impl Level {
    /// The partition into about `side x side` blocks, or `None` when too few blocks fit.
    fn new(templ: &ImageView, mean: f64, side: usize) -> Option<Self> {
        let (tw, th) = (templ.width(), templ.height());
        // Blocks of at most `side` pixels a side (the maps keep their sums in 16 bits).
        let gx = tw.div_ceil(side);
        let gy = th.div_ceil(side);
        if gx * gy < MIN_BLOCKS {
            return None;
        }
        let xs: Vec<usize> = (0..=gx).map(|k| k * tw / gx).collect();
        let ys: Vec<usize> = (0..=gy).map(|k| k * th / gy).collect();
        let mut sizes: Vec<(usize, usize)> = Vec::new();
        let mut blocks = Vec::with_capacity(gx * gy);
        let mut magnitude = 0.0f64;
        for j in 0..gy {
            for i in 0..gx {
                let (ox, oy) = (xs[i], ys[j]);
                let (bw, bh) = (xs[i + 1] - ox, ys[j + 1] - oy);
                let size = match sizes.iter().position(|&s| s == (bw, bh)) {
                    Some(k) => k,
                    None => {
                        sizes.push((bw, bh));
                        sizes.len() - 1
                    }
                };
                let (mut s1, mut s2) = (0u64, 0u64);
                for y in oy..oy + bh {
                    for &v in &templ.row(y)[ox..ox + bw] {
                        s1 += v as u64;
                        s2 += v as u64 * v as u64;
                    }
                }
                let nk = (bw * bh) as u64;
                let tau = s1 as f64 / nk as f64 - mean;
                // n_k * sum t^2 - (sum t)^2 >= 0 exactly, in integers.
                let spread = (nk as u128 * s2 as u128 - s1 as u128 * s1 as u128) as f64;
                let c = spread.sqrt() / nk as f64;
                blocks.push(Block {
                    size,
                    ox,
                    oy,
                    tau: tau as f32,
                    c: round_up(c),
                });
                // Largest |tau B| + c D can be: B <= 255 n_k, D <= 127.5 n_k.
                magnitude += tau.abs() * 255.0 * nk as f64 + c * 127.5 * nk as f64;
            }
        }
        // Each f32 product and sum errs by at most 2^-24 of the running magnitude;
        // a generous multiple covers the accumulation, the rounded tau and the maps.
        let gamma = (4 * blocks.len() + 64) as f64 * f64::powi(2.0, -23);
        Some(Self {
            sizes,
            blocks,
            slack: round_up(magnitude * gamma),
        })
    }
}

/// `v` as an `f32` no smaller than `v`.
fn round_up(v: f64) -> f32 {
    let f = v as f32;
    if (f as f64) < v {
        f.next_up()
    } else {
        f
    }
}

/// A template prepared for the exact search.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Plan {
    /// Template width.
    pub tw: usize,
    /// Template height.
    pub th: usize,
    /// Number of template pixels.
    pub n: u64,
    /// Sum of the template's pixels.
    pub sum: u64,
    /// `n * sum t^2 - (sum t)^2`, exact.
    pub spread: u128,
    /// The template's pixels, packed row by row.
    pub pixels: Vec<u8>,
    /// Bound partitions, coarse to fine (possibly none for small templates).
    pub levels: Vec<Level>,
}

impl Plan {
    /// The plan of a non-empty template.
    pub fn new(templ: &ImageView) -> Self {
        let (tw, th) = (templ.width(), templ.height());
        let mut pixels = Vec::with_capacity(tw * th);
        for row in templ.rows() {
            pixels.extend_from_slice(row);
        }
        let (sum, sum_sq) = crate::focus::pixel_sums(templ);
        let n = (tw * th) as u64;
        let spread = n as u128 * sum_sq as u128 - sum as u128 * sum as u128;
        let mean = sum as f64 / n.max(1) as f64;
        let levels = LEVEL_SIDES
            .iter()
            .filter_map(|&side| Level::new(templ, mean, side))
            .collect();
        Self {
            tw,
            th,
            n,
            sum,
            spread,
            pixels,
            levels,
        }
    }

    /// The template as a view.
    pub fn view(&self) -> ImageView<'_> {
        #[allow(clippy::expect_used)]
        ImageView::packed(&self.pixels, self.tw, self.th).expect("pixels hold tw * th bytes")
        // ok: built so in new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_tile_the_template_exactly() {
        let data: Vec<u8> = (0..97 * 50).map(|i| (i * 31 % 251) as u8).collect();
        let v = ImageView::packed(&data, 97, 50).expect("fits");
        let plan = Plan::new(&v);
        assert_eq!(plan.levels.len(), 2);
        for level in &plan.levels {
            assert!(level.sizes.len() <= 4, "{:?}", level.sizes);
            let mut cover = vec![0u8; 97 * 50];
            for b in &level.blocks {
                let (bw, bh) = level.sizes[b.size];
                for y in b.oy..b.oy + bh {
                    for x in b.ox..b.ox + bw {
                        cover[y * 97 + x] += 1;
                    }
                }
            }
            assert!(cover.iter().all(|&c| c == 1), "every pixel in exactly one block");
            // The block means of the zero-mean template average to zero.
            let total: f64 = level
                .blocks
                .iter()
                .map(|b| {
                    let (bw, bh) = level.sizes[b.size];
                    b.tau as f64 * (bw * bh) as f64
                })
                .sum();
            assert!(total.abs() < 1e-2 * plan.n as f64, "{total}");
        }
    }

    #[test]
    fn small_templates_have_no_levels() {
        // 7x3: at most 2 x 1 blocks of 4 px, too few to bound anything.
        let data: Vec<u8> = (0..21).map(|i| i as u8 * 7).collect();
        let v = ImageView::packed(&data, 7, 3).expect("fits");
        let plan = Plan::new(&v);
        assert!(plan.levels.is_empty());
        assert_eq!(plan.n, 21);
    }
}
