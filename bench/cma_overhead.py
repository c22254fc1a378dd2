"""CMA-ES's own time per generation (ask + tell, no evaluation) at the identification's dimension, the fit's
strategy (:class:`warpgait.optimize.BoxedStrategy`: pycma without bounds, the box [0, 1]^n applied to the whole
population at once) against pycma with ``bounds = [0, 1]`` (what the fits ran before), in the same process on the
same seeded samples, and that both draw the same candidates bit for bit. Writes
``bench/results/cma_overhead.json``.

    python bench/cma_overhead.py [--popsizes 20,256,4096] [--dim 60] [--generations 5]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--popsizes", default="20,256,4096")
    p.add_argument("--dim", type=int, default=60, help="parameters (a full fit: 15 bodies × mass and 3 inertias)")
    p.add_argument("--generations", type=int, default=5, help="timed generations per strategy (after one untimed)")
    p.add_argument("--out", default="bench/results/cma_overhead.json")
    args = p.parse_args(argv)
    import cma
    import numpy as np

    from warpgait.optimize import BoxedStrategy, CMAConfig, _Randn
    from warpgait.runfolder import atomic_write_json

    cfg = CMAConfig(generations=10_000)
    x0 = np.full(args.dim, 0.5)
    target = np.random.default_rng(0).uniform(0.2, 0.8, args.dim)

    def pycma_bounded(lam):
        opts = {"bounds": [0.0, 1.0], "popsize": lam, "randn": _Randn(np.random.default_rng(1)), "seed": np.nan,
                "verbose": -9, "tolfun": cfg.tolfun, "tolx": cfg.tolx, "maxiter": cfg.generations, "verb_disp": 0,
                "verb_log": 0, "verb_filenameprefix": "", "CMA_diagonal": False}
        return cma.CMAEvolutionStrategy(x0.tolist(), 0.03, opts)

    rows = []
    for lam in (int(s) for s in args.popsizes.split(",")):
        ours = BoxedStrategy(x0, 0.03, lam, np.random.default_rng(1), cfg)
        theirs = pycma_bounded(lam)
        t_ours, t_theirs, same = [], [], True
        for g in range(args.generations + 1):
            t = time.perf_counter()
            X = ours.ask()
            f = ((X - target) ** 2).sum(axis=1)  # (the same losses to both: the same candidates)
            ours.tell(f)
            t_ours.append(time.perf_counter() - t)
            t = time.perf_counter()
            Xp = np.asarray(theirs.ask())
            theirs.tell(list(Xp), ((Xp - target) ** 2).sum(axis=1).tolist())
            t_theirs.append(time.perf_counter() - t)
            same = same and bool(np.array_equal(X, Xp))
        a, b = float(np.median(t_ours[1:])), float(np.median(t_theirs[1:]))
        rows.append({"popsize": lam, "dim": args.dim, "ask_tell_s": a, "ask_tell_s_pycma_bounds": b,
                     "speedup": b / a, "same_candidates": same, "generations_timed": args.generations})
        print(f"λ {lam:5d}: {a * 1e3:7.1f} ms a generation (pycma with bounds {b * 1e3:7.1f} ms, {b / a:4.1f}×), "
              f"same candidates: {same}", flush=True)
    atomic_write_json(Path(args.out), {
        "bench": "cma_overhead", "what": __doc__.split("\n\n")[0].replace("\n", " "),
        "python": sys.version.split()[0], "cma": cma.__version__, "numpy": np.__version__,
        "machine": platform.machine(), "processor": platform.processor() or None, "rows": rows})
    return 0 if all(r["same_candidates"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
