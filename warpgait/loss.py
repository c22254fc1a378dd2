"""The tracking loss of the founding report (§3.6–3.7) and the target motions it compares against.

    Ē = Σ_m W_m · { ∫₀^tmax 1 − exp(−c_m ‖E_m(t)‖) dt }_{H_m},   {x}_H = max(0, x − H)

over the nine terms ``pos, vel, head, local, angvel, end, effort, slide, skip`` (and warpgait's tenth, ``grf``,
where the target has measured ground forces), integrated with the trapezoid rule
over the recorded frames up to the target's duration tmax; the threshold H [s] applies after integration (an
integral below H costs nothing). A fallen world costs ``fall_loss`` and nothing else: the report's 100, or, with
``fall_loss = "auto"`` (the report preset's default), 100 more than the largest loss a walk that stays up can
score over the target's duration T, 100 + Σ_m W_m·max(T − H_m, 0) (``grf`` counted only for a target with
ground forces) — the report calls the fall loss "very large",
and with its Table 1 a 4 s walk that stays up can cost ~600, so a literal 100 would rank a fall above a poor walk
and CMA-ES would learn to fall.

Two presets (``[loss] preset = ...``), each a complete set of error measures, W, H, c and end effectors (their
definitions in :mod:`warpgait.kernels.loss`); the default (no preset given, ``LossConfig()``) is the report's with
``sum_norms = true``:

* ``"report"`` — the report's own terms (eqs. 16–24) and its Table 1; fall = COM below 0.1 × its initial height
  (eq. 13) or a world the controller terminated. Where the report is ambiguous, its literal reading is the
  default and the alternative an option: ``sum_norms = false`` takes the norm of each sum of difference vectors
  (eqs. 19–23 as written; terms can cancel), ``true`` sums their norms; ``target_com = "start"`` computes the
  target's COM with the start model's masses (the capture has none), ``"candidate"`` with each candidate's.
* ``"warpgait"`` — the measures and constants warpgait used before the report's Table 1 was available: pelvis
  position/velocity/heading, joint-rotation angles, end effectors incl. the head, effort, contact-point sliding,
  stance-side mismatch; each term saturates (1 − e⁻¹) at a clearly wrong error (10 cm of pelvis, 0.5 m/s,
  0.2 rad of heading, 0.5 rad of joint angles, 5 rad/s, 20 cm of end effectors, 500 N·m, 0.5 m/s of foot
  sliding, one frame of wrong stance).

``grf`` (not the report's; both presets): the ground reaction on each foot — the simulation's mean contact
force over each frame interval (what a force plate filtered to the frame rate measures) against the target's
measured one — E = Σ over feet with a measurement of ‖F_sim − F_target‖ / (M g) [body weights], M the reference
model's mass (a constant: a heavier candidate pushes harder); W 10, H 0, c 5 (a fifth of the body weight saturates
to 1 − e⁻¹). It is zero for a target without ground forces (:attr:`Target.grf`).

Every W, H, c is configurable per term on top of the preset (see :meth:`LossConfig.from_dict`). All terms are
computed on the device for every world at once (:class:`DeviceLoss`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .device import launch
from .errors import OptionError, WarpgaitError
from .kinematics import forward_kinematics
from .model import Model, matrix_to_quat

TERMS = ("pos", "vel", "head", "local", "angvel", "end", "effort", "slide", "skip", "grf")
#: the report's nine terms (``grf`` is warpgait's, used where a target has ground forces)
REPORT_TERMS = TERMS[:9]
TERM_UNITS = {"pos": "m", "vel": "m/s", "head": "rad", "local": "rad", "angvel": "rad/s", "end": "m",
              "effort": "N·m", "slide": "m/s", "skip": "1", "grf": "body weights"}
GRAVITY = 9.81  # m/s², the grf term's body weight
REPORT_TERM_UNITS = dict(TERM_UNITS, local="m", effort="N·m/kg")
PRESETS = ("warpgait", "report")
#: the report's Table 1
REPORT_WEIGHT = {"pos": 10.0, "vel": 10.0, "head": 50.0, "local": 10.0, "angvel": 10.0, "end": 15.0, "effort": 1.0,
                 "slide": 30.0, "skip": 20.0, "grf": 10.0}
REPORT_THRESHOLD = {"pos": 0.1, "vel": 0.2, "head": 0.35, "local": 0.2, "angvel": 0.3, "end": 0.2, "effort": 0.0,
                    "slide": 0.1, "skip": 0.0, "grf": 0.0}
REPORT_SCALE = {"pos": 2.0, "vel": 5.0, "head": 1.5, "local": 10.0, "angvel": 15.0, "end": 10.0, "effort": 0.5,
                "slide": 15.0, "skip": 40.0, "grf": 5.0}
REPORT_END_BODIES = ("foot_l", "foot_r", "hand_l", "hand_r")
FEET = ("foot_l", "foot_r")
DEFAULT_WEIGHT = {"pos": 1.0, "vel": 1.0, "head": 1.0, "local": 2.0, "angvel": 1.0, "end": 2.0, "effort": 0.1,
                  "slide": 0.5, "skip": 1.0, "grf": 2.0}
DEFAULT_SCALE = {"pos": 10.0, "vel": 2.0, "head": 5.0, "local": 2.0, "angvel": 0.2, "end": 5.0, "effort": 0.002,
                 "slide": 2.0, "skip": 1.0, "grf": 5.0}
DEFAULT_THRESHOLD = {t: 0.0 for t in TERMS}
DEFAULT_END_BODIES = ("head", "hand_l", "hand_r", "foot_l", "foot_r")


@dataclass
class LossConfig:
    """Weights W (dimensionless), thresholds H [s] and scales c [1/unit] per term; end-effector bodies; fall loss;
    the preset (the error measures' definitions) and, for ``"report"``, its two readings (module docstring).

    The default (``LossConfig()``) is the identification's: the report's terms and Table 1 with sums of norms
    (``sum_norms = True``) — measured better than the literal sums, whose left and right contributions cancel, and
    than the warpgait preset on the noisy twins (docs/identification.md)."""

    weight: dict = field(default_factory=lambda: dict(REPORT_WEIGHT))
    threshold: dict = field(default_factory=lambda: dict(REPORT_THRESHOLD))
    scale: dict = field(default_factory=lambda: dict(REPORT_SCALE))
    end_bodies: tuple = REPORT_END_BODIES
    fall_loss: float | str = "auto"  # [loss units] or "auto" (module docstring)
    preset: str = "report"
    sum_norms: bool = True
    target_com: str = "start"

    @staticmethod
    def report(**kw) -> "LossConfig":
        """The report's loss (Table 1, its term definitions), literal unless ``sum_norms=True`` is passed."""
        kw.setdefault("sum_norms", False)
        return LossConfig(**kw)

    @staticmethod
    def warpgait(**kw) -> "LossConfig":
        """warpgait's earlier measures and constants (module docstring)."""
        return LossConfig(weight=dict(DEFAULT_WEIGHT), threshold=dict(DEFAULT_THRESHOLD), scale=dict(DEFAULT_SCALE),
                          end_bodies=DEFAULT_END_BODIES, fall_loss=100.0, preset="warpgait", sum_norms=False, **kw)

    def fall_value(self, duration: float, ground_forces: bool = False) -> float:
        """The loss of a fallen world for a target of ``duration`` [s] (``ground_forces``: the target has them,
        so the ``grf`` term counts)."""
        if self.fall_loss == "auto":
            terms = TERMS if ground_forces else REPORT_TERMS
            return 100.0 + sum(self.weight[t] * max(duration - self.threshold[t], 0.0) for t in terms)
        return float(self.fall_loss)

    @staticmethod
    def named(preset: str) -> "LossConfig":
        if preset == "report":
            return LossConfig.report()
        if preset == "warpgait":
            return LossConfig.warpgait()
        raise OptionError(f"[loss].preset: expected one of {', '.join(PRESETS)}, got {preset!r}")

    @property
    def units(self) -> dict:
        return REPORT_TERM_UNITS if self.preset == "report" else TERM_UNITS

    def to_dict(self) -> dict:
        return {"preset": self.preset, "sum_norms": self.sum_norms, "target_com": self.target_com,
                "fall_loss": self.fall_loss, "end_bodies": list(self.end_bodies),
                **{t: {"W": self.weight[t], "H": self.threshold[t], "c": self.scale[t]} for t in TERMS}}

    @staticmethod
    def from_dict(d: dict, where: str = "[loss]") -> "LossConfig":
        """``{"preset": "report", "pos": {"W": 1, "H": 0, "c": 10}, ..., "end_bodies": [...], "fall_loss": 100}``:
        the preset's values (without ``preset``: the default, ``LossConfig()``), then each given entry on top;
        unknown names and non-finite or negative values raise :class:`OptionError`."""
        if not isinstance(d, dict):
            raise OptionError(f"{where}: expected a table")
        preset = d.get("preset")
        if preset is not None and (not isinstance(preset, str) or preset not in PRESETS):
            raise OptionError(f"{where}.preset: expected one of {', '.join(PRESETS)}, got {preset!r}")
        cfg = LossConfig() if preset is None else LossConfig.named(preset)
        for key, value in d.items():
            if key == "preset":
                continue
            if key == "fall_loss":
                cfg.fall_loss = "auto" if value == "auto" else _nonneg(value, f"{where}.fall_loss")
            elif key == "sum_norms":
                if not isinstance(value, bool):
                    raise OptionError(f"{where}.sum_norms: expected true or false, got {value!r}")
                cfg.sum_norms = value
            elif key == "target_com":
                if value not in ("start", "candidate"):
                    raise OptionError(f"{where}.target_com: expected \"start\" or \"candidate\", got {value!r}")
                cfg.target_com = value
            elif key == "end_bodies":
                if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                    raise OptionError(f"{where}.end_bodies: expected a list of body names")
                cfg.end_bodies = tuple(value)
            elif key in TERMS:
                if not isinstance(value, dict):
                    raise OptionError(f"{where}.{key}: expected a table with W, H, c")
                for k, v in value.items():
                    target = {"W": cfg.weight, "H": cfg.threshold, "c": cfg.scale}.get(k)
                    if target is None:
                        raise OptionError(f"{where}.{key}.{k}: unknown field (expected W, H or c)")
                    target[key] = _nonneg(v, f"{where}.{key}.{k}")
            else:
                raise OptionError(f"{where}.{key}: unknown option (terms: {', '.join(TERMS)}; options: preset, "
                                  "sum_norms, target_com, end_bodies, fall_loss)")
        return cfg


def _nonneg(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
        raise OptionError(f"{where}: expected a finite number >= 0, got {v!r}")
    return float(v)


@dataclass
class Target:
    """A motion to match, on a uniform grid starting at t = 0, and the state a simulation of it starts from.

    Attributes:
        time: (F,) [s], uniform spacing ``dt``.
        body_pos: (F, B, 3) body-frame origins [m] (the model's bodies, depth-first order).
        body_quat: (F, B, 4) body orientations (w, x, y, z).
        stance: (F,) int, 0 left, 1 right, −1 unknown.
        qpos0, qvel0: initial state (nq,), (nv,) of the simulation.
        name: label for reports.
        start_stance: the controller's stance side at t = 0 (0 left, 1 right).
        start_phase: the controller's phase at t = 0 (0 = the step's first instant; a target that starts a little
            after a foot contact starts its controller that far into the step).
        grf: (F, 2, 3) ground reaction on the left and right foot [N], each frame the mean over the interval
            since the previous frame (force plates filtered to the frame rate); NaN where that foot's force was
            not measured (off the plates); None: no ground forces (the ``grf`` loss term is then zero).
    """

    time: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    stance: np.ndarray
    qpos0: np.ndarray
    qvel0: np.ndarray
    name: str = "target"
    meta: dict = field(default_factory=dict)
    start_stance: int = 0
    start_phase: float = 0.0
    grf: np.ndarray | None = None

    @property
    def has_ground_forces(self) -> bool:
        return self.grf is not None and bool(np.isfinite(self.grf).any())

    @property
    def num_frames(self) -> int:
        return len(self.time)

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0])

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    @staticmethod
    def from_recording(rec, world: int = 0, name: str = "simulated", ground_forces: bool = False) -> "Target":
        """The motion of one world of a :class:`~warpgait.recording.Recording` (starting from its first frame);
        ``ground_forces``: with its feet's interval-mean ground forces as :attr:`grf` (exact simulated plates)."""
        stance = rec.stance[world] if rec.stance.size else np.full(rec.num_frames, -1)
        grf = rec.foot_forces(FEET)[world].copy() if ground_forces else None
        return Target(rec.time[world] - rec.time[world, 0], rec.body_pos[world].copy(), rec.body_quat[world].copy(),
                      np.asarray(stance, np.int32).copy(), rec.qpos[world, 0].copy(), rec.qvel[world, 0].copy(),
                      name=name, meta={"source": "recording"}, start_stance=int(stance[0]) if stance[0] >= 0 else 0,
                      grf=grf)

    @staticmethod
    def from_qpos(model: Model, time: np.ndarray, qpos: np.ndarray, stance: np.ndarray, qpos0, qvel0,
                  name: str = "capture") -> "Target":
        """A target from model coordinates over time (e.g. the capture pipeline's :func:`capture_qpos`)."""
        model = model.in_dfs_order()
        F, B = len(time), len(model.bodies)
        pos, quat = np.empty((F, B, 3)), np.empty((F, B, 4))
        for f in range(F):
            p, R = forward_kinematics(model, qpos[f])
            pos[f] = p
            quat[f] = [matrix_to_quat(r) for r in R]
        return Target(np.asarray(time, float) - time[0], pos, quat, np.asarray(stance, np.int32), np.asarray(qpos0, float),
                      np.asarray(qvel0, float), name=name, meta={"source": "qpos"})

    def resampled(self, dt: float, duration: float | None = None) -> "Target":
        """Linear (positions) and normalized-linear (quaternions, hemisphere-continuous) resampling onto
        t = 0, dt, … ≤ ``duration`` (default the whole target); stance by nearest frame."""
        duration = self.duration if duration is None else min(duration, self.duration)
        t = np.arange(0.0, duration + 1e-9, dt)
        if len(t) < 2:
            raise WarpgaitError(f"target {self.name!r}: {duration:.3f} s is shorter than two frames of {dt} s")
        idx = np.clip(np.searchsorted(self.time, t, side="right") - 1, 0, len(self.time) - 2)
        a = ((t - self.time[idx]) / (self.time[idx + 1] - self.time[idx]))[:, None, None]
        pos = (1 - a) * self.body_pos[idx] + a * self.body_pos[idx + 1]
        q0, q1 = self.body_quat[idx], self.body_quat[idx + 1]
        q1 = np.where(np.sum(q0 * q1, -1, keepdims=True) < 0, -q1, q1)
        quat = (1 - a) * q0 + a * q1
        quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
        near = np.clip(np.round(np.interp(t, self.time, np.arange(len(self.time)))).astype(int), 0, len(self.time) - 1)
        grf = None
        if self.grf is not None:  # linear; NaN (not measured) where a neighbour that counts is
            on_frame = a[:, 0, 0] < 1e-12
            grf = (1 - a) * self.grf[idx] + a * self.grf[idx + 1]
            grf[on_frame] = self.grf[idx[on_frame]]
        return Target(t, pos, quat, self.stance[near].copy(), self.qpos0, self.qvel0, self.name, dict(self.meta),
                      self.start_stance, self.start_phase, grf)

    def aligned_to(self, pelvis: np.ndarray) -> "Target":
        """This target moved rigidly onto a reference pelvis trajectory ``pelvis`` (F', 3) [m] sampled on the same
        grid — a rotation about +Y and a horizontal translation (least squares over the frames both have) and a
        vertical shift (equal mean pelvis height) — for targets from a capture, whose calibrated frame is not the
        simulation's."""
        pelvis = np.asarray(pelvis, float)
        pelvis_xz = pelvis[:, [0, 2]]
        dy = float(pelvis[: self.num_frames, 1].mean() - self.body_pos[: len(pelvis), 0, 1].mean())
        n = min(len(pelvis_xz), self.num_frames)
        src = self.body_pos[:n, 0][:, [0, 2]]
        dst = np.asarray(pelvis_xz[:n], float)
        ms, md = src.mean(0), dst.mean(0)
        H = (src - ms).T @ (dst - md)
        ang = np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])  # rotation in the (x, z) plane
        c, s = np.cos(ang), np.sin(ang)
        # (x, z) → (c x − s z, s x + c z) is a rotation about +Y by −ang (right-handed about Y: x' = c x + s z)
        Ry = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
        shift = md - np.array([[c, -s], [s, c]]) @ ms
        pos = self.body_pos @ Ry.T
        pos[..., 0] += shift[0]
        pos[..., 1] += dy
        pos[..., 2] += shift[1]
        qr = matrix_to_quat(Ry)
        quat = _quat_mul_left(qr, self.body_quat)
        q0 = self.qpos0.copy()
        q0[:3] = Ry @ q0[:3] + np.array([shift[0], dy, shift[1]])
        q0[3:7] = _quat_mul_left(qr, q0[3:7][None])[0]
        v0 = self.qvel0.copy()
        v0[:3] = Ry @ v0[:3]
        meta = dict(self.meta, aligned={"yaw_rad": float(-ang), "shift_m": [float(shift[0]), dy, float(shift[1])]})
        grf = None if self.grf is None else self.grf @ Ry.T
        return Target(self.time, pos, quat, self.stance, q0, v0, self.name, meta, self.start_stance, self.start_phase,
                      grf)

    def save_npz(self, path) -> Path:
        import json

        from .runfolder import atomic_save_npz
        extra = {} if self.grf is None else {"grf": self.grf}
        return atomic_save_npz(path, time=self.time, body_pos=self.body_pos, body_quat=self.body_quat,
                               stance=self.stance, qpos0=self.qpos0, qvel0=self.qvel0, **extra,
                               meta=np.array(json.dumps({"name": self.name, "start_stance": self.start_stance,
                                                         "start_phase": self.start_phase,
                                                         **self.meta})))

    @staticmethod
    def load_npz(path) -> "Target":
        import json

        import zipfile
        import zlib

        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                if not isinstance(meta, dict):
                    raise ValueError("meta is not a JSON object")
                t = Target(z["time"], z["body_pos"], z["body_quat"], z["stance"], z["qpos0"], z["qvel0"],
                           name=meta.pop("name", path.stem), start_stance=int(meta.pop("start_stance", 0)),
                           start_phase=float(meta.pop("start_phase", 0.0)), meta=meta,
                           grf=z["grf"] if "grf" in z.files else None)
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            raise WarpgaitError(f"{path}: not a warpgait target ({type(e).__name__}: {e})") from None
        F = len(t.time)
        if (F < 2 or t.body_pos.shape[:1] != (F,) or t.body_quat.shape[:2] != t.body_pos.shape[:2]
                or t.body_pos.shape[2:] != (3,) or t.body_quat.shape[2:] != (4,) or len(t.stance) != F
                or not all(np.all(np.isfinite(a)) for a in (t.time, t.body_pos, t.body_quat, t.qpos0, t.qvel0))
                or np.any(np.diff(t.time) <= 0)
                or (t.grf is not None and (t.grf.shape != (F, 2, 3) or np.isinf(t.grf).any()))):
            raise WarpgaitError(f"{path}: not a warpgait target (inconsistent shapes, non-finite values or a "
                                "time axis that does not increase)")
        return t


def _quat_mul_left(q: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """q ⊗ qs for a batch qs (..., 4)."""
    w1, x1, y1, z1 = q
    w2, x2, y2, z2 = np.moveaxis(qs, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def stance_side(time: np.ndarray, stance: dict) -> np.ndarray:
    """(F,) stance side per frame from per-foot contact flags ``{"left": (F,), "right": (F,)}``: the side whose
    foot touched down last (0 left, 1 right); −1 before the first touchdown."""
    left, right = np.asarray(stance["left"], bool), np.asarray(stance["right"], bool)
    out = np.full(len(time), -1, np.int32)
    side = -1
    for f in range(len(time)):
        on_l = left[f] and (f == 0 or not left[f - 1])
        on_r = right[f] and (f == 0 or not right[f - 1])
        if on_l and not on_r:
            side = 0
        elif on_r and not on_l:
            side = 1
        out[f] = side
    return out


def body_com_trajectory(model: Model, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Whole-body COM (F, 3) [m] of body poses (F, B, 3), (F, B, 4) with ``model``'s masses and COMs (depth-first
    body order)."""
    from .kinematics import quat_to_matrix_batch

    model = model.in_dfs_order()
    mass = np.array([b.mass for b in model.bodies])
    com = np.array([b.com for b in model.bodies])
    R = quat_to_matrix_batch(body_quat)
    p = np.asarray(body_pos, float) + np.einsum("fbij,bj->fbi", R, com)
    return np.einsum("fbi,b->fi", p, mass) / mass.sum()


class DeviceLoss:
    """The loss of a batch, evaluated on the engine's device from its recorded frames.

    ``targets``: one :class:`Target` per world (on the recording grid: ``dt`` = record_dt). The target arrays are
    uploaded once; :meth:`__call__` takes the :class:`~warpgait.kernels.step.RecordArrays` of
    :meth:`Engine.simulate_on_device` and returns ``(total (W,), terms (W, 10), fell (W,) bool)`` (terms in :data:`TERMS` order).

    ``reference_model``: the masses the target's COM is computed with (report preset, ``target_com = "start"``;
    default the engine's first model); its total mass × g is the ``grf`` term's body weight. One model for every
    world, or a sequence of one per world (worlds of several problems in one batch; same bodies). ``frame_weights`` (W, F): multiplies each frame's share of the time
    integrals (default 1; a bootstrap over gait cycles reweights frames, see :mod:`warpgait.uncertainty`).
    """

    def __init__(self, engine, targets, config: LossConfig, record_dt: float, reference_model=None,
                 frame_weights=None):
        import warp as wp

        from .kernels import loss as K
        from .kernels.types import real, vec3, vec4

        self.K, self.engine, self.config = K, engine, config
        W = engine.num_worlds
        if len(targets) != W:
            raise OptionError(f"{len(targets)} targets for {W} worlds")
        names = engine.model.body_names
        for t in targets:
            if abs(t.dt - record_dt) > 1e-9:
                raise OptionError(f"target {t.name!r}: frame spacing {t.dt} s differs from record_dt {record_dt} s "
                                  "(use Target.resampled)")
            if t.body_pos.shape[1] != len(names):
                raise OptionError(f"target {t.name!r}: {t.body_pos.shape[1]} bodies, the model has {len(names)}")
        self.frames = np.array([t.num_frames for t in targets], np.int32)
        F = int(self.frames.max())
        pos = np.zeros((W, F, len(names), 3))
        quat = np.zeros((W, F, len(names), 4))
        quat[..., 0] = 1.0
        stance = np.full((W, F), -1, np.int32)
        for w, t in enumerate(targets):
            pos[w, :t.num_frames], quat[w, :t.num_frames], stance[w, :t.num_frames] = t.body_pos, t.body_quat, t.stance
        dev = engine.device
        ta = K.TargetArrays()
        ta.body_pos = wp.array(pos, dtype=vec3, device=dev)
        ta.body_quat = wp.array(quat, dtype=vec4, device=dev)
        ta.stance = wp.array(stance, dtype=wp.int32, device=dev)
        ta.frames = wp.array(self.frames, dtype=wp.int32, device=dev)
        refs = reference_model if isinstance(reference_model, (list, tuple)) else [reference_model] * W
        if len(refs) != W:
            raise OptionError(f"DeviceLoss: {len(refs)} reference models for {W} worlds")
        ordered = {}  # each distinct model once (a batch of one problem repeats one model W times)
        refs = [ordered.setdefault(id(r), (r or engine.model).in_dfs_order()) for r in refs]
        if any(r.body_names != names for r in refs):
            raise OptionError("DeviceLoss: reference_model has other bodies than the engine's model")
        com = np.zeros((W, F, 3))
        trajectories = {}  # each distinct (reference, target) once: a batch of one problem repeats one pair W times
        for w, t in enumerate(targets):
            key = (id(refs[w]), id(t))
            if key not in trajectories:
                trajectories[key] = body_com_trajectory(refs[w], t.body_pos, t.body_quat)
            com[w, :t.num_frames] = trajectories[key]
        ta.com_pos = wp.array(com, dtype=vec3, device=dev)
        fw = np.ones((W, F)) if frame_weights is None else np.asarray(frame_weights, float)
        if fw.shape != (W, F) or not np.all(np.isfinite(fw)) or np.any(fw < 0):
            raise OptionError(f"frame_weights: expected finite weights >= 0 of shape ({W}, {F}), got {fw.shape}")
        ta.frame_weight = wp.array(fw, dtype=real, device=dev)
        grf = np.zeros((W, F, 2, 3))
        grf_valid = np.zeros((W, F, 2), np.int32)
        for w, t in enumerate(targets):
            if t.grf is not None:
                ok = np.isfinite(t.grf).all(-1)
                grf[w, :t.num_frames] = np.where(ok[..., None], t.grf, 0.0)
                grf_valid[w, :t.num_frames] = ok
        ta.grf = wp.array(grf, dtype=vec3, device=dev)
        ta.grf_valid = wp.array(grf_valid, dtype=wp.int32, device=dev)
        self.target_arrays = ta
        for b in config.end_bodies:
            if b not in names:
                raise OptionError(f"[loss].end_bodies: unknown body {b!r} (bodies: {', '.join(names)})")
        lp = K.LossParams()
        lp.weight = wp.array([config.weight[t] for t in TERMS], dtype=real, device=dev)
        lp.threshold = wp.array([config.threshold[t] for t in TERMS], dtype=real, device=dev)
        lp.scale = wp.array([config.scale[t] for t in TERMS], dtype=real, device=dev)
        lp.end_bodies = wp.array([names.index(b) for b in config.end_bodies], dtype=wp.int32, device=dev)
        feet = [names.index(b) for b in FEET if b in names]
        if len(feet) != 2 and any(t.has_ground_forces for t in targets):
            raise OptionError(f"target ground forces (grf): the model needs bodies {' and '.join(FEET)}")
        if config.preset == "report" and len(feet) != 2:
            raise OptionError(f"[loss].preset = \"report\": the model needs bodies {' and '.join(FEET)} (slide, skip)")
        lp.feet = wp.array(feet if len(feet) == 2 else [0, 0], dtype=wp.int32, device=dev)
        lp.record_dt = float(record_dt)
        lp.grf_scale = wp.array([1.0 / (r.total_mass * GRAVITY) for r in refs], dtype=real, device=dev)
        self.fall_values = np.array([config.fall_value(t.duration, t.has_ground_forces) for t in targets])
        lp.fall_loss = wp.array(self.fall_values, dtype=real, device=dev)
        lp.form = K.FORM_REPORT if config.preset == "report" else K.FORM_WARPGAIT
        lp.sum_norms = 1 if config.sum_norms else 0
        lp.target_com = 1 if config.target_com == "candidate" else 0
        self.params = lp
        self.num_frames = F
        # each frame's weighted integrand per term (W, F, terms), summed in frame order by the finalize kernel
        self.integrand = wp.zeros((W, self.num_frames, len(TERMS)), dtype=real, device=dev)
        self.terms = wp.zeros((W, len(TERMS)), dtype=real, device=dev)
        self.total = wp.zeros(W, dtype=real, device=dev)
        self.fell = wp.zeros(W, dtype=wp.int32, device=dev)

    @property
    def seconds(self) -> float:
        """Simulated time needed to cover the longest target [s]."""
        return (self.num_frames - 1) * float(self.params.record_dt)

    def __call__(self, rec) -> tuple:
        K = self.K
        W = self.engine.num_worlds
        if rec.qpos.shape[1] < self.num_frames:
            raise OptionError(f"recording has {rec.qpos.shape[1]} frames, the targets need {self.num_frames}")
        launch(K.loss_integrand_kernel, dim=(W, self.num_frames),
               inputs=[self.engine.model_arrays, rec, self.target_arrays, self.params, self.integrand],
               device=self.engine.device)
        launch(K.loss_finalize_kernel, dim=W,
               inputs=[rec, self.target_arrays, self.params, self.integrand, self.terms, self.total, self.fell],
               device=self.engine.device)
        return self.total.numpy().copy(), self.terms.numpy().copy(), self.fell.numpy().astype(bool)


__all__ = ["TERMS", "REPORT_TERMS", "TERM_UNITS", "PRESETS", "LossConfig", "Target", "DeviceLoss", "body_com_trajectory", "stance_side"]
