//! Who may talk to the console and who may drive the rig: the access token
//! (checked on every request when one is set) and the operator lease (one
//! controller at a time, every other viewer read-only).
//!
//! Time comes in as an argument so the rules are tested without waiting.

use std::io::Read;
use std::time::{Duration, Instant};

/// How long a lease lives without a heartbeat: a closed tab frees the rig.
pub const LEASE_TTL: Duration = Duration::from_secs(15);

/// Random hex from the OS (`/dev/urandom`), for tokens and lease ids.
///
/// # Errors
/// When the OS random source cannot be read: the console must not fall
/// back to guessable secrets.
pub fn random_hex(bytes: usize) -> std::io::Result<String> {
    let mut buf = vec![0u8; bytes];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut buf)?;
    Ok(buf.iter().map(|b| format!("{b:02x}")).collect())
}

/// Compares two secrets in time independent of where they first differ.
pub fn same_secret(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Whether a request carries the token, if the console has one.
///
/// The token may come as `Authorization: Bearer T`, as an
/// `X-Microinject-Token: T` header, or as `token=T` in the query (for the
/// first page load and `<img>` sources, which cannot set headers).
pub fn token_ok(expected: Option<&str>, bearer: Option<&str>, query_token: Option<&str>) -> bool {
    match expected {
        None => true,
        Some(t) => [bearer, query_token]
            .into_iter()
            .flatten()
            .any(|given| same_secret(given, t)),
    }
}

/// The token in an `Authorization` header value of the Bearer scheme; the
/// scheme's name is matched in any case (RFC 9110 makes it case-insensitive).
pub fn bearer_token(authorization: &str) -> Option<&str> {
    let (scheme, token) = authorization.trim().split_once([' ', '\t'])?;
    let token = token.trim();
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty()).then_some(token)
}

/// Whether a request's `Origin` (if any) is this console's own: a page of
/// another site may not drive the rig even with the operator's browser.
///
/// No `Origin` is fine (scripts and command-line clients send none, and a
/// browser always sends one with a cross-site POST). Otherwise it must be
/// `http://` or `https://` followed by the request's `Host`, which must be
/// one of `hosts` when that list is not empty.
pub fn origin_ok(origin: Option<&str>, host: Option<&str>, hosts: &[String]) -> bool {
    let Some(origin) = origin else {
        return true;
    };
    let Some(authority) = origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
    else {
        // "null" (a sandboxed frame, a file:// page) and every other scheme.
        return false;
    };
    let Some(host) = host else {
        return false;
    };
    authority.eq_ignore_ascii_case(host)
        && (hosts.is_empty() || hosts.iter().any(|h| h.eq_ignore_ascii_case(host)))
}

/// The current holder of control.
#[derive(Debug, Clone)]
struct Holder {
    id: String,
    name: String,
    seen: Instant,
}

/// Why a claim or a controlled action was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LeaseRefusal {
    /// Someone else holds control (their display name).
    HeldBy(String),
    /// The request named no lease, or one that is not the current one.
    NotHolder,
}

/// One operator at a time: a lease that expires without heartbeats.
#[derive(Debug, Default)]
pub struct Lease {
    holder: Option<Holder>,
}

impl Lease {
    /// Nobody holds control.
    pub fn new() -> Self {
        Self::default()
    }

    fn expire(&mut self, now: Instant) {
        if self
            .holder
            .as_ref()
            .is_some_and(|h| now.duration_since(h.seen) > LEASE_TTL)
        {
            self.holder = None;
        }
    }

    /// Gives control to `name` under the fresh id `new_id`, unless someone
    /// else holds a live lease. Claiming again with the current id renews it.
    pub fn claim(
        &mut self,
        now: Instant,
        current: Option<&str>,
        name: &str,
        new_id: String,
    ) -> Result<String, LeaseRefusal> {
        self.expire(now);
        match &mut self.holder {
            Some(h) if current.is_some_and(|c| same_secret(c, &h.id)) => {
                h.seen = now;
                Ok(h.id.clone())
            }
            Some(h) => Err(LeaseRefusal::HeldBy(h.name.clone())),
            None => {
                self.holder = Some(Holder {
                    id: new_id.clone(),
                    name: name.to_string(),
                    seen: now,
                });
                Ok(new_id)
            }
        }
    }

    /// Checks that `id` is the live lease and renews it (every poll of the
    /// holder's page is a heartbeat).
    pub fn check(&mut self, now: Instant, id: Option<&str>) -> Result<(), LeaseRefusal> {
        self.expire(now);
        match (&mut self.holder, id) {
            (Some(h), Some(id)) if same_secret(id, &h.id) => {
                h.seen = now;
                Ok(())
            }
            _ => Err(LeaseRefusal::NotHolder),
        }
    }

    /// Gives control back; only the holder can.
    pub fn release(&mut self, now: Instant, id: Option<&str>) -> Result<(), LeaseRefusal> {
        self.check(now, id)?;
        self.holder = None;
        Ok(())
    }

    /// The holder's display name, if control is held.
    pub fn holder_name(&mut self, now: Instant) -> Option<String> {
        self.expire(now);
        self.holder.as_ref().map(|h| h.name.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_is_required_only_when_set_and_must_match_exactly() {
        assert!(token_ok(None, None, None));
        assert!(!token_ok(Some("abc"), None, None));
        assert!(!token_ok(Some("abc"), Some("abd"), Some("ab")));
        assert!(token_ok(Some("abc"), None, Some("abc")));
        assert!(token_ok(Some("abc"), Some("abc"), None));
        assert!(!same_secret("abc", "abcd"));
    }

    #[test]
    fn the_bearer_scheme_is_matched_in_any_case() {
        assert_eq!(bearer_token("Bearer abc"), Some("abc"));
        assert_eq!(bearer_token("bearer abc"), Some("abc"));
        assert_eq!(bearer_token("BEARER  abc "), Some("abc"));
        assert_eq!(bearer_token("Basic abc"), None);
        assert_eq!(bearer_token("Bearer"), None);
        assert_eq!(bearer_token("Bearer "), None);
        assert_eq!(bearer_token("Bearerabc"), None);
    }

    #[test]
    fn only_the_consoles_own_origin_may_post() {
        let local = vec!["127.0.0.1:8285".to_string(), "localhost:8285".to_string()];
        let h = Some("127.0.0.1:8285");
        assert!(origin_ok(None, h, &local), "no Origin: a script");
        assert!(origin_ok(Some("http://127.0.0.1:8285"), h, &local));
        assert!(origin_ok(
            Some("http://LOCALHOST:8285"),
            Some("localhost:8285"),
            &local
        ));
        assert!(!origin_ok(Some("http://evil.example"), h, &local));
        assert!(
            !origin_ok(Some("http://127.0.0.1:9999"), h, &local),
            "another port is another site"
        );
        assert!(!origin_ok(Some("null"), h, &local));
        assert!(!origin_ok(Some("file://"), h, &local));
        assert!(!origin_ok(Some("http://127.0.0.1:8285"), None, &local), "no Host");
        // Beyond loopback any Host is served, but the Origin must still match it.
        assert!(origin_ok(Some("http://rig.lab:8285"), Some("rig.lab:8285"), &[]));
        assert!(!origin_ok(Some("http://evil.example"), Some("rig.lab:8285"), &[]));
    }

    #[test]
    fn second_operator_is_refused_until_release_or_expiry() {
        let t0 = Instant::now();
        let mut lease = Lease::new();
        let a = lease.claim(t0, None, "alice", "id-a".into()).expect("free");
        assert_eq!(
            lease.claim(t0, None, "bob", "id-b".into()),
            Err(LeaseRefusal::HeldBy("alice".into()))
        );
        assert_eq!(lease.check(t0, Some("id-b")), Err(LeaseRefusal::NotHolder));
        assert_eq!(lease.check(t0, None), Err(LeaseRefusal::NotHolder));
        assert_eq!(lease.release(t0, Some("id-b")), Err(LeaseRefusal::NotHolder));
        // A heartbeat keeps it alive past one TTL.
        let t1 = t0 + LEASE_TTL - Duration::from_secs(1);
        assert!(lease.check(t1, Some(&a)).is_ok());
        let t2 = t1 + LEASE_TTL - Duration::from_secs(1);
        assert!(lease.check(t2, Some(&a)).is_ok());
        // Silence frees it.
        let t3 = t2 + LEASE_TTL + Duration::from_secs(1);
        assert_eq!(lease.holder_name(t3), None);
        let b = lease.claim(t3, None, "bob", "id-b".into()).expect("expired");
        assert_eq!(b, "id-b");
        lease.release(t3, Some("id-b")).expect("holder releases");
        assert_eq!(lease.holder_name(t3), None);
    }

    #[test]
    fn random_hex_has_the_asked_length_and_varies() {
        let a = random_hex(16).expect("urandom");
        let b = random_hex(16).expect("urandom");
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
    }
}
