#!/usr/bin/env python3
"""Golden tip positions from OpenCV, for crates/vision/tests/golden_tip.rs.

The frames are the independent altsim model's pipette scenes, written by

    cargo run -p vision --example tip_frames -- /tmp/tip_frames
    python3 testdata/golden/make_tip.py /tmp/tip_frames

For each case, OpenCV's full TM_CCOEFF_NORMED map (cv2.matchTemplate) gives:
  best_x best_y best      the argmax (cv2.minMaxLoc: the first maximum in raster order)
  rival_x rival_y rival   the maximum over positions whose template does not overlap
                          the best one (|dx| >= template width or |dy| >= height)
  25 scores               the 5x5 map values around the argmax ("nan" off the map)
Written to testdata/golden/tip/tip.txt with the FNV-1a hashes of the frame and the
template, so that the test can tell when the scenes changed and the goldens are stale.

Needs opencv-python-headless and numpy.
"""
import os
import sys

import cv2
import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "tip")


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    src = sys.argv[1]
    os.makedirs(OUT, exist_ok=True)
    lines = ["# name frame_fnv templ_fnv best_x best_y best rival_x rival_y rival then 5x5 scores around best"]
    with open(os.path.join(src, "cases.txt")) as fh:
        for row in fh:
            if row.startswith("#") or not row.strip():
                continue
            name, kind, w, h, tw, th, ox, oy, tipx, tipy, ffnv, tfnv = row.split()
            img = cv2.imread(os.path.join(src, name + ".pgm"), cv2.IMREAD_UNCHANGED)
            templ = cv2.imread(os.path.join(src, name + "_t.pgm"), cv2.IMREAD_UNCHANGED)
            r = cv2.matchTemplate(img, templ, cv2.TM_CCOEFF_NORMED).astype(np.float64)
            _, best, _, (bx, by) = cv2.minMaxLoc(r)
            tw, th = int(tw), int(th)
            far = r.copy()
            far[max(by - th + 1, 0):by + th, max(bx - tw + 1, 0):bx + tw] = -np.inf
            _, rival, _, (rx, ry) = cv2.minMaxLoc(far)
            patch = []
            for dy in range(-2, 3):
                for dx in range(-2, 3):
                    x, y = bx + dx, by + dy
                    inside = 0 <= x < r.shape[1] and 0 <= y < r.shape[0]
                    patch.append(f"{r[y, x]:.6f}" if inside else "nan")
            lines.append(f"{name} {ffnv} {tfnv} {bx} {by} {best:.6f} {rx} {ry} {rival:.6f} " + " ".join(patch))
    with open(os.path.join(OUT, "tip.txt"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"wrote {len(lines) - 1} cases to {os.path.join(OUT, 'tip.txt')}")


if __name__ == "__main__":
    main()
