#!/usr/bin/env python3
"""Local check of the yolk and cell `microinject detect` reports, against the
hand masks of the embryo proper in EPIC_3's example data (not run in CI; the
images may not be copied into the project).

Usage: python3 benches/realdata_epic3.py BINARY [DIR] [--um-per-px 3.6]

DIR (default ../shared/realdata/epic3 next to the repository) holds
image_N.tif and mask_N.tif. Each connected component of a mask is one
embryo proper (yolk and cells, inside the chorion). A detected embryo is
matched to the component whose centroid lies inside its chorion ellipse.
For each match the script prints, as a fraction of the component's
equivalent diameter (the diameter of a disc of the same area):
  yolk   the distance from the reported yolk centre to the mask centroid;
  proper the distance from the area-weighted centre of yolk and cell
         (each taken as its ellipse) to the mask centroid;
  chorion the distance from the chorion ellipse's centre (the old target).
Needs opencv-python-headless and numpy.
"""
import argparse
import glob
import math
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from realdata_eval import detect_json  # noqa: E402  (a sibling script)


def components(mask):
    n, labels, stats, cents = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), 8)
    out = []
    for k in range(1, n):
        area = stats[k, cv2.CC_STAT_AREA]
        if area < 500:
            continue
        out.append((cents[k][0], cents[k][1], 2.0 * math.sqrt(area / math.pi)))
    return out


def inside(e, p):
    (cx, cy), (a, b), ang = e["center"], e["axes"], math.radians(e["angle_deg"])
    dx, dy = p[0] - cx, p[1] - cy
    u = (dx * math.cos(ang) + dy * math.sin(ang)) / (a / 2)
    v = (-dx * math.sin(ang) + dy * math.cos(ang)) / (b / 2)
    return u * u + v * v <= 1.0


def main():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("dir", nargs="?", default=os.path.join(here, "..", "..", "shared", "realdata", "epic3"))
    ap.add_argument("--um-per-px", default="3.6")
    args = ap.parse_args()
    yolk_err, proper_err, chorion_err, missed, found_yolk, found_cell, total = [], [], [], 0, 0, 0, 0
    for img in sorted(glob.glob(os.path.join(args.dir, "image_*.tif"))):
        mask = cv2.imread(img.replace("image_", "mask_"), cv2.IMREAD_GRAYSCALE)
        rec = detect_json(args.binary, img, args.um_per_px)
        if rec is None:
            continue
        for (mx, my, d) in components(mask):
            total += 1
            e = next((e for e in rec["embryos"] if inside(e, (mx, my))), None)
            if e is None:
                missed += 1
                print(f"{os.path.basename(img)}: mask at ({mx:.0f}, {my:.0f}) has no detected embryo")
                continue
            cerr = math.hypot(e["center"][0] - mx, e["center"][1] - my) / d
            chorion_err.append(cerr)
            line = f"{os.path.basename(img)}: mask ({mx:.0f}, {my:.0f}) d {d:.0f} px  chorion {cerr:.3f}"
            if e["yolk"]:
                found_yolk += 1
                yx, yy = e["yolk"]["center"]
                err = math.hypot(yx - mx, yy - my) / d
                yolk_err.append(err)
                wy = e["yolk"]["axes"][0] * e["yolk"]["axes"][1]
                px, py, wt = yx * wy, yy * wy, wy
                if e["cell"]:
                    found_cell += 1
                    cx, cy = e["cell"]["center"]
                    wc = e["cell"]["axes"][0] * e["cell"]["axes"][1]
                    px, py, wt = px + cx * wc, py + cy * wc, wt + wc
                perr = math.hypot(px / wt - mx, py / wt - my) / d
                proper_err.append(perr)
                line += f"  yolk {err:.3f}  proper {perr:.3f}  cell {'yes' if e['cell'] else 'no'}"
            else:
                line += "  no yolk"
            print(line)
    def summary(v):
        return f"mean {np.mean(v):.3f}, median {np.median(v):.3f}, max {np.max(v):.3f}" if v else "-"
    print(f"total: {total} masked embryos, {missed} not detected, yolk on {found_yolk}, cell on {found_cell}")
    print(f"yolk centre error / mask diameter: {summary(yolk_err)}")
    print(f"yolk+cell centre error / mask diameter: {summary(proper_err)}")
    print(f"chorion centre error / mask diameter: {summary(chorion_err)}")


if __name__ == "__main__":
    main()
