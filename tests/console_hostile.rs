//! `microinject serve` under hostile clients on loopback: no client without
//! the operator's cooperation may keep STOP or the state from being
//! answered, and no header can grow the server's memory.
//!
//! The contract (issue #11): while 16 connections stall their bodies, others
//! trickle endless headers, hundreds sit idle and some drop mid-request,
//! `GET /api/state` and `POST /api/action/stop` are each answered within
//! 200 ms. Every hostile client stops by itself when the test ends.

mod console_support;

use std::sync::atomic::Ordering;
use std::time::Duration;

use console_support::hostile::{self, Load, Plan};
use console_support::{wait_for, Console};

const TOKEN: &str = "hostile-test-token-0123";
/// The contract: STOP and the state are answered within this.
const CONTRACT: Duration = Duration::from_millis(200);
/// Probes of each kind.
const PROBES: usize = 20;

#[test]
fn stop_and_state_are_answered_within_200_ms_under_hostile_clients() {
    let c = Console::start(&["--token", TOKEN]);
    let plan = Plan::default();
    let load = Load::start(c.addr, Some(TOKEN), plan);
    let in_place = || {
        let n = &load.counts;
        n.stalled_open.load(Ordering::SeqCst) >= plan.stalled_bodies
            && n.idle_opened.load(Ordering::SeqCst) >= plan.idle
            && n.dropped.load(Ordering::SeqCst) >= 6
    };
    let t0 = std::time::Instant::now();
    while !in_place() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the hostile clients are not in place after 10 s: {:?}",
            load.counts
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // A little more time, so the tricklers are deep into their headers.
    std::thread::sleep(Duration::from_millis(300));
    let (state, stop) = hostile::probes(c.addr, Some(TOKEN));
    let mut worst = Duration::ZERO;
    for i in 0..PROBES {
        for (what, req, want) in [
            ("GET /api/state", &state, 200),
            ("POST /api/action/stop", &stop, 202),
        ] {
            let open = load.counts.stalled_open.load(Ordering::SeqCst);
            let (reply, took) = hostile::timed(c.addr, req, CONTRACT).unwrap_or_else(|e| {
                panic!("{what} (probe {i}) went unanswered with {open} stalled bodies open: {e}")
            });
            assert_eq!(
                reply.status,
                want,
                "{what}: {}",
                String::from_utf8_lossy(&reply.body)
            );
            worst = worst.max(took);
        }
    }
    let (reply, _) = hostile::timed(c.addr, &state, CONTRACT).expect("state after the probes");
    assert_eq!(reply.json()["stopped"], true, "the STOPs reached the rig state");
    load.stop();
    eprintln!("worst probe {worst:?} of {} under {plan:?}", 2 * PROBES);
}

#[test]
fn stalled_bodies_and_trickled_headers_are_cut_off_by_the_server() {
    let c = Console::start(&["--token", TOKEN]);
    let plan = Plan {
        stalled_bodies: 2,
        tricklers: 2,
        idle: 0,
        droppers: 0,
    };
    let load = Load::start(c.addr, Some(TOKEN), plan);
    // The server, not the client, ends them: a body timeout and a header timeout.
    wait_for(
        Duration::from_secs(20),
        "the server to end the stalled requests",
        || {
            let n = &load.counts;
            (n.stalled_ended.load(Ordering::SeqCst) >= plan.stalled_bodies
                && n.trickles_ended.load(Ordering::SeqCst) >= plan.tricklers)
                .then_some(())
        },
    );
    load.stop();
}

#[test]
fn a_huge_header_or_url_is_refused_without_growing_the_server() {
    let c = Console::start(&["--token", TOKEN]);
    let (state, _) = hostile::probes(c.addr, Some(TOKEN));
    hostile::timed(c.addr, &state, Duration::from_secs(5)).expect("the console answers");
    let pid = c.child.id();
    let before = hostile::peak_rss_kib(pid).expect("VmHWM of the server");
    let total = 128 << 20;
    let (taken, reply) = hostile::huge_header(c.addr, total);
    assert!(taken < total, "the server read all of a {total}-byte header line");
    if let Some(r) = &reply {
        assert_eq!(
            r.status,
            431,
            "a huge header: {}",
            String::from_utf8_lossy(&r.body)
        );
    }
    let (taken, reply) = hostile::huge_url(c.addr, 16 << 20);
    assert!(taken < 16 << 20, "the server read all of a 16 MiB URL");
    if let Some(r) = &reply {
        assert!(matches!(r.status, 414 | 431), "a huge URL: {}", r.status);
    }
    let after = hostile::peak_rss_kib(pid).expect("VmHWM of the server");
    let grown_mib = after.saturating_sub(before) as f64 / 1024.0;
    assert!(
        grown_mib < 16.0,
        "the server's peak memory grew by {grown_mib:.1} MiB ({before} -> {after} KiB)"
    );
    eprintln!("peak RSS {before} -> {after} KiB after a 128 MiB header line and a 16 MiB URL");
    // A URL inside the head limit but longer than any route is refused by name.
    let long = format!(
        "GET /api/state?pad={} HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {TOKEN}\r\nConnection: close\r\n\r\n",
        "a".repeat(3000),
        c.addr
    );
    let (r, _) = hostile::timed(c.addr, long.as_bytes(), Duration::from_secs(5)).expect("a reply");
    assert_eq!(r.status, 414, "{}", String::from_utf8_lossy(&r.body));
    let (r, _) = hostile::timed(c.addr, &state, Duration::from_secs(5)).expect("still answering");
    assert_eq!(r.status, 200);
}
