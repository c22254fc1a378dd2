"""Acclaim skeleton + motion (CMU mocap ``.asf`` / ``.amc``) → :class:`~warpgait.capture.recording.Capture`.

* **ASF** (skeleton): ``:units`` (``length`` L: one file unit is 1/L inch — CMU's ``length 0.45`` gives
  0.0254 / 0.45 = 0.05644 m —, ``angle deg|rad``), ``:root`` (``order TX TY TZ RX RY RZ``, ``axis XYZ``,
  ``position``, ``orientation``), ``:bonedata`` blocks ``begin … end`` (``name``, ``direction`` — a unit vector
  in the world frame of the rest pose —, ``length``, ``axis ax ay az XYZ``, ``dof rx ry rz`` (any subset; other
  dofs are refused), ``limits`` ignored) and ``:hierarchy`` (``parent child child …`` lines).
* **AMC** (motion): header lines (``#`` comments, ``:FULLY-SPECIFIED``, ``:DEGREES`` / ``:RADIANS``), then per
  frame its number on a line of its own and one line per bone with dofs: ``root tx ty tz rx ry rz`` (in the
  root's ``order``), ``lfemur rx ry rz`` (in the bone's dof order). The rate is not stored: CMU captured at
  120 Hz (``fps``).

**Forward kinematics** (the Acclaim convention, as CMU's own viewer): a bone's axis matrix C = rotations by
its ``axis`` angles applied in the given order (``XYZ`` → C = Rz · Ry · Rx); its motion M likewise from the
frame's dof values (missing dofs 0) in that axis order; the bone's world rotation R = R_parent · C · M · Cᵀ and
its end = its start (the parent's end) + length · R · direction. The root: R = C_root · M_root · C_rootᵀ
(``orientation`` angles, rotations in the ``order`` field's order), position = the frame's TX TY TZ.
A joint's position is its bone's start (``lfemur`` = the hip centre), which :mod:`warpgait.capture.skeletons`
maps to the landmarks (the head top is the ``head`` bone's end).

**Files**: :func:`read_asf_amc` ``(asf, amc)``; :func:`read_amc` finds the skeleton beside a motion (CMU
``35_01.amc`` → ``35.asf``: the ``.asf`` named like the motion's stem up to its last ``_``, else the only
``.asf`` in the folder); :func:`read_asf` a skeleton path with exactly one ``.amc`` beside it. Errors: one
:class:`CaptureError` naming the file and line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .bvh import axis_rotations
from .recording import Capture, CaptureError
from .skeletons import skeleton_capture

CMU_FPS = 120.0
AXIS = {"x": 0, "y": 1, "z": 2}


def _lines(path) -> list:
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        raise CaptureError(f"{path}: no such file") from None
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None


def _floats(parts, path, lineno, n=None, what="values") -> np.ndarray:
    if n is not None and len(parts) != n:
        raise CaptureError(f"{path}: line {lineno}: expected {n} {what}, got {len(parts)}")
    try:
        v = np.array([float(p) for p in parts], float)
    except ValueError:
        bad = next(p for p in parts if not _isnum(p))
        raise CaptureError(f"{path}: line {lineno}: {bad!r} is not a number ({what})") from None
    if not np.all(np.isfinite(v)):
        raise CaptureError(f"{path}: line {lineno}: NaN or infinite value ({what})")
    return v


def _isnum(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def _order(s: str, path, lineno) -> str:
    o = s.lower()
    if sorted(o) != ["x", "y", "z"]:
        raise CaptureError(f"{path}: line {lineno}: rotation order {s!r} is not a permutation of XYZ")
    return o


def euler(angles_rad: np.ndarray, order: str) -> np.ndarray:
    """(F, 3, 3) rotations by ``angles_rad`` (F, 3) about x, y, z applied in ``order`` (fixed axes: 'xyz' →
    Rz · Ry · Rx)."""
    R = np.broadcast_to(np.eye(3), angles_rad.shape[:-1] + (3, 3)).copy()
    for a in order:
        R = axis_rotations(AXIS[a], angles_rad[..., AXIS[a]]) @ R
    return R


class AsfBone:
    """One bone: name, direction (3,), length [file units], axis angles (3,) [rad], axis order, dofs, parent
    name, declaring line."""

    def __init__(self, name, line):
        self.name, self.line = name, line
        self.direction = np.zeros(3)
        self.length = 0.0
        self.axis = np.zeros(3)
        self.order = "xyz"
        self.dof: list = []
        self.parent = None


def parse_asf(path) -> dict:
    """{"length": units value, "angle": "deg"|"rad", "root": {...}, "bones": {name: AsfBone}, "order": bones
    parents-first} of an ASF file (module docstring)."""
    path = Path(path)
    lines = _lines(path)
    units = {"length": 1.0, "angle": "deg"}
    root = {"order": ["tx", "ty", "tz", "rx", "ry", "rz"], "axis": "xyz", "position": np.zeros(3),
            "orientation": np.zeros(3)}
    bones: dict = {}
    children: dict = {}
    section = None
    bone = None
    seen_sections = set()
    for lineno, raw in enumerate(lines, 1):
        s = raw.split("#")[0].strip()
        if not s:
            continue
        parts = s.split()
        if parts[0].startswith(":"):
            section = parts[0][1:].lower()
            seen_sections.add(section)
            if section in ("name", "version", "documentation"):
                continue
            continue
        key = parts[0].lower()
        if section == "units":
            if key == "length":
                units["length"] = float(_floats(parts[1:], path, lineno, 1, "length unit")[0])
                if units["length"] <= 0:
                    raise CaptureError(f"{path}: line {lineno}: length unit must be > 0")
            elif key == "angle":
                if len(parts) != 2 or parts[1].lower() not in ("deg", "rad"):
                    raise CaptureError(f"{path}: line {lineno}: angle unit must be 'deg' or 'rad'")
                units["angle"] = parts[1].lower()
        elif section == "root":
            if key == "order":
                order = [p.lower() for p in parts[1:]]
                if sorted(order) != ["rx", "ry", "rz", "tx", "ty", "tz"]:
                    raise CaptureError(f"{path}: line {lineno}: root order must list TX TY TZ RX RY RZ once each")
                root["order"] = order
            elif key == "axis":
                if len(parts) != 2:
                    raise CaptureError(f"{path}: line {lineno}: expected 'axis XYZ'")
                root["axis"] = _order(parts[1], path, lineno)
            elif key in ("position", "orientation"):
                root[key] = _floats(parts[1:], path, lineno, 3, key)
        elif section == "bonedata":
            if key == "begin":
                bone = AsfBone(None, lineno)
            elif key == "end":
                if bone is None or bone.name is None:
                    raise CaptureError(f"{path}: line {lineno}: a bone block without a name")
                if bone.name in bones or bone.name == "root":
                    raise CaptureError(f"{path}: line {lineno}: bone {bone.name!r} defined twice")
                bones[bone.name] = bone
                bone = None
            elif bone is None:
                raise CaptureError(f"{path}: line {lineno}: {parts[0]!r} outside a bone's begin … end")
            elif key == "name":
                bone.name = parts[1] if len(parts) == 2 else None
            elif key == "direction":
                d = _floats(parts[1:], path, lineno, 3, "direction")
                n = np.linalg.norm(d)
                bone.direction = d / n if n > 0 else d
            elif key == "length":
                bone.length = float(_floats(parts[1:], path, lineno, 1, "length")[0])
            elif key == "axis":
                if len(parts) != 5:
                    raise CaptureError(f"{path}: line {lineno}: expected 'axis ax ay az XYZ'")
                bone.axis = _floats(parts[1:4], path, lineno, 3, "axis angles")
                bone.order = _order(parts[4], path, lineno)
            elif key == "dof":
                for d in parts[1:]:
                    if d.lower() not in ("rx", "ry", "rz"):
                        raise CaptureError(f"{path}: line {lineno}: unsupported dof {d!r} of bone {bone.name!r} "
                                           "(rx, ry, rz are read)")
                bone.dof = [d.lower() for d in parts[1:]]
        elif section == "hierarchy":
            if key in ("begin", "end"):
                continue
            for c in parts[1:]:
                if c in children:
                    raise CaptureError(f"{path}: line {lineno}: bone {c!r} has two parents")
                children[c] = (parts[0], lineno)
    if "bonedata" not in seen_sections:
        raise CaptureError(f"{path}: line {len(lines)}: no :bonedata section (not an ASF skeleton)")
    if bone is not None:
        raise CaptureError(f"{path}: line {len(lines)}: the bone block opened on line {bone.line} has no 'end'")
    ang = math.pi / 180.0 if units["angle"] == "deg" else 1.0
    for b in bones.values():
        b.axis = b.axis * ang
        if b.name not in children:
            raise CaptureError(f"{path}: line {b.line}: bone {b.name!r} is not in the :hierarchy")
    root["orientation"] = root["orientation"] * ang
    for c, (p, lineno) in children.items():
        if c not in bones:
            raise CaptureError(f"{path}: line {lineno}: :hierarchy names unknown bone {c!r}")
        if p != "root" and p not in bones:
            raise CaptureError(f"{path}: line {lineno}: :hierarchy names unknown parent {p!r}")
        bones[c].parent = p
    order, done = [], {"root"}
    while len(order) < len(bones):
        ready = [b for b in bones.values() if b.name not in done and b.parent in done]
        if not ready:
            cyc = next(b for b in bones.values() if b.name not in done)
            raise CaptureError(f"{path}: line {children[cyc.name][1]}: the :hierarchy has a cycle through "
                               f"{cyc.name!r}")
        for b in ready:
            order.append(b.name)
            done.add(b.name)
    return {"length": units["length"], "angle": units["angle"], "root": root, "bones": bones, "order": order}


def parse_amc(path, skeleton: dict) -> tuple:
    """(root (F, 6) in the root's ``order``, {bone: (F, len(dof))}, angles in radians (bool)) of an AMC file.
    Angles are returned in radians, the root translation in file units."""
    path = Path(path)
    lines = _lines(path)
    bones = skeleton["bones"]
    needed = [n for n in skeleton["order"] if bones[n].dof]
    scale = math.pi / 180.0
    frames: list = []
    cur = None
    cur_line = 0

    def close(lineno):
        if cur is None:
            return
        lack = [n for n in ["root"] + needed if n not in cur]
        if lack:
            raise CaptureError(f"{path}: line {lineno}: frame {len(frames) + 1} (line {cur_line}) lacks "
                               f"{', '.join(lack[:4])}{' …' if len(lack) > 4 else ''} (truncated motion?)")
        frames.append(cur)

    for lineno, raw in enumerate(lines, 1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            if s.upper().startswith(":RADIANS"):
                scale = 1.0
            elif s.upper().startswith(":DEGREES"):
                scale = math.pi / 180.0
            continue
        parts = s.split()
        if len(parts) == 1 and parts[0].isdigit():
            close(lineno)
            cur, cur_line = {}, lineno
            continue
        if cur is None:
            raise CaptureError(f"{path}: line {lineno}: expected a frame number, got {parts[0]!r}")
        name = parts[0]
        if name == "root":
            cur[name] = _floats(parts[1:], path, lineno, 6, "root values")
        elif name in bones:
            cur[name] = _floats(parts[1:], path, lineno, len(bones[name].dof), f"values for {name}'s dof "
                                f"{' '.join(bones[name].dof) or '(none)'}")
        else:
            raise CaptureError(f"{path}: line {lineno}: unknown bone {name!r} (not in the skeleton)")
    close(len(lines))
    if len(frames) < 2:
        raise CaptureError(f"{path}: line {len(lines)}: {len(frames)} frame(s); need a motion")
    root = np.array([f["root"] for f in frames])
    order = skeleton["root"]["order"]
    rot_cols = [i for i, c in enumerate(order) if c.startswith("r")]
    root[:, rot_cols] *= scale
    values = {n: np.array([f[n] for f in frames]).reshape(len(frames), -1) * scale for n in needed}
    return root, values


def asf_forward_kinematics(skeleton: dict, root: np.ndarray, values: dict) -> tuple:
    """({bone: (F, 3) start}, {bone: (F, 3) end}) in file units; the root's position under ``"root"``."""
    F = root.shape[0]
    r = skeleton["root"]
    order = r["order"]
    t = np.stack([root[:, order.index(c)] for c in ("tx", "ty", "tz")], axis=1)
    rot_order = "".join(c[1] for c in order if c.startswith("r"))
    ang = np.stack([root[:, order.index(c)] for c in ("rx", "ry", "rz")], axis=1)
    C = euler(r["orientation"][None], r["axis"])[0]
    R_root = C @ euler(ang, rot_order) @ C.T
    start, end, rot = {"root": t}, {"root": t}, {"root": R_root}
    for name in skeleton["order"]:
        b = skeleton["bones"][name]
        C = euler(b.axis[None], b.order)[0]
        a = np.zeros((F, 3))
        for k, d in enumerate(b.dof):
            a[:, AXIS[d[1]]] = values[name][:, k]
        R = rot[b.parent] @ C @ euler(a, b.order) @ C.T
        rot[name] = R
        start[name] = end[b.parent]
        end[name] = start[name] + b.length * (R @ b.direction)
    return start, end


def read_asf_amc(asf, amc, fps: float = CMU_FPS, scale: float | None = None) -> Capture:
    """Read a skeleton and one of its motions (module docstring). ``fps``: the motion's rate (not in the file;
    CMU 120 Hz); ``scale``: metres per file unit (default 0.0254 / the ASF's ``length``)."""
    asf, amc = Path(asf), Path(amc)
    if not (fps > 0 and math.isfinite(fps)):
        raise CaptureError(f"{amc}: fps must be > 0, got {fps!r}")
    sk = parse_asf(asf)
    root, values = parse_amc(amc, sk)
    start, end = asf_forward_kinematics(sk, root, values)
    unit = 0.0254 / sk["length"] if scale is None else float(scale)
    joints = {k: v for k, v in start.items() if k != "root"}
    ends = {k: v for k, v in end.items() if k != "root"}
    time = np.arange(root.shape[0]) / fps
    extra = {"skeleton": str(asf), "fps": fps, "asf_length_unit": sk["length"], "unit": "given" if scale else
             f"1/{sk['length']:g} inch", "bones": sk["order"]}
    return skeleton_capture(amc, time, joints, ends, unit, "asf-amc", extra)


def skeleton_for(amc) -> Path:
    """The ``.asf`` beside a motion: ``<stem up to its last '_'>.asf`` (CMU ``35_01.amc`` → ``35.asf``), else
    ``<stem>.asf``, else the only ``.asf`` in the folder."""
    amc = Path(amc)
    folder = amc.parent
    stem = amc.stem
    for cand in ([stem.rsplit("_", 1)[0]] if "_" in stem else []) + [stem]:
        for p in (folder / f"{cand}.asf", folder / f"{cand}.ASF"):
            if p.is_file():
                return p
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf") if folder.is_dir() else []
    if len(found) == 1:
        return found[0]
    raise CaptureError(f"{amc}: no skeleton: expected {stem.rsplit('_', 1)[0]}.asf beside it"
                       + (f" ({len(found)} .asf files in the folder, none named so)" if found else ""))


def read_amc(amc, fps: float = CMU_FPS, scale: float | None = None) -> Capture:
    """Read a motion with the skeleton found beside it (:func:`skeleton_for`)."""
    amc = Path(amc)
    if not amc.is_file():
        raise CaptureError(f"{amc}: no such file")
    return read_asf_amc(skeleton_for(amc), amc, fps, scale)


def read_asf(asf, fps: float = CMU_FPS, scale: float | None = None) -> Capture:
    """Read a skeleton with the one motion (``.amc``) beside it."""
    asf = Path(asf)
    if not asf.is_file():
        raise CaptureError(f"{asf}: no such file")
    found = sorted(p for p in asf.parent.iterdir() if p.suffix.lower() == ".amc")
    if len(found) != 1:
        raise CaptureError(f"{asf}: a skeleton needs its motion: {len(found)} .amc files beside it "
                           "(give the .amc file instead)")
    return read_asf_amc(asf, found[0], fps, scale)
