"""Real Kinect v2 files through `warpgait capture`'s pipeline: does each converted controller walk?

For every file of the Kinect v2 pathological-gait sample (shared/data/kinect2-pathological: one subject, 6 gaits
× 2 walks × 6 sensors = 72 files) this runs what `warpgait capture FILE --height 1.70 --mass 65` runs, with its
defaults (resampling 1/24 s, male de Leva table, automatic stance, 6 iterative-learning iterations): read → clean
→ calibrate → personal model → stance → conversion → simulation of the personal model with the converted
controller for the capture's duration + 10 s. A file "walks" when the conversion succeeds and the simulated walk is
not terminated (fall, body contact) within that time; `walks_capture_duration` is the same over the capture's
duration only. Writes bench/results/kinect_pathological.json (per file and per gait), the file the README cites.

    python bench/kinect_pathological.py [--data DIR] [--jobs N] [--out FILE]
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import re
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.join(HERE, "..", "..", "shared", "data", "kinect2-pathological")
HEIGHT, MASS, EXTRA_S, ITERATIONS, RESAMPLE_DT = 1.70, 65.0, 10.0, 6, 1 / 24


def run_file(path: str) -> dict:
    from warpgait import Engine, SimOptions
    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean
    from warpgait.capture.personal import personal_model
    from warpgait.capture.readers import read_capture
    from warpgait.capture.stance import detect_stance
    from warpgait.convert import convert
    from warpgait.errors import WarpgaitError
    from warpgait.gait import walk_summary

    name = os.path.basename(path)
    gait = re.sub(r"\d+$", "", os.path.basename(os.path.dirname(path)).split("_", 1)[1])
    row = {"file": name, "gait": gait}
    t0 = time.perf_counter()
    try:
        calibrated, _ = calibrate(clean(read_capture(path), dt=RESAMPLE_DT), HEIGHT)
        model, _ = personal_model(calibrated, HEIGHT, MASS, "male", name="personal")
        controller, q0, v0, conv = convert(calibrated, model, detect_stance(calibrated), iterations=ITERATIONS)
    except WarpgaitError as e:  # CaptureError included: too few steps, too short
        row.update(converted=False, error=str(e).replace(path, name), walks=False, walks_capture_duration=False,
                   wall_s=round(time.perf_counter() - t0, 1))
        return row
    duration = float(calibrated.time[-1])
    eng = Engine(model, SimOptions(), controller=controller)
    eng.reset(q0, v0)
    eng.set_controller_state(stance=conv["start_stance"], phase=0.0)
    s = walk_summary(eng.simulate(duration + EXTRA_S, record_dt=RESAMPLE_DT))
    t_end = s["termination_time_s"]
    row.update(converted=True, capture_s=round(duration, 3), steps_found=conv["steps"],
               terminated=s["terminated"], termination_reason=s["termination_reason"],
               termination_time_s=None if t_end is None else round(float(t_end), 3),
               walks=not s["terminated"],
               walks_capture_duration=not s["terminated"] or float(t_end) >= duration,
               wall_s=round(time.perf_counter() - t0, 1))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=DEFAULT_DATA, help="the kinect2-pathological folder")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (one file each)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "kinect_pathological.json"))
    args = ap.parse_args(argv)
    files = sorted(glob.glob(os.path.join(args.data, "*", "*.csv")))
    if not files:
        print(f"no *.csv files under {args.data}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(run_file, files):
            rows.append(row)
            print(json.dumps(row), flush=True)
    gaits = {}
    for r in rows:
        g = gaits.setdefault(r["gait"], {"files": 0, "converted": 0, "walks": 0, "walks_capture_duration": 0,
                                         "not_converted": {}})
        g["files"] += 1
        for k in ("converted", "walks", "walks_capture_duration"):
            g[k] += bool(r[k])
        if not r["converted"]:
            why = ("too few steps" if "step(s); need at least" in r["error"] else
                   "the template falls from every step onset" if "falls from every step onset" in r["error"] else
                   "other")
            g["not_converted"][why] = g["not_converted"].get(why, 0) + 1
    abnormal = [r for r in rows if r["gait"] != "normal"]
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=HERE, capture_output=True, text=True).stdout
        except OSError:
            return ""
    commit = git("rev-parse", "HEAD").strip() or None
    modified = [line[3:] for line in git("status", "--porcelain", "--untracked-files=no").splitlines() if line]
    import warp
    out = {
        "bench": "kinect_pathological",
        "what": "warpgait capture's pipeline and defaults on every file; walks = converted and not terminated "
                "within the capture's duration + 10 s",
        "height_m": HEIGHT, "mass_kg": MASS, "extra_seconds": EXTRA_S, "iterations": ITERATIONS,
        "resample_dt": RESAMPLE_DT, "data": os.path.relpath(os.path.abspath(args.data), os.path.join(HERE, "..")),
        "commit": commit, "modified_tracked_files": modified,
        "python": platform.python_version(), "warp": warp.__version__,
        "machine": platform.machine(), "wall_s": round(time.perf_counter() - t0, 1),
        "summary": {"normal": gaits.get("normal"),
                    "abnormal": {"files": len(abnormal), "walks": sum(r["walks"] for r in abnormal),
                                 "walks_capture_duration": sum(r["walks_capture_duration"] for r in abnormal),
                                 "converted": sum(r["converted"] for r in abnormal)},
                    "per_gait": gaits},
        "files": rows,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(json.dumps(out["summary"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
