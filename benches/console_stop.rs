//! How fast `microinject serve` answers STOP and the state while hostile
//! clients hold it: 16 connections stalling their bodies, 4 trickling
//! endless headers, 200 idle, 2 dropping requests halfway (the load of
//! `tests/console_hostile.rs`), all on loopback. Each STOP is a fresh
//! connection, timed from connect to the last byte of the reply.
//!
//! Prints p50/p99/max over 200 STOPs (and 200 state reads) with and without
//! the load, then criterion's estimate of the mean under load.

#[path = "../tests/console_support/mod.rs"]
mod console_support;

use std::sync::atomic::Ordering;
use std::time::Duration;

use console_support::hostile::{self, percentile, Load, Plan};
use console_support::Console;
use criterion::{criterion_group, criterion_main, Criterion};

const TOKEN: &str = "bench-token-0123456789";
const SAMPLES: usize = 200;
/// Far beyond the 200 ms contract: a miss is counted, not waited out.
const DEADLINE: Duration = Duration::from_secs(2);

fn one(addr: std::net::SocketAddr, req: &[u8], want: u16) -> Duration {
    let (reply, took) = hostile::timed(addr, req, DEADLINE).expect("answered within 2 s");
    assert_eq!(reply.status, want, "{}", String::from_utf8_lossy(&reply.body));
    took
}

fn report(what: &str, addr: std::net::SocketAddr, req: &[u8], want: u16) {
    let mut t: Vec<Duration> = (0..SAMPLES).map(|_| one(addr, req, want)).collect();
    t.sort();
    let over = t.iter().filter(|d| **d > Duration::from_millis(200)).count();
    println!(
        "{what:<40} n={SAMPLES} p50 {:>9.3?} p99 {:>9.3?} max {:>9.3?} over 200 ms: {over}",
        percentile(&t, 50.0),
        percentile(&t, 99.0),
        t[t.len() - 1],
    );
}

fn bench_stop(c: &mut Criterion) {
    let console = Console::start(&["--token", TOKEN]);
    let addr = console.addr;
    let (state, stop) = hostile::probes(addr, Some(TOKEN));
    report("STOP, no other client", addr, &stop, 202);
    report("GET /api/state, no other client", addr, &state, 200);

    let plan = Plan::default();
    let load = Load::start(addr, Some(TOKEN), plan);
    let t0 = std::time::Instant::now();
    while load.counts.stalled_open.load(Ordering::SeqCst) < plan.stalled_bodies
        || load.counts.idle_opened.load(Ordering::SeqCst) < plan.idle
    {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "load not in place: {:?}",
            load.counts
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    report("STOP, under the hostile load", addr, &stop, 202);
    report("GET /api/state, under the hostile load", addr, &state, 200);

    let mut g = c.benchmark_group("console");
    g.sample_size(30).measurement_time(Duration::from_secs(5));
    g.bench_function("stop_under_hostile_load", |b| {
        b.iter_custom(|iters| (0..iters).map(|_| one(addr, &stop, 202)).sum())
    });
    g.finish();
    println!("hostile clients: {:?}", load.counts);
    load.stop();
}

criterion_group!(benches, bench_stop);
criterion_main!(benches);
