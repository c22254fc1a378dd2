"""OpenSim export: the character as an OpenSim 4 model (``.osim``) and motions as coordinate files (``.mot``).

The ``.osim`` is OpenSim 4 XML written with :mod:`xml.etree` (``opensim`` is not needed to write it; the tests
load it with OpenSim's own Python package). Units: metres, kilograms, seconds; angles in the ``.osim`` are
radians; the ``.mot`` has rotational coordinates in degrees (``inDegrees=yes``, the default) or radians.

Frames
------
* Ground follows the OpenSim convention: **X forward, Y up, Z right**. warpgait's world (X left, Y up,
  Z forward) maps into it by a rotation of +90° about Y: ``p_ground = R_GW · p_world`` with
  ``R_GW = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]`` (warpgait +Z → ground +X, warpgait +X → ground −Z). So the
  character walks along +X, and the OpenSim GUI's default camera sees it from the side. Gravity is
  ``(0, -9.81, 0)`` in both.
* Every Body frame *is* the warpgait body frame (X left, Y up, Z forward in the T-pose): ``mass_center`` is
  ``body.com`` and ``inertia`` is ``body.inertia_matrix()`` about the COM in that frame, written as OpenSim's
  ``Ixx Iyy Izz Ixy Ixz Iyz`` (the off-diagonal entries of the inertia matrix itself).
* A non-root joint's parent offset frame is warpgait's joint frame (``pos_parent``, ``quat_parent`` in the
  parent body); its child offset frame sits at ``pos_child`` in the child body, unrotated. OpenSim offset-frame
  orientations are body-fixed X-Y-Z angles [rad].

Joints and coordinates (``<j>`` = warpgait joint name; the ``.osim``'s coordinate order is body order and,
within a joint, the order listed here)
---------------------------------------------------------------------------------------------------------
* ``free`` (root) → CustomJoint ``<j>`` from ground, the pelvis convention of OpenSim's gait models:
  ``<j>_tilt``, ``<j>_list``, ``<j>_rotation`` = body-fixed rotations about ground Z, X, Y (singular only
  at list = ±90°, a body lying on its side, so turning on the spot is never singular), then ``<j>_tx``,
  ``<j>_ty``, ``<j>_tz`` = the root body origin in ground [m]. The child offset frame on the root body is
  rotated by ``R_GW^T`` so that all coordinates zero is the T-pose at the origin, facing +X.
* ``ball`` → BallJoint, OpenSim's own 3-DOF ball (Simbody's Ball mobilizer), so the GUI and tools treat it as
  a ball: ``<j>_rx``, ``<j>_ry``, ``<j>_rz`` = body-fixed X-Y-Z rotations in warpgait's joint frame (X the
  character's left, Y up, Z forward). Every rotation has such angles; they are singular only at ry = ±90°
  (e.g. a T-posed arm swung 90° horizontally), far from walking poses. A motion's quaternions are converted
  to these angles (:func:`motion_coordinates`).
* ``hinge`` → CustomJoint with one rotation ``<j>_0`` about ``axes[0]``, written verbatim (a PinJoint would
  need its Z axis rotated onto the hinge axis and extra rotated offset frames); range = the warpgait limits.
* ``universal`` → CustomJoint with rotations ``<j>_0`` about ``axes[0]``, then ``<j>_1`` about ``axes[1]``
  (body-fixed, as warpgait's ``R(a0, q0)·R(a1, q1)``); the third rotation axis ``a0 × a1`` is held at zero.
No coordinate is clamped (warpgait's limits are soft springs, so a motion may pass them slightly).

Geometry (display only): boxes → Brick, spheres → Sphere, capsules → Cylinder plus two end Spheres, each in
a PhysicalOffsetFrame component of its body. No muscles, contact or actuators are written.

Bodies are written in depth-first order (:meth:`Model.in_dfs_order`), and :func:`export_motion_mot` takes
``qpos`` in that layout, the layout of the engine and of recordings.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import WarpgaitError
from ..model import Model, quat_to_matrix

#: warpgait world → OpenSim ground (+90° about Y): ground X = warpgait Z (forward), ground Z = −warpgait X (right)
R_GROUND_WORLD = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
#: root rotation axes in ground (tilt, list, rotation), applied body-fixed in this order
ROOT_ROTATION_AXES = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
ROOT_TRANSLATION_SUFFIXES = ("tx", "ty", "tz")
ROOT_ROTATION_SUFFIXES = ("tilt", "list", "rotation")
BALL_SUFFIXES = ("rx", "ry", "rz")
TRANSLATION_RANGE = 100.0  # m; the GUI slider range of the root translations (not a limit)
OPENSIM_DOCUMENT_VERSION = "40000"


# ---- small helpers --------------------------------------------------------------------------------------

def _f(v) -> str:
    """Numbers as shortest round-trip decimal text (OpenSim reads them back bit for bit)."""
    return " ".join(repr(float(x)) for x in np.atleast_1d(v))


def _sub(parent: ET.Element, tag: str, text=None, **attrs) -> ET.Element:
    el = ET.SubElement(parent, tag, **attrs)
    if text is not None:
        el.text = text
    return el


def euler_body_fixed(R, order: str) -> np.ndarray:
    """Angles [rad] (3,) of body-fixed (intrinsic) rotations about ``order``'s axes, e.g. ``"XYZ"``:
    ``R = R_order[0](a0) · R_order[1](a1) · R_order[2](a2)``. At the singularity (middle angle ±90°) the
    last angle is set to 0 and the result still reproduces ``R``."""
    from scipy.spatial.transform import Rotation

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's "Gimbal lock detected"
        return Rotation.from_matrix(np.asarray(R, float)).as_euler(order.upper())


def euler_body_fixed_series(Rs, order: str) -> np.ndarray:
    """:func:`euler_body_fixed` for a time series of rotations (F, 3, 3), unwrapped along time so the angles
    do not jump by 2π between frames."""
    from scipy.spatial.transform import Rotation

    Rs = np.asarray(Rs, float).reshape(-1, 3, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        angles = Rotation.from_matrix(Rs).as_euler(order.upper())
    return np.unwrap(angles, axis=0)


def _complement_axes(axes) -> list:
    """``axes`` (1 or 2 unit vectors) completed to three linearly independent rotation axes."""
    axes = [np.asarray(a, float) / np.linalg.norm(a) for a in axes]
    if len(axes) == 1:
        a = axes[0]
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        b = np.cross(a, helper)
        axes.append(b / np.linalg.norm(b))
    c = np.cross(axes[0], axes[1])
    axes.append(c / np.linalg.norm(c))
    return axes


def _joint_names(model: Model) -> list:
    """OpenSim joint names: warpgait's joint names, with ``_joint`` appended where one equals a body name."""
    taken = set(model.body_names) | {"ground"}
    return [n if n not in taken else f"{n}_joint" for n in model.joint_names]


def coordinate_names(model: Model) -> list:
    """The ``.osim``'s coordinate names in its order (``model`` in depth-first order, see the module
    docstring), e.g. ``root_tilt … root_tz, spine_rx, spine_ry, spine_rz, …, knee_l_0, ankle_l_0, ankle_l_1``."""
    model = model.in_dfs_order()
    names = []
    for b, j in zip(model.bodies, model.joint_names):
        t = b.joint.type
        if t == "free":
            names += [f"{j}_{s}" for s in ROOT_ROTATION_SUFFIXES + ROOT_TRANSLATION_SUFFIXES]
        elif t == "ball":
            names += [f"{j}_{s}" for s in BALL_SUFFIXES]
        else:
            names += [f"{j}_{k}" for k in range(b.joint.nv)]
    return names


def rotational_mask(model: Model) -> np.ndarray:
    """True for each rotational coordinate of :func:`coordinate_names` (False: the root translations)."""
    mask = []
    for b in model.in_dfs_order().bodies:
        t = b.joint.type
        mask += [True] * 3 + [False] * 3 if t == "free" else [True] * (3 if t == "ball" else b.joint.nv)
    return np.array(mask, dtype=bool)


# ---- the model ------------------------------------------------------------------------------------------

def _coordinate(parent: ET.Element, name: str, lo: float, hi: float) -> None:
    c = _sub(parent, "Coordinate", name=name)
    _sub(c, "default_value", "0")
    _sub(c, "default_speed_value", "0")
    _sub(c, "range", _f([lo, hi]))
    _sub(c, "clamped", "false")
    _sub(c, "locked", "false")


def _offset_frame(parent: ET.Element, name: str, socket_parent: str, translation, rotation) -> ET.Element:
    fr = _sub(parent, "PhysicalOffsetFrame", name=name)
    _sub(fr, "socket_parent", socket_parent)
    _sub(fr, "translation", _f(translation))
    _sub(fr, "orientation", _f(euler_body_fixed(rotation, "XYZ")))
    return fr


def _sockets(el: ET.Element, parent_name: str, child_name: str) -> None:
    _sub(el, "socket_parent_frame", f"{parent_name}_offset")
    _sub(el, "socket_child_frame", f"{child_name}_offset")


def _frames(el: ET.Element, parent_path: str, parent_name: str, child_name: str,
            p_translation, p_rotation, c_translation, c_rotation) -> None:
    frames = _sub(el, "frames")
    _offset_frame(frames, f"{parent_name}_offset", parent_path, p_translation, p_rotation)
    _offset_frame(frames, f"{child_name}_offset", f"/bodyset/{child_name}", c_translation, c_rotation)


def _spatial_transform(el: ET.Element, rotations, translations) -> None:
    """``rotations``/``translations``: three (axis, coordinate name or None) each."""
    st = _sub(el, "SpatialTransform")
    for kind, items in (("rotation", rotations), ("translation", translations)):
        for k, (axis, coord) in enumerate(items):
            ax = _sub(st, "TransformAxis", name=f"{kind}{k + 1}")
            _sub(ax, "coordinates", coord or "")
            _sub(ax, "axis", _f(axis))
            if coord:
                fn = _sub(ax, "LinearFunction", name="function")
                _sub(fn, "coefficients", "1 0")
            else:
                fn = _sub(ax, "Constant", name="function")
                _sub(fn, "value", "0")


def _range(lo: float, hi: float) -> tuple:
    return (lo if math.isfinite(lo) else -math.pi, hi if math.isfinite(hi) else math.pi)


def _geometry(body_el: ET.Element, b) -> None:
    """Display geometry of body ``b``: one PhysicalOffsetFrame component per shape piece."""
    if not b.shapes:
        return
    comps = _sub(body_el, "components")

    def piece(name, pos, rot, geom_tag, **props):
        fr = _sub(comps, "PhysicalOffsetFrame", name=name)
        ag = _sub(fr, "attached_geometry")
        g = _sub(ag, geom_tag, name=f"{name}_geom")
        _sub(g, "socket_frame", "..")
        for key, value in props.items():
            _sub(g, key, _f(value))
        _sub(fr, "socket_parent", "..")
        _sub(fr, "translation", _f(pos))
        _sub(fr, "orientation", _f(euler_body_fixed(rot, "XYZ")))

    for k, s in enumerate(b.shapes):
        name = f"{b.name}_shape{k}"
        if s.kind == "box":
            piece(name, s.pos, quat_to_matrix(s.quat), "Brick", half_lengths=s.half_extents)
        elif s.kind == "sphere":
            piece(name, s.pos, np.eye(3), "Sphere", radius=s.radius)
        else:  # capsule: a Cylinder (along its frame's Y) between two end spheres
            d = s.p1 - s.p0
            y = d / np.linalg.norm(d)
            x = np.cross(y, [0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.cross(y, [1.0, 0.0, 0.0])
            x /= np.linalg.norm(x)
            rot = np.column_stack([x, y, np.cross(x, y)])
            piece(name, 0.5 * (s.p0 + s.p1), rot, "Cylinder", radius=s.radius, half_height=0.5 * np.linalg.norm(d))
            piece(f"{name}_end0", s.p0, np.eye(3), "Sphere", radius=s.radius)
            piece(f"{name}_end1", s.p1, np.eye(3), "Sphere", radius=s.radius)


def model_to_osim(model: Model, gravity=(0.0, -9.81, 0.0), geometry: bool = True) -> str:
    """OpenSim 4 ``.osim`` XML text of ``model`` (see the module docstring). ``gravity``: warpgait world
    frame [m/s²]; ``geometry``: write the display shapes."""
    model = model.in_dfs_order()
    if "ground" in model.body_names:
        raise WarpgaitError("OpenSim export: a body is named 'ground', OpenSim's own ground frame; rename it")
    jnames = _joint_names(model)
    doc = ET.Element("OpenSimDocument", Version=OPENSIM_DOCUMENT_VERSION)
    m = _sub(doc, "Model", name=model.name)
    _sub(m, "Ground", name="ground")
    _sub(m, "gravity", _f(R_GROUND_WORLD @ np.asarray(gravity, float)))
    _sub(m, "credits", "Exported by warpgait (warpgait.export.opensim); frames: ground X forward, Y up, Z right; "
                       "body frames as in warpgait (X left, Y up, Z forward in the T-pose).")
    _sub(m, "publications", "")
    _sub(m, "length_units", "meters")
    _sub(m, "force_units", "N")
    bodies = _sub(_sub(m, "BodySet", name="bodyset"), "objects")
    for b in model.bodies:
        el = _sub(bodies, "Body", name=b.name)
        if geometry:
            _geometry(el, b)
        I = b.inertia_matrix()
        _sub(el, "mass", _f(b.mass))
        _sub(el, "mass_center", _f(b.com))
        _sub(el, "inertia", _f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))
    joints = _sub(_sub(m, "JointSet", name="jointset"), "objects")
    for b, jn, wj in zip(model.bodies, jnames, model.joint_names):
        j = b.joint
        if j.type == "free":
            el = _sub(joints, "CustomJoint", name=jn)
            _sockets(el, "ground", b.name)
            coords = _sub(el, "coordinates")
            rot = [f"{wj}_{s}" for s in ROOT_ROTATION_SUFFIXES]
            tra = [f"{wj}_{s}" for s in ROOT_TRANSLATION_SUFFIXES]
            for c in rot:
                _coordinate(coords, c, -math.pi, math.pi)
            for c in tra:
                _coordinate(coords, c, -TRANSLATION_RANGE, TRANSLATION_RANGE)
            _frames(el, "/ground", "ground", b.name, np.zeros(3), np.eye(3), np.zeros(3), R_GROUND_WORLD.T)
            _spatial_transform(el, list(zip(ROOT_ROTATION_AXES, rot)), list(zip(np.eye(3), tra)))
            continue
        parent = b.parent
        p_rot = quat_to_matrix(j.quat_parent)
        if j.type == "ball":
            el = _sub(joints, "BallJoint", name=jn)
            _sockets(el, parent, b.name)
            coords = _sub(el, "coordinates")
            for s in BALL_SUFFIXES:
                _coordinate(coords, f"{wj}_{s}", -math.pi, math.pi)
            _frames(el, f"/bodyset/{parent}", parent, b.name, j.pos_parent, p_rot, j.pos_child, np.eye(3))
        else:
            el = _sub(joints, "CustomJoint", name=jn)
            _sockets(el, parent, b.name)
            coords = _sub(el, "coordinates")
            names = [f"{wj}_{k}" for k in range(j.nv)]
            for k, c in enumerate(names):
                _coordinate(coords, c, *_range(j.lower[k], j.upper[k]))
            _frames(el, f"/bodyset/{parent}", parent, b.name, j.pos_parent, p_rot, j.pos_child, np.eye(3))
            axes = _complement_axes(j.axes)
            _spatial_transform(el, list(zip(axes, names + [None] * (3 - len(names)))),
                               [(e, None) for e in np.eye(3)])
    ET.indent(doc, space="\t")
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(doc, encoding="unicode") + "\n"


def export_model_osim(model: Model, path, **kwargs) -> Path:
    """Write :func:`model_to_osim` to ``path`` (an ``.osim``) atomically; returns the path."""
    from ..runfolder import atomic_write_text
    return atomic_write_text(path, model_to_osim(model, **kwargs))


# ---- motions --------------------------------------------------------------------------------------------

def motion_coordinates(model: Model, qpos) -> np.ndarray:
    """The ``.osim``'s coordinate values (F, n) [rad, m] in :func:`coordinate_names` order for warpgait
    ``qpos`` (F, nq) or (nq,) in the layout of ``model.in_dfs_order()`` (the engine's and recordings').

    Root: rotations ``R_GW · R_root · R_GWᵀ`` as body-fixed Z-X-Y angles, translation ``R_GW · p_root``; ball
    quaternions as body-fixed X-Y-Z angles; hinge and universal angles unchanged. Euler angles are unwrapped
    along time (no 2π jumps between frames)."""
    model = model.in_dfs_order()
    q = np.atleast_2d(np.asarray(qpos, float))
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise WarpgaitError(f"OpenSim motion export: qpos has shape {np.shape(qpos)}, expected (frames, "
                            f"{model.nq}) for model {model.name!r}")
    if not np.all(np.isfinite(q)):
        raise WarpgaitError("OpenSim motion export: qpos has non-finite values")
    cols = []
    for b, s in zip(model.bodies, model.q_starts()):
        t = b.joint.type
        if t == "free":
            R_wb = _quat_series_to_matrices(q[:, s + 3:s + 7])
            R_gc = R_GROUND_WORLD @ R_wb @ R_GROUND_WORLD.T
            cols.append(euler_body_fixed_series(R_gc, "ZXY"))
            cols.append(q[:, s:s + 3] @ R_GROUND_WORLD.T)
        elif t == "ball":
            cols.append(euler_body_fixed_series(_quat_series_to_matrices(q[:, s:s + 4]), "XYZ"))
        else:
            cols.append(q[:, s:s + b.joint.nq])
    return np.concatenate(cols, axis=1)


def _quat_series_to_matrices(quats) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    quats = np.asarray(quats, float)
    norms = np.linalg.norm(quats, axis=1)
    if np.any(norms < 1e-9):
        raise WarpgaitError("OpenSim motion export: a quaternion in qpos has zero length")
    return Rotation.from_quat(quats[:, [1, 2, 3, 0]] / norms[:, None]).as_matrix()


def motion_to_mot(model: Model, time, qpos, in_degrees: bool = True, name: str | None = None) -> str:
    """``.mot`` text: header (name, ``version=1``, ``nRows``, ``nColumns``, ``inDegrees``, ``endheader``), then a
    tab-separated table of ``time`` and every coordinate of :func:`coordinate_names` (rotations in degrees
    if ``in_degrees``, else radians; root translations in metres)."""
    time = np.asarray(time, float).reshape(-1)
    values = motion_coordinates(model, qpos)
    if values.shape[0] != time.shape[0]:
        raise WarpgaitError(f"OpenSim motion export: {time.shape[0]} times but {values.shape[0]} qpos frames")
    if time.size and (not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0)):
        raise WarpgaitError("OpenSim motion export: time must be finite and strictly increasing")
    if in_degrees:
        values = values.copy()
        rot = rotational_mask(model)
        values[:, rot] = np.degrees(values[:, rot])
    labels = ["time"] + coordinate_names(model)
    lines = [name or f"{model.name}_coordinates", "version=1", f"nRows={len(time)}", f"nColumns={len(labels)}",
             f"inDegrees={'yes' if in_degrees else 'no'}",
             "# warpgait export: OpenSim ground X forward, Y up, Z right; translations in metres",
             "endheader", "\t".join(labels)]
    for t, row in zip(time, values):
        lines.append("\t".join(f"{x + 0.0:.12g}" for x in (t, *row)))  # + 0.0: no "-0"
    return "\n".join(lines) + "\n"


def export_recording_mot(model: Model, rec, path, world: int = 0, name: str | None = None) -> Path:
    """World ``world`` of a :class:`~warpgait.recording.Recording` as a ``.mot`` (:func:`export_motion_mot`), up to
    the frame where it stopped when it was terminated (a fall: the frozen frames after it are left out)."""
    n = rec.frames_simulated(world)
    return export_motion_mot(model, rec.time[world][:n], rec.qpos[world][:n], path, name=name)


def export_motion_mot(model: Model, time, qpos, path, in_degrees: bool = True, name: str | None = None) -> Path:
    """Write :func:`motion_to_mot` to ``path`` (a ``.mot``) atomically; returns the path. ``time`` (F,) [s],
    ``qpos`` (F, nq) in the layout of ``model.in_dfs_order()`` (e.g. ``recording.time[w]``,
    ``recording.qpos[w]``)."""
    from ..runfolder import atomic_write_text
    return atomic_write_text(path, motion_to_mot(model, time, qpos, in_degrees=in_degrees, name=name))
