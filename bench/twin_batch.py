"""Many noise-free twin fits advanced in lockstep: one batched simulation per generation for all of them.

Every (weight case, seed) pair is an independent CMA-ES problem with the settings of ``warpgait bench identify``
(the standard 1.75 m / 70 kg model, the canonical walk, masses of all 15 bodies, bounds of the report, ``randn``
bound to a Generator seeded ``1 + seed``, the start point evaluated first). Each generation asks every problem for
its λ candidates and simulates all of them as the worlds of one batch (each world scored against its own
problem's target) — the way to fill a GPU with twin experiments that are small one by one.

    python bench/twin_batch.py --cases shank,trunk,forearm,all --seeds 5 --popsize 40 --generations 150 \
        --device cuda:0 --checkpoint /tmp/twin.pkl --time-limit 540 --out twin.json

``--time-limit`` stops after that many seconds with the state in ``--checkpoint``; the same command resumes it.
Finished problems keep evaluating their best point, so the batch size stays constant.
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np

CASES = {"shank": [("shank_r", 2.3, None)], "trunk": [("trunk", 9.5, None)], "forearm": [("forearm_r", 1.5, None)],
         "all": [("shank_r", 2.3, None), ("trunk", 9.5, None), ("forearm_r", 1.5, None)]}


def build(args):
    from warpgait.identify import IdentifyConfig
    from warpgait.optimize import CMAConfig, cma_strategy
    from warpgait.params import BodyParameters, ParameterSpec
    from warpgait.standard import standard_human
    from warpgait.twin import make_target, truth_model
    from warpgait.walks import canonical_walk, walk_initial_state

    cfg = IdentifyConfig(dt=args.dt, duration=args.duration, device=args.device)
    start = standard_human(1.75, 70.0)
    ctl = canonical_walk()
    q0, v0 = walk_initial_state(start, ctl, options=cfg.sim_options(), device=args.device)
    P = BodyParameters(start, ParameterSpec(mass_only=True))
    problems = []
    for case in args.cases.split(","):
        truth = truth_model(start, CASES[case])
        target = make_target(start, truth, ctl, q0, v0, cfg).resampled(cfg.record_dt, cfg.duration)
        for s in range(args.seeds):
            es = cma_strategy(P.x0, args.sigma0, args.popsize, np.random.default_rng(1 + s),
                              CMAConfig(generations=args.generations))
            problems.append({"case": case, "seed": s, "es": es, "x_best": P.x0.copy(), "f_best": np.inf,
                             "generation": 0, "evaluations": 0, "history": [], "target": target,
                             "truth_added": {n: truth.body(n).mass - start.body(n).mass for n in start.body_names}})
    return {"problems": problems, "q0": q0, "v0": v0, "wall_s": 0.0, "args": vars(args)}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", default="shank,trunk,forearm,all")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--popsize", type=int, default=20)
    p.add_argument("--generations", type=int, default=200)
    p.add_argument("--sigma0", type=float, default=0.1)
    p.add_argument("--duration", type=float, default=4.0)
    p.add_argument("--dt", type=float, default=1 / 1200)
    p.add_argument("--device", default=None)
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--time-limit", type=float, default=None)
    p.add_argument("--out", default="twin_batch.json")
    args = p.parse_args()

    from warpgait.engine import Engine, SimOptions
    from warpgait.loss import DeviceLoss, LossConfig
    from warpgait.params import BodyParameters, ParameterSpec
    from warpgait.standard import standard_human
    from warpgait.walks import canonical_walk

    ck = Path(args.checkpoint) if args.checkpoint else None
    st = pickle.loads(ck.read_bytes()) if ck and ck.exists() else build(args)
    keys = ("cases", "seeds", "popsize", "sigma0", "duration", "dt")
    if any(st["args"][k] != getattr(args, k) for k in keys):
        made = ", ".join(f"{k}={st['args'][k]}" for k in keys)
        raise SystemExit(f"{ck}: the checkpoint was made with other settings ({made}); use another --checkpoint")
    probs = st["problems"]
    start = standard_human(1.75, 70.0)
    P = BodyParameters(start, ParameterSpec(mass_only=True))
    lam = args.popsize
    W = len(probs) * lam
    eng = Engine(start, SimOptions(dt=args.dt), device=args.device, worlds=W, controller=canonical_walk())
    targets = [pr["target"] for pr in probs for _ in range(lam)]
    dl = DeviceLoss(eng, targets, LossConfig.warpgait(), 1.0 / 24.0)
    t_begin = time.perf_counter()

    def run(X):
        eng.set_inertial(*P.engine_inertials(X))
        eng.reset(st["q0"], st["v0"])
        eng.set_controller_state(stance=targets[0].start_stance, phase=0.0)
        total, _, _ = dl(eng.simulate_on_device(dl.seconds, 1.0 / 24.0))
        return total

    if not np.isfinite(probs[0]["f_best"]):  # the start points
        f0 = run(np.repeat(P.x0[None], W, 0))[0]
        for pr in probs:
            pr["f_best"], pr["evaluations"] = float(f0), 1
    while min(pr["generation"] for pr in probs) < args.generations:
        if args.time_limit and time.perf_counter() - t_begin > args.time_limit:
            break
        t0 = time.perf_counter()
        X = []
        for pr in probs:
            done = pr["generation"] >= args.generations or pr["es"].stop()
            if done:
                pr["generation"] = args.generations  # finished (pycma stopped it): no more asks
            pr["asked"] = None if done else np.asarray(pr["es"].ask())
            X.append(np.repeat(pr["x_best"][None], lam, 0) if done else pr["asked"])
        f = run(np.concatenate(X))
        for i, pr in enumerate(probs):
            if pr["asked"] is None:
                continue
            fi = f[i * lam:(i + 1) * lam]
            pr["es"].tell(list(pr["asked"]), fi.tolist())
            k = int(np.argmin(fi))
            if fi[k] < pr["f_best"]:
                pr["f_best"], pr["x_best"] = float(fi[k]), pr["asked"][k].copy()
            pr["generation"] += 1
            pr["evaluations"] += lam
            pr["history"].append(pr["f_best"])
            if pr["es"].stop():
                pr["generation"] = args.generations
        st["wall_s"] += time.perf_counter() - t0
        g = min(pr["generation"] for pr in probs)
        print(f"generation {g}: {time.perf_counter() - t0:.2f} s for {W} worlds; best "
              + " ".join(f"{pr['f_best']:.3f}" for pr in probs), flush=True)
        if ck:
            ck.write_bytes(pickle.dumps(st))
    names = start.body_names
    rows = []
    for pr in probs:
        m = P.models(pr["x_best"][None])[0]
        rec = {n: m.body(n).mass - start.body(n).mass for n in names}
        weighted = [n for n in names if pr["truth_added"][n] > 0]
        largest = max(rec, key=lambda n: abs(rec[n]))
        rows.append({"case": pr["case"], "seed": pr["seed"], "loss": pr["f_best"], "generation": pr["generation"],
                     "evaluations": pr["evaluations"], "recovered_kg": rec,
                     "relative_error": {n: (rec[n] - pr["truth_added"][n]) / pr["truth_added"][n] for n in weighted},
                     "largest_body": largest, "largest_on_weighted": largest in weighted})
        print(pr["case"], pr["seed"], f"loss {pr['f_best']:.4f}", " ".join(
            f"{n} {rec[n]:+.3f} ({100 * rows[-1]['relative_error'][n]:+.1f} %)" for n in weighted), "largest", largest)
    Path(args.out).write_text(json.dumps({"args": vars(args), "wall_s": st["wall_s"], "worlds": W, "runs": rows},
                                         indent=1))


if __name__ == "__main__":
    main()
