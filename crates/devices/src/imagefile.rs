//! Image files at the edge: decode any PNG, JPEG or TIFF to 8-bit mono
//! once, so that everything after works on one kind of frame.
//!
//! Every decode goes through [`decode_gray_into`] and its one set of
//! [`limits`]: at most [`MAX_SIDE_PX`] pixels a side (a large scientific
//! camera's sensor) and [`MAX_DECODED_BYTES`] for the decoder, so a small
//! file that claims a huge image is refused from its header, before any
//! pixel memory is taken. Files are read with a cap of [`MAX_FILE_BYTES`],
//! and a JPEG or PNG that ends before its end marker is refused as
//! truncated, however leniently the decoder would have filled it in.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageDecoder, ImageError, ImageFormat, ImageReader};
use thiserror::Error;
use vision::ImageView;

use crate::bounded::{bytes_text, read_head_then_rest};
use rig::{ErrorKind, Frame};

/// Widest and tallest image accepted, px: a large scientific camera's sensor.
pub const MAX_SIDE_PX: u32 = 8192;
/// Most memory a decoder may take for one image, bytes: a full-size image
/// at four bytes a pixel (8-bit RGBA, 16-bit grey with alpha).
pub const MAX_DECODED_BYTES: u64 = 4 * (MAX_SIDE_PX as u64) * (MAX_SIDE_PX as u64);
/// Largest image file read, bytes (an uncompressed full-size 8-bit RGB TIFF fits).
pub const MAX_FILE_BYTES: u64 = MAX_DECODED_BYTES;
/// Bytes looked at to tell the format before the rest of a file is read.
const SNIFF_BYTES: usize = 16;

/// The decoding limits every image goes through.
pub fn limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(MAX_SIDE_PX);
    l.max_image_height = Some(MAX_SIDE_PX);
    l.max_alloc = Some(MAX_DECODED_BYTES);
    l
}

/// Why bytes are not an image this program reads.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DecodeError {
    /// The file has no bytes.
    #[error("the file is empty")]
    EmptyFile,
    /// The first bytes are no image signature known here.
    #[error("not a PNG, JPEG or TIFF image (it starts {head})")]
    UnknownFormat {
        /// The first bytes, in hex.
        head: String,
    },
    /// A format the build does not read (or not the one expected).
    #[error("{found} is not read here: {wanted}")]
    WrongFormat {
        /// The format found.
        found: String,
        /// What is read instead.
        wanted: String,
    },
    /// The header claims more pixels than [`MAX_SIDE_PX`] a side.
    #[error("{width}x{height} pixels is larger than the {MAX_SIDE_PX}x{MAX_SIDE_PX} accepted")]
    TooLarge {
        /// Claimed width.
        width: u32,
        /// Claimed height.
        height: u32,
    },
    /// Decoding would take more than [`MAX_DECODED_BYTES`].
    #[error("decoding needs more than the {} allowed", bytes_text(MAX_DECODED_BYTES))]
    TooMuchMemory,
    /// The bytes end before the image does.
    #[error("truncated: {0}")]
    Truncated(&'static str),
    /// The header says zero pixels.
    #[error("the image has no pixels")]
    NoPixels,
    /// The decoder's own reason (corrupt data, an unsupported variant).
    #[error("{0}")]
    Corrupt(String),
}

/// Why an image file could not be read or written.
#[derive(Debug, Error)]
pub enum ImageFileError {
    /// The file could not be opened or read, or is larger than [`MAX_FILE_BYTES`].
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason from the OS, or the size limit.
        source: std::io::Error,
    },
    /// The bytes are not a whole image within the limits.
    #[error("{}: cannot decode: {source}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// Why.
        source: DecodeError,
    },
    /// The image could not be encoded or written.
    #[error("{}: cannot write: {reason}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's reason.
        reason: String,
    },
}

impl rig::Error for ImageFileError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
                ErrorKind::Disconnected
            }
            Self::Io { source, .. } if source.kind() == std::io::ErrorKind::FileTooLarge => {
                ErrorKind::InvalidInput
            }
            Self::Io { .. } | Self::Encode { .. } => ErrorKind::Other,
            Self::Decode { .. } => ErrorKind::InvalidInput,
        }
    }
}

/// Reads an image file as an 8-bit mono [`Frame`].
///
/// Colour is converted to luma; 16-bit samples are scaled to 8 bits.
///
/// # Errors
/// [`ImageFileError::Io`] when the file cannot be read or is larger than
/// [`MAX_FILE_BYTES`], and [`ImageFileError::Decode`] when its bytes are
/// not a whole image within [`limits`].
pub fn load_gray(path: &Path) -> Result<Frame, ImageFileError> {
    let mut frame = Frame::new();
    load_gray_into(path, &mut frame)?;
    Ok(frame)
}

/// As [`load_gray`], into a frame the caller owns.
///
/// # Errors
/// As [`load_gray`].
pub fn load_gray_into(path: &Path, frame: &mut Frame) -> Result<(), ImageFileError> {
    let decode = |source: DecodeError| ImageFileError::Decode {
        path: path.to_path_buf(),
        source,
    };
    // Told from the first bytes, so `/dev/zero` or a text file is refused without reading on.
    let sniff = |head: &[u8]| {
        sniff(head)
            .map(drop)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
    };
    let bytes = read_head_then_rest(path, MAX_FILE_BYTES, SNIFF_BYTES, sniff).map_err(|e| match e
        .downcast::<DecodeError>()
    {
        Ok(d) => decode(d),
        Err(source) => ImageFileError::Io {
            path: path.to_path_buf(),
            source,
        },
    })?;
    let (w, h) = decode_gray_into(&bytes, None, &mut frame.data).map_err(decode)?;
    frame.width = w;
    frame.height = h;
    Ok(())
}

/// The format of an image from its first bytes, if it is one read here.
fn sniff(head: &[u8]) -> Result<ImageFormat, DecodeError> {
    if head.is_empty() {
        return Err(DecodeError::EmptyFile);
    }
    let format = image::guess_format(head).map_err(|_| DecodeError::UnknownFormat {
        head: head
            .iter()
            .take(8)
            .map(|b| format!("{b:02x}"))
            .collect::<Vec<_>>()
            .join(" "),
    })?;
    match format {
        ImageFormat::Png | ImageFormat::Jpeg | ImageFormat::Tiff => Ok(format),
        other => Err(DecodeError::WrongFormat {
            found: format!("{other:?}"),
            wanted: "PNG, JPEG or TIFF only".into(),
        }),
    }
}

/// Decodes a whole image file's bytes to 8-bit grey into `dst`; returns (width, height).
///
/// `expect` names the only format taken (an MJPEG frame must be a JPEG);
/// None takes PNG, JPEG or TIFF, told from the bytes. The dimensions are
/// checked against [`MAX_SIDE_PX`] from the header, before any pixel is
/// decoded, and the decoder runs within [`limits`].
///
/// # Errors
/// [`DecodeError`] saying why the bytes are not a whole image within the limits.
pub fn decode_gray_into(
    bytes: &[u8],
    expect: Option<ImageFormat>,
    dst: &mut Vec<u8>,
) -> Result<(usize, usize), DecodeError> {
    let format = sniff(&bytes[..bytes.len().min(SNIFF_BYTES)])?;
    if let Some(want) = expect.filter(|&w| w != format) {
        return Err(DecodeError::WrongFormat {
            found: format!("{format:?}"),
            wanted: format!("{want:?} expected"),
        });
    }
    match format {
        ImageFormat::Jpeg => jpeg_complete(bytes)?,
        ImageFormat::Png => png_complete(bytes)?,
        _ => {}
    }
    let img = decode_within_limits(bytes, format)?;
    let gray = img.into_luma8();
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    if w == 0 || h == 0 {
        return Err(DecodeError::NoPixels);
    }
    *dst = gray.into_raw();
    Ok((w, h))
}

/// Decodes with the dimensions checked first and the output counted against the memory limit.
fn decode_within_limits(bytes: &[u8], format: ImageFormat) -> Result<DynamicImage, DecodeError> {
    let mut header_limits = limits();
    // The side limit is checked below, to say the size in the message.
    header_limits.max_image_width = None;
    header_limits.max_image_height = None;
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    reader.limits(header_limits);
    let mut decoder = reader.into_decoder().map_err(from_image)?;
    let (width, height) = decoder.dimensions();
    if width > MAX_SIDE_PX || height > MAX_SIDE_PX {
        return Err(DecodeError::TooLarge { width, height });
    }
    if width == 0 || height == 0 {
        return Err(DecodeError::NoPixels);
    }
    let mut l = limits();
    l.reserve(decoder.total_bytes()).map_err(from_image)?;
    decoder.set_limits(l).map_err(from_image)?;
    DynamicImage::from_decoder(decoder).map_err(from_image)
}

/// One of the decoder's errors as a [`DecodeError`], its text on one line.
fn from_image(e: ImageError) -> DecodeError {
    let one_line = |s: String| s.split_whitespace().collect::<Vec<_>>().join(" ");
    match e {
        ImageError::Limits(l) => match l.kind() {
            image::error::LimitErrorKind::InsufficientMemory => DecodeError::TooMuchMemory,
            _ => DecodeError::Corrupt(one_line(l.to_string())),
        },
        ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            DecodeError::Truncated("the data ends early")
        }
        other => DecodeError::Corrupt(one_line(other.to_string())),
    }
}

/// Checks that a JPEG's segments are whole and an end-of-image marker
/// follows its first scan. The decoder fills a scan cut short with grey
/// and calls it an image; a frame half made up must not reach the vision.
fn jpeg_complete(b: &[u8]) -> Result<(), DecodeError> {
    let mut i = 2; // after SOI (checked by the sniff)
    let mut scanned = false;
    loop {
        // The next marker: 0xFF then a code that is not a stuffed zero, a
        // fill byte or a restart marker (those sit inside entropy-coded data).
        let Some(at) = b[i.min(b.len())..]
            .windows(2)
            .position(|w| w[0] == 0xFF && !matches!(w[1], 0x00 | 0x01 | 0xD0..=0xD8 | 0xFF))
        else {
            return Err(DecodeError::Truncated(if scanned {
                "the image data has no end-of-image marker"
            } else {
                "the file ends before the image data"
            }));
        };
        let m = i + at;
        match b[m + 1] {
            0xD9 if scanned => return Ok(()),
            0xD9 => return Err(DecodeError::Truncated("the file ends before the image data")),
            code => {
                let len = b
                    .get(m + 2..m + 4)
                    .map(|l| usize::from(u16::from_be_bytes([l[0], l[1]])))
                    .ok_or(DecodeError::Truncated("the file ends inside a segment header"))?;
                let end = m + 2 + len;
                if len < 2 || end > b.len() {
                    return Err(DecodeError::Truncated("the file ends inside a segment"));
                }
                scanned |= code == 0xDA;
                i = end;
            }
        }
    }
}

/// Checks that a PNG's chunks are whole up to its IEND chunk.
fn png_complete(b: &[u8]) -> Result<(), DecodeError> {
    let mut i = 8; // after the signature (checked by the sniff)
    while let Some(head) = b.get(i..i + 8) {
        let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let end = i.saturating_add(12).saturating_add(len);
        if end > b.len() {
            return Err(DecodeError::Truncated("the file ends inside a chunk"));
        }
        if &head[4..8] == b"IEND" {
            return Ok(());
        }
        i = end;
    }
    Err(DecodeError::Truncated("the file ends before its IEND chunk"))
}
/// Writes a view as an 8-bit grey PNG (lossless).
///
/// # Errors
/// [`ImageFileError::Encode`] when the file cannot be written.
pub fn save_gray_png(path: &Path, view: &ImageView<'_>) -> Result<(), ImageFileError> {
    let mut packed = Vec::with_capacity(view.width() * view.height());
    for row in view.rows() {
        packed.extend_from_slice(row);
    }
    let encode = |reason: String| ImageFileError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    let w = u32::try_from(view.width()).map_err(|e| encode(e.to_string()))?;
    let h = u32::try_from(view.height()).map_err(|e| encode(e.to_string()))?;
    image::save_buffer(path, &packed, w, h, image::ExtendedColorType::L8).map_err(|e| encode(e.to_string()))
}

/// Writes packed RGB pixels (`width * height * 3` bytes) as a PNG, for annotated pictures.
///
/// # Errors
/// [`ImageFileError::Encode`] when the size does not match or the file cannot be written.
pub fn save_rgb_png(path: &Path, rgb: &[u8], width: usize, height: usize) -> Result<(), ImageFileError> {
    let encode = |reason: String| ImageFileError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    if rgb.len() != width * height * 3 {
        return Err(encode(format!("{} bytes for {width}x{height} RGB", rgb.len())));
    }
    let w = u32::try_from(width).map_err(|e| encode(e.to_string()))?;
    let h = u32::try_from(height).map_err(|e| encode(e.to_string()))?;
    image::save_buffer(path, rgb, w, h, image::ExtendedColorType::Rgb8).map_err(|e| encode(e.to_string()))
}

#[cfg(test)]
#[path = "imagefile_tests.rs"]
mod tests;
