"""How the canonical walk's adjustments to Cartwheel's fWalk were found (reproducible, CPU, ~20-40 minutes).

fWalk was written for Cartwheel's bipV2 character; warpgait's standard model has other segment lengths and mass
distribution (de Leva), so the fWalk numbers alone fall within a second. This script searches 16 adjustments
(offsets and scales of fWalk's trajectories, balance-feedback gains, step duration, pelvis lean, hip and knee gain
factors — ``warpgait.walks.ADJUSTMENT_NAMES``) with CMA-ES, each candidate walking 12 s in 6 conditions at once
(nominal; 200 N lateral, 300 N forward and 300 N backward pushes at the trunk every 4 s; +9.5 kg on the trunk;
every segment mass ×U[0.8, 1.2]) for the 1.75 m / 70 kg standard model, plus a 1.55 m / 50 kg and a
1.95 m / 100 kg model walking undisturbed; the cost is minus the survival time (weights 0.6, 0.2, 0.2) plus
penalties on speed (1.15 m/s wanted), final heading, lateral drift and step time (0.5 s wanted). Every walk
starts from ``walks.crude_start``.

    python bench/tune_walk.py --generations 120 --out tuned.json

The result is printed as the ``ADJUSTMENTS`` dictionary of ``warpgait/walks.py``.
"""

import argparse
import json
import sys
import time

import numpy as np


def evaluate(params, seconds=12.0):
    from warpgait import standard_human

    costs = np.zeros(len(params))
    for height, mass, weight in ((1.75, 70.0, 0.6), (1.55, 50.0, 0.2), (1.95, 100.0, 0.2)):
        costs += weight * _evaluate_body(params, standard_human(height, mass), seconds, full=height == 1.75)
    return costs


def _evaluate_body(params, model, seconds, full):
    from warpgait import Engine, SimOptions
    from warpgait.gait import heading_angles
    from warpgait.model import mass_varied_population
    from warpgait.walks import ADJUSTMENT_NAMES, canonical_walk, crude_start

    varied = mass_varied_population(model, 1, 0.2, seed=0)[0]
    conditions = [model, model, model, model, model.with_added_mass("trunk", 9.5), varied] if full else [model]
    K = len(conditions)
    controllers = [canonical_walk(dict(zip(ADJUSTMENT_NAMES, p))) for p in params for _ in range(K)]
    eng = Engine(conditions * len(params), SimOptions(), device="cpu", controller=controllers)
    eng.reset(*crude_start(model))
    W, B, dt = len(controllers), len(model.bodies), eng.options.dt
    trunk = model.index("trunk")
    pushes = {1: (200.0, 0, 0), 2: (0, 0, 300.0), 3: (0, 0, -300.0)}
    n = int(round(0.05 / dt))
    for i in range(int(round(seconds / dt)) // n):
        t = i * n * dt
        f = np.zeros((W, B, 3))
        if any(p <= t < p + 0.2 - 1e-9 for p in (3.0, 7.0, 11.0)):
            for w in range(W):
                if w % K in pushes:
                    f[w, trunk] = pushes[w % K]
        eng.set_body_wrench(f)
        eng.step(n)
    st = eng.controller_status()
    q = eng.qpos
    costs = []
    for i in range(len(params)):
        total = 0.0
        for k in range(K):
            w = i * K + k
            c = -(st["termination_time"][w] or seconds)
            if st["terminated"][w] is None:
                c += (10 * abs(q[w, 2] / seconds - 1.15) + 0.2 * abs(np.degrees(heading_angles(q[w, 3:7])))
                      + 0.5 * abs(q[w, 0]) + 4 * abs(seconds / max(st["steps"][w], 1) - 0.5))
            total += c
        costs.append(total / K)
    return np.array(costs)


def main(argv=None):
    import cma

    from warpgait.walks import ADJUSTMENT_BOUNDS, ADJUSTMENT_NAMES, ADJUSTMENTS

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--generations", type=int, default=120)
    p.add_argument("--popsize", type=int, default=16)
    p.add_argument("--seed", type=int, default=2)
    p.add_argument("--start", choices=("fwalk", "current"), default="current",
                   help="start from fWalk's values (no adjustment) or from the current ADJUSTMENTS")
    p.add_argument("--out", default="tuned_walk.json")
    args = p.parse_args(argv)
    lo = np.array([ADJUSTMENT_BOUNDS[n][0] for n in ADJUSTMENT_NAMES])
    hi = np.array([ADJUSTMENT_BOUNDS[n][1] for n in ADJUSTMENT_NAMES])
    neutral = {n: (1.0 if n.endswith(("scale", "gain")) else 0.0) for n in ADJUSTMENT_NAMES}
    neutral.update(cd=-0.55, cv=-0.55, cd_coronal=0.55, cv_coronal=0.30, duration=0.5)
    x0 = np.array([(ADJUSTMENTS if args.start == "current" else neutral)[n] for n in ADJUSTMENT_NAMES])
    es = cma.CMAEvolutionStrategy(np.clip((x0 - lo) / (hi - lo), 0.02, 0.98), 0.12,
                                  {"popsize": args.popsize, "bounds": [0, 1], "seed": args.seed, "verbose": -9})
    best, t0 = (np.inf, x0), time.time()
    for gen in range(args.generations):
        U = es.ask()
        X = [lo + np.clip(u, 0, 1) * (hi - lo) for u in U]
        F = evaluate(X)
        es.tell(U, F.tolist())
        if F.min() < best[0]:
            best = (float(F.min()), X[int(np.argmin(F))])
        print(f"generation {gen}: best {F.min():.3f}, median {np.median(F):.3f}, all-time {best[0]:.3f} "
              f"({time.time() - t0:.0f} s)", flush=True)
        with open(args.out, "w") as f:
            json.dump({"cost": best[0], "adjustments": dict(zip(ADJUSTMENT_NAMES, map(float, best[1])))}, f, indent=1)
    print("ADJUSTMENTS =", json.dumps(dict(zip(ADJUSTMENT_NAMES, [round(float(v), 4) for v in best[1]])), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
