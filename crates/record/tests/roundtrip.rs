//! Writing then reading every kind of message, determinism, and the errors
//! of the writer.

mod common;

use common::*;
use record::json::{Event, FocusScore, Injection, JsonMessage, Position, ServoError, Wire};
use record::{replay, topics, Level, LogReader, Message, RecordError, Recorder, LIBRARY};

#[test]
fn every_message_kind_round_trips_in_call_order() {
    let log = LogReader::from_bytes("sample.mcap", sample_bytes()).expect("reads");
    let msgs: Vec<Message> = log.messages().collect::<Result<_, _>>().expect("decodes");
    assert_eq!(msgs.len() as u64, log.summary().message_count);

    // The first frame's group, in the order it was written.
    let Message::Frame(f) = &msgs[0] else {
        panic!("first is {:?}", msgs[0])
    };
    assert_eq!(
        (f.topic.as_str(), f.t_ns, f.width, f.height),
        (topics::CAMERA_IMAGE, 1_000_000, W, H)
    );
    assert_eq!(f.data, frame(0));
    let Message::Annotations(a) = &msgs[1] else {
        panic!("second is {:?}", msgs[1])
    };
    let diff = a
        .annotations
        .max_difference(&annotations(0))
        .expect("same shapes");
    assert!(diff < 1e-12, "annotations moved by {diff} px");
    let Message::Json(j) = &msgs[2] else { panic!() };
    let score: FocusScore = j.parse().expect("is a FocusScore").expect("parses");
    assert_eq!(
        score,
        FocusScore {
            z_um: 100.0,
            score: 0.0,
            metric: "brenner".into(),
            phase: "coarse".into()
        }
    );
    assert!(j.parse::<Position>().is_none(), "schema names keep types apart");
    let Message::Json(j) = &msgs[5] else { panic!() };
    let tx: Wire = j.parse().expect("wire").expect("parses");
    assert_eq!(tx.bytes().expect("hex"), vec![b'm', 0, 0, 0x80, b'\r']);
    assert!(tx.sent());
    assert_eq!(tx.note, "move 0");

    // Every frame comes back exactly, with its annotations.
    let frames: Vec<_> = msgs
        .iter()
        .filter_map(|m| if let Message::Frame(f) = m { Some(f) } else { None })
        .collect();
    assert_eq!(frames.len() as u64, FRAMES);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.data, frame(i as u64), "frame {i}");
    }
    let servo: Vec<ServoError> = msgs
        .iter()
        .filter_map(|m| {
            if let Message::Json(j) = m {
                j.parse().map(|r| r.expect("parses"))
            } else {
                None
            }
        })
        .collect();
    assert_eq!(servo.len() as u64, FRAMES);
    assert_eq!(servo[4], ServoError::new(0.0, 0.5, 4));

    // The tail: injection, event, logs of every level, schemaless JSON.
    let tail = &msgs[msgs.len() - 8..];
    let Message::Json(inj) = &tail[0] else { panic!() };
    assert_eq!(
        inj.parse::<Injection>()
            .expect("inj")
            .expect("parses")
            .pressure_kpa,
        30.0
    );
    let Message::Json(ev) = &tail[1] else { panic!() };
    assert_eq!(ev.parse::<Event>().expect("ev").expect("parses").embryo, Some(1));
    let levels: Vec<Level> = tail[2..7]
        .iter()
        .map(|m| {
            if let Message::Log(l) = m {
                l.level
            } else {
                panic!("{m:?}")
            }
        })
        .collect();
    assert_eq!(
        levels,
        [
            Level::Debug,
            Level::Info,
            Level::Warning,
            Level::Error,
            Level::Fatal
        ]
    );
    let Message::Log(l) = &tail[3] else { panic!() };
    assert_eq!(
        (l.name.as_str(), l.message.as_str(), l.topic.as_str()),
        ("test", "line 1 \u{00b5}m", topics::LOG)
    );
    let Message::Json(custom) = &tail[7] else { panic!() };
    assert_eq!(custom.schema, None);
    assert_eq!(
        custom.value,
        serde_json::json!({"a": 1, "nested": {"b": [1.5, null, "x"]}})
    );
}

#[test]
fn summary_names_schemas_and_counts_every_channel() {
    let log = LogReader::from_bytes("sample.mcap", sample_bytes()).expect("reads");
    let s = log.summary();
    assert_eq!(s.library, LIBRARY);
    assert_eq!(s.profile, "");
    for (topic, n) in expected_counts() {
        assert_eq!(s.count(topic), n, "{topic}");
    }
    let schema = |t: &str| s.channel(t).and_then(|c| c.schema.clone());
    assert_eq!(schema(topics::CAMERA_IMAGE).as_deref(), Some("foxglove.RawImage"));
    assert_eq!(
        schema(topics::VISION_ANNOTATIONS).as_deref(),
        Some("foxglove.ImageAnnotations")
    );
    assert_eq!(schema(topics::LOG).as_deref(), Some("foxglove.Log"));
    assert_eq!(
        schema(topics::FOCUS_SCORE).as_deref(),
        Some(FocusScore::SCHEMA_NAME)
    );
    assert_eq!(schema("/custom"), None);
    let cam = s.channel(topics::CAMERA_IMAGE).expect("camera channel");
    assert_eq!(
        (cam.message_encoding.as_str(), cam.schema_encoding.as_str()),
        ("protobuf", "protobuf")
    );
    let focus = s.channel(topics::FOCUS_SCORE).expect("focus channel");
    assert_eq!(
        (focus.message_encoding.as_str(), focus.schema_encoding.as_str()),
        ("json", "jsonschema")
    );
    assert_eq!((s.start_ns, s.end_ns), (1_000_000, 1_000_000_010));
    // Channel ids follow first use.
    let ids: Vec<&str> = s.channels.iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(
        &ids[..3],
        &[
            topics::CAMERA_IMAGE,
            topics::VISION_ANNOTATIONS,
            topics::FOCUS_SCORE
        ]
    );
}

#[test]
fn identical_calls_give_identical_bytes() {
    let a = sample_bytes();
    let b = sample_bytes();
    assert_eq!(a.len(), b.len());
    assert!(a == b, "two identical runs differ");
    // Nothing in the file could carry a wall-clock time or a host name.
    let stats = mcap::Summary::read(&a)
        .expect("summary")
        .expect("present")
        .stats
        .expect("stats");
    assert_eq!((stats.metadata_count, stats.attachment_count), (0, 0));
    // And to a file, through create_file, the same bytes again.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("run.mcap");
    let mut rec = record::create_file(&path).expect("create");
    write_sample(&mut rec);
    rec.finish().expect("finish");
    assert!(
        std::fs::read(&path).expect("read") == a,
        "file output differs from memory output"
    );
}

#[test]
fn a_different_call_gives_different_bytes() {
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    write_sample(&mut rec);
    rec.log(5, Level::Info, "x", "one more").expect("log");
    let c = rec.finish().expect("finish").into_inner();
    assert_ne!(c, sample_bytes());
}

#[test]
fn dropping_without_finish_still_closes_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("dropped.mcap");
    {
        let mut rec = record::create_file(&path).expect("create");
        write_sample(&mut rec);
    }
    let log = LogReader::open(&path).expect("a dropped recorder leaves a complete file");
    assert_eq!(log.summary().count(topics::CAMERA_IMAGE), FRAMES);
    assert_eq!(log.messages().filter(|m| m.is_err()).count(), 0);
}

#[test]
fn uncompressed_logs_read_the_same() {
    let opts = record::Options {
        zstd: false,
        ..Default::default()
    };
    let mut rec = Recorder::with_options(std::io::Cursor::new(Vec::new()), opts).expect("recorder");
    write_sample(&mut rec);
    let plain = rec.finish().expect("finish").into_inner();
    let a = LogReader::from_bytes("plain", plain.clone()).expect("reads");
    let b = LogReader::from_bytes("zstd", sample_bytes()).expect("reads");
    let ma: Vec<_> = a.messages().collect::<Result<_, _>>().expect("plain decodes");
    let mb: Vec<_> = b.messages().collect::<Result<_, _>>().expect("zstd decodes");
    assert_eq!(ma, mb);
    assert!(
        plain.len() > sample_bytes().len(),
        "zstd should shrink the gradient frames"
    );
}

#[test]
fn a_topic_cannot_change_kind() {
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    rec.frame("/cam", 0, 1, 1, &[5]).expect("frame");
    let err = rec
        .publish_on(
            "/cam",
            1,
            &Position {
                x_um: 0.0,
                y_um: 0.0,
                z_um: 0.0,
            },
        )
        .expect_err("must fail");
    assert!(
        matches!(&err, RecordError::TopicConflict { topic, .. } if topic == "/cam"),
        "{err}"
    );
    assert!(err.to_string().contains("foxglove.RawImage"), "{err}");
    rec.json("/j", 0, &serde_json::json!({})).expect("schemaless");
    let err = rec
        .publish_on(
            "/j",
            1,
            &Position {
                x_um: 0.0,
                y_um: 0.0,
                z_um: 0.0,
            },
        )
        .expect_err("must fail");
    assert!(matches!(err, RecordError::TopicConflict { .. }));
    // The recorder keeps working after a refused call.
    rec.frame("/cam", 2, 1, 1, &[6]).expect("frame");
    let log = LogReader::from_bytes("x", rec.finish().expect("finish").into_inner()).expect("reads");
    assert_eq!(log.summary().count("/cam"), 2);
}

#[test]
fn a_frame_must_match_its_size() {
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    let err = rec.frame("/cam", 0, 4, 4, &[0; 15]).expect_err("must fail");
    assert!(
        matches!(
            err,
            RecordError::FrameSize {
                width: 4,
                height: 4,
                expected: 16,
                got: 15,
                ..
            }
        ),
        "{err}"
    );
    assert!(matches!(
        rec.frame("/cam", 0, 0, 4, &[]),
        Err(RecordError::FrameSize { .. })
    ));
}

#[test]
fn replay_steps_group_messages_after_each_frame() {
    let log = LogReader::from_bytes("sample.mcap", sample_bytes()).expect("reads");
    let steps: Vec<_> = replay::steps(&log, topics::CAMERA_IMAGE)
        .collect::<Result<_, _>>()
        .expect("steps");
    assert_eq!(steps.len() as u64, FRAMES);
    for (i, s) in steps.iter().enumerate() {
        let f = s.frame.as_ref().expect("every step has its frame");
        assert_eq!(f.data, frame(i as u64));
        let Message::Annotations(a) = &s.messages[0] else {
            panic!("{:?}", s.messages[0])
        };
        assert!(a
            .annotations
            .max_difference(&annotations(i as u64))
            .is_some_and(|d| d < 1e-12));
    }
    // Six messages follow each frame; the last step also holds the tail.
    assert_eq!(steps[0].messages.len(), 6);
    assert_eq!(steps[4].messages.len(), 6 + 8);
}

#[test]
fn replay_keeps_messages_before_the_first_frame() {
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    rec.log(0, Level::Info, "run", "start").expect("log");
    rec.frame(topics::CAMERA_IMAGE, 1, 2, 1, &[1, 2]).expect("frame");
    rec.frame(topics::CAMERA_IMAGE, 2, 2, 1, &[3, 4]).expect("frame");
    let log = LogReader::from_bytes("x", rec.finish().expect("finish").into_inner()).expect("reads");
    let steps: Vec<_> = replay::steps(&log, topics::CAMERA_IMAGE)
        .collect::<Result<_, _>>()
        .expect("steps");
    assert_eq!(steps.len(), 3);
    assert!(steps[0].frame.is_none() && steps[0].messages.len() == 1);
    assert_eq!(steps[2].frame.as_ref().map(|f| f.data.clone()), Some(vec![3, 4]));
}

#[test]
fn identical_logs_have_no_divergence_and_a_changed_one_names_the_message() {
    let a = LogReader::from_bytes("a", sample_bytes()).expect("reads");
    let b = LogReader::from_bytes("b", sample_bytes()).expect("reads");
    assert_eq!(replay::first_divergence(&a, &b).expect("compares"), None);

    // Same calls plus one more log line at the end.
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    write_sample(&mut rec);
    rec.log(2_000_000_000, Level::Info, "x", "extra").expect("log");
    let longer = LogReader::from_bytes("c", rec.finish().expect("finish").into_inner()).expect("reads");
    let d = replay::first_divergence(&a, &longer)
        .expect("compares")
        .expect("differs");
    assert_eq!(d.index, 43);
    assert_eq!(d.expected, None);
    assert_eq!(d.found.as_deref(), Some("/log @ 2000000000 ns"));

    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).expect("recorder");
    let mut px = frame(0);
    px[W as usize * 2 + 5] ^= 1;
    rec.frame(topics::CAMERA_IMAGE, 1_000_000, W, H, &px)
        .expect("frame");
    let changed = LogReader::from_bytes("d", rec.finish().expect("finish").into_inner()).expect("reads");
    let d = replay::first_divergence(&a, &changed)
        .expect("compares")
        .expect("differs");
    assert_eq!(d.index, 0);
    assert!(d.reason.starts_with("pixel (5, 2) is"), "{d}");
    assert!(
        d.to_string()
            .starts_with("message 0: expected /camera/image @ 1000000 ns"),
        "{d}"
    );
}
