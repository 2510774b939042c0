//! The capture side of [`super`]: a memory-mapped V4L2 stream through the
//! `v4l` crate (feature `v4l2`).

use clock::{Clock, Nanos};
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use super::{choose_format, grey_into, mjpeg_luma_into, yuyv_luma_into, PixelFormat, V4l2Config, V4l2Error};
use rig::{Camera, Frame};

/// A V4L2 camera giving 8-bit mono frames.
pub struct V4l2Camera<C: Clock> {
    device: String,
    stream: Stream<'static>,
    format: PixelFormat,
    size: (usize, usize),
    stride: usize,
    fps: f64,
    clock: C,
    /// (clock time, driver time in ns) of the first frame: later frames keep
    /// the driver's spacing, which is closer to the exposure than our dequeue time.
    origin: Option<(Nanos, i64)>,
    // Declared last so it is dropped after the stream.
    _dev: Device,
}

impl<C: Clock> std::fmt::Debug for V4l2Camera<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Camera")
            .field("device", &self.device)
            .field("format", &self.format)
            .field("size", &self.size)
            .field("fps", &self.fps)
            .finish_non_exhaustive()
    }
}

fn io(device: &str, what: &'static str, e: std::io::Error) -> V4l2Error {
    V4l2Error::Io {
        device: device.to_string(),
        what,
        reason: e.to_string(),
    }
}

/// Opens `device` with the size, rate and format of `cfg`.
///
/// # Errors
/// [`V4l2Error::Open`] when the device is missing, [`V4l2Error::NoFormat`],
/// [`V4l2Error::Size`] when the camera cannot give that size, [`V4l2Error::Io`].
pub fn open<C: Clock>(device: &str, cfg: &V4l2Config, clock: C) -> Result<V4l2Camera<C>, V4l2Error> {
    V4l2Camera::open(device, cfg, clock)
}

impl<C: Clock> V4l2Camera<C> {
    /// See [`open`].
    ///
    /// # Errors
    /// As [`open`].
    pub fn open(device: &str, cfg: &V4l2Config, clock: C) -> Result<Self, V4l2Error> {
        let dev = Device::with_path(device).map_err(|e| V4l2Error::Open {
            device: device.to_string(),
            reason: e.to_string(),
        })?;
        let offered: Vec<[u8; 4]> = dev
            .enum_formats()
            .map_err(|e| io(device, "listing formats", e))?
            .iter()
            .map(|d| d.fourcc.repr)
            .collect();
        let format = choose_format(device, &offered, cfg.format)?;
        let mut fmt = dev.format().map_err(|e| io(device, "reading the format", e))?;
        fmt.width = u32::try_from(cfg.width).unwrap_or(u32::MAX);
        fmt.height = u32::try_from(cfg.height).unwrap_or(u32::MAX);
        fmt.fourcc = FourCC::new(&format.fourcc());
        let got = dev
            .set_format(&fmt)
            .map_err(|e| io(device, "setting the format", e))?;
        let size = (got.width as usize, got.height as usize);
        if size != (cfg.width, cfg.height) || got.fourcc.repr != format.fourcc() {
            return Err(V4l2Error::Size {
                device: device.to_string(),
                want_w: cfg.width,
                want_h: cfg.height,
                got_w: size.0,
                got_h: size.1,
            });
        }
        let want_fps = cfg.fps.round().clamp(1.0, 1000.0) as u32;
        let params = dev
            .set_params(&v4l::video::capture::Parameters::with_fps(want_fps))
            .map_err(|e| io(device, "setting the frame rate", e))?;
        let fps = if params.interval.numerator > 0 {
            f64::from(params.interval.denominator) / f64::from(params.interval.numerator)
        } else {
            f64::from(want_fps)
        };
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, 4)
            .map_err(|e| io(device, "mapping buffers", e))?;
        // A camera that stops sending must not hang the run.
        stream.set_timeout(std::time::Duration::from_secs(2));
        Ok(Self {
            device: device.to_string(),
            stream,
            format,
            size,
            stride: got.stride as usize,
            fps,
            clock,
            origin: None,
            _dev: dev,
        })
    }

    /// The frame rate the driver accepted.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The pixel format in use.
    pub fn format(&self) -> PixelFormat {
        self.format
    }
}

impl<C: Clock> Camera for V4l2Camera<C> {
    type Error = V4l2Error;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), V4l2Error> {
        let (buf, meta) = self
            .stream
            .next()
            .map_err(|e| io(&self.device, "reading a frame", e))?;
        let used = (meta.bytesused as usize).min(buf.len());
        let data = &buf[..used];
        let (w, h) = self.size;
        match self.format {
            PixelFormat::Grey => grey_into(&self.device, data, w, h, self.stride, &mut frame.data)?,
            PixelFormat::Yuyv => yuyv_luma_into(&self.device, data, w, h, self.stride, &mut frame.data)?,
            PixelFormat::Mjpeg => {
                let got = mjpeg_luma_into(&self.device, data, &mut frame.data)?;
                if got != self.size {
                    return Err(V4l2Error::Frame {
                        device: self.device.clone(),
                        reason: format!("MJPEG frame is {}x{}, the stream {w}x{h}", got.0, got.1),
                    });
                }
            }
        }
        frame.width = w;
        frame.height = h;
        let now = self.clock.now_ns();
        // time_t and suseconds_t are narrower than i64 on some targets.
        #[allow(clippy::unnecessary_cast)]
        let driver_ns = (meta.timestamp.sec as i64) * 1_000_000_000 + (meta.timestamp.usec as i64) * 1_000;
        let (c0, d0) = *self.origin.get_or_insert((now, driver_ns));
        let dt = driver_ns - d0;
        // Trust the driver's spacing only while it is plausible (monotonic, not ahead of us).
        frame.t_ns = if dt >= 0 && c0 + dt as u64 <= now {
            c0 + dt as u64
        } else {
            now
        };
        frame.seq = u64::from(meta.sequence);
        Ok(())
    }
}
