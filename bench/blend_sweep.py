"""How far toward the captured leg curves can a converted walk go and still walk? (the converter's calibration
stops near a blend of 0.2: the median ``blend_legs`` of the Kinect bench's calibrations is 0.22)

For each capture: `warpgait capture`'s preparation and the converter up to its walk calibration, which is replaced
by a sweep: the calibration's settings at their template values except the legs' blend toward the captured curves
(``warpgait.walk_calibration.apply_settings``; the assists follow the blend as in the calibration) — all legs'
components alike (``blend``), or the sagittal component and the others apart (``sagittal`` / ``other``) — with the
sagittal feedback ×1 and ×2; every candidate of a capture in one batch from the calibration's own start (its step
onset and state). Per candidate: how long it walks (of 6 s) and its time-aligned tracking RMS over the capture
(hips / knees / ankles, both sides averaged; ``warpgait.walk_calibration.joint_tracking_rms``).

    python bench/blend_sweep.py FILE [FILE ...] [--json bench/results/blend_sweep.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
HEIGHT, MASS, RESAMPLE_DT, SECONDS = 1.70, 65.0, 1 / 24, 6.0
BLENDS = (0.0, 0.25, 0.5, 0.75, 1.0)
SPLIT = [(s, o) for s in (0.5, 0.75, 1.0) for o in (0.0, 0.25, 0.5)]
FEEDBACK = (1.0, 2.0)


def _split_curves(template, template_values, captured_values, sagittal: float, other: float) -> dict:
    """Captured curves moved so that a blend of 1 gives the legs' sagittal components ``sagittal`` and their others
    ``other`` of the way from the template's curves (the arms' and trunk's unchanged)."""
    from warpgait import walk_calibration as W

    out = {}
    for ti, t in enumerate(template.states[0].trajectories):
        vals = np.array(captured_values[ti], float)
        if W._group(t.joint) == "legs":
            sag = W._sagittal_component(t)
            for k in range(vals.shape[1]):
                b = sagittal if k == sag else other
                vals[:, k] = template_values[ti][:, k] + b * (captured_values[ti][:, k] - template_values[ti][:, k])
        out[ti] = vals
    return out


def sweep(path: str) -> dict:
    from warpgait import convert as C
    from warpgait import walk_calibration as W
    from warpgait.engine import Engine
    from warpgait.prepare import prepare_capture

    found = {}

    def instead_of_calibration(model, template, grid, tv, cv, step_time, start, cq, ct, sf, options=None,
                               device="cpu", **_):
        q0, v0, side = start
        defaults = {n: v for n, (_lo, _hi, v) in W.SETTINGS.items()}
        cands = [("blend", b, None, fb) for fb in FEEDBACK for b in BLENDS]
        cands += [("split", s, o, fb) for fb in FEEDBACK for s, o in SPLIT]
        ctrls = []
        for kind, a, b, fb in cands:
            settings = dict(defaults, sagittal_feedback=fb, blend_legs=a if kind == "blend" else 1.0)
            curves = cv if kind == "blend" else _split_curves(template, tv, cv, a, b)
            ctrls.append(W.apply_settings(template, settings, grid, tv, curves, step_time))
        eng = Engine(model, options, device=device, worlds=len(ctrls), controller=ctrls)
        eng.reset(np.repeat(q0[None], len(ctrls), 0), np.repeat(v0[None], len(ctrls), 0))
        eng.set_controller_state(stance=side, phase=0.0)
        rec = eng.simulate(SECONDS, record_dt=1 / 240)
        rows = []
        for w, (kind, a, b, fb) in enumerate(cands):
            term = np.nonzero(rec.terminated[w])[0]
            tr = W.joint_tracking_rms(model, cq, ct, sf, rec, w)
            rows.append({"kind": kind, "blend" if kind == "blend" else "sagittal": a, **({} if b is None else
                         {"other": b}), "sagittal_feedback": fb,
                         "walks_s": float(rec.time[w][term[0]]) if len(term) else SECONDS,
                         "tracking_rad": {j: round(float(np.mean([tr[f"{j}_l"], tr[f"{j}_r"]])), 3)
                                          for j in ("hip", "knee", "ankle")}})
        found["rows"] = rows
        raise StopIteration  # the sweep replaces the calibration: the conversion stops here

    prepared = prepare_capture(path, HEIGHT, MASS, "male", dt=RESAMPLE_DT, min_contacts=0)
    calibrate, C.calibrate_walk = C.calibrate_walk, instead_of_calibration
    try:
        C.convert(prepared.calibrated, prepared.model, prepared.stance)
    except StopIteration:
        pass
    finally:
        C.calibrate_walk = calibrate
    return {"file": os.path.basename(path), "capture_s": float(prepared.calibrated.time[-1]),
            "candidates": found.get("rows")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--json", default=os.path.join(HERE, "results", "blend_sweep.json"))
    args = ap.parse_args(argv)
    from warpgait.errors import WarpgaitError

    t0 = time.perf_counter()
    out = {"bench": "blend_sweep", "seconds": SECONDS, "files": []}
    for f in args.files:
        try:
            r = sweep(f)
        except WarpgaitError as e:  # a bad file: one line naming it (the error does), nothing written
            print(f"bench/blend_sweep.py: error: {e}", file=sys.stderr)
            return 2
        out["files"].append(r)
        for c in r["candidates"] or []:
            t = c["tracking_rad"]
            what = (f"blend {c['blend']:.2f}" if c["kind"] == "blend"
                    else f"sagittal {c['sagittal']:.2f} other {c['other']:.2f}")
            print(f"{r['file']}: {what}, sagittal feedback x{c['sagittal_feedback']:g}: walks {c['walks_s']:.2f} s; "
                  f"tracking {t['hip']:.2f} / {t['knee']:.2f} / {t['ankle']:.2f} rad", flush=True)
    out["wall_s"] = time.perf_counter() - t0
    from warpgait.runfolder import atomic_write_json

    atomic_write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
