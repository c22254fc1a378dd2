"""How closely do two Kinects agree on the same person's joint angles at the same moment? The floor under the
converted walks' tracking RMS.

The tracking RMS of a converted walk (``warpgait.walk_calibration.joint_tracking_rms``) is measured against the
captured joint angles of one sensor (``warpgait.convert.TRACKING_REFERENCE``: whole-skeleton IK with the
noise-adaptive filter, no fixed low-pass). Those angles have their own error. The pathological-gait sample watches
every moment of a walk with two sensors side by side (files 1 & 2, 3 & 4, 5 & 6 on one clock), so each pair gives
two independent estimates of the same angles: the RMS of their difference is √2 × the error of one sensor's angles
where the two sensors' errors are independent and equally large — a lower bound on the reference's error, since an
error both sensors share (the Kinect's own skeleton model, the foot landmarks' bias) cancels in the difference.

Per walk: the personal model of the fused walk (1.70 m, 65 kg, as ``bench/kinect_pathological.py``), each sensor's
file read, its clock unwrapped with the walk's other files, cleaned (1/24 s), calibrated and turned into the
reference angles on that one model; for each pair of files whose time ranges overlap ≥ 0.5 s, the second file's
angles are interpolated linearly at the first one's frames inside the overlap (ball joints: normalized linear
interpolation of the quaternion, sign-aligned) and the per-joint RMS of the angle difference is taken (ball joints:
geodesic angle; hinges and universal joints: norm of the angle differences, as the tracking RMS). Also, per hip, the
difference of its three anatomical angles (flexion, adduction, axial rotation: the X-Z-Y Cardan angles of
:func:`warpgait.capture.agreement.ball_joint_angles`, the measure a conversion's ``tracking_rms_rad_by_angle``
uses; before 2026-12-24 the converter's decomposition, extrinsic X, Z, Y).

    python bench/tracking_floor.py [--data DIR] [--json FILE]

Writes bench/results/tracking_floor.json and prints the table (per gait group: median over pairs of each joint's
RMS difference, and that / √2, the per-sensor error it implies).
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.join(HERE, "..", "..", "shared", "data", "kinect2-pathological")
HEIGHT, MASS, RESAMPLE_DT, MIN_OVERLAP_S = 1.70, 65.0, 1 / 24, 0.5


def walk_pairs(folder: str) -> dict:
    """{"walk", "gait", "pairs": [per overlapping pair: views, overlap_s, frames, rms_difference_rad {joint},
    hip_components_rms_rad {hip: [flexion, adduction, rotation] RMS [rad]}], "views_left_out"} of one walk
    folder (:func:`warpgait.prepare.sensor_angles`, :func:`warpgait.capture.agreement.view_agreement`)."""
    from warpgait.capture.agreement import BALL_AXES, interpolate_qpos, joint_axis_rms, view_agreement
    from warpgait.capture.fusion import fuse_captures
    from warpgait.capture.readers import read_capture
    from warpgait.prepare import prepare_capture, sensor_angles

    paths = sorted(glob.glob(os.path.join(folder, "*_SkeletonData*.csv")))
    views = [read_capture(p) for p in paths]
    fused, _ = fuse_captures(views)  # the fused walk's personal model (prepared as a Capture: no agreement, done below)
    model = prepare_capture(fused, HEIGHT, MASS, "male", dt=RESAMPLE_DT).model.in_dfs_order()
    angles, left_out = sensor_angles(views, model, HEIGHT, RESAMPLE_DT)
    agreement = view_agreement(model, angles, min_overlap=MIN_OVERLAP_S)
    by_name = {n: (t, q) for n, t, q in angles}
    for p in agreement["pairs"]:
        (ta, qa), (tb, qb) = by_name[p["views"][0]], by_name[p["views"][1]]
        sel = (ta >= max(ta[0], tb[0])) & (ta <= min(ta[-1], tb[-1]))
        qb_at = interpolate_qpos(model, tb, qb, ta[sel])
        by_angle = joint_axis_rms(model, qa[sel], qb_at, ("hip_l", "hip_r"))
        p["hip_components_rms_rad"] = {h: [by_angle[h][n] for n in BALL_AXES] for h in ("hip_l", "hip_r")}
        p["views"] = [os.path.basename(v) for v in p["views"]]
    walk = os.path.basename(folder)
    return {"walk": walk, "gait": re.sub(r"\d+$", "", walk.split("_", 1)[1]), "pairs": agreement["pairs"],
            "views_left_out": left_out}


def summarize(rows: list) -> dict:
    """Per group (normal, abnormal, all): the median over pairs of each joint's RMS difference [rad] (hips, knees,
    ankles: both sides pooled) and of the hips' components."""
    groups = {"normal": [r for r in rows if r["gait"] == "normal"],
              "abnormal": [r for r in rows if r["gait"] != "normal"], "all": rows}
    out = {}
    for g, rs in groups.items():
        pairs = [p for r in rs for p in r["pairs"]]
        if not pairs:
            continue
        med = {j: float(np.median([p["rms_difference_rad"][f"{j}_{s}"] for p in pairs for s in "lr"]))
               for j in ("hip", "knee", "ankle")}
        comp = np.median([p["hip_components_rms_rad"][h] for p in pairs for h in ("hip_l", "hip_r")], axis=0)
        out[g] = {"pairs": len(pairs), "median_rms_difference_rad": med,
                  "implied_per_sensor_rad": {j: v / np.sqrt(2) for j, v in med.items()},
                  "hip_components_median_rad": dict(zip(("flexion", "adduction", "rotation"), map(float, comp)))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=DEFAULT_DATA)
    ap.add_argument("--json", default=os.path.join(HERE, "results", "tracking_floor.json"))
    args = ap.parse_args(argv)
    from kinect_fusion import walk_folders

    folders = walk_folders(args.data)
    if not folders:
        print(f"no walks (*/…_SkeletonData*.csv) under {args.data}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    for f in folders:
        rows.append(walk_pairs(f))
        for p in rows[-1]["pairs"]:
            r = p["rms_difference_rad"]
            print(f"{rows[-1]['walk']:24s} {p['views'][0][-5:-4]}&{p['views'][1][-5:-4]} {p['overlap_s']:4.1f} s  "
                  + "  ".join(f"{j} {r[j]:.2f}" for j in r), flush=True)
    summary = summarize(rows)
    for g, s in summary.items():
        m, c = s["median_rms_difference_rad"], s["hip_components_median_rad"]
        print(f"{g:9s} {s['pairs']:3d} pairs: difference hip {m['hip']:.3f} knee {m['knee']:.3f} ankle "
              f"{m['ankle']:.3f} rad (per sensor /√2: {m['hip'] / 2 ** .5:.3f} / {m['knee'] / 2 ** .5:.3f} / "
              f"{m['ankle'] / 2 ** .5:.3f}); hip flexion {c['flexion']:.3f}, adduction {c['adduction']:.3f}, "
              f"rotation {c['rotation']:.3f}")
    result = {"what": __doc__.split("\n\n")[0], "height_m": HEIGHT, "mass_kg": MASS, "resample_dt_s": RESAMPLE_DT,
              "min_overlap_s": MIN_OVERLAP_S, "wall_s": time.perf_counter() - t0, "summary": summary, "walks": rows}
    from warpgait.runfolder import atomic_write_json

    atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
