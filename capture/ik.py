"""Inverse kinematics: the model pose whose Kinect landmarks best match a captured frame (weighted least squares
over all 25 landmarks at once, Levenberg-Marquardt in the joints' tangent space).

Segment-by-segment rotations (:mod:`warpgait.capture.motion`) use two or three landmarks per body, so a short
segment's noise becomes a large angle error; fitting the whole skeleton at once spreads each landmark's noise
over every joint it constrains. Residuals weigh by the landmarks' noise (1/σ², inferred ones at 2σ, lost ones
not at all), and a prior toward the initial pose (``prior_sd`` per DOF) keeps directions the landmarks barely
see — a foot's inversion, a straight limb's twist — near where the segment-wise estimate put them.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import forward_kinematics_batch
from ..model import Model, quat_to_matrix
from .kinect import INFERRED, JOINTS, TRACKED


def retract(model: Model, q: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """q ⊕ delta (delta in qvel layout: root translation in world, rotations in body/child frames)."""
    return retract_batch(model, np.asarray(q, float)[None], np.asarray(delta, float)[None])[0]


class LandmarkModel:
    """Kinect landmark positions of a model for any qpos (numpy FK)."""

    def __init__(self, model: Model):
        from .personal import kinect_landmarks

        self.model = model
        lm = kinect_landmarks(model)
        names = model.body_names
        self.body = np.array([names.index(lm[j][0]) for j in JOINTS])
        self.point = np.array([lm[j][1] for j in JOINTS])

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Landmarks (25, 3) [m] of one pose ``q`` (nq,)."""
        return self.batch(np.asarray(q, float)[None])[0]

    def batch(self, q: np.ndarray) -> np.ndarray:
        """Landmarks (N, 25, 3) [m] of poses ``q`` (N, nq)."""
        pos, rot = forward_kinematics_batch(self.model, q)
        return pos[:, self.body] + np.einsum("njab,jb->nja", rot[:, self.body], self.point)


def _limited_coordinates(model: Model) -> tuple:
    """(qpos indices, qvel indices, lower, upper) of the hinge and universal coordinates with finite limits."""
    qi, vi, lo, hi = [], [], [], []
    qs, vs = model.q_starts(), model.v_starts()
    for i, b in enumerate(model.bodies):
        j = b.joint
        if j.type in ("hinge", "universal"):
            for k in range(j.nv):
                if np.isfinite(j.lower[k]) or np.isfinite(j.upper[k]):
                    qi.append(qs[i] + k)
                    vi.append(vs[i] + k)
                    lo.append(j.lower[k])
                    hi.append(j.upper[k])
    return np.array(qi, int), np.array(vi, int), np.array(lo, float), np.array(hi, float)


def _quat_mul_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def _exp_batch(r: np.ndarray) -> np.ndarray:
    a = np.linalg.norm(r, axis=-1, keepdims=True)
    small = a < 1e-12
    safe = np.where(small, 1.0, a)
    q = np.concatenate([np.where(small, 1.0, np.cos(0.5 * a)), np.where(small, 0.5 * r, np.sin(0.5 * a) / safe * r)],
                       -1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def retract_batch(model: Model, q: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """q ⊕ delta of many poses at once, ``q`` (N, nq), ``delta`` (N, nv) in qvel layout: translations and joint
    angles add, a quaternion q becomes q ⊗ exp(δ/2) (δ in the body's or child's frame)."""
    out = q.copy()
    qs, vs = model.q_starts(), model.v_starts()
    for i, b in enumerate(model.bodies):
        t = b.joint.type
        if t == "free":
            out[:, qs[i]:qs[i] + 3] += delta[:, vs[i]:vs[i] + 3]
            out[:, qs[i] + 3:qs[i] + 7] = _quat_mul_batch(q[:, qs[i] + 3:qs[i] + 7], _exp_batch(delta[:, vs[i] + 3:vs[i] + 6]))
        elif t == "ball":
            out[:, qs[i]:qs[i] + 4] = _quat_mul_batch(q[:, qs[i]:qs[i] + 4], _exp_batch(delta[:, vs[i]:vs[i] + 3]))
        else:
            out[:, qs[i]:qs[i] + b.joint.nv] += delta[:, vs[i]:vs[i] + b.joint.nv]
    return out


def fit_frames(model: Model, positions: np.ndarray, tracking: np.ndarray, q_init: np.ndarray,
               sigma: np.ndarray | float = 0.01, prior_sd: np.ndarray | float = 0.5, iterations: int = 6,
               damping: float = 1e-4) -> np.ndarray:
    """qpos (F, nq) fitting landmark ``positions`` (F, 25, 3) [m], starting from (and held by a prior at)
    ``q_init``.

    Maximum a posteriori per frame: landmark residuals weigh 1/σ² with ``sigma`` (25,) or scalar the landmarks'
    noise SD [m] (:func:`warpgait.capture.noise.landmark_noise`; × 2 where inferred, lost ones not at all), and
    each tangent coordinate's offset from ``q_init`` weighs 1/``prior_sd``² [rad or m] (scalar or (nv,)). Hinge
    and universal coordinates stay within the joints' limits (each step is projected onto them). Gauss-Newton
    with a finite-difference Jacobian, every frame at once (vectorized over frames; a frame stops when its step
    is below 1e-7).
    """
    lm = LandmarkModel(model)
    nv = model.nv
    F = len(positions)
    eps = 1e-6
    sigma = np.broadcast_to(np.asarray(sigma, float), (len(JOINTS),))
    scale = float(np.median(sigma)) ** 2  # solve in units of the median landmark's noise (conditioning)
    prior = np.broadcast_to(1.0 / np.asarray(prior_sd, float) ** 2, (nv,)) * scale
    qi, vi, lo, hi = _limited_coordinates(model)
    w = scale / sigma ** 2 * np.where(tracking == TRACKED, 1.0, np.where(tracking == INFERRED, 0.25, 0.0))
    ok = np.isfinite(positions).all(-1) & (w > 0)
    sw = np.where(ok, np.sqrt(w), 0.0)[..., None]  # (F, 25, 1); lost landmarks weigh 0
    target = np.where(ok[..., None], positions, 0.0)
    q = np.array(q_init, float)
    q[:, qi] = np.clip(q[:, qi], lo, hi)
    acc = np.zeros((F, nv))  # tangent offset from the initial pose (for the prior)
    active = np.arange(F)
    H_diag = prior + damping
    for _ in range(iterations):
        if not len(active):
            break
        qa = q[active]
        n = len(active)
        base = lm.batch(qa)  # (n, 25, 3)
        r = ((base - target[active]) * sw[active]).reshape(n, -1)
        # the Jacobian column of every tangent coordinate: all frames' perturbed poses in one FK
        d = np.zeros((nv, n, nv))
        d[np.arange(nv), :, np.arange(nv)] = eps
        moved = lm.batch(retract_batch(model, np.tile(qa, (nv, 1)), d.reshape(nv * n, nv))).reshape(nv, n, -1, 3)
        J = np.moveaxis((((moved - base) * sw[active]).reshape(nv, n, -1)) / eps, 0, -1)  # (n, 75, nv)
        H = np.einsum("fri,frj->fij", J, J) + np.diag(H_diag)
        g = np.einsum("fri,fr->fi", J, r) + prior * acc[active]
        step = -np.linalg.solve(H, g[..., None])[..., 0]
        qn = retract_batch(model, qa, step)
        qn[:, qi] = np.clip(qn[:, qi], lo, hi)  # joint limits: project (a lost knee landmark must not bend it back)
        q[active] = qn
        acc[active] += step
        acc[np.ix_(active, vi)] = qn[:, qi] - q_init[active][:, qi]
        active = active[np.abs(step).max(1) >= 1e-7]
    return q


def landmark_rms(model: Model, positions: np.ndarray, qpos: np.ndarray) -> float:
    """RMS distance [m] between captured landmarks and the model's, over finite samples."""
    lm = LandmarkModel(model)
    d = lm.batch(np.asarray(qpos, float)) - positions
    d = np.linalg.norm(d, axis=-1)
    return float(np.sqrt(np.nanmean(d ** 2)))


__all__ = ["fit_frames", "retract", "retract_batch", "LandmarkModel", "landmark_rms", "quat_to_matrix"]
