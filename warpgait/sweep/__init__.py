"""Sweeps: many fits (twin experiments, optimize runs on captures, batch conversions) from one TOML file, as Ray
tasks on this machine's cores or a cluster, each fit in its own folder with its checkpoints; rerunning skips the
finished fits, a fit whose worker died is retried and resumes. See docs/sweep.md.

    from warpgait import sweep
    table = sweep.run("my_sweep.toml")              # local Ray with this machine's cores
    table = sweep.run(spec_dict, address="auto")    # join a running cluster
    print(table.to_markdown())

Nothing here imports Ray until a sweep runs on it (``import warpgait.sweep`` works without Ray).
"""

from .fits import TWIN_CASES, run_fit
from .runner import run, task_options
from .spec import DEFAULT_METRIC, FIT_PARAMETERS, SWEEP_OPTIONS, Fit, SweepSpec, load_spec
from .table import Table


def __getattr__(name):
    if name in ("ShardedEvaluator", "shard_edges"):
        from . import sharded

        return getattr(sharded, name)
    raise AttributeError(f"module 'warpgait.sweep' has no attribute {name!r}")


__all__ = ["run", "load_spec", "run_fit", "task_options", "Table", "SweepSpec", "Fit", "TWIN_CASES",
           "FIT_PARAMETERS", "SWEEP_OPTIONS", "DEFAULT_METRIC", "ShardedEvaluator", "shard_edges"]
