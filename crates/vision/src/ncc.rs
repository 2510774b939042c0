//! Normalised cross-correlation of a template over an image.
//!
//! Two scores, both computed from exact integer sums and divided once in `f64`:
//! - [`match_template_into`]: the paper's Eq. 10, OpenCV's `TM_CCORR_NORMED`,
//!   `R(x, y) = sum g*f / sqrt(sum g^2 * sum f^2)` over the template's footprint;
//! - [`match_template_zncc_into`]: zero-mean NCC, OpenCV's `TM_CCOEFF_NORMED`, the
//!   same with the means of template and window removed. It is near 0 on a blank
//!   background where `TM_CCORR_NORMED` is near 1, which is why the tip finder uses it.
//!
//! A window (or template) with zero energy scores 0, as in OpenCV.
//! The brute-force map costs `O(positions * template area)`; the tip finder
//! ([`crate::TipFinder`]) runs the same kernels coarse-to-fine on a pyramid.

use crate::{ImageView, VisionError};

/// How many products of two 8-bit values (each <= 65025) a `u32` can sum: 66051.
const U32_PRODUCTS: usize = (u32::MAX / 65025) as usize;

/// Size `(W - w + 1, H - h + 1)` of the score map of `templ` over `image`.
///
/// # Errors
/// [`VisionError::InvalidParameter`] when the template is empty or larger than the image.
pub fn match_map_size(image: &ImageView, templ: &ImageView) -> Result<(usize, usize), VisionError> {
    if templ.is_empty() {
        return Err(VisionError::InvalidParameter {
            what: "the template has no pixels".into(),
        });
    }
    if templ.width() > image.width() || templ.height() > image.height() {
        return Err(VisionError::InvalidParameter {
            what: format!(
                "the image ({}x{}) is smaller than the template ({}x{})",
                image.width(),
                image.height(),
                templ.width(),
                templ.height()
            ),
        });
    }
    Ok((
        image.width() - templ.width() + 1,
        image.height() - templ.height() + 1,
    ))
}

/// The full `TM_CCORR_NORMED` map (paper Eq. 10) of `templ` over `image`, into `out`.
///
/// `out` is row-major, `(W - w + 1) x (H - h + 1)` (see [`match_map_size`]); entry `(x, y)` scores
/// the template with its top-left corner at `(x, y)`: `sum g*f / sqrt(sum g^2 * sum f^2)`.
///
/// # Errors
/// [`VisionError::InvalidParameter`] when the template is empty or larger than the image, or
/// `out` does not have exactly the map's length.
pub fn match_template_into(image: &ImageView, templ: &ImageView, out: &mut [f32]) -> Result<(), VisionError> {
    full_map(image, templ, out, Score::Ccorr)
}

/// The full zero-mean NCC (`TM_CCOEFF_NORMED`) map of `templ` over `image`, into `out`.
///
/// Laid out as [`match_template_into`]; values lie in `[-1, 1]`, 0 where the window or the
/// template is flat.
///
/// # Errors
/// As [`match_template_into`].
pub fn match_template_zncc_into(
    image: &ImageView,
    templ: &ImageView,
    out: &mut [f32],
) -> Result<(), VisionError> {
    full_map(image, templ, out, Score::Zncc)
}

/// As [`match_template_into`], returning a new map.
///
/// # Errors
/// As [`match_template_into`].
pub fn match_template(image: &ImageView, templ: &ImageView) -> Result<Vec<f32>, VisionError> {
    let (w, h) = match_map_size(image, templ)?;
    let mut out = vec![0.0; w * h];
    match_template_into(image, templ, &mut out)?;
    Ok(out)
}

fn full_map(image: &ImageView, templ: &ImageView, out: &mut [f32], score: Score) -> Result<(), VisionError> {
    let (w, h) = match_map_size(image, templ)?;
    if out.len() != w * h {
        return Err(VisionError::InvalidParameter {
            what: format!(
                "the output holds {} scores, the {w}x{h} map needs {}",
                out.len(),
                w * h
            ),
        });
    }
    let stats = TemplateStats::of(templ);
    let mut scratch = Scratch::default();
    scores_into(
        image,
        templ,
        &stats,
        Positions {
            x: 0,
            y: 0,
            nx: w,
            ny: h,
        },
        score,
        &mut scratch,
        out,
    );
    Ok(())
}

/// Which normalised score to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Score {
    /// `TM_CCORR_NORMED`.
    Ccorr,
    /// `TM_CCOEFF_NORMED`.
    Zncc,
}

/// Exact sums over a template's pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct TemplateStats {
    /// Number of pixels.
    pub n: u64,
    /// Sum of the pixels.
    pub sum: u64,
    /// Sum of their squares.
    pub sum_sq: u64,
}

impl TemplateStats {
    /// The sums of `templ`.
    pub fn of(templ: &ImageView) -> Self {
        let (sum, sum_sq) = crate::focus::pixel_sums(templ);
        Self {
            n: (templ.width() * templ.height()) as u64,
            sum,
            sum_sq,
        }
    }

    /// `n * sum_sq - sum^2`: n^2 times the variance; 0 for a flat template.
    pub fn spread(&self) -> u128 {
        self.n as u128 * self.sum_sq as u128 - self.sum as u128 * self.sum as u128
    }
}

/// A rectangle of template positions (top-left corners) in an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Positions {
    /// First column.
    pub x: usize,
    /// First row.
    pub y: usize,
    /// Number of columns.
    pub nx: usize,
    /// Number of rows.
    pub ny: usize,
}

/// Buffers reused from call to call.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    acc: Vec<u32>,
    corr: Vec<u64>,
    col: Vec<u32>,
    col_sq: Vec<u64>,
    win: Vec<u64>,
    win_sq: Vec<u64>,
}

/// Scores of `templ` at every position of `pos` in `image`, row-major into `out[..nx * ny]`.
///
/// The caller guarantees that every position keeps the template inside the image.
pub(crate) fn scores_into(
    image: &ImageView,
    templ: &ImageView,
    stats: &TemplateStats,
    pos: Positions,
    score: Score,
    s: &mut Scratch,
    out: &mut [f32],
) {
    let count = pos.nx * pos.ny;
    s.corr.clear();
    s.corr.resize(count, 0);
    correlate_any(image, templ, pos, &mut s.acc, &mut s.corr);
    window_sums(image, templ.width(), templ.height(), pos, s);
    let t_spread = stats.spread() as f64;
    let t_energy = stats.sum_sq as f64;
    let sums = s.corr.iter().zip(&s.win).zip(&s.win_sq);
    for (o, ((&c, &sf), &sf2)) in out[..count].iter_mut().zip(sums) {
        *o = match score {
            Score::Ccorr => {
                let den = t_energy * sf2 as f64;
                if den > 0.0 {
                    (c as f64 / den.sqrt()) as f32
                } else {
                    0.0
                }
            }
            Score::Zncc => {
                // Exact integers up to here: n*c and sum products fit i128 with room.
                let num = stats.n as i128 * c as i128 - stats.sum as i128 * sf as i128;
                let w_spread = stats.n as i128 * sf2 as i128 - sf as i128 * sf as i128;
                let den = t_spread * w_spread as f64;
                if den > 0.0 {
                    ((num as f64 / den.sqrt()).clamp(-1.0, 1.0)) as f32
                } else {
                    0.0
                }
            }
        };
    }
}

/// `sum f` and `sum f^2` of every `tw x th` window at `pos`, into `s.win` and `s.win_sq`.
fn window_sums(image: &ImageView, tw: usize, th: usize, pos: Positions, s: &mut Scratch) {
    let cols = pos.nx + tw - 1;
    s.col.clear();
    s.col.resize(cols, 0);
    s.col_sq.clear();
    s.col_sq.resize(cols, 0);
    s.win.clear();
    s.win.resize(pos.nx * pos.ny, 0);
    s.win_sq.clear();
    s.win_sq.resize(pos.nx * pos.ny, 0);
    let span = |y: usize| &image.row(y)[pos.x..pos.x + cols];
    for y in pos.y..pos.y + th {
        for ((c, q), &p) in s.col.iter_mut().zip(s.col_sq.iter_mut()).zip(span(y)) {
            *c += p as u32;
            *q += p as u64 * p as u64;
        }
    }
    for oy in 0..pos.ny {
        if oy > 0 {
            let (gone, new) = (span(pos.y + oy - 1), span(pos.y + oy - 1 + th));
            for (((c, q), &g), &p) in s.col.iter_mut().zip(s.col_sq.iter_mut()).zip(gone).zip(new) {
                *c = *c + p as u32 - g as u32;
                *q = *q + p as u64 * p as u64 - g as u64 * g as u64;
            }
        }
        let (mut a, mut b) = (0u64, 0u64);
        for x in 0..tw {
            a += s.col[x] as u64;
            b += s.col_sq[x];
        }
        let row = oy * pos.nx;
        s.win[row] = a;
        s.win_sq[row] = b;
        for x in 1..pos.nx {
            a = a + s.col[x + tw - 1] as u64 - s.col[x - 1] as u64;
            b = b + s.col_sq[x + tw - 1] - s.col_sq[x - 1];
            s.win[row + x] = a;
            s.win_sq[row + x] = b;
        }
    }
}

fn correlate_any(image: &ImageView, templ: &ImageView, pos: Positions, acc: &mut Vec<u32>, out: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { correlate_avx2(image, templ, pos, acc, out) };
        }
    }
    correlate(image, templ, pos, acc, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn correlate_avx2(image: &ImageView, templ: &ImageView, pos: Positions, acc: &mut Vec<u32>, out: &mut [u64]) {
    correlate(image, templ, pos, acc, out)
}

/// Adds `sum_j sum_i g(i, j) * f(x + i, y + j)` for every position of `pos` into `out`.
///
/// Shaped as one multiply-add of a template pixel over a whole row of positions at a time
/// (contiguous, vectorises), in `u32` lanes over bands of the template small enough that
/// the lanes cannot overflow, flushed to `u64` after each band.
#[inline(always)]
fn correlate(image: &ImageView, templ: &ImageView, pos: Positions, acc: &mut Vec<u32>, out: &mut [u64]) {
    let (tw, th) = (templ.width(), templ.height());
    let band_cols = tw.min(U32_PRODUCTS);
    let band_rows = (U32_PRODUCTS / band_cols).max(1);
    acc.clear();
    acc.resize(pos.nx, 0);
    for oy in 0..pos.ny {
        let out_row = &mut out[oy * pos.nx..(oy + 1) * pos.nx];
        let mut j0 = 0;
        while j0 < th {
            let j1 = (j0 + band_rows).min(th);
            let mut i0 = 0;
            while i0 < tw {
                let i1 = (i0 + band_cols).min(tw);
                acc.fill(0);
                for j in j0..j1 {
                    let trow = &templ.row(j)[i0..i1];
                    let irow = image.row(pos.y + oy + j);
                    for (i, &t) in trow.iter().enumerate() {
                        let start = pos.x + i0 + i;
                        let src = &irow[start..start + pos.nx];
                        let t = t as u16;
                        // t * p <= 255 * 255 fits u16: a 16-bit multiply, widened to add.
                        for (a, &p) in acc.iter_mut().zip(src) {
                            *a += (t * p as u16) as u32;
                        }
                    }
                }
                for (o, &a) in out_row.iter_mut().zip(acc.iter()) {
                    *o += a as u64;
                }
                i0 = i1;
            }
            j0 = j1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::naive_ncc;
    use proptest::prelude::*;

    #[test]
    fn a_cut_out_patch_scores_one_where_it_was_cut() {
        let (w, h) = (40, 30);
        let mut state = 0x2545_f491_u32;
        let data: Vec<u8> = (0..w * h)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state >> 24) as u8
            })
            .collect();
        let image = ImageView::packed(&data, w, h).expect("fits");
        let templ = image.sub(13, 9, 7, 5).expect("inside");
        let (mw, mh) = match_map_size(&image, &templ).expect("fits");
        assert_eq!((mw, mh), (34, 26));
        for zm in [false, true] {
            let mut map = vec![0.0; mw * mh];
            if zm {
                match_template_zncc_into(&image, &templ, &mut map).expect("ok");
            } else {
                match_template_into(&image, &templ, &mut map).expect("ok");
            }
            let best = (0..map.len())
                .max_by(|&a, &b| map[a].total_cmp(&map[b]))
                .expect("non-empty");
            assert_eq!((best % mw, best / mw), (13, 9));
            assert!((map[best] - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn bad_sizes_are_errors_not_panics() {
        let data = vec![1u8; 100];
        let image = ImageView::packed(&data, 10, 10).expect("fits");
        let big = ImageView::packed(&data, 20, 5).expect("fits");
        let mut out = vec![0.0; 10];
        assert!(matches!(
            match_template_into(&image, &big, &mut out),
            Err(VisionError::InvalidParameter { .. })
        ));
        let empty = ImageView::packed(&[], 0, 0).expect("fits");
        assert!(match_template_into(&image, &empty, &mut out).is_err());
        let templ = image.sub(0, 0, 3, 3).expect("inside");
        let mut short = vec![0.0; 5];
        assert!(match_template_into(&image, &templ, &mut short).is_err());
    }

    #[test]
    fn black_windows_and_flat_templates_score_zero() {
        let mut data = vec![0u8; 64];
        data[63] = 200;
        let image = ImageView::packed(&data, 8, 8).expect("fits");
        let flat = [50u8; 4];
        let templ = ImageView::packed(&flat, 2, 2).expect("fits");
        let mut map = vec![1.0; 49];
        match_template_into(&image, &templ, &mut map).expect("ok");
        assert_eq!(map[0], 0.0, "a black window has no energy");
        assert!(
            (map[48] - 0.5).abs() < 1e-6,
            "one of four pixels lit: 200*50 / sqrt(4*2500 * 40000)"
        );
        match_template_zncc_into(&image, &templ, &mut map).expect("ok");
        assert!(
            map.iter().all(|&v| v == 0.0),
            "a flat template has no zero-mean signal"
        );
    }

    #[test]
    fn wide_templates_use_several_bands_exactly() {
        // 300 x 250 = 75000 pixels: more products than one u32 band holds.
        let (w, h) = (304, 252);
        let data: Vec<u8> = (0..w * h).map(|i| (255 - (i * 7919) % 97) as u8).collect();
        let image = ImageView::packed(&data, w, h).expect("fits");
        let templ = image.sub(2, 1, 300, 250).expect("inside");
        let mut map = vec![0.0; 5 * 3];
        match_template_into(&image, &templ, &mut map).expect("ok");
        let want = naive_ncc(&image, &templ, false);
        for (a, b) in map.iter().zip(&want) {
            assert!((*a as f64 - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert!((map[5 + 2] - 1.0).abs() < 1e-6);
    }

    proptest! {
        #[test]
        fn maps_match_the_definitions(
            (w, h, pad, data, tx, ty, tw, th) in (2usize..30, 2usize..20, 0usize..5).prop_flat_map(|(w, h, pad)| {
                let len = (h - 1) * (w + pad) + w;
                (Just(w), Just(h), Just(pad), proptest::collection::vec(any::<u8>(), len),
                 0..w, 0..h).prop_flat_map(|(w, h, pad, data, tx, ty)| {
                    (Just(w), Just(h), Just(pad), Just(data), Just(tx), Just(ty), 1..=w - tx, 1..=h - ty)
                })
            })
        ) {
            let image = ImageView::new(&data, w, h, w + pad).expect("fits");
            let templ = image.sub(tx, ty, tw, th).expect("inside");
            let (mw, mh) = match_map_size(&image, &templ).expect("fits");
            let mut map = vec![0.0; mw * mh];
            match_template_into(&image, &templ, &mut map).expect("ok");
            for (a, b) in map.iter().zip(naive_ncc(&image, &templ, false)) {
                prop_assert!((*a as f64 - b).abs() < 1e-5, "ccorr {} vs {}", a, b);
            }
            match_template_zncc_into(&image, &templ, &mut map).expect("ok");
            for (a, b) in map.iter().zip(naive_ncc(&image, &templ, true)) {
                prop_assert!((*a as f64 - b).abs() < 1e-4, "zncc {} vs {}", a, b);
            }
        }
    }
}
