"""One `warpgait sweep` (local Ray) against the same fits one after another in one process (`warpgait sweep
--serial`): wall times, speed-up, and whether the two tables hold the same numbers.

Both are run as fresh `warpgait` processes (each pays its Python, Warp and, for Ray, the cluster's start-up), on
fresh folders. The fits are small noise-free twins (cases × seeds) of the real method. Writes
bench/results/sweep_cpu.json and .md, with the load average before and after: on a machine that other work keeps
busy the speed-up says little about an idle one.

    python bench/sweep.py [--cases shank,forearm,trunk] [--seeds 0,1] [--cpus 2] [--out bench/results]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: each fit: the sparse change search on a 1 s noise-free twin walk (a few seconds of CPU per fit)
CONFIG = {"duration": 1.0, "initial_state": False, "bootstrap": 2, "change_top": 2, "change_generations": 12,
          "change_popsize": 6, "hypothesis_state_generations": 2, "hypothesis_state_popsize": 4,
          "hypothesis_chaos_samples": 2, "cma": {"popsize": 6, "generations": 4, "sigma0": 0.1},
          "parameters": {"mass_only": True}}


def spec_text(cases, seeds) -> str:
    import tomli_w

    return tomli_w.dumps({"sweep": {"name": "bench", "kind": "twin", "progress_interval": 30.0},
                          "base": {"noise_cm": 0.0, "weighed": False, "config": CONFIG},
                          "axes": {"case": cases, "seed": seeds}})


def timed(argv) -> tuple:
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return wall, p.stdout


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="shank,forearm,trunk")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--cpus", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args(argv)
    cases, seeds = args.cases.split(","), [int(s) for s in args.seeds.split(",")]
    exe = [sys.executable, "-m", "warpgait.cli"]
    work = Path(tempfile.mkdtemp(prefix="warpgait-sweep-bench-"))
    spec = work / "bench.toml"
    spec.write_text(spec_text(cases, seeds))
    load_before = os.getloadavg()
    runs = {}
    for name, extra in (("serial", ["--serial"]), ("ray", ["--cpus", str(args.cpus)])):
        wall, out = timed(exe + ["sweep", str(spec), "--out", str(work / name)] + extra)
        s = json.loads((work / name / "summary.json").read_text())
        runs[name] = {"wall_s": round(wall, 2), "fits": s["fits"], "done": s["done"],
                      "fit_wall_s": [round(r["wall_s"], 2) for r in s["table"]],
                      "threads_per_fit": s.get("threads_per_fit"), "ray": s.get("ray"), "last_line": out.strip().splitlines()[-1]}
        runs[name]["table"] = s["table"]
    load_after = os.getloadavg()
    keys = [k for k in runs["serial"]["table"][0] if k not in ("wall_s", "attempts")]
    same = all({k: a.get(k) for k in keys} == {k: b.get(k) for k in keys}
               for a, b in zip(runs["serial"]["table"], runs["ray"]["table"]))
    for r in runs.values():
        del r["table"]
    n = len(cases) * len(seeds)
    result = {"what": f"{n} noise-free twin fits (cases {', '.join(cases)} × seeds {args.seeds}): one `warpgait sweep` "
                      f"on a local Ray with {args.cpus} CPUs (one fit per CPU, 1 thread each) against `warpgait sweep "
                      "--serial` (one after another in one process, each batch over the CPU threads "
                      "warpgait.population.cpu_threads gives); both fresh processes, wall time of the whole command",
              "config": CONFIG, "serial": runs["serial"], "ray": runs["ray"],
              "speedup": round(runs["serial"]["wall_s"] / runs["ray"]["wall_s"], 2),
              "same_numbers": same, "host": platform.node(), "cpu": platform.processor() or platform.machine(),
              "cores": len(os.sched_getaffinity(0)), "load_average_before": [round(v, 2) for v in load_before],
              "load_average_after": [round(v, 2) for v in load_after],
              "note": "the load average counts other processes' work on the same cores (a 2-core machine shared "
                      "with a long benchmark when this was measured): the speed-up is that of a loaded machine"}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from warpgait.runfolder import atomic_write_json, atomic_write_text

    atomic_write_json(out / "sweep_cpu.json", result)
    md = (f"# warpgait sweep on CPU: {n} small twin fits\n\n{result['what']}.\n\n"
          "| run | wall [s] | per-fit wall [s] |\n|---|---|---|\n"
          f"| serial (one process) | {runs['serial']['wall_s']:.1f} | {', '.join(map(str, runs['serial']['fit_wall_s']))} |\n"
          f"| Ray, {args.cpus} CPUs | {runs['ray']['wall_s']:.1f} | {', '.join(map(str, runs['ray']['fit_wall_s']))} |\n\n"
          f"Speed-up {result['speedup']}×; the two tables hold the same numbers: {'yes' if same else 'NO'}.\n\n"
          f"Load average (1, 5, 15 min) before {result['load_average_before']}, after {result['load_average_after']} "
          f"on {result['cores']} cores ({result['host']}): {result['note']}.\n")
    atomic_write_text(out / "sweep_cpu.md", md)
    print(md)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
