//! The `stream` camera: 8-bit mono frames from another local process, the
//! bridge for cameras that only a vendor SDK (or Micro-Manager) can drive.
//!
//! The protocol is a request and a reply, on a loopback TCP connection or a
//! Unix socket, all integers little-endian:
//!
//! ```text
//! request  "GRAB"                                  4 bytes
//! reply    "MONO" width:u32 height:u32 seq:u64     20 bytes, then width*height
//!          pixel bytes, row after row, no padding
//! or       "FAIL" len:u32                          8 bytes, then len bytes of
//!          UTF-8 saying why (at most 4096)
//! ```
//!
//! The frame answering a GRAB must be exposed after the request arrived:
//! the rig moves, then asks, and must see the result of the move (a bridge
//! over a free-running camera waits for the next frame that starts after
//! the request). `seq` counts the bridge's frames. Each side of a frame is
//! 1..=8192 pixels and every frame of a connection has the size of the
//! first. The frame is stamped with the job's clock when the request goes
//! out, the earliest its exposure can have started.
//!
//! [`write_frame`], [`write_fail`] and [`read_request`] are the bridge's side,
//! for bridges written in Rust (the hardware-in-the-loop rig serves its
//! simulated camera with them).

use std::io::{self, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
#[cfg(unix)]
use std::os::unix::net::UnixStream;
use std::time::Duration;

use clock::Clock;
use rig::{Camera, ErrorKind, Frame};

/// The request for one frame.
pub const GRAB: &[u8; 4] = b"GRAB";
/// The tag of a frame reply.
pub const MONO: &[u8; 4] = b"MONO";
/// The tag of a refusal.
pub const FAIL: &[u8; 4] = b"FAIL";
/// The largest side of a frame, px.
pub const MAX_SIDE: u32 = 8192;
/// The longest refusal text, bytes.
pub const MAX_FAIL: u32 = 4096;
/// How long a reply may take before the camera counts as gone.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// Why the stream camera could not connect or read a frame.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The address is not a loopback TCP address or a Unix socket.
    #[error("{address}: {reason}")]
    Address {
        /// The address as configured.
        address: String,
        /// Why it was refused.
        reason: String,
    },
    /// The bridge could not be reached.
    #[error("{address}: cannot connect: {reason} (is the camera bridge running?)")]
    Connect {
        /// The address.
        address: String,
        /// The OS's reason.
        reason: String,
    },
    /// The connection failed or timed out mid-frame.
    #[error("{address}: {what}: {reason}")]
    Io {
        /// The address.
        address: String,
        /// What was being done.
        what: &'static str,
        /// The OS's reason.
        reason: String,
        /// The kind of failure.
        kind: ErrorKind,
    },
    /// The bridge sent bytes that break the protocol.
    #[error("{address}: protocol: {reason}")]
    Protocol {
        /// The address.
        address: String,
        /// What was wrong.
        reason: String,
    },
    /// The bridge refused the frame.
    #[error("{address}: the bridge could not grab: {message}")]
    Refused {
        /// The address.
        address: String,
        /// The bridge's reason.
        message: String,
    },
}

impl rig::Error for StreamError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Address { .. } => ErrorKind::InvalidInput,
            Self::Connect { .. } => ErrorKind::Disconnected,
            Self::Io { kind, .. } => *kind,
            Self::Protocol { .. } => ErrorKind::Protocol,
            Self::Refused { .. } => ErrorKind::Device,
        }
    }
}

/// Where the bridge listens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// A loopback TCP address.
    Tcp(std::net::SocketAddr),
    /// A Unix socket's path.
    Unix(std::path::PathBuf),
}

impl Address {
    /// Parses `unix:/path` or `HOST:PORT` naming a loopback address
    /// (`127.0.0.1`, `[::1]`, `localhost`).
    ///
    /// # Errors
    /// [`StreamError::Address`] for anything else: frames come unauthenticated,
    /// so they must come from this machine.
    pub fn parse(text: &str) -> Result<Address, StreamError> {
        let refuse = |reason: &str| StreamError::Address {
            address: text.to_string(),
            reason: reason.to_string(),
        };
        if let Some(path) = text.strip_prefix("unix:") {
            if path.is_empty() {
                return Err(refuse("unix: needs a socket path (unix:/run/camera.sock)"));
            }
            return Ok(Address::Unix(path.into()));
        }
        let addrs: Vec<_> = text
            .to_socket_addrs()
            .map_err(|e| refuse(&format!("not HOST:PORT or unix:PATH ({e})")))?
            .collect();
        match addrs.iter().find(|a| a.ip().is_loopback()) {
            Some(a) if addrs.iter().all(|b| b.ip().is_loopback()) => Ok(Address::Tcp(*a)),
            _ => Err(refuse(
                "not a loopback address: the stream camera only takes frames from this machine \
                 (127.0.0.1:PORT, [::1]:PORT, localhost:PORT or unix:PATH)",
            )),
        }
    }
}

/// A connection to a bridge.
#[derive(Debug)]
enum Conn {
    Tcp(TcpStream),
    #[cfg(unix)]
    Unix(UnixStream),
}

impl Conn {
    fn set_timeouts(&self, t: Duration) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s
                .set_read_timeout(Some(t))
                .and_then(|()| s.set_write_timeout(Some(t))),
            #[cfg(unix)]
            Conn::Unix(s) => s
                .set_read_timeout(Some(t))
                .and_then(|()| s.set_write_timeout(Some(t))),
        }
    }
}

impl Read for Conn {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Conn::Tcp(s) => s.read(buf),
            #[cfg(unix)]
            Conn::Unix(s) => s.read(buf),
        }
    }
}

impl Write for Conn {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match self {
            Conn::Tcp(s) => s.write(buf),
            #[cfg(unix)]
            Conn::Unix(s) => s.write(buf),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.flush(),
            #[cfg(unix)]
            Conn::Unix(s) => s.flush(),
        }
    }
}

/// A frame header as read off the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// The bridge's frame number.
    pub seq: u64,
}

/// One reply, decoded: a frame's header (its pixels follow) or a refusal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// A frame of this size follows.
    Frame(Header),
    /// The bridge could not grab.
    Fail(String),
}

/// Reads one reply's head from `r`: the header of a frame (whose pixels the
/// caller reads next) or a whole refusal.
///
/// # Errors
/// `InvalidData` for an unknown tag, a side outside 1..=[`MAX_SIDE`] or a
/// refusal longer than [`MAX_FAIL`]; the reader's own errors.
pub fn read_reply<R: Read>(r: &mut R) -> io::Result<Reply> {
    let mut tag = [0u8; 4];
    r.read_exact(&mut tag)?;
    let bad = |m: String| io::Error::new(io::ErrorKind::InvalidData, m);
    if &tag == FAIL {
        let mut len = [0u8; 4];
        r.read_exact(&mut len)?;
        let len = u32::from_le_bytes(len);
        if len > MAX_FAIL {
            return Err(bad(format!("a FAIL reply of {len} bytes (at most {MAX_FAIL})")));
        }
        let mut text = vec![0u8; len as usize];
        r.read_exact(&mut text)?;
        return Ok(Reply::Fail(String::from_utf8_lossy(&text).into_owned()));
    }
    if &tag != MONO {
        return Err(bad(format!(
            "reply starts with {:02x?}, not \"MONO\" or \"FAIL\"",
            tag
        )));
    }
    let mut head = [0u8; 16];
    r.read_exact(&mut head)?;
    let word = |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
    let (width, height) = (word(0), word(4));
    let mut seq = [0u8; 8];
    seq.copy_from_slice(&head[8..16]);
    if !(1..=MAX_SIDE).contains(&width) || !(1..=MAX_SIDE).contains(&height) {
        return Err(bad(format!(
            "a {width}x{height} frame: each side must be 1..={MAX_SIDE} px"
        )));
    }
    Ok(Reply::Frame(Header {
        width,
        height,
        seq: u64::from_le_bytes(seq),
    }))
}

/// Reads one request; `Ok(false)` when the client closed the connection.
///
/// # Errors
/// `InvalidData` when the 4 bytes are not "GRAB"; the reader's own errors.
pub fn read_request<R: Read>(r: &mut R) -> io::Result<bool> {
    let mut req = [0u8; 4];
    match r.read_exact(&mut req) {
        Ok(()) if &req == GRAB => Ok(true),
        Ok(()) => Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("request {req:02x?} is not \"GRAB\""),
        )),
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => Ok(false),
        Err(e) => Err(e),
    }
}

/// Writes one frame reply (a bridge's answer to GRAB).
///
/// # Errors
/// `InvalidInput` when `pixels` is not `width * height` bytes or a side is
/// outside 1..=[`MAX_SIDE`]; the writer's own errors.
pub fn write_frame<W: Write>(w: &mut W, width: u32, height: u32, seq: u64, pixels: &[u8]) -> io::Result<()> {
    let sides_ok = (1..=MAX_SIDE).contains(&width) && (1..=MAX_SIDE).contains(&height);
    if !sides_ok || pixels.len() as u64 != u64::from(width) * u64::from(height) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} bytes for a {width}x{height} frame", pixels.len()),
        ));
    }
    let mut head = Vec::with_capacity(20);
    head.extend_from_slice(MONO);
    head.extend_from_slice(&width.to_le_bytes());
    head.extend_from_slice(&height.to_le_bytes());
    head.extend_from_slice(&seq.to_le_bytes());
    w.write_all(&head)?;
    w.write_all(pixels)?;
    w.flush()
}

/// Writes a refusal (at most [`MAX_FAIL`] bytes of `message` are sent).
///
/// # Errors
/// The writer's own errors.
pub fn write_fail<W: Write>(w: &mut W, message: &str) -> io::Result<()> {
    let mut end = message.len().min(MAX_FAIL as usize);
    while !message.is_char_boundary(end) {
        end -= 1;
    }
    let text = &message.as_bytes()[..end];
    w.write_all(FAIL)?;
    w.write_all(&(text.len() as u32).to_le_bytes())?;
    w.write_all(text)?;
    w.flush()
}

/// A camera fed by a bridge process over the stream protocol.
#[derive(Debug)]
pub struct StreamCamera<C: Clock> {
    address: String,
    conn: Conn,
    size: (usize, usize),
    clock: C,
}

impl<C: Clock> StreamCamera<C> {
    /// Connects to the bridge at `address` (see [`Address::parse`]) and
    /// grabs one frame to learn the size (that frame is not handed out: it
    /// predates whatever the rig does next).
    ///
    /// # Errors
    /// [`StreamError`] naming the address and the reason.
    pub fn connect(address: &str, clock: C) -> Result<Self, StreamError> {
        let refused = |e: io::Error| StreamError::Connect {
            address: address.to_string(),
            reason: e.to_string(),
        };
        let conn = match Address::parse(address)? {
            Address::Tcp(a) => {
                let s = TcpStream::connect_timeout(&a, REPLY_TIMEOUT).map_err(refused)?;
                // Requests are 4 bytes: send each at once.
                let _ = s.set_nodelay(true);
                Conn::Tcp(s)
            }
            #[cfg(unix)]
            Address::Unix(p) => Conn::Unix(UnixStream::connect(&p).map_err(refused)?),
            #[cfg(not(unix))]
            Address::Unix(_) => {
                return Err(StreamError::Address {
                    address: address.to_string(),
                    reason: "Unix sockets need a Unix system".into(),
                })
            }
        };
        conn.set_timeouts(REPLY_TIMEOUT).map_err(refused)?;
        let mut cam = Self {
            address: address.to_string(),
            conn,
            size: (0, 0),
            clock,
        };
        let mut frame = Frame::new();
        cam.fetch(&mut frame)?;
        cam.size = (frame.width, frame.height);
        Ok(cam)
    }

    /// The bridge's address.
    pub fn address(&self) -> &str {
        &self.address
    }

    fn io(&self, what: &'static str, e: &io::Error) -> StreamError {
        let kind = match e.kind() {
            io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock => ErrorKind::Timeout,
            io::ErrorKind::InvalidData => {
                return StreamError::Protocol {
                    address: self.address.clone(),
                    reason: e.to_string(),
                }
            }
            _ => ErrorKind::Disconnected,
        };
        StreamError::Io {
            address: self.address.clone(),
            what,
            reason: e.to_string(),
            kind,
        }
    }

    fn fetch(&mut self, frame: &mut Frame) -> Result<(), StreamError> {
        let t = self.clock.now_ns();
        if let Err(e) = self.conn.write_all(GRAB).and_then(|()| self.conn.flush()) {
            return Err(self.io("sending GRAB", &e));
        }
        let head = match read_reply(&mut self.conn) {
            Ok(Reply::Frame(h)) => h,
            Ok(Reply::Fail(message)) => {
                return Err(StreamError::Refused {
                    address: self.address.clone(),
                    message,
                })
            }
            Err(e) => return Err(self.io("reading a frame header", &e)),
        };
        let (w, h) = (head.width as usize, head.height as usize);
        if self.size != (0, 0) && self.size != (w, h) {
            return Err(StreamError::Protocol {
                address: self.address.clone(),
                reason: format!(
                    "a {w}x{h} frame after {}x{} ones: the size must not change",
                    self.size.0, self.size.1
                ),
            });
        }
        frame.data.resize(w * h, 0);
        if let Err(e) = self.conn.read_exact(&mut frame.data) {
            return Err(self.io("reading a frame's pixels", &e));
        }
        frame.width = w;
        frame.height = h;
        frame.seq = head.seq;
        frame.t_ns = t;
        Ok(())
    }
}

impl<C: Clock> Camera for StreamCamera<C> {
    type Error = StreamError;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), StreamError> {
        self.fetch(frame)
    }
}

#[cfg(test)]
mod tests;
