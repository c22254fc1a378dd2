"""One big generation across Ray actors: :class:`ShardedEvaluator`, a drop-in for
:class:`~warpgait.population.BodyEvaluator` whose batch is split into contiguous shards, each simulated by its own
actor (one engine per actor; with device cuda one GPU per actor), the losses gathered in order. The CMA-ES state
stays with the caller::

    ev = ShardedEvaluator(P, controller, target, options, loss, record_dt, shards=4, device="cuda")
    res = minimize(lambda X: ev(X).loss, P.x0, cma_config)      # as fit_body drives a BodyEvaluator
    ev.close()

Worlds never interact and each world's result does not depend on the batch it is simulated in (the property the
CPU thread split of :class:`BodyEvaluator` already rests on), so on the CPU the losses are bit for bit those of one
process (tests/test_sweep.py checks it, and a minimize over both).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import OptionError


class _ShardActor:
    """A Ray actor holding one :class:`BodyEvaluator` (built in the actor's process, its engines cached there)."""

    def __init__(self, args: dict, threads: int):
        os.environ["WARPGAIT_CPU_THREADS"] = str(threads)
        from ..population import BodyEvaluator

        self.ev = BodyEvaluator(**args)

    def evaluate(self, X, record: bool = False):
        e = self.ev(X, record=record)
        return e.loss, e.terms, e.fell, e.recording

    def pid(self) -> int:
        return os.getpid()


def shard_edges(n: int, shards: int) -> list:
    """[(start, stop)] of ``n`` candidates over at most ``shards`` shards, contiguous, sizes within one."""
    k = max(1, min(shards, n))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


class ShardedEvaluator:
    """Loss of parameter vectors (N, dim) on one problem, the batch sharded over ``shards`` Ray actors.

    Arguments as :class:`~warpgait.population.BodyEvaluator` (``frame_weights`` excepted), plus ``shards`` (default:
    the cluster's GPUs with device cuda, else its CPUs // ``threads``), ``threads`` (CPU threads per actor) and
    ``actor_options`` (extra Ray actor options, e.g. a ``resources`` label). Uses this process's Ray session, or
    starts a local one (shut down by :meth:`close`). Returns :class:`~warpgait.population.Evaluation` like
    :class:`BodyEvaluator` (``record=True`` simulates the whole batch on the first actor)."""

    def __init__(self, params, controller, target, options=None, loss=None, record_dt: float = 1.0 / 24.0,
                 duration: float | None = None, device=None, frame_weights=None, shards: int | None = None,
                 threads: int = 1, actor_options: dict | None = None):
        from .runner import import_ray

        if frame_weights is not None:
            raise OptionError("ShardedEvaluator: frame_weights (bootstrap replica blocks) are not sharded yet; use "
                              "BodyEvaluator")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise OptionError(f"threads: expected a whole number >= 1, got {threads!r}")
        ray = import_ray()
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            import logging

            ray.init(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
            self._started = True
        cuda = device is not None and str(device).startswith("cuda")
        res = ray.cluster_resources()
        if shards is None:
            shards = int(res.get("GPU", 0)) if cuda else int(res.get("CPU", 1) // threads)
        if isinstance(shards, bool) or not isinstance(shards, int) or shards < 1:
            raise OptionError(f"shards: expected a whole number >= 1, got {shards!r}")
        from ..loss import LossConfig

        self.loss_config = loss or LossConfig()
        self.target = target.resampled(record_dt, duration)  # as BodyEvaluator's (its duration sets the fall loss)
        self.record_dt, self.device, self.shards, self.threads = record_dt, device, shards, threads
        args = {"params": params, "controller": controller, "target": target, "options": options,
                "loss": self.loss_config, "record_dt": record_dt, "duration": duration,
                "device": "cuda:0" if cuda else device, "threads": threads}
        opts = {"num_cpus": threads, "num_gpus": 1 if cuda else 0, **(actor_options or {})}
        actor = ray.remote(_ShardActor).options(**opts)
        ref = ray.put(args)
        self.actors = [actor.remote(ref, threads) for _ in range(shards)]
        self.evaluations = 0

    def __call__(self, X, record: bool = False):
        from ..population import Evaluation

        X = np.atleast_2d(np.asarray(X, float))
        if record:
            parts = [self._ray.get(self.actors[0].evaluate.remote(X, True))]
        else:
            parts = self._ray.get([a.evaluate.remote(X[s:e]) for a, (s, e) in
                                   zip(self.actors, shard_edges(len(X), self.shards))])
        self.evaluations += len(X)
        out = Evaluation(*(np.concatenate([p[i] for p in parts]) for i in range(3)))
        out.recording = parts[0][3]
        return out

    def losses(self, X) -> np.ndarray:
        """``self(X).loss``: what :func:`~warpgait.optimize.minimize` calls."""
        return self(X).loss

    def pids(self) -> list:
        return self._ray.get([a.pid.remote() for a in self.actors])

    def close(self) -> None:
        for a in self.actors:
            try:
                self._ray.kill(a)
            except Exception:  # noqa: BLE001 - an actor already gone
                pass
        self.actors = []
        if self._started:
            self._ray.shutdown()
            self._started = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
