//! V4L2 (USB/UVC) microscope cameras: 8-bit mono frames, converted once at
//! the edge from whatever the camera sends (GREY as is, the luma of YUYV,
//! MJPEG decoded), with the frame rate asked and the driver's timestamp kept.
//!
//! The pixel conversions and the format choice are plain functions, tested
//! without a camera. The capture itself ([`V4l2Camera`], Linux only) goes
//! through the pure-Rust `linuxvideo` crate, so every build has it and the
//! binary stays static.

use thiserror::Error;

use rig::ErrorKind;

/// A pixel format this backend can turn into 8-bit mono.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// 8-bit mono, used as is.
    Grey,
    /// YUYV 4:2:2: every other byte is luma.
    Yuyv,
    /// Motion JPEG: each frame a JPEG, decoded to grey.
    Mjpeg,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            Self::Grey => *b"GREY",
            Self::Yuyv => *b"YUYV",
            Self::Mjpeg => *b"MJPG",
        }
    }

    /// The format of a four-character code, if this backend handles it.
    pub fn from_fourcc(code: [u8; 4]) -> Option<Self> {
        [Self::Grey, Self::Yuyv, Self::Mjpeg]
            .into_iter()
            .find(|f| f.fourcc() == code)
    }
}

/// Why a V4L2 camera could not be opened or read.
#[derive(Debug, Error)]
pub enum V4l2Error {
    /// The device node does not exist or cannot be opened.
    #[error(
        "{device}: cannot open: {reason} (is the camera plugged in? list devices with `ls /dev/video*`)"
    )]
    Open {
        /// The device path.
        device: String,
        /// The OS's reason.
        reason: String,
    },
    /// The camera offers none of the formats this backend converts.
    #[error("{device}: offers {offered}, none of GREY, YUYV, MJPG{wanted}")]
    NoFormat {
        /// The device path.
        device: String,
        /// The four-character codes it offers.
        offered: String,
        /// The one asked for, if any.
        wanted: String,
    },
    /// The camera set another size than the one asked.
    #[error("{device}: asked for {want_w}x{want_h}, the camera gives {got_w}x{got_h}; set camera.width and camera.height to a size it supports")]
    Size {
        /// The device path.
        device: String,
        /// Asked width.
        want_w: usize,
        /// Asked height.
        want_h: usize,
        /// Width set by the driver.
        got_w: usize,
        /// Height set by the driver.
        got_h: usize,
    },
    /// A frame buffer is shorter than its format needs, or does not decode.
    #[error("{device}: bad frame: {reason}")]
    Frame {
        /// The device path.
        device: String,
        /// Why.
        reason: String,
    },
    /// Setting up or reading the stream failed.
    #[error("{device}: {what}: {reason}")]
    Io {
        /// The device path.
        device: String,
        /// The step that failed.
        what: &'static str,
        /// The OS's reason.
        reason: String,
    },
    /// This system has no V4L2 (it is not Linux).
    #[error("{device}: V4L2 cameras need Linux")]
    NotBuilt {
        /// The device path.
        device: String,
    },
}

impl rig::Error for V4l2Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Open { .. } => ErrorKind::Disconnected,
            Self::NoFormat { .. } | Self::Size { .. } | Self::NotBuilt { .. } => ErrorKind::InvalidInput,
            Self::Frame { .. } => ErrorKind::Protocol,
            Self::Io { .. } => ErrorKind::Other,
        }
    }
}

/// Picks the format to ask for: `wanted` if offered, else the first of GREY,
/// YUYV, MJPEG offered (cheapest conversion first).
///
/// # Errors
/// [`V4l2Error::NoFormat`] when nothing usable is offered.
pub fn choose_format(
    device: &str,
    offered: &[[u8; 4]],
    wanted: Option<PixelFormat>,
) -> Result<PixelFormat, V4l2Error> {
    let has = |f: PixelFormat| offered.contains(&f.fourcc());
    let pick = match wanted {
        Some(w) => has(w).then_some(w),
        None => [PixelFormat::Grey, PixelFormat::Yuyv, PixelFormat::Mjpeg]
            .into_iter()
            .find(|&f| has(f)),
    };
    pick.ok_or_else(|| V4l2Error::NoFormat {
        device: device.to_string(),
        offered: offered
            .iter()
            .map(|c| String::from_utf8_lossy(c).into_owned())
            .collect::<Vec<_>>()
            .join(", "),
        wanted: wanted
            .map(|w| format!(" (asked for {})", String::from_utf8_lossy(&w.fourcc())))
            .unwrap_or_default(),
    })
}

fn short(device: &str, need: usize, got: usize) -> V4l2Error {
    V4l2Error::Frame {
        device: device.to_string(),
        reason: format!("{got} bytes, the format needs {need}"),
    }
}

/// Copies GREY rows of `stride` bytes into packed `dst` (`width * height`).
///
/// # Errors
/// [`V4l2Error::Frame`] when `src` is too short.
pub fn grey_into(
    device: &str,
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    dst: &mut Vec<u8>,
) -> Result<(), V4l2Error> {
    let stride = stride.max(width);
    let need = stride * height.saturating_sub(1) + width;
    if height == 0 || src.len() < need {
        return Err(short(device, need, src.len()));
    }
    dst.clear();
    for row in src.chunks(stride).take(height) {
        dst.extend_from_slice(&row[..width]);
    }
    Ok(())
}

/// Takes the luma of YUYV rows (`Y0 U Y1 V` per two pixels, `stride` bytes a row).
///
/// # Errors
/// [`V4l2Error::Frame`] when `src` is too short.
pub fn yuyv_luma_into(
    device: &str,
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    dst: &mut Vec<u8>,
) -> Result<(), V4l2Error> {
    let stride = stride.max(2 * width);
    let need = stride * height.saturating_sub(1) + 2 * width;
    if height == 0 || src.len() < need {
        return Err(short(device, need, src.len()));
    }
    dst.clear();
    for row in src.chunks(stride).take(height) {
        dst.extend(row[..2 * width].iter().step_by(2));
    }
    Ok(())
}

/// Decodes one MJPEG frame to grey within the image limits; returns its (width, height).
///
/// # Errors
/// [`V4l2Error::Frame`] when the bytes are not a whole JPEG within [`crate::imagefile::limits`].
pub fn mjpeg_luma_into(device: &str, src: &[u8], dst: &mut Vec<u8>) -> Result<(usize, usize), V4l2Error> {
    crate::imagefile::decode_gray_into(src, Some(image::ImageFormat::Jpeg), dst).map_err(|e| {
        V4l2Error::Frame {
            device: device.to_string(),
            reason: format!("MJPEG frame does not decode: {e}"),
        }
    })
}

/// What to ask of the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct V4l2Config {
    /// Frame width, px.
    pub width: usize,
    /// Frame height, px.
    pub height: usize,
    /// Frames per second (rounded to a whole number for the driver).
    pub fps: f64,
    /// The format; None picks the cheapest offered.
    pub format: Option<PixelFormat>,
}

#[cfg(target_os = "linux")]
mod capture;
#[cfg(target_os = "linux")]
pub use capture::{open, V4l2Camera};

/// Opens a V4L2 camera; off Linux this says there is none.
///
/// # Errors
/// [`V4l2Error::Open`] when the device is missing, else [`V4l2Error::NotBuilt`].
#[cfg(not(target_os = "linux"))]
pub fn open<C: clock::Clock>(
    device: &str,
    _cfg: &V4l2Config,
    _clock: C,
) -> Result<std::convert::Infallible, V4l2Error> {
    // Say the device is missing before saying the build lacks support: that is the fix to make first.
    if !std::path::Path::new(device).exists() {
        return Err(V4l2Error::Open {
            device: device.to_string(),
            reason: "no such device".into(),
        });
    }
    Err(V4l2Error::NotBuilt {
        device: device.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig::Error as _;

    #[test]
    fn format_choice_prefers_the_cheapest_conversion() {
        let offered = [*b"MJPG", *b"YUYV"];
        assert_eq!(
            choose_format("/dev/video0", &offered, None).expect("yuyv"),
            PixelFormat::Yuyv
        );
        assert_eq!(
            choose_format("/dev/video0", &offered, Some(PixelFormat::Mjpeg)).expect("mjpeg"),
            PixelFormat::Mjpeg
        );
        let err = choose_format("/dev/video0", &offered, Some(PixelFormat::Grey)).expect_err("no grey");
        assert!(
            err.to_string().contains("MJPG, YUYV") && err.to_string().contains("GREY"),
            "{err}"
        );
        let err = choose_format("/dev/video0", &[*b"RGB3"], None).expect_err("nothing usable");
        assert_eq!(err.kind(), ErrorKind::InvalidInput);
        assert_eq!(PixelFormat::from_fourcc(*b"YUYV"), Some(PixelFormat::Yuyv));
        assert_eq!(PixelFormat::from_fourcc(*b"H264"), None);
    }

    #[test]
    fn grey_and_yuyv_rows_with_padding() {
        // 3x2 grey with a stride of 4: the padding byte (99) must not show.
        let grey = [1, 2, 3, 99, 4, 5, 6];
        let mut out = Vec::new();
        grey_into("cam", &grey, 3, 2, 4, &mut out).expect("grey");
        assert_eq!(out, vec![1, 2, 3, 4, 5, 6]);
        // 2x2 YUYV with a stride of 6 (2 bytes padding per row).
        let yuyv = [10, 128, 20, 128, 0, 0, 30, 128, 40, 128];
        yuyv_luma_into("cam", &yuyv, 2, 2, 6, &mut out).expect("yuyv");
        assert_eq!(out, vec![10, 20, 30, 40]);
        let err = yuyv_luma_into("cam", &yuyv[..7], 2, 2, 6, &mut out).expect_err("short");
        assert!(err.to_string().contains("7 bytes, the format needs 10"), "{err}");
        assert!(grey_into("cam", &grey, 3, 0, 4, &mut out).is_err());
    }

    #[test]
    fn mjpeg_frames_decode_to_grey_and_junk_is_an_error() {
        let img = image::GrayImage::from_fn(16, 8, |x, _| image::Luma([(x * 16) as u8]));
        let mut jpeg = Vec::new();
        image::DynamicImage::ImageLuma8(img)
            .write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg)
            .expect("encode");
        let mut out = Vec::new();
        assert_eq!(mjpeg_luma_into("cam", &jpeg, &mut out).expect("decode"), (16, 8));
        assert_eq!(out.len(), 128);
        assert!(
            out[15] > out[0] + 150,
            "the ramp survives: {} .. {}",
            out[0],
            out[15]
        );
        let err = mjpeg_luma_into("cam", b"\xff\xd8 not really", &mut out).expect_err("junk");
        assert_eq!(err.kind(), ErrorKind::Protocol);
    }

    #[test]
    fn a_missing_device_is_named_before_anything_else() {
        let cfg = V4l2Config {
            width: 1280,
            height: 1024,
            fps: 25.0,
            format: None,
        };
        let err = open("/dev/video-missing-77", &cfg, clock::SimClock::new()).expect_err("missing");
        assert!(matches!(err, V4l2Error::Open { .. }), "{err}");
        assert!(
            err.to_string().contains("/dev/video-missing-77") && err.to_string().contains("ls /dev/video*"),
            "{err}"
        );
        assert_eq!(err.kind(), ErrorKind::Disconnected);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_file_that_is_not_a_camera_is_refused_with_its_name() {
        let cfg = V4l2Config {
            width: 1280,
            height: 1024,
            fps: 25.0,
            format: None,
        };
        let err = open("/dev/null", &cfg, clock::SimClock::new()).expect_err("not a camera");
        assert!(err.to_string().starts_with("/dev/null"), "{err}");
    }
}
