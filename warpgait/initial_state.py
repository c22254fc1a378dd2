"""The initial state of a capture as nuisance parameters (fitted, not trusted).

A capture's initial state — estimated from noisy landmarks at one frame — decides where the simulated walk goes:
a few degrees of pelvis heading at 1.2 m/s is a sideways drift of several cm/s, which a fit of the body would then
explain with wrong masses (a heavier trunk damps it). :class:`InitialStateParameters` perturbs the capture's state
by a root heading (yaw about +Y of the whole initial pose and velocity), a root height, a root linear velocity
(world frame) and a root angular velocity (pelvis frame); :func:`fit_initial_state` fits them with CMA-ES for one
model over the first seconds of the walk (one batch per generation), and returns the target with its fitted state.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import OptionError
from .loss import Target, _quat_mul_left

#: default half-ranges of the nuisance parameters
DEFAULT_RANGES = {"yaw": 0.15, "height": 0.03, "vx": 0.3, "vy": 0.2, "vz": 0.3, "wx": 0.8, "wy": 0.8, "wz": 0.8}
UNITS = {"yaw": "rad", "height": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s", "wx": "rad/s", "wy": "rad/s",
         "wz": "rad/s"}


class InitialStateParameters:
    """Parameter vectors x ∈ [0, 1]^8 (0.5 = the capture's own state) ↦ initial states, each component
    ``start + (2x − 1)·range`` (:data:`DEFAULT_RANGES`); the body model is fixed (``model``)."""

    def __init__(self, model, qpos0, qvel0, ranges: dict | None = None):
        self.model = model
        self.qpos0, self.qvel0 = np.asarray(qpos0, float), np.asarray(qvel0, float)
        self.ranges = dict(DEFAULT_RANGES, **(ranges or {}))
        bad = [k for k in self.ranges if k not in DEFAULT_RANGES]
        if bad:
            raise OptionError(f"initial-state ranges: unknown component(s) {', '.join(bad)} "
                              f"(known: {', '.join(DEFAULT_RANGES)})")
        self.names = list(DEFAULT_RANGES)
        self.half = np.array([self.ranges[k] for k in self.names])
        self._inertials = None

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def x0(self) -> np.ndarray:
        return np.full(self.dim, 0.5)

    def offsets(self, X) -> np.ndarray:
        """(N, 8) offsets in physical units (:data:`UNITS`)."""
        X = np.clip(np.atleast_2d(np.asarray(X, float)), 0.0, 1.0)
        return (2.0 * X - 1.0) * self.half

    def initial_state(self, X) -> tuple:
        """(qpos (N, nq), qvel (N, nv)) of parameter vectors X (N, 8)."""
        d = self.offsets(X)
        N = len(d)
        Q = np.broadcast_to(self.qpos0, (N, len(self.qpos0))).copy()
        V = np.broadcast_to(self.qvel0, (N, len(self.qvel0))).copy()
        for n in range(N):
            yaw = d[n, 0]
            c, s = np.cos(yaw), np.sin(yaw)
            Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
            Q[n, 3:7] = _quat_mul_left(np.array([np.cos(yaw / 2), 0.0, np.sin(yaw / 2), 0.0]), Q[n, 3:7][None])[0]
            Q[n, 1] += d[n, 1]
            V[n, 0:3] = Ry @ V[n, 0:3] + d[n, 2:5]
            V[n, 3:6] = V[n, 3:6] + d[n, 5:8]  # pelvis frame: unchanged by the heading rotation
        return Q, V

    def engine_inertials(self, X) -> tuple:
        if self._inertials is None:
            from .params import model_inertials

            self._inertials = model_inertials(self.model)
        N = len(np.atleast_2d(X))
        return tuple(np.broadcast_to(a, (N,) + a.shape) for a in self._inertials)

    def describe(self) -> list:
        return [{"name": k, "lower": -h, "upper": h, "start": 0.0, "unit": UNITS[k]} for k, h in zip(self.names, self.half)]


@dataclass
class InitialStateFit:
    """The fitted state: offsets (physical units, :data:`UNITS`), loss before/after over the fitted horizon, the
    target carrying the fitted state, the sideways drift [m/s] of the walk over the whole target before/after."""

    offsets: dict
    loss_before: float
    loss_after: float
    target: Target
    evaluations: int
    seconds: float
    drift_before: dict | None = None
    drift_after: dict | None = None

    def to_dict(self) -> dict:
        return {"offsets": self.offsets, "units": UNITS, "loss_before": self.loss_before,
                "loss_after": self.loss_after, "horizon_s": self.seconds, "evaluations": self.evaluations,
                "drift_before": self.drift_before, "drift_after": self.drift_after}


def sideways_drift(recording, target: Target, world: int = 0) -> dict:
    """Mean sideways (X) velocity [m/s] of the simulated and the target pelvis over the target's duration (end
    minus start over time; a fall counts up to its last frame)."""
    F = min(target.num_frames, recording.num_frames)
    T = target.time[F - 1] - target.time[0]
    sim = (recording.body_pos[world, F - 1, 0, 0] - recording.body_pos[world, 0, 0, 0]) / T
    tgt = (target.body_pos[F - 1, 0, 0] - target.body_pos[0, 0, 0]) / T
    return {"simulated_mps": float(sim), "target_mps": float(tgt), "difference_mps": float(sim - tgt)}


def fit_initial_state(model, controller, target: Target, cfg, seconds: float = 1.5, checkpoint=None,
                      progress: bool = True, label: str = "initial-state", measure_drift: bool = True):
    """Fit :class:`InitialStateParameters` for ``model`` walking ``target`` over its first ``seconds`` with
    CMA-ES (``cfg``: an :class:`~warpgait.identify.IdentifyConfig`; its loss and simulation options; CMA-ES with
    σ0 0.15, ``cfg.initial_state_generations`` generations). Returns :class:`InitialStateFit`."""
    from .optimize import minimize

    P = InitialStateParameters(model, target.qpos0, target.qvel0)
    horizon = min(seconds, target.duration)
    ev = cfg.evaluator(P, controller, target, horizon)
    cma = replace(cfg.cma, sigma0=0.15, generations=cfg.initial_state_generations, restarts=0, popsize=None)
    res = minimize(lambda X: ev(X).loss, P.x0, cma, checkpoint=checkpoint, progress=progress, label=label,
                   fall_loss=cfg.loss.fall_value(ev.target.duration))
    before = float(ev(P.x0[None]).loss[0])
    q0, v0 = P.initial_state(res.x_best[None])
    fitted = replace(target, qpos0=q0[0], qvel0=v0[0], meta=dict(target.meta, initial_state="fitted"))
    off = dict(zip(P.names, P.offsets(res.x_best[None])[0].tolist()))
    out = InitialStateFit(off, before, float(res.f_best), fitted, res.evaluations + 1, horizon)
    if measure_drift:
        whole = cfg.evaluator(P, controller, target, cfg.duration)
        both = whole(np.stack([P.x0, res.x_best]), record=True)
        full = whole.target
        out.drift_before = sideways_drift(both.recording, full, 0)
        out.drift_after = sideways_drift(both.recording, full, 1)
    return out


__all__ = ["InitialStateParameters", "InitialStateFit", "fit_initial_state", "sideways_drift", "DEFAULT_RANGES"]
