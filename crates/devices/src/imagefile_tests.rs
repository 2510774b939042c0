use super::*;

/// A PNG made chunk by chunk: the header says `width` x `height` of
/// `color` (PNG colour type) at `depth` bits, whatever the data holds.
fn png_claiming(width: u32, height: u32, depth: u8, color: u8, idat: &[u8]) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8; 4], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend_from_slice(&crc32fast::hash(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[depth, color, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", idat);
    chunk(b"IEND", &[]);
    out
}

fn encoded(format: ImageFormat, w: u32, h: u32) -> Vec<u8> {
    let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([((x * 7 + y * 3) % 251) as u8]));
    let mut out = Vec::new();
    DynamicImage::ImageLuma8(img)
        .write_to(&mut Cursor::new(&mut out), format)
        .expect("encode");
    out
}

fn decode(bytes: &[u8]) -> Result<(usize, usize), DecodeError> {
    decode_gray_into(bytes, None, &mut Vec::new())
}

#[test]
fn png_round_trip_and_clear_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let data: Vec<u8> = (0..12u8).map(|v| v * 20).collect();
    let view = ImageView::packed(&data, 4, 3).expect("fits");
    let path = dir.path().join("a.png");
    save_gray_png(&path, &view).expect("write");
    let back = load_gray(&path).expect("read");
    assert_eq!((back.width, back.height), (4, 3));
    assert_eq!(back.data, data);

    let missing = load_gray(&dir.path().join("missing.png")).expect_err("missing");
    assert!(missing.to_string().contains("missing.png"));
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"\x89PNG\r\n\x1a\n truncated").expect("write junk");
    let err = load_gray(&junk).expect_err("junk");
    assert!(matches!(err, ImageFileError::Decode { .. }), "{err}");
    let empty = dir.path().join("empty.png");
    std::fs::write(&empty, b"").expect("write");
    let err = load_gray(&empty).expect_err("empty").to_string();
    assert!(
        err.ends_with("empty.png: cannot decode: the file is empty"),
        "{err}"
    );
}

#[test]
fn every_format_decodes_whole_and_is_refused_cut_short() {
    for format in [ImageFormat::Png, ImageFormat::Jpeg, ImageFormat::Tiff] {
        let whole = encoded(format, 96, 64);
        assert_eq!(decode(&whole), Ok((96, 64)), "{format:?}");
        // Every cut, from just after the signature to one byte short of the end.
        for cut in (SNIFF_BYTES..whole.len()).step_by(7).chain([whole.len() - 1]) {
            let r = decode(&whole[..cut]);
            assert!(
                r.is_err(),
                "{format:?} cut at {cut} of {} decoded as {r:?}",
                whole.len()
            );
        }
    }
}

#[test]
fn a_jpeg_cut_in_half_is_truncated_not_a_grey_frame() {
    let whole = encoded(ImageFormat::Jpeg, 128, 128);
    // The decoder by itself fills the missing half in and calls it an image.
    let lenient = image::load_from_memory_with_format(&whole[..whole.len() / 2], ImageFormat::Jpeg);
    assert!(lenient.is_ok(), "the decoder alone refuses it: {lenient:?}");
    let err = decode(&whole[..whole.len() / 2]).expect_err("half a JPEG");
    assert_eq!(
        err,
        DecodeError::Truncated("the image data has no end-of-image marker")
    );
    assert_eq!(
        err.to_string(),
        "truncated: the image data has no end-of-image marker"
    );
}

#[test]
fn a_png_cut_before_iend_is_truncated() {
    let whole = encoded(ImageFormat::Png, 40, 30);
    let err = decode(&whole[..whole.len() - 12]).expect_err("no IEND");
    assert_eq!(err, DecodeError::Truncated("the file ends before its IEND chunk"));
    let err = decode(&whole[..whole.len() - 13]).expect_err("cut inside the last IDAT");
    assert_eq!(err, DecodeError::Truncated("the file ends inside a chunk"));
}

#[test]
fn headers_claiming_too_many_pixels_are_refused_before_decoding() {
    // 20000 x 20000 grey: 400 MB of pixels behind a few dozen bytes.
    let err = decode(&png_claiming(20_000, 20_000, 8, 0, &[])).expect_err("too large");
    assert_eq!(
        err,
        DecodeError::TooLarge {
            width: 20_000,
            height: 20_000
        }
    );
    assert_eq!(
        err.to_string(),
        "20000x20000 pixels is larger than the 8192x8192 accepted"
    );
    assert!(matches!(
        decode(&png_claiming(8193, 1, 8, 0, &[])),
        Err(DecodeError::TooLarge { .. })
    ));
    // Full size at 16-bit RGBA is 512 MiB: within the sides, over the memory limit.
    let err = decode(&png_claiming(8192, 8192, 16, 6, &[])).expect_err("too much memory");
    assert_eq!(err, DecodeError::TooMuchMemory);
    assert_eq!(err.to_string(), "decoding needs more than the 256 MiB allowed");
}

#[test]
fn the_largest_accepted_sides_decode() {
    assert_eq!(decode(&encoded(ImageFormat::Png, 8192, 2)), Ok((8192, 2)));
    assert_eq!(decode(&encoded(ImageFormat::Png, 2, 8192)), Ok((2, 8192)));
}

#[test]
fn streams_and_foreign_files_are_refused_from_their_first_bytes() {
    let err = load_gray(Path::new("/dev/zero"))
        .expect_err("endless zeros")
        .to_string();
    assert_eq!(
        err,
        "/dev/zero: cannot decode: not a PNG, JPEG or TIFF image (it starts 00 00 00 00 00 00 00 00)"
    );
    let err = decode(b"BM\x36\0\0\0\0\0\0\0\x36\0\0\0\x28\0").expect_err("bmp");
    assert_eq!(err.to_string(), "Bmp is not read here: PNG, JPEG or TIFF only");
    let png = encoded(ImageFormat::Png, 8, 8);
    let err = decode_gray_into(&png, Some(ImageFormat::Jpeg), &mut Vec::new()).expect_err("not a jpeg");
    assert_eq!(err.to_string(), "Png is not read here: Jpeg expected");
}

#[test]
fn files_over_the_size_limit_are_refused_unread() {
    let dir = tempfile::tempdir().expect("temp dir");
    let big = dir.path().join("big.tif");
    let f = std::fs::File::create(&big).expect("create");
    f.set_len(MAX_FILE_BYTES + 1).expect("sparse file");
    let err = load_gray(&big).expect_err("too big");
    assert!(matches!(err, ImageFileError::Io { .. }), "{err}");
    assert_eq!(rig::Error::kind(&err), ErrorKind::InvalidInput);
    assert!(
        err.to_string()
            .ends_with("big.tif: larger than the 256 MiB allowed"),
        "{err}"
    );
}
