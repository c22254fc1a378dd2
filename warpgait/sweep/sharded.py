"""One big generation across Ray actors: :class:`ShardedEvaluator`, a drop-in for
:class:`~warpgait.population.BodyEvaluator` whose batch is split into contiguous shards, each simulated by an
actor of a :class:`ShardPool` (one engine per actor and problem; with device cuda one GPU per actor), the losses
gathered in order. The CMA-ES state stays with the caller::

    ev = ShardedEvaluator(P, controller, target, options, loss, record_dt, shards=4, device="cuda")
    res = minimize(lambda X: ev(X).loss, P.x0, cma_config)      # as fit_body drives a BodyEvaluator
    ev.close()

The parameterization runs in the caller's process (:meth:`BodyEvaluator.candidates`: masses, COMs, inertias and
initial states of the batch, cheap numpy), the actors only simulate and score (:meth:`BodyEvaluator.simulate`), so
a parameterization whose state the caller changes between calls (the hypothesis ranking's block size) needs no
copy in the actors. Bootstrap frame weights (replica blocks, :mod:`warpgait.uncertainty`) are cut per shard: each
actor scores its rows with their replicas' weights.

A fit of many stages (``warpgait optimize --shards N``, :meth:`warpgait.identify.IdentifyConfig.evaluator`) shares
one pool (:func:`shared_pool`): its actors start once and hold one evaluator per problem.

Worlds never interact and each world's result does not depend on the batch it is simulated in (the property the
CPU thread split of :class:`BodyEvaluator` already rests on), so on the CPU the losses are bit for bit those of one
process (tests/test_sweep.py checks it, a minimize over both, and a whole identification).
"""

from __future__ import annotations

import atexit
import itertools
import os

import numpy as np

from ..errors import OptionError


class _ModelOnly:
    """What an actor's :class:`BodyEvaluator` needs of a parameterization when the caller computes the candidates:
    the start model (its engines' bodies and the loss's reference masses)."""

    def __init__(self, model):
        self.model = model


class _ShardActor:
    """A Ray actor holding one :class:`BodyEvaluator` per registered problem (built in the actor's process on first
    use, its engines cached there)."""

    def __init__(self, threads: int):
        os.environ["WARPGAIT_CPU_THREADS"] = str(threads)
        self.threads = threads
        self.problems = {}
        self.evaluators = {}

    def register(self, key: int, args: dict) -> None:
        self.problems[key] = args

    def forget(self, key: int) -> None:
        self.problems.pop(key, None)
        for k in [k for k in self.evaluators if k[0] == key]:
            del self.evaluators[k]

    def _evaluator(self, key: int, rows: tuple):
        """The problem's evaluator for rows [start, stop) of an n-candidate batch; with frame weights one per slice
        (each row scored with its replica's weights)."""
        from ..population import BodyEvaluator

        args = dict(self.problems[key])
        fw = args.pop("frame_weights")
        slot = (key,) if fw is None else (key, *rows)
        if slot not in self.evaluators:
            if fw is not None:
                start, stop, n = rows
                fw = np.repeat(fw, n // len(fw), axis=0)[start:stop]
            self.evaluators[slot] = BodyEvaluator(**args, frame_weights=fw, threads=self.threads)
        return self.evaluators[slot]

    def evaluate(self, key: int, inertials, start, rows: tuple, record: bool = False):
        e = self._evaluator(key, rows).simulate(inertials, start, record=record)
        return e.loss, e.terms, e.fell, e.recording

    def pid(self) -> int:
        return os.getpid()


def shard_edges(n: int, shards: int) -> list:
    """[(start, stop)] of ``n`` candidates over at most ``shards`` shards, contiguous, sizes within one."""
    from ..population import contiguous_chunks

    return contiguous_chunks(n, min(shards, n))


def _whole(x, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < 1:
        raise OptionError(f"{name}: expected a whole number >= 1, got {x!r}")
    return x


class ShardPool:
    """``shards`` Ray actors (default: the cluster's GPUs with device cuda, else its CPUs // ``threads``), each with
    ``threads`` CPU threads (and one GPU with device cuda; ``actor_options``: extra Ray actor options, e.g. a
    ``resources`` label). Uses this process's Ray session, or starts a local one (shut down by :meth:`close`)."""

    def __init__(self, shards: int | None = None, threads: int = 1, device=None, actor_options: dict | None = None):
        from .runner import import_ray

        _whole(threads, "threads")
        ray = import_ray("sharded batches (--shards, shards = N) run", "leave shards out (one process)")
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            import logging

            ray.init(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
            self._started = True
        self.cuda = device is not None and str(device).startswith("cuda")
        res = ray.cluster_resources()
        if shards is None:
            shards = int(res.get("GPU", 0)) if self.cuda else int(res.get("CPU", 1) // threads)
        self.shards, self.threads, self.device = _whole(shards, "shards"), threads, device
        opts = {"num_cpus": threads, "num_gpus": 1 if self.cuda else 0, **(actor_options or {})}
        actor = ray.remote(_ShardActor).options(**opts)
        self.actors = [actor.remote(threads) for _ in range(self.shards)]
        self._keys = itertools.count()

    def register(self, args: dict) -> int:
        """Send a problem (BodyEvaluator arguments, the parameterization replaced by its model) to every actor."""
        key = next(self._keys)
        args = dict(args, device="cuda:0" if self.cuda else args.get("device"))
        ref = self._ray.put(args)
        self._ray.get([a.register.remote(key, ref) for a in self.actors])
        return key

    def forget(self, key: int) -> None:
        if self.actors and self._ray.is_initialized():
            self._ray.get([a.forget.remote(key) for a in self.actors])

    def evaluate(self, key: int, inertials: tuple, start, record: bool = False) -> list:
        """Per shard (loss, terms, fell, recording); ``record``: the whole batch on the first actor."""
        n = len(inertials[0])

        def cut(a, b):
            return (tuple(x[a:b] for x in inertials), None if start is None else tuple(x[a:b] for x in start),
                    (a, b, n))

        if record:
            return [self._ray.get(self.actors[0].evaluate.remote(key, *cut(0, n), True))]
        return self._ray.get([actor.evaluate.remote(key, *cut(a, b)) for actor, (a, b) in
                              zip(self.actors, shard_edges(n, self.shards))])

    def pids(self) -> list:
        return self._ray.get([a.pid.remote() for a in self.actors])

    def close(self) -> None:
        if not self._ray.is_initialized():  # the session is gone, and its actors with it (never start a new one)
            self.actors = []
            return
        for a in self.actors:
            try:
                self._ray.kill(a)
            except Exception:  # noqa: BLE001 - an actor already gone
                pass
        self.actors = []
        if self._started:
            self._ray.shutdown()
            self._started = False


_POOLS: dict = {}


def shared_pool(shards: int | None, device=None, threads: int = 1) -> ShardPool:
    """The process's pool for (shards, device, threads), started on first use and closed at exit (or by
    :func:`close_shared_pools`): the stages of one fit reuse its actors."""
    key = (shards, None if device is None else str(device), threads)
    pool = _POOLS.get(key)
    if pool is None or not pool.actors:
        pool = _POOLS[key] = ShardPool(shards, threads, device)
    return pool


@atexit.register
def close_shared_pools() -> None:
    while _POOLS:
        _POOLS.popitem()[1].close()


class ShardedEvaluator:
    """Loss of parameter vectors (N, dim) on one problem, the batch sharded over the actors of a pool.

    Arguments as :class:`~warpgait.population.BodyEvaluator`, plus ``pool`` (a :class:`ShardPool` to use; default a
    private one from ``shards``, ``threads`` and ``actor_options``, see :class:`ShardPool`, closed by
    :meth:`close`). Returns :class:`~warpgait.population.Evaluation` like :class:`BodyEvaluator`
    (``record=True`` simulates the whole batch on the first actor)."""

    def __init__(self, params, controller, target, options=None, loss=None, record_dt: float = 1.0 / 24.0,
                 duration: float | None = None, device=None, frame_weights=None, shards: int | None = None,
                 threads: int = 1, actor_options: dict | None = None, pool: ShardPool | None = None,
                 schedule: str = "auto"):
        from ..loss import LossConfig
        from ..population import BodyEvaluator

        self.params = params
        self.loss_config = loss or LossConfig()
        # the caller's side: candidates (parameterization), the resampled target, the frame weights' checks
        self.host = BodyEvaluator(params, controller, target, options, self.loss_config, record_dt, duration,
                                  device=device, frame_weights=frame_weights, schedule=schedule)
        self.target = self.host.target  # as BodyEvaluator's (its duration sets the fall loss)
        self.frame_weights = self.host.frame_weights
        self._own = pool is None
        self.pool = ShardPool(shards, threads, device, actor_options) if pool is None else pool
        self.record_dt, self.device, self.shards, self.threads = record_dt, device, self.pool.shards, self.pool.threads
        self.key = self.pool.register({"params": _ModelOnly(params.model), "controller": controller,
                                       "target": target, "options": options, "loss": self.loss_config,
                                       "record_dt": record_dt, "duration": duration, "device": device,
                                       "frame_weights": self.frame_weights, "schedule": schedule})
        self.evaluations = 0

    def __call__(self, X, record: bool = False):
        from ..population import Evaluation

        inertials, start = self.host.candidates(X)
        n = len(inertials[0])
        if self.frame_weights is not None and n % len(self.frame_weights):
            raise OptionError(f"a batch of {n} candidates is not {len(self.frame_weights)} equal replica blocks")
        parts = self.pool.evaluate(self.key, inertials, start, record)
        self.evaluations += n
        out = Evaluation(*(np.concatenate([p[i] for p in parts]) for i in range(3)))
        out.recording = parts[0][3]
        return out

    def losses(self, X) -> np.ndarray:
        """``self(X).loss``: what :func:`~warpgait.optimize.minimize` calls."""
        return self(X).loss

    def pids(self) -> list:
        return self.pool.pids()

    def close(self) -> None:
        if self._own:
            self.pool.close()
        else:
            self.pool.forget(self.key)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
