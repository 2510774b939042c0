//! The operator console: a local web page served by the binary itself, with
//! the paper's buttons, the live view with overlays, the focus curve, the
//! info blocks and the results table.
//!
//! Threads: a few HTTP threads ([`server`]) that only read the shared state
//! and queue actions, and one worker ([`worker`]) that owns the rig through
//! a [`backend::Backend`]; every rig action goes through the control code
//! and the run's MCAP log there. The console decides nothing about the rig.

pub mod access;
pub mod backend;
pub mod guard;
pub mod server;
pub mod sim;
pub mod sink;
pub mod state;
pub mod worker;

#[cfg(test)]
mod tests;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use anyhow::Context as _;

use backend::{Backend, Finish};
use state::Shared;

/// How long the page may still read the final state after Exit.
const GRACE: Duration = Duration::from_millis(1500);
/// Request threads: the page polls state and frames at once, plus viewers.
const HTTP_THREADS: usize = 4;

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
    let server = tiny_http::Server::http(cfg.bind)
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", cfg.bind))?;
    let addr = server
        .server_addr()
        .to_ip()
        .context("the console server is not on an IP address")?;
    let hosts = if addr.ip().is_loopback() {
        // Only the names a local browser uses: a page from another site that
        // resolves its own name to 127.0.0.1 (DNS rebinding) is refused.
        let p = addr.port();
        vec![
            format!("127.0.0.1:{p}"),
            format!("localhost:{p}"),
            format!("[::1]:{p}"),
        ]
    } else {
        Vec::new()
    };
    let shared = Arc::new(Shared::new(
        cfg.run_dir.clone(),
        cfg.log_path.clone(),
        backend.um_per_px(),
    ));
    let finish = Finish::new();
    let (tx, rx) = mpsc::channel();
    let ctx = Arc::new(server::Ctx {
        shared: shared.clone(),
        token: cfg.token.clone(),
        hosts,
        lease: Mutex::new(access::Lease::new()),
        worker: Mutex::new(tx),
        stop: backend.stop_handle(),
        finish: finish.clone(),
        shutdown: AtomicBool::new(false),
    });
    let server = Arc::new(server);
    let mut threads = Vec::new();
    for i in 0..HTTP_THREADS {
        let (server, ctx) = (server.clone(), ctx.clone());
        threads.push(
            std::thread::Builder::new()
                .name(format!("console-http-{i}"))
                .spawn(move || server::serve_loop(&server, &ctx))
                .context("cannot start an HTTP thread")?,
        );
    }
    let host = if addr.ip().is_unspecified() {
        "127.0.0.1".to_string()
    } else {
        addr.ip().to_string()
    };
    let host = if addr.is_ipv6() { format!("[{host}]") } else { host };
    let query = cfg
        .token
        .as_ref()
        .map(|t| format!("?token={t}"))
        .unwrap_or_default();
    started(&format!("http://{host}:{}/{query}", addr.port()));

    let worker_shared = shared.clone();
    let worker = std::thread::Builder::new()
        .name("console-rig".into())
        .spawn(move || worker::run(backend, worker_shared, rx, finish))
        .context("cannot start the rig worker")?;
    let worker_result = worker.join();
    if worker_result.is_err() {
        shared.lock().exited = true;
    }
    std::thread::sleep(GRACE);
    ctx.shutdown.store(true, Ordering::SeqCst);
    server.unblock();
    for t in threads {
        let _ = t.join();
    }
    if worker_result.is_err() {
        anyhow::bail!("the rig worker panicked; the log may be incomplete");
    }
    let s = shared.lock();
    if s.report.is_none() {
        anyhow::bail!("{}", s.status);
    }
    Ok(())
}
