//! Hostile clients for the console's starvation tests and the STOP-latency
//! bench: bodies announced and never sent, headers trickled without end,
//! connections held open and idle, requests dropped halfway, and single
//! huge header lines and URLs. Every worker runs on loopback with short
//! socket timeouts and ends within a fraction of a second of [`Load::stop`].

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::{parse_reply, Reply};

/// How often a worker looks at the stop flag while it waits on a socket.
const TICK: Duration = Duration::from_millis(50);

/// How many hostile clients of each kind.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    /// Connections that send a request head with `Content-Length: 4000` and
    /// never the body. They carry the token and stay inside the body limit,
    /// so the server must wait for the body instead of refusing at once.
    pub stalled_bodies: usize,
    /// Connections that send one header byte every 50 ms, without end.
    pub tricklers: usize,
    /// Connections opened once and never written to.
    pub idle: usize,
    /// Workers that open a connection, send half a request and drop it.
    pub droppers: usize,
}

impl Default for Plan {
    fn default() -> Self {
        Plan {
            stalled_bodies: 16,
            tricklers: 4,
            idle: 200,
            droppers: 2,
        }
    }
}

/// Counters the workers keep, for the test to see that the load is in place.
#[derive(Debug, Default)]
pub struct Counts {
    /// Stalled-body connections open right now (head sent, body held back).
    pub stalled_open: AtomicUsize,
    /// Stalled-body connections the server closed or answered.
    pub stalled_ended: AtomicUsize,
    /// Trickling connections the server closed.
    pub trickles_ended: AtomicUsize,
    /// Idle connections opened.
    pub idle_opened: AtomicUsize,
    /// Requests dropped halfway.
    pub dropped: AtomicUsize,
}

/// A running set of hostile clients; [`Load::stop`] ends them all.
pub struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// What the workers saw.
    pub counts: Arc<Counts>,
}

fn connect(addr: SocketAddr) -> Option<TcpStream> {
    let s = TcpStream::connect_timeout(&addr, Duration::from_secs(1)).ok()?;
    s.set_read_timeout(Some(TICK)).ok()?;
    s.set_write_timeout(Some(Duration::from_secs(1))).ok()?;
    Some(s)
}

/// Waits until the server closes `s` (or answers on it) or `stop` is set;
/// true when the server ended it.
fn hold(s: &mut TcpStream, stop: &AtomicBool) -> bool {
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::SeqCst) {
        match s.read(&mut buf) {
            Ok(0) => return true,
            // An answer (a 408 or a 401): the server let go of the request.
            Ok(_) => return true,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return true,
        }
    }
    false
}

fn pause(stop: &AtomicBool, d: Duration) {
    let t0 = Instant::now();
    while t0.elapsed() < d && !stop.load(Ordering::SeqCst) {
        std::thread::sleep(TICK.min(d));
    }
}

impl Load {
    /// Starts the clients of `plan` against `addr`; `token` goes on the
    /// stalled requests.
    pub fn start(addr: SocketAddr, token: Option<&str>, plan: Plan) -> Load {
        let stop = Arc::new(AtomicBool::new(false));
        let counts = Arc::new(Counts::default());
        let mut threads = Vec::new();
        let spawn = |threads: &mut Vec<JoinHandle<()>>, name: String, f: Box<dyn FnOnce() + Send>| {
            threads.push(
                std::thread::Builder::new()
                    .name(name)
                    .stack_size(64 * 1024)
                    .spawn(f)
                    .expect("spawn a hostile client"),
            );
        };
        for i in 0..plan.stalled_bodies {
            let (stop, counts) = (stop.clone(), counts.clone());
            let auth = token
                .map(|t| format!("Authorization: Bearer {t}\r\n"))
                .unwrap_or_default();
            let path = ["/api/action/stop", "/api/claim", "/api/action/start-live"][i % 3];
            let head = format!(
                "POST {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Type: application/json\r\n\
                 Content-Length: 4000\r\n\r\n"
            );
            spawn(
                &mut threads,
                format!("stall-{i}"),
                Box::new(move || {
                    while !stop.load(Ordering::SeqCst) {
                        let Some(mut s) = connect(addr) else {
                            pause(&stop, TICK);
                            continue;
                        };
                        if s.write_all(head.as_bytes()).is_err() {
                            continue;
                        }
                        counts.stalled_open.fetch_add(1, Ordering::SeqCst);
                        let ended = hold(&mut s, &stop);
                        counts.stalled_open.fetch_sub(1, Ordering::SeqCst);
                        if ended {
                            counts.stalled_ended.fetch_add(1, Ordering::SeqCst);
                            pause(&stop, TICK);
                        }
                    }
                }),
            );
        }
        for i in 0..plan.tricklers {
            let (stop, counts) = (stop.clone(), counts.clone());
            spawn(
                &mut threads,
                format!("trickle-{i}"),
                Box::new(move || {
                    while !stop.load(Ordering::SeqCst) {
                        let Some(mut s) = connect(addr) else {
                            pause(&stop, TICK);
                            continue;
                        };
                        let head = format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\n");
                        if s.write_all(head.as_bytes()).is_err() {
                            continue;
                        }
                        // Odd workers grow one endless header line, even ones
                        // send header after header.
                        let mut n = 0u64;
                        let ended = loop {
                            if stop.load(Ordering::SeqCst) {
                                break false;
                            }
                            let chunk: &[u8] = if i % 2 == 1 {
                                if n == 0 {
                                    b"X-Trickle: a"
                                } else {
                                    b"a"
                                }
                            } else if n % 8 == 7 {
                                b"\r\n"
                            } else if n % 8 == 0 {
                                b"X-N: v"
                            } else {
                                b"v"
                            };
                            n += 1;
                            if s.write_all(chunk).is_err() {
                                break true;
                            }
                            // Reading shows a close (or a 408/431) at once.
                            let mut b = [0u8; 512];
                            match s.read(&mut b) {
                                Ok(_) => break true,
                                Err(e)
                                    if matches!(
                                        e.kind(),
                                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                                    ) => {}
                                Err(_) => break true,
                            }
                        };
                        if ended {
                            counts.trickles_ended.fetch_add(1, Ordering::SeqCst);
                        }
                    }
                }),
            );
        }
        if plan.idle > 0 {
            let (stop, counts) = (stop.clone(), counts.clone());
            let n = plan.idle;
            spawn(
                &mut threads,
                "idle".into(),
                Box::new(move || {
                    let mut held = Vec::with_capacity(n);
                    // A connect can time out while the listen queue is full: retry it.
                    let mut tries = 0;
                    while held.len() < n && tries < 4 * n && !stop.load(Ordering::SeqCst) {
                        tries += 1;
                        if let Some(s) = connect(addr) {
                            held.push(s);
                            counts.idle_opened.fetch_add(1, Ordering::SeqCst);
                        }
                    }
                    pause(&stop, Duration::from_secs(3600));
                    drop(held);
                }),
            );
        }
        for i in 0..plan.droppers {
            let (stop, counts) = (stop.clone(), counts.clone());
            spawn(
                &mut threads,
                format!("drop-{i}"),
                Box::new(move || {
                    let mut n = 0u64;
                    while !stop.load(Ordering::SeqCst) {
                        if let Some(mut s) = connect(addr) {
                            let req = format!(
                                "POST /api/action/stop HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
                                 Content-Length: 100\r\n\r\n{{\"a\":"
                            );
                            // Cut inside the head, inside the body, or half-close after the head.
                            let cut = match n % 3 {
                                0 => req.len() / 3,
                                _ => req.len(),
                            };
                            let _ = s.write_all(&req.as_bytes()[..cut]);
                            if n % 3 == 2 {
                                let _ = s.shutdown(std::net::Shutdown::Write);
                            }
                            drop(s);
                            counts.dropped.fetch_add(1, Ordering::SeqCst);
                        }
                        n += 1;
                        pause(&stop, Duration::from_millis(20));
                    }
                }),
            );
        }
        Load {
            stop,
            threads,
            counts,
        }
    }

    /// Ends every client and waits for them.
    pub fn stop(self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

/// One request on a fresh connection with a deadline for the whole reply;
/// gives the reply and how long it took from connect to the last byte.
pub fn timed(addr: SocketAddr, request: &[u8], deadline: Duration) -> std::io::Result<(Reply, Duration)> {
    let t0 = Instant::now();
    let mut s = TcpStream::connect_timeout(&addr, deadline)?;
    s.set_nodelay(true)?;
    s.write_all(request)?;
    let mut bytes = Vec::new();
    let mut buf = [0u8; 16384];
    loop {
        if let Some(r) = parse_reply(&bytes, true) {
            return Ok((r, t0.elapsed()));
        }
        let left = deadline.checked_sub(t0.elapsed()).unwrap_or_default();
        if left.is_zero() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                format!("no whole reply within {deadline:?}"),
            ));
        }
        s.set_read_timeout(Some(left))?;
        let n = s.read(&mut buf)?;
        if n == 0 {
            return parse_reply(&bytes, false)
                .map(|r| (r, t0.elapsed()))
                .ok_or_else(|| std::io::Error::other("the connection closed before a reply"));
        }
        bytes.extend_from_slice(&buf[..n]);
    }
}

/// `GET /api/state` and `POST /api/action/stop` as raw requests.
pub fn probes(addr: SocketAddr, token: Option<&str>) -> (Vec<u8>, Vec<u8>) {
    let auth = token
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    let state = format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\n{auth}Connection: close\r\n\r\n");
    let stop = format!(
        "POST /api/action/stop HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Type: application/json\r\n\
         Content-Length: 2\r\nConnection: close\r\n\r\n{{}}"
    );
    (state.into_bytes(), stop.into_bytes())
}

/// Sends a request head whose one header line is `total` bytes long, in
/// 64 KiB writes, until the server stops reading; gives the bytes it took
/// and its reply, if any.
pub fn huge_header(addr: SocketAddr, total: usize) -> (usize, Option<Reply>) {
    let head = format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\nX-Huge: ");
    let chunk = vec![b'a'; 64 * 1024];
    huge(addr, head.as_bytes(), &chunk, total, b"\r\n\r\n")
}

/// Sends a request line whose URL is `total` bytes long.
pub fn huge_url(addr: SocketAddr, total: usize) -> (usize, Option<Reply>) {
    let chunk = vec![b'a'; 64 * 1024];
    let tail = format!(" HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    huge(addr, b"GET /api/state?", &chunk, total, tail.as_bytes())
}

fn huge(addr: SocketAddr, head: &[u8], chunk: &[u8], total: usize, tail: &[u8]) -> (usize, Option<Reply>) {
    let Ok(mut s) = TcpStream::connect_timeout(&addr, Duration::from_secs(2)) else {
        return (0, None);
    };
    let _ = s.set_write_timeout(Some(Duration::from_secs(5)));
    let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
    let mut sent = 0;
    if s.write_all(head).is_ok() {
        while sent < total {
            let n = chunk.len().min(total - sent);
            match s.write(&chunk[..n]) {
                Ok(0) | Err(_) => break,
                Ok(k) => sent += k,
            }
        }
        let _ = s.write_all(tail);
    }
    let mut bytes = Vec::new();
    let _ = s.read_to_end(&mut bytes);
    (sent, parse_reply(&bytes, false))
}

/// The server's peak resident memory (`VmHWM`), KiB, from `/proc`.
pub fn peak_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()
}

/// The p-th percentile (0..=100) of sorted durations.
pub fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}
