"""float32 against float64 (``WARPGAIT_PRECISION``): the 4 s twin walk and its loss in both precisions.

Each precision runs in its own process (the precision is fixed at import). Workload: the canonical walk of the
standard 1.75 m / 70 kg model from its limit-cycle state, dt 1/1200 s, 4 s, recorded at 24 Hz; a population of
16 worlds with segment masses varied by ±20 % (seed 0), each scored by the default loss against the float64 walk
of the unvaried model. Reported: the largest |Δ| of root position, joint coordinates and COM over the walk
between the precisions (world 0 = the unvaried model), whether any world terminated in one precision and not
the other, and the relative loss differences; plus the wall time of one batched 16-world evaluation in each
precision (same machine, one after the other; the second of two evaluations, after compilation).

    python bench/precision.py [--device cpu] [--json bench/results/precision_cpu.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _worker(out: str, device: str) -> None:
    import numpy as np

    from warpgait import standard_human
    from warpgait.engine import Engine, SimOptions
    from warpgait.kernels.types import PRECISION
    from warpgait.loss import DeviceLoss, LossConfig, Target
    from warpgait.model import mass_varied_population
    from warpgait.walks import canonical_walk, walk_initial_state

    base = standard_human()
    ctrl = canonical_walk()
    opts = SimOptions(dt=1 / 1200)
    q0, v0 = walk_initial_state(base, ctrl, options=opts)
    models = [base] + mass_varied_population(base, 15, 0.2, seed=0)
    eng = Engine(models, opts, device=device, controller=ctrl)
    eng.reset(q0, v0)
    rec = eng.to_recording(eng.simulate_on_device(4.0, 1 / 24), 1 / 24)
    target_file = Path(out).with_name("target64.npz")
    if PRECISION == "float64":
        Target.from_recording(rec.world(0)).save_npz(target_file)
    target = Target.load_npz(target_file)
    loss = DeviceLoss(eng, [target] * len(models), LossConfig(), 1 / 24)
    for _ in range(2):  # the first evaluation compiles the loss kernels; the second is timed
        t = time.perf_counter()
        eng.reset(q0, v0)
        d = eng.simulate_on_device(4.0, 1 / 24)
        total, _terms, fell = loss(d)
        wall = time.perf_counter() - t
    np.savez(out, qpos=rec.qpos.astype(np.float64), com=rec.com_pos.astype(np.float64), total=total.astype(np.float64),
             fell=fell, wall=wall, terminated=np.array([s is not None for s in eng.controller_status()["terminated"]]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--json")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        _worker(args.worker, args.device)
        return 0
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for prec in ("float64", "float32"):  # float64 first: it writes the target
            out = str(Path(tmp) / f"{prec}.npz")
            env = dict(os.environ, WARPGAIT_PRECISION=prec, OMP_NUM_THREADS="1")
            subprocess.run([sys.executable, __file__, "--worker", out, "--device", args.device], env=env, check=True)
            runs[prec] = dict(np.load(out))
    a, b = runs["float64"], runs["float32"]
    root = np.abs(a["qpos"][..., :3] - b["qpos"][..., :3]).max(axis=(1, 2))
    joints = np.abs(a["qpos"][..., 7:] - b["qpos"][..., 7:]).max(axis=(1, 2))
    com = np.abs(a["com"] - b["com"]).max(axis=(1, 2))
    rel = np.abs(a["total"] - b["total"]) / np.maximum(np.abs(a["total"]), 1e-12)
    result = {
        "device": args.device, "workload": "canonical walk, 4 s, dt 1/1200, 16 worlds (world 0 the standard model, "
                                           "15 with masses ±20 %), default loss against the float64 walk of world 0",
        "root_position_max_abs_diff_m": {"world0": float(root[0]), "all_worlds_max": float(root.max())},
        "joint_coordinate_max_abs_diff": {"world0": float(joints[0]), "all_worlds_max": float(joints.max())},
        "com_max_abs_diff_m": {"world0": float(com[0]), "all_worlds_max": float(com.max())},
        "terminated_differs": int(np.sum(a["terminated"] != b["terminated"])),
        "loss_float64": a["total"].tolist(), "loss_float32": b["total"].tolist(),
        "loss_relative_diff_max": float(rel.max()), "loss_relative_diff_median": float(np.median(rel)),
        "loss_ranking_same": bool(np.array_equal(np.argsort(a["total"]), np.argsort(b["total"]))),
        "wall_s_16_worlds": {"float64": float(a["wall"]), "float32": float(b["wall"])},
    }
    print(json.dumps({k: v for k, v in result.items() if not k.startswith("loss_float")}, indent=1))
    if args.json:
        from warpgait.runfolder import atomic_write_json

        atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
