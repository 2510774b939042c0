//! A log with one of every kind of message, shared by the integration tests.
#![allow(dead_code)] // each test binary uses a different part

use record::json::{Event, FocusScore, Injection, Position, ServoError};
use record::{topics, Annotations, Level, Recorder, Rgba};

/// Frame size of the test log: small, odd, not square.
pub const W: u32 = 37;
/// Frame height.
pub const H: u32 = 23;
/// Frames written by [`write_sample`].
pub const FRAMES: u64 = 5;

/// A deterministic frame that differs per index (a gradient plus a moving bright square).
pub fn frame(i: u64) -> Vec<u8> {
    let mut px = vec![0u8; (W * H) as usize];
    for y in 0..H {
        for x in 0..W {
            let mut v = (x * 5 + y * 3 + i as u32 * 11) as u8;
            if (x as u64).abs_diff(3 + 4 * i) < 3 && y.abs_diff(10) < 3 {
                v = 250;
            }
            px[(y * W + x) as usize] = v;
        }
    }
    px
}

/// The annotations of frame `i`.
pub fn annotations(i: u64) -> Annotations {
    let mut a = Annotations::new();
    let c = (18.0 + i as f64 * 0.25, 11.5);
    a.ellipse(c, (20.0, 12.0), 30.0, Rgba::GREEN)
        .point(c, 4.0, Rgba::RED)
        .rect(2.0, 3.0, 8.0, 6.0, Rgba::CYAN)
        .cross((5.5, 6.25), 3.0, Rgba::YELLOW)
        .circle((30.0, 20.0), 6.0, Rgba::BLUE)
        .text((1.0, 1.0), format!("frame {i}"), Rgba::WHITE);
    a
}

/// Writes the sample run into `rec`: per frame, the frame, its annotations,
/// a focus score, a position, a servo error, an MP-285 command and reply;
/// then an injection, an event, log lines of every level and a schemaless JSON.
pub fn write_sample<W: std::io::Write + std::io::Seek>(rec: &mut Recorder<W>) {
    for i in 0..FRAMES {
        let t = 1_000_000 + i * 33_000_000;
        rec.frame(topics::CAMERA_IMAGE, t, W, H, &frame(i))
            .expect("frame");
        rec.annotations(topics::VISION_ANNOTATIONS, t, &annotations(i))
            .expect("annotations");
        let score = FocusScore {
            z_um: 100.0 + i as f64 * 50.0,
            score: 1.5 * i as f64,
            metric: "brenner".into(),
            phase: "coarse".into(),
        };
        rec.publish(t + 1, &score).expect("focus");
        rec.publish(
            t + 2,
            &Position {
                x_um: i as f64,
                y_um: -2.5,
                z_um: 1e4,
            },
        )
        .expect("position");
        rec.publish(t + 3, &ServoError::new(4.0 - i as f64, 0.5, i as u32))
            .expect("servo");
        rec.wire(
            t + 4,
            "mp285",
            true,
            &[b'm', i as u8, 0, 0x80, b'\r'],
            &format!("move {i}"),
        )
        .expect("tx");
        rec.wire(t + 5, "mp285", false, b"\r", "ok").expect("rx");
    }
    let t = 1_000_000_000;
    rec.publish(
        t,
        &Injection {
            embryo: 1,
            pressure_kpa: 30.0,
            duration_ms: 40.0,
            ok: true,
            tip_seen: true,
            tip_px: Some([420.0, 510.0]),
            target: "yolk".into(),
        },
    )
    .expect("inj");
    rec.publish(
        t,
        &Event {
            kind: "injected".into(),
            embryo: Some(1),
            state: "inject".into(),
            detail: serde_json::json!({"volume_nl": 2.5}),
        },
    )
    .expect("event");
    for (k, level) in [
        Level::Debug,
        Level::Info,
        Level::Warning,
        Level::Error,
        Level::Fatal,
    ]
    .into_iter()
    .enumerate()
    {
        rec.log(t + k as u64, level, "test", &format!("line {k} \u{00b5}m"))
            .expect("log");
    }
    rec.json(
        "/custom",
        t + 10,
        &serde_json::json!({"a": 1, "nested": {"b": [1.5, null, "x"]}}),
    )
    .expect("json");
}

/// The sample log as bytes.
pub fn sample_bytes() -> Vec<u8> {
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    write_sample(&mut rec);
    rec.finish().expect("finish").into_inner()
}

/// The sample log written in small chunks (about one frame each), so a
/// cut in the data section leaves whole chunks before it.
pub fn small_chunk_bytes() -> Vec<u8> {
    let opts = record::Options {
        chunk_size: 1500,
        ..Default::default()
    };
    let mut rec = Recorder::with_options(std::io::Cursor::new(Vec::new()), opts).expect("recorder");
    write_sample(&mut rec);
    rec.finish().expect("finish").into_inner()
}

/// Where the summary section starts, from the footer.
pub fn summary_start(mcap: &[u8]) -> usize {
    let footer = mcap.len() - 8 - 29;
    u64::from_le_bytes(mcap[footer + 9..footer + 17].try_into().expect("8 bytes")) as usize
}

/// The expected per-topic counts of the sample log.
pub fn expected_counts() -> Vec<(&'static str, u64)> {
    vec![
        (topics::CAMERA_IMAGE, FRAMES),
        (topics::VISION_ANNOTATIONS, FRAMES),
        (topics::FOCUS_SCORE, FRAMES),
        (topics::MANIPULATOR_POSITION, FRAMES),
        (topics::SERVO_ERROR, FRAMES),
        (topics::MP285_WIRE, 2 * FRAMES),
        (topics::INJECTOR, 1),
        (topics::EVENTS, 1),
        (topics::LOG, 5),
        ("/custom", 1),
    ]
}
