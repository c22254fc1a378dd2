"""The identification issue's twin tables, as units of work run in parallel processes, resumable.

A *unit* is one seed of one variant: the healthy twin walk fitted once (unless the variant measures against the
start model), then each of its weight cases explained from that fit (``warpgait.twin.run_twin``, the method of
``warpgait optimize``). Each unit writes ``OUT/<variant>-seed<k>-<cases>.json`` atomically; existing files are
skipped, so the same command resumes. ``--summary`` prints the Markdown tables of a results folder.

Variants (1.5 cm synthetic Kinect through the whole capture pipeline unless noted; all 15 segment masses in the
healthy fit; Δ vs the healthy fit; the weighed masses given; the initial state the pipeline estimates, fitted):

* ``default`` — the chosen defaults; cases shank, trunk, forearm, all (weights at the segments' COMs) and ankle,
  wrist, vest (where real weights sit: the shank's far end, the forearm's far end, the chest surface);
* ``other-preset`` — the other loss preset; cases shank, trunk, forearm, all;
* ``unweighed`` — without the weighed masses; cases shank, trunk, forearm, all;
* ``noise-free`` — exact targets from the truth's own state, Δ vs the start model; cases shank, trunk, forearm;
* ``plates`` — the default with simulated force plates under both feet (the truth's ground reaction + 10 N
  noise per component and frame, ``warpgait.twin.make_target``), so the loss's ``grf`` term counts; cases shank,
  trunk, forearm, all.

    python bench/twin_table.py --variant default --seeds 0-4 --workers 8 --out bench/results/twin_tables
    python bench/twin_table.py --summary bench/results/twin_tables
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from warpgait.twin import TWIN_CASES as CASES  # the weight cases live with the twin experiments

VARIANT_CASES = {"default": ["shank", "trunk", "forearm", "all", "ankle", "wrist", "vest"],
                 "other-preset": ["shank", "trunk", "forearm", "all"], "unweighed": ["shank", "trunk", "forearm", "all"],
                 "noise-free": ["shank", "trunk", "forearm"], "plates": ["shank", "trunk", "forearm", "all"]}
PLACED = ("ankle", "wrist", "vest")  #: the weights placed where real ones sit (not at a segment's COM)


def config(variant: str, args):
    from warpgait.identify import IdentifyConfig
    from warpgait.loss import LossConfig
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec

    cfg = IdentifyConfig(duration=4.0, device=args.device, cma=CMAConfig(popsize=args.popsize,
                                                                         generations=args.generations, sigma0=0.1),
                         parameters=ParameterSpec(mass_only=True), bootstrap=args.bootstrap,
                         change_generations=args.change_generations, change_top=args.top)
    for item in args.set or []:
        key, _, value = item.partition("=")
        if key not in cfg.__dataclass_fields__:
            raise SystemExit(f"--set: unknown IdentifyConfig field {key!r}")
        setattr(cfg, key, json.loads(value))
    preset = args.preset if variant != "other-preset" else args.other_preset
    cfg.loss = LossConfig.report(sum_norms=True) if preset == "report-norms" else LossConfig.named(preset)
    return cfg


def run_unit(variant: str, seed: int, cases: list, args, out: Path) -> str:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("WARPGAIT_CPU_THREADS", str(args.threads))
    from warpgait.runfolder import atomic_write_json
    from warpgait.twin import run_twin

    path = out / f"{variant}{args.tag}-seed{seed}-{'+'.join(cases)}.json"
    done = json.loads(path.read_text()) if path.exists() else {"cases": {}, "log": [], "wall_s": 0.0}
    todo = [c for c in cases if c not in done["cases"]]
    if not todo:
        return f"{path.name}: done before"
    cfg = config(variant, args)
    noise = 0.0 if variant == "noise-free" else 1.5
    reference = "start" if variant == "noise-free" else "healthy"
    healthy = (reloaded_healthy_fit(Path(args.healthy_from), variant, seed)
               if args.healthy_from and reference == "healthy" else {})
    t0 = time.perf_counter()
    results = dict(done["cases"])
    lines = list(done["log"])
    for case in todo:  # the file is rewritten after each case, so an interrupted unit keeps what it finished
        r = run_twin(CASES[case], noise, 1, cfg, progress=False, log=lines.append, reference=reference,
                     healthy_fits=healthy, weighed=variant != "unweighed",
                     initial="truth" if variant == "noise-free" else args.initial, seed0=seed,
                     checkpoint_dir=(Path(args.checkpoints) / path.stem / case) if args.checkpoints else None,
                     plates=variant == "plates")
        results[case] = r
        atomic_write_json(path, {"variant": variant + args.tag, "seed": seed, "initial": args.initial,
                                 "top": args.top, "set": args.set or [], "cases": results, "log": lines,
                                 "loss_preset": cfg.loss.preset + ("-norms" if cfg.loss.sum_norms else ""),
                                 "wall_s": done["wall_s"] + time.perf_counter() - t0,
                                 "complete": len(results) == len(cases), "device": args.device or "cpu",
                                 "host": platform.node(), "cpu": platform.processor() or platform.machine()})
    return f"{path.name}: {time.perf_counter() - t0:.0f} s"


def reloaded_healthy_fit(folder: Path, variant: str, seed: int) -> dict:
    """{seed: BodyFit} of the healthy fit that an earlier unit of ``variant`` (any case) made for ``seed``, rebuilt
    from its recorded masses (masses only: each inertia scales with its mass, as the mass-only fit's does) — for a
    change of the method after the healthy fit, which then need not refit the same healthy walk."""
    import numpy as np

    from warpgait.identify import BodyFit
    from warpgait.standard import standard_human

    for f in sorted(folder.glob(f"{variant}-seed{seed}-*.json")):
        for r in json.loads(f.read_text())["cases"].values():
            dm = r["runs"][0].get("healthy_fit_minus_start_kg")
            if dm:
                m = standard_human(1.75, 70.0)
                for b in m.bodies:
                    m0 = b.mass
                    b.mass = m0 + dm[b.name]
                    b.inertia = np.asarray(b.inertia, float) * b.mass / m0
                return {seed: BodyFit("healthy", m, None, float("nan"), {}, [], 0, 0.0, None, [])}
    print(f"--healthy-from {folder}: no {variant} unit of seed {seed} with a healthy fit; fitting it", file=sys.stderr,
          flush=True)
    return {}


def import_sweep(folder: Path, out: Path, variant: str) -> list:
    """Unit files of the complete twin fits of a sweep folder (each fit one case of one seed): the fit's run_twin
    result as the unit's case, its wall time, host and the sweep folder it came from."""
    from warpgait.loss import LossConfig
    from warpgait.runfolder import atomic_write_json

    written = []
    for rf in sorted(folder.glob("fits/*/result.json")):
        r = json.loads(rf.read_text())
        fit = json.loads((rf.parent / "fit.json").read_text())
        if r.get("complete") is not True or fit.get("kind") != "twin" or not fit["params"].get("case"):
            continue
        seed, case = fit["params"]["seed"], fit["params"]["case"]
        lc = LossConfig.from_dict(fit["params"]["config"].get("loss", {}))
        path = out / f"{variant}-seed{seed}-{case}.json"
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(path, {"variant": variant, "seed": seed, "initial": fit["params"]["initial"],
                                 "top": fit["params"]["config"].get("change_top"), "set": [],
                                 "cases": {case: r["result"]}, "log": [],
                                 "loss_preset": lc.preset + ("-norms" if lc.sum_norms else ""),
                                 "wall_s": r.get("wall_s"), "complete": True, "device": fit["params"].get("device", "cpu"),
                                 "host": r.get("host"), "sweep": str(folder), "sweep_fit": rf.parent.name})
        written.append(path)
    return written


def parse_seeds(text: str) -> list:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def tolerance(variant: str, case: str) -> float:
    """The issue's bound on a weighted segment's relative error: ±10 % noise-free, ±30 % for the placed
    weights, else ±25 %."""
    return 0.30 if case in PLACED else (0.10 if variant.startswith("noise-free") else 0.25)


def summary(folder: Path) -> str:
    """Markdown tables of every unit file in ``folder``."""
    rows = {}
    for p in sorted(folder.glob("*.json")):
        d = json.loads(p.read_text())
        for case, r in d["cases"].items():
            rows.setdefault((d["variant"], d["loss_preset"], case), []).extend(r["runs"] and [(d["seed"], r)])
    out = []
    for (variant, preset, case), items in sorted(rows.items()):
        items.sort(key=lambda t: t[0])
        truth = items[0][1]["truth_added_kg"]
        tol = tolerance(variant, case)
        rels, within, largest, covered, other = [], 0, 0, [0, 0], []
        for seed, r in items:
            run = r["runs"][0]
            rel = run["relative_error"]
            rels.append(" ".join(f"{100 * v:+.0f}" for v in rel.values()))
            within += all(abs(v) <= tol for v in rel.values())
            largest += run["largest_on_weighted"]
            for n, ok in run["truth_within_2sd"].items():
                if ok is not None and (n in truth or abs(run["recovered_kg"][n]) > 1e-9):
                    covered[0] += ok
                    covered[1] += 1
            other.append(max([abs(v) for n, v in run["recovered_kg"].items() if n not in truth] + [0.0]))
        n = len(items)
        out.append(f"| {variant} | {preset} | {case} | {', '.join(f'{k} +{v:g}' for k, v in truth.items())} | "
                   f"{' / '.join(rels)} % | {within}/{n} (±{100 * tol:.0f} %) | {largest}/{n} | "
                   f"{max(other):.2f} kg | " + (f"{covered[0]}/{covered[1]}" if covered[1] else "–") + " |")
    head = ("| variant | loss | case | truth kg | recovered − truth per seed (weighted segments) | within | "
            "largest Δ on a weighted segment | largest other \\|Δ\\| | truth within ±2 SD |\n"
            "|---|---|---|---|---|---|---|---|---|")
    return head + "\n" + "\n".join(out)


def final_table(folders, prefer: str = "-selectfix", variant: str = "default") -> str:
    """The identification issue's table of results folders: per case and seed the error of each weighted segment,
    Δ ± SD, within ±25 %, largest Δ on a weighted segment, the largest other |Δ|, and how often the truth lies
    within ±2 SD. A unit whose variant ends in ``prefer`` replaces the same case and seed of another (marked *), e.g.
    the reruns of the units another setting changes (``--final bench/results/twin_tables_sets
    bench/results/twin_tables_sd_margin --prefer sdmargin``). ``variant``: whose units (default, other-preset,
    unweighed, plates, noise-free)."""
    if isinstance(folders, (str, Path)):
        folders = [folders]
    units = {}
    for f in sorted(f for folder in folders for f in Path(folder).glob("*.json")):
        d = json.loads(f.read_text())
        base = d["variant"][:-len(prefer)] if prefer and d["variant"].endswith(prefer) else d["variant"]
        if not (base == variant or (variant == "default" and base.startswith("default"))):
            continue
        for case, r in d["cases"].items():
            key = (case, d["seed"])
            if d["variant"].endswith(prefer) or key not in units:
                units[key] = (r["runs"][0], r["truth_added_kg"], d["variant"])
    rows, cover = [], [0, 0]
    for case in [c for c in CASES if any(k[0] == c for k in units)]:
        items = sorted((s, v) for (c, s), v in units.items() if c == case)
        truth = items[0][1][1]
        rel, sds, other, within, largest = [], [], [], 0, 0
        for s, (run, _, var) in items:
            rr = run["relative_error"]
            rel.append(f"{s}: " + " ".join(f"{100 * v:+.0f}" for v in rr.values())
                       + ("*" if var.endswith(prefer) else ""))
            within += all(abs(v) <= tolerance(var, case) for v in rr.values())
            largest += run["largest_on_weighted"]
            other.append(max([abs(v) for n, v in run["recovered_kg"].items() if n not in truth] + [0.0]))
            for n in truth:
                if run["truth_within_2sd"][n] is not None:
                    cover[0] += run["truth_within_2sd"][n]
                    cover[1] += 1
            sds.append(" ".join(f"{run['recovered_kg'][n]:+.2f}±{(run['sd_kg'][n] or 0):.2f}" for n in truth))
        rows.append(f"| {case} | {', '.join(f'{k} +{v:g}' for k, v in truth.items())} | {' / '.join(rel)} | "
                    f"{' / '.join(sds)} | {within}/{len(items)} | {largest}/{len(items)} | {max(other):.2f} |")
    bound = "±10 %" if variant == "noise-free" else "±25 % (placed: ±30 %)"
    return (f"| case | truth kg | error per seed [%] (weighted segments; * the {prefer.strip('-')} unit) | Δ ± SD per seed "
            f"[kg] | within {bound} | largest Δ on a weighted segment | largest other \\|Δ\\| [kg] |\n"
            "|---|---|---|---|---|---|---|\n"
            + "\n".join(rows) + f"\n\nTruth within ±2 SD (weighted segments): {cover[0]}/{cover[1]}.")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--variant", action="append", choices=list(VARIANT_CASES))
    p.add_argument("--seeds", default="0-4")
    p.add_argument("--cases", help="comma-separated subset of the variant's cases")
    p.add_argument("--split", type=int, default=1, help="cases per unit (a seed's cases split into units)")
    p.add_argument("--unit", action="append", metavar="VARIANT:SEEDS:CASES",
                   help="an explicit unit list instead of --variant/--seeds/--cases/--split, e.g. "
                        "default:0-4:ankle,wrist,vest (repeatable; run in the order given)")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 2)))
    p.add_argument("--device", default=None)
    p.add_argument("--threads", type=int, default=1, help="CPU threads per unit (default 1: one unit per core)")
    p.add_argument("--preset", default="report-norms", choices=("report", "report-norms", "warpgait"),
                   help="loss (report-norms, the default: the report's terms with sums of norms; report: literal)")
    p.add_argument("--other-preset", default="warpgait", choices=("report", "report-norms", "warpgait"),
                   help="the other-preset variant's loss")
    p.add_argument("--popsize", type=int, default=16)
    p.add_argument("--generations", type=int, default=60)
    p.add_argument("--change-generations", type=int, default=40)
    p.add_argument("--bootstrap", type=int, default=8)
    p.add_argument("--initial", choices=("capture", "truth"), default="capture",
                   help="noisy twins start from the state the capture pipeline estimates (default) or the truth's")
    p.add_argument("--top", type=int, default=3, help="segments kept from the hypothesis ranking")
    p.add_argument("--set", action="append", metavar="FIELD=JSON",
                   help="override an IdentifyConfig field, e.g. healthy_symmetric=true (repeatable)")
    p.add_argument("--healthy-from", metavar="DIR",
                   help="reuse the healthy fits recorded in an earlier results folder (same variant and seed)")
    p.add_argument("--checkpoints", metavar="DIR",
                   help="checkpoint every fit's generations under DIR/<unit>/<case>/, so a unit killed mid-case "
                        "resumes there (same result)")
    p.add_argument("--tag", default="", help="suffix of the variant's name in file names and tables")
    p.add_argument("--out", default="bench/results/twin_tables")
    p.add_argument("--summary", metavar="DIR")
    p.add_argument("--final", metavar="DIR", nargs="+", help="print the identification issue's table of DIR(s)")
    p.add_argument("--final-variant", default="default", choices=list(VARIANT_CASES),
                   help="the variant whose units --final tabulates")
    p.add_argument("--prefer", default="-selectfix", metavar="SUFFIX",
                   help="with --final: units whose variant ends in SUFFIX replace the same case and seed of others")
    p.add_argument("--export-healthy", metavar="DIR",
                   help="write the healthy fits of --healthy-from (--variant, --seeds) as model files "
                        "DIR/<variant>-seed<N>.json, for a sweep's healthy_model")
    p.add_argument("--import-sweep", metavar="DIR",
                   help="write the finished twin fits of a `warpgait sweep` folder into --out as unit files "
                        "(<variant>-seed<N>-<case>.json, variant from --variant, default 'default'), so --summary "
                        "tabulates them with the units run here")
    args = p.parse_args(argv)
    if args.import_sweep:
        for path in import_sweep(Path(args.import_sweep), Path(args.out), (args.variant or ["default"])[0]):
            print(path)
        return 0
    if args.export_healthy:
        if not args.healthy_from:
            raise SystemExit("--export-healthy needs --healthy-from")
        for variant in args.variant or ["default"]:
            for seed in parse_seeds(args.seeds):
                fit = reloaded_healthy_fit(Path(args.healthy_from), variant, seed).get(seed)
                if fit is not None:
                    path = Path(args.export_healthy) / f"{variant}-seed{seed}.json"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    fit.model.save_json(path)
                    print(path)
        return 0
    if args.summary:
        print(summary(Path(args.summary)))
        return 0
    if args.final:
        print(final_table([Path(f) for f in args.final], args.prefer, args.final_variant))
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    units = []
    for spec in args.unit or []:
        variant, seeds, cases = spec.split(":")
        if variant not in VARIANT_CASES or not set(cases.split(",")) <= set(CASES):
            raise SystemExit(f"--unit {spec!r}: unknown variant or case")
        units += [(variant, seed, cases.split(",")) for seed in parse_seeds(seeds)]
    for variant in [] if args.unit else args.variant or ["default"]:
        cases = args.cases.split(",") if args.cases else VARIANT_CASES[variant]
        for seed in parse_seeds(args.seeds):
            for k in range(0, len(cases), args.split):
                units.append((variant, seed, cases[k:k + args.split]))
    print(f"{len(units)} units on {args.workers} workers", flush=True)
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_unit, v, s, c, args, out) for v, s, c in units]
        for f in as_completed(futures):
            try:
                print(f.result(), flush=True)
            except Exception as e:  # noqa: BLE001 - report and go on with the other units
                print(f"unit failed: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
