#!/usr/bin/env python3
"""Independent check of a microinject MCAP log.

Reads the log twice, by two routes that share no code with the Rust writer:
  1. the `mcap` Python package (make_reader with CRC validation), for the
     channels, schema names and every message;
  2. a small record walker written here from the MCAP specification, which
     recomputes the data-section, summary-section and every chunk CRC, and
     decodes each foxglove.RawImage's protobuf fields by hand to check that
     a mono8 frame holds width*height bytes.

Then compares per-topic message counts and schema names with what the caller
expects, validates every JSON message against its channel's JSON Schema (with
a small validator written here), and prints a summary. With --run-log it also
checks what every `microinject run` log must hold: a microinject.RunConfig as
the first message, logged at the run's epoch, and every /vision/detections
frame_seq equal to the sequence of the /camera/image message it follows.

With --stream the file may be cut short (a crash): it is read front to back
by the package's StreamReader with CRC validation, as far as it goes, and
one JSON object says how many messages were read, the last log time, the
number of chunks, whether the footer was reached, and what stopped the reader.

Usage:
  check_mcap.py FILE [--expect JSON_OR_PATH] [--count TOPIC=N ...] [--schema TOPIC=NAME ...] [--run-log] [--json]
  check_mcap.py FILE --stream

The expectation JSON is {"counts": {topic: n}, "schemas": {topic: name}}; a
topic may appear in both. Exit status 0 when every check passes, 1 with one
line per failure on stderr otherwise, 2 for bad arguments or an unreadable file.
"""

import argparse
import json
import struct
import sys
import zlib

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_STATISTICS, OP_DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0B, 0x0F


def u16(b, o):
    return struct.unpack_from("<H", b, o)[0]


def u32(b, o):
    return struct.unpack_from("<I", b, o)[0]


def u64(b, o):
    return struct.unpack_from("<Q", b, o)[0]


def records(buf, start, end):
    """Yields (offset, opcode, body) for the records in buf[start:end]."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            raise ValueError(f"record header cut at byte {pos}")
        op, length = buf[pos], u64(buf, pos + 1)
        body_end = pos + 9 + length
        if body_end > end:
            raise ValueError(f"record 0x{op:02x} at byte {pos} runs past the end ({body_end} > {end})")
        yield pos, op, buf[pos + 9 : body_end]
        pos = body_end


def decompress(compression, data, size):
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unknown chunk compression {compression!r}")


def varint(b, o):
    shift = value = 0
    while True:
        byte = b[o]
        o += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, o
        shift += 7


def proto_fields(b):
    """The protobuf fields of b as {field_number: [value, ...]} (bytes for LEN, int otherwise)."""
    fields, o = {}, 0
    while o < len(b):
        key, o = varint(b, o)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, o = varint(b, o)
        elif wire == 1:
            value, o = u64(b, o), o + 8
        elif wire == 2:
            n, o = varint(b, o)
            value, o = bytes(b[o : o + n]), o + n
        elif wire == 5:
            value, o = u32(b, o), o + 4
        else:
            raise ValueError(f"protobuf wire type {wire} at byte {o}")
        fields.setdefault(field, []).append(value)
    if o != len(b):
        raise ValueError("protobuf message overruns its bytes")
    return fields


def check_raw_image(data):
    """Returns None if a foxglove.RawImage is a consistent mono8 frame, else why not."""
    f = proto_fields(data)
    width, height = f.get(2, [0])[-1], f.get(3, [0])[-1]
    encoding = f.get(4, [b""])[-1].decode()
    step, pixels = f.get(5, [0])[-1], f.get(6, [b""])[-1]
    if encoding != "mono8":
        return f"encoding {encoding!r}, expected mono8"
    if width == 0 or height == 0 or step < width:
        return f"size {width}x{height} step {step}"
    if len(pixels) != step * height:
        return f"{width}x{height} step {step} but {len(pixels)} bytes of pixels"
    return None


def walk(buf, failures):
    """Walks every record, checking CRCs; returns (per-channel counts, chunk count, stats counts or None)."""
    if not buf.startswith(MAGIC) or not buf.endswith(MAGIC):
        failures.append("file does not start and end with the MCAP magic (truncated?)")
        return {}, 0, None
    footer_at = len(buf) - 8 - 29
    if buf[footer_at] != OP_FOOTER:
        failures.append("no footer record before the end magic")
        return {}, 0, None
    summary_start, summary_crc = u64(buf, footer_at + 9), u32(buf, footer_at + 9 + 16)
    data_end_limit = summary_start if summary_start else footer_at
    counts, chunks, stats, image_channels = {}, 0, None, set()
    schemas, channel_schema = {}, {}

    def inner(op, body, where):
        if op == OP_SCHEMA:
            sid = u16(body, 0)
            n = u32(body, 2)
            schemas[sid] = body[6 : 6 + n].decode()
        elif op == OP_CHANNEL:
            cid, sid = u16(body, 0), u16(body, 2)
            channel_schema[cid] = sid
            if schemas.get(sid) == "foxglove.RawImage":
                image_channels.add(cid)
        elif op == OP_MESSAGE:
            cid = u16(body, 0)
            counts[cid] = counts.get(cid, 0) + 1
            if cid in image_channels:
                why = check_raw_image(body[2 + 4 + 8 + 8 :])
                if why:
                    failures.append(f"{where}: RawImage on channel {cid}: {why}")

    for pos, op, body in records(buf, 8, data_end_limit):
        if op == OP_CHUNK:
            chunks += 1
            size, crc = u64(body, 16), u32(body, 24)
            n = u32(body, 28)
            compression = body[32 : 32 + n].decode()
            rec_len = u64(body, 32 + n)
            data = body[40 + n : 40 + n + rec_len]
            plain = decompress(compression, data, size)
            if len(plain) != size:
                failures.append(f"chunk at byte {pos}: {len(plain)} bytes uncompressed, header says {size}")
            if crc == 0:
                failures.append(f"chunk at byte {pos}: no CRC written")
            elif zlib.crc32(plain) != crc:
                failures.append(f"chunk at byte {pos}: CRC {zlib.crc32(plain):08x} != stored {crc:08x}")
            for ipos, iop, ibody in records(plain, 0, len(plain)):
                inner(iop, ibody, f"chunk at byte {pos}, record {ipos}")
        elif op == OP_DATA_END:
            stored = u32(body, 0)
            computed = zlib.crc32(buf[:pos])
            if stored == 0:
                failures.append("data section: no CRC written")
            elif stored != computed:
                failures.append(f"data section CRC {computed:08x} != stored {stored:08x}")
        else:
            inner(op, body, f"record at byte {pos}")
    if summary_start:
        computed = zlib.crc32(buf[summary_start : footer_at + 9 + 16])
        if summary_crc == 0:
            failures.append("summary section: no CRC written")
        elif summary_crc != computed:
            failures.append(f"summary section CRC {computed:08x} != stored {summary_crc:08x}")
        for pos, op, body in records(buf, summary_start, footer_at):
            if op == OP_STATISTICS:
                # message_count u64, schema_count u16, channel/attachment/metadata/chunk counts u32,
                # start and end times u64, then the channel count map's byte length.
                at = 8 + 2 + 4 + 4 + 4 + 4 + 8 + 8
                n, base = u32(body, at), at + 4
                stats = {u16(body, base + i): u64(body, base + i + 2) for i in range(0, n, 10)}
    return counts, chunks, stats


def schema_errors(value, schema, where):
    """The ways value breaks schema (the JSON Schema subset our schemas use)."""
    errors = []
    types = schema.get("type")
    if types is not None:
        names = types if isinstance(types, list) else [types]
        ok = {
            "object": lambda v: isinstance(v, dict),
            "array": lambda v: isinstance(v, list),
            "string": lambda v: isinstance(v, str),
            "boolean": lambda v: isinstance(v, bool),
            "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
            "null": lambda v: v is None,
        }
        if not any(ok[n](value) for n in names):
            return [f"{where}: {value!r} is not of type {types}"]
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{where}: {value!r} is not one of {schema['enum']}")
    if isinstance(value, dict):
        for name in schema.get("required", []):
            if name not in value:
                errors.append(f"{where}: required field {name!r} is missing")
        for name, sub in schema.get("properties", {}).items():
            if name in value:
                errors.extend(schema_errors(value[name], sub, f"{where}.{name}"))
    if isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            errors.append(f"{where}: {len(value)} items, at least {schema['minItems']} expected")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            errors.append(f"{where}: {len(value)} items, at most {schema['maxItems']} expected")
        if "items" in schema:
            for i, item in enumerate(value):
                errors.extend(schema_errors(item, schema["items"], f"{where}[{i}]"))
    return errors


def stream(path):
    """Reads a possibly cut file with the package's StreamReader, as far as it goes."""
    from mcap.records import Chunk, Footer, Message
    from mcap.stream_reader import StreamReader

    result = {"messages": 0, "last_log_time": None, "chunks": 0, "complete": False, "stopped": None}
    try:
        with open(path, "rb") as f:
            # emit_chunks=False: the reader opens each chunk itself, validating its CRC.
            reader = StreamReader(f, validate_crcs=True)
            for record in reader.records:
                if isinstance(record, Message):
                    result["messages"] += 1
                    result["last_log_time"] = record.log_time
                elif isinstance(record, Footer):
                    result["complete"] = True
    except Exception as e:  # the reader's errors name no common base class
        result["stopped"] = f"{type(e).__name__}: {e}"
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    result["chunks"] += 1
    except Exception:
        pass
    return result


def run_log_checks(reader, failures):
    """The checks every `microinject run` log must pass (see --run-log)."""
    first = True
    image_seq = None
    for schema, channel, message in reader.iter_messages():
        if first:
            first = False
            if channel.topic != "/run/config" or schema is None or schema.name != "microinject.RunConfig":
                failures.append(f"first message is on {channel.topic}, not /run/config (microinject.RunConfig)")
            else:
                cfg = json.loads(message.data)
                if message.log_time != cfg.get("epoch_ns"):
                    failures.append(f"/run/config logged at {message.log_time}, its epoch_ns is {cfg.get('epoch_ns')}")
                if not isinstance(cfg.get("job"), dict) or not cfg["job"]:
                    failures.append("/run/config holds no job settings")
        if channel.topic == "/camera/image":
            image_seq = message.sequence
        elif channel.topic == "/vision/detections":
            seq = json.loads(message.data).get("frame_seq")
            if seq != image_seq:
                failures.append(
                    f"/vision/detections at {message.log_time}: frame_seq {seq}, the image before it is {image_seq}"
                )
    if first:
        failures.append("the log holds no message")


def parse_expectations(args):
    counts, schemas = {}, {}
    if args.expect:
        text = args.expect
        if not text.lstrip().startswith("{"):
            with open(text, encoding="utf-8") as f:
                text = f.read()
        e = json.loads(text)
        counts.update({k: int(v) for k, v in e.get("counts", {}).items()})
        schemas.update(e.get("schemas", {}))
    for item in args.count:
        topic, _, n = item.rpartition("=")
        counts[topic] = int(n)
    for item in args.schema:
        topic, _, name = item.rpartition("=")
        schemas[topic] = name
    return counts, schemas


def main():
    p = argparse.ArgumentParser(description="Independent check of a microinject MCAP log.")
    p.add_argument("file")
    p.add_argument("--expect", help="expectations as JSON text or a path to a JSON file")
    p.add_argument("--count", action="append", default=[], metavar="TOPIC=N")
    p.add_argument("--schema", action="append", default=[], metavar="TOPIC=NAME")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--run-log", action="store_true", help="also check what every run log must hold")
    p.add_argument("--stream", action="store_true", help="read a possibly cut file as far as it goes")
    args = p.parse_args()
    if args.stream:
        try:
            with open(args.file, "rb") as f:
                head = f.read(8)
        except OSError as e:
            print(f"check_mcap: {args.file}: {e}", file=sys.stderr)
            return 2
        if head != MAGIC:
            print(f"check_mcap: {args.file}: not an MCAP file (no MCAP magic at the start)", file=sys.stderr)
            return 1
        print(json.dumps(stream(args.file), sort_keys=True))
        return 0
    try:
        want_counts, want_schemas = parse_expectations(args)
    except (ValueError, OSError, json.JSONDecodeError) as e:
        print(f"check_mcap: bad expectations: {e}", file=sys.stderr)
        return 2
    try:
        with open(args.file, "rb") as f:
            buf = f.read()
    except OSError as e:
        print(f"check_mcap: {args.file}: {e}", file=sys.stderr)
        return 2

    if not buf.startswith(MAGIC):
        print(f"check_mcap: {args.file}: not an MCAP file ({len(buf)} bytes, no MCAP magic at the start)", file=sys.stderr)
        return 1
    if not buf.endswith(MAGIC):
        print(f"check_mcap: {args.file}: truncated MCAP ({len(buf)} bytes, no magic at the end)", file=sys.stderr)
        return 1

    from mcap.reader import make_reader

    failures = []
    topics = {}  # topic -> {"schema": name or None, "count": n}
    import io

    try:
        reader = make_reader(io.BytesIO(buf), validate_crcs=True)
        header = reader.get_header()
        for schema in reader.get_summary().schemas.values():
            if schema.encoding == "jsonschema" and json.loads(schema.data).get("type") != "object":
                failures.append(f"schema {schema.name}: JSON Schema is not of type object")
        invalid = 0
        for schema, channel, message in reader.iter_messages():
            t = topics.setdefault(channel.topic, {"schema": schema.name if schema else None, "count": 0})
            t["count"] += 1
            if channel.message_encoding == "json":
                value = json.loads(message.data)
                if not isinstance(value, dict):
                    failures.append(f"{channel.topic}: JSON message at {message.log_time} is not an object")
                elif schema is not None and schema.encoding == "jsonschema" and invalid < 10:
                    errors = schema_errors(value, json.loads(schema.data), channel.topic)
                    invalid += len(errors)
                    failures.extend(f"message at {message.log_time}: {e}" for e in errors)
        if args.run_log:
            run_log_checks(make_reader(io.BytesIO(buf), validate_crcs=True), failures)
    except Exception as e:  # the reader's own errors name no common base class
        print(f"check_mcap: {args.file}: the mcap reader failed: {type(e).__name__}: {e}", file=sys.stderr)
        return 1

    try:
        raw_counts, chunks, stats = walk(buf, failures)
    except (ValueError, struct.error, IndexError) as e:
        failures.append(f"record walk: {e}")
        raw_counts, chunks, stats = {}, 0, None

    summary = reader.get_summary()
    by_topic = {c.topic: cid for cid, c in summary.channels.items()}
    for topic, cid in by_topic.items():
        n = topics.get(topic, {}).get("count", 0)
        if raw_counts.get(cid, 0) != n:
            failures.append(f"{topic}: record walk counts {raw_counts.get(cid, 0)}, mcap reader {n}")
        if stats is not None and stats.get(cid, 0) != n:
            failures.append(f"{topic}: statistics say {stats.get(cid, 0)}, messages found {n}")
    for topic, n in want_counts.items():
        got = topics.get(topic, {}).get("count", 0)
        if got != n:
            failures.append(f"{topic}: {got} messages, expected {n}")
    for topic, name in want_schemas.items():
        got = topics.get(topic, {}).get("schema")
        if topic not in topics:
            got = None
            cid = by_topic.get(topic)
            if cid is not None and summary.channels[cid].schema_id in summary.schemas:
                got = summary.schemas[summary.channels[cid].schema_id].name
        if got != name:
            failures.append(f"{topic}: schema {got!r}, expected {name!r}")

    total = sum(t["count"] for t in topics.values())
    if args.json:
        print(json.dumps({"library": header.library, "messages": total, "chunks": chunks, "topics": topics}, sort_keys=True))
    else:
        print(f"{args.file}: {total} messages in {chunks} chunks, library {header.library!r}")
        for topic in sorted(topics):
            t = topics[topic]
            print(f"  {topic:<28} {t['count']:>8}  {t['schema'] or '(schemaless)'}")
    for f in failures:
        print(f"check_mcap: {args.file}: {f}", file=sys.stderr)
    print("check_mcap: " + ("FAILED" if failures else "all checks passed"), file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
