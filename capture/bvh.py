"""Biovision Hierarchy (``.bvh``) motion files → :class:`~warpgait.capture.recording.Capture`.

A small reader here rather than PyPI's ``bvh`` (0.3, 2017): that package tokenizes the whole file and so cannot
say on which line an error is, keeps the values as strings and has no forward kinematics; the format is small.

Layout::

    HIERARCHY
    ROOT Hips
    {
      OFFSET 0 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      JOINT LeftUpLeg
      {
        OFFSET 9 -2 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        ...
        End Site
        {
          OFFSET 0 -4 0
        }
      }
    }
    MOTION
    Frames: 120
    Frame Time: 0.0083333
    <one line per frame: every joint's channel values in hierarchy order>

**Forward kinematics**: a joint's local rotation is the product of its rotation channels in the order they are
listed (``Zrotation Xrotation Yrotation`` → R = Rz(a) · Rx(b) · Ry(c), degrees); its local translation is its
OFFSET, with its position channels where it has them replacing the OFFSET on the axes they name (Blender's
convention; the root's usually do). World: p = p_parent + R_parent · t, R = R_parent · R_local. End Sites give the free ends of
segments (the head top, toe tips, finger tips) for :mod:`warpgait.capture.skeletons`, which maps the joints to
the 25 landmarks by name (CMU conversions, Mixamo ``mixamorig:``, Truebones/SFU names).

**Units**: ``scale`` metres per file unit, else detected from the skeleton's leg length
(:func:`warpgait.capture.skeletons.detect_unit`: m, CMU units, inches, cm or mm). **Up**: detected (BVH is
usually Y up → ``frame`` ``y_up_floor``). Every parse error is one :class:`CaptureError` naming file and line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .readers import _is_float, _open_lines
from .recording import Capture, CaptureError
from .skeletons import detect_unit, skeleton_capture

POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
ROTATION_CHANNELS = {"xrotation": 0, "yrotation": 1, "zrotation": 2}


def axis_rotations(axis: int, angles_rad: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices about coordinate axis ``axis`` (0 X, 1 Y, 2 Z) by ``angles_rad`` (F,)."""
    c, s = np.cos(angles_rad), np.sin(angles_rad)
    R = np.zeros(angles_rad.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i], R[..., j, j] = c, c
    R[..., i, j], R[..., j, i] = -s, s
    return R


class BvhJoint:
    """One joint: name, parent index (-1 root), OFFSET (3,), channel names, first channel column, End Site
    offset (3,) or None, and the line it was declared on."""

    def __init__(self, name, parent, line):
        self.name, self.parent, self.line = name, parent, line
        self.offset = np.zeros(3)
        self.channels: list = []
        self.column = 0
        self.end_site = None


def _tokens(lines):
    for lineno, line in enumerate(lines, 1):
        for tok in line.split():
            yield lineno, tok


def parse_bvh(path) -> tuple:
    """(joints list of :class:`BvhJoint` in hierarchy order, motion (F, C) float, frame time [s]) of a BVH file."""
    path = Path(path)
    lines = _open_lines(path)
    toks = _tokens(lines)
    last = [len(lines)]

    def nxt(what):
        try:
            lineno, tok = next(toks)
        except StopIteration:
            raise CaptureError(f"{path}: line {last[0]}: file ends early, expected {what} (truncated)") from None
        last[0] = lineno
        return lineno, tok

    def number(what):
        lineno, tok = nxt(what)
        try:
            v = float(tok)
        except ValueError:
            raise CaptureError(f"{path}: line {lineno}: {tok!r} is not a number ({what})") from None
        if not math.isfinite(v):
            raise CaptureError(f"{path}: line {lineno}: {what} is {tok}")
        return v

    def expect(word):
        lineno, tok = nxt(repr(word))
        if tok.upper() != word.upper():
            raise CaptureError(f"{path}: line {lineno}: expected {word!r}, got {tok!r}")
        return lineno

    if not lines or not lines[0].strip().upper().startswith("HIERARCHY"):
        raise CaptureError(f"{path}: line 1: expected 'HIERARCHY' (not a BVH file)")
    expect("HIERARCHY")
    lineno, tok = nxt("'ROOT'")
    if tok.upper() != "ROOT":
        raise CaptureError(f"{path}: line {lineno}: expected 'ROOT', got {tok!r}")
    joints: list = []
    n_channels = 0
    stack = []  # open joints (index) / end sites (None)
    lineno, name = nxt("the root's name")
    joints.append(BvhJoint(name, -1, lineno))
    pending = len(joints) - 1
    while True:
        if pending is not None:
            expect("{")
            stack.append(pending)
            pending = None
        lineno, tok = nxt("a joint's body or '}'")
        key = tok.upper()
        if key == "OFFSET":
            off = np.array([number("OFFSET") for _ in range(3)])
            if stack[-1] is None:
                joints[stack[-2]].end_site = off
            else:
                joints[stack[-1]].offset = off
        elif key == "CHANNELS":
            if stack[-1] is None:
                raise CaptureError(f"{path}: line {lineno}: an End Site has no CHANNELS")
            ln, t = nxt("the channel count")
            if not t.isdigit():
                raise CaptureError(f"{path}: line {ln}: channel count {t!r} is not a whole number")
            j = joints[stack[-1]]
            j.column = n_channels
            for _ in range(int(t)):
                ln, ch = nxt("a channel name")
                if ch.lower() not in POSITION_CHANNELS and ch.lower() not in ROTATION_CHANNELS:
                    raise CaptureError(f"{path}: line {ln}: unknown channel {ch!r} of joint {j.name!r} (expected "
                                       "Xposition/Yposition/Zposition/Xrotation/Yrotation/Zrotation)")
                j.channels.append(ch.lower())
            n_channels += len(j.channels)
        elif key == "JOINT":
            if stack[-1] is None:
                raise CaptureError(f"{path}: line {lineno}: a JOINT inside an End Site")
            ln, name = nxt("a joint name")
            joints.append(BvhJoint(name, stack[-1], ln))
            pending = len(joints) - 1
        elif key == "END":
            ln, t = nxt("'Site'")
            if t.upper() != "SITE":
                raise CaptureError(f"{path}: line {ln}: expected 'End Site', got 'End {t}'")
            expect("{")
            stack.append(None)
        elif key == "}":
            stack.pop()
            if not stack:
                break
        else:
            raise CaptureError(f"{path}: line {lineno}: unexpected {tok!r} in the hierarchy")
    names = [j.name for j in joints]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise CaptureError(f"{path}: line {joints[names.index(dup)].line}: joint name {dup!r} occurs twice")
    lineno = expect("MOTION")
    expect("Frames:")
    ln, t = nxt("the frame count")
    if not t.isdigit():
        raise CaptureError(f"{path}: line {ln}: frame count {t!r} is not a whole number")
    n_frames = int(t)
    expect("Frame")
    expect("Time:")
    frame_time = number("the frame time")
    if not frame_time > 0:
        raise CaptureError(f"{path}: line {last[0]}: Frame Time must be > 0 s, got {frame_time:g}")
    motion = np.zeros((n_frames, n_channels))
    f = 0
    for lineno in range(last[0] + 1, len(lines) + 1):
        parts = lines[lineno - 1].split()
        if not parts:
            continue
        if f >= n_frames:
            raise CaptureError(f"{path}: line {lineno}: more motion lines than the {n_frames} frames declared")
        if len(parts) != n_channels:
            raise CaptureError(f"{path}: line {lineno}: expected {n_channels} channel values, got {len(parts)}"
                               + (" (truncated line?)" if len(parts) < n_channels else ""))
        try:
            row = np.array([float(p) for p in parts])
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise CaptureError(f"{path}: line {lineno}: {bad!r} is not a number") from None
        if not np.all(np.isfinite(row)):
            raise CaptureError(f"{path}: line {lineno}: NaN or infinite channel value")
        motion[f] = row
        f += 1
    if f < n_frames:
        raise CaptureError(f"{path}: line {len(lines)}: motion truncated: {n_frames} frames declared, {f} found")
    if n_frames < 2:
        raise CaptureError(f"{path}: line {last[0]}: {n_frames} frame(s); need a motion")
    return joints, motion, frame_time


def bvh_forward_kinematics(joints: list, motion: np.ndarray) -> tuple:
    """({joint name: (F, 3)} world positions, {joint name: (F, 3)} End Site positions), file units."""
    F = motion.shape[0]
    pos, rot = [], []
    ends = {}
    for j in joints:
        t = np.broadcast_to(j.offset, (F, 3)).copy()
        R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        for k, ch in enumerate(j.channels):
            v = motion[:, j.column + k]
            if ch in POSITION_CHANNELS:
                t[:, POSITION_CHANNELS[ch]] = v
            else:
                R = R @ axis_rotations(ROTATION_CHANNELS[ch], np.radians(v))
        if j.parent < 0:
            p, Rw = t, R
        else:
            p = pos[j.parent] + np.einsum("fij,fj->fi", rot[j.parent], t)
            Rw = rot[j.parent] @ R
        pos.append(p)
        rot.append(Rw)
        if j.end_site is not None:
            ends[j.name] = p + Rw @ j.end_site
    return {j.name: p for j, p in zip(joints, pos)}, ends


def read_bvh(path, scale: float | None = None) -> Capture:
    """Read a BVH file (module docstring). ``scale``: metres per file unit (default: detected from the legs)."""
    path = Path(path)
    joints, motion, frame_time = parse_bvh(path)
    pos, ends = bvh_forward_kinematics(joints, motion)
    if scale is None:
        unit, scale, stature = detect_unit(pos)
        if unit is None:
            scale, unit = 1.0, "m (no legs found)"
    else:
        if not (scale > 0 and math.isfinite(scale)):
            raise CaptureError(f"{path}: scale must be a positive number of metres per unit, got {scale!r}")
        unit = "given"
    time = np.arange(motion.shape[0]) * frame_time
    extra = {"frame_time_s": frame_time, "unit": unit, "joints": [j.name for j in joints],
             "channels": int(motion.shape[1])}
    return skeleton_capture(path, time, pos, ends, scale, "bvh", extra)
