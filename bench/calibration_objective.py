"""What the walk calibration aims at: the segment-wise 2 Hz joint angles (the default), the tracking reference
(whole-skeleton IK with the noise-adaptive filter, what ``tracking_rms_rad`` is measured against), or the default
plus a step-time term (``warpgait.walk_calibration.STEP_TIME_WEIGHT`` 1)?

Each file of the Kinect v2 pathological-gait sample is converted once per variant with `warpgait capture`'s
defaults (as bench/kinect_pathological.py does), and the final walk's tracking RMS against the reference is
compared. "reference" hands the calibration the reference angles in place of the segment-wise ones; "step_time"
adds STEP_TIME_WEIGHT × |simulated / captured step time − 1| to every walking candidate's score. The starts, the
iterative learning and the measure are the same.

    python bench/calibration_objective.py FILE [FILE ...] [--variants segments,reference,step_time] [--data DIR]
        [--out bench/results/calibration_objective.json]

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
    import warpgait.walk_calibration as calibration
    from kinect_pathological import HEIGHT, ITERATIONS, MASS, RESAMPLE_DT
    from warpgait import Engine, SimOptions
    from warpgait.capture.motion import capture_qpos
    from warpgait.prepare import prepare_capture

    prepared = prepare_capture(path, HEIGHT, MASS, "male", dt=RESAMPLE_DT, min_contacts=0)
    capture, model = prepared.calibrated, prepared.model
    calibrate, weight = conversion.calibrate_walk, calibration.STEP_TIME_WEIGHT
    if aim == "step_time":
        calibration.STEP_TIME_WEIGHT = 1.0
    if aim == "reference":
        reference = capture_qpos(capture, model, cutoff=None, ik=True, denoise=True)

        def aimed(*args, **kw):  # the 8th argument: the captured joint coordinates the objective compares with
            args = list(args)
            args[7] = reference
            return calibrate(*args, **kw)

        conversion.calibrate_walk = aimed
    try:
        t = time.perf_counter()
        controller, q0, v0, report = conversion.convert(capture, model, prepared.stance, iterations=ITERATIONS,
                                                        calibration_generations=20)
    finally:
        conversion.calibrate_walk, calibration.STEP_TIME_WEIGHT = calibrate, weight
    wall = time.perf_counter() - t
    engine = Engine(model, SimOptions(), controller=controller)  # the converted walk, for its cadence
    engine.reset(q0, v0)
    engine.set_controller_state(stance=report["start_stance"], phase=0.0)
    rec = engine.simulate(float(capture.time[-1]) + 10.0, record_dt=1 / 240)
    track = report["tracking_rms_rad"]
    return {"aim": aim, "wall_s": round(wall, 1), "captured_step_s": report["step_time_s"],
            "simulated_step_s": calibration.median_step_time(rec), "walks_capture_plus_10_s": not rec.terminated.any(),
            "tracking_rms_rad": {k: round(v, 4) for k, v in track.items()},
            "tracking_rms_mean_rad": round(float(np.mean(list(track.values()))), 4),
            "tracking_rms_segments_lowpass_mean_rad": round(float(np.mean(list(
                report["tracking_rms_rad_segments_lowpass"].values()))), 4),
            "calibration_objective": report["calibration"] and report["calibration"]["objective"]}


def main(argv=None) -> int:
    from kinect_pathological import DEFAULT_DATA

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--variants", default="segments,reference", help="comma-separated: segments, reference, step_time")
    ap.add_argument("--data", default=DEFAULT_DATA)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "calibration_objective.json"))
    args = ap.parse_args(argv)
    from warpgait.runfolder import atomic_write_json

    variants = args.variants.split(",")
    if set(variants) - {"segments", "reference", "step_time"}:
        print(f"--variants: unknown {', '.join(sorted(set(variants) - {'segments', 'reference', 'step_time'}))}",
              file=sys.stderr)
        return 2
    missing = [f for f in args.files if not os.path.exists(os.path.join(args.data, f))]
    if missing:
        print(f"{os.path.join(args.data, missing[0])}: no such file", file=sys.stderr)
        return 2
    out = json.load(open(args.out)) if os.path.exists(args.out) else {"what": __doc__.split("\n\n")[0], "rows": []}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                            text=True).stdout.strip()
    for f in args.files:
        for aim in variants:
            row = {"file": f, "commit": commit, **convert_aimed(os.path.join(args.data, f), aim)}
            print(json.dumps(row), flush=True)
            out["rows"].append(row)
            atomic_write_json(args.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
