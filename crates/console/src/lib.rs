//! The operator console: a local web page served by the binary itself, with
//! the paper's buttons, the live view with overlays, the focus curve, the
//! info blocks and the results table.
//!
//! Threads: the HTTP server ([`server::http`], two threads of a small tokio
//! runtime, every client bounded in time and size) whose routes
//! ([`server`]) only read the shared state, queue actions and trigger the
//! emergency stop; and one worker ([`worker`]) that owns the rig through a
//! [`backend::Backend`]; every rig action goes through the control code and
//! the run's MCAP log there. The console decides nothing about the rig.

pub mod access;
pub mod backend;
pub mod guard;
pub mod prompt;
pub mod real;
pub mod rig_backend;
pub mod server;
pub mod sim;
pub mod sink;
pub mod state;
pub mod worker;

#[cfg(test)]
mod tests;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use anyhow::Context as _;

use backend::{Backend, Finish};
use state::Shared;

/// How long the page may still read the final state after Exit.
const GRACE: Duration = Duration::from_millis(1500);

/// How the console is started.
#[derive(Debug, Clone)]
pub struct Config {
    /// The address to listen on.
    pub bind: SocketAddr,
    /// The token every request must carry, if any.
    pub token: Option<String>,
    /// The run directory (saved images, report).
    pub run_dir: PathBuf,
    /// The MCAP log.
    pub log_path: PathBuf,
    /// Ends the session from outside (a signal), as Exit does.
    pub shutdown: Shutdown,
}

/// Ends a console session from outside the page, as Exit does: the action
/// under way stops at its next step, the log is closed with its summary and
/// the report written. Cheap to clone; safe to call from a signal's thread.
#[derive(Debug, Clone, Default)]
pub struct Shutdown {
    flag: Arc<std::sync::atomic::AtomicBool>,
    finish: Finish,
}

impl Shutdown {
    /// Not asked yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the session to end.
    pub fn request(&self) {
        self.flag.store(true, std::sync::atomic::Ordering::SeqCst);
        self.finish.request();
    }

    /// Whether the end was asked for.
    pub fn requested(&self) -> bool {
        self.flag.load(std::sync::atomic::Ordering::SeqCst)
    }
}

/// Whether `token` can be put in a URL and a page as is.
pub fn token_is_safe(token: &str) -> bool {
    (8..=128).contains(&token.len())
        && token
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.~".contains(&b))
}

/// Serves the console until Exit; `started` gets the page's URL once listening.
///
/// # Errors
/// When the address cannot be bound.
pub fn serve(cfg: Config, backend: Box<dyn Backend>, started: impl FnOnce(&str)) -> anyhow::Result<()> {
    let shared = Arc::new(Shared::new(
        cfg.run_dir.clone(),
        cfg.log_path.clone(),
        backend.um_per_px(),
    ));
    // A shutdown asks the running action to finish through the same flag as Exit.
    let finish = cfg.shutdown.finish.clone();
    let shutdown = cfg.shutdown.clone();
    let (tx, rx) = mpsc::channel();
    let listener =
        std::net::TcpListener::bind(cfg.bind).with_context(|| format!("cannot listen on {}", cfg.bind))?;
    let addr = listener
        .local_addr()
        .context("the console server has no local address")?;
    let ctx = Arc::new(server::Ctx {
        shared: shared.clone(),
        token: cfg.token.clone(),
        hosts: allowed_hosts(addr),
        lease: Mutex::new(access::Lease::new()),
        worker: tx,
        stop: backend.stop_handle(),
        finish: finish.clone(),
        prompt: backend.prompt(),
    });
    let server = server::http::Server::start(listener, server::http::Limits::default(), server::handler(ctx))
        .context("cannot start the console's HTTP server")?;
    started(&page_url(server.local_addr(), cfg.token.as_deref()));

    let worker_shared = shared.clone();
    let worker = std::thread::Builder::new()
        .name("console-rig".into())
        .spawn(move || worker::run(backend, worker_shared, rx, finish, shutdown))
        .context("cannot start the rig worker")?;
    let worker_result = worker.join();
    if worker_result.is_err() {
        shared.lock().exited = true;
    }
    std::thread::sleep(GRACE);
    server.shutdown();
    if worker_result.is_err() {
        anyhow::bail!("the rig worker panicked; the log may be incomplete");
    }
    let s = shared.lock();
    if s.report.is_none() {
        anyhow::bail!("{}", s.status);
    }
    Ok(())
}

/// The Host header values a loopback console answers to: only the names a
/// local browser uses, so a page from another site that resolves its own
/// name to 127.0.0.1 (DNS rebinding) is refused. Any, beyond loopback.
fn allowed_hosts(addr: SocketAddr) -> Vec<String> {
    if !addr.ip().is_loopback() {
        return Vec::new();
    }
    let p = addr.port();
    vec![
        format!("127.0.0.1:{p}"),
        format!("localhost:{p}"),
        format!("[::1]:{p}"),
    ]
}

/// The URL to open: the listening address (127.0.0.1 for a wildcard) and the token.
fn page_url(addr: SocketAddr, token: Option<&str>) -> String {
    let host = if addr.ip().is_unspecified() {
        "127.0.0.1".to_string()
    } else {
        addr.ip().to_string()
    };
    let host = if addr.is_ipv6() { format!("[{host}]") } else { host };
    let query = token.map(|t| format!("?token={t}")).unwrap_or_default();
    format!("http://{host}:{}/{query}", addr.port())
}
