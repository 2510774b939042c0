#!/usr/bin/env python3
"""Times OpenCV on the frames the Rust benches used, and prints the ratio table.

Run `cargo bench --bench vision` first: it renders the frames and writes them
to <target>/bench-frames/ (frame.png, template.png, settings.txt), where
<target> is $CARGO_TARGET_DIR or ./target. This script times OpenCV on one
thread over the same pixels, reads criterion's medians from
<target>/criterion/ or <target>/<triple>/criterion/, and prints Rust time,
OpenCV time, their ratio and the target for each row.

    python3 benches/opencv_peer.py [--target DIR] [--repeat N]

Needs numpy and opencv-python-headless.
"""
import argparse
import glob
import json
import os
import statistics
import sys
import time

import cv2
import numpy as np

# Shortest contour handed to fitEllipseDirect in the detection loop, in points.
MIN_CONTOUR = 50


def target_dir(arg):
    if arg:
        return arg
    if os.environ.get("CARGO_TARGET_DIR"):
        return os.environ["CARGO_TARGET_DIR"]
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "target")


def timed(fn, repeat):
    """Median seconds of `repeat` calls after two warm-ups."""
    fn()
    fn()
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def criterion_median(target, group, name):
    """Criterion's median estimate in seconds, or None when the bench has not run."""
    pattern_sets = [
        os.path.join(target, "criterion", group, name, "new", "estimates.json"),
        os.path.join(target, "*", "criterion", group, name, "new", "estimates.json"),
    ]
    for pattern in pattern_sets:
        for path in sorted(glob.glob(pattern)):
            with open(path) as fh:
                return json.load(fh)["median"]["point_estimate"] * 1e-9
    return None


def read_settings(path):
    out = {}
    with open(path) as fh:
        for line in fh:
            key, *vals = line.split()
            out[key] = vals
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", help="cargo target directory (default: $CARGO_TARGET_DIR or ./target)")
    ap.add_argument("--repeat", type=int, default=30, help="timed calls per measurement")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    target = target_dir(args.target)
    frames = os.path.join(target, "bench-frames")
    img = cv2.imread(os.path.join(frames, "frame.png"), cv2.IMREAD_GRAYSCALE)
    templ = cv2.imread(os.path.join(frames, "template.png"), cv2.IMREAD_GRAYSCALE)
    if img is None or templ is None:
        sys.exit(f"no frames in {frames}: run `cargo bench --bench vision` first")
    s = read_settings(os.path.join(frames, "settings.txt"))
    blocks = [int(b) for b in s["blocks"]]
    param1s = [float(p) for p in s["param1s"]]
    off = [int(v) for v in s["tip_offset"]]
    radius = int(s["track_radius"][0])
    f64 = img.astype(np.float64)

    def detect_loop():
        fits = 0
        for b in blocks:
            for p in param1s:
                binary = cv2.adaptiveThreshold(img, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, b, p)
                contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
                for c in contours:
                    # Contours too short to be an embryo outline (>= 1500 px at 2 um/px) are
                    # noise specks; fitting all of them would time the specks, not the loop.
                    if len(c) >= MIN_CONTOUR:
                        cv2.fitEllipseDirect(c)
                        fits += 1
        return fits

    # The tracked window: positions within `radius` of the tip found by a full search.
    full = cv2.matchTemplate(img, templ, cv2.TM_CCOEFF_NORMED)
    _, _, _, (bx, by) = cv2.minMaxLoc(full)
    th, tw = templ.shape
    x0, y0 = max(bx - radius, 0), max(by - radius, 0)
    window = img[y0:min(by + radius, img.shape[0] - th) + th, x0:min(bx + radius, img.shape[1] - tw) + tw]

    rows = [
        ("focus", "brenner", lambda: cv2.norm(img[:, 2:], img[:, :-2], cv2.NORM_L2SQR), 1.0,
         "cv2.norm(img[:, 2:], img[:, :-2], NORM_L2SQR)"),
        ("focus", "tenengrad", lambda: float(np.sum(cv2.Sobel(img, cv2.CV_32F, 1, 0) ** 2 + cv2.Sobel(img, cv2.CV_32F, 0, 1) ** 2)),
         None, "Sobel x, y (CV_32F) + sum of squares"),
        ("focus", "normvar", lambda: cv2.meanStdDev(img), None, "cv2.meanStdDev"),
        ("focus", "laplacian", lambda: cv2.meanStdDev(cv2.Laplacian(img, cv2.CV_32F, ksize=1)), None,
         "Laplacian (CV_32F) + meanStdDev"),
    ]
    for b in (7, 47, 99):
        rows.append(("threshold", f"b{b}",
                     lambda b=b: cv2.adaptiveThreshold(img, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, b, 5),
                     None, f"adaptiveThreshold MEAN_C block {b}"))
    rows += [
        ("detect", "default", detect_loop, 0.1,
         f"adaptiveThreshold + findContours + fitEllipseDirect (contours >= {MIN_CONTOUR} points), "
         f"{len(blocks)} blocks x {len(param1s)} param1"),
        ("ncc", "find_full_frame", lambda: cv2.minMaxLoc(cv2.matchTemplate(img, templ, cv2.TM_CCORR_NORMED)), 1.0,
         "matchTemplate TM_CCORR_NORMED + minMaxLoc"),
        ("ncc", "track", lambda: cv2.minMaxLoc(cv2.matchTemplate(window, templ, cv2.TM_CCOEFF_NORMED)), None,
         f"matchTemplate TM_CCOEFF_NORMED on the +/-{radius} px window"),
    ]

    print(f"frame {img.shape[1]}x{img.shape[0]}, template {tw}x{th}, OpenCV {cv2.__version__}, 1 thread")
    print(f"OpenCV Brenner value: {int(cv2.norm(img[:, 2:], img[:, :-2], cv2.NORM_L2SQR))}; "
          f"TM_CCOEFF_NORMED peak at top-left ({bx}, {by}) -> tip ({bx + off[0]}, {by + off[1]})")
    print(f"{'bench':<26}{'rust':>12}{'opencv':>12}{'ratio':>9}{'target':>9}  opencv call")
    for group, name, fn, want, what in rows:
        rust = criterion_median(target, group, name)
        peer = timed(fn, args.repeat if group != "detect" else max(3, args.repeat // 10))
        ratio = f"{rust / peer:.3f}" if rust else "-"
        want_s = f"<={want:g}x" if want else ""
        rust_s = f"{rust * 1e3:.3f} ms" if rust else "not run"
        print(f"{group + '/' + name:<26}{rust_s:>12}{peer * 1e3:>9.3f} ms{ratio:>9}{want_s:>9}  {what}")
    track = criterion_median(target, "ncc", "track")
    if track:
        print(f"tracked tip: {track * 1e3:.3f} ms (target <= 1 ms)")
    thr = [criterion_median(target, "threshold", f"b{b}") for b in (7, 47, 99)]
    if all(thr):
        print(f"threshold b7/b47/b99: {' / '.join(f'{t * 1e3:.3f}' for t in thr)} ms (target: flat in b, <= 1.5 ms)")


if __name__ == "__main__":
    main()
