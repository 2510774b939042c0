//! The console end to end in one process, over a fake backend: requests go
//! through the real server and worker; the backend only reports.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use rig::{Frame, StopHandle};

use super::backend::{Backend, Finish, Publish};
use super::state::{EmbryoInfo, Event, Shot};

#[derive(Default)]
struct CountStop(AtomicUsize);
impl StopHandle for CountStop {
    fn stop(&self) {
        self.0.fetch_add(1, Ordering::SeqCst);
    }
}

struct Fake {
    seq: u64,
    stops: Arc<CountStop>,
}

impl Backend for Fake {
    fn um_per_px(&self) -> f64 {
        2.0
    }
    fn fps(&self) -> f64 {
        50.0
    }
    fn stop_handle(&self) -> Arc<dyn StopHandle> {
        self.stops.clone()
    }
    fn positions(&mut self) -> (Option<f64>, Option<[f64; 3]>) {
        (Some(100.0), None)
    }
    fn grab(&mut self) -> anyhow::Result<Shot> {
        let mut frame = Frame::new();
        frame.reshape(8, 4);
        self.seq += 1;
        frame.seq = self.seq;
        frame
            .data
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = (i * 7) as u8);
        Ok(Shot {
            frame,
            z_um: Some(100.0),
            manip_um: Some([1.0, 2.0, 3.0]),
        })
    }
    fn autofocus(&mut self, out: &dyn Publish, _finish: &Finish) -> anyhow::Result<String> {
        out.publish(Event::FocusStart);
        out.publish(Event::FocusSample {
            z_um: 0.0,
            score: 1.0,
        });
        out.publish(Event::FocusDone { best_z_um: Some(0.0) });
        Ok("best z 0.0 um".into())
    }
    fn image_process(&mut self, out: &dyn Publish) -> anyhow::Result<String> {
        let e = EmbryoInfo {
            center: [4.0, 2.0],
            axes: [3.0, 2.0],
            angle_deg: 0.0,
            block: 21,
            param1: 5.0,
            dead: false,
        };
        out.publish(Event::Detections {
            frame_seq: 0,
            embryos: vec![e],
            elapsed_ms: Some(1.0),
        });
        Ok("1 embryo".into())
    }
    fn microinject(&mut self, _out: &dyn Publish, _finish: &Finish) -> anyhow::Result<String> {
        anyhow::bail!("not in the fake")
    }
    fn note_saved(&mut self, _shot: &Shot, _image: &Path) -> anyhow::Result<()> {
        Ok(())
    }
    fn finish(self: Box<Self>, run_dir: &Path) -> anyhow::Result<std::path::PathBuf> {
        let p = run_dir.join("report.json");
        std::fs::write(&p, "{}")?;
        Ok(p)
    }
}

fn http(addr: SocketAddr, method: &str, path: &str, headers: &str, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).expect("connect");
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n{headers}Content-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).expect("send");
    let mut out = Vec::new();
    s.read_to_end(&mut out).expect("read");
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}

fn wait(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(20), "timed out: {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn buttons_flow_through_server_and_worker() {
    let dir = std::env::temp_dir().join(format!("console-inproc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let stops = Arc::new(CountStop::default());
    let backend = Box::new(Fake {
        seq: 0,
        stops: stops.clone(),
    });
    let cfg = super::Config {
        bind: ([127, 0, 0, 1], 0).into(),
        token: None,
        run_dir: dir.clone(),
        log_path: dir.join("console.mcap"),
        shutdown: super::Shutdown::new(),
    };
    let (tx, rx) = mpsc::channel();
    let server =
        std::thread::spawn(move || super::serve(cfg, backend, |url| tx.send(url.to_string()).expect("send")));
    let url = rx.recv_timeout(Duration::from_secs(10)).expect("started");
    let addr: SocketAddr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .parse()
        .expect("addr");
    let state = || {
        let (status, body) = http(addr, "GET", "/api/state", "", "");
        assert_eq!(status, 200);
        serde_json::from_str::<serde_json::Value>(&body).expect("json")
    };
    let (status, body) = http(
        addr,
        "POST",
        "/api/claim",
        "Content-Type: application/json\r\n",
        "{}",
    );
    assert_eq!(status, 200, "{body}");
    let lease: serde_json::Value = serde_json::from_str(&body).expect("json");
    let h = format!(
        "Content-Type: application/json\r\nX-Lease: {}\r\n",
        lease["lease"].as_str().expect("lease")
    );
    let act = |name: &str| http(addr, "POST", &format!("/api/action/{name}"), &h, "{}").0;

    assert_eq!(act("start-live"), 202);
    wait("two frames", || {
        state()["frame"]["seq"].as_u64().unwrap_or(0) >= 2
    });
    assert_eq!(act("stop-live"), 202);
    assert_eq!(act("save-image"), 202);
    wait("a saved image", || {
        state()["saved"].as_array().is_some_and(|a| !a.is_empty())
    });
    let s = state();
    let png = s["saved"][0]["image"].as_str().expect("path").to_string();
    assert!(devices::imagefile::load_gray(Path::new(&png)).is_ok(), "{png}");
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(s["saved"][0]["meta"].as_str().expect("meta")).expect("read"))
            .expect("json");
    assert_eq!(meta["z_um"], 100.0);
    assert_eq!(meta["um_per_px"], 2.0);
    assert_eq!(meta["manipulator_um"], serde_json::json!([1.0, 2.0, 3.0]));

    assert_eq!(act("autofocus"), 202);
    wait("focus done", || {
        state()["focus"]["done"] == true && state()["busy"].is_null()
    });
    assert_eq!(act("image-process"), 202);
    wait("detections", || {
        state()["embryos"].as_array().is_some_and(|a| a.len() == 1)
    });
    assert_eq!(act("microinject"), 202);
    wait("the failure shown", || {
        state()["status"]
            .as_str()
            .is_some_and(|s| s.contains("failed: not in the fake"))
    });
    assert_eq!(
        http(
            addr,
            "POST",
            "/api/action/stop",
            "Content-Type: application/json\r\n",
            "{}"
        )
        .0,
        202
    );
    assert_eq!(stops.0.load(Ordering::SeqCst), 1, "the stop handle was called");
    assert_eq!(act("exit"), 202);
    wait("exited", || state()["exited"] == true);
    server.join().expect("no panic").expect("clean exit");
    assert!(dir.join("report.json").exists());
    std::fs::remove_dir_all(&dir).ok();
}
