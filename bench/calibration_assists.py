"""The walk calibration with and without the controller's virtual-force assists (issue 14).

For each capture file, the arguments the converter passes to its first ``calibrate_walk`` are recorded (a hook
on ``warpgait.convert.calibrate_walk`` while ``warpgait capture FILE`` runs), then the calibration runs on them in
three variants and two CMA-ES seeds: ``old`` (the settings without the assists), ``new`` (the assists as two more
free settings) and ``tied`` (the assists proportional to ``blend_legs``: what ``apply_settings`` does).

    python bench/calibration_assists.py ../shared/data/kinect2-pathological/human1_normal1/human1_normal1_SkeletonData3.csv

Prints one line per (file, variant, seed); bench/results/walk_calibration_assists.txt is its committed output.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def recorded_arguments(path: str, height: float, mass: float, out: str) -> tuple:
    """(args, kwargs) of the converter's first calibrate_walk call on ``path``."""
    import warpgait.convert as convert
    from warpgait.cli import main

    saved = {}

    class Recorded(Exception):
        pass

    def hook(*a, **k):
        saved["a"], saved["k"] = a, k
        raise Recorded

    real = convert.calibrate_walk
    convert.calibrate_walk = hook
    try:
        main(["capture", path, "--height", str(height), "--mass", str(mass), "--out", out])
    except Recorded:
        pass
    finally:
        convert.calibrate_walk = real
    if "a" not in saved:
        raise SystemExit(f"{path}: the converter did not calibrate")
    return saved["a"], saved["k"]


def run_variant(variant: str, args, kwargs, seed: int):
    import warpgait.walk_calibration as wc
    from warpgait.controller import SwingClearance

    real_apply = wc.apply_settings
    extra = {"swing_clearance": (0.0, 0.15, 0.0), "gravity_compensation": (0.0, 1.2, 0.0)}

    def apply(template, settings, *a, **k):
        c = real_apply(template, settings, *a, **k)
        if variant == "old":
            c.swing_clearance, c.gravity_compensation = SwingClearance(), 0.0
        elif variant == "new":
            h = float(settings["swing_clearance"])
            g = {k: v for k, v in wc.ASSIST_AT_FULL_BLEND.items() if k not in ("height", "gravity_compensation")}
            c.swing_clearance = SwingClearance(height=h, **g) if h > 0 else SwingClearance()
            c.gravity_compensation = float(settings["gravity_compensation"])
        return c

    wc.apply_settings = apply
    if variant == "new":
        wc.SETTINGS.update(extra)
    try:
        return wc.calibrate_walk(*args, **dict(kwargs, seed=seed))
    finally:
        wc.apply_settings = real_apply
        for k in extra:
            wc.SETTINGS.pop(k, None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--height", type=float, default=1.70)
    ap.add_argument("--mass", type=float, default=65.0)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--scratch", default="/tmp/calibration_assists")
    a = ap.parse_args(argv)
    for path in a.files:
        args, kwargs = recorded_arguments(path, a.height, a.mass, a.scratch)
        for variant in ("old", "new", "tied"):
            for seed in (int(s) for s in a.seeds.split(",")):
                t = time.time()
                r = run_variant(variant, args, kwargs, seed)
                print(path.rsplit("/", 1)[-1], variant, seed, "walks", r.walks, "obj %.3f" % r.objective,
                      "mean %.3f" % np.mean(list(r.tracking_rms_rad.values())), "surv %.1f" % r.survived_s,
                      "gens", r.generations, "%.0f s" % (time.time() - t), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
