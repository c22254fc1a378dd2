"""Synthetic Kinect v2: 25-joint positions of a simulated motion as a Kinect would report them.

From body poses (a warpgait recording: ``body_pos`` (F, B, 3), ``body_quat`` (F, B, 4), ``time`` (F,)) the
Kinect landmarks of :func:`warpgait.capture.personal.kinect_landmarks` are placed on the bodies, resampled to
``fps`` (30 Hz), moved into Kinect camera space (the sensor stands ``sensor_ahead`` metres in front of the
walk's end at ``sensor_height``, facing the subject, who walks toward it facing −Z), and corrupted:

* isotropic Gaussian noise with a per-axis standard deviation of ``noise`` metres (default 0.015), ×
  ``foot_noise_factor`` (2) at the ankles and feet, × 2 more on inferred joints;
* tracking states: each joint is inferred (state 1) in short bursts with probability ``inferred_rate`` per frame,
  and lost (state 0, written as zeros) in bursts of 2–6 frames with probability ``dropout_rate`` per frame.

The result is a :class:`~warpgait.capture.recording.Capture` in camera space; write it in the documented
warpgait CSV with :func:`~warpgait.capture.readers.write_warpgait_csv`. Its report holds the exact world → camera
map (``world_to_camera``: ``cam = matrix · p + offset``), which twin experiments use to register a capture's
calibrated frame with the simulation's.
"""

from __future__ import annotations

import numpy as np

from ..model import quat_to_matrix
from .kinect import INFERRED, JOINTS, NOT_TRACKED, TRACKED
from .personal import kinect_landmarks
from .recording import Capture

FOOT_JOINTS = ("AnkleLeft", "AnkleRight", "FootLeft", "FootRight")


def landmark_positions(model, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """(F, 25, 3) world positions of the Kinect landmarks on ``model`` for body poses (F, B, 3/4)."""
    lm = kinect_landmarks(model)
    names = model.body_names
    F = body_pos.shape[0]
    out = np.empty((F, len(JOINTS), 3))
    for j, joint in enumerate(JOINTS):
        body, p = lm[joint]
        i = names.index(body)
        R = np.array([quat_to_matrix(q) for q in body_quat[:, i]])
        out[:, j] = body_pos[:, i] + R @ p
    return out


def synthetic_kinect(model, time: np.ndarray, body_pos: np.ndarray, body_quat: np.ndarray, fps: float = 30.0,
                     noise: float = 0.015, foot_noise_factor: float = 2.0, inferred_rate: float = 0.01,
                     dropout_rate: float = 0.002, sensor_ahead: float = 1.0, sensor_height: float = 0.8,
                     seed: int = 0) -> Capture:
    """Kinect camera-space capture of a motion (see the module docstring)."""
    rng = np.random.default_rng(seed)
    world = landmark_positions(model, body_pos, body_quat)
    t = np.arange(0.0, time[-1] - time[0] + 1e-9, 1.0 / fps)
    P = np.empty((len(t), len(JOINTS), 3))
    for j in range(len(JOINTS)):
        for k in range(3):
            P[:, j, k] = np.interp(t, time - time[0], world[:, j, k])
    # camera space: 180° about Y relative to the walking direction (+Z), sensor ahead of the walk
    z_sensor = np.nanmax(P[..., 2]) + sensor_ahead
    A = np.diag([-1.0, 1.0, -1.0])
    b = np.array([0.0, -sensor_height, z_sensor])
    cam = P @ A.T + b
    F, J = cam.shape[:2]
    states = np.full((F, J), TRACKED, np.int8)

    def bursts(rate, lo, hi, value):
        for j in range(J):
            f = 0
            while f < F:
                if rng.random() < rate:
                    n = int(rng.integers(lo, hi + 1))
                    states[f:f + n, j] = np.minimum(states[f:f + n, j], value)
                    f += n
                f += 1

    bursts(inferred_rate, 2, 8, INFERRED)
    bursts(dropout_rate, 2, 6, NOT_TRACKED)
    sigma = np.full((F, J), noise)
    for name in FOOT_JOINTS:
        sigma[:, JOINTS.index(name)] *= foot_noise_factor
    sigma[states == INFERRED] *= 2.0
    cam = cam + rng.normal(size=cam.shape) * sigma[..., None]
    cam[states == NOT_TRACKED] = np.nan
    return Capture(t, cam, states, "kinect_camera", source="synthetic-kinect",
                   report={"format": "synthetic", "noise_m": noise, "fps": fps, "seed": seed,
                           "world_to_camera": {"matrix": A.tolist(), "offset": b.tolist()},
                           "dropped_samples": int((states == NOT_TRACKED).sum()),
                           "inferred_samples": int((states == INFERRED).sum())})
