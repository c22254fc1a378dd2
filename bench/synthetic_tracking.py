"""How closely does a converted walk follow the *true* joint angles, where they are known?

On real Kinect files the tracking RMS is measured against one sensor's angles, which are themselves ≥ 0.17–0.30
rad off (``bench/tracking_floor.py``). Here the capture is synthetic: a walk simulated by warpgait with a known
controller (the canonical walk, or one changed into a gait unlike it) watched by a synthetic Kinect
(:func:`warpgait.capture.synthetic.synthetic_kinect`, noise σ, 2× at the ankles and feet), then taken through the
capture pipeline and the converter exactly as ``warpgait capture`` does (clean 1/24 s → calibrate at the
generating body's height → personal model from the tables and its mass → automatic stance → the Foot landmark's
location from the flat-foot frames (``calibrate_foot_landmark``) → ``convert`` with its
defaults: 20 calibration generations, 6 iterative-learning iterations — the Kinect bench's). The converted walk is
simulated from its start frame through the capture's end and compared with the generating walk's own joint angles
at the same times (``warpgait.capture.agreement.joint_rms``; hips: geodesic angle of the ball joint), beside the
report's tracking against the captured reference angles (``tracking_rms_rad``).

Generating walks (each 6 s from the controller's own limit-cycle start; one that falls is reported and skipped):

* ``canonical`` — the template itself (the converter's best case);
* ``trendelenburg`` — a pelvis drop toward the swing side and a trunk lean over the stance leg, made by the
  controller itself (a root roll and a spine lean trajectory; ``tests/test_walk_calibration.py``'s);
* ``small_person`` — the canonical walk on a 1.60 m, 55 kg body;
* ``stiff_knee`` — the swing knee flexing 0.2 rad less (a stiff-legged gait), a slower step (+10 %; 0.35 rad and
  +15 % falls).

    python bench/synthetic_tracking.py [--noise 0,0.015] [--walks canonical,...] [--json FILE]

Writes bench/results/synthetic_tracking.json (rewritten after each unit) and prints one line per unit.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
WALKS = ("canonical", "trendelenburg", "small_person", "stiff_knee")
SECONDS = 6.0


def generating_walk(kind: str):
    """(model, controller, height [m], mass [kg]) of one generating walk (module docstring)."""
    from warpgait import standard_human
    from warpgait.controller import Component
    from warpgait.walks import canonical_walk

    height, mass = (1.60, 55.0) if kind == "small_person" else (1.75, 70.0)
    model = standard_human(height, mass)
    c = copy.deepcopy(canonical_walk())
    st = c.states[0]
    if kind == "trendelenburg":
        root = next(t for t in st.trajectories if t.joint == "root")
        root.components.append(Component([0.0, 0.0, 1.0], [[0.0, 0.0], [0.3, 0.06], [0.7, 0.06], [1.0, 0.0]],
                                         reverse_on="right"))
        spine = next(t for t in st.trajectories if t.joint == "spine")
        spine.components[2].knots = [[0.0, 0.0], [0.4, -0.08], [1.0, 0.0]]
    elif kind == "stiff_knee":
        knee = next(t for t in st.trajectories if t.joint == "SWING_knee")
        knee.components[0].offset -= 0.2
        st.duration *= 1.1
    elif kind not in ("canonical", "small_person"):
        raise ValueError(f"unknown walk {kind!r} ({', '.join(WALKS)})")
    c.validate()
    return model, c, height, mass


def run_unit(kind: str, noise: float, seed: int = 3) -> dict:
    from warpgait import Engine, SimOptions
    from warpgait.capture.agreement import joint_axis_rms, joint_rms
    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean
    from warpgait.capture.personal import calibrate_foot_landmark, personal_model
    from warpgait.capture.stance import detect_stance
    from warpgait.capture.synthetic import synthetic_kinect
    from warpgait.convert import convert
    from warpgait.errors import WarpgaitError
    from warpgait.walks import walk_initial_state

    t0 = time.perf_counter()
    row = {"walk": kind, "noise_m": noise, "seed": seed}
    model, controller, height, mass = generating_walk(kind)
    eng = Engine(model, SimOptions(), controller=controller)
    try:
        eng.reset(*walk_initial_state(model, controller))
    except WarpgaitError as e:
        return dict(row, generated=False, note=str(e))
    truth = eng.simulate(SECONDS, record_dt=1 / 120)
    if truth.terminated[0].any():
        return dict(row, generated=False, note="the generating walk falls within 6 s")
    cap = synthetic_kinect(model, truth.time[0], truth.body_pos[0], truth.body_quat[0], noise=noise, seed=seed)
    cleaned = clean(cap)
    calibrated, _ = calibrate(cleaned, height)
    personal, _ = personal_model(calibrated, height, mass)
    stance = detect_stance(calibrated)
    personal, foot = calibrate_foot_landmark(personal, calibrated, stance)  # as prepare_capture does
    try:
        ctrl, q0, v0, rep = convert(calibrated, personal, stance, iterations=6, calibration_generations=20)
    except WarpgaitError as e:
        return dict(row, generated=True, converted=False, error=str(e), wall_s=time.perf_counter() - t0)
    sim_eng = Engine(personal, SimOptions(), controller=ctrl)
    sim_eng.reset(q0, v0)
    sim_eng.set_controller_state(stance=rep["start_stance"], phase=0.0)
    start = rep["start_frame"]
    t_cap = calibrated.time[start:] - calibrated.time[start]
    sim = sim_eng.simulate(float(t_cap[-1]) + 1e-6, record_dt=1 / 120)
    term = np.nonzero(sim.terminated[0])[0]
    t_end = sim.time[0][term[0]] if len(term) else sim.time[0][-1]
    keep = t_cap <= t_end + 1e-9
    sim_q = sim.qpos[0][np.clip(np.round(t_cap[keep] * 120).astype(int), 0, sim.num_frames - 1)]
    true_t = calibrated.time[start:][keep] + cleaned.report["kept"][0]  # the generating walk's clock
    true_q = truth.qpos[0][np.clip(np.round(true_t * 120).astype(int), 0, truth.num_frames - 1)]
    vs_truth = joint_rms(personal.in_dfs_order(), sim_q, true_q)
    by_angle = joint_axis_rms(personal.in_dfs_order(), sim_q, true_q)

    def kinds(d):
        return {j: float(np.mean([d[f"{j}_l"], d[f"{j}_r"]])) for j in ("hip", "knee", "ankle")}

    return dict(row, generated=True, converted=True, walks_capture=not len(term), start_frame=int(start),
                steps=rep["steps"], rescued=rep.get("rescued"), vs_truth_rad=vs_truth, vs_truth_mean_rad=kinds(vs_truth),
                vs_reference_rad=rep["tracking_rms_rad"], vs_reference_mean_rad=kinds(rep["tracking_rms_rad"]),
                vs_truth_by_angle_rad=by_angle, foot_landmark_used=foot["used"],
                step_time_ratio=rep["tracking_step_aligned"]["step_time_ratio"], wall_s=time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--noise", default="0,0.015", help="comma-separated landmark noise σ [m]")
    ap.add_argument("--walks", default=",".join(WALKS))
    ap.add_argument("--json", default=os.path.join(HERE, "results", "synthetic_tracking.json"))
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (one unit each)")
    args = ap.parse_args(argv)
    from concurrent.futures import ProcessPoolExecutor

    from warpgait.runfolder import atomic_write_json

    import subprocess

    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True).stdout.strip()
    t0 = time.perf_counter()
    units = [(kind, float(x)) for kind in args.walks.split(",") for x in args.noise.split(",")]
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(run_unit, *zip(*units)):
            kind, noise = row["walk"], row["noise_m"]
            rows.append(row)
            if row.get("converted"):
                t, r = row["vs_truth_mean_rad"], row["vs_reference_mean_rad"]
                print(f"{kind:14s} noise {noise * 100:.1f} cm: against the true angles hip {t['hip']:.3f} knee "
                      f"{t['knee']:.3f} ankle {t['ankle']:.3f} rad; against the captured reference {r['hip']:.3f} / "
                      f"{r['knee']:.3f} / {r['ankle']:.3f}; steps {row['step_time_ratio']:.2f} x the captured; walks "
                      f"the capture: {row['walks_capture']} ({row['wall_s']:.0f} s)", flush=True)
            else:
                print(f"{kind:14s} noise {noise * 100:.1f} cm: {row.get('note') or row.get('error')}", flush=True)
            atomic_write_json(args.json, {"what": __doc__.split("\n\n")[0], "seconds": SECONDS, "jobs": args.jobs,
                                          "commit": commit, "wall_s": time.perf_counter() - t0, "units": rows})
    print(json.dumps({"units": len(rows)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
