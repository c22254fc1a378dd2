"""Host side of the articulated-body engine: device arrays for a batch of worlds, stepping and recording.

A batch is a list of models that share one skeleton (bodies, joints, joint frames, contact points) and
differ in their inertial parameters (mass, COM, inertia) — a CMA-ES population is one batch. Every world
has its own state, PD control and external forces. One :meth:`Engine.step` call advances all worlds by
many steps inside a single kernel launch, on CPU or CUDA: one thread per world (``schedule="world"``, every
feature) or one thread block per world with a lane per body (``schedule="block"``, :mod:`warpgait.kernels.block_step`;
the Euler integrator only, for now).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
import warp as wp

from .device import init_warp, launch
from .arguments import record_substeps
from .errors import OptionError
from .kernels import block_step as block_kernels
from .kernels import reset as reset_kernels
from .kernels import step as step_kernels
from .kernels import types as T
from .model import JOINT_TYPES, Model, quat_to_matrix
from .recording import Recording

SCHEDULES = ("auto", "world", "block")  #: :class:`Engine` kernel schedules
#: with ``schedule="auto"`` on a GPU, the block schedule up to this many worlds per multiprocessor: measured on an
#: H200 (132 SMs; bench/results/engine_schedules_tiles_cuda_h200.json, float64), block is 3.9x / 3.7x the
#: one-thread-per-world kernel at 20 / 256 worlds (521k / 5.04M world-steps/s) and saturates near 7.0M, which the
#: other reaches between 256 (1.36M) and 4,096 worlds (15.4M) — linearly interpolated, at ~1,800; 8 per SM (1,056
#: worlds) stays below that
BLOCK_WORLDS_PER_SM = 8


def resolve_schedule(schedule: str, device, num_worlds: int, integrator: str = "euler") -> str:
    """The kernel schedule an :class:`Engine` runs: ``schedule`` itself, or for ``"auto"`` the faster one measured
    for this size: "world" on the CPU (where a block's lanes are fibers), with RK4 (the block schedule has Euler only)
    and on a GPU above :data:`BLOCK_WORLDS_PER_SM` worlds per multiprocessor, else "block"."""
    if schedule not in SCHEDULES:
        raise OptionError(f"schedule: expected one of {', '.join(SCHEDULES)}, got {schedule!r}")
    if schedule != "auto":
        return schedule
    if not getattr(device, "is_cuda", False) or integrator != "euler":
        return "world"
    sms = int(getattr(device, "sm_count", 0) or 0)
    return "block" if sms and num_worlds <= BLOCK_WORLDS_PER_SM * sms else "world"
_JOINT_CODE = {name: i for i, name in enumerate(JOINT_TYPES)}  # matches kernels.types JOINT_*


@dataclass
class SimOptions:
    """Simulation options (SI units).

    Ground contact is a compliant half-space y ≤ 0 acting on the model's contact points: a normal
    spring-damper ``f_n = max(0, k·depth − d·v_n)`` and a stick-slip tangential spring-damper anchored
    where the point touched down, limited to the Coulomb cone ``|f_t| ≤ μ·f_n`` (when it slides the
    anchor follows). Joint limits are one-sided spring-dampers.
    """

    dt: float = 1.0 / 2400.0  #: step [s]
    gravity: tuple = (0.0, -9.81, 0.0)  #: [m/s²], world (Y up)
    ground: bool = True  #: ground half-space on/off
    contact_stiffness: float = 1.0e5  #: normal stiffness per contact point [N/m]
    contact_damping: float = 1.0e3  #: normal damping per contact point [N·s/m]
    friction: float = 0.8  #: Coulomb coefficient μ
    tangent_stiffness: float = 5.0e4  #: stick spring [N/m]
    tangent_damping: float = 3.0e2  #: stick damper [N·s/m]
    limit_stiffness: float = 500.0  #: joint-limit spring [N·m/rad]
    limit_damping: float = 20.0  #: joint-limit damper [N·m·s/rad]
    #: ``euler``: semi-implicit Euler with implicit joint spring-dampers (MuJoCo's Euler; fast, stable for
    #: stiff PD gains, the default); ``rk4``: explicit classical Runge-Kutta (MuJoCo's RK4; 4 evaluations
    #: per step, conserves momentum and energy far better, for passive-dynamics checks)
    integrator: str = "euler"

    def validate(self) -> "SimOptions":
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise OptionError(f"dt: must be > 0 s, got {self.dt}")
        if len(self.gravity) != 3 or not all(math.isfinite(g) for g in self.gravity):
            raise OptionError(f"gravity: expected 3 finite numbers, got {self.gravity}")
        for name in ("contact_stiffness", "contact_damping", "friction", "tangent_stiffness", "tangent_damping",
                     "limit_stiffness", "limit_damping"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise OptionError(f"{name}: must be >= 0, got {v}")
        if self.integrator not in ("euler", "rk4"):
            raise OptionError(f"integrator: expected 'euler' or 'rk4', got {self.integrator!r}")
        if self.tangent_stiffness <= 0:
            raise OptionError("tangent_stiffness: must be > 0")
        return self

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gravity"] = list(self.gravity)
        return d


def _wrench_array(value, shape: tuple, name: str) -> np.ndarray:
    try:
        a = np.broadcast_to(np.asarray(value, float), shape).copy()
    except ValueError:
        raise OptionError(f"{name}: expected shape {shape} or broadcastable to it, got {np.shape(value)}") from None
    if not np.all(np.isfinite(a)):
        raise OptionError(f"{name}: values must be finite")
    return a


def _free_memory(device) -> int | None:
    """Free memory [bytes] of a Warp device (host RAM available for the CPU), or None where unknown."""
    import os

    if device.is_cpu:
        try:
            return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    free = getattr(device, "free_memory", None)
    return int(free) if free else None


def _skeleton_signature(model: Model) -> tuple:
    """Everything but the inertial parameters, rounded for comparison."""
    sig = []
    for b in model.bodies:
        j = b.joint
        sig.append((b.name, b.parent, j.type, tuple(np.round(j.pos_parent, 12)), tuple(np.round(j.quat_parent, 12)),
                    tuple(np.round(j.pos_child, 12)), tuple(tuple(np.round(a, 12)) for a in j.axes),
                    tuple(j.lower), tuple(j.upper), j.cone, j.damping,
                    tuple(map(tuple, np.round(np.asarray(b.contact_points).reshape(-1, 3), 12)))))
    return tuple(sig)


@dataclass
class Batch:
    """Numpy images of the device arrays of a batch (host copies, for checks and interop)."""

    models: list
    skeleton: Model = field(init=False)

    def __post_init__(self):
        if not self.models:
            raise OptionError("a batch needs at least one model")
        self.models = [m.in_dfs_order() for m in self.models]
        self.skeleton = self.models[0]
        sig = _skeleton_signature(self.skeleton)
        for k, m in enumerate(self.models[1:], 1):
            if _skeleton_signature(m) != sig:
                raise OptionError(f"world {k}: model {m.name!r} does not share the skeleton of world 0 "
                                  "(a batch may differ only in mass, COM and inertia)")


class Engine:
    """A batch of worlds on one Warp device.

    Args:
        models: one model, or one per world (same skeleton, own inertial parameters).
        options: :class:`SimOptions`.
        device: Warp device (``"cpu"``, ``"cuda:0"``, ``None`` = Warp's default).
        worlds: number of worlds when a single model is given (copies of it).
        controller: a :class:`~warpgait.controller.Controller` for every world, or one per world (same structure,
            own parameters); ``None`` = joint-space PD / feed-forward only.
        schedule: ``"auto"`` (the faster for the device and batch, :func:`resolve_schedule`), ``"world"`` (one
            thread per world runs the whole step) or ``"block"`` (one thread block per world,
            a lane per body and contact point, the tree's levels in order; :mod:`warpgait.kernels.block_step`; Euler
            only, for now). Both give the same trajectories, bit for bit (tests/test_block_step.py).

    State, control and results use MuJoCo's layout for the exported MJCF (see :mod:`warpgait.export.mjcf`):
    ``qpos`` (W, nq), ``qvel`` (W, nv). Bodies are simulated in depth-first order, :attr:`model`; this is the
    order given whenever parents are listed depth-first (as in the standard model).
    """

    def __init__(self, models, options: SimOptions | None = None, device=None, worlds: int | None = None,
                 controller=None, schedule: str = "auto"):
        if schedule not in SCHEDULES:
            raise OptionError(f"schedule: expected one of {', '.join(SCHEDULES)}, got {schedule!r}")
        if worlds is not None and (isinstance(worlds, bool) or int(worlds) != worlds or worlds < 1):
            raise OptionError(f"worlds: expected a whole number >= 1, got {worlds!r}")
        if isinstance(models, Model):
            models = [models] * (worlds or 1)
        elif worlds is not None and worlds != len(models):
            raise OptionError(f"worlds={worlds} but {len(models)} models were given")
        if len(models) == 0:
            raise OptionError("Engine: no models given (expected a Model or a non-empty list of models)")
        self.batch = Batch(list(models))
        self.model = self.batch.skeleton
        self.options = (options or SimOptions()).validate()
        init_warp()
        try:
            self.device = wp.get_device(device)
        except (RuntimeError, ValueError) as e:
            raise OptionError(f"--device: {e}") from None
        self.num_worlds = len(self.batch.models)
        #: CUDA threads per block of the per-world kernels (None: :meth:`world_block_dim` spreads the worlds over
        #: all multiprocessors); ignored on the CPU
        self.block_dim: int | None = None
        #: on CUDA, :meth:`simulate_on_device` (without pushes) replays a CUDA graph of the whole simulation,
        #: captured on its first call for that length; False issues the launches one by one (the environment's
        #: ``WARPGAIT_CUDA_GRAPHS=0`` sets it for a process). Ignored on the CPU
        self.cuda_graphs: bool = os.environ.get("WARPGAIT_CUDA_GRAPHS", "1").strip() not in ("0", "false", "no")
        self._graphs: dict = {}
        self.nq, self.nv = self.model.nq, self.model.nv
        self.num_bodies = len(self.model.bodies)
        self.num_contacts = sum(len(b.contact_points) for b in self.model.bodies)
        self._build_model_arrays()
        self._build_state_arrays()
        from . import simbicon

        if controller is None:
            self.controllers = None
            self.controller_arrays, self.controller_state = simbicon.disabled_controller(
                self.device, self.num_worlds, self.num_bodies)
        else:
            self.controllers = [controller] * self.num_worlds if not isinstance(controller, (list, tuple)) \
                else list(controller)
            self.controller_arrays, self.controller_state, self._start_state, self._start_stance = \
                simbicon.compile_controller(self.controllers, self.model, self.device, self.num_worlds)
        #: whether any world's controller lifts its swing leg, and whether any uses the swing-foot clearance force,
        #: the stance leg's gravity compensation or its speed control (the block kernel compiles each in only then)
        self.swing_lift = self.controllers is not None and any(c.swing_lift.weight > 0 for c in self.controllers)
        self.assists = self.controllers is not None and any(
            c.swing_clearance.enabled or c.gravity_compensation > 0 or c.speed_control.enabled
            for c in self.controllers)
        #: the kernel schedule this engine runs ("world" or "block", :func:`resolve_schedule`)
        self.schedule = schedule = resolve_schedule(schedule, self.device, self.num_worlds, self.options.integrator)
        if schedule == "block":
            if self.options.integrator != "euler":
                raise OptionError("schedule 'block': the Euler integrator only, for now (got "
                                  f"{self.options.integrator!r})")
            self._build_tree_levels()
        self.reset()

    # ---- construction ---------------------------------------------------------------------------
    def _arr(self, data, dtype):
        return wp.array(np.asarray(data), dtype=dtype, device=self.device)

    def _build_model_arrays(self):
        mdl, _W, _B = self.model, self.num_worlds, self.num_bodies
        ma = T.ModelArrays()
        ma.body_parent = self._arr(mdl.parent_indices, wp.int32)
        ma.joint_type = self._arr([_JOINT_CODE[b.joint.type] for b in mdl.bodies], wp.int32)
        ma.q_start = self._arr(mdl.q_starts(), wp.int32)
        ma.v_start = self._arr(mdl.v_starts(), wp.int32)
        ma.joint_pos_parent = self._arr([b.joint.pos_parent for b in mdl.bodies], T.vec3)
        ma.joint_rot_parent = self._arr([quat_to_matrix(b.joint.quat_parent) for b in mdl.bodies], T.mat33)
        ma.joint_pos_child = self._arr([b.joint.pos_child for b in mdl.bodies], T.vec3)
        ma.joint_axis0 = self._arr([b.joint.axes[0] if b.joint.axes else [1, 0, 0] for b in mdl.bodies], T.vec3)
        ma.joint_axis1 = self._arr([b.joint.axes[1] if len(b.joint.axes) > 1 else [0, 1, 0] for b in mdl.bodies], T.vec3)
        ma.joint_cone = self._arr([-1.0 if math.isinf(b.joint.cone) else b.joint.cone for b in mdl.bodies], T.real)
        lo, hi, damp = [], [], []
        for b in mdl.bodies:
            j = b.joint
            if j.type in ("hinge", "universal"):
                lo += [max(v, -1e30) for v in j.lower]
                hi += [min(v, 1e30) for v in j.upper]
            else:
                lo += [-1e30] * j.nv
                hi += [1e30] * j.nv
            damp += [j.damping] * j.nv
        ma.dof_lower = self._arr(lo, T.real)
        ma.dof_upper = self._arr(hi, T.real)
        ma.dof_damping = self._arr(damp, T.real)
        cb, cp = [], []
        for i, b in enumerate(mdl.bodies):
            for p in np.asarray(b.contact_points).reshape(-1, 3):
                cb.append(i)
                cp.append(p)
        ma.contact_body = self._arr(np.array(cb, dtype=np.int32).reshape(-1), wp.int32)
        ma.contact_pos = self._arr(np.array(cp, dtype=float).reshape(-1, 3), T.vec3)
        self.model_arrays = ma
        self.set_inertial(
            np.array([[b.mass for b in m.bodies] for m in self.batch.models]),
            np.array([[b.com for b in m.bodies] for m in self.batch.models]),
            np.array([[b.inertia_matrix() for b in m.bodies] for m in self.batch.models]))

        o = self.options
        opt = T.Options()
        opt.dt = o.dt
        opt.gravity = T.vec3(*o.gravity)
        opt.ground = 1 if o.ground else 0
        opt.contact_stiffness = o.contact_stiffness
        opt.contact_damping = o.contact_damping
        opt.friction = o.friction
        opt.tangent_stiffness = o.tangent_stiffness
        opt.tangent_damping = o.tangent_damping
        opt.limit_stiffness = o.limit_stiffness
        opt.limit_damping = o.limit_damping
        opt.integrator = 1 if o.integrator == "rk4" else 0
        self.options_struct = opt

    def _build_tree_levels(self):
        """The tree by levels for the block schedule (:class:`warpgait.kernels.types.TreeLevels`)."""
        parents = list(self.model.parent_indices)
        B = len(parents)
        depth = [0] * B
        for i in range(1, B):
            depth[i] = depth[parents[i]] + 1
        children = [[j for j in range(B - 1, 0, -1) if parents[j] == i] for i in range(B)]  # highest index first
        starts = np.cumsum([0] + [len(c) for c in children])[:-1]
        counts = [len(b.contact_points) for b in self.model.bodies]
        tl = T.TreeLevels()
        tl.depth = self._arr(np.array(depth, np.int32), wp.int32)
        tl.max_depth = int(max(depth))
        tl.child_start = self._arr(starts.astype(np.int32), wp.int32)
        tl.child_count = self._arr(np.array([len(c) for c in children], np.int32), wp.int32)
        tl.children = self._arr(np.array(sum(children, []) or [0], np.int32), wp.int32)
        tl.contact_start = self._arr((np.cumsum([0] + counts)[:-1]).astype(np.int32), wp.int32)
        tl.contact_count = self._arr(np.array(counts, np.int32), wp.int32)
        levels = [[i for i in range(B) if depth[i] == d] for d in range(max(depth) + 1)]
        tl.level_start = self._arr((np.cumsum([0] + [len(lv) for lv in levels])[:-1]).astype(np.int32), wp.int32)
        tl.level_count = self._arr(np.array([len(lv) for lv in levels], np.int32), wp.int32)
        tl.level_bodies = self._arr(np.array(sum(levels, []), np.int32), wp.int32)
        self.tree_levels = tl
        self.block_lanes = block_kernels.block_lanes(self.num_bodies, self.num_contacts)
        self._no_record = self._alloc_record(0)  # the step launches' (empty) record argument, allocated once
        # the plain block kernel's (unused) phase-cycle argument
        self._no_phase_cycles = wp.zeros((0, len(block_kernels.PHASES)), dtype=wp.int64, device=self.device)

    def set_inertial(self, mass, com, inertia) -> None:
        """Replace every world's inertial parameters: mass (W, B) [kg], com (W, B, 3) [m, body frame],
        inertia (W, B, 3, 3) [kg·m², about the COM, body frame]."""
        W, B = self.num_worlds, self.num_bodies
        mass = np.broadcast_to(np.asarray(mass, float), (W, B))
        if np.any(~(mass > 0)):
            raise OptionError("set_inertial: every mass must be > 0")
        com = np.broadcast_to(np.asarray(com, float), (W, B, 3))
        inertia = np.broadcast_to(np.asarray(inertia, float), (W, B, 3, 3))
        if not (np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
            raise OptionError("set_inertial: com and inertia must be finite")
        ma = self.model_arrays  # written in place: one host→device copy each, no allocation per generation
        for name, value, dtype in (("body_mass", mass, T.real), ("body_com", com, T.vec3),
                                   ("body_inertia", inertia, T.mat33)):
            arr = getattr(ma, name, None)
            if arr is not None and arr.ndim == 2 and tuple(arr.shape) == value.shape[:2]:
                arr.assign(np.ascontiguousarray(value))
            else:
                setattr(ma, name, self._arr(value, dtype))

    def _build_state_arrays(self):
        W, B, C, nq, nv = self.num_worlds, self.num_bodies, max(self.num_contacts, 0), self.nq, self.nv
        dev = self.device

        def alloc(struct, fields):
            for name, shape, dtype in fields:
                setattr(struct, name, wp.zeros(shape, dtype=dtype, device=dev))
            return struct

        self.state = alloc(T.StateArrays(), [
            ("time", W, T.real), ("qpos", (W, nq), T.real), ("qvel", (W, nv), T.real),
            ("contact_anchor", (W, C), T.vec3), ("contact_active", (W, C), wp.int32)])
        self.control = alloc(T.ControlArrays(), [
            ("qpos_target", (W, nq), T.real), ("kp", (W, nv), T.real), ("kd", (W, nv), T.real),
            ("tau_ff", (W, nv), T.real), ("body_force", (W, B), T.vec3), ("body_torque", (W, B), T.vec3)])
        per_body = [("rot", T.mat33), ("pos", T.vec3), ("S", T.mat63), ("v", T.vec6), ("c", T.vec6), ("IA", T.mat66),
                    ("pA", T.vec6), ("U", T.mat63), ("Dinv", T.mat33), ("u", T.vec3), ("a", T.vec6)]
        per_dof = ("tau", "tau_ctrl", "ctrl_kp", "ctrl_kd", "arm", "qacc")
        self.scratch = alloc(T.Scratch(), [(n, (W, B), d) for n, d in per_body] + [(n, (W, nv), T.real) for n in per_dof]
                             + [("contact_force", (W, C), T.vec3), ("contact_depth", (W, C), T.real),
                                ("contact_impulse", (W, C), T.vec3), ("impulse_time", W, T.real)])
        rk4 = self.options.integrator == "rk4"  # RK4 work arrays only when used
        self.rk4 = alloc(T.RK4Arrays(), [("q0", (W, nq) if rk4 else (1, 1), T.real)]
                         + [(n, (W, nv) if rk4 else (1, 1), T.real) for n in ("v0", "vsum", "asum")])

    # ---- state and control ----------------------------------------------------------------------
    def _per_world(self, value, width: int, name: str) -> np.ndarray:
        a = np.asarray(value, dtype=float)
        if a.ndim == 1 and a.shape[0] == width:
            a = np.broadcast_to(a, (self.num_worlds, width))
        if a.shape != (self.num_worlds, width):
            raise OptionError(f"{name}: expected shape ({width},) or ({self.num_worlds}, {width}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise OptionError(f"{name}: values must be finite")
        return np.ascontiguousarray(a)

    def reset(self, qpos=None, qvel=None) -> None:
        """Set the state (default: zero pose, at rest), time 0, contacts released."""
        qpos = self.model.zero_qpos() if qpos is None else qpos
        qpos = self._per_world(qpos, self.nq, "qpos").copy()
        qpos = _normalize_quaternions(self.model, qpos)
        qvel = np.zeros(self.nv) if qvel is None else qvel
        self.state.qpos.assign(qpos)
        self.state.qvel.assign(self._per_world(qvel, self.nv, "qvel"))
        self.state.time.zero_()
        self.state.contact_active.zero_()
        self.state.contact_anchor.zero_()
        self.scratch.contact_impulse.zero_()
        self.scratch.impulse_time.zero_()
        if self.controllers is not None:
            cs = self.controller_state
            cs.fsm_state.assign(self._start_state)
            cs.stance.assign(self._start_stance)
            cs.phase.zero_()
            cs.steps.zero_()
            cs.terminated.zero_()
            cs.term_time.zero_()
            cs.foot_force.zero_()
            launch(reset_kernels.controller_init_kernel, dim=self.num_worlds,
                   inputs=[self.model_arrays, self.state, self.scratch, cs], device=self.device)

    def set_controller_state(self, fsm_state=None, stance=None, phase=None) -> None:
        """Override the controller's FSM state index, stance ('left'/'right' or 0/1) and phase per world."""
        cs = self.controller_state
        if self.controllers is None:
            raise OptionError("this engine has no controller")
        W = self.num_worlds
        if fsm_state is not None:
            cs.fsm_state.assign(np.broadcast_to(np.asarray(fsm_state, np.int32), (W,)).copy())
        if stance is not None:
            code = {"left": 0, "right": 1}
            st = [code.get(x, x) for x in (stance if isinstance(stance, (list, tuple, np.ndarray)) else [stance])]
            cs.stance.assign(np.broadcast_to(np.asarray(st, np.int32), (W,)).copy())
        if phase is not None:
            cs.phase.assign(np.broadcast_to(np.asarray(phase, float), (W,)).copy())

    def controller_status(self) -> dict:
        """Per-world controller status: termination reason (None while running) and time, steps, stance, phase."""
        from .simbicon import TERMINATION_REASONS

        if self.controllers is None:
            return {}
        cs = self.controller_state
        term = cs.terminated.numpy()
        return {"terminated": [TERMINATION_REASONS[int(r)] for r in term],
                "termination_time": [float(t) if r else None for r, t in zip(term, cs.term_time.numpy())],
                "steps": cs.steps.numpy().tolist(), "stance": cs.stance.numpy().tolist(),
                "phase": cs.phase.numpy().tolist(), "fsm_state": cs.fsm_state.numpy().tolist()}

    def set_pd(self, kp, kd, qpos_target=None) -> None:
        """Joint-space PD on every non-root DOF: kp [N·m/rad], kd [N·m·s/rad] (scalars, (nv,) or (W, nv));
        ``qpos_target`` (nq,) or (W, nq), default the current qpos (hold the pose)."""
        def per_dof(value, name):
            a = np.asarray(value, float)
            if a.ndim == 0:  # a scalar acts on every non-root DOF
                a = np.concatenate([np.zeros(6), np.full(self.nv - 6, float(a))])
            return self._per_world(a, self.nv, name)

        kp, kd = per_dof(kp, "kp"), per_dof(kd, "kd")
        for name, a in (("kp", kp), ("kd", kd)):
            if np.any(a < 0):
                raise OptionError(f"set_pd: {name} must be >= 0 (a negative gain injects energy), got min {a.min():g}")
        self.control.kp.assign(kp)
        self.control.kd.assign(kd)
        target = self.qpos if qpos_target is None else self._per_world(qpos_target, self.nq, "qpos_target")
        self.control.qpos_target.assign(target)

    def set_generalized_force(self, tau) -> None:
        """Feed-forward generalized forces (nv,) or (W, nv) in MuJoCo's qfrc layout."""
        self.control.tau_ff.assign(self._per_world(tau, self.nv, "tau"))

    def set_body_wrench(self, force, torque=None) -> None:
        """External force at each body's COM (W, B, 3) [N] and torque (W, B, 3) [N·m], world frame."""
        W, B = self.num_worlds, self.num_bodies
        f = _wrench_array(force, (W, B, 3), "set_body_wrench: force")
        t = np.zeros((W, B, 3)) if torque is None else _wrench_array(torque, (W, B, 3), "set_body_wrench: torque")
        self.control.body_force.assign(f)
        self.control.body_torque.assign(t)

    @property
    def qpos(self) -> np.ndarray:
        return self.state.qpos.numpy().copy()

    @property
    def qvel(self) -> np.ndarray:
        return self.state.qvel.numpy().copy()

    @property
    def time(self) -> np.ndarray:
        return self.state.time.numpy().copy()

    # ---- dynamics -------------------------------------------------------------------------------
    def _args(self):
        return [self.model_arrays, self.options_struct, self.state, self.control, self.scratch]

    def _ctrl_args(self):
        return [self.controller_arrays, self.controller_state]

    def forward(self) -> np.ndarray:
        """Generalized accelerations (W, nv) at the current state (MuJoCo's qacc layout); no stepping."""
        launch(step_kernels.forward_kernel, dim=self.num_worlds, inputs=self._args() + self._ctrl_args(),
               device=self.device, block_dim=self.world_block_dim())
        return self.scratch.qacc.numpy().copy()

    def world_block_dim(self) -> int:
        """CUDA block size for one-thread-per-world kernels. A world's step is long, sequential float64 work on
        a few kB of per-thread state, so worlds run fastest spread thinly over every multiprocessor (a block of
        256 would put up to 256 worlds on one SM while the others idle): ⌈W / SMs⌉ rounded up to a warp, at most
        256. ``block_dim`` overrides it. Every kernel of :mod:`.kernels.step` launches with it (the step, the
        record and the forward kernel): Warp compiles a module once per block size, and that module takes minutes
        of NVRTC and ptxas for sm_90, so a second size would compile it all again."""
        if self.block_dim:
            return int(self.block_dim)
        if not self.device.is_cuda:
            return 256
        per_sm = -(-self.num_worlds // max(1, int(self.device.sm_count)))
        return int(min(256, max(32, -(-per_sm // 32) * 32)))

    def step(self, n: int = 1) -> None:
        """Advance every world by ``n`` steps of ``options.dt`` (one kernel launch)."""
        if n > 0:
            self._step_launch(int(n)).launch()

    def _step_launch(self, n: int):
        """The recorded launch (``wp.Launch``) of ``n`` steps of every world; its step count is its
        ``n_substeps`` parameter."""
        if self.schedule == "block":
            return self._block_launch(n, self._no_record, -1)
        return launch(step_kernels.step_kernel, dim=self.num_worlds,
                      inputs=self._args() + [self.rk4] + self._ctrl_args() + [int(n)], device=self.device,
                      block_dim=self.world_block_dim(), record_cmd=True)

    def _record_launch(self, rec, frame: int):
        """The recorded launch that writes frame ``frame`` (its ``frame`` parameter) of ``rec``."""
        if self.schedule == "block":
            return self._block_launch(0, rec, frame)
        return launch(step_kernels.record_kernel, dim=self.num_worlds,
                      inputs=self._args() + self._ctrl_args() + [rec, int(frame)], device=self.device,
                      block_dim=self.world_block_dim(), record_cmd=True)

    def _block_launch(self, n: int, rec, frame: int, phase_cycles=None):
        """The block schedule's kernel, recorded: ``n`` steps (``frame`` < 0), or record ``frame`` of ``rec``; with
        ``phase_cycles`` ((W, len(PHASES)) int64), its instrumented variant. On the CPU a block's lanes run as
        cooperative fibers (``warp.config.enable_cpu_blocks``, which the recorded launch keeps)."""
        kernel = block_kernels.make_block_step_kernel(self.num_bodies, self.num_contacts, phase_cycles is not None,
                                                      self.swing_lift, self.assists, self.controllers is not None)
        if phase_cycles is None:
            phase_cycles = self._no_phase_cycles
        lanes = self.block_lanes
        cpu_blocks = wp.config.enable_cpu_blocks
        wp.config.enable_cpu_blocks = True
        try:
            return launch(kernel, dim=(self.num_worlds, lanes), block_dim=lanes,
                          inputs=self._args() + self._ctrl_args() + [self.tree_levels, int(n), rec, int(frame),
                                                                     phase_cycles],
                          device=self.device, record_cmd=True)
        finally:
            wp.config.enable_cpu_blocks = cpu_blocks

    def block_phase_cycles(self, n: int, launches: int = 1) -> dict:
        """Advance every world by ``launches`` × ``n`` steps with the block kernel's instrumented variant and
        return the multiprocessor cycles per step spent in each phase (:data:`warpgait.kernels.block_step.PHASES`;
        mean over the worlds; a phase's count includes its barriers' waits): where a GPU step's time goes, for
        tuning. The same physics as :meth:`step`; the CPU has no such clock and reads zeros. Needs
        ``schedule="block"``."""
        if self.schedule != "block":
            raise OptionError("block_phase_cycles: the engine runs schedule 'world'; build it with schedule='block'")
        cycles = wp.zeros((self.num_worlds, len(block_kernels.PHASES)), dtype=wp.int64, device=self.device)
        launch = self._block_launch(int(n), self._no_record, -1, cycles)
        for _ in range(int(launches)):
            launch.launch()
        per_step = cycles.numpy().astype(np.float64).mean(axis=0) / max(1, int(n) * int(launches))
        return dict(zip(block_kernels.PHASES, (float(v) for v in per_step)))

    def simulate(self, seconds: float, record_dt: float = 1.0 / 24.0, pushes=()) -> Recording:
        """Advance for ``seconds`` and record every ``record_dt`` (a multiple of dt), frames at t = 0, record_dt, ….

        ``pushes``: :class:`Push` list — world-frame forces at a body's COM over [start, start + duration),
        applied to every world (their start and end are rounded to whole steps)."""
        return self.to_recording(self.simulate_on_device(seconds, record_dt, pushes), record_dt)

    def to_recording(self, rec, record_dt: float) -> Recording:
        """A host :class:`Recording` of device frames from :meth:`simulate_on_device` (with the controller's
        status at the end, when there is a controller)."""
        out = Recording.from_device(rec, self.model, record_dt=record_dt, dt=self.options.dt)
        if self.controllers is not None:
            out.meta["controller"] = self.controllers[0].name
            out.meta["status"] = self.controller_status()
        return out

    def simulate_on_device(self, seconds: float, record_dt: float = 1.0 / 24.0, pushes=()):
        """:meth:`simulate`, leaving the recorded frames on the device (:class:`warpgait.kernels.step.RecordArrays`,
        (W, F, ...) Warp arrays) for device-side consumers such as the loss."""
        dt = self.options.dt
        sub = record_substeps(record_dt, dt, "record_dt", "dt")
        if not (seconds >= 0 and math.isfinite(seconds)):
            raise OptionError(f"--seconds: must be >= 0, got {seconds}")
        frames = int(math.floor(seconds / record_dt + 1e-9)) + 1
        self._check_memory(frames, seconds, record_dt)
        schedule = _PushSchedule(pushes, self.model, dt, self.num_worlds)
        # only pushes need the standing wrenches on the host (their sum is uploaded at each change)
        base_force = self.control.body_force.numpy().copy() if pushes else None
        rec = self._record_buffers(frames)
        graph_key = None
        if self._graphs_usable() and not pushes:
            # the whole simulation, every frame's two launches, as one CUDA graph: captured once per length and
            # arguments (array addresses and scalar fields, so an engine whose arrays or options changed captures
            # again), replayed with one host call
            graph_key = (frames, sub, self.world_block_dim(), _argument_fingerprint(
                self._args() + self._ctrl_args() + [rec] + ([self.tree_levels] if self.schedule == "block" else [])))
            graph = self._graphs.get(graph_key)
            if graph is not None:
                wp.capture_launch(graph)
                return rec
        # both launches recorded once and replayed per frame with their step count or frame number changed:
        # wp.launch packs every struct argument again on each call, ~0.1 ms on a CPU, as long as a frame's steps
        # of one world take
        step_launch = self._step_launch(sub)
        record_launch = self._record_launch(rec, 0)
        if graph_key is not None:
            try:
                with wp.ScopedCapture(self.device) as capture:
                    self._replay_frames(step_launch, record_launch, frames, sub, schedule, None)
            except Exception as e:  # noqa: BLE001 — a capture that fails ran nothing: launch one by one instead
                self.cuda_graphs = False
                warnings.warn(f"CUDA graph capture failed on {self.device} ({type(e).__name__}: {e}); this engine "
                              "issues its launches one by one from now on", RuntimeWarning, stacklevel=2)
            else:
                if len(self._graphs) >= 4:  # a few lengths (horizon stages, bootstrap) at most; drop the oldest
                    self._graphs.pop(next(iter(self._graphs)))
                self._graphs[graph_key] = capture.graph
                wp.capture_launch(capture.graph)
                return rec
        self._replay_frames(step_launch, record_launch, frames, sub, schedule, base_force)
        if pushes:
            self.control.body_force.assign(base_force)
        return rec

    def _graphs_usable(self) -> bool:
        """Whether :meth:`simulate_on_device` captures and replays CUDA graphs now: on CUDA, with
        :attr:`cuda_graphs` on and no :func:`cuda_graphs_paused` active."""
        return bool(self.cuda_graphs and self.device.is_cuda and _graph_pauses == 0)

    def _replay_frames(self, step_launch, record_launch, frames: int, sub: int, schedule, base_force) -> None:
        """Issue a simulation's launches: frame 0's record, then per frame its ``sub`` steps (cut where a push
        starts or ends, the push forces written there) and its record."""
        substeps = sub
        step_index = 0
        for f in range(frames):
            if f:
                end = step_index + sub
                while step_index < end:
                    nxt = min(end, schedule.next_change(step_index))
                    force = schedule.force_at(step_index)
                    if force is not None:
                        self.control.body_force.assign(base_force + force)
                    if nxt - step_index != substeps:
                        substeps = nxt - step_index
                        step_launch.set_param_by_name("n_substeps", substeps)
                    step_launch.launch()
                    step_index = nxt
            record_launch.set_param_by_name("frame", f)
            record_launch.launch()

    def record_bytes(self, frames: int) -> int:
        """Bytes the recording of ``frames`` frames of every world needs on the device (the host copy of
        :meth:`simulate` needs as much again)."""
        B, C = self.num_bodies, self.num_contacts
        per_frame = 8 * (1 + self.nq + 2 * self.nv + 7 * B + 6 + 10 * C) + (4 * 2 + 8 + 32 * B + 4
                                                                          if self.controllers is not None else 0)
        return int(frames) * self.num_worlds * per_frame

    def _check_memory(self, frames: int, seconds: float, record_dt: float) -> None:
        need = self.record_bytes(frames) * (2 if self.device.is_cpu else 1)
        free = _free_memory(self.device)
        if free is not None and need > 0.8 * free:
            raise OptionError(f"--seconds: recording {seconds:g} s every {record_dt:g} s of {self.num_worlds} "
                              f"world(s) needs {need / 2**30:.3g} GiB, more than the {free / 2**30:.3g} GiB free on "
                              f"{self.device}; record less (--seconds, --record-dt, duration) or simulate fewer "
                              "worlds at once (--population, popsize, bootstrap)")

    def _record_buffers(self, frames: int):
        """The engine's record buffers for ``frames`` frames, allocated once per length and reused by every
        later simulation of that length (a CMA-ES generation allocates nothing); the arrays a simulation returns
        are therefore valid until the next one of the same length (``to_recording`` copies them to the host)."""
        cache = self.__dict__.setdefault("_records", {})
        if frames not in cache:
            if len(cache) >= 4:  # a few lengths (horizon stages, bootstrap) at most; drop the oldest
                cache.pop(next(iter(cache)))
            cache[frames] = self._alloc_record(frames)
        return cache[frames]

    def _alloc_record(self, frames: int):
        W, F, B, C, dev = self.num_worlds, frames, self.num_bodies, self.num_contacts, self.device
        rec = step_kernels.RecordArrays()
        rec.time = wp.zeros((W, F), dtype=T.real, device=dev)
        rec.qpos = wp.zeros((W, F, self.nq), dtype=T.real, device=dev)
        rec.qvel = wp.zeros((W, F, self.nv), dtype=T.real, device=dev)
        rec.tau = wp.zeros((W, F, self.nv), dtype=T.real, device=dev)
        rec.body_pos = wp.zeros((W, F, B), dtype=T.vec3, device=dev)
        rec.body_quat = wp.zeros((W, F, B), dtype=T.vec4, device=dev)
        rec.com_pos = wp.zeros((W, F), dtype=T.vec3, device=dev)
        rec.com_vel = wp.zeros((W, F), dtype=T.vec3, device=dev)
        rec.contact_pos = wp.zeros((W, F, C), dtype=T.vec3, device=dev)
        rec.contact_force = wp.zeros((W, F, C), dtype=T.vec3, device=dev)
        rec.contact_force_mean = wp.zeros((W, F, C), dtype=T.vec3, device=dev)
        rec.contact_depth = wp.zeros((W, F, C), dtype=T.real, device=dev)
        Wc, Fc, Bc = (W, F, B) if self.controllers is not None else (0, 0, 0)
        rec.stance = wp.zeros((Wc, Fc), dtype=wp.int32, device=dev)
        rec.fsm_state = wp.zeros((Wc, Fc), dtype=wp.int32, device=dev)
        rec.phase = wp.zeros((Wc, Fc), dtype=T.real, device=dev)
        rec.target = wp.zeros((Wc, Fc, Bc), dtype=T.vec4, device=dev)
        rec.terminated = wp.zeros((Wc, Fc), dtype=wp.int32, device=dev)
        return rec


@dataclass
class Push:
    """An external force [N] (world frame) at the COM of ``body`` from ``start`` for ``duration`` seconds,
    on the worlds listed in ``worlds`` (``None`` = every world)."""

    start: float
    body: str
    force: tuple
    duration: float
    worlds: tuple | None = None

    @staticmethod
    def parse(text: str) -> "Push":
        """``T,BODY,FX,FY,FZ,DURATION`` (the CLI's ``--push``)."""
        parts = text.split(",")
        if len(parts) != 6:
            raise OptionError(f"--push: expected T,BODY,FX,FY,FZ,DURATION, got {text!r}")
        try:
            t, fx, fy, fz, dur = (float(parts[i]) for i in (0, 2, 3, 4, 5))
        except ValueError:
            raise OptionError(f"--push: non-numeric value in {text!r}") from None
        if not (t >= 0 and dur > 0 and all(math.isfinite(x) for x in (t, fx, fy, fz, dur))):
            raise OptionError(f"--push: need T >= 0, DURATION > 0 and finite forces, got {text!r}")
        return Push(t, parts[1].strip(), (fx, fy, fz), dur)


_graph_pauses = 0
_graph_pause_lock = threading.Lock()


@contextlib.contextmanager
def cuda_graphs_paused():
    """While this is active (on any thread), no engine captures or replays a CUDA graph: for code that runs one
    device's simulations from several threads at once (:class:`warpgait.lockstep.Lockstep`). Warp's current
    stream belongs to the device, not the thread, so a capture on one thread would take in another thread's
    launches."""
    global _graph_pauses
    with _graph_pause_lock:
        _graph_pauses += 1
    try:
        yield
    finally:
        with _graph_pause_lock:
            _graph_pauses -= 1


def _argument_fingerprint(args) -> tuple:
    """What a captured launch depends on in its struct arguments: every array's address and shape and every
    scalar field's value, recursively (a CUDA graph replays the launches with the arguments they were captured
    with)."""
    out = []

    def visit(value):
        if isinstance(value, wp.array):
            out.append((value.ptr, tuple(value.shape)))
        elif hasattr(value, "_cls") and hasattr(value._cls, "vars"):
            for name in value._cls.vars:
                visit(getattr(value, name))
        elif isinstance(value, (np.ndarray, np.generic)):
            out.append(np.asarray(value).tobytes())
        else:
            out.append(value if isinstance(value, (int, float, bool, str, type(None))) else repr(value))

    for a in args:
        visit(a)
    return tuple(out)


class _PushSchedule:
    """Step indices where the total push force changes, and the force between them."""

    def __init__(self, pushes, model, dt, num_worlds):
        self.items = []
        for p in pushes:
            i = model.index(p.body) if p.body in model.body_names else None
            if i is None:
                raise OptionError(f"--push: unknown body {p.body!r} (bodies: {', '.join(model.body_names)})")
            a = int(round(p.start / dt))
            b = max(a + 1, int(round((p.start + p.duration) / dt)))
            mask = np.ones(num_worlds, bool) if p.worlds is None else np.isin(np.arange(num_worlds), p.worlds)
            self.items.append((a, b, i, np.asarray(p.force, float), mask))
        self.changes = sorted({x for a, b, *_ in self.items for x in (a, b)})
        self.B, self.W = len(model.bodies), num_worlds

    def next_change(self, step: int) -> int:
        for c in self.changes:
            if c > step:
                return c
        return 1 << 62

    def force_at(self, step: int):
        if not self.items:
            return None
        f = np.zeros((self.W, self.B, 3))
        for a, b, i, force, mask in self.items:
            if a <= step < b:
                f[mask, i] += force
        return f


def _normalize_quaternions(model: Model, qpos: np.ndarray) -> np.ndarray:
    qs = model.q_starts()
    for i, b in enumerate(model.bodies):
        k = qs[i] + (3 if b.joint.type == "free" else 0)
        if b.joint.type in ("free", "ball"):
            n = np.linalg.norm(qpos[:, k:k + 4], axis=1, keepdims=True)
            if np.any(n < 1e-9):
                raise OptionError(f"qpos: quaternion of body {b.name!r} has zero length")
            qpos[:, k:k + 4] /= n
    return qpos
