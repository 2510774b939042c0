#!/usr/bin/env python3
"""Times the microinject binary and OpenCV on the same pixels, in the same run.

Run `cargo bench --bench vision` first: it renders the frames and writes them to
<target>/bench-frames/ (frame.png and template.png from synth, alt_frame.png and
alt_template.png from the independent altsim model, settings.txt). Then:

    cargo build --release
    python3 benches/opencv_peer.py [--binary PATH] [--target DIR] [--rounds 7] [--repeat 50]

For every kernel the script alternates, `--rounds` times: the binary timing itself on the
decoded frame (`focus/threshold/tip ... --json --repeat N`, the median of N runs, decoding
excluded) and OpenCV on one thread (the median of N calls). On a shared machine the load
changes from second to second, so it reports the best round of each and their ratio, and
the median of the per-round ratios. It also checks that the binary and OpenCV agree (Brenner's
integer, the tip's argmax) and prints criterion's medians for the benches without a peer.

Needs numpy and opencv-python-headless.
"""
import argparse
import glob
import json
import os
import statistics
import subprocess
import sys
import time

import cv2
import numpy as np


def target_dir(arg):
    if arg:
        return arg
    if os.environ.get("CARGO_TARGET_DIR"):
        return os.environ["CARGO_TARGET_DIR"]
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "target")


def cv_median_us(fn, repeat):
    fn()
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - t0) * 1e6)
    return statistics.median(runs)


def rust_us(binary, argv, key="elapsed_us"):
    out = subprocess.run([binary, *argv], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(argv)}: {out.stderr.strip()}")
    rec = json.loads(out.stdout.strip().splitlines()[0])
    v = rec[key] if key in rec else rec["elapsed_ms"] * 1e3
    return v, rec


def criterion_median(target, group, name):
    for pattern in [os.path.join(target, "criterion", group, name, "new", "estimates.json"),
                    os.path.join(target, "*", "criterion", group, name, "new", "estimates.json")]:
        for path in sorted(glob.glob(pattern)):
            with open(path) as fh:
                return json.load(fh)["median"]["point_estimate"] * 1e-9
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--binary", help="default: <target>/x86_64-unknown-linux-gnu/release/microinject")
    ap.add_argument("--target", help="cargo target directory (default: $CARGO_TARGET_DIR or ./target)")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    target = target_dir(args.target)
    binary = args.binary or os.path.join(target, "x86_64-unknown-linux-gnu", "release", "microinject")
    frames = os.path.join(target, "bench-frames")
    paths = {k: os.path.join(frames, k + ".png") for k in ("frame", "template", "alt_frame", "alt_template")}
    imgs = {k: cv2.imread(p, cv2.IMREAD_GRAYSCALE) for k, p in paths.items()}
    if any(v is None for v in imgs.values()):
        sys.exit(f"no frames in {frames}: run `cargo bench --bench vision` first")
    settings = {}
    with open(os.path.join(frames, "settings.txt")) as fh:
        for line in fh:
            key, *vals = line.split()
            settings[key] = vals
    img, templ, alt, alt_templ = imgs["frame"], imgs["template"], imgs["alt_frame"], imgs["alt_template"]
    off = ",".join(settings["tip_offset"])
    alt_off = ",".join(settings["alt_tip_offset"])
    n = str(args.repeat)
    ccoeff = lambda i, t: cv2.minMaxLoc(cv2.matchTemplate(i, t, cv2.TM_CCOEFF_NORMED))
    rows = [
        ("Brenner", ["focus", paths["frame"], "--metric", "brenner", "--json", "--repeat", n],
         lambda: cv2.norm(img[:, 2:], img[:, :-2], cv2.NORM_L2SQR), "cv2.norm(img[:, 2:], img[:, :-2], NORM_L2SQR)"),
        ("normalised variance", ["focus", paths["frame"], "--metric", "normvar", "--json", "--repeat", n],
         lambda: cv2.meanStdDev(img), "cv2.meanStdDev"),
    ]
    for b in (7, 47, 99):
        rows.append((f"threshold b={b}", ["threshold", paths["frame"], "--block", str(b), "--param1", "5", "--json", "--repeat", n],
                     lambda b=b: cv2.adaptiveThreshold(img, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, b, 5),
                     f"cv2.adaptiveThreshold MEAN_C b={b}"))
    tip_repeat = str(max(3, args.repeat // 5))
    rows += [
        ("tip, full frame (synth)", ["tip", paths["frame"], "--template", paths["template"], "--tip-offset", off,
                                     "--json", "--repeat", tip_repeat], lambda: ccoeff(img, templ),
         "matchTemplate TM_CCOEFF_NORMED + minMaxLoc"),
        ("tip, full frame (altsim)", ["tip", paths["alt_frame"], "--template", paths["alt_template"], "--tip-offset",
                                      alt_off, "--json", "--repeat", tip_repeat], lambda: ccoeff(alt, alt_templ),
         "matchTemplate TM_CCOEFF_NORMED + minMaxLoc"),
    ]
    print(f"frame {img.shape[1]}x{img.shape[0]}, template {templ.shape[1]}x{templ.shape[0]}, OpenCV {cv2.__version__}, "
          f"1 thread, {args.rounds} rounds of {args.repeat}")
    print(f"{'kernel':<26}{'rust best':>12}{'opencv best':>13}{'ratio':>8}{'median ratio':>14}  opencv call")
    for name, argv, fn, what in rows:
        reps = int(argv[-1])
        rust, peer, ratios, rec = [], [], [], None
        for _ in range(args.rounds):
            r, rec = rust_us(binary, argv)
            p = cv_median_us(fn, reps)
            rust.append(r)
            peer.append(p)
            ratios.append(r / p)
        print(f"{name:<26}{min(rust):>9.1f} us{min(peer):>10.1f} us{min(rust) / min(peer):>8.3f}"
              f"{statistics.median(ratios):>14.3f}  {what}")
        if name == "Brenner":
            want = int(round(cv2.norm(img[:, 2:], img[:, :-2], cv2.NORM_L2SQR)))
            if rec["score"] != want:
                print(f"  MISMATCH: Brenner {rec['score']} vs OpenCV {want}")
        if name.startswith("tip"):
            i, t = (img, templ) if "synth" in name else (alt, alt_templ)
            _, best, _, loc = ccoeff(i, t)
            peak = rec.get("peak")
            agree = peak is not None and abs(peak[0] - loc[0]) <= 1 and abs(peak[1] - loc[1]) <= 1
            print(f"  argmax {peak} vs OpenCV {list(loc)} ({'agree' if agree else 'DISAGREE'}), "
                  f"score {rec['score']} vs {best:.6f}")
    for group, name, label in [("table2_23_frames", "brenner", "Table 2: Brenner, 23 frames"),
                               ("table2_23_frames", "tenengrad", "Table 2: Tenengrad, 23 frames"),
                               ("table2_23_frames", "normvar", "Table 2: normalised variance, 23 frames"),
                               ("detect", "default", "detect, fast default"),
                               ("detect", "paper", "detect, the paper's loop"),
                               ("ncc", "track", "tip, tracked +/-24 px"),
                               ("ncc", "find_full_frame", "tip, full frame (criterion, synth)"),
                               ("ncc", "find_full_frame_altsim", "tip, full frame (criterion, altsim)")]:
        t = criterion_median(target, group, name)
        print(f"{label:<44}{t * 1e3:>10.3f} ms (criterion median)" if t else f"{label:<44}   not run")


if __name__ == "__main__":
    main()
