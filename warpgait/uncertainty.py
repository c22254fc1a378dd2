"""Uncertainty of a fit by a bootstrap over gait cycles.

The loss is an integral over the walk; its steps (stance phases, from the target's stance side) are the natural
resampling units of a walk. A bootstrap replica draws as many steps as the target has, with replacement, and
weights every frame by how often its step was drawn (:func:`step_bootstrap_weights`); the fit is repeated against
each replica's weighted loss — all replicas in one batch per generation
(:func:`~warpgait.optimize.minimize_replicas`) — and the spread of the replicas' results is the uncertainty of the
fit (:func:`replica_summary`). Replica 0 keeps weights 1: it is the fit itself.
"""

from __future__ import annotations

import numpy as np

from .errors import OptionError


def step_segments(stance: np.ndarray) -> np.ndarray:
    """(F,) step index of every frame: a new step starts where the stance side changes (frames before the first
    known side belong to the first step)."""
    stance = np.asarray(stance)
    seg = np.zeros(len(stance), int)
    k = 0
    last = stance[0]
    for f in range(1, len(stance)):
        if stance[f] >= 0 and stance[f] != last:
            if last >= 0:
                k += 1
            last = stance[f]
        seg[f] = k
    return seg


def step_bootstrap_weights(stance: np.ndarray, replicas: int, seed: int = 0) -> np.ndarray:
    """(replicas, F) frame weights: row 0 all ones, each other row the draw counts of a resample of the steps
    (with replacement, as many as there are)."""
    if replicas < 1:
        raise OptionError(f"bootstrap replicas: expected >= 1, got {replicas}")
    seg = step_segments(stance)
    n = int(seg.max()) + 1
    if n < 2 and replicas > 1:
        raise OptionError("bootstrap over steps: the target has fewer than two steps")
    rng = np.random.default_rng(seed)
    out = np.ones((replicas, len(seg)))
    for r in range(1, replicas):
        counts = np.bincount(rng.integers(0, n, n), minlength=n)
        out[r] = counts[seg]
    return out


def replica_summary(values: np.ndarray, names, z: float = 2.0) -> list:
    """Per name: the fit's value (replica 0), the replicas' SD (ddof 1, over replicas 1…), and whether the value is
    distinguishable from zero (|value| > z·SD)."""
    values = np.asarray(values, float)
    rows = []
    for j, name in enumerate(names):
        v = float(values[0, j])
        sd = float(np.std(values[1:, j], ddof=1)) if len(values) > 2 else float("nan")
        rows.append({"name": name, "value": v, "sd": sd, "distinguishable": bool(np.isfinite(sd) and abs(v) > z * sd)})
    return rows


__all__ = ["step_segments", "step_bootstrap_weights", "replica_summary"]
