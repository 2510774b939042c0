use super::*;
use proptest::prelude::*;

#[test]
fn every_command_encodes_to_its_literal_bytes() {
    let cases: [(Command, &[u8]); 10] = [
        (Command::GetPosition, b"c\r"),
        (
            Command::Move([1, -1, 0x0102_0304]),
            &[b'm', 1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 4, 3, 2, 1, 0x0D],
        ),
        (Command::SetVelocity(0x8000 | 500), &[b'V', 0xF4, 0x81, 0x0D]),
        (Command::Status, b"s\r"),
        (Command::SetOrigin, b"o\r"),
        (Command::Refresh, b"n\r"),
        (Command::Absolute, b"a\r"),
        (Command::Relative, b"b\r"),
        (Command::Reset, b"r\r"),
        (Command::Interrupt, &[0x03]),
    ];
    for (cmd, bytes) in cases {
        assert_eq!(cmd.encode(), bytes, "{cmd}");
        assert_eq!(cmd.encode()[0], cmd.letter());
    }
    // 2500 um on x at 25 usteps/um = 62500 = 0x0000F424.
    assert_eq!(
        Command::Move([62_500, 0, -62_500]).encode(),
        [b'm', 0x24, 0xF4, 0, 0, 0, 0, 0, 0, 0xDC, 0x0B, 0xFF, 0xFF, 0x0D]
    );
}

#[test]
fn commands_expect_the_right_reply_shapes() {
    assert_eq!(Command::GetPosition.expects(), Some(Expect::Position));
    assert_eq!(Command::Status.expects(), Some(Expect::Status));
    assert_eq!(Command::Move([0; 3]).expects(), Some(Expect::Done));
    assert_eq!(Command::Reset.expects(), None);
    assert!(Command::GetPosition.is_read_only());
    assert!(!Command::Move([0; 3]).is_read_only());
    assert!(!Command::SetVelocity(1).is_read_only());
}

fn decode_all(exp: Expect, bytes: &[u8]) -> Vec<Result<Reply, DecodeError>> {
    let mut d = Decoder::new();
    d.expect(exp);
    d.handle_bytes(0, bytes);
    d.handle_timeout(u64::MAX);
    std::iter::from_fn(|| d.poll_reply()).collect()
}

fn status_reply() -> Vec<u8> {
    let mut v = Status::typical().to_bytes().to_vec();
    v.push(CR);
    v
}

#[test]
fn literal_replies_decode() {
    let pos = [0x10, 0x27, 0, 0, 0xF0, 0xD8, 0xFF, 0xFF, 0, 0, 0, 0, 0x0D];
    assert_eq!(
        decode_all(Expect::Position, &pos),
        vec![Ok(Reply::Position([10_000, -10_000, 0]))]
    );
    assert_eq!(decode_all(Expect::Done, b"\r"), vec![Ok(Reply::Done)]);
    assert_eq!(
        decode_all(Expect::Done, b"8\r"),
        vec![Ok(Reply::Error(ErrorCodes(b'8')))]
    );
    assert_eq!(
        decode_all(Expect::Position, b"4\r"),
        vec![Ok(Reply::Error(ErrorCodes(b'4')))]
    );
    let st = decode_all(Expect::Status, &status_reply());
    let Some(Ok(Reply::Status(s))) = st.first() else {
        panic!("no status: {st:?}")
    };
    assert_eq!((s.step_div, s.step_mul, s.xspeed, s.version), (25, 4, 200, 340));
    assert_eq!(s.version_string(), "3.40");
}

#[test]
fn status_block_fields_sit_at_their_offsets() {
    let mut b = [0u8; 32];
    for (i, v) in b.iter_mut().enumerate() {
        *v = i as u8;
    }
    let s = Status::parse(&b).unwrap_or_else(|| panic!("32 bytes parse"));
    assert_eq!((s.flags, s.udirx, s.udiry, s.udirz), (0, 1, 2, 3));
    assert_eq!(s.roe_vari, 0x0504);
    assert_eq!(s.uoffset, 0x0706);
    assert_eq!(s.urange, 0x0908);
    assert_eq!(s.pulse, 0x0B0A);
    assert_eq!(s.uspeed, 0x0D0C);
    assert_eq!((s.indevice, s.flags_2), (14, 15));
    assert_eq!(s.jumpspd, 0x1110);
    assert_eq!(s.highspd, 0x1312);
    assert_eq!(s.dead, 0x1514);
    assert_eq!(s.watch_dog, 0x1716);
    assert_eq!(s.step_div, 0x1918);
    assert_eq!(s.step_mul, 0x1B1A);
    assert_eq!(s.xspeed, 0x1D1C);
    assert_eq!(s.version, 0x1F1E);
    assert_eq!(s.to_bytes(), b);
    assert!(Status::parse(&b[..31]).is_none());
}

#[test]
fn ored_error_codes_decode_to_each_bit() {
    let c = ErrorCodes(b'0' | 1 | 4); // '5': framing + bad command
    assert!(c.framing() && c.bad_command());
    assert!(!c.buffer_overrun() && !c.interrupted() && !c.serial_overrun());
    assert!(ErrorCodes(b'0').serial_overrun());
    assert!(ErrorCodes(b'8').is_interrupt_only());
    assert_eq!(
        ErrorCodes(b'<').to_string(),
        "'<' (bad command + move interrupted)"
    );
}

#[test]
fn every_split_of_every_reply_decodes_the_same() {
    let mut pos = Vec::new();
    encode_position_reply([123_456, -7, i32::MIN], &mut pos);
    let cases: Vec<(Expect, Vec<u8>, Reply)> = vec![
        (Expect::Position, pos, Reply::Position([123_456, -7, i32::MIN])),
        (Expect::Status, status_reply(), Reply::Status(Status::typical())),
        (Expect::Done, b"\r".to_vec(), Reply::Done),
        (Expect::Done, b"4\r".to_vec(), Reply::Error(ErrorCodes(b'4'))),
        (Expect::Position, b"8\r".to_vec(), Reply::Error(ErrorCodes(b'8'))),
        (Expect::Status, b"2\r".to_vec(), Reply::Error(ErrorCodes(b'2'))),
    ];
    for (exp, bytes, want) in cases {
        // Every way of cutting the reply into pieces: bit i set = cut after byte i.
        let n = bytes.len();
        let masks: Vec<u64> = if n <= 14 {
            (0..1u64 << (n - 1)).collect()
        } else {
            Vec::new()
        };
        let mut splits: Vec<Vec<&[u8]>> = masks
            .iter()
            .map(|m| {
                let mut parts = Vec::new();
                let mut start = 0;
                for i in 0..n - 1 {
                    if m & (1 << i) != 0 {
                        parts.push(&bytes[start..=i]);
                        start = i + 1;
                    }
                }
                parts.push(&bytes[start..]);
                parts
            })
            .collect();
        // Longer replies: every single cut and every pair of cuts.
        if n > 14 {
            for a in 1..n {
                splits.push(vec![&bytes[..a], &bytes[a..]]);
                for b in a + 1..n {
                    splits.push(vec![&bytes[..a], &bytes[a..b], &bytes[b..]]);
                }
            }
        }
        for parts in splits {
            let mut d = Decoder::new();
            d.expect(exp);
            for (k, p) in parts.iter().enumerate() {
                d.handle_bytes(k as u64, p);
            }
            d.handle_timeout(u64::MAX);
            let got: Vec<_> = std::iter::from_fn(|| d.poll_reply()).collect();
            assert_eq!(got, vec![Ok(want.clone())], "{exp:?} split {parts:?}");
        }
    }
}

#[test]
fn a_position_that_starts_like_an_error_is_still_a_position() {
    // x = 0x00000D34: first bytes '4' CR, as an error reply would be.
    let mut pos = Vec::new();
    encode_position_reply([0x0D34, 5, 6], &mut pos);
    let mut d = Decoder::new();
    d.expect(Expect::Position);
    d.handle_bytes(0, &pos[..2]);
    assert_eq!(d.poll_reply(), None, "undecided while the line may continue");
    assert_eq!(d.poll_timeout(), Some(ERROR_GAP_NS));
    d.handle_bytes(1_000_000, &pos[2..]);
    assert_eq!(d.poll_reply(), Some(Ok(Reply::Position([0x0D34, 5, 6]))));
    // The same two bytes followed by silence are an error reply.
    let mut d = Decoder::new();
    d.expect(Expect::Position);
    d.handle_bytes(0, &pos[..2]);
    d.handle_timeout(ERROR_GAP_NS - 1);
    assert_eq!(d.poll_reply(), None);
    d.handle_timeout(ERROR_GAP_NS);
    assert_eq!(d.poll_reply(), Some(Ok(Reply::Error(ErrorCodes(b'4')))));
}

#[test]
fn bad_bytes_are_protocol_errors() {
    let r = decode_all(Expect::Done, &[0xFF]);
    assert!(matches!(&r[..], [Err(e)] if e.bytes == [0xFF]), "{r:?}");
    let r = decode_all(Expect::Done, b"4x");
    assert!(matches!(&r[..], [Err(_)]), "{r:?}");
    let mut bad = vec![0u8; 13];
    bad[12] = 0x55;
    let r = decode_all(Expect::Position, &bad);
    assert!(matches!(&r[..], [Err(e)] if e.reason.contains("CR")), "{r:?}");
    // Unsolicited bytes: nothing expected.
    let mut d = Decoder::new();
    d.handle_bytes(0, b"\r");
    assert!(matches!(d.poll_reply(), Some(Err(e)) if e.expected.is_none()));
    // Bytes after a complete reply are unsolicited too, not the start of another.
    let r = decode_all(Expect::Done, b"\r\r");
    assert_eq!(r.len(), 2);
    assert_eq!(r[0], Ok(Reply::Done));
    assert!(r[1].is_err());
}

fn position_reply_positions(stream: &[u8]) -> Vec<[i32; 3]> {
    // Every 13-byte window ending in CR is a position that was "sent".
    stream
        .windows(13)
        .filter(|w| w[12] == CR)
        .map(|w| {
            let mut p = [0i32; 3];
            for (i, v) in p.iter_mut().enumerate() {
                *v = i32::from_le_bytes([w[4 * i], w[4 * i + 1], w[4 * i + 2], w[4 * i + 3]]);
            }
            p
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_streams_never_panic_nor_invent_positions(
        stream in proptest::collection::vec(any::<u8>(), 0..200),
        cuts in proptest::collection::vec(1usize..20, 0..20),
        exps in proptest::collection::vec(0u8..3, 1..10),
    ) {
        let sent = position_reply_positions(&stream);
        let mut d = Decoder::new();
        let mut at = 0;
        let mut t = 0u64;
        let mut k = 0;
        let mut cuts = cuts.into_iter();
        while at < stream.len() {
            if d.expected().is_none() {
                d.expect(match exps[k % exps.len()] { 0 => Expect::Position, 1 => Expect::Status, _ => Expect::Done });
                k += 1;
            }
            let n = cuts.next().unwrap_or(7).min(stream.len() - at);
            d.handle_bytes(t, &stream[at..at + n]);
            at += n;
            t += 30_000_000;
            d.handle_timeout(t);
            while let Some(r) = d.poll_reply() {
                match r {
                    Ok(Reply::Position(p)) => prop_assert!(sent.contains(&p), "invented {p:?}"),
                    Ok(Reply::Error(c)) => prop_assert!(ErrorCodes::is_code_byte(c.raw())),
                    Ok(_) => {}
                    Err(e) => prop_assert!(!e.bytes.is_empty()),
                }
            }
        }
    }

    #[test]
    fn position_and_move_round_trip(x in any::<i32>(), y in any::<i32>(), z in any::<i32>()) {
        let mut bytes = Vec::new();
        encode_position_reply([x, y, z], &mut bytes);
        prop_assert_eq!(decode_all(Expect::Position, &bytes), vec![Ok(Reply::Position([x, y, z]))]);
        let m = Command::Move([x, y, z]).encode();
        prop_assert_eq!(&m[1..13], &bytes[..12]);
    }

    #[test]
    fn status_round_trips(b in proptest::collection::vec(any::<u8>(), 32)) {
        let s = Status::parse(&b).unwrap_or_else(Status::typical);
        prop_assert_eq!(s.to_bytes().to_vec(), b);
    }

    #[test]
    fn a_valid_reply_after_junk_and_a_reset_decodes(junk in proptest::collection::vec(any::<u8>(), 0..40), x in any::<i32>()) {
        let mut d = Decoder::new();
        d.expect(Expect::Done);
        d.handle_bytes(0, &junk);
        d.reset();
        d.expect(Expect::Position);
        let mut bytes = Vec::new();
        encode_position_reply([x, 1, 2], &mut bytes);
        d.handle_bytes(1, &bytes);
        prop_assert_eq!(d.poll_reply(), Some(Ok(Reply::Position([x, 1, 2]))));
    }
}
