"""One CMA-ES-sized batch scored by ``BodyEvaluator`` on the CPU with its worlds in one engine against split over
threads (one engine per chunk of worlds; Warp releases the GIL during a CPU launch): wall time and the speed-up,
and that the losses are identical. Writes ``bench/results/cpu_threads.json``.

    python bench/cpu_threads.py [--worlds 16,64,198] [--seconds 4] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--worlds", default="16,64,198", help="batch sizes (198: the change fit's 18 replicas × λ 11)")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--threads", type=int, default=None, help="default: the cores this process may use")
    p.add_argument("--out", default="bench/results/cpu_threads.json")
    args = p.parse_args(argv)
    import numpy as np

    from warpgait.device import init_warp
    from warpgait.identify import IdentifyConfig
    from warpgait.params import BodyParameters, ParameterSpec
    from warpgait.population import BodyEvaluator, cpu_threads
    from warpgait.runfolder import atomic_write_json
    from warpgait.standard import standard_human
    from warpgait.twin import make_target, truth_model
    from warpgait.walks import canonical_walk, walk_initial_state

    init_warp()
    threads = args.threads or cpu_threads()
    cfg = IdentifyConfig(duration=args.seconds)
    model, controller = standard_human(1.75, 70.0), canonical_walk()
    q0, v0 = walk_initial_state(model, controller, options=cfg.sim_options())
    target = make_target(model, truth_model(model, [("shank_r", 2.3, None)]), controller, q0, v0, cfg)
    P = BodyParameters(model, ParameterSpec(mass_only=True))
    rows = []
    for n in [int(w) for w in args.worlds.split(",")]:
        X = np.clip(P.x0 + 0.05 * np.random.default_rng(n).standard_normal((n, P.dim)), 0, 1)
        out = {}
        for k in (1, threads):
            ev = BodyEvaluator(P, controller, target, cfg.sim_options(), duration=args.seconds, threads=k)
            ev(X)  # compile, build the engines, load the modules
            t = time.perf_counter()
            out[k] = (ev(X).loss, time.perf_counter() - t)
        same = bool(np.array_equal(out[1][0], out[threads][0]))
        rows.append({"worlds": n, "seconds": args.seconds, "one_engine_s": out[1][1], "threads": threads,
                     "threaded_s": out[threads][1], "speedup": out[1][1] / out[threads][1], "identical": same})
        print(f"{n} worlds × {args.seconds:g} s: one engine {out[1][1]:.2f} s, {threads} threads "
              f"{out[threads][1]:.2f} s ({out[1][1] / out[threads][1]:.2f}×), identical losses: {same}", flush=True)
    result = {"bench": "cpu_threads", "rows": rows, "host": platform.node(), "cpu": platform.processor(),
              "cores": os.cpu_count(), "load_average": os.getloadavg()}
    atomic_write_json(Path(args.out), result)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
