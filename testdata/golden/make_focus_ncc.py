#!/usr/bin/env python3
"""Golden focus values and NCC maps from OpenCV, for crates/vision/tests/golden_focus_ncc.rs.

Writes small seeded 8-bit images as binary PGM into testdata/golden/focus_ncc/,
and what OpenCV computes on them:
  focus.txt       one line per (image, region, metric): image x y w h metric value
  ncc_<name>.txt  first line "W H", then the score map row by row

Metric definitions (as the Rust side implements them):
  brenner    cv2.norm(img[:, 2:], img[:, :-2], NORM_L2SQR)               (exact integer)
  tenengrad  sum over interior pixels of Sobel(1,0)^2 + Sobel(0,1)^2, ksize 3
  normvar    var / mean, with cv2.meanStdDev (= sum (f-mean)^2 / (N * mean))
  laplacian  variance of cv2.Laplacian(ksize=1) over interior pixels
  ncc maps   cv2.matchTemplate TM_CCORR_NORMED (paper Eq. 10) and TM_CCOEFF_NORMED

Run from anywhere: python3 testdata/golden/make_focus_ncc.py (needs opencv-python-headless, numpy).
"""
import os

import cv2
import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "focus_ncc")


def smooth_noise(rng, h, w, scale):
    """Blobs of about `scale` pixels plus fine noise, 8-bit, avoiding 0 and 255."""
    coarse = rng.random((h // scale + 2, w // scale + 2))
    field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    field = (field - field.min()) / (np.ptp(field) + 1e-9)
    img = 30 + 190 * field + rng.normal(0, 6, (h, w))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def focus_values(img):
    f = img.astype(np.float64)
    brenner = int(round(cv2.norm(img[:, 2:], img[:, :-2], cv2.NORM_L2SQR))) if img.shape[1] > 2 else 0
    gx = cv2.Sobel(f, cv2.CV_64F, 1, 0, ksize=3)[1:-1, 1:-1]
    gy = cv2.Sobel(f, cv2.CV_64F, 0, 1, ksize=3)[1:-1, 1:-1]
    tenengrad = int(round(float(np.sum(gx * gx + gy * gy))))
    mean, std = cv2.meanStdDev(f)
    mean, std = float(mean[0][0]), float(std[0][0])
    normvar = std * std / mean if mean > 0 else 0.0
    lap = cv2.Laplacian(f, cv2.CV_64F, ksize=1)[1:-1, 1:-1]
    laplacian = float(lap.var())
    return {"brenner": brenner, "tenengrad": tenengrad, "normvar": normvar, "laplacian": laplacian}


def write_map(name, m):
    with open(os.path.join(OUT, f"ncc_{name}.txt"), "w") as fh:
        fh.write(f"{m.shape[1]} {m.shape[0]}\n")
        for row in m:
            fh.write(" ".join(f"{v:.7f}" for v in row) + "\n")


def main():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(20261214)
    images = {
        "texture": smooth_noise(rng, 72, 96, 8),
        "blurry": cv2.GaussianBlur(smooth_noise(rng, 48, 64, 12), (0, 0), 2.0),
    }
    # A sharp pipette-like wedge on a bright field, for the tip template.
    wedge = np.full((60, 90), 200.0)
    yy, xx = np.mgrid[0:60, 0:90]
    wedge[(xx > 30) & (np.abs(yy - 30) < 1.5 + (xx - 30) * 0.12)] = 70.0
    wedge += rng.normal(0, 3, wedge.shape)
    images["wedge"] = np.clip(np.rint(wedge), 0, 255).astype(np.uint8)
    for name, img in images.items():
        cv2.imwrite(os.path.join(OUT, f"{name}.pgm"), img)

    rois = {"texture": [(0, 0, 96, 72), (13, 7, 41, 29)], "blurry": [(0, 0, 64, 48), (5, 9, 3, 20)],
            "wedge": [(0, 0, 90, 60), (25, 20, 30, 20)]}
    with open(os.path.join(OUT, "focus.txt"), "w") as fh:
        for name, img in images.items():
            for (x, y, w, h) in rois[name]:
                for metric, value in focus_values(img[y:y + h, x:x + w]).items():
                    fh.write(f"{name} {x} {y} {w} {h} {metric} {value!r}\n")

    # Templates that are not exact crops, so the peaks are below 1.
    templ = images["texture"][20:33, 40:57].astype(np.float64) + rng.normal(0, 8, (13, 17))
    templ = np.clip(np.rint(templ), 0, 255).astype(np.uint8)
    cv2.imwrite(os.path.join(OUT, "templ_texture.pgm"), templ)
    write_map("ccorr_texture", cv2.matchTemplate(images["texture"], templ, cv2.TM_CCORR_NORMED))
    write_map("ccoeff_texture", cv2.matchTemplate(images["texture"], templ, cv2.TM_CCOEFF_NORMED))
    tip = images["wedge"][18:43, 22:52].copy()
    tip = np.clip(tip.astype(np.int16) + 9, 0, 255).astype(np.uint8)
    cv2.imwrite(os.path.join(OUT, "templ_wedge.pgm"), tip)
    write_map("ccorr_wedge", cv2.matchTemplate(images["wedge"], tip, cv2.TM_CCORR_NORMED))
    write_map("ccoeff_wedge", cv2.matchTemplate(images["wedge"], tip, cv2.TM_CCOEFF_NORMED))


if __name__ == "__main__":
    main()
