//! The stream camera against bridges written here: a good one, one that
//! refuses, one that lies about the size, one that goes silent.

use std::net::TcpListener;
use std::thread::JoinHandle;

use super::*;
use clock::SimClock;
use rig::Error as _;

/// A bridge on a loopback port answering each GRAB with `reply(n)`; returns its address.
fn bridge(
    reply: impl Fn(u64, &mut TcpStream) -> io::Result<()> + Send + 'static,
) -> (String, JoinHandle<()>) {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = l.local_addr().expect("addr").to_string();
    let t = std::thread::spawn(move || {
        let Ok((mut s, _)) = l.accept() else { return };
        let mut n = 0;
        while let Ok(true) = read_request(&mut s) {
            if reply(n, &mut s).is_err() {
                return;
            }
            n += 1;
        }
    });
    (addr, t)
}

fn ramp(w: u32, h: u32, n: u64) -> Vec<u8> {
    (0..w * h).map(|i| (u64::from(i) + n) as u8).collect()
}

#[test]
fn frames_arrive_whole_with_the_bridges_numbers_and_our_clock() {
    let (addr, t) = bridge(|n, s| write_frame(s, 7, 3, 100 + n, &ramp(7, 3, n)));
    let clock = SimClock::new();
    clock.advance_to(5_000);
    let mut cam = StreamCamera::connect(&addr, clock.clone()).expect("connects");
    assert_eq!(cam.size(), (7, 3));
    let mut f = Frame::new();
    clock.advance_to(9_000);
    cam.grab(&mut f).expect("grab");
    // The connect-time frame (seq 100) is never handed out: it predates the grab.
    assert_eq!((f.width, f.height, f.seq, f.t_ns), (7, 3, 101, 9_000));
    assert_eq!(f.data, ramp(7, 3, 1));
    cam.grab(&mut f).expect("grab");
    assert_eq!(f.seq, 102);
    drop(cam);
    t.join().expect("bridge");
}

#[test]
fn a_refusal_a_size_change_and_junk_are_errors_of_their_kind() {
    let (addr, t) = bridge(|n, s| match n {
        0 => write_frame(s, 4, 4, 0, &[9; 16]),
        1 => write_fail(s, "exposure failed"),
        _ => write_frame(s, 5, 4, n, &[9; 20]),
    });
    let mut cam = StreamCamera::connect(&addr, SimClock::new()).expect("connects");
    let mut f = Frame::new();
    let e = cam.grab(&mut f).expect_err("refused");
    assert_eq!(e.kind(), ErrorKind::Device);
    assert!(e.to_string().contains("exposure failed"), "{e}");
    let e = cam.grab(&mut f).expect_err("resized");
    assert_eq!(e.kind(), ErrorKind::Protocol);
    assert!(e.to_string().contains("5x4 frame after 4x4"), "{e}");
    drop(cam);
    t.join().expect("bridge");

    // A zero width, and something that is not a bridge at all.
    let zero_wide = [&MONO[..], &[0; 4], &1u32.to_le_bytes(), &[0; 8]].concat();
    for junk in [zero_wide, b"HTTP/1.1 200".to_vec()] {
        let (addr, t) = bridge(move |_, s| s.write_all(&junk));
        let e = StreamCamera::connect(&addr, SimClock::new()).expect_err("junk");
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        t.join().expect("bridge");
    }
}

#[test]
fn a_frame_too_big_is_refused_before_its_pixels_are_read() {
    let (addr, t) = bridge(|_, s| {
        let mut head = MONO.to_vec();
        head.extend_from_slice(&100_000u32.to_le_bytes());
        head.extend_from_slice(&100_000u32.to_le_bytes());
        head.extend_from_slice(&0u64.to_le_bytes());
        s.write_all(&head)
    });
    let e = StreamCamera::connect(&addr, SimClock::new()).expect_err("too big");
    assert!(e.to_string().contains("100000x100000"), "{e}");
    t.join().expect("bridge");
}

#[test]
fn only_local_addresses_are_taken() {
    assert!(matches!(Address::parse("127.0.0.1:7000"), Ok(Address::Tcp(_))));
    assert!(matches!(Address::parse("[::1]:7000"), Ok(Address::Tcp(_))));
    assert!(matches!(
        Address::parse("unix:/run/cam.sock"),
        Ok(Address::Unix(_))
    ));
    for bad in ["192.0.2.7:7000", "0.0.0.0:7000", "127.0.0.1", "unix:"] {
        let e = Address::parse(bad).expect_err(bad);
        assert_eq!(e.kind(), ErrorKind::InvalidInput, "{bad}: {e}");
    }
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = l.local_addr().expect("addr").to_string();
    drop(l);
    let e = StreamCamera::connect(&addr, SimClock::new()).expect_err("nobody listens");
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    assert!(e.to_string().contains("bridge"), "{e}");
}

#[cfg(unix)]
#[test]
fn a_unix_socket_bridge_works_alike() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("cam.sock");
    let l = std::os::unix::net::UnixListener::bind(&path).expect("bind");
    let t = std::thread::spawn(move || {
        let (mut s, _) = l.accept().expect("accept");
        let mut n = 0;
        while let Ok(true) = read_request(&mut s) {
            write_frame(&mut s, 2, 2, n, &[n as u8; 4]).expect("write");
            n += 1;
        }
    });
    let mut cam =
        StreamCamera::connect(&format!("unix:{}", path.display()), SimClock::new()).expect("connects");
    let mut f = Frame::new();
    cam.grab(&mut f).expect("grab");
    assert_eq!((f.seq, f.data.clone()), (1, vec![1; 4]));
    drop(cam);
    t.join().expect("bridge");
}

#[test]
fn writing_a_frame_of_the_wrong_length_is_refused() {
    let mut out = Vec::new();
    assert!(write_frame(&mut out, 3, 3, 0, &[0; 8]).is_err());
    assert!(write_frame(&mut out, 0, 3, 0, &[]).is_err());
    assert!(out.is_empty(), "nothing half-written");
    write_fail(&mut out, &"é".repeat(3000)).expect("long text is cut");
    let mut r = &out[..];
    match read_reply(&mut r).expect("reply") {
        Reply::Fail(m) => assert!(m.len() <= MAX_FAIL as usize && m.chars().all(|c| c == 'é')),
        other => panic!("{other:?}"),
    }
}
