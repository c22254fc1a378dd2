"""Batched evaluation of candidate bodies: every candidate is one world of one simulation, the loss is computed on
the device for all of them at once.

* :class:`BodyEvaluator` — one problem (start model, controller, target), many parameter vectors: what CMA-ES
  calls once per generation. Engines are cached per batch size.
* :func:`evaluate` — the scripted-sweep API: any list of (model, controller, target) triples in one batch
  (models must share the skeleton, controllers the structure), returning losses, terms and recorded motions.
"""

from __future__ import annotations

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
    """

    def __init__(self, params: BodyParameters, controller, target: Target, options=None,
                 loss: LossConfig | None = None, record_dt: float = 1.0 / 24.0, duration: float | None = None,
                 device=None, frame_weights=None):
        self.params, self.controller, self.options = params, controller, options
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

    def engine(self, n: int):
        """(Engine, DeviceLoss) for batches of ``n`` candidates (built once per size)."""
        if n not in self._engines:
            from .engine import Engine

            eng = Engine(self.params.model, self.options, device=self.device, worlds=n, controller=self.controller)
            fw = None
            if self.frame_weights is not None:
                R = len(self.frame_weights)
                if n % R:
                    raise OptionError(f"a batch of {n} candidates is not {R} equal replica blocks")
                fw = np.repeat(self.frame_weights, n // R, axis=0)
            self._engines[n] = (eng, DeviceLoss(eng, [self.target] * n, self.loss_config, self.record_dt,
                                                reference_model=self.params.model, frame_weights=fw))
        return self._engines[n]

    def __call__(self, X, record: bool = False) -> Evaluation:
        X = np.atleast_2d(np.asarray(X, float))
        eng, dl = self.engine(len(X))
        eng.set_inertial(*self.params.engine_inertials(X))
        init = getattr(self.params, "initial_state", None)
        eng.reset(*(init(X) if init is not None else (self.target.qpos0, self.target.qvel0)))
        eng.set_controller_state(stance=self.target.start_stance, phase=self.target.start_phase)
        rec = eng.simulate_on_device(dl.seconds, self.record_dt)
        total, terms, fell = dl(rec)
        self.evaluations += len(X)
        self.simulated_seconds += len(X) * dl.seconds
        out = Evaluation(total, terms, fell)
        if record:
            out.recording = eng.to_recording(rec, self.record_dt)
        return out
