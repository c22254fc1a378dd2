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
    from warpgait.model import mass_varied_population

    base = standard_human()
    models = mass_varied_population(base, 8, 0.2, seed=0)
    return base, models


def standing_run(device: str, schedule: str = "auto") -> np.ndarray:
    """qpos (8, F, nq) of 8 worlds with different masses standing 0.5 s (PD hold, ground contact)."""
    from warpgait import Engine, SimOptions, standing_qpos

    base, models = _batch()
    eng = Engine(models, SimOptions(), device=device, schedule=schedule)
    eng.reset(standing_qpos(base, 0.02))
    eng.set_pd(1000.0, 100.0)
    return eng.simulate(0.5).qpos


def walk_run(device: str, seconds: float = 2.0, schedule: str = "auto", state_dir: str | None = None) -> np.ndarray:
    """qpos (4, F, nq) of the canonical walk for 4 mass-varied worlds (``schedule``: the engine's kernel schedule)."""
    from warpgait import Engine, SimOptions, standard_human
    from warpgait.model import mass_varied_population
    from warpgait.walks import canonical_walk

    base = standard_human()
    c = canonical_walk()
    q0, v0 = _walk_state(base, c, state_dir)
    eng = Engine(mass_varied_population(base, 4, 0.2, seed=1), SimOptions(), device=device, controller=c,
                 schedule=schedule)
    eng.reset(q0, v0)
    return eng.simulate(seconds).qpos


def _walk_state(base, c, state_dir=None):
    """The walk's initial state: ``walk_state.npz`` in ``state_dir`` (beside the reference, made on the CPU machine,
    so that both machines start from the same bits), else computed."""
    import os

    from warpgait.walks import walk_initial_state

    path = os.path.join(state_dir or os.path.join(os.path.dirname(__file__), "..", ".device", "b"), "walk_state.npz")
    if os.path.exists(path):
        z = np.load(path)
        return z["q0"], z["v0"]
    return walk_initial_state(base, c)


def walk_checks(device: str) -> dict:
    """30 s canonical walk and the 20-world ±20 % mass batch for 20 s on ``device``."""
    from warpgait import Engine, SimOptions, standard_human
    from warpgait.gait import walk_summary
    from warpgait.model import mass_varied_population
    from warpgait.walks import canonical_walk

    base = standard_human()
    c = canonical_walk()
    q0, v0 = _walk_state(base, c)
    eng = Engine(base, SimOptions(), device=device, controller=c)
    eng.reset(q0, v0)
    out = {"walk_30s": walk_summary(eng.simulate(30.0))}
    eng = Engine(mass_varied_population(base, 20, 0.2, seed=42), SimOptions(), device=device, controller=c)
    eng.reset(q0, v0)
    rec = eng.simulate(20.0)
    out["mass_varied_20_worlds_terminated"] = sum(walk_summary(rec, world=w)["terminated"] for w in range(20))
    return out


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--json")
    p.add_argument("--reference", help="NPZ with 'qpos' of standing_run('cpu') made on a CPU machine")
    p.add_argument("--make-reference", help="write standing_run('cpu') to this NPZ and exit")
    p.add_argument("--no-cpu", action="store_true", help="skip warpgait's CPU backend (Warp without its CPU compiler)")
    p.add_argument("--walk-only", action="store_true", help="only the walking checks and the walk benchmark")
    p.add_argument("--schedule", default="auto", help="the engine's kernel schedule for the CPU-vs-CUDA comparisons")
    p.add_argument("--agreement-only", action="store_true",
                   help="only the CPU-vs-CUDA comparisons against --reference (float32 when WARPGAIT_PRECISION is)")
    args = p.parse_args(argv)
    from warpgait.bench import bench_engine

    if args.make_reference:
        from warpgait import standard_human
        from warpgait.walks import canonical_walk, walk_initial_state
        import os

        os.makedirs(os.path.dirname(os.path.abspath(args.make_reference)), exist_ok=True)
        q0, v0 = walk_initial_state(standard_human(), canonical_walk())
        np.savez(os.path.join(os.path.dirname(args.make_reference), "walk_state.npz"), q0=q0, v0=v0)
        np.savez(args.make_reference, qpos=standing_run("cpu"), walk_qpos=walk_run("cpu"))
        return 0
    t = time.time()
    result = {}
    def save():
        if args.json:
            with open(args.json, "w") as f:
                json.dump(result, f, indent=1)

    if args.reference:
        import os

        from warpgait.kernels.types import FAST_MATH, PRECISION
        from warpgait.device import init_warp
        from warpgait.engine import resolve_schedule

        ref = np.load(args.reference)
        result["schedule"] = args.schedule
        result["precision"] = PRECISION
        result["fast_math"] = FAST_MATH
        result["resolved_schedule_4_worlds"] = resolve_schedule(args.schedule, init_warp().get_device(args.device), 4)
        if not args.walk_only:
            result["cpu_vs_cuda_max_qpos_diff"] = float(np.abs(standing_run(args.device, args.schedule)
                                                               - ref["qpos"]).max())
            print("max |qpos cpu - cuda| after 0.5 s, 8 worlds:", result["cpu_vs_cuda_max_qpos_diff"], flush=True)
        walk = walk_run(args.device, schedule=args.schedule, state_dir=os.path.dirname(os.path.abspath(args.reference)))
        result["walk_cpu_vs_cuda_max_qpos_diff"] = float(np.abs(walk - ref["walk_qpos"]).max())
        result["walk_cpu_vs_cuda_max_pelvis_diff_m"] = float(np.abs(walk[:, :, :3] - ref["walk_qpos"][:, :, :3]).max())
        print("walk, 4 worlds, 2 s: max |qpos cpu - cuda|", result["walk_cpu_vs_cuda_max_qpos_diff"], flush=True)
    save()
    if args.agreement_only:
        return 0
    result["walk"] = walk_checks(args.device)
    print("walk on", args.device, result["walk"], flush=True)
    save()
    if args.walk_only:
        from warpgait import standard_human
        from warpgait.bench import bench_walk
        from warpgait.walks import canonical_walk

        state = _walk_state(standard_human(), canonical_walk())
        result["cuda_walk"] = bench_walk((20, 256, 4096), device=args.device, peer=False, initial_state=state)
        for r in result["cuda_walk"]:
            print("cuda walk", r, flush=True)
        result["wall_s"] = time.time() - t
        save()
        return 0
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
            rate, valid = _mujoco_rate(model, standing_qpos(model), n, max(240, 24000 // n), 1000.0, 100.0)
            result["mujoco_cpu"].append({"worlds": n, "mujoco_world_steps_per_s": rate, **valid})
            print("mujoco cpu", n, rate, "peer valid" if valid["mujoco_valid"] else valid["mujoco_problems"],
                  flush=True)
            if not valid["mujoco_valid"]:
                save()
                raise SystemExit(f"MuJoCo peer invalid at {n} worlds: {'; '.join(valid['mujoco_problems'])}")
    result["cuda"] = bench_engine((20, 256, 4096, 16384), device=args.device, peer=False)
    for r in result["cuda"]:
        print("cuda", r, flush=True)
    from warpgait import standard_human
    from warpgait.bench import bench_walk
    from warpgait.walks import canonical_walk

    result["cuda_walk"] = bench_walk((20, 256, 4096), device=args.device, peer=False,
                                     initial_state=_walk_state(standard_human(), canonical_walk()))
    for r in result["cuda_walk"]:
        print("cuda walk", r, flush=True)
    result["wall_s"] = time.time() - t
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
