#!/usr/bin/env python3
"""Golden outputs of OpenCV for the vision crate's threshold and ellipse tests.

Writes, under testdata/golden/threshold_ellipse/:
  * small input images (binary PGM, P5) made here from a fixed seed;
  * cv2.adaptiveThreshold(MEAN_C, THRESH_BINARY) of each for several
    (block, param1), including fractional and negative param1 (PGM);
  * point sets (CSV x,y) and cv2.fitEllipseDirect of each (ellipse.csv).

Run from the repository root:  python3 testdata/golden/make_threshold_ellipse.py
Needs numpy and opencv-python-headless; CI does not run it.
"""
import math
import os

import cv2
import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "threshold_ellipse")
os.makedirs(OUT, exist_ok=True)
rng = np.random.default_rng(20261214)


def write_pgm(path, img):
    h, w = img.shape
    with open(path, "wb") as f:
        f.write(b"P5\n%d %d\n255\n" % (w, h))
        f.write(np.ascontiguousarray(img, dtype=np.uint8).tobytes())


def scene(w, h):
    """A lit gradient, a dark ring, blobs and noise: the kinds of structure the detector thresholds."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = 60 + 120 * xx / w + 30 * np.sin(yy / 7.0)
    r = np.hypot(xx - w * 0.45, (yy - h * 0.55) * 1.1)
    img -= 70 * np.exp(-((r - min(w, h) * 0.3) ** 2) / 4.0)
    img -= 40 * (r < min(w, h) * 0.15)
    img += rng.normal(0, 6, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


images = {
    "noise_37x23": rng.integers(0, 256, (23, 37)).astype(np.uint8),
    "scene_96x64": scene(96, 64),
    "scene_127x95": scene(127, 95),
    "flat_20x15": np.full((15, 20), 128, np.uint8),
}
settings = [(3, 0.0), (5, 5.0), (7, 7.0), (13, 5.0), (15, 2.5), (21, -3.2), (47, 5.0), (99, 0.7)]
with open(os.path.join(OUT, "threshold.csv"), "w") as index:
    index.write("input,block,param1,output\n")
    for name, img in images.items():
        write_pgm(os.path.join(OUT, name + ".pgm"), img)
        for block, param1 in settings:
            dst = cv2.adaptiveThreshold(img, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, block, param1)
            out = "%s_b%d_p%s.pgm" % (name, block, ("%g" % param1).replace("-", "m").replace(".", "_"))
            write_pgm(os.path.join(OUT, out), dst)
            index.write("%s.pgm,%d,%r,%s\n" % (name, block, param1, out))

# Point sets: full and partial noisy ellipses, at pixel scale and far from the origin.
cases = [
    (640.3, 512.7, 310.0, 290.0, 25.0, 0.0, 360.0, 200, 0.7),
    (100.0, 80.0, 40.0, 22.0, 100.0, 0.0, 360.0, 60, 0.3),
    (1500.5, 900.2, 360.0, 330.0, 160.0, 20.0, 200.0, 150, 1.0),
    (320.0, 240.0, 150.0, 148.0, 0.0, 90.0, 300.0, 120, 0.5),
    (50.0, 60.0, 12.0, 9.0, 45.0, 0.0, 360.0, 16, 0.0),
]
with open(os.path.join(OUT, "ellipse.csv"), "w") as index:
    index.write("points,cx,cy,width,height,angle_deg\n")
    for k, (cx, cy, a, b, ang, t0, t1, n, noise) in enumerate(cases):
        t = np.radians(np.linspace(t0, t1, n, endpoint=False))
        c, s = math.cos(math.radians(ang)), math.sin(math.radians(ang))
        x = cx + a * np.cos(t) * c - b * np.sin(t) * s + rng.normal(0, noise, n)
        y = cy + a * np.cos(t) * s + b * np.sin(t) * c + rng.normal(0, noise, n)
        pts = np.stack([x, y], 1)
        name = "points_%d.csv" % k
        with open(os.path.join(OUT, name), "w") as f:
            f.write("x,y\n")
            for px, py in pts:
                f.write("%.6f,%.6f\n" % (px, py))
        # Read back the printed values so OpenCV sees exactly what Rust will.
        back = np.loadtxt(os.path.join(OUT, name), delimiter=",", skiprows=1).astype(np.float32)
        (ex, ey), (w, h), angle = cv2.fitEllipseDirect(back)
        index.write("%s,%.6f,%.6f,%.6f,%.6f,%.6f\n" % (name, ex, ey, w, h, angle))
print("wrote", OUT)
