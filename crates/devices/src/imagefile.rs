//! Image files at the edge: decode any PNG, JPEG or TIFF to 8-bit mono
//! once, so that everything after works on one kind of frame.

use std::path::{Path, PathBuf};

use thiserror::Error;
use vision::ImageView;

use rig::{ErrorKind, Frame};

/// Why an image file could not be read or written.
#[derive(Debug, Error)]
pub enum ImageFileError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason from the OS.
        source: std::io::Error,
    },
    /// The bytes are not a decodable image (unknown format, truncated, corrupt).
    #[error("{}: cannot decode: {reason}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's reason.
        reason: String,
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
/// [`ImageFileError::Io`] when the file cannot be read, and
/// [`ImageFileError::Decode`] when its bytes are not a whole image.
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
    let bytes = std::fs::read(path).map_err(|source| ImageFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let decode = |reason: String| ImageFileError::Decode {
        path: path.to_path_buf(),
        reason,
    };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode(e.to_string()))?;
    let img = reader.decode().map_err(|e| decode(e.to_string()))?;
    let gray = img.into_luma8();
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    if w == 0 || h == 0 {
        return Err(decode("the image has no pixels".into()));
    }
    frame.width = w;
    frame.height = h;
    frame.data = gray.into_raw();
    Ok(())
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
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_clear_errors() {
        let dir = std::env::temp_dir().join(format!("rig-imagefile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let data: Vec<u8> = (0..12u8).map(|v| v * 20).collect();
        let view = ImageView::packed(&data, 4, 3).expect("fits");
        let path = dir.join("a.png");
        save_gray_png(&path, &view).expect("write");
        let back = load_gray(&path).expect("read");
        assert_eq!((back.width, back.height), (4, 3));
        assert_eq!(back.data, data);

        let missing = load_gray(&dir.join("missing.png")).expect_err("missing");
        assert!(missing.to_string().contains("missing.png"));
        let junk = dir.join("junk.png");
        std::fs::write(&junk, b"\x89PNG\r\n\x1a\n truncated").expect("write junk");
        let err = load_gray(&junk).expect_err("junk");
        assert!(matches!(err, ImageFileError::Decode { .. }), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
