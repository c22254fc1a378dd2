"""GPU check and benchmark (run where a CUDA device exists):

1. the same 8-world batch (different masses) standing 0.5 s on CPU and on CUDA: max |qpos_cpu − qpos_cuda|;
2. the engine benchmark on CUDA for N = 20, 256, 4096, 16384 and, as the same-machine peer, MuJoCo C on one
   CPU core (N = 1, 20, 256) and warpgait's CPU backend.

``python bench/cuda_check.py [--json OUT.json]``
"""

import argparse
import json
import sys
import time

import numpy as np


def _batch():
    from warpgait import standard_human

    base = standard_human()
    rng = np.random.default_rng(0)
    models = []
    for _ in range(8):
        m = base.copy()
        for b in m.bodies:
            s = rng.uniform(0.8, 1.2)
            b.mass *= s
            b.inertia = b.inertia * s
        models.append(m)
    return base, models


def standing_run(device: str) -> np.ndarray:
    """qpos (8, F, nq) of 8 worlds with different masses standing 0.5 s (PD hold, ground contact)."""
    from warpgait import Engine, SimOptions, standing_qpos

    base, models = _batch()
    eng = Engine(models, SimOptions(), device=device)
    eng.reset(standing_qpos(base, 0.02))
    eng.set_pd(1000.0, 100.0)
    return eng.simulate(0.5).qpos


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--json")
    p.add_argument("--reference", help="NPZ with 'qpos' of standing_run('cpu') made on a CPU machine")
    p.add_argument("--make-reference", help="write standing_run('cpu') to this NPZ and exit")
    p.add_argument("--no-cpu", action="store_true", help="skip warpgait's CPU backend (Warp without its CPU compiler)")
    args = p.parse_args(argv)
    from warpgait.bench import bench_engine

    if args.make_reference:
        np.savez(args.make_reference, qpos=standing_run("cpu"))
        return 0
    t = time.time()
    result = {}
    if args.reference:
        ref = np.load(args.reference)["qpos"]
        result["cpu_vs_cuda_max_qpos_diff"] = float(np.abs(standing_run(args.device) - ref).max())
        print("max |qpos cpu - cuda| after 0.5 s, 8 worlds:", result["cpu_vs_cuda_max_qpos_diff"], flush=True)
    try:
        import mujoco  # noqa: F401
        peer = True
    except ImportError:
        peer = False
    if not args.no_cpu:
        result["cpu"] = bench_engine((1, 20, 256), device="cpu", peer=peer)
        for r in result["cpu"]:
            print("cpu", r, flush=True)
    elif peer:
        from warpgait.bench import _mujoco_rate
        from warpgait import standard_human, standing_qpos

        model = standard_human()
        result["mujoco_cpu"] = []
        for n in (1, 20, 256):
            rate = _mujoco_rate(model, standing_qpos(model), n, max(240, 24000 // n), 1000.0, 100.0)[0]
            result["mujoco_cpu"].append({"worlds": n, "mujoco_world_steps_per_s": rate})
            print("mujoco cpu", n, rate, flush=True)
    result["cuda"] = bench_engine((20, 256, 4096, 16384), device=args.device, peer=False)
    for r in result["cuda"]:
        print("cuda", r, flush=True)
    result["wall_s"] = time.time() - t
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
