//! Helpers shared by the unit tests: a seeded generator and the normalised
//! cross-correlation written straight from its definition.

use crate::ImageView;

/// A seeded xorshift generator for test pictures.
#[derive(Debug)]
pub(crate) struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn bits(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// A uniform number in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.bits() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The NCC map of `templ` over `image` from the definition, in f64 (zero-mean: OpenCV's
/// `TM_CCOEFF_NORMED`; otherwise `TM_CCORR_NORMED`); 0 where either side has no energy.
pub(crate) fn naive_ncc(image: &ImageView, templ: &ImageView, zero_mean: bool) -> Vec<f64> {
    let (tw, th) = (templ.width(), templ.height());
    let (w, h) = (image.width() - tw + 1, image.height() - th + 1);
    let n = (tw * th) as f64;
    let t: Vec<f64> = templ.rows().flatten().map(|&v| v as f64).collect();
    let tm = if zero_mean { t.iter().sum::<f64>() / n } else { 0.0 };
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let f: Vec<f64> = (0..th)
                .flat_map(|j| image.row(y + j)[x..x + tw].iter().map(|&v| v as f64))
                .collect();
            let fm = if zero_mean { f.iter().sum::<f64>() / n } else { 0.0 };
            let (mut c, mut gg, mut ff) = (0.0, 0.0, 0.0);
            for (g, v) in t.iter().zip(&f) {
                c += (g - tm) * (v - fm);
                gg += (g - tm) * (g - tm);
                ff += (v - fm) * (v - fm);
            }
            out.push(if gg * ff > 1e-9 { c / (gg * ff).sqrt() } else { 0.0 });
        }
    }
    out
}
