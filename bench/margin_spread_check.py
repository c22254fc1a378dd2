"""Which twin units would fit other candidates with another ``change_margin_spread``, from their stored rankings.

The change search fits, beside the best-ranked hypothesis (or segment set), every other one within ``change_margin``
of it (:func:`warpgait.change.sparse_candidates`, :func:`warpgait.change.indistinguishable`). The margin's spread is
the SD of one start ("sd", the default) or the standard error of the means ("se"). A unit whose candidates are the
same under both gives the same result under both (same fits, same seeds, same choice) — only the units listed as
differing need a rerun to measure the other spread. Reads the unit files that ``bench/twin_table.py`` wrote:

    python bench/margin_spread_check.py bench/results/twin_tables_sets [--out FILE.md]
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from types import SimpleNamespace


def candidates(run: dict, truth_kg: float, spread: str, margin: float, chaos_samples: int):
    """The candidates a run's stored ranking gives under ``spread``, as text: the single-segment models
    (``trunk / forearm_r``), or for segment sets the number of alternatives within the margin."""
    from warpgait.change import indistinguishable, sparse_candidates
    from warpgait.params import REPORT_ALLOWANCE

    cfg = SimpleNamespace(change_margin=margin, hypothesis_chaos_samples=chaos_samples, change_margin_spread=spread)
    if run.get("segment_sets"):
        return f"{len(indistinguishable(run['segment_sets'], cfg))} alternative set(s)"
    picked = sparse_candidates(run["hypotheses"], run["selected"], truth_kg, REPORT_ALLOWANCE, cfg)
    return " / ".join("+".join(run["selected"][i] for i in c) for c in picked) or "joint only"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    files = sorted(glob.glob(os.path.join(args.folder, "*-seed*-*.json")))
    if not files:
        print(f"{args.folder}: no twin unit files (*-seed*-*.json)", file=sys.stderr)
        return 2
    lines = ["| unit | case | chosen | candidates with se | candidates with sd | differ |", "|---|---|---|---|---|---|"]
    differ = total = 0
    for f in files:
        with open(f) as fh:
            d = json.load(fh)
        for case, c in d["cases"].items():
            truth = sum(c["truth_added_kg"].values()) if c.get("weighed", True) else None
            cfg = c["config"]
            for run in c["runs"]:
                if "hypotheses" not in run:
                    continue
                se, sd = (candidates(run, truth, s, cfg["change_margin"], cfg["hypothesis_chaos_samples"])
                          for s in ("se", "sd"))
                total += 1
                differ += se != sd
                lines.append(f"| {os.path.basename(f)} | {case} | {(run.get('selection') or {}).get('chosen')} | "
                             f"{se} | {sd} | {'**yes**' if se != sd else ''} |")
    text = (f"# Candidates under change_margin_spread se / sd ({args.folder})\n\n"
            f"{differ} of {total} runs fit other candidates with \"sd\"; the others give the same result with both.\n\n"
            + "\n".join(lines) + "\n")
    if args.out:
        from warpgait.runfolder import atomic_write_text

        atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
