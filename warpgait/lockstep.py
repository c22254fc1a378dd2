"""Several fits of one process in lockstep: their batch evaluations gathered into one simulation.

A twin or optimize fit evaluates a small population per CMA-ES generation (λ 16: 16 worlds). On a GPU the block
schedule gives each world a multiprocessor of its own, so a generation of 16 worlds leaves most of an H100 idle and
takes as long as one of 128 (the step is latency-bound, docs/speed.md). :class:`Lockstep` runs several fits as
threads of one process; whenever every running fit is waiting on an evaluation (or ``wait_s`` passed), the waiting
batches that can share a simulation — same skeleton and contact points, the same controller, simulation options,
loss, frame spacing and target length: :func:`merge_key` — run as the worlds of one engine, each scored against its
own target, reference model, replica weights and start state, and each fit gets its own rows back. Worlds never
interact and a world's result does not depend on the batch it is in, so every fit's numbers are those it computes
alone (bit for bit on the CPU: ``tests/test_lockstep.py``).

    from warpgait.lockstep import Lockstep

    hub = Lockstep()
    results = hub.run([lambda: run_twin(...), lambda: run_twin(...)])   # each fit on its own thread

Inside :meth:`Lockstep.run` every stage evaluator a fit makes through
:meth:`~warpgait.identify.IdentifyConfig.evaluator` is a :class:`LockstepEvaluator` of the hub (a thread-local: fits
outside a hub are untouched). Batches that cannot merge still run, one simulation each, in the same round. On the
CPU a merged batch runs as one engine on the calling thread (no gain there: a CPU core's throughput does not depend
on the batch); the point is filling a GPU.
"""

from __future__ import annotations

import json
import threading
import time
from collections import OrderedDict

import numpy as np

from .engine import cuda_graphs_paused
from .population import BodyEvaluator, Evaluation

_CURRENT = threading.local()


def current() -> "Lockstep | None":
    """The hub the calling thread's fit runs in (:meth:`Lockstep.run`), or None."""
    return getattr(_CURRENT, "hub", None)


def _skeleton(model) -> str:
    """The model without its inertial parameters (which every world sets for itself): bodies, joints, frames,
    limits, contact points."""
    inertial = ("mass", "com", "inertia", "inertia_quat")
    return json.dumps([{k: v for k, v in b.to_dict().items() if k not in inertial}
                       for b in model.in_dfs_order().bodies], sort_keys=True)


def merge_key(ev: BodyEvaluator) -> tuple:
    """What the batches of two evaluators must share to be worlds of one simulation: the skeleton (not the masses
    and inertias), the controller (all of it: a batch takes one controller's settings), the simulation options,
    the loss, the frame spacing, the target's number of frames (the simulated time and the fall check), the
    schedule and the device."""
    key = getattr(ev, "_merge_key", None)
    if key is None:
        ctl = json.dumps(ev.controller.to_dict(), sort_keys=True, default=str) if ev.controller is not None else ""
        key = (_skeleton(ev.params.model), ctl, repr(ev.options), repr(ev.loss_config), float(ev.record_dt),
               int(ev.target.num_frames), ev.schedule, str(ev.device))
        ev._merge_key = key
    return key


class _Request:
    __slots__ = ("evaluator", "inertials", "start", "result", "error", "done", "merged")

    def __init__(self, evaluator, inertials, start):
        self.evaluator, self.inertials, self.start = evaluator, inertials, start
        self.result = self.error = None
        self.done = False
        self.merged = False  # simulated in a merged batch (else by its own evaluator, which counted it)


class LockstepEvaluator:
    """A :class:`~warpgait.population.BodyEvaluator` whose batches run through a :class:`Lockstep` hub (same
    arguments, same results). ``record=True`` calls run alone."""

    def __init__(self, hub: "Lockstep", *args, **kwargs):
        self.hub = hub
        self.host = BodyEvaluator(*args, **kwargs)

    def __getattr__(self, name):  # params, target, frame_weights, controller, options … as the host's
        return getattr(self.host, name)

    @property
    def evaluations(self) -> int:
        return self.host.evaluations

    def candidates(self, X):
        return self.host.candidates(X)

    def simulate(self, inertials, start=None, record: bool = False) -> Evaluation:
        if record:
            return self.host.simulate(inertials, start, record=True)
        out, merged = self.hub.submit(self.host, inertials, start)
        if merged:  # (a batch simulated alone was counted by the host evaluator itself)
            self.host.evaluations += len(inertials[0])
            self.host.simulated_seconds += len(inertials[0]) * (self.host.target.num_frames - 1) * self.host.record_dt
        return out

    def __call__(self, X, record: bool = False) -> Evaluation:
        return self.simulate(*self.candidates(X), record=record)

    def losses(self, X) -> np.ndarray:
        return self(X).loss


class Lockstep:
    """Runs fits as threads whose evaluations are gathered into shared simulations (module docstring).

    Args:
        wait_s: how long a waiting batch waits for the other running fits' batches before it runs with those
            that came (a fit may be busy elsewhere: its CMA-ES update, a checkpoint, waiting for a file).
        cache: merged engines kept (a fit's stages repeat the same batch compositions generation after
            generation).
    """

    def __init__(self, wait_s: float = 0.5, cache: int = 8):
        self.wait_s = float(wait_s)
        self._cv = threading.Condition()
        self._pending: list = []
        self._active = 0
        self._running = False
        self._engines: OrderedDict = OrderedDict()
        self._cache = int(cache)
        self.simulations = 0  # merged simulations run
        self.batches = 0  # evaluator batches served
        self.worlds = 0

    # -- fits -------------------------------------------------------------------------------------------------------
    def run(self, jobs) -> list:
        """Run each callable on its own thread inside this hub; their results in order. The first error any job
        raised is raised after all have finished."""
        jobs = list(jobs)
        results = [None] * len(jobs)
        errors = [None] * len(jobs)

        def body(k):
            _CURRENT.hub = self
            try:
                results[k] = jobs[k]()
            except BaseException as e:  # noqa: BLE001 — re-raised in the caller's thread
                errors[k] = e
            finally:
                _CURRENT.hub = None
                with self._cv:
                    self._active -= 1
                    self._cv.notify_all()

        with self._cv:
            self._active += len(jobs)
        threads = [threading.Thread(target=body, args=(k,), name=f"lockstep-{k}", daemon=True)
                   for k in range(len(jobs))]
        with cuda_graphs_paused():  # the fits' threads simulate on one device at once
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        for e in errors:
            if e is not None:
                raise e
        return results

    def evaluator(self, *args, **kwargs) -> LockstepEvaluator:
        """A :class:`LockstepEvaluator` of this hub (arguments as :class:`~warpgait.population.BodyEvaluator`)."""
        return LockstepEvaluator(self, *args, **kwargs)

    # -- rounds -----------------------------------------------------------------------------------------------------
    def submit(self, ev: BodyEvaluator, inertials, start) -> tuple:
        """Evaluate one batch of ``ev`` (as :meth:`BodyEvaluator.simulate`) in the next round: (the
        :class:`~warpgait.population.Evaluation`, whether it ran in a merged simulation)."""
        req = _Request(ev, inertials, start)
        with self._cv:
            self._pending.append(req)
            self._cv.notify_all()
            deadline = time.monotonic() + self.wait_s
            while not req.done:
                ready = len(self._pending) >= self._active or time.monotonic() >= deadline
                if not self._running and self._pending and ready:
                    batch, self._pending = self._pending, []
                    self._running = True
                    self._cv.release()
                    try:
                        self._round(batch)
                    finally:
                        self._cv.acquire()
                        self._running = False
                        self._cv.notify_all()
                    deadline = time.monotonic() + self.wait_s
                else:
                    self._cv.wait(timeout=max(deadline - time.monotonic(), 1e-3))
        if req.error is not None:
            raise req.error
        return req.result, req.merged

    def _round(self, batch: list) -> None:
        """Every request of ``batch`` done: its rows of its group's merged simulation, or — when that simulation
        fails — its own simulation's result or error (each waiting fit raises its own; no request is left
        waiting)."""
        try:
            groups: dict = {}
            for req in batch:
                groups.setdefault(merge_key(req.evaluator), []).append(req)
            for reqs in groups.values():
                try:
                    outs = self._simulate_merged(reqs)
                    for req, out in zip(reqs, outs):
                        req.result, req.merged = out, True
                except Exception:  # noqa: BLE001 — one batch's fault must not fail the others: each alone
                    for req in reqs:
                        try:
                            req.result = req.evaluator.simulate(req.inertials, req.start)
                        except Exception as e:  # noqa: BLE001 — raised in its own fit's thread
                            req.error = e
                for req in reqs:
                    req.done = True
        except BaseException as e:  # noqa: BLE001 — grouping failed: every request gets the error
            for req in batch:
                if not req.done:
                    req.error, req.done = e, True

    def _simulate_merged(self, reqs: list) -> list:
        sizes = [len(r.inertials[0]) for r in reqs]
        self.simulations += 1
        self.batches += len(reqs)
        self.worlds += sum(sizes)
        eng, dl = self._engine(reqs, sizes)
        inertials = tuple(np.concatenate([np.asarray(r.inertials[k]) for r in reqs]) for k in range(3))
        starts = [r.start if r.start is not None else
                  (np.tile(r.evaluator.target.qpos0, (n, 1)), np.tile(r.evaluator.target.qvel0, (n, 1)))
                  for r, n in zip(reqs, sizes)]
        eng.set_inertial(*inertials)
        eng.reset(np.concatenate([np.atleast_2d(s[0]) for s in starts]),
                  np.concatenate([np.atleast_2d(s[1]) for s in starts]))
        eng.set_controller_state(
            stance=np.concatenate([np.full(n, _stance_code(r.evaluator.target.start_stance), np.int32)
                                   for r, n in zip(reqs, sizes)]),
            phase=np.concatenate([np.full(n, float(r.evaluator.target.start_phase)) for r, n in zip(reqs, sizes)]))
        rec = eng.simulate_on_device(dl.seconds, reqs[0].evaluator.record_dt)
        total, terms, fell = dl(rec)
        outs, a = [], 0
        for n in sizes:
            outs.append(Evaluation(total[a:a + n], terms[a:a + n], fell[a:a + n]))
            a += n
        return outs

    def _engine(self, reqs: list, sizes: list):
        """(Engine, DeviceLoss) for these evaluators' batches of these sizes, built once per composition."""
        key = tuple((id(r.evaluator), n) for r, n in zip(reqs, sizes))
        hit = self._engines.get(key)
        if hit is not None and all(h is r.evaluator for h, r in zip(hit[2], reqs)):
            self._engines.move_to_end(key)
            return hit[0], hit[1]
        from .engine import Engine
        from .loss import DeviceLoss

        first = reqs[0].evaluator
        N = sum(sizes)
        eng = Engine(first.params.model, first.options, device=first.device, worlds=N, controller=first.controller,
                     schedule=first.schedule)
        targets, refs, weights = [], [], []
        for r, n in zip(reqs, sizes):
            ev = r.evaluator
            targets += [ev.target] * n
            refs += [ev.params.model] * n
            F = ev.target.num_frames
            if ev.frame_weights is None:
                weights.append(np.ones((n, F)))
            else:
                R = len(ev.frame_weights)
                if n % R:
                    from .errors import OptionError

                    raise OptionError(f"a batch of {n} candidates is not {R} equal replica blocks")
                weights.append(np.repeat(ev.frame_weights, n // R, axis=0))
        dl = DeviceLoss(eng, targets, first.loss_config, first.record_dt, reference_model=refs,
                        frame_weights=np.concatenate(weights))
        self._engines[key] = (eng, dl, [r.evaluator for r in reqs])
        while len(self._engines) > self._cache:
            self._engines.popitem(last=False)
        return eng, dl


def _stance_code(stance) -> int:
    return {"left": 0, "right": 1}.get(stance, stance)


__all__ = ["Lockstep", "LockstepEvaluator", "current", "merge_key"]
