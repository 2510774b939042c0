#!/usr/bin/env python3
"""Audits the MP-285 moves of a microinject log: no move faster than allowed.

    python3 benches/audit_mp285.py RUN.mcap [--topic /mp285/wire]
                                   [--max-um-s 3000]

Reads the wire records (every command and reply with its raw bytes and log
time), follows the controller's position from its 'c' replies and its 'm'
commands (3 little-endian int32 microsteps, then CR), and times each move
from its command's log time (stamped when its bytes were written) to the
CR that ends it. A move is too
fast when any axis covers its distance faster than the limit: the lower of
--max-um-s and the last velocity command ('V', bit 15 = fine, x10 slower).
Prints one line per violation and a summary; exits 1 on any violation.
Needs the `mcap` package (pip install mcap).
"""

import argparse
import json
import struct
import sys

from mcap.reader import make_reader


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--topic", default="/mp285/wire")
    ap.add_argument("--max-um-s", type=float, default=3000.0)
    ap.add_argument("--step-div", type=float, default=None,
                    help="microsteps per um (default: from the status reply, else 25)")
    a = ap.parse_args()

    step_div = a.step_div
    limit = a.max_um_s
    pos = None  # microsteps
    last_tx = None  # (kind, payload, t_end_s)
    moves = audited = 0
    fastest = 0.0
    bad = []
    with open(a.log, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(topics=[a.topic]):
            rec = json.loads(m.data)
            raw = bytes.fromhex(rec["hex"])
            t = m.log_time * 1e-9
            if rec["direction"] == "tx":
                kind = raw[:1]
                last_tx = (kind, raw[1:-1], t)
                if kind == b"V" and len(raw) == 4:
                    v = struct.unpack("<H", raw[1:3])[0]
                    um_s = (v & 0x7FFF) / (10.0 if v & 0x8000 else 1.0)
                    limit = min(a.max_um_s, um_s) if um_s > 0 else a.max_um_s
                continue
            if last_tx is None:
                continue
            kind, payload, t_end = last_tx
            if kind == b"s" and len(raw) >= 32 and step_div is None:
                step_div = float(struct.unpack("<H", raw[24:26])[0]) or None
            elif kind == b"c" and len(raw) == 13:
                pos = struct.unpack("<3i", raw[:12])
            elif kind == b"m" and len(payload) == 12 and raw.endswith(b"\r"):
                moves += 1
                goal = struct.unpack("<3i", payload)
                if pos is not None:
                    audited += 1
                    div = step_div or 25.0
                    dt = t - t_end
                    um = max(abs(g - p) for g, p in zip(goal, pos)) / div
                    if um > 0.0:
                        speed = um / dt if dt > 0 else float("inf")
                        fastest = max(fastest, speed)
                        if speed > limit * 1.001:
                            bad.append((m.log_time, um, dt, speed, limit))
                pos = goal
            last_tx = None
    for log_time, um, dt, speed, lim in bad:
        print(f"too fast at log time {log_time} ns: {um:.1f} um in {dt * 1e3:.1f} ms = "
              f"{speed:.0f} um/s > {lim:.0f} um/s")
    print(json.dumps({"moves": moves, "audited": audited, "fastest_um_s": round(fastest, 1),
                      "limit_um_s": limit, "too_fast": len(bad)}))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
