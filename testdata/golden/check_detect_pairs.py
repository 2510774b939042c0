#!/usr/bin/env python3
"""Checks with OpenCV that each (block, param1) `microinject detect` reports gives its ellipse back.

    python3 testdata/golden/check_detect_pairs.py BINARY IMAGE... [--um-per-px F] [--method fast|paper]

For every embryo of `BINARY detect IMAGE --json`:
  1. binary = cv2.adaptiveThreshold(gray, 255, ADAPTIVE_THRESH_MEAN_C, THRESH_BINARY, block, param1)
  2. the dark objects (8-connected 0 pixels) whose bounding box spans at least half the ellipse's
     minor axis (a ring or its fragments, not noise specks); their border pixels, 0 pixels with a
     255 4-neighbour (what cv2.findContours traces; outside the frame counts as 255), lying within
     max(3 px, 3 % of the minor axis) of the reported ellipse;
  3. cv2.fitEllipseDirect on those points.
The pair reproduces the ellipse when the fit's centre is within max(2 px, 1 % of the major axis),
both axes within max(3 px, 2 % of the major axis), and the points fall in at least 60 % of 36
angular sectors round the centre. The script prints one line per embryo and a summary, and exits
1 if any embryo that the binary says reproduces does not (the binary's "reproduces" must be true).

Needs opencv-python-headless and numpy.
"""
import argparse
import json
import math
import subprocess
import sys

import cv2
import numpy as np


def check(gray, e):
    binary = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, e["block"], e["param1"])
    dark = binary == 0
    (cx, cy), (a, b), ang = e["center"], e["axes"], math.radians(e["angle_deg"])
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark.astype(np.uint8), connectivity=8)
    span = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
    large = span >= 0.5 * b
    large[0] = False  # the bright background
    pad = np.pad(~dark, 1, constant_values=True)
    border = dark & large[labels] & (pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:])
    band = max(3.0, 0.03 * b)
    ys, xs = np.nonzero(border)
    dx, dy = xs - cx, ys - cy
    u = (dx * math.cos(ang) + dy * math.sin(ang)) / (a / 2)
    v = (-dx * math.sin(ang) + dy * math.cos(ang)) / (b / 2)
    r = np.sqrt(u * u + v * v)
    # The same first-order distance to the outline as the binary uses.
    dist = np.sqrt((u * a / 2) ** 2 + (v * b / 2) ** 2) * (1 - 1 / np.maximum(r, 1e-12))
    keep = np.abs(dist) <= band
    pts = np.stack([xs[keep], ys[keep]], axis=1).astype(np.float32)
    sectors = np.unique((np.mod(np.arctan2(pts[:, 1] - cy, pts[:, 0] - cx), 2 * math.pi) / (2 * math.pi) * 36).astype(int) % 36)
    cover = len(sectors) / 36.0
    if len(pts) < 6 or cover < 0.6:
        return False, f"cover {cover:.2f}"
    (fx, fy), (fw, fh), _ = cv2.fitEllipseDirect(pts)
    fa, fb = max(fw, fh), min(fw, fh)
    dc = math.hypot(fx - cx, fy - cy)
    tol = max(3.0, 0.02 * a)
    ok = dc <= max(2.0, 0.01 * a) and abs(fa - a) <= tol and abs(fb - b) <= tol
    return ok, f"centre off {dc:.2f} px, axes {fa:.1f}/{fb:.1f} vs {a:.1f}/{b:.1f}, cover {cover:.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("images", nargs="+")
    ap.add_argument("--um-per-px", default="2.0")
    ap.add_argument("--method", default="fast")
    args = ap.parse_args()
    total = passed = claimed = wrong = 0
    for img in args.images:
        out = subprocess.run([args.binary, "detect", img, "--json", "--um-per-px", args.um_per_px,
                              "--method", args.method], capture_output=True, text=True)
        if out.returncode != 0:
            print(img, "failed:", out.stderr.strip())
            continue
        rec = json.loads(out.stdout.strip().splitlines()[0])
        gray = cv2.imread(img, cv2.IMREAD_GRAYSCALE)
        for e in rec["embryos"]:
            total += 1
            ok, why = check(gray, e)
            passed += ok
            claimed += e["reproduces"]
            if e["reproduces"] and not ok:
                wrong += 1
            print(f"{img}: ({e['center'][0]:.0f}, {e['center'][1]:.0f}) b {e['block']} p {e['param1']}: "
                  f"{'reproduces' if ok else 'DOES NOT reproduce'} ({why}); binary says {e['reproduces']}")
    print(f"{passed}/{total} reproduce in OpenCV; the binary claimed {claimed}; {wrong} claims not confirmed")
    sys.exit(1 if wrong else 0)


if __name__ == "__main__":
    main()
