//! The exact global maximum of the zero-mean NCC (OpenCV's
//! `TM_CCOEFF_NORMED`) over a rectangle of template positions, and the best
//! rival peak a template's size away, found without scoring every position.
//!
//! Every position gets an upper bound of its score from a coarse block
//! partition of the template (see `plan`). Tiles of 16 positions are then
//! visited (the best-bounded few hundred first, to raise the threshold
//! early, then the rest in raster order, for the cache), their bounds
//! refined by a finer partition, and positions scored exactly (integer
//! sums) only where the bound still reaches `best - margin`. A position is skipped only when its bound, rounded
//! upward, is below the best exact score found so far minus the margin, so
//! the result is exactly what scoring every position would give: the
//! maximum (the first in raster order among equal scores, as OpenCV's
//! `minMaxLoc` picks), and every position within `margin` of it, among which
//! the rival is chosen. The order of the visits changes only the work done.

mod kernels;
mod maps;
mod plan;

pub(crate) use plan::Plan;

use crate::ImageView;
use maps::{BlockMap, BoxScratch, Windows, LANES};

/// Tiles visited in order of their bounds before the rest are visited in raster order.
const FIRST_TILES: usize = 512;

/// True when the AVX-512 builds of the kernels can run on this CPU.
#[cfg(target_arch = "x86_64")]
pub(crate) fn avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512dq")
        && std::arch::is_x86_feature_detected!("avx512vl")
}

/// A scored template position (top-left corner in the searched region).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Peak {
    /// Column of the template's top-left corner.
    pub x: usize,
    /// Row of the template's top-left corner.
    pub y: usize,
    /// Zero-mean NCC, in `[-1, 1]`.
    pub score: f64,
}

impl Peak {
    /// True when `self` ranks above `other`: a higher score, or the same score earlier in
    /// raster order.
    fn beats(&self, other: &Peak) -> bool {
        self.score > other.score || (self.score == other.score && (self.y, self.x) < (other.y, other.x))
    }
}

/// What a search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Found {
    /// The global maximum.
    pub best: Peak,
    /// The best position whose template does not overlap the best's (at least a template
    /// width or height away), when it scores within the margin of the best.
    pub rival: Option<Peak>,
}

/// Buffers kept from frame to frame.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    win: Windows,
    boxes: BoxScratch,
    /// Block maps per bound level; a level's maps are filled on first use in a frame.
    maps: Vec<Vec<BlockMap>>,
    /// Per level, each block's offset into its map (see `kernels::block_offsets`).
    offsets: Vec<Vec<usize>>,
    filled: Vec<bool>,
    /// One row of coarse bounds.
    row: Vec<f32>,
    /// Every tile in raster order: ordered bound bits above, `u32::MAX - tile index` below.
    order: Vec<u64>,
    /// The best-bounded tiles, visited first.
    top: Vec<u64>,
    /// Tiles visited already.
    seen: Vec<bool>,
    /// Every position scored exactly in this search.
    scored: Vec<Peak>,
}

impl Scratch {
    /// How many positions the last search scored exactly.
    pub fn scored_count(&self) -> usize {
        self.scored.len()
    }
}

/// The exact score at `(x, y)` of `region` (a template position inside it).
pub(crate) fn exact_score(plan: &Plan, region: &ImageView, x: usize, y: usize) -> f64 {
    let (c, s, q) = kernels::correlate(plan, region, x, y);
    zncc(plan, c, s, q)
}

/// The zero-mean NCC from the exact sums: `(n C - St S) / sqrt(T2 (n Q - S^2))`, 0 when flat.
fn zncc(plan: &Plan, c: u64, s: u64, q: u64) -> f64 {
    let n = plan.n as i128;
    let num = n * c as i128 - plan.sum as i128 * s as i128;
    let w2 = n * q as i128 - s as i128 * s as i128;
    let den = plan.spread as f64 * w2 as f64;
    if den > 0.0 {
        (num as f64 / den.sqrt()).clamp(-1.0, 1.0)
    } else {
        0.0
    }
}

/// An order-preserving `u32` image of an `f32` (NaN-free input).
fn ordered(v: f32) -> u32 {
    let b = v.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// The maximum over every template position of `region`, and its rival within `margin`;
/// positions scoring below `floor` may be skipped (`None` when none reaches it).
///
/// The caller guarantees that the template fits in the region.
pub(crate) fn search(
    plan: &Plan,
    region: &ImageView,
    margin: f64,
    floor: f64,
    s: &mut Scratch,
) -> Option<Found> {
    s.win.fill(plan, region, &mut s.boxes);
    s.scored.clear();
    let (nx, ny) = (s.win.nx, s.win.ny);
    if plan.levels.is_empty() {
        // Too small a template to bound: score everything (small frames only).
        for y in 0..ny {
            for x in 0..nx {
                let score = exact_score(plan, region, x, y);
                s.scored.push(Peak { x, y, score });
            }
        }
        return conclude(plan, &s.scored, margin, floor);
    }
    s.maps.resize_with(plan.levels.len(), Vec::new);
    s.offsets.resize_with(plan.levels.len(), Vec::new);
    s.filled.clear();
    s.filled.resize(plan.levels.len(), false);
    fill_level(plan, region, s, 0);

    // Coarse bounds everywhere, and the best of each tile.
    let tiles_x = s.win.stride / LANES;
    let stride = s.win.stride;
    s.row.resize(stride, 0.0);
    s.order.clear();
    for y in 0..ny {
        let r = &s.win.r[y * stride..(y + 1) * stride];
        kernels::bound_row(&plan.levels[0], &s.maps[0], &s.offsets[0], y, r, &mut s.row);
        for t in 0..tiles_x {
            let x0 = t * LANES;
            let valid = (nx - x0).min(LANES);
            let top = s.row[x0..x0 + valid]
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max);
            s.order.push(entry(top, y * tiles_x + t));
        }
    }

    // The best-bounded tiles first, best first, to raise the threshold early; then every
    // tile in raster order (neighbouring tiles share map rows in cache), skipping those
    // already visited and those whose bound no longer reaches the threshold.
    let mut v = Visit {
        plan,
        region,
        tiles_x,
        margin,
        floor,
        best: None,
        theta: floor,
    };
    s.top.clear();
    s.top.extend_from_slice(&s.order);
    let first = FIRST_TILES.min(s.top.len());
    if first > 0 && first < s.top.len() {
        s.top.select_nth_unstable_by(first - 1, |a, b| b.cmp(a));
    }
    s.top.truncate(first);
    s.top.sort_unstable_by(|a, b| b.cmp(a));
    s.seen.clear();
    s.seen.resize(s.order.len(), false);
    for k in 0..s.top.len() {
        let e = s.top[k];
        s.seen[tile_of(e)] = true;
        if reaches(e, v.theta) {
            v.tile(s, tile_of(e));
        }
    }
    for k in 0..s.order.len() {
        let e = s.order[k];
        if !s.seen[tile_of(e)] && reaches(e, v.theta) {
            v.tile(s, tile_of(e));
        }
    }
    conclude(plan, &s.scored, margin, floor)
}

/// One search's visits of tiles, and the best position so far.
struct Visit<'a, 'b> {
    plan: &'a Plan,
    region: &'a ImageView<'b>,
    tiles_x: usize,
    margin: f64,
    floor: f64,
    best: Option<Peak>,
    /// Positions whose bound is below this cannot matter: `best - margin`, or the floor.
    theta: f64,
}

impl Visit<'_, '_> {
    /// Bounds the tile's positions level by level and scores the survivors exactly.
    fn tile(&mut self, s: &mut Scratch, tile: usize) {
        let (plan, region) = (self.plan, self.region);
        let (y, x0) = (tile / self.tiles_x, (tile % self.tiles_x) * LANES);
        let valid = (s.win.nx - x0).min(LANES);
        let at = y * s.win.stride + x0;
        let mut keep = [false; LANES];
        keep[..valid].fill(true);
        let mut ub = [0.0f32; LANES];
        // Every partition in turn (the coarse one again: its rows were not kept), each on
        // the lanes still alive.
        for level in 0..plan.levels.len() {
            if !keep.iter().any(|&k| k) {
                return;
            }
            fill_level(plan, region, s, level);
            if level > 0 {
                // The map rows this tile's blocks read: its row and the template's height below.
                for m in &mut s.maps[level] {
                    m.fill_rows(region, y..y + plan.th, &mut s.boxes);
                }
            }
            let r = &s.win.r[at..at + LANES];
            kernels::bound_tile(
                &plan.levels[level],
                &s.maps[level],
                &s.offsets[level],
                x0,
                y,
                r,
                &mut ub,
            );
            for (kp, &u) in keep.iter_mut().zip(&ub) {
                *kp = *kp && u as f64 >= self.theta;
            }
        }
        for (l, &kp) in keep.iter().enumerate() {
            if kp {
                let p = score_at(plan, region, s, x0 + l, y);
                if self.best.is_none_or(|b| p.beats(&b)) {
                    self.best = Some(p);
                    self.theta = (p.score - self.margin).max(self.floor);
                }
            }
        }
    }
}

/// An order entry for a tile: its best bound's ordered bits, then the tile (lower first).
fn entry(bound: f32, tile: usize) -> u64 {
    (ordered(bound) as u64) << 32 | (u32::MAX - tile as u32) as u64
}

/// The tile of an order entry.
fn tile_of(e: u64) -> usize {
    (u32::MAX - e as u32) as usize
}

/// True when a tile whose order entry is `e` may hold a position at `theta`.
fn reaches(e: u64, theta: f64) -> bool {
    // Undo the ordering and compare in f64, so that no rounding of theta skips a tile.
    let key = (e >> 32) as u32;
    let bits = if key & 0x8000_0000 != 0 {
        key & 0x7fff_ffff
    } else {
        !key
    };
    f32::from_bits(bits) as f64 >= theta
}

/// Scores one position exactly and remembers it.
fn score_at(plan: &Plan, region: &ImageView, s: &mut Scratch, x: usize, y: usize) -> Peak {
    let score = exact_score(plan, region, x, y);
    let p = Peak { x, y, score };
    s.scored.push(p);
    p
}

fn fill_level(plan: &Plan, region: &ImageView, s: &mut Scratch, level: usize) {
    if !s.filled[level] {
        // The coarse level is read at every position: its maps in f32 (see `maps::BlockMap`),
        // filled at once; the finer ones are filled band by band where tiles need them.
        let coarse = level == 0;
        maps::fill_level(
            &mut s.maps[level],
            &plan.levels[level],
            region,
            coarse,
            coarse,
            &mut s.boxes,
        );
        kernels::block_offsets(&plan.levels[level], &s.maps[level], &mut s.offsets[level]);
        s.filled[level] = true;
    }
}

/// The best scored position and its rival.
fn conclude(plan: &Plan, scored: &[Peak], margin: f64, floor: f64) -> Option<Found> {
    let best = scored
        .iter()
        .copied()
        .reduce(|a, b| if b.beats(&a) { b } else { a })?;
    if best.score < floor {
        return None;
    }
    let rival = scored
        .iter()
        .copied()
        .filter(|p| p.score >= best.score - margin)
        .filter(|p| p.x.abs_diff(best.x) >= plan.tw || p.y.abs_diff(best.y) >= plan.th)
        .reduce(|a, b| if b.beats(&a) { b } else { a });
    Some(Found { best, rival })
}

#[cfg(test)]
mod tests;
