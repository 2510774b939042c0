//! The console's HTTP/1.1 transport: hyper's HTTP/1 server on a small
//! tokio runtime, with every resource a client can hold bounded in time or
//! size, so that no client (with or without the token) can keep another
//! request from being answered. It knows nothing of the console's routes:
//! a [`Handle`] turns each request head into an [`Answer`].
//!
//! The bounds, all in [`Limits`]:
//! - the request head (start line and headers) must arrive within
//!   `header_timeout` and fit in `max_head` bytes (else 431 and close);
//!   the same timer closes a keep-alive connection idle for that long;
//! - a URL longer than `max_url` gets 414;
//! - a body is read only when the handler asks for it, at most `max_body`
//!   bytes (413) within `body_timeout` (408);
//! - a connection whose reply cannot be written for `stall_timeout` (a
//!   client that stops reading) is closed;
//! - at most `max_connections` connections are kept; a new one closes the
//!   oldest, so a flood of held connections cannot lock out a fresh
//!   request such as STOP, which is answered in well under a millisecond.
//!
//! Each connection is its own task and handlers never block (slow work,
//! such as encoding a frame, goes to one blocking thread of its own), so a
//! slow connection or a busy viewer delays no other request.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use http_body_util::{BodyExt, Full, Limited};
use hyper::body::{Body, Bytes, Incoming};
use hyper::header::{HeaderName, HeaderValue, CONNECTION};
use hyper::http::request::Parts;
use hyper::{Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio::task::AbortHandle;

/// What a client may hold, and for how long.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// The whole request head must arrive within this; also the keep-alive idle time.
    pub header_timeout: Duration,
    /// Largest request head (start line and headers), bytes.
    pub max_head: usize,
    /// Most header fields in one request.
    pub max_headers: usize,
    /// Longest URL (path and query), bytes.
    pub max_url: usize,
    /// Largest request body, bytes.
    pub max_body: usize,
    /// The whole body must arrive within this.
    pub body_timeout: Duration,
    /// A connection whose reply has not moved for this long (the client stopped reading) is closed.
    pub stall_timeout: Duration,
    /// Connections kept open at once; a new one closes the oldest.
    pub max_connections: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            // The page polls every 80-250 ms, so a live tab never idles this long.
            header_timeout: Duration::from_secs(5),
            max_head: 8 * 1024,
            max_headers: 64,
            max_url: 2048,
            max_body: 4096,
            body_timeout: Duration::from_secs(2),
            stall_timeout: Duration::from_secs(10),
            // A few tabs need a handful each; far below the default fd limit.
            max_connections: 128,
        }
    }
}

/// A reply before it is sent.
#[derive(Debug, Clone)]
pub struct Reply {
    /// HTTP status code.
    pub status: u16,
    /// Header fields, in order (names in any case).
    pub headers: Vec<(&'static str, String)>,
    /// The body.
    pub body: Bytes,
}

impl Reply {
    /// A reply with a `Content-Type` and a body.
    pub fn new(status: u16, content_type: &str, body: impl Into<Bytes>) -> Self {
        Reply {
            status,
            headers: vec![("Content-Type", content_type.to_string())],
            body: body.into(),
        }
    }
}

/// Why a request body could not be had.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyError {
    /// Longer than [`Limits::max_body`].
    TooLarge,
    /// Not all there within [`Limits::body_timeout`].
    Timeout,
    /// The client broke the body off or framed it wrongly.
    Broken,
}

/// Turns a request body into a reply (runs once the body is read).
pub type WithBody = Box<dyn FnOnce(Result<Bytes, BodyError>) -> Reply + Send>;

/// Work that takes milliseconds (encoding an image): it runs on the
/// transport's one blocking thread, never on the threads that answer STOP.
pub type Slow = Box<dyn FnOnce() -> Reply + Send>;

/// What the handler makes of a request head.
pub enum Answer {
    /// The reply, without reading any body.
    Now(Reply),
    /// Read the body (within the limits), then reply.
    WithBody(WithBody),
    /// Make the reply off the answering threads (see [`Slow`]).
    Slow(Slow),
}

impl std::fmt::Debug for Answer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Answer::Now(r) => f.debug_tuple("Now").field(r).finish(),
            Answer::WithBody(_) => f.write_str("WithBody(..)"),
            Answer::Slow(_) => f.write_str("Slow(..)"),
        }
    }
}

/// The application: answers a request head. It must not block for long
/// (it runs on the transport's threads).
pub type Handle = Arc<dyn Fn(&Parts) -> Answer + Send + Sync>;

/// A running server; [`Server::shutdown`] ends it.
pub struct Server {
    runtime: tokio::runtime::Runtime,
    addr: SocketAddr,
    stop: watch::Sender<bool>,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl Server {
    /// Answers on `listener` with `handle`, on two threads of its own.
    ///
    /// # Errors
    /// When the runtime cannot start or the listener cannot be used.
    pub fn start(listener: std::net::TcpListener, limits: Limits, handle: Handle) -> io::Result<Server> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .max_blocking_threads(1)
            .thread_name("console-http")
            .enable_io()
            .enable_time()
            .build()?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let listener = {
            let _enter = runtime.enter();
            TcpListener::from_std(listener)?
        };
        let (stop, stopped) = watch::channel(false);
        runtime.spawn(accept_loop(listener, limits, handle, stopped));
        Ok(Server { runtime, addr, stop })
    }

    /// The address it listens on (with the real port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops accepting, closes every connection and ends the threads.
    pub fn shutdown(self) {
        let _ = self.stop.send(true);
        self.runtime.shutdown_timeout(Duration::from_millis(500));
    }
}

async fn accept_loop(
    listener: TcpListener,
    limits: Limits,
    handle: Handle,
    mut stopped: watch::Receiver<bool>,
) {
    let mut open: VecDeque<AbortHandle> = VecDeque::new();
    let mut last_complaint: Option<Instant> = None;
    loop {
        let accepted = tokio::select! {
            _ = stopped.changed() => break,
            a = listener.accept() => a,
        };
        match accepted {
            Ok((stream, _peer)) => {
                open.retain(|t| !t.is_finished());
                // The oldest connection makes room: it has had the most time.
                while open.len() >= limits.max_connections.max(1) {
                    if let Some(oldest) = open.pop_front() {
                        oldest.abort();
                    }
                }
                let task = tokio::spawn(connection(stream, limits, handle.clone()));
                open.push_back(task.abort_handle());
            }
            Err(e) => {
                // Out of descriptors, most likely: say so now and then, retry soon.
                if last_complaint.is_none_or(|t| t.elapsed() > Duration::from_secs(10)) {
                    eprintln!("microinject serve: accepting a connection failed: {e}");
                    last_complaint = Some(Instant::now());
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    }
    for t in open {
        t.abort();
    }
}

async fn connection(stream: TcpStream, limits: Limits, handle: Handle) {
    // Small replies go out at once rather than after Nagle's delay.
    let _ = stream.set_nodelay(true);
    let stall = Arc::new(WriteStall::new());
    let io = TokioIo::new(Watched {
        inner: stream,
        stall: stall.clone(),
    });
    let service = hyper::service::service_fn(move |request| {
        let handle = handle.clone();
        async move { Ok::<_, Infallible>(respond(request, &handle, &limits).await) }
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout)
        .max_buf_size(limits.max_head.max(8192) * 2)
        .max_header_size(limits.max_head)
        .max_headers(limits.max_headers)
        .keep_alive(true);
    let served = builder.serve_connection(io, service);
    tokio::select! {
        // Errors here are the client's (a reset, a bad head, a timeout): hyper
        // has already answered what can be answered.
        _ = served => {}
        _ = stall.stalled(limits.stall_timeout) => {}
    }
}

async fn respond(request: Request<Incoming>, handle: &Handle, limits: &Limits) -> Response<Full<Bytes>> {
    let (head, body) = request.into_parts();
    let url_len = head.uri.path_and_query().map_or(0, |p| p.as_str().len());
    if url_len > limits.max_url {
        return closing(text(414, "the URL is too long"));
    }
    match handle(&head) {
        Answer::Now(reply) => into_response(reply),
        Answer::Slow(work) => match tokio::task::spawn_blocking(work).await {
            Ok(reply) => into_response(reply),
            Err(_) => text(500, "the reply could not be made"),
        },
        Answer::WithBody(then) => {
            let read = read_body(body, limits).await;
            let failed = read.is_err();
            let response = into_response(then(read));
            // The rest of a refused body is never read: the connection cannot be reused.
            if failed {
                closing(response)
            } else {
                response
            }
        }
    }
}

async fn read_body(body: Incoming, limits: &Limits) -> Result<Bytes, BodyError> {
    if body.size_hint().lower() > limits.max_body as u64 {
        return Err(BodyError::TooLarge);
    }
    let limited = Limited::new(body, limits.max_body);
    match tokio::time::timeout(limits.body_timeout, limited.collect()).await {
        Err(_) => Err(BodyError::Timeout),
        Ok(Ok(collected)) => Ok(collected.to_bytes()),
        Ok(Err(e)) if e.is::<http_body_util::LengthLimitError>() => Err(BodyError::TooLarge),
        Ok(Err(_)) => Err(BodyError::Broken),
    }
}

/// The transport's own refusals: plain text that no browser may sniff or keep.
fn text(status: u16, why: &str) -> Response<Full<Bytes>> {
    let mut reply = Reply::new(status, "text/plain; charset=utf-8", format!("{why}\n"));
    reply.headers.push(("X-Content-Type-Options", "nosniff".into()));
    reply.headers.push(("Cache-Control", "no-store".into()));
    into_response(reply)
}

fn closing(mut response: Response<Full<Bytes>>) -> Response<Full<Bytes>> {
    response
        .headers_mut()
        .insert(CONNECTION, HeaderValue::from_static("close"));
    response
}

fn into_response(reply: Reply) -> Response<Full<Bytes>> {
    let mut response = Response::new(Full::new(reply.body));
    *response.status_mut() = StatusCode::from_u16(reply.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let headers = response.headers_mut();
    for (name, value) in reply.headers {
        // Our own names and values; one that is not valid HTTP is left out
        // rather than sent broken.
        if let (Ok(n), Ok(v)) = (
            HeaderName::from_bytes(name.as_bytes()),
            HeaderValue::from_str(&value),
        ) {
            headers.append(n, v);
        }
    }
    response
}

/// Since when a connection's reply has been waiting for the client to read.
#[derive(Debug)]
struct WriteStall {
    start: Instant,
    /// Milliseconds after `start` plus one; 0 while writes go through.
    blocked_ms: AtomicU64,
}

impl WriteStall {
    fn new() -> Self {
        WriteStall {
            start: Instant::now(),
            blocked_ms: AtomicU64::new(0),
        }
    }

    fn now_ms(&self) -> u64 {
        self.start.elapsed().as_millis() as u64 + 1
    }

    /// Notes how a write went: blocked (the client's window is full) or through.
    fn note<T>(&self, polled: &Poll<io::Result<T>>) {
        match polled {
            Poll::Pending => {
                // Keep the first instant of a run of blocked writes.
                let _ =
                    self.blocked_ms
                        .compare_exchange(0, self.now_ms(), Ordering::Relaxed, Ordering::Relaxed);
            }
            Poll::Ready(_) => self.blocked_ms.store(0, Ordering::Relaxed),
        }
    }

    fn blocked_for(&self) -> Option<Duration> {
        match self.blocked_ms.load(Ordering::Relaxed) {
            0 => None,
            since => Some(Duration::from_millis(self.now_ms().saturating_sub(since))),
        }
    }

    /// Resolves once a write has been blocked for `limit`.
    async fn stalled(&self, limit: Duration) {
        loop {
            let wait = match self.blocked_for() {
                Some(d) if d >= limit => return,
                Some(d) => limit - d,
                None => limit,
            };
            tokio::time::sleep(wait).await;
        }
    }
}

/// A socket that notes when its writes block, for the stall watchdog.
struct Watched {
    inner: TcpStream,
    stall: Arc<WriteStall>,
}

impl AsyncRead for Watched {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for Watched {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write(cx, data);
        self.stall.note(&polled);
        polled
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        self.stall.note(&polled);
        polled
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    //! The transport alone, with short limits, over a handler that echoes:
    //! each bound is shown to end a hostile client by itself.

    use super::*;
    use std::io::{Read, Write};
    use std::net::TcpStream;

    fn limits() -> Limits {
        Limits {
            header_timeout: Duration::from_millis(300),
            max_head: 8192,
            max_headers: 16,
            max_url: 256,
            max_body: 64,
            body_timeout: Duration::from_millis(300),
            stall_timeout: Duration::from_millis(600),
            max_connections: 4,
        }
    }

    /// GET answers "got <path>"; POST reads the body and answers its length.
    fn start(limits: Limits) -> Server {
        let handle: Handle = Arc::new(|head: &Parts| {
            let path = head.uri.path().to_string();
            if head.method == hyper::Method::POST {
                Answer::WithBody(Box::new(|body| match body {
                    Ok(b) => Reply::new(200, "text/plain", format!("{} bytes", b.len())),
                    Err(BodyError::TooLarge) => Reply::new(413, "text/plain", "too large"),
                    Err(BodyError::Timeout) => Reply::new(408, "text/plain", "timeout"),
                    Err(BodyError::Broken) => Reply::new(400, "text/plain", "broken"),
                }))
            } else if path == "/slow" {
                Answer::Slow(Box::new(|| {
                    std::thread::sleep(Duration::from_millis(800));
                    Reply::new(200, "text/plain", "slow")
                }))
            } else if path == "/big" {
                Answer::Now(Reply::new(200, "text/plain", vec![b'x'; 32 << 20]))
            } else {
                Answer::Now(Reply::new(200, "text/plain", format!("got {path}")))
            }
        });
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        Server::start(listener, limits, handle).expect("start")
    }

    fn connect(server: &Server) -> TcpStream {
        let s = TcpStream::connect(server.local_addr()).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(5))).expect("timeout");
        s
    }

    /// Everything the server sends until it closes (or 5 s pass).
    fn read_all(s: &mut TcpStream) -> String {
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        String::from_utf8_lossy(&out).into_owned()
    }

    /// Whether the server closed `s` (rather than the client's read timing out).
    fn closed_by_server(s: &mut TcpStream) -> bool {
        match s.read(&mut [0u8; 16]) {
            Ok(0) => true,
            Err(e) => e.kind() == io::ErrorKind::ConnectionReset,
            Ok(_) => false,
        }
    }

    fn status(reply: &str) -> u16 {
        reply.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or(0)
    }

    fn get(server: &Server, path: &str) -> String {
        let mut s = connect(server);
        let req = format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
        s.write_all(req.as_bytes()).expect("send");
        read_all(&mut s)
    }

    #[test]
    fn a_request_is_answered_and_a_long_url_refused() {
        let server = start(limits());
        let r = get(&server, "/hello?a=1");
        assert_eq!(status(&r), 200, "{r}");
        assert!(r.ends_with("got /hello"), "{r}");
        let r = get(&server, &format!("/{}", "a".repeat(300)));
        assert_eq!(status(&r), 414, "{r}");
        server.shutdown();
    }

    #[test]
    fn slow_replies_do_not_hold_up_a_quick_one() {
        let server = start(limits());
        // Three slow replies queue on the one blocking thread (2.4 s in all)...
        let mut slow: Vec<TcpStream> = (0..3)
            .map(|_| {
                let mut s = connect(&server);
                s.write_all(b"GET /slow HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                    .expect("send");
                s
            })
            .collect();
        std::thread::sleep(Duration::from_millis(100));
        // ...while a quick request is answered before any of them.
        let r = get(&server, "/quick");
        assert!(r.ends_with("got /quick"), "{r}");
        for s in &mut slow {
            s.set_nonblocking(true).expect("nonblocking");
            let early = s.read(&mut [0u8; 64]);
            assert!(
                matches!(&early, Err(e) if e.kind() == io::ErrorKind::WouldBlock),
                "a slow reply came before the quick one: {early:?}"
            );
            s.set_nonblocking(false).expect("blocking");
        }
        for s in &mut slow {
            assert!(read_all(s).ends_with("slow"));
        }
        server.shutdown();
    }

    #[test]
    fn a_stalled_body_gets_408_and_an_oversized_one_413_at_once() {
        let server = start(limits());
        let mut s = connect(&server);
        s.write_all(b"POST /p HTTP/1.1\r\nHost: x\r\nContent-Length: 10\r\n\r\nabc")
            .expect("send");
        let r = read_all(&mut s);
        assert_eq!(status(&r), 408, "{r}");
        assert!(r.to_ascii_lowercase().contains("connection: close"), "{r}");

        // Refused on its Content-Length: a 408 would mean it waited for the body.
        let mut s = connect(&server);
        s.write_all(b"POST /p HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000\r\n\r\n")
            .expect("send");
        let r = read_all(&mut s);
        assert_eq!(status(&r), 413, "{r}");

        // A body sent in full is read.
        let mut s = connect(&server);
        s.write_all(b"POST /p HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Length: 5\r\n\r\nhello")
            .expect("send");
        let r = read_all(&mut s);
        assert!(r.ends_with("5 bytes"), "{r}");
        server.shutdown();
    }

    #[test]
    fn a_trickled_or_oversized_head_is_cut_off() {
        let server = start(limits());
        // One byte every 50 ms: never a whole head; closed at the header timeout.
        let mut s = connect(&server);
        s.set_read_timeout(Some(Duration::from_millis(50)))
            .expect("timeout");
        s.write_all(b"GET / HTTP/1.1\r\nX-Slow: ").expect("send");
        let t0 = Instant::now();
        let closed = loop {
            if s.write_all(b"a").is_err() {
                break true;
            }
            match s.read(&mut [0u8; 256]) {
                Ok(_) => break true,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::TimedOut => {}
                Err(_) => break true,
            }
            if t0.elapsed() > Duration::from_secs(5) {
                break false;
            }
        };
        assert!(closed, "a trickled head was kept open for 5 s");

        let mut s = connect(&server);
        let head = format!(
            "GET / HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
            "a".repeat(20_000)
        );
        let _ = s.write_all(head.as_bytes());
        let r = read_all(&mut s);
        assert_eq!(status(&r), 431, "{r}");

        let mut s = connect(&server);
        let many: String = (0..40).map(|i| format!("X-{i}: v\r\n")).collect();
        let _ = s.write_all(format!("GET / HTTP/1.1\r\nHost: x\r\n{many}\r\n").as_bytes());
        let r = read_all(&mut s);
        assert_eq!(status(&r), 431, "{r}");
        server.shutdown();
    }

    #[test]
    fn an_idle_connection_is_closed_and_a_new_one_evicts_the_oldest() {
        let server = start(Limits {
            header_timeout: Duration::from_secs(30),
            stall_timeout: Duration::from_secs(30),
            ..limits()
        });
        // Fill every slot with idle connections, then one more request.
        let mut idle: Vec<TcpStream> = (0..4).map(|_| connect(&server)).collect();
        std::thread::sleep(Duration::from_millis(100));
        let r = get(&server, "/fresh");
        assert!(r.ends_with("got /fresh"), "a fresh request was locked out: {r}");
        // The oldest idle connection made room.
        assert!(closed_by_server(&mut idle[0]), "the oldest was not closed");
        server.shutdown();

        // With the default short header timeout an idle connection closes by itself.
        let server = start(limits());
        let mut s = connect(&server);
        assert!(closed_by_server(&mut s), "an idle connection was kept for 5 s");
        server.shutdown();
    }

    #[test]
    fn a_client_that_stops_reading_its_reply_is_dropped() {
        let server = start(limits());
        let mut s = connect(&server);
        s.write_all(b"GET /big HTTP/1.1\r\nHost: x\r\n\r\n")
            .expect("send");
        // Read nothing until the stall timeout has passed twice over.
        std::thread::sleep(Duration::from_millis(1500));
        let mut got = 0usize;
        let mut buf = vec![0u8; 1 << 16];
        loop {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => got += n,
            }
        }
        assert!(
            got < 32 << 20,
            "the whole 32 MiB reply waited for a client that did not read"
        );
        server.shutdown();
    }
}
