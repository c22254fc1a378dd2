"""Recorded motions and their NPZ file format.

NPZ arrays (``W`` worlds, ``F`` frames, ``B`` bodies, ``C`` contact points; SI units, world frame
X left, Y up, Z forward):

=================  ============  =================================================================
name               shape         meaning
=================  ============  =================================================================
time               (W, F)        simulation time [s]
qpos               (W, F, nq)    MuJoCo layout of the exported MJCF: root position [m], root quaternion
                                 (w, x, y, z), ball quaternions (w, x, y, z), hinge angles [rad]
qvel               (W, F, nv)    root linear velocity in world [m/s], root angular velocity in the root
                                 frame [rad/s], ball angular velocities in the child frame, hinge rates
tau                (W, F, nv)    generalized forces applied by control, damping and joint limits
                                 (root entries: feed-forward only) [N, N·m]
body_pos           (W, F, B, 3)  body-frame origins [m]
body_quat          (W, F, B, 4)  body orientations (w, x, y, z)
com_pos, com_vel   (W, F, 3)     whole-body centre of mass [m] and its velocity [m/s]
contact_pos        (W, F, C, 3)  contact points [m]
contact_force      (W, F, C, 3)  ground force on each contact point [N] at the frame's instant
contact_force_mean (W, F, C, 3)  its mean over the interval since the previous frame (impulse / time) [N]:
                                 what a force plate filtered to the frame rate measures (frame 0: instantaneous)
contact_depth      (W, F, C)     penetration below y = 0 [m] (> 0 in contact)
contact_body       (C,)          body index of each contact point
contact_normal     (3,)          ground normal (0, 1, 0) of every contact
foot_contact       (W, F, K)     True where a contact body (sorted indices of contact_body: the feet) is loaded
stance             (W, F)        controller stance, 0 left, 1 right (only with a controller; else shape (0, 0))
fsm_state, phase   (W, F)        controller state index and phase in [0, 1]
target             (W, F, B, 4)  desired joint rotations (w, x, y, z) in each joint's frame (body 0: the
                                 pelvis's desired world orientation)
terminated         (W, F)        termination reason code so far (0 running, 1 fall, 2 body contact,
                                 3 heading, 4 leg crossing, 5 non-finite)
meta               ()            JSON: body_names, qpos_names, qvel_names, dt, record_dt, model name
=================  ============  =================================================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import WarpgaitError

ARRAYS = ("time", "qpos", "qvel", "tau", "body_pos", "body_quat", "com_pos", "com_vel", "contact_pos",
          "contact_force", "contact_force_mean", "contact_depth", "stance", "fsm_state", "phase", "target",
          "terminated")
#: arrays a file written before they existed may lack, and what stands in for them
OPTIONAL_ARRAYS = {"contact_force_mean": "contact_force"}


def coordinate_names(model) -> tuple:
    """Names of qpos and qvel entries, e.g. ``pelvis:qw``, ``knee`` entries ``shank_l:0``."""
    qn, vn = [], []
    for b in model.bodies:
        t = b.joint.type
        if t == "free":
            qn += [f"{b.name}:{s}" for s in ("x", "y", "z", "qw", "qx", "qy", "qz")]
            vn += [f"{b.name}:{s}" for s in ("vx", "vy", "vz", "wx", "wy", "wz")]
        elif t == "ball":
            qn += [f"{b.name}:{s}" for s in ("qw", "qx", "qy", "qz")]
            vn += [f"{b.name}:{s}" for s in ("wx", "wy", "wz")]
        else:
            qn += [f"{b.name}:{k}" for k in range(b.joint.nv)]
            vn += [f"{b.name}:{k}" for k in range(b.joint.nv)]
    return qn, vn


@dataclass
class Recording:
    """A recorded batch of motions; every array is (W, F, ...) (see the module docstring)."""

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    tau: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    com_pos: np.ndarray
    com_vel: np.ndarray
    contact_pos: np.ndarray
    contact_force: np.ndarray
    contact_force_mean: np.ndarray
    contact_depth: np.ndarray
    stance: np.ndarray
    fsm_state: np.ndarray
    phase: np.ndarray
    target: np.ndarray
    terminated: np.ndarray
    contact_body: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def num_worlds(self) -> int:
        return self.qpos.shape[0]

    @property
    def num_frames(self) -> int:
        return self.qpos.shape[1]

    @property
    def body_names(self) -> list:
        return list(self.meta.get("body_names", []))

    @property
    def record_dt(self) -> float:
        return float(self.meta["record_dt"])

    @staticmethod
    def from_device(rec, model, record_dt: float, dt: float) -> "Recording":
        qn, vn = coordinate_names(model)
        cb = [i for i, b in enumerate(model.bodies) for _ in range(len(b.contact_points))]
        return Recording(
            # copies: on the CPU numpy() is a view of the engine's record buffers, which the next simulation reuses
            **{name: getattr(rec, name).numpy().copy() for name in ARRAYS},
            contact_body=np.array(cb, dtype=np.int32),
            meta={"body_names": model.body_names, "qpos_names": qn, "qvel_names": vn, "dt": dt,
                  "record_dt": record_dt, "model": model.name},
        )

    def world(self, w: int) -> "Recording":
        """The recording of world ``w`` alone (arrays keep a leading axis of length 1)."""
        return Recording(**{n: getattr(self, n)[w:w + 1] for n in ARRAYS}, contact_body=self.contact_body,
                         meta=dict(self.meta))

    def frames_simulated(self, w: int = 0) -> int:
        """Frames of world ``w`` up to the one where it stopped (a terminated world is frozen: its later frames
        repeat its last state and time), all of them if it ran to the end."""
        t = np.asarray(self.time[w], float)
        stopped = np.flatnonzero(~(np.diff(t) > 0))
        return int(stopped[0] + 1) if stopped.size else int(t.shape[0])

    @property
    def foot_contact(self) -> np.ndarray:
        """(W, F, K) True where any contact point of the k-th contact body (sorted: the feet) carries load."""
        bodies = np.unique(self.contact_body)
        fy = self.contact_force[..., 1]
        if len(bodies) == 0:  # a model without contact points
            return np.zeros(fy.shape[:2] + (0,), bool)
        return np.stack([(fy[..., self.contact_body == b] > 0).any(-1) for b in bodies], axis=-1)

    def foot_forces(self, feet=("foot_l", "foot_r"), mean: bool = True) -> np.ndarray:
        """(W, F, len(feet), 3) ground reaction on each foot [N]: the sum over its contact points of the
        interval-mean force (``mean``, what a force plate under that foot measures) or the instantaneous one."""
        names = self.body_names
        force = self.contact_force_mean if mean else self.contact_force
        out = np.zeros(force.shape[:2] + (len(feet), 3))
        for i, foot in enumerate(feet):
            if foot not in names:
                raise WarpgaitError(f"foot_forces: the recording has no body {foot!r}")
            out[:, :, i] = force[:, :, self.contact_body == names.index(foot)].sum(2)
        return out

    def save_npz(self, path) -> Path:
        from .runfolder import atomic_save_npz
        return atomic_save_npz(path, **{n: getattr(self, n) for n in ARRAYS}, contact_body=self.contact_body,
                               contact_normal=np.array([0.0, 1.0, 0.0]), foot_contact=self.foot_contact,
                               meta=np.array(json.dumps(self.meta)))

    @staticmethod
    def load_npz(path) -> "Recording":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [n for n in ARRAYS + ("contact_body", "meta")
                           if n not in z.files and n not in OPTIONAL_ARRAYS]
                if missing:
                    raise WarpgaitError(f"{path}: not a warpgait recording (missing arrays: {', '.join(missing)})")
                data = {n: z[n] if n in z.files else z[OPTIONAL_ARRAYS[n]] for n in ARRAYS}
                return Recording(**data, contact_body=z["contact_body"], meta=json.loads(str(z["meta"])))
        except (OSError, ValueError) as e:
            raise WarpgaitError(f"{path}: cannot read recording ({e})") from None
