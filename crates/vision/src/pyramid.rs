//! Image pyramids for coarse-to-fine search: each level halves the previous
//! one by averaging 2x2 blocks, in buffers the caller keeps between frames.

use crate::ImageView;

/// Halves `src` into `dst` (packed), averaging each 2x2 block with rounding.
///
/// The result is `floor(w / 2) x floor(h / 2)`; an odd last column or row is dropped, so that
/// pixel `(x, y)` of the result covers exactly pixels `2x..2x+2, 2y..2y+2` of the source.
/// Returns the new width and height.
pub fn downsample_2x_into(src: &ImageView, dst: &mut Vec<u8>) -> (usize, usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { downsample_avx2(src, dst) };
        }
    }
    downsample_generic(src, dst)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn downsample_avx2(src: &ImageView, dst: &mut Vec<u8>) -> (usize, usize) {
    downsample_generic(src, dst)
}

#[inline(always)]
fn downsample_generic(src: &ImageView, dst: &mut Vec<u8>) -> (usize, usize) {
    let (w, h) = (src.width() / 2, src.height() / 2);
    dst.clear();
    dst.resize(w * h, 0);
    if w == 0 {
        return (w, h);
    }
    for (y, out) in dst.chunks_exact_mut(w).enumerate() {
        let (a, b) = (&src.row(2 * y)[..2 * w], &src.row(2 * y + 1)[..2 * w]);
        for ((o, pa), pb) in out.iter_mut().zip(a.chunks_exact(2)).zip(b.chunks_exact(2)) {
            let s = pa[0] as u16 + pa[1] as u16 + pb[0] as u16 + pb[1] as u16;
            *o = ((s + 2) >> 2) as u8;
        }
    }
    (w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_blocks_and_drops_odd_edges() {
        // 5x3: the last column and the last row are dropped.
        let data = [0u8, 2, 10, 11, 99, 4, 6, 12, 13, 99, 77, 77, 77, 77, 77];
        let v = ImageView::packed(&data, 5, 3).expect("fits");
        let mut out = Vec::new();
        assert_eq!(downsample_2x_into(&v, &mut out), (2, 1));
        // (0+2+4+6+2)/4 = 3; (10+11+12+13+2)/4 = 12.
        assert_eq!(out, vec![3, 12]);
        let tiny = ImageView::packed(&data[..1], 1, 1).expect("fits");
        assert_eq!(downsample_2x_into(&tiny, &mut out), (0, 0));
        assert!(out.is_empty());
    }

    #[test]
    fn works_on_strided_sub_views() {
        let data: Vec<u8> = (0..=255).collect(); // 16 x 16, f(x, y) = 16y + x
        let v = ImageView::packed(&data, 16, 16).expect("fits");
        let roi = v.sub(2, 4, 4, 2).expect("inside");
        let mut out = Vec::new();
        assert_eq!(downsample_2x_into(&roi, &mut out), (2, 1));
        // Block (2..4, 4..6): 66, 67, 82, 83 -> mean 74.5 rounds to 75.
        assert_eq!(out[0], 75);
    }
}
