//! The console's routes: they check the Host header, the token, the
//! `Origin` of POSTs and the operator lease, answer from the shared state,
//! and hand accepted actions to the worker. Nothing here touches the rig
//! except the emergency stop. The HTTP transport, with its timeouts and
//! limits, is [`http`]; this module only turns request heads into replies.
//!
//! Routes (all need the token when one is set):
//! - `GET /`, `/console.js`, `/console.css`: the embedded page;
//! - `GET /api/state`: everything the page shows, as JSON;
//! - `GET /api/frame.jpg`: the latest frame;
//! - `POST /api/claim` `{"name": ".."}` -> `{"lease": ".."}`, `POST /api/release`;
//! - `POST /api/action/<start-live|stop-live|save-image|autofocus|image-process|microinject|exit|stop>`.
//!
//! Every POST must be `Content-Type: application/json` with a JSON object
//! body: a cross-site form cannot send that without a CORS preflight, which
//! this server never grants; and a POST whose `Origin` is not this console
//! is refused. Actions other than `stop` need the caller's lease in
//! `X-Lease`; `stop` is open to every viewer who passed the token, because
//! stopping motion is never the unsafe choice. STOP triggers the
//! manipulator's interrupt (an atomic flag) before it takes any lock, and
//! then only the display state's, which nobody holds for long.

pub mod http;

use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use hyper::body::Bytes;
use hyper::http::request::Parts;
use hyper::Method;
use rig::StopHandle;

use self::http::{Answer, BodyError, Reply};
use super::access::{self, Lease, LeaseRefusal};
use super::backend::Finish;
use super::state::{Action, Shared};

const PAGE: &str = include_str!("page.html");
const SCRIPT: &str = include_str!("page.js");
const STYLE: &str = include_str!("page.css");

/// What the routes share.
pub struct Ctx {
    /// The displayed state.
    pub shared: Arc<Shared>,
    /// The access token, if any.
    pub token: Option<String>,
    /// Host header values accepted (DNS-rebinding defence), or any when empty.
    pub hosts: Vec<String>,
    /// The operator lease.
    pub lease: Mutex<Lease>,
    /// To the worker.
    pub worker: Sender<Action>,
    /// Interrupts manipulator motion.
    pub stop: Arc<dyn StopHandle>,
    /// Asks a long action to end at the next safe point.
    pub finish: Finish,
    /// The rig's questions to the operator, if it asks any.
    pub prompt: Option<crate::prompt::ConsolePrompt>,
}

impl std::fmt::Debug for Ctx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ctx")
            .field("hosts", &self.hosts)
            .finish_non_exhaustive()
    }
}

fn json(status: u16, value: &serde_json::Value) -> Reply {
    Reply::new(status, "application/json", value.to_string())
}

fn error(status: u16, why: &str) -> Reply {
    json(status, &serde_json::json!({ "error": why }))
}

/// The transport's handler for the console: every reply carries the
/// security headers.
pub fn handler(ctx: Arc<Ctx>) -> http::Handle {
    Arc::new(move |head: &Parts| match route(head, &ctx) {
        Answer::Now(reply) => Answer::Now(secured(reply)),
        Answer::WithBody(then) => Answer::WithBody(Box::new(move |body| secured(then(body)))),
        Answer::Slow(work) => Answer::Slow(Box::new(move || secured(work()))),
    })
}

fn secured(mut reply: Reply) -> Reply {
    let csp =
        "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; connect-src 'self'; \
               frame-ancestors 'none'; base-uri 'none'; form-action 'none'";
    for (name, value) in [
        ("Cache-Control", "no-store"),
        ("X-Content-Type-Options", "nosniff"),
        ("Referrer-Policy", "no-referrer"),
        ("Content-Security-Policy", csp),
    ] {
        reply.headers.push((name, value.to_string()));
    }
    if reply.status == 401 {
        reply.headers.push(("WWW-Authenticate", "Bearer".to_string()));
    }
    reply
}

fn header_value<'r>(head: &'r Parts, name: &str) -> Option<&'r str> {
    head.headers.get(name).and_then(|v| v.to_str().ok())
}

/// Splits `path?query` and reads `key=value` pairs; `None` when malformed.
fn split_url(url: &str) -> Option<(&str, Vec<(&str, &str)>)> {
    let (path, query) = url.split_once('?').unwrap_or((url, ""));
    let mut pairs = Vec::new();
    for part in query.split('&').filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').unwrap_or((part, ""));
        if !k
            .bytes()
            .chain(v.bytes())
            .all(|b| b.is_ascii_alphanumeric() || b"-_.~".contains(&b))
        {
            return None;
        }
        pairs.push((k, v));
    }
    Some((path, pairs))
}

fn route(head: &Parts, ctx: &Arc<Ctx>) -> Answer {
    let url = head.uri.path_and_query().map_or("/", |p| p.as_str());
    let Some((path, query)) = split_url(url) else {
        return Answer::Now(error(400, "malformed query string"));
    };
    let host = header_value(head, "Host");
    if !ctx.hosts.is_empty()
        && !ctx
            .hosts
            .iter()
            .any(|h| host.is_some_and(|v| h.eq_ignore_ascii_case(v)))
    {
        return Answer::Now(error(403, "unexpected Host header"));
    }
    let query_token = query.iter().find(|(k, _)| *k == "token").map(|(_, v)| *v);
    let bearer = header_value(head, "Authorization")
        .and_then(access::bearer_token)
        .or_else(|| header_value(head, "X-Microinject-Token"));
    if !access::token_ok(ctx.token.as_deref(), bearer, query_token) {
        return Answer::Now(error(
            401,
            "a valid token is required (?token=... or Authorization: Bearer ...)",
        ));
    }
    let lease_id = header_value(head, "X-Lease").map(str::to_string);
    let reply = match (&head.method, path) {
        (&Method::GET, "/") => Reply::new(200, "text/html; charset=utf-8", page(query_token)),
        (&Method::GET, "/console.js") => Reply::new(200, "text/javascript; charset=utf-8", SCRIPT),
        (&Method::GET, "/console.css") => Reply::new(200, "text/css; charset=utf-8", STYLE),
        (&Method::GET, "/api/state") => state_json(ctx, lease_id.as_deref()),
        (&Method::GET, "/api/frame.jpg") => return frame_jpeg(ctx),
        (&Method::POST, p) if p == "/api/claim" || p == "/api/release" || p.starts_with("/api/action/") => {
            if !access::origin_ok(header_value(head, "Origin"), host, &ctx.hosts) {
                return Answer::Now(error(
                    403,
                    "a request from another site's page is refused (Origin)",
                ));
            }
            if !is_json(head) {
                return Answer::Now(error(415, "the body must be application/json"));
            }
            let (ctx, path) = (ctx.clone(), p.to_string());
            return Answer::WithBody(Box::new(move |body| match json_object(body) {
                Ok(body) => post(&ctx, &path, &body, lease_id.as_deref()),
                Err(reply) => reply,
            }));
        }
        (
            _,
            "/" | "/console.js" | "/console.css" | "/api/state" | "/api/frame.jpg" | "/api/claim"
            | "/api/release",
        ) => error(405, "method not allowed"),
        (_, p) if p.starts_with("/api/action/") => error(405, "actions are POST"),
        _ => error(404, "no such page"),
    };
    Answer::Now(reply)
}

fn page(query_token: Option<&str>) -> String {
    // Tokens are checked to be URL- and HTML-safe before they get here.
    let suffix = query_token.map(|t| format!("?token={t}")).unwrap_or_default();
    PAGE.replace("{{QUERY}}", &suffix)
}

fn is_json(head: &Parts) -> bool {
    header_value(head, "Content-Type").is_some_and(|v| {
        v.split(';')
            .next()
            .is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
    })
}

fn json_object(body: Result<Bytes, BodyError>) -> Result<serde_json::Map<String, serde_json::Value>, Reply> {
    let bytes = match body {
        Ok(b) => b,
        Err(BodyError::TooLarge) => return Err(error(413, "the body is too large")),
        Err(BodyError::Timeout) => return Err(error(408, "the body did not arrive in time")),
        Err(BodyError::Broken) => return Err(error(400, "the body could not be read")),
    };
    match serde_json::from_slice::<serde_json::Value>(&bytes) {
        Ok(serde_json::Value::Object(map)) => Ok(map),
        Ok(_) => Err(error(400, "the body must be a JSON object")),
        Err(e) => Err(error(400, &format!("the body is not JSON: {e}"))),
    }
}

fn post(
    ctx: &Ctx,
    path: &str,
    body: &serde_json::Map<String, serde_json::Value>,
    lease: Option<&str>,
) -> Reply {
    let now = Instant::now();
    if path == "/api/claim" {
        let name = match body.get("name") {
            None => "operator",
            Some(serde_json::Value::String(s)) if !s.is_empty() && s.len() <= 40 => s.as_str(),
            Some(_) => return error(400, "name must be a string of 1 to 40 characters"),
        };
        let fresh = match access::random_hex(16) {
            Ok(id) => id,
            Err(e) => return error(500, &format!("no random source for a lease: {e}")),
        };
        return match ctx
            .lease
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .claim(now, lease, name, fresh)
        {
            Ok(id) => json(200, &serde_json::json!({ "lease": id })),
            Err(LeaseRefusal::HeldBy(who)) => error(409, &format!("control is held by {who}")),
            Err(LeaseRefusal::NotHolder) => error(403, "not the holder"),
        };
    }
    if path == "/api/release" {
        return match ctx
            .lease
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .release(now, lease)
        {
            Ok(()) => json(200, &serde_json::json!({ "released": true })),
            Err(_) => error(403, "you do not hold control"),
        };
    }
    let slug = path.trim_start_matches("/api/action/");
    let Some(action) = Action::from_slug(slug) else {
        return error(404, "no such action");
    };
    if !body.is_empty() {
        return error(400, "actions take an empty JSON object");
    }
    if action == Action::Stop {
        emergency_stop(ctx);
        return json(202, &serde_json::json!({ "accepted": "stop" }));
    }
    if ctx
        .lease
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .check(now, lease)
        .is_err()
    {
        return error(403, "take control first: another operator or none holds it");
    }
    if action == Action::Continue {
        // The worker is busy running the job that asked: the answer goes straight to it.
        let answered = ctx
            .prompt
            .as_ref()
            .is_some_and(|p| p.answer(devices::stage::Answer::Continue));
        return if answered {
            json(202, &serde_json::json!({ "accepted": "continue" }))
        } else {
            error(409, "there is no question to continue from")
        };
    }
    if let Err(why) = ctx.shared.accept(action) {
        return error(409, why);
    }
    if action == Action::Exit {
        ctx.finish.request();
    }
    if ctx.worker.send(action).is_err() {
        return error(503, "the rig worker has stopped");
    }
    json(202, &serde_json::json!({ "accepted": action.slug() }))
}

fn emergency_stop(ctx: &Ctx) {
    // Motion first: the interrupt is a flag the driver polls, no lock.
    ctx.stop.stop();
    // A job waiting for the operator to move the dish stops too.
    if let Some(p) = &ctx.prompt {
        p.answer(devices::stage::Answer::Stop);
    }
    let mut s = ctx.shared.lock();
    s.stopped = true;
    let line = "EMERGENCY STOP: motion interrupted".to_string();
    s.status = line.clone();
    s.push_message(line);
}

fn state_json(ctx: &Ctx, lease: Option<&str>) -> Reply {
    let now = Instant::now();
    let (holder, you) = {
        let mut l = ctx.lease.lock().unwrap_or_else(|p| p.into_inner());
        let you = lease.is_some() && l.check(now, lease).is_ok();
        (l.holder_name(now), you)
    };
    let s = ctx.shared.lock();
    let question = ctx.prompt.as_ref().and_then(|p| p.question());
    let enabled: serde_json::Map<String, serde_json::Value> = Action::ALL
        .into_iter()
        .map(|a| {
            let on = match a {
                Action::Continue => question.is_some(),
                _ => s.allowed(a).is_ok(),
            };
            (a.slug().to_string(), serde_json::Value::Bool(on))
        })
        .collect();
    let frame = s.shot.as_ref().map(|shot| {
        serde_json::json!({
            "seq": shot.frame.seq, "t_ns": shot.frame.t_ns,
            "width": shot.frame.width, "height": shot.frame.height,
        })
    });
    let value = serde_json::json!({
        "status": s.status,
        "live": s.live,
        "busy": s.busy.map(Action::slug),
        "exiting": s.exiting,
        "prompt": question,
        "exited": s.exited,
        "stopped": s.stopped,
        "frame": frame,
        "z_um": s.z_um,
        "manipulator_um": s.manip_um,
        "um_per_px": s.um_per_px,
        "focus": { "curve": s.focus_curve, "best_z_um": s.focus_best_z, "done": s.focus_done },
        "embryos": s.embryos,
        "embryos_frame_seq": s.embryos_frame_seq,
        "detect_ms": s.detect_ms,
        "tip": s.tip,
        "target": s.target,
        "target_frame_seq": s.target_frame_seq,
        "progress": s.progress,
        "results": s.results,
        "saved": s.saved,
        "messages": s.messages,
        "run_dir": s.run_dir,
        "log": s.log_path,
        "report": s.report,
        "enabled": enabled,
        "operator": { "held": holder.is_some(), "name": holder, "you": you },
    });
    json(200, &value)
}

fn frame_jpeg(ctx: &Arc<Ctx>) -> Answer {
    let (shot, cached) = {
        let s = ctx.shared.lock();
        (s.shot.clone(), s.jpeg.clone())
    };
    let Some(shot) = shot else {
        return Answer::Now(error(404, "no frame yet: press Start Live"));
    };
    match cached {
        Some((seq, bytes)) if seq == shot.frame.seq => Answer::Now(jpeg_reply(seq, bytes)),
        // Encoding takes milliseconds: off the threads that answer STOP, and
        // outside the lock.
        _ => {
            let ctx = ctx.clone();
            Answer::Slow(Box::new(move || {
                // An encode queued before this one may have done this frame.
                if let Some((seq, bytes)) = ctx.shared.lock().jpeg.clone() {
                    if seq == shot.frame.seq {
                        return jpeg_reply(seq, bytes);
                    }
                }
                let mut out = Vec::new();
                let mut encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85);
                let (w, h) = (shot.frame.width as u32, shot.frame.height as u32);
                if let Err(e) = encoder.encode(&shot.frame.data, w, h, image::ExtendedColorType::L8) {
                    return error(500, &format!("cannot encode the frame: {e}"));
                }
                let bytes = Arc::new(out);
                ctx.shared.lock().jpeg = Some((shot.frame.seq, bytes.clone()));
                jpeg_reply(shot.frame.seq, bytes)
            }))
        }
    }
}

/// The header naming the frame a JPEG shows: the page draws an overlay
/// only on the frame it was computed from.
pub const FRAME_SEQ_HEADER: &str = "X-Frame-Seq";

fn jpeg_reply(seq: u64, bytes: Arc<Vec<u8>>) -> Reply {
    let mut reply = Reply::new(200, "image/jpeg", Bytes::from_owner(Jpeg(bytes)));
    reply.headers.push((FRAME_SEQ_HEADER, seq.to_string()));
    reply
}

/// The cached JPEG, sent without a copy.
struct Jpeg(Arc<Vec<u8>>);

impl AsRef<[u8]> for Jpeg {
    fn as_ref(&self) -> &[u8] {
        self.0.as_slice()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_split_and_junk_queries_are_refused() {
        let (p, q) = split_url("/api/state?token=ab12&x=1").expect("fine");
        assert_eq!(p, "/api/state");
        assert_eq!(q, vec![("token", "ab12"), ("x", "1")]);
        assert!(split_url("/?token=<script>").is_none());
        assert!(split_url("/?a=%00").is_none());
        assert_eq!(split_url("/").map(|(p, q)| (p, q.len())), Some(("/", 0)));
    }

    #[test]
    fn the_page_links_its_assets_with_the_token() {
        let html = page(Some("abc"));
        assert!(html.contains("console.js?token=abc"), "{html}");
        assert!(html.contains("console.css?token=abc"));
        assert!(!page(None).contains("{{QUERY}}"));
    }
}
