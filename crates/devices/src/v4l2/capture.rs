//! The capture side of [`super`]: a memory-mapped V4L2 stream through the
//! pure-Rust `linuxvideo` crate (no kernel-header bindings to generate, so
//! the static binary builds everywhere and always has it).

use std::time::Duration;

use clock::Clock;
use linuxvideo::format::{PixFormat, PixelFormat as Fourcc};
use linuxvideo::stream::ReadStream;
use linuxvideo::{BufType, Device, Fract};

use super::{choose_format, grey_into, mjpeg_luma_into, yuyv_luma_into, PixelFormat, V4l2Config, V4l2Error};
use rig::{Camera, Frame};

/// How long a grab waits for the camera before calling it gone.
const FRAME_TIMEOUT: Duration = Duration::from_secs(2);
/// How often a waiting grab looks for a filled buffer.
const POLL: Duration = Duration::from_millis(2);

/// A V4L2 camera giving 8-bit mono frames.
pub struct V4l2Camera<C: Clock> {
    device: String,
    stream: ReadStream,
    format: PixelFormat,
    size: (usize, usize),
    stride: usize,
    fps: f64,
    clock: C,
    seq: u64,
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
/// [`V4l2Error::Open`] when the device is missing or is not a V4L2 capture
/// device, [`V4l2Error::NoFormat`], [`V4l2Error::Size`] when the camera
/// cannot give that size, [`V4l2Error::Io`].
pub fn open<C: Clock>(device: &str, cfg: &V4l2Config, clock: C) -> Result<V4l2Camera<C>, V4l2Error> {
    V4l2Camera::open(device, cfg, clock)
}

impl<C: Clock> V4l2Camera<C> {
    /// See [`open`].
    ///
    /// # Errors
    /// As [`open`].
    pub fn open(device: &str, cfg: &V4l2Config, clock: C) -> Result<Self, V4l2Error> {
        let dev = Device::open(device).map_err(|e| V4l2Error::Open {
            device: device.to_string(),
            reason: e.to_string(),
        })?;
        let offered = dev
            .formats(BufType::VIDEO_CAPTURE)
            .map(|f| f.map(|d| d.pixel_format().as_fourcc()))
            .collect::<std::io::Result<Vec<[u8; 4]>>>()
            .map_err(|e| io(device, "listing formats", e))?;
        let format = choose_format(device, &offered, cfg.format)?;
        let want = PixFormat::new(
            u32::try_from(cfg.width).unwrap_or(u32::MAX),
            u32::try_from(cfg.height).unwrap_or(u32::MAX),
            Fourcc::from_fourcc(format.fourcc()),
        );
        let capture = dev
            .video_capture(want)
            .map_err(|e| io(device, "setting the format", e))?;
        let got = capture.format();
        let size = (got.width() as usize, got.height() as usize);
        if size != (cfg.width, cfg.height) || got.pixel_format().as_fourcc() != format.fourcc() {
            return Err(V4l2Error::Size {
                device: device.to_string(),
                want_w: cfg.width,
                want_h: cfg.height,
                got_w: size.0,
                got_h: size.1,
            });
        }
        let stride = got.bytes_per_line() as usize;
        let want_fps = cfg.fps.round().clamp(1.0, 1000.0) as u32;
        // Some drivers cannot set the rate: they keep theirs, which is then what we report.
        let fps = match capture.set_frame_interval(Fract::new(1, want_fps)) {
            Ok(i) if i.numerator() > 0 => f64::from(i.denominator()) / f64::from(i.numerator()),
            _ => f64::from(want_fps),
        };
        let stream = capture
            .into_stream()
            .map_err(|e| io(device, "mapping buffers", e))?;
        Ok(Self {
            device: device.to_string(),
            stream,
            format,
            size,
            stride,
            fps,
            clock,
            seq: 0,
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

    /// Waits until a filled buffer is there, so a camera that stops sending cannot hang the run.
    fn wait_for_frame(&self) -> Result<(), V4l2Error> {
        let t0 = std::time::Instant::now();
        while self
            .stream
            .will_block()
            .map_err(|e| io(&self.device, "waiting for a frame", e))?
        {
            if t0.elapsed() >= FRAME_TIMEOUT {
                return Err(V4l2Error::Io {
                    device: self.device.clone(),
                    what: "waiting for a frame",
                    reason: format!("no frame in {} s", FRAME_TIMEOUT.as_secs()),
                });
            }
            std::thread::sleep(POLL);
        }
        Ok(())
    }
}

impl<C: Clock> Camera for V4l2Camera<C> {
    type Error = V4l2Error;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), V4l2Error> {
        self.wait_for_frame()?;
        let (w, h) = self.size;
        let (device, format, stride) = (self.device.clone(), self.format, self.stride);
        let data = &mut frame.data;
        let converted = self.stream.dequeue(|buf| {
            if buf.is_error() {
                return Ok(Err(V4l2Error::Frame {
                    device: device.clone(),
                    reason: "the driver flagged the buffer as corrupt".into(),
                }));
            }
            Ok(match format {
                PixelFormat::Grey => grey_into(&device, &buf, w, h, stride, data),
                PixelFormat::Yuyv => yuyv_luma_into(&device, &buf, w, h, stride, data),
                PixelFormat::Mjpeg => match mjpeg_luma_into(&device, &buf, data) {
                    Ok(got) if got == (w, h) => Ok(()),
                    Ok(got) => Err(V4l2Error::Frame {
                        device: device.clone(),
                        reason: format!("MJPEG frame is {}x{}, the stream {w}x{h}", got.0, got.1),
                    }),
                    Err(e) => Err(e),
                },
            })
        });
        converted.map_err(|e| io(&self.device, "reading a frame", e))??;
        frame.width = w;
        frame.height = h;
        // Dequeued just now: the exposure ended at most a frame period ago.
        frame.t_ns = self.clock.now_ns();
        frame.seq = self.seq;
        self.seq += 1;
        Ok(())
    }
}
