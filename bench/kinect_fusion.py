"""Several sensors, one walk: the six Kinects of each walk of the pathological-gait sample fused into one capture.

For each of the 12 walks of shared/data/kinect2-pathological (one subject, 6 gaits × 2 walks; six files
``<walk>_SkeletonData1..6.csv`` on one clock, each in its own floor frame) this runs
:func:`warpgait.capture.fusion.fuse_captures` with its defaults (what ``warpgait capture FILE1 … FILE6`` does
before its pipeline) and reports: the fused capture's duration and frames; the steps found in it (the capture
pipeline's clean → calibrate at 1.70 m → :func:`~warpgait.capture.stance.detect_stance`, foot contacts counted as
rising edges) beside the most found in any single file; per overlapping pair of sensors the overlap, the RMS
landmark residual before and after registration and whether the pair is in the registration chain; and the
median over landmarks of each input's noise (σ per source frame) and of the fused capture's noise.

Writes bench/results/kinect_fusion.json and bench/results/kinect_fusion.md.

    python bench/kinect_fusion.py [--data DIR] [--out-json FILE] [--out-md FILE]
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import re
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.join(HERE, "..", "..", "shared", "data", "kinect2-pathological")
HEIGHT, RESAMPLE_DT = 1.70, 1 / 24


def walk_folders(data: str) -> list:
    """The walk folders of the pathological-gait sample under ``data``: those holding ``*_SkeletonData*.csv``."""
    return sorted(f for f in glob.glob(os.path.join(data, "*")) if os.path.isdir(f)
                  and glob.glob(os.path.join(f, "*_SkeletonData*.csv")))


def _steps(capture) -> int | None:
    """Foot contacts (rising edges of the detected stance) of a capture, after the pipeline's clean/calibrate."""
    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean
    from warpgait.capture.stance import detect_stance
    from warpgait.errors import WarpgaitError

    try:
        calibrated, _ = calibrate(clean(capture, dt=RESAMPLE_DT), HEIGHT)
        stance = detect_stance(calibrated)
    except WarpgaitError:
        return None
    return int(sum(np.sum(np.diff(stance[s].astype(int)) == 1) for s in ("left", "right")))


def run_walk(folder: str) -> dict:
    from warpgait.capture.fusion import fuse_captures
    from warpgait.capture.readers import read_capture

    walk = os.path.basename(folder)
    gait = re.sub(r"\d+$", "", walk.split("_", 1)[1])
    files = sorted(glob.glob(os.path.join(folder, f"{walk}_SkeletonData*.csv")),
                   key=lambda p: int(re.search(r"(\d+)\.csv$", p).group(1)))
    t0 = time.perf_counter()
    caps = [read_capture(p) for p in files]
    fused, rep = fuse_captures(caps)
    wall = time.perf_counter() - t0
    d = rep.to_dict()
    short = {os.path.basename(p): f"S{i + 1}" for i, p in enumerate(files)}
    for inp in d["inputs"]:
        inp["file"] = os.path.basename(inp["file"])
        if inp["registered_via"]:
            inp["registered_via"] = os.path.basename(inp["registered_via"])
    for pr in d["pairs"]:
        pr["first"], pr["second"] = os.path.basename(pr["first"]), os.path.basename(pr["second"])
        pr["label"] = f"{short[pr['first']]}-{short[pr['second']]}"
    return {"walk": walk, "gait": gait, "files": [os.path.basename(p) for p in files],
            "duration_s": d["duration_s"], "frames": d["frames"],
            "single_file_duration_s": [float(c.time[-1] - c.time[0]) for c in caps],
            "steps_fused": _steps(fused), "steps_single_max": max((s for s in map(_steps, caps) if s is not None),
                                                                 default=None),
            "noise_before_median_m": d["noise_before_median_m"], "noise_after_median_m": d["noise_after_median_m"],
            "noise_on_grid_median_m": [float(np.nanmedian([v if v is not None else np.nan
                                                           for v in i["noise_on_grid_m"].values()]))
                                       for i in d["inputs"]],
            "fusion_wall_s": wall, "fusion": d}


def _cm(x) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def markdown(rows: list) -> str:
    lines = ["# Six Kinects, one walk: fusion of the pathological-gait sample (`bench/kinect_fusion.py`)", "",
             "Per walk: the six files fused by `warpgait.capture.fusion.fuse_captures` (defaults). Residual: RMS 3-D "
             "landmark distance between two sensors' views where they overlap in time, before → after "
             "registration [cm], for the pairs of the registration chain (all overlapping pairs are in "
             "`kinect_fusion.json`). Noise: median over the 25 landmarks of σ per source frame [mm] — per input "
             "S1…S6, and of the fused capture (same estimator, `warpgait.capture.noise`). Steps: foot contacts "
             "detected in the fused capture (most in any single file).", "",
             "| walk | gait | files | fused duration [s] | frames | steps (single max) | chain residual before → "
             "after [cm] | all pairs after: median / max [cm] | noise S1…S6 [mm] | noise fused [mm] |",
             "|---|---|---:|---:|---:|---:|---|---:|---|---:|"]
    for r in rows:
        d = r["fusion"]
        chain = "; ".join(f"{p['label']} {_cm(p['residual_before_m'])} → {_cm(p['residual_after_m'])}"
                          for p in d["pairs"] if p["in_chain"])
        after = [p["residual_after_m"] for p in d["pairs"]]
        noise = " / ".join("–" if v is None else f"{1000 * v:.1f}" for v in r["noise_before_median_m"])
        steps = "–" if r["steps_fused"] is None else f"{r['steps_fused']} ({r['steps_single_max']})"
        lines.append(f"| {r['walk']} | {r['gait']} | {len(r['files'])} | {r['duration_s']:.2f} | {r['frames']} | "
                     f"{steps} | {chain} | {_cm(float(np.median(after)))} / {_cm(max(after))} | {noise} | "
                     f"{1000 * r['noise_after_median_m']:.1f} |")
    side = ("S1-S2", "S3-S4", "S5-S6")
    before = [p["residual_before_m"] for r in rows for p in r["fusion"]["pairs"] if p["label"] in side]
    after = [p["residual_after_m"] for r in rows for p in r["fusion"]["pairs"]]
    lines += ["", f"Side-by-side pairs (S1-S2, S3-S4, S5-S6) before registration: median "
              f"{_cm(float(np.median(before)))} cm; every overlapping pair after registration: median "
              f"{_cm(float(np.median(after)))} cm, max "
              f"{_cm(max(after))} cm. Fused duration: median "
              f"{float(np.median([r['duration_s'] for r in rows])):.2f} s against "
              f"{float(np.median([max(r['single_file_duration_s']) for r in rows])):.2f} s for the longest single "
              "file.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=DEFAULT_DATA, help="the kinect2-pathological folder")
    ap.add_argument("--out-json", default=os.path.join(HERE, "results", "kinect_fusion.json"))
    ap.add_argument("--out-md", default=os.path.join(HERE, "results", "kinect_fusion.md"))
    args = ap.parse_args(argv)
    folders = walk_folders(args.data)
    if not folders:
        print(f"no walks (*/…_SkeletonData*.csv) under {args.data}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    for f in folders:
        rows.append(run_walk(f))
        r = rows[-1]
        print(f"{r['walk']}: {r['duration_s']:.2f} s, {r['frames']} frames, steps {r['steps_fused']}, noise "
              f"{_cm(r['noise_after_median_m'])} cm", flush=True)
    out = {"benchmark": "kinect_fusion", "data": os.path.relpath(args.data, os.path.join(HERE, "..")),
           "walks": rows, "wall_s": time.perf_counter() - t0,
           "machine": {"python": platform.python_version(), "numpy": np.__version__, "platform": platform.platform()}}
    os.makedirs(os.path.dirname(args.out_json), exist_ok=True)
    with open(args.out_json, "w") as fh:
        json.dump(out, fh, indent=1)
    with open(args.out_md, "w") as fh:
        fh.write(markdown(rows))
    print(f"wrote {args.out_json} and {args.out_md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
