"""Batched evaluation of candidate bodies: every candidate is one world of one simulation, the loss is computed on
the device for all of them at once.

* :class:`BodyEvaluator` — one problem (start model, controller, target), many parameter vectors: what CMA-ES
  calls once per generation. Engines are cached per batch size.
* :func:`evaluate` — the scripted-sweep API: any list of (model, controller, target) triples in one batch
  (models must share the skeleton, controllers the structure), returning losses, terms and recorded motions.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .errors import OptionError
from .loss import TERMS, DeviceLoss, LossConfig, Target
from .params import BodyParameters


@dataclass
class Evaluation:
    """Results of a batch: ``loss`` (N,), ``terms`` (N, 9) in :data:`~warpgait.loss.TERMS` order, ``fell`` (N,),
    and (when requested) the :class:`~warpgait.recording.Recording` of all N worlds."""

    loss: np.ndarray
    terms: np.ndarray
    fell: np.ndarray
    recording: object = None

    def term_dict(self, n: int) -> dict:
        return {t: float(v) for t, v in zip(TERMS, self.terms[n])}


def _prepare_targets(targets, record_dt: float) -> list:
    out = []
    for t in targets:
        if not isinstance(t, Target):
            raise OptionError(f"expected a warpgait.loss.Target, got {type(t).__name__}")
        out.append(t if abs(t.dt - record_dt) < 1e-9 else t.resampled(record_dt))
    return out


def evaluate(triples, options=None, loss: LossConfig | None = None, record_dt: float = 1.0 / 24.0, device=None,
             record: bool = False) -> Evaluation:
    """Simulate every (model, controller, target) triple as one world of a single batch, from each target's
    initial state, for the longest target's duration, and score each against its target.

    Example::

        from warpgait import standard_human
        from warpgait.walks import canonical_walk, walk_initial_state
        from warpgait.population import evaluate
        ...
        result = evaluate([(model_a, controller, target), (model_b, controller, target)])
        print(result.loss, result.term_dict(0))
    """
    from .engine import Engine

    triples = list(triples)
    if not triples:
        raise OptionError("evaluate: no (model, controller, target) triples given")
    models, controllers, targets = zip(*triples)
    targets = _prepare_targets(targets, record_dt)
    eng = Engine(list(models), options, device=device, controller=list(controllers))
    eng.reset(np.array([t.qpos0 for t in targets]), np.array([t.qvel0 for t in targets]))
    eng.set_controller_state(stance=[t.start_stance for t in targets], phase=[t.start_phase for t in targets])
    dl = DeviceLoss(eng, targets, loss or LossConfig(), record_dt)
    rec = eng.simulate_on_device(dl.seconds, record_dt)
    total, terms, fell = dl(rec)
    out = Evaluation(total, terms, fell)
    if record:
        out.recording = eng.to_recording(rec, record_dt)
    return out


#: fewest worlds a CPU thread is given (below this a batch is not split)
MIN_WORLDS_PER_THREAD = 4


def cpu_threads() -> int:
    """Threads a CPU batch is split over: ``WARPGAIT_CPU_THREADS`` when set (1 = none), else the cores this
    process may use. Warp runs a CPU launch on the calling thread and releases the GIL while it runs, so the
    worlds of one batch split into contiguous chunks, each its own engine on its own thread, run in parallel
    (bench/cpu_threads.py: 1.3–1.5× on the 2-core development machine) with results identical to one engine's:
    worlds never interact."""
    from .errors import OptionError

    text = os.environ.get("WARPGAIT_CPU_THREADS")
    if text is not None and text.strip():
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise OptionError(f"WARPGAIT_CPU_THREADS: expected a whole number >= 1, got {text!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def contiguous_chunks(n: int, k: int) -> list:
    """[(start, stop)] of ``n`` items in ``max(1, k)`` contiguous chunks whose sizes differ by at most one."""
    edges = np.linspace(0, n, max(1, k) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def world_chunks(n: int, threads: int) -> list:
    """[(start, stop)] contiguous chunks of ``n`` worlds for ``threads`` threads (at most one per
    :data:`MIN_WORLDS_PER_THREAD` worlds; sizes differ by at most one)."""
    return contiguous_chunks(n, min(threads, n // MIN_WORLDS_PER_THREAD))


class BodyEvaluator:
    """Loss of parameter vectors (N, dim) of :class:`~warpgait.params.BodyParameters` on one problem.

    Args:
        params: the parameterization (its ``model`` is the start model; depth-first body order): anything with
            ``engine_inertials(X)``, and optionally ``initial_state(X) -> (qpos (N, nq), qvel (N, nv))`` (else every
            world starts from the target's state).
        controller: the controller every candidate walks with.
        target: the motion to match (its initial state starts every world).
        options: :class:`~warpgait.engine.SimOptions`; ``record_dt``: loss frame spacing [s] (the target is
            resampled onto it); ``duration``: seconds of the target to use (default all).
        frame_weights: (R, F) loss frame weights of R replicas (a bootstrap): a batch of n = R·k candidates is R
            blocks of k, block r scored with row r (see :mod:`warpgait.uncertainty`); default none (weights 1).
        threads: on the CPU, the batch is split over this many threads (default :func:`cpu_threads`); results do
            not depend on it.
        schedule: the engines' kernel schedule (:class:`~warpgait.engine.Engine`: ``"auto"``, ``"world"`` or
            ``"block"``); results do not depend on it (bit for bit on the CPU, ~1e-12 on a GPU).
    """

    def __init__(self, params: BodyParameters, controller, target: Target, options=None,
                 loss: LossConfig | None = None, record_dt: float = 1.0 / 24.0, duration: float | None = None,
                 device=None, frame_weights=None, threads: int | None = None, schedule: str = "auto"):
        self.params, self.controller, self.options = params, controller, options
        self.schedule = schedule
        self.threads = threads
        self._is_cpu = None
        self.loss_config = loss or LossConfig()
        self.record_dt, self.device = record_dt, device
        self.target = target.resampled(record_dt, duration)
        self.frame_weights = None
        if frame_weights is not None:
            fw = np.atleast_2d(np.asarray(frame_weights, float))
            if fw.shape[1] < self.target.num_frames:
                raise OptionError(f"frame_weights: {fw.shape[1]} frames, the target has {self.target.num_frames}")
            self.frame_weights = fw[:, :self.target.num_frames]
        self._engines = {}
        self.evaluations = 0
        self.simulated_seconds = 0.0

    def engine(self, n: int, chunk: tuple | None = None):
        """(Engine, DeviceLoss) for the worlds ``chunk`` = (start, stop) of batches of ``n`` candidates (default
        all n; built once per size and chunk)."""
        chunk = chunk or (0, n)
        key = (n, chunk)
        if key not in self._engines:
            from .engine import Engine

            worlds = chunk[1] - chunk[0]
            eng = Engine(self.params.model, self.options, device=self.device, worlds=worlds,
                         controller=self.controller, schedule=self.schedule)
            fw = None
            if self.frame_weights is not None:
                R = len(self.frame_weights)
                if n % R:
                    raise OptionError(f"a batch of {n} candidates is not {R} equal replica blocks")
                fw = np.repeat(self.frame_weights, n // R, axis=0)[chunk[0]:chunk[1]]
            self._engines[key] = (eng, DeviceLoss(eng, [self.target] * worlds, self.loss_config, self.record_dt,
                                                  reference_model=self.params.model, frame_weights=fw))
        return self._engines[key]

    def _chunks(self, n: int, record: bool) -> list:
        if self._is_cpu is None:
            from .device import init_warp

            try:
                self._is_cpu = bool(init_warp().get_device(self.device).is_cpu)
            except (RuntimeError, ValueError) as e:
                raise OptionError(f"--device: {e}") from None
        if record or not self._is_cpu:
            return [(0, n)]
        return world_chunks(n, self.threads if self.threads is not None else cpu_threads())

    def __call__(self, X, record: bool = False) -> Evaluation:
        return self.simulate(*self.candidates(X), record=record)

    def candidates(self, X) -> tuple:
        """(inertials, start) of the candidates X (N, dim): what their worlds get — ``params.engine_inertials(X)``
        and ``params.initial_state(X)`` (None: the target's state) — the parameterization's part of a call, on
        the host; :meth:`simulate` is the engine's."""
        X = np.atleast_2d(np.asarray(X, float))
        init = getattr(self.params, "initial_state", None)
        return self.params.engine_inertials(X), (init(X) if init is not None else None)

    def simulate(self, inertials: tuple, start: tuple | None = None, record: bool = False) -> Evaluation:
        """Simulate and score one world per candidate: ``inertials`` (mass (N, B), com (N, B, 3), inertia
        (N, B, 3, 3)) as :meth:`Engine.set_inertial`, ``start`` = (qpos (N, nq), qvel (N, nv)) or None."""
        n = len(inertials[0])
        chunks = self._chunks(n, record)
        engines = [self.engine(n, None if len(chunks) == 1 else c) for c in chunks]  # built on this thread

        def run(k):
            (a, b), (eng, dl) = chunks[k], engines[k]
            eng.set_inertial(*(arr[a:b] for arr in inertials))
            eng.reset(*((self.target.qpos0, self.target.qvel0) if start is None else (start[0][a:b], start[1][a:b])))
            eng.set_controller_state(stance=self.target.start_stance, phase=self.target.start_phase)
            rec = eng.simulate_on_device(dl.seconds, self.record_dt)
            total, terms, fell = dl(rec)
            return total, terms, fell, (eng.to_recording(rec, self.record_dt) if record else None)

        if len(chunks) == 1:
            parts = [run(0)]
        else:
            with ThreadPoolExecutor(len(chunks)) as pool:  # (first launches are serialized: device.launch)
                parts = list(pool.map(run, range(len(chunks))))
        self.evaluations += n
        self.simulated_seconds += n * engines[0][1].seconds
        out = Evaluation(*(np.concatenate([p[i] for p in parts]) for i in range(3)))
        out.recording = parts[0][3]
        return out
