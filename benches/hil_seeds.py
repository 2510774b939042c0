#!/usr/bin/env python3
"""The hardware-in-the-loop rig over several seeds, through both real-rig paths.

For each seed, twice (once per path), starts `microinject rig-sim --seed N
--embryos K`, then either runs `microinject run --config` on its rig file,
or starts `microinject serve --config` and presses Cell Auto Microinject and
Exit over HTTP as an operator's page does. Then it stops the rig with
SIGTERM and prints one JSON line: the rig's own ground truth (shots,
into_yolk, into_cell, missed, collisions), how many rows the program
reported injected, the wall time, and the log's clock check (every message
in file order, across all topics and devices, no earlier than the one
before it), read with the `mcap` Python package.

Usage: hil_seeds.py BINARY SEEDS EMBRYOS   (SEEDS: comma-separated, e.g. 12,13,14)
Needs `pip install mcap`. A soak, not a test: each run takes 15-30 s.
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

from mcap.reader import make_reader


def start_rig(binary, seed, embryos, work):
    cfg = os.path.join(work, "rig.toml")
    rig = subprocess.Popen(
        [binary, "rig-sim", "--seed", str(seed), "--embryos", str(embryos), "--write-config", cfg],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    t0 = time.time()
    while not os.path.exists(cfg):
        if time.time() - t0 > 20:
            rig.kill()
            sys.exit("rig-sim wrote no rig file in 20 s")
        time.sleep(0.05)
    return rig, cfg


def stop_rig(rig):
    rig.send_signal(signal.SIGTERM)
    out, _ = rig.communicate(timeout=30)
    return json.loads(out.strip().splitlines()[-1])


def clock_check(path):
    last, count, back, topics = 0, 0, 0, set()
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            count += 1
            topics.add(channel.topic)
            back += message.log_time < last
            last = max(last, message.log_time)
    return {"messages": count, "topics": len(topics), "time_went_back": back}


def call(addr, method, path, body=None, lease=None):
    headers = {"Content-Type": "application/json"}
    if lease:
        headers["X-Lease"] = lease
    data = body.encode() if body is not None else None
    req = urllib.request.Request("http://" + addr + path, data=data, headers=headers, method=method)
    with urllib.request.urlopen(req, timeout=10) as reply:
        return json.loads(reply.read() or b"{}")


def via_run(binary, cfg, out, log):
    done = subprocess.run([binary, "run", "--config", cfg, "--out", out, "--log", log],
                          capture_output=True, text=True)
    with open(os.path.join(out, "table.json")) as f:
        rows = json.load(f)["rows"]
    return done.returncode, sum(1 for r in rows if r["injected"])


def via_console(binary, cfg, out, log):
    serve = subprocess.Popen([binary, "serve", "--config", cfg, "--bind", "127.0.0.1:0", "--out", out, "--log", log],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    addr = serve.stdout.readline().strip().split("//")[1].split("/")[0]
    lease = call(addr, "POST", "/api/claim", '{"name":"hil_seeds"}')["lease"]
    call(addr, "POST", "/api/action/microinject", "{}", lease)
    while True:
        # Polling with the lease keeps it.
        state = call(addr, "GET", "/api/state", None, lease)
        if state["busy"] is None and "injected" in (state["status"] or ""):
            break
        time.sleep(0.3)
    call(addr, "POST", "/api/action/exit", "{}", lease)
    return serve.wait(timeout=60), sum(1 for r in state["results"] if r["injected"])


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    binary, seeds, embryos = sys.argv[1], [int(s) for s in sys.argv[2].split(",")], int(sys.argv[3])
    for seed in seeds:
        for path, drive in [("run --config", via_run), ("serve --config", via_console)]:
            work = tempfile.mkdtemp(prefix="hil-")
            rig, cfg = start_rig(binary, seed, embryos, work)
            log = os.path.join(work, "run.mcap")
            t0 = time.time()
            try:
                status, injected = drive(binary, cfg, os.path.join(work, "out"), log)
            finally:
                wall = time.time() - t0
                truth = stop_rig(rig)
            row = {"seed": seed, "path": path, "exit": status, "injected": injected, "wall_s": round(wall, 1)}
            row.update({k: truth[k] for k in ["shots", "into_yolk", "into_cell", "missed", "collisions"]})
            row["clock"] = clock_check(log)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
