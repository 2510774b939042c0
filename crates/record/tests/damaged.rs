//! Truncated, damaged and foreign files: each is a clear error that says
//! where, never a panic; a truncated log can still be read up to the cut.

mod common;

use common::*;
use record::{topics, LogReader, Message, RecordError};

#[test]
fn a_truncated_file_is_a_clear_error_that_counts_what_is_readable() {
    let full = small_chunk_bytes();
    let mid_data = summary_start(&full) / 2;
    for cut in [full.len() - 1, full.len() - 30, mid_data, 40, 9] {
        let err = LogReader::from_bytes("cut.mcap", full[..cut].to_vec()).expect_err("must fail");
        let RecordError::Truncated { len, readable, .. } = &err else {
            panic!("cut at {cut}: {err}")
        };
        assert_eq!(*len, cut as u64);
        let text = err.to_string();
        assert!(text.starts_with("cut.mcap: truncated MCAP"), "{text}");
        // Cut in the summary: every message is still there; cut in the header: none.
        let all = 43;
        match cut {
            9 | 40 => assert_eq!(*readable, 0, "cut at {cut}"),
            c if c + 30 >= full.len() => assert_eq!(*readable, all, "cut at {cut}"),
            _ => assert!(*readable > 0 && *readable < all, "cut at {cut}: {readable}"),
        }
    }
}

#[test]
fn a_truncated_file_reads_up_to_the_cut_with_open_partial() {
    let full = small_chunk_bytes();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("crashed.mcap");
    // Cut in the middle of the data: some chunks whole, the last one broken.
    std::fs::write(&path, &full[..summary_start(&full) / 2]).expect("write");
    assert!(matches!(
        LogReader::open(&path),
        Err(RecordError::Truncated { .. })
    ));
    let log = LogReader::open_partial(&path).expect("partial read");
    assert!(!log.is_complete());
    let mut good = 0;
    let mut frames = 0;
    for m in log.messages() {
        match m {
            Ok(Message::Frame(f)) => {
                assert_eq!(f.data, frame(frames));
                frames += 1;
                good += 1;
            }
            Ok(_) => good += 1,
            Err(e) => {
                // The broken tail is reported with how far the reading got.
                let RecordError::Corrupt { after_messages, .. } = e else {
                    panic!("{e}")
                };
                assert_eq!(after_messages, good);
            }
        }
    }
    assert!(
        (1..FRAMES).contains(&frames),
        "{frames} frames survive a cut in the middle of the data"
    );
    assert_eq!(log.summary().message_count, good);
    assert_eq!(log.summary().count(topics::CAMERA_IMAGE), frames);
    // A complete file opens with open_partial as complete.
    let whole = dir.path().join("whole.mcap");
    std::fs::write(&whole, &full).expect("write");
    assert!(LogReader::open_partial(&whole).expect("reads").is_complete());
}

#[test]
fn a_flipped_byte_in_the_data_is_a_crc_error() {
    let mut bytes = sample_bytes();
    let at = summary_start(&bytes) / 2;
    bytes[at] ^= 0x40;
    match LogReader::from_bytes("flip.mcap", bytes) {
        Err(RecordError::Crc { section, .. }) => assert_eq!(section, "data section"),
        Err(e) => panic!("expected a CRC error, got {e}"),
        Ok(_) => panic!("a damaged file was accepted"),
    }
}

#[test]
fn a_flipped_byte_in_the_summary_is_a_crc_error() {
    let mut bytes = sample_bytes();
    let at = bytes.len() - 8 - 29 - 20; // inside the summary section, before the footer
    bytes[at] ^= 0x01;
    let err = LogReader::from_bytes("flip.mcap", bytes).expect_err("refused");
    assert!(
        matches!(
            err,
            RecordError::Crc {
                section: "summary section",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_damaged_chunk_is_refused_on_opening_when_the_data_crc_is_absent() {
    // Zero the data-section CRC (allowed by MCAP: "not computed"), then
    // damage a chunk: the chunk CRC must still catch it while reading.
    let mut bytes = sample_bytes();
    let summary_start = summary_start(&bytes);
    let crc_at = summary_start - 4;
    assert_eq!(
        bytes[summary_start - 13],
        0x0F,
        "data end record precedes the summary"
    );
    bytes[crc_at..summary_start].copy_from_slice(&[0; 4]);
    // The first chunk starts after magic (8) + header record; damage its
    // compressed records, well past the chunk header.
    let at = 300;
    bytes[at] ^= 0xFF;
    // Opening reads every chunk then, so no message of the damaged chunk is handed out.
    let err = LogReader::from_bytes("chunk.mcap", bytes).expect_err("must fail");
    assert!(
        matches!(&err, RecordError::Corrupt { reason, .. } if reason.contains("chunk CRC mismatch")),
        "{err}"
    );
    assert!(
        err.to_string().starts_with("chunk.mcap: corrupt MCAP after "),
        "{err}"
    );
}

#[test]
fn foreign_and_empty_files_are_not_mcap() {
    for (bytes, why) in [
        (Vec::new(), "empty"),
        (b"\x89PNG\r\n\x1a\n rest of a png".to_vec(), "magic"),
        (b"\x89MC".to_vec(), "only 3 bytes"),
    ] {
        let err = LogReader::from_bytes("x.bin", bytes).expect_err("must fail");
        assert!(matches!(err, RecordError::NotMcap { .. }), "{err}");
        assert!(err.to_string().contains(why), "{err}");
    }
    let err = LogReader::open("/nonexistent/dir/run.mcap").expect_err("must fail");
    assert!(matches!(err, RecordError::Io { .. }));
    assert!(
        err.to_string().starts_with("/nonexistent/dir/run.mcap: "),
        "{err}"
    );
}

#[test]
fn padded_rows_from_another_writer_are_packed_on_reading() {
    use foxglove::messages::{RawImage, Timestamp};
    use prost::Message as _;
    let (w, h, step) = (3u32, 2u32, 5u32);
    let padded = vec![1, 2, 3, 0, 0, 4, 5, 6, 0, 0];
    let img = RawImage {
        timestamp: Some(Timestamp::new(0, 7)),
        frame_id: "cam".into(),
        width: w,
        height: h,
        encoding: "mono8".into(),
        step,
        data: foxglove::bytes::Bytes::from(padded),
    };
    let mut cursor = std::io::Cursor::new(Vec::new());
    {
        let mut wr = mcap::Writer::new(&mut cursor).expect("writer");
        let schema = <RawImage as foxglove::Encode>::get_schema().expect("schema");
        let sid = wr
            .add_schema(&schema.name, &schema.encoding, &schema.data)
            .expect("schema");
        let cid = wr
            .add_channel(sid, "/other/cam", "protobuf", &Default::default())
            .expect("channel");
        let header = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: 0,
            log_time: 7,
            publish_time: 7,
        };
        wr.write_to_known_channel(&header, &img.encode_to_vec())
            .expect("write");
        wr.finish().expect("finish");
    }
    let log = LogReader::from_bytes("other.mcap", cursor.into_inner()).expect("reads");
    let msgs: Vec<_> = log.messages().collect::<Result<_, _>>().expect("decodes");
    let Message::Frame(f) = &msgs[0] else {
        panic!("{msgs:?}")
    };
    assert_eq!(f.data, vec![1, 2, 3, 4, 5, 6]);
}
