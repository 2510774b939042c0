//! MCAP files written byte by byte from the specification, with lengths
//! that lie: what a damaged disk or a hostile file hands the reader.

/// Opcodes used here.
pub const HEADER: u8 = 0x01;
/// Footer opcode.
pub const FOOTER: u8 = 0x02;
/// Schema opcode.
pub const SCHEMA: u8 = 0x03;
/// Channel opcode.
pub const CHANNEL: u8 = 0x04;
/// Message opcode.
pub const MESSAGE: u8 = 0x05;
/// Chunk opcode.
pub const CHUNK: u8 = 0x06;
/// Data-end opcode.
pub const DATA_END: u8 = 0x0F;

/// The MCAP magic.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A record: opcode, u64 length, body.
pub fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![op];
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

/// A string field: u32 length, bytes.
pub fn string(s: &str) -> Vec<u8> {
    let mut b = (s.len() as u32).to_le_bytes().to_vec();
    b.extend_from_slice(s.as_bytes());
    b
}

/// A header record.
pub fn header() -> Vec<u8> {
    let mut b = string("");
    b.extend(string("craft"));
    record(HEADER, &b)
}

/// A schemaless JSON channel `id` on `topic`.
pub fn json_channel(id: u16, topic: &str) -> Vec<u8> {
    let mut b = id.to_le_bytes().to_vec();
    b.extend_from_slice(&0u16.to_le_bytes());
    b.extend(string(topic));
    b.extend(string("json"));
    b.extend_from_slice(&0u32.to_le_bytes());
    record(CHANNEL, &b)
}

/// A message record on channel `id`.
pub fn message(id: u16, t: u64, data: &[u8]) -> Vec<u8> {
    let mut b = id.to_le_bytes().to_vec();
    b.extend_from_slice(&1u32.to_le_bytes());
    b.extend_from_slice(&t.to_le_bytes());
    b.extend_from_slice(&t.to_le_bytes());
    b.extend_from_slice(data);
    record(MESSAGE, &b)
}

/// A chunk record holding `records` as stored, claiming `size` bytes uncompressed.
pub fn chunk(records: &[u8], compression: &str, size: u64, crc: u32) -> Vec<u8> {
    let mut b = 0u64.to_le_bytes().to_vec();
    b.extend_from_slice(&0u64.to_le_bytes());
    b.extend_from_slice(&size.to_le_bytes());
    b.extend_from_slice(&crc.to_le_bytes());
    b.extend(string(compression));
    b.extend_from_slice(&(records.len() as u64).to_le_bytes());
    b.extend_from_slice(records);
    record(CHUNK, &b)
}

/// A complete file around `data` (records after the header): data end
/// without CRC, footer without summary, magic.
pub fn file(data: &[u8]) -> Vec<u8> {
    let mut f = MAGIC.to_vec();
    f.extend(header());
    f.extend_from_slice(data);
    f.extend(record(DATA_END, &0u32.to_le_bytes()));
    let mut footer = 0u64.to_le_bytes().to_vec();
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u32.to_le_bytes());
    f.extend(record(FOOTER, &footer));
    f.extend_from_slice(MAGIC);
    f
}

/// Hostile files, each with the words its error must contain.
pub fn hostile() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let mut schema_4gib = 1u16.to_le_bytes().to_vec();
    schema_4gib.extend_from_slice(&u32::MAX.to_le_bytes());
    schema_4gib.extend_from_slice(b"tiny");
    let mut huge_record = vec![MESSAGE];
    huge_record.extend_from_slice(&(1u64 << 40).to_le_bytes());
    huge_record.extend_from_slice(&[0; 30]);
    let inner = [json_channel(1, "/x"), message(1, 5, b"{}")].concat();
    let crc = crc32fast::hash(&inner);
    let bomb = zstd::bulk::compress(&vec![0u8; 1 << 20], 1).expect("zstd compresses");
    vec![
        (
            "schema-name-claims-4gib.mcap",
            file(&record(SCHEMA, &schema_4gib)),
            "name claims 4294967295 bytes",
        ),
        (
            "record-claims-1tib.mcap",
            file(&huge_record),
            "claims 1099511627776 bytes",
        ),
        (
            "chunk-claims-1tib-uncompressed.mcap",
            file(&chunk(&inner, "", 1 << 40, crc)),
            "more than the reader's limit",
        ),
        (
            "chunk-records-claim-past-the-chunk.mcap",
            file(&chunk(&inner[..inner.len() - 3], "", (inner.len() - 3) as u64, 0)),
            "remain in the chunk",
        ),
        (
            "zstd-chunk-larger-than-its-header.mcap",
            file(&chunk(&bomb, "zstd", 4096, 0)),
            "decompresses to more than the 4096 bytes",
        ),
        (
            "message-on-undefined-channel.mcap",
            file(&message(7, 1, b"{}")),
            "channel 7, which is not defined",
        ),
        (
            "chunk-with-unknown-compression.mcap",
            file(&chunk(&inner, "brotli", inner.len() as u64, crc)),
            "not supported",
        ),
    ]
}
