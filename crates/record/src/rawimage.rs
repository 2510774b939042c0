//! `foxglove.RawImage` encoded by hand for the one case we write (mono8,
//! packed rows), so that a megapixel frame is copied once, straight into the
//! recorder's reused buffer, instead of into a `Bytes` and then again into
//! the message. Reading goes through the foxglove crate's prost type, and a
//! test checks that both agree byte for byte.

use foxglove::messages::Timestamp;

/// The `frame_id` of every logged camera frame.
pub const FRAME_ID: &str = "camera";

/// Protobuf wire types used here.
const VARINT: u8 = 0;
const LEN: u8 = 2;
const FIXED32: u8 = 5;

fn key(field: u8, wire_type: u8) -> u8 {
    (field << 3) | wire_type
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn varint_len(v: u64) -> u64 {
    // Every 7 bits of payload take one byte, and zero still takes one.
    u64::from((64 - v.leading_zeros()).max(1).div_ceil(7))
}

fn fixed32(out: &mut Vec<u8>, field: u8, v: u32) {
    // proto3 leaves out fields equal to their default.
    if v != 0 {
        out.push(key(field, FIXED32));
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn bytes_field(out: &mut Vec<u8>, field: u8, b: &[u8]) {
    if !b.is_empty() {
        out.push(key(field, LEN));
        varint(out, b.len() as u64);
        out.extend_from_slice(b);
    }
}

/// Appends a `foxglove.RawImage` (fields in tag order, as prost writes them)
/// of a packed mono8 frame to `out`.
pub fn encode_mono8(out: &mut Vec<u8>, stamp: Timestamp, width: u32, height: u32, mono8: &[u8]) {
    out.reserve(mono8.len() + 64);
    // 1: timestamp, a nested message that is always present.
    let (sec, nsec) = (u64::from(stamp.sec()), u64::from(stamp.nsec()));
    let inner_len =
        if sec != 0 { 1 + varint_len(sec) } else { 0 } + if nsec != 0 { 1 + varint_len(nsec) } else { 0 };
    out.push(key(1, LEN));
    varint(out, inner_len);
    if sec != 0 {
        out.push(key(1, VARINT));
        varint(out, sec);
    }
    if nsec != 0 {
        out.push(key(2, VARINT));
        varint(out, nsec);
    }
    fixed32(out, 2, width);
    fixed32(out, 3, height);
    bytes_field(out, 4, b"mono8");
    fixed32(out, 5, width);
    bytes_field(out, 6, mono8);
    bytes_field(out, 7, FRAME_ID.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::messages::RawImage;
    use prost::Message as _;

    fn prost_bytes(stamp: Timestamp, w: u32, h: u32, data: &[u8]) -> Vec<u8> {
        RawImage {
            timestamp: Some(stamp),
            frame_id: FRAME_ID.into(),
            width: w,
            height: h,
            encoding: "mono8".into(),
            step: w,
            data: foxglove::bytes::Bytes::copy_from_slice(data),
        }
        .encode_to_vec()
    }

    #[test]
    fn hand_encoding_equals_prost_for_small_and_large_values() {
        let cases = [
            (Timestamp::new(0, 0), 1, 1, vec![7u8]),
            (Timestamp::new(0, 1), 3, 2, (0..6).collect::<Vec<u8>>()),
            (Timestamp::new(300, 999_999_999), 200, 1, vec![0u8; 200]),
            (Timestamp::new(u32::MAX, 128), 16, 16, (0..=255).collect()),
        ];
        for (stamp, w, h, data) in cases {
            let mut mine = Vec::new();
            encode_mono8(&mut mine, stamp, w, h, &data);
            assert_eq!(mine, prost_bytes(stamp, w, h, &data), "{stamp:?} {w}x{h}");
            let back = RawImage::decode(mine.as_slice()).expect("decodes");
            assert_eq!(back.data.as_ref(), data.as_slice());
            assert_eq!((back.width, back.height, back.step), (w, h, w));
        }
    }

    #[test]
    fn varint_len_matches_encoding() {
        for v in [0u64, 1, 127, 128, 16_383, 16_384, u32::MAX as u64, u64::MAX] {
            let mut out = Vec::new();
            varint(&mut out, v);
            assert_eq!(out.len() as u64, varint_len(v), "{v}");
        }
    }
}
