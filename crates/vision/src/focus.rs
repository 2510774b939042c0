//! Focus metrics: how sharp a view (or a region of interest) is.
//!
//! Every metric is computed with exact integer sums, so a score is the same
//! number on every machine; only the final division (for the normalised and
//! variance metrics) happens in `f64`. The inner loops are plain safe Rust
//! shaped so that the compiler vectorises them; on x86-64 the same source is
//! also compiled for AVX2 and AVX-512BW and picked at run time, because the
//! baseline (SSE2) code is 3-5x slower on the pixel loops. Brenner and the
//! pixel sums (normalised variance) have hand-written AVX-512BW kernels
//! (`focus_avx512`), which is where the compiler's vectorisation fell short of
//! OpenCV. The versions differ in speed only: integer sums do not depend on
//! the order of addition, and the tests hold every version to the portable one.

use crate::ImageView;

/// A focus (sharpness) measure, as used by the autofocus search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FocusMetric {
    /// Brenner gradient (paper Eq. 1): `sum_y sum_{x<w-2} (f(x+2,y) - f(x,y))^2`, an exact integer.
    Brenner,
    /// Tenengrad (Eq. 2): `sum (Gx^2 + Gy^2)` of the 3x3 Sobel gradients over the interior pixels
    /// (one pixel in from every edge), an exact integer.
    Tenengrad,
    /// Normalised variance (Eqs. 3-4): `(1 / (N * mean)) * sum (f - mean)^2` over all N pixels;
    /// 0 for a black view.
    NormVar,
    /// Variance of the Laplacian: population variance of `[0 1 0; 1 -4 1; 0 1 0] * f` over the
    /// interior pixels.
    Laplacian,
}

impl FocusMetric {
    /// Every metric, in the order of the paper.
    pub const ALL: [FocusMetric; 4] = [Self::Brenner, Self::Tenengrad, Self::NormVar, Self::Laplacian];

    /// The three metrics the paper compares (its Figure 4 and Table 2).
    pub const PAPER: [FocusMetric; 3] = [Self::Brenner, Self::Tenengrad, Self::NormVar];

    /// The metric's name on the command line: `brenner`, `tenengrad`, `normvar` or `laplacian`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Brenner => "brenner",
            Self::Tenengrad => "tenengrad",
            Self::NormVar => "normvar",
            Self::Laplacian => "laplacian",
        }
    }

    /// The metric called `s` (as [`FocusMetric::name`] spells it, any case), or `None`.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s.trim()))
    }
}

/// The metric's value for a view; larger means sharper.
///
/// Brenner and Tenengrad are exact integers (converted to `f64`, exact below 2^53); the others
/// are ratios of exact integer sums. A view too small for a metric's stencil scores 0.
pub fn focus_score(view: &ImageView, metric: FocusMetric) -> f64 {
    match metric {
        FocusMetric::Brenner => brenner(view) as f64,
        FocusMetric::Tenengrad => tenengrad(view) as f64,
        FocusMetric::NormVar => normalized_variance(view),
        FocusMetric::Laplacian => laplacian_variance(view),
    }
}

/// Brenner gradient (Eq. 1): `sum over rows, x in 0..w-2, of (f(x+2,y) - f(x,y))^2`, exact.
///
/// Views narrower than 3 pixels score 0.
pub fn brenner(view: &ImageView) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        if view.width() <= crate::focus_avx512::MAX_WIDTH && std::arch::is_x86_feature_detected!("avx512bw") {
            // SAFETY: the CPU supports AVX-512BW and the rows fit, checked on the line above.
            return unsafe { crate::focus_avx512::brenner(view) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { x86::brenner_avx2(view) };
        }
    }
    brenner_portable(view)
}

/// Tenengrad: `sum (Gx^2 + Gy^2)` of the 3x3 Sobel gradients over the interior pixels, exact.
///
/// Views smaller than 3x3 score 0.
pub fn tenengrad(view: &ImageView) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512bw") {
            // SAFETY: the CPU supports AVX-512BW, checked on the line above.
            return unsafe { x86::tenengrad_avx512(view) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { x86::tenengrad_avx2(view) };
        }
    }
    tenengrad_generic(view)
}

/// Normalised variance: `(1 / (N * mean)) * sum (f - mean)^2` over all pixels.
///
/// Computed as `(N * S2 - S1^2) / (N * S1)` from the exact sums `S1 = sum f`, `S2 = sum f^2`.
/// An empty or all-black view scores 0.
pub fn normalized_variance(view: &ImageView) -> f64 {
    let (s1, s2) = pixel_sums(view);
    let n = (view.width() * view.height()) as u128;
    if n == 0 || s1 == 0 {
        return 0.0;
    }
    let (s1, s2) = (s1 as u128, s2 as u128);
    // N * S2 >= S1^2 by Cauchy-Schwarz, so this cannot underflow.
    let num = n * s2 - s1 * s1;
    num as f64 / (n as f64 * s1 as f64)
}

/// Variance of the Laplacian `[0 1 0; 1 -4 1; 0 1 0]` over the interior pixels.
///
/// Population variance (divided by the number of interior pixels); views smaller than 3x3 score 0.
pub fn laplacian_variance(view: &ImageView) -> f64 {
    let (w, h) = (view.width(), view.height());
    if w < 3 || h < 3 {
        return 0.0;
    }
    let (sum, sum_sq) = laplacian_sums_any(view);
    let n = ((w - 2) * (h - 2)) as i128;
    let num = n * sum_sq as i128 - (sum as i128) * (sum as i128);
    num as f64 / (n as f64 * n as f64)
}

// ---------------------------------------------------------------------------
// Kernels. Each is `#[inline(always)]` so that the per-ISA wrappers in `x86`
// get their own vectorised copy of the very same source.

/// Largest run of squared 8-bit differences whose sum fits an `i32` (65025 * 33025 < 2^31).
const SQ_DIFF_CHUNK: usize = 32768;

/// `sum (a[i] - b[i])^2` over two equally long slices, exact.
///
/// Plain index loops and no closures: a closure is compiled as a function of its own,
/// without the caller's `target_feature`, which would silently undo the AVX versions.
#[inline(always)]
fn sq_diff_sum(a: &[u8], b: &[u8]) -> u64 {
    let n = a.len().min(b.len());
    let mut total = 0u64;
    let mut start = 0;
    while start < n {
        let end = (start + SQ_DIFF_CHUNK).min(n);
        let ca = &a[start..end];
        let cb = &b[start..end];
        let cb = &cb[..ca.len()];
        // i16 differences squared into i32 lanes: the shape that becomes pmaddwd.
        let mut s = 0i32;
        for i in 0..ca.len() {
            let d = ca[i] as i16 - cb[i] as i16;
            s += d as i32 * d as i32;
        }
        total += s as u64;
        start = end;
    }
    total
}

/// Brenner's sum in portable Rust: the reference every faster version must equal.
#[inline(always)]
pub(crate) fn brenner_portable(view: &ImageView) -> u64 {
    let (w, h) = (view.width(), view.height());
    if w < 3 {
        return 0;
    }
    let mut total = 0u64;
    for y in 0..h {
        let r = view.row(y);
        total += sq_diff_sum(&r[2..], &r[..w - 2]);
    }
    total
}

/// Largest run of Sobel terms `Gx^2 + Gy^2 <= 2 * 1020^2` whose sum fits a `u32`.
const SOBEL_CHUNK: usize = 2048;

/// Tenengrad over one interior row, given the rows above, at and below it.
#[inline(always)]
fn tenengrad_row(r0: &[u8], r1: &[u8], r2: &[u8]) -> u64 {
    let n = r1.len() - 2;
    let mut total = 0u64;
    let mut start = 0;
    while start < n {
        let end = (start + SOBEL_CHUNK).min(n);
        let len = end - start;
        // Slices of exactly `len + 2` pixels, so indexing below needs no bounds checks.
        let (a, b, c) = (&r0[start..end + 2], &r1[start..end + 2], &r2[start..end + 2]);
        let (a, b, c) = (&a[..len + 2], &b[..len + 2], &c[..len + 2]);
        let mut s = 0u32;
        for x in 0..len {
            let gx = (a[x + 2] as i16 - a[x] as i16)
                + 2 * (b[x + 2] as i16 - b[x] as i16)
                + (c[x + 2] as i16 - c[x] as i16);
            let gy = (c[x] as i16 + 2 * c[x + 1] as i16 + c[x + 2] as i16)
                - (a[x] as i16 + 2 * a[x + 1] as i16 + a[x + 2] as i16);
            s += (gx as i32 * gx as i32 + gy as i32 * gy as i32) as u32;
        }
        total += s as u64;
        start = end;
    }
    total
}

#[inline(always)]
fn tenengrad_generic(view: &ImageView) -> u64 {
    let (w, h) = (view.width(), view.height());
    if w < 3 || h < 3 {
        return 0;
    }
    let mut total = 0u64;
    for y in 1..h - 1 {
        total += tenengrad_row(view.row(y - 1), view.row(y), view.row(y + 1));
    }
    total
}

/// Largest run of Laplacian terms (`|L| <= 1020`) whose squares sum within a `u32`.
const LAPLACE_CHUNK: usize = 2048;

/// `(sum L, sum L^2)` of the Laplacian over one interior row.
#[inline(always)]
fn laplacian_row(r0: &[u8], r1: &[u8], r2: &[u8]) -> (i64, u64) {
    let n = r1.len() - 2;
    let (mut sum, mut sum_sq) = (0i64, 0u64);
    let mut start = 0;
    while start < n {
        let end = (start + LAPLACE_CHUNK).min(n);
        let len = end - start;
        let (a, b, c) = (
            &r0[start + 1..end + 1],
            &r1[start..end + 2],
            &r2[start + 1..end + 1],
        );
        let (a, b, c) = (&a[..len], &b[..len + 2], &c[..len]);
        let (mut s, mut q) = (0i32, 0u32);
        for x in 0..len {
            let l = a[x] as i16 + c[x] as i16 + b[x] as i16 + b[x + 2] as i16 - 4 * b[x + 1] as i16;
            s += l as i32;
            q += (l as i32 * l as i32) as u32;
        }
        sum += s as i64;
        sum_sq += q as u64;
        start = end;
    }
    (sum, sum_sq)
}

#[inline(always)]
fn laplacian_sums_generic(view: &ImageView) -> (i64, u64) {
    let h = view.height();
    let mut acc = (0i64, 0u64);
    for y in 1..h - 1 {
        let (s, q) = laplacian_row(view.row(y - 1), view.row(y), view.row(y + 1));
        acc.0 += s;
        acc.1 += q;
    }
    acc
}

fn laplacian_sums_any(view: &ImageView) -> (i64, u64) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512bw") {
            // SAFETY: the CPU supports AVX-512BW, checked on the line above.
            return unsafe { x86::laplacian_sums_avx512(view) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { x86::laplacian_sums_avx2(view) };
        }
    }
    laplacian_sums_generic(view)
}

/// Largest run of pixels whose squares sum within an `i32` (255^2 * 32768 < 2^31).
const PIXEL_CHUNK: usize = 32768;

/// `(sum f, sum f^2)` in portable Rust: the reference every faster version must equal.
#[inline(always)]
pub(crate) fn pixel_sums_portable(view: &ImageView) -> (u64, u64) {
    let (mut s1, mut s2) = (0u64, 0u64);
    for y in 0..view.height() {
        let row = view.row(y);
        let mut start = 0;
        while start < row.len() {
            let c = &row[start..(start + PIXEL_CHUNK).min(row.len())];
            let (mut a, mut b) = (0u32, 0i32);
            for &v in c {
                a += v as u32;
                b += v as i16 as i32 * v as i16 as i32;
            }
            s1 += a as u64;
            s2 += b as u64;
            start += c.len();
        }
    }
    (s1, s2)
}

/// `(sum f, sum f^2)` over every pixel of the view, exact.
pub(crate) fn pixel_sums(view: &ImageView) -> (u64, u64) {
    #[cfg(target_arch = "x86_64")]
    {
        if view.width() <= crate::focus_avx512::MAX_WIDTH && std::arch::is_x86_feature_detected!("avx512bw") {
            // SAFETY: the CPU supports AVX-512BW and the rows fit, checked on the line above.
            return unsafe { crate::focus_avx512::pixel_sums(view) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { x86::pixel_sums_avx2(view) };
        }
    }
    pixel_sums_portable(view)
}

/// The kernels above compiled for wider vector units; callers check the CPU first.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;

    #[target_feature(enable = "avx2")]
    pub(super) fn brenner_avx2(view: &ImageView) -> u64 {
        brenner_portable(view)
    }

    #[target_feature(enable = "avx512bw")]
    pub(super) fn tenengrad_avx512(view: &ImageView) -> u64 {
        tenengrad_generic(view)
    }

    #[target_feature(enable = "avx512bw")]
    pub(super) fn laplacian_sums_avx512(view: &ImageView) -> (i64, u64) {
        laplacian_sums_generic(view)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn tenengrad_avx2(view: &ImageView) -> u64 {
        tenengrad_generic(view)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn laplacian_sums_avx2(view: &ImageView) -> (i64, u64) {
        laplacian_sums_generic(view)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn pixel_sums_avx2(view: &ImageView) -> (u64, u64) {
        pixel_sums_portable(view)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn px(v: &ImageView, x: usize, y: usize) -> i64 {
        v.get(x, y).map_or(0, i64::from)
    }

    fn naive_brenner(v: &ImageView) -> u64 {
        let mut s = 0i64;
        for y in 0..v.height() {
            for x in 0..v.width().saturating_sub(2) {
                let d = px(v, x + 2, y) - px(v, x, y);
                s += d * d;
            }
        }
        s as u64
    }

    fn sobel(v: &ImageView, x: usize, y: usize) -> (i64, i64) {
        let f = |dx: usize, dy: usize| px(v, x + dx - 1, y + dy - 1);
        let gx = (f(2, 0) + 2 * f(2, 1) + f(2, 2)) - (f(0, 0) + 2 * f(0, 1) + f(0, 2));
        let gy = (f(0, 2) + 2 * f(1, 2) + f(2, 2)) - (f(0, 0) + 2 * f(1, 0) + f(2, 0));
        (gx, gy)
    }

    fn naive_tenengrad(v: &ImageView) -> u64 {
        let mut s = 0i64;
        for y in 1..v.height().saturating_sub(1) {
            for x in 1..v.width().saturating_sub(1) {
                let (gx, gy) = sobel(v, x, y);
                s += gx * gx + gy * gy;
            }
        }
        s as u64
    }

    fn naive_laplacian_var(v: &ImageView) -> f64 {
        let mut vals = Vec::new();
        for y in 1..v.height().saturating_sub(1) {
            for x in 1..v.width().saturating_sub(1) {
                let l =
                    px(v, x - 1, y) + px(v, x + 1, y) + px(v, x, y - 1) + px(v, x, y + 1) - 4 * px(v, x, y);
                vals.push(l as f64);
            }
        }
        if vals.is_empty() {
            return 0.0;
        }
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        vals.iter().map(|l| (l - mean) * (l - mean)).sum::<f64>() / vals.len() as f64
    }

    fn naive_normvar(v: &ImageView) -> f64 {
        let vals: Vec<f64> = v.rows().flatten().map(|&p| p as f64).collect();
        let n = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / n;
        if mean == 0.0 {
            return 0.0;
        }
        vals.iter().map(|p| (p - mean) * (p - mean)).sum::<f64>() / (n * mean)
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
    }

    #[test]
    fn literal_image_values() {
        // Row 0: 0 10 20 30; row 1: 5 5 5 5; row 2: 0 0 100 0.
        let data = [0u8, 10, 20, 30, 5, 5, 5, 5, 0, 0, 100, 0];
        let v = ImageView::packed(&data, 4, 3).expect("fits");
        // Row 0: (20-0)^2 + (30-10)^2 = 800; row 1: 0; row 2: 100^2 + 0 = 10000.
        assert_eq!(brenner(&v), 10800);
        // Interior (1,1): Gx = (20+10+100) - (0+10+0) = 120, Gy = (0+0+100) - (0+20+20) = 60.
        // Interior (2,1): Gx = (30+10+0) - (10+10+0) = 20, Gy = (0+200+0) - (10+40+30) = 120.
        assert_eq!(tenengrad(&v), 120 * 120 + 60 * 60 + 20 * 20 + 120 * 120);
        assert_eq!(focus_score(&v, FocusMetric::Brenner), 10800.0);
        assert!(close(laplacian_variance(&v), naive_laplacian_var(&v)));
        assert!(close(normalized_variance(&v), naive_normvar(&v)));
    }

    #[test]
    fn tiny_flat_and_black_views_score_zero() {
        let data = [9u8; 16];
        let v = ImageView::packed(&data, 2, 8).expect("fits");
        assert_eq!(brenner(&v), 0);
        assert_eq!(tenengrad(&v), 0);
        assert_eq!(laplacian_variance(&v), 0.0);
        let flat = ImageView::packed(&data, 4, 4).expect("fits");
        for m in FocusMetric::ALL {
            assert_eq!(focus_score(&flat, m), 0.0, "{}", m.name());
        }
        let black = [0u8; 16];
        let b = ImageView::packed(&black, 4, 4).expect("fits");
        assert_eq!(normalized_variance(&b), 0.0);
        let empty = ImageView::packed(&[], 0, 0).expect("fits");
        for m in FocusMetric::ALL {
            assert_eq!(focus_score(&empty, m), 0.0);
        }
    }

    #[test]
    fn names_round_trip() {
        for m in FocusMetric::ALL {
            assert_eq!(FocusMetric::parse(m.name()), Some(m));
        }
        assert_eq!(FocusMetric::parse("Brenner"), Some(FocusMetric::Brenner));
        assert_eq!(FocusMetric::parse("sharpness"), None);
    }

    #[test]
    fn extreme_contrast_does_not_overflow() {
        // Alternating 0/255 columns maximise every term; wide rows cross the chunk sizes.
        let (w, h) = (70_000, 3);
        let data: Vec<u8> = (0..w * h)
            .map(|i| if (i % w) % 4 < 2 { 0 } else { 255 })
            .collect();
        let v = ImageView::packed(&data, w, h).expect("fits");
        assert_eq!(brenner(&v), naive_brenner(&v));
        assert_eq!(tenengrad(&v), naive_tenengrad(&v));
        assert!(close(laplacian_variance(&v), naive_laplacian_var(&v)));
        assert!(close(normalized_variance(&v), naive_normvar(&v)));
    }

    #[test]
    fn sharper_image_scores_higher() {
        // A step edge against the same edge smeared over 8 pixels.
        let (w, h) = (64, 16);
        let sharp: Vec<u8> = (0..w * h).map(|i| if i % w < 32 { 40 } else { 200 }).collect();
        let blurred: Vec<u8> = (0..w * h)
            .map(|i| {
                let x = (i % w) as i64;
                (40 + (160 * (x - 28).clamp(0, 8)) / 8) as u8
            })
            .collect();
        let s = ImageView::packed(&sharp, w, h).expect("fits");
        let b = ImageView::packed(&blurred, w, h).expect("fits");
        for m in [
            FocusMetric::Brenner,
            FocusMetric::Tenengrad,
            FocusMetric::Laplacian,
        ] {
            assert!(focus_score(&s, m) > focus_score(&b, m), "{}", m.name());
        }
    }

    /// Pixels, width, height, stride, and a region of interest inside.
    type StridedCase = (Vec<u8>, usize, usize, usize, (usize, usize, usize, usize));

    fn view_strategy() -> impl Strategy<Value = StridedCase> {
        (1usize..90, 1usize..24, 0usize..9).prop_flat_map(|(w, h, pad)| {
            let stride = w + pad;
            let len = (h - 1) * stride + w;
            (
                proptest::collection::vec(any::<u8>(), len),
                Just(w),
                Just(h),
                Just(stride),
                (0..w, 0..h).prop_flat_map(move |(x, y)| (Just(x), Just(y), 1..=w - x, 1..=h - y)),
            )
        })
    }

    proptest! {
        #[test]
        fn metrics_match_naive_sums_on_strided_rois((data, w, h, stride, (rx, ry, rw, rh)) in view_strategy()) {
            let v = ImageView::new(&data, w, h, stride).expect("fits");
            for view in [v, v.sub(rx, ry, rw, rh).expect("inside")] {
                prop_assert_eq!(brenner(&view), naive_brenner(&view));
                prop_assert_eq!(tenengrad(&view), naive_tenengrad(&view));
                prop_assert!(close(laplacian_variance(&view), naive_laplacian_var(&view)));
                prop_assert!(close(normalized_variance(&view), naive_normvar(&view)));
                prop_assert_eq!(brenner_portable(&view), brenner(&view));
                prop_assert_eq!(pixel_sums_portable(&view), pixel_sums(&view));
                prop_assert_eq!(tenengrad_generic(&view), tenengrad(&view));
            }
        }
    }
}
