"""What the walk calibration aims at: the segment-wise 2 Hz joint angles (the default) or the tracking reference
(whole-skeleton IK with the noise-adaptive filter, what ``tracking_rms_rad`` is measured against)?

Each file of the Kinect v2 pathological-gait sample is converted twice with `warpgait capture`'s defaults (as
bench/kinect_pathological.py does), once per aim, and the final walk's tracking RMS against the reference is
compared. The aim is switched by handing the calibration the reference angles in place of the segment-wise ones;
the starts, the iterative learning and the measure are the same.

    python bench/calibration_objective.py FILE [FILE ...] [--data DIR] [--out bench/results/calibration_objective.json]

FILE: paths relative to the data folder (e.g. human1_normal1/human1_normal1_SkeletonData3.csv). Adds one row per
conversion to the results file (rewritten after each) and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def convert_aimed(path: str, aim: str) -> dict:
    import warpgait.convert as conversion
    from kinect_pathological import HEIGHT, ITERATIONS, MASS, RESAMPLE_DT
    from warpgait.capture.motion import capture_qpos
    from warpgait.prepare import prepare_capture

    prepared = prepare_capture(path, HEIGHT, MASS, "male", dt=RESAMPLE_DT, min_contacts=0)
    capture, model = prepared.calibrated, prepared.model
    calibrate = conversion.calibrate_walk
    if aim == "reference":
        reference = capture_qpos(capture, model, cutoff=None, ik=True, denoise=True)

        def aimed(*args, **kw):  # the 8th argument: the captured joint coordinates the objective compares with
            args = list(args)
            args[7] = reference
            return calibrate(*args, **kw)

        conversion.calibrate_walk = aimed
    try:
        t = time.perf_counter()
        _, _, _, report = conversion.convert(capture, model, prepared.stance, iterations=ITERATIONS,
                                             calibration_generations=20)
    finally:
        conversion.calibrate_walk = calibrate
    track = report["tracking_rms_rad"]
    return {"aim": aim, "wall_s": round(time.perf_counter() - t, 1),
            "tracking_rms_rad": {k: round(v, 4) for k, v in track.items()},
            "tracking_rms_mean_rad": round(float(np.mean(list(track.values()))), 4),
            "tracking_rms_segments_lowpass_mean_rad": round(float(np.mean(list(
                report["tracking_rms_rad_segments_lowpass"].values()))), 4),
            "calibration_objective": report["calibration"] and report["calibration"]["objective"]}


def main(argv=None) -> int:
    from kinect_pathological import DEFAULT_DATA

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--data", default=DEFAULT_DATA)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "calibration_objective.json"))
    args = ap.parse_args(argv)
    from warpgait.runfolder import atomic_write_json

    missing = [f for f in args.files if not os.path.exists(os.path.join(args.data, f))]
    if missing:
        print(f"{os.path.join(args.data, missing[0])}: no such file", file=sys.stderr)
        return 2
    out = json.load(open(args.out)) if os.path.exists(args.out) else {"what": __doc__.split("\n\n")[0], "rows": []}
    for f in args.files:
        for aim in ("segments", "reference"):
            row = {"file": f, "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE,
                                                      capture_output=True, text=True).stdout.strip(),
                   **convert_aimed(os.path.join(args.data, f), aim)}
            print(json.dumps(row), flush=True)
            out["rows"].append(row)
            atomic_write_json(args.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
