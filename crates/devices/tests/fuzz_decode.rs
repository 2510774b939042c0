//! The image decode path, fuzzed within `cargo test` (a few seconds): every
//! file under `testdata/fuzz/image/` is replayed, then mutations of it and
//! of small PNG, JPEG and TIFF files in every sample layout the encoders
//! write. No input may panic; no single allocation may pass the decode
//! limit whatever the header claims; a decoded image is within the side
//! limit and has exactly its pixels.

use std::io::Cursor;

use devices::imagefile::{decode_gray_into, MAX_DECODED_BYTES, MAX_SIDE_PX};
use image::{DynamicImage, ImageFormat};

#[global_allocator]
static ALLOCATOR: fuzzkit::Watch = fuzzkit::Watch;

fn harness(bytes: &[u8]) -> fuzzkit::Verdict {
    let mut px = Vec::new();
    fuzzkit::Watch::reset();
    let r = decode_gray_into(bytes, None, &mut px);
    let largest = fuzzkit::Watch::largest() as u64;
    if largest > MAX_DECODED_BYTES {
        return Err(format!("an allocation of {largest} bytes ({r:?})"));
    }
    match r {
        Ok((w, h)) => {
            if w as u64 > u64::from(MAX_SIDE_PX) || h as u64 > u64::from(MAX_SIDE_PX) || w == 0 || h == 0 {
                return Err(format!("{w}x{h} decoded"));
            }
            if px.len() != w * h {
                return Err(format!("{} bytes for {w}x{h}", px.len()));
            }
            Ok(true)
        }
        Err(e) => {
            if e.to_string().contains('\n') {
                return Err(format!("a reason on two lines: {e:?}"));
            }
            Ok(false)
        }
    }
}

/// Small images in the layouts the encoders write: grey, grey+alpha,
/// RGB, RGBA, 16-bit grey and RGB, as PNG, JPEG (8-bit only) and TIFF.
fn seeds() -> Vec<Vec<u8>> {
    let (w, h) = (13, 7);
    let grey = image::GrayImage::from_fn(w, h, |x, y| image::Luma([(x * 19 + y * 7) as u8]));
    let images = [
        DynamicImage::ImageLuma8(grey.clone()),
        DynamicImage::ImageLuma8(grey).to_luma_alpha8().into(),
        DynamicImage::ImageRgb8(image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([x as u8 * 9, y as u8 * 30, 77])
        })),
        DynamicImage::ImageRgba8(image::RgbaImage::from_fn(w, h, |x, _| {
            image::Rgba([x as u8 * 9, 4, 7, 200])
        })),
        DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(w, h, |x, y| {
            image::Luma([(x * 3000 + y) as u16])
        })),
        DynamicImage::ImageRgb16(image::ImageBuffer::from_fn(w, h, |x, _| {
            image::Rgb([x as u16 * 900, 1, 65535])
        })),
    ];
    let mut out = Vec::new();
    for img in &images {
        for format in [ImageFormat::Png, ImageFormat::Jpeg, ImageFormat::Tiff] {
            let mut bytes = Vec::new();
            // JPEG takes neither 16-bit samples nor alpha: those are skipped.
            if img.write_to(&mut Cursor::new(&mut bytes), format).is_ok() {
                out.push(bytes);
            }
        }
    }
    out
}

#[test]
fn the_image_decoder_survives_its_corpus_and_mutations_of_it() {
    let seeds = seeds();
    assert!(seeds.len() >= 14, "{} seeds", seeds.len());
    for s in &seeds {
        assert_eq!(harness(s), Ok(true), "a seed does not decode");
    }
    let tokens: &[&[u8]] = &[
        b"IEND",
        b"IDAT",
        b"\xff\xd9",
        b"\xff\xda",
        b"\xff\xc0",
        b"\xff\xc2",
        b"\xff\xdd\x00\x04\x00\x01",
        b"\x00\x00\x4e\x20",
        b"\x20\x4e\x00\x00",
        b"\xff\xff",
    ];
    let campaign = fuzzkit::Campaign::new("image").max_len(4096).tokens(tokens);
    let n = 200_000;
    let out = campaign.run(harness, n, seeds);
    let m = out.mutations;
    eprintln!(
        "image: {} corpus files, {} of {m} mutations decoded",
        out.corpus, out.productive
    );
    // Mutations of valid files must often still get through, or the run tests only the first check.
    assert!(
        out.productive > m / 50,
        "only {} of {m} mutations decoded",
        out.productive
    );
}
