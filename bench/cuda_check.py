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


def consistency(device: str) -> float:
    from warpgait import Engine, SimOptions, standard_human, standing_qpos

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
    out = []
    for dev in ("cpu", device):
        eng = Engine(models, SimOptions(), device=dev)
        eng.reset(standing_qpos(base, 0.02))
        eng.set_pd(1000.0, 100.0)
        out.append(eng.simulate(0.5).qpos)
    return float(np.abs(out[0] - out[1]).max())


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--json")
    args = p.parse_args(argv)
    from warpgait.bench import bench_engine

    t = time.time()
    result = {"cpu_vs_cuda_max_qpos_diff": consistency(args.device)}
    print("max |qpos cpu - cuda| after 0.5 s, 8 worlds:", result["cpu_vs_cuda_max_qpos_diff"], flush=True)
    try:
        import mujoco  # noqa: F401
        peer = True
    except ImportError:
        peer = False
    result["cpu"] = bench_engine((1, 20, 256), device="cpu", peer=peer)
    for r in result["cpu"]:
        print("cpu", r, flush=True)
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
