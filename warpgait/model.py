"""Character model: a tree of rigid bodies joined by joints (numpy only, no Warp).

Frames and units
----------------
* World: X = the character's left, Y up, Z forward (right-handed), metres, kilograms, seconds, radians.
* Every body has a frame; in the zero pose (T-pose) every body frame is aligned with the world.
* A body's joint connects it to its parent. The joint anchor sits at ``joint.pos_parent`` in the
  parent frame (with ``joint.quat_parent`` the joint frame's rotation there) and at ``joint.pos_child``
  in the child frame. The child's body frame *is* the joint frame's orientation on the child side, so
  the child orientation is ``R_parent · R(quat_parent) · R_joint(q)``. This is MuJoCo's body/joint
  convention, which makes the exported MJCF use exactly the same generalized coordinates.
* Quaternions are stored w, x, y, z.

Joint types and coordinates (MuJoCo layout, see :mod:`warpgait.layout`):
* ``free`` (root only): qpos = position (3) + quaternion (4); qvel = linear velocity of the body-frame
  origin in world (3) + angular velocity in the body frame (3).
* ``ball``: qpos = quaternion (4) of the child relative to the parent joint frame; qvel = relative angular
  velocity in the child frame (3).
* ``hinge``: one angle about ``axes[0]`` (child/joint frame).
* ``universal``: two angles; rotation ``R(axes[0], q0) · R(axes[1], q1)`` (the second axis rotates with the first).
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError

JOINT_TYPES = ("free", "ball", "hinge", "universal")
#: position coordinates per joint type
JOINT_NQ = {"free": 7, "ball": 4, "hinge": 1, "universal": 2}
#: velocity coordinates (degrees of freedom) per joint type
JOINT_NV = {"free": 6, "ball": 3, "hinge": 1, "universal": 2}
SHAPE_KINDS = ("box", "capsule", "sphere")


def _vec(value, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ModelError(f"{where}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ModelError(f"{where}: expected {n} numbers, got {len(arr)}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{where}: values must be finite, got {arr.tolist()}")
    return arr


def _unit_quat(value, where: str) -> np.ndarray:
    q = _vec(value, 4, where)
    n = np.linalg.norm(q)
    if n < 1e-9:
        raise ModelError(f"{where}: quaternion has zero length")
    return q / n


@dataclass
class Shape:
    """A collision/visual shape in its body's frame.

    * ``box``: centre ``pos`` [m], rotation ``quat`` (w, x, y, z), ``half_extents`` [m] (3).
    * ``capsule``: segment ``p0`` → ``p1`` [m] and ``radius`` [m].
    * ``sphere``: centre ``pos`` [m] and ``radius`` [m].
    """

    kind: str
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    half_extents: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p1: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.0

    def to_dict(self) -> dict:
        if self.kind == "box":
            return {"kind": "box", "pos": self.pos.tolist(), "quat": self.quat.tolist(),
                    "half_extents": self.half_extents.tolist()}
        if self.kind == "capsule":
            return {"kind": "capsule", "p0": self.p0.tolist(), "p1": self.p1.tolist(), "radius": self.radius}
        return {"kind": "sphere", "pos": self.pos.tolist(), "radius": self.radius}

    @staticmethod
    def from_dict(d: dict, where: str) -> "Shape":
        if not isinstance(d, dict):
            raise ModelError(f"{where}: expected an object")
        kind = d.get("kind")
        if kind not in SHAPE_KINDS:
            raise ModelError(f"{where}.kind: unknown shape kind {kind!r} (expected one of {', '.join(SHAPE_KINDS)})")
        s = Shape(kind=kind)
        if kind == "box":
            s.pos = _vec(d.get("pos", [0, 0, 0]), 3, f"{where}.pos")
            s.quat = _unit_quat(d.get("quat", [1, 0, 0, 0]), f"{where}.quat")
            s.half_extents = _vec(d.get("half_extents"), 3, f"{where}.half_extents")
            if np.any(s.half_extents <= 0):
                raise ModelError(f"{where}.half_extents: must be > 0")
        elif kind == "capsule":
            s.p0 = _vec(d.get("p0"), 3, f"{where}.p0")
            s.p1 = _vec(d.get("p1"), 3, f"{where}.p1")
            s.radius = float(_vec([d.get("radius")], 1, f"{where}.radius")[0])
            if np.linalg.norm(s.p1 - s.p0) < 1e-9:
                raise ModelError(f"{where}: capsule end points p0 and p1 coincide")
        else:
            s.pos = _vec(d.get("pos", [0, 0, 0]), 3, f"{where}.pos")
            s.radius = float(_vec([d.get("radius")], 1, f"{where}.radius")[0])
        if kind != "box" and s.radius <= 0:
            raise ModelError(f"{where}.radius: must be > 0, got {s.radius}")
        return s

    def lowest_points(self) -> np.ndarray:
        """Points (k, 3) in the body frame whose lowest one, plus ``support_radius``, bounds the shape."""
        if self.kind == "box":
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
            return self.pos + (quat_to_matrix(self.quat) @ (signs * self.half_extents).T).T
        if self.kind == "capsule":
            return np.stack([self.p0, self.p1])
        return self.pos[None, :].copy()

    @property
    def support_radius(self) -> float:
        return 0.0 if self.kind == "box" else float(self.radius)


@dataclass
class Joint:
    """The joint joining a body to its parent (see the module docstring for frames).

    Attributes:
        type: ``free`` | ``ball`` | ``hinge`` | ``universal``.
        pos_parent: anchor in the parent body frame [m] (3).
        quat_parent: joint-frame rotation in the parent frame (w, x, y, z).
        pos_child: anchor in the child body frame [m] (3).
        axes: unit rotation axes in the joint frame, 1 for hinge, 2 for universal.
        lower, upper: per-axis limits [rad] for hinge/universal (``-inf``/``inf`` = none).
        cone: ball joint's largest rotation angle [rad] (``inf`` = none).
        damping: viscous joint damping [N·m·s/rad], applied to every DOF of the joint.
        name: joint name used by controllers (e.g. ``hip_l``); ``None`` = the child body's name.
    """

    type: str
    pos_parent: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quat_parent: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    pos_child: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axes: list = field(default_factory=list)
    lower: list = field(default_factory=list)
    upper: list = field(default_factory=list)
    cone: float = math.inf
    damping: float = 0.0
    name: str | None = None

    @property
    def nq(self) -> int:
        return JOINT_NQ[self.type]

    @property
    def nv(self) -> int:
        return JOINT_NV[self.type]

    def to_dict(self) -> dict:
        d = {"type": self.type}
        if self.name:
            d["name"] = self.name
        if self.type != "free":
            d.update(pos_parent=self.pos_parent.tolist(), quat_parent=self.quat_parent.tolist(),
                     pos_child=self.pos_child.tolist())
        if self.type in ("hinge", "universal"):
            d["axes"] = [np.asarray(a).tolist() for a in self.axes]
            d["lower"] = [None if math.isinf(v) else float(v) for v in self.lower]
            d["upper"] = [None if math.isinf(v) else float(v) for v in self.upper]
        if self.type == "ball":
            d["cone"] = None if math.isinf(self.cone) else float(self.cone)
        if self.damping:
            d["damping"] = float(self.damping)
        return d

    @staticmethod
    def from_dict(d: dict, where: str) -> "Joint":
        if not isinstance(d, dict):
            raise ModelError(f"{where}: expected an object")
        jtype = d.get("type")
        if jtype not in JOINT_TYPES:
            raise ModelError(f"{where}.type: unknown joint type {jtype!r} (expected one of {', '.join(JOINT_TYPES)})")
        j = Joint(type=jtype)
        name = d.get("name")
        if name is not None and (not isinstance(name, str) or not name):
            raise ModelError(f"{where}.name: must be a non-empty string")
        j.name = name
        j.pos_parent = _vec(d.get("pos_parent", [0, 0, 0]), 3, f"{where}.pos_parent")
        j.quat_parent = _unit_quat(d.get("quat_parent", [1, 0, 0, 0]), f"{where}.quat_parent")
        j.pos_child = _vec(d.get("pos_child", [0, 0, 0]), 3, f"{where}.pos_child")
        n_axes = {"hinge": 1, "universal": 2}.get(jtype, 0)
        if n_axes:
            axes = d.get("axes")
            if not isinstance(axes, list) or len(axes) != n_axes:
                raise ModelError(f"{where}.axes: a {jtype} joint needs {n_axes} axis/axes")
            j.axes = []
            for k, a in enumerate(axes):
                v = _vec(a, 3, f"{where}.axes[{k}]")
                if np.linalg.norm(v) < 1e-9:
                    raise ModelError(f"{where}.axes[{k}]: zero-length axis")
                j.axes.append(v / np.linalg.norm(v))
            if jtype == "universal" and abs(float(np.dot(j.axes[0], j.axes[1]))) > 0.999:
                raise ModelError(f"{where}.axes: universal joint axes are parallel")
            lo = d.get("lower", [None] * n_axes)
            hi = d.get("upper", [None] * n_axes)
            if not isinstance(lo, list) or len(lo) != n_axes or not isinstance(hi, list) or len(hi) != n_axes:
                raise ModelError(f"{where}.lower/upper: need {n_axes} value(s) each (null = no limit)")
            j.lower = [-math.inf if v is None else float(v) for v in lo]
            j.upper = [math.inf if v is None else float(v) for v in hi]
            for k in range(n_axes):
                if j.lower[k] >= j.upper[k]:
                    raise ModelError(f"{where}.lower[{k}]: lower limit {j.lower[k]} is not below upper {j.upper[k]}")
        if jtype == "ball":
            cone = d.get("cone")
            j.cone = math.inf if cone is None else float(cone)
            if not j.cone > 0:
                raise ModelError(f"{where}.cone: must be > 0 rad or null")
        j.damping = float(d.get("damping", 0.0))
        if j.damping < 0 or not math.isfinite(j.damping):
            raise ModelError(f"{where}.damping: must be >= 0")
        return j


@dataclass
class Body:
    """One rigid body.

    Attributes:
        name: unique body name.
        parent: parent body name (``None`` for the root).
        joint: the joint to the parent (``free`` for the root).
        mass: [kg] > 0.
        com: centre of mass in the body frame [m] (3).
        inertia: principal moments of inertia about the COM [kg·m²] (3), satisfying the triangle inequality.
        inertia_quat: principal axes as a rotation of the body frame (w, x, y, z).
        shapes: collision/visual shapes.
        contact_points: ground-contact points in the body frame [m] (k, 3); only these touch the ground.
        sites: named points in the body frame [m] ({name: (3,)}), no physics: where a sensor's landmark sits on
            the body when a capture measured it (e.g. ``"kinect_Foot"``, :func:`warpgait.capture.personal.
            kinect_landmarks`); empty for the tables' defaults.
    """

    name: str
    parent: str | None
    joint: Joint
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    inertia_quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    shapes: list = field(default_factory=list)
    contact_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sites: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        out = {
            "name": self.name,
            "parent": self.parent,
            "joint": self.joint.to_dict(),
            "mass": float(self.mass),
            "com": self.com.tolist(),
            "inertia": self.inertia.tolist(),
            "inertia_quat": self.inertia_quat.tolist(),
            "shapes": [s.to_dict() for s in self.shapes],
            "contact_points": np.asarray(self.contact_points).reshape(-1, 3).tolist(),
        }
        if self.sites:
            out["sites"] = {k: np.asarray(v, float).tolist() for k, v in self.sites.items()}
        return out

    def inertia_matrix(self) -> np.ndarray:
        """Rotational inertia about the COM in the body frame [kg·m²] (3, 3)."""
        R = quat_to_matrix(self.inertia_quat)
        return R @ np.diag(self.inertia) @ R.T


@dataclass
class Model:
    """A character: bodies in topological order (every parent before its children), ``bodies[0]`` the root."""

    name: str
    bodies: list

    # ---- structure -------------------------------------------------------------------------------
    @property
    def body_names(self) -> list:
        return [b.name for b in self.bodies]

    def index(self, name: str) -> int:
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise ModelError(f"unknown body {name!r} (bodies: {', '.join(self.body_names)})")

    def body(self, name: str) -> Body:
        return self.bodies[self.index(name)]

    @property
    def joint_names(self) -> list:
        """Joint name of every body (its ``joint.name``, else the body name)."""
        return [b.joint.name or b.name for b in self.bodies]

    def joint_index(self, name: str) -> int:
        """Body index of the joint called ``name``."""
        names = self.joint_names
        if name in names:
            return names.index(name)
        raise ModelError(f"unknown joint {name!r} (joints: {', '.join(names)})")

    @property
    def parent_indices(self) -> np.ndarray:
        idx = {b.name: i for i, b in enumerate(self.bodies)}
        return np.array([-1 if b.parent is None else idx[b.parent] for b in self.bodies], dtype=np.int32)

    @property
    def nq(self) -> int:
        return sum(b.joint.nq for b in self.bodies)

    @property
    def nv(self) -> int:
        return sum(b.joint.nv for b in self.bodies)

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    def q_starts(self) -> np.ndarray:
        return np.cumsum([0] + [b.joint.nq for b in self.bodies])[:-1].astype(np.int32)

    def v_starts(self) -> np.ndarray:
        return np.cumsum([0] + [b.joint.nv for b in self.bodies])[:-1].astype(np.int32)

    def dfs_order(self) -> list:
        """Body indices in depth-first pre-order, children in listed order (MuJoCo's body order for MJCF)."""
        children = {i: [] for i in range(len(self.bodies))}
        for i, p in enumerate(self.parent_indices):
            if p >= 0:
                children[int(p)].append(i)
        order, stack = [], [0]
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(children[i]))
        return order

    def in_dfs_order(self) -> "Model":
        """A copy with bodies reordered depth-first (the order the engine, MJCF and recordings use)."""
        order = self.dfs_order()
        if order == list(range(len(self.bodies))):
            return self
        return Model(name=self.name, bodies=[copy.deepcopy(self.bodies[i]) for i in order])

    def zero_qpos(self) -> np.ndarray:
        """Zero pose (T-pose at the root's stored position is not known: root at the origin), MuJoCo layout."""
        q = []
        for b in self.bodies:
            if b.joint.type == "free":
                q += [0, 0, 0, 1, 0, 0, 0]
            elif b.joint.type == "ball":
                q += [1, 0, 0, 0]
            else:
                q += [0] * b.joint.nv
        return np.array(q, dtype=float)

    # ---- editing ---------------------------------------------------------------------------------
    def copy(self) -> "Model":
        return copy.deepcopy(self)

    def with_added_mass(self, body: str, kg: float, pos=None) -> "Model":
        """A copy with a point mass ``kg`` [kg] rigidly added at ``pos`` (body frame [m], default the COM).

        Mass, COM and inertia (parallel-axis theorem, re-diagonalized into principal axes) are updated.
        """
        if not kg > 0:
            raise ModelError(f"added mass on {body!r} must be > 0 kg, got {kg}")
        m = self.copy()
        b = m.body(body)
        p = b.com.copy() if pos is None else np.asarray(pos, dtype=float)
        m_new = b.mass + kg
        com_new = (b.mass * b.com + kg * p) / m_new
        def shifted(mass, I_c, c):
            d = c - com_new
            return I_c + mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        I = shifted(b.mass, b.inertia_matrix(), b.com) + shifted(kg, np.zeros((3, 3)), p)
        b.mass, b.com = m_new, com_new
        b.inertia, b.inertia_quat = principal_axes(I)
        return m

    def with_scaled_segments(self, factors) -> "Model":
        """A copy with each body's mass and inertia multiplied by ``factors[i]`` (COMs unchanged)."""
        m = self.copy()
        for b, f in zip(m.bodies, np.broadcast_to(np.asarray(factors, float), (len(m.bodies),))):
            if not f > 0:
                raise ModelError(f"segment scale factor for {b.name!r} must be > 0, got {f}")
            b.mass *= float(f)
            b.inertia = b.inertia * float(f)
        return m

    # ---- validation and JSON ---------------------------------------------------------------------
    def validate(self) -> "Model":
        """Check structure and physics; raise :class:`ModelError` naming the offending field."""
        if not self.bodies:
            raise ModelError("model: 'bodies' is empty")
        seen = {}
        for i, b in enumerate(self.bodies):
            where = f"bodies[{i}] ({b.name})"
            if not isinstance(b.name, str) or not b.name:
                raise ModelError(f"bodies[{i}].name: must be a non-empty string")
            if b.name in seen:
                raise ModelError(f"{where}.name: duplicate body name {b.name!r}")
            seen[b.name] = i
        for i, b in enumerate(self.bodies):
            where = f"bodies[{i}] ({b.name})"
            if i == 0:
                if b.parent is not None:
                    raise ModelError(f"{where}.parent: the first body is the root and must have parent null")
                if b.joint.type != "free":
                    raise ModelError(f"{where}.joint.type: the root needs a 'free' joint, got {b.joint.type!r}")
            else:
                if b.parent is None:
                    raise ModelError(f"{where}.parent: only the first body may be a root (parent null)")
                if b.parent not in seen:
                    raise ModelError(f"{where}.parent: unknown parent {b.parent!r}")
                if b.joint.type == "free":
                    raise ModelError(f"{where}.joint.type: 'free' is only allowed on the root")
            if not (math.isfinite(b.mass) and b.mass > 0):
                raise ModelError(f"{where}.mass: must be a positive number of kg, got {b.mass}")
            I = np.asarray(b.inertia, float)
            if np.any(~np.isfinite(I)) or np.any(I <= 0):
                raise ModelError(f"{where}.inertia: principal moments must be > 0, got {I.tolist()}")
            tol = 1e-9 * I.sum()
            for k in range(3):
                if I[k] > I[(k + 1) % 3] + I[(k + 2) % 3] + tol:
                    raise ModelError(
                        f"{where}.inertia: {I.tolist()} violates the triangle inequality "
                        f"(I[{k}] > sum of the other two)")
        jnames = self.joint_names
        for i, n in enumerate(jnames):
            if jnames.index(n) != i:
                raise ModelError(f"bodies[{i}] ({self.bodies[i].name}).joint.name: duplicate joint name {n!r}")
        # cycles: follow parents from each body; more than len(bodies) hops means a cycle
        for i, b in enumerate(self.bodies):
            hops, cur = 0, b
            while cur.parent is not None:
                cur = self.bodies[seen[cur.parent]]
                hops += 1
                if hops > len(self.bodies):
                    raise ModelError(f"bodies[{i}] ({b.name}).parent: the parent chain forms a cycle")
        for i, b in enumerate(self.bodies):
            if b.parent is not None and seen[b.parent] > i:
                raise ModelError(
                    f"bodies[{i}] ({b.name}).parent: parent {b.parent!r} is listed after its child "
                    "(list bodies parents-first)")
        return self

    def to_dict(self) -> dict:
        return {"format": "warpgait-model", "version": 1, "name": self.name,
                "frame": "X left, Y up, Z forward; metres, kilograms, radians; quaternions w,x,y,z",
                "bodies": [b.to_dict() for b in self.bodies]}

    @staticmethod
    def from_dict(d: dict, source: str = "model") -> "Model":
        if not isinstance(d, dict):
            raise ModelError(f"{source}: expected a JSON object at the top level")
        bodies_in = d.get("bodies")
        if not isinstance(bodies_in, list):
            raise ModelError(f"{source}: field 'bodies' must be a list")
        bodies = []
        for i, bd in enumerate(bodies_in):
            where = f"{source}: bodies[{i}]"
            if not isinstance(bd, dict):
                raise ModelError(f"{where}: expected an object")
            name = bd.get("name")
            if not isinstance(name, str) or not name:
                raise ModelError(f"{where}.name: must be a non-empty string")
            where = f"{source}: bodies[{i}] ({name})"
            for key in ("mass", "com", "inertia", "joint"):
                if key not in bd:
                    raise ModelError(f"{where}.{key}: missing")
            try:
                mass = float(bd["mass"])
            except (TypeError, ValueError):
                raise ModelError(f"{where}.mass: not a number: {bd['mass']!r}") from None
            sites = bd.get("sites", {})
            if not isinstance(sites, dict):
                raise ModelError(f"{where}.sites: expected an object of name: [x, y, z]")
            sites = {str(k): _vec(v, 3, f"{where}.sites.{k}") for k, v in sites.items()}
            pts = bd.get("contact_points", [])
            pts = np.zeros((0, 3)) if len(pts) == 0 else np.stack(
                [_vec(p, 3, f"{where}.contact_points[{k}]") for k, p in enumerate(pts)])
            bodies.append(Body(
                name=name, parent=bd.get("parent"),
                joint=Joint.from_dict(bd["joint"], f"{where}.joint"),
                mass=mass,
                com=_vec(bd["com"], 3, f"{where}.com"),
                inertia=_vec(bd["inertia"], 3, f"{where}.inertia"),
                inertia_quat=_unit_quat(bd.get("inertia_quat", [1, 0, 0, 0]), f"{where}.inertia_quat"),
                shapes=[Shape.from_dict(s, f"{where}.shapes[{k}]") for k, s in enumerate(bd.get("shapes", []))],
                contact_points=pts, sites=sites,
            ))
        m = Model(name=str(d.get("name", "model")), bodies=bodies)
        try:
            m.validate()
        except ModelError as e:
            raise ModelError(f"{source}: {e}") from None
        return m

    def save_json(self, path) -> None:
        from .runfolder import atomic_write_text
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1))

    @staticmethod
    def load_json(path) -> "Model":
        from .textfiles import read_structured

        d = read_structured(path, ModelError, "model file")
        return Model.from_dict(d, source=str(path))


def mass_varied_population(model: Model, n: int, fraction: float, seed=0) -> list:
    """``n`` copies of ``model``, every segment's mass and inertia scaled by its own factor drawn uniformly from
    [1 − fraction, 1 + fraction] (``seed``: an int or a numpy Generator)."""
    if not (0 <= fraction < 1):
        raise ModelError(f"mass variation fraction must be in [0, 1), got {fraction}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return [model.with_scaled_segments(rng.uniform(1 - fraction, 1 + fraction, len(model.bodies))) if fraction else
            model.copy() for _ in range(n)]


# ---- small rotation helpers (numpy, w-x-y-z) -------------------------------------------------------

def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R) -> np.ndarray:
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q) * (1 if q[0] >= 0 else -1)


def principal_axes(I) -> tuple:
    """Principal moments (3,) and axes as a w-x-y-z quaternion of a symmetric 3×3 inertia."""
    vals, vecs = np.linalg.eigh(0.5 * (I + I.T))
    if np.linalg.det(vecs) < 0:
        vecs[:, 2] *= -1
    return vals, matrix_to_quat(vecs)
