#!/usr/bin/env python3
"""Local check of `microinject detect` on real frames (not run in CI).

Usage: python3 benches/realdata_eval.py BINARY DIR [--um-per-px 3.25]

DIR holds EmbryoNet-style frames LOnnn.jpg with LOnnn.json ground truth
(`detection_list` boxes tlx, tly, brx, bry). For each frame the script runs
the binary with --json, matches detections to boxes (a detection matches
the nearest unmatched box whose centre is within half the box size), and
prints found / labelled, false positives and the centre errors.
"""
import argparse
import glob
import json
import math
import os
import subprocess


def detect_json(binary, img, um_per_px, extra=()):
    """`binary detect IMG --json` as a dict, or None (the failure printed)."""
    out = subprocess.run([binary, "detect", img, "--json", "--um-per-px", um_per_px, *extra],
                         capture_output=True, text=True)
    if out.returncode != 0:
        print(img, "failed:", out.stderr.strip())
        return None
    return json.loads(out.stdout.strip().splitlines()[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("dir")
    ap.add_argument("--um-per-px", default="3.25")
    args = ap.parse_args()
    total_found = total_labelled = total_fp = 0
    errors = []
    for img in sorted(glob.glob(os.path.join(args.dir, "*.jpg"))):
        truth_path = os.path.splitext(img)[0] + ".json"
        if not os.path.exists(truth_path):
            continue
        boxes = json.load(open(truth_path)).get("detection_list", [])
        truth = [((b["tlx"] + b["brx"]) / 2, (b["tly"] + b["bry"]) / 2, max(b["brx"] - b["tlx"], b["bry"] - b["tly"])) for b in boxes]
        rec = detect_json(args.binary, img, args.um_per_px)
        if rec is None:
            continue
        used = set()
        found = fp = 0
        errs = []
        for e in rec["embryos"]:
            x, y = e["center"]
            best = None
            for i, (tx, ty, size) in enumerate(truth):
                d = math.hypot(x - tx, y - ty)
                if i not in used and d < size / 2 and (best is None or d < best[1]):
                    best = (i, d)
            if best is None:
                fp += 1
            else:
                used.add(best[0])
                found += 1
                errs.append(best[1])
        dead = sum(1 for e in rec["embryos"] if e["dead"])
        print("%s: found %d / %d labelled, %d false, %d dead, centre error mean %.1f px max %.1f px, %.1f ms" % (
            os.path.basename(img), found, len(truth), fp, dead,
            sum(errs) / max(1, len(errs)), max(errs, default=0.0), rec["elapsed_ms"]))
        total_found += found
        total_labelled += len(truth)
        total_fp += fp
        errors += errs
    print("total: found %d / %d, %d false positives, centre error mean %.1f px, median %.1f px, max %.1f px" % (
        total_found, total_labelled, total_fp, sum(errors) / max(1, len(errors)),
        sorted(errors)[len(errors) // 2] if errors else 0.0, max(errors, default=0.0)))


if __name__ == "__main__":
    main()
