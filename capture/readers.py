"""Readers for Kinect v2 25-joint recordings. Every parse error names the file and the line.

Formats:

* **pathological TSV** (``shared/data/kinect2-pathological``): tab-separated, no header, 101 columns per line:
  ``t, id0, x0, y0, z0, …, id24, x24, y24, z24`` — seconds, joint index, metres in a floor frame with Z up.
  No tracking states (all joints count as tracked). Rows holding NaN, denormal (0 < |v| < 1e-100) or
  out-of-range (|v| > 20 m) values occur in the real files: they are dropped and reported, not errors.
* **warpgait CSV** (:func:`write_warpgait_csv`): a first line ``# warpgait-kinect-csv 1``, then a header
  ``time,SpineBase_x,SpineBase_y,SpineBase_z,SpineBase_state,…`` (the 25 joints in SDK order), then one line per
  frame: time [s], per joint x, y, z [m] in Kinect camera space and the tracking state 0/1/2. Lines starting with
  ``#`` are comments. This is what a recorder (Kinect SDK / Kinect Studio export or any tool) should write.
* **DeepMimic** humanoid3d motion JSON (a clean reference walk): :func:`read_deepmimic` places Kinect landmarks
  on the character's joints by forward kinematics.
* **NTU RGB+D** ``.skeleton``: frame count; per frame a body count; per body a line of 10 values, a joint count
  (25) and 25 lines of 12 values (x y z depthX depthY colorX colorY orientationW X Y Z trackingState); camera
  space, 30 Hz. The first tracked body of each frame is used.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .kinect import JOINTS, TRACKED
from .recording import Capture, CaptureError

MAX_ABS_COORD = 20.0  # m
DENORMAL = 1e-100
WARPGAIT_CSV_MAGIC = "# warpgait-kinect-csv 1"


def _open_lines(path) -> list:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except FileNotFoundError:
        raise CaptureError(f"{path}: no such file") from None
    except UnicodeDecodeError as e:
        raise CaptureError(f"{path}: not a text file ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    return text.splitlines()


def _numbers(parts, path, lineno) -> np.ndarray:
    try:
        return np.array([float(p) for p in parts], dtype=float)
    except ValueError:
        bad = next(p for p in parts if not _is_float(p))
        raise CaptureError(f"{path}: line {lineno}: {bad!r} is not a number") from None


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _bad_value(values: np.ndarray) -> str | None:
    if np.any(np.isnan(values)):
        return "NaN"
    if np.any(np.isinf(values)):
        return "infinite value"
    a = np.abs(values)
    if np.any((a > 0) & (a < DENORMAL)):
        return "denormal value"
    if np.any(a > MAX_ABS_COORD):
        return f"coordinate beyond {MAX_ABS_COORD:g} m"
    return None


def _finish(path, times, frames, states, frame, dropped, fmt) -> Capture:
    if not frames:
        far = sum(1 for d in dropped if "beyond" in d["reason"])
        hint = (f"; {far} row(s) have coordinates beyond {MAX_ABS_COORD:g} m — are the units millimetres? "
                "Kinect files are in metres") if far and far >= len(dropped) // 2 else ""
        first = next((d["line"] for d in dropped if d["line"]), None)
        where = f"line {first}: " if first else ""
        raise CaptureError(f"{path}: {where}no valid frames ({len(dropped)} row(s) dropped){hint}")
    rows_read = len(frames) + len(dropped)  # each data row once: parsed, or dropped while parsing
    t = np.array(times)
    pos = np.array(frames)
    st = np.array(states, dtype=np.int8)
    order = np.argsort(t, kind="stable")
    if np.any(np.diff(t) <= 0):
        # keep the first of equal timestamps; report rows out of order
        keep = np.concatenate([[True], np.diff(t[order]) > 0])
        for i in order[~keep]:
            dropped.append({"line": None, "reason": f"duplicate timestamp {t[i]:.4f} s"})
        order = order[keep]
    t, pos, st = t[order], pos[order], st[order]
    report = {"format": fmt, "rows_read": rows_read, "rows_dropped": len(dropped),
              "dropped": dropped}
    return Capture(time=t, positions=pos, tracking=st, frame=frame, source=str(path), report=report)


def read_pathological_tsv(path) -> Capture:
    """Read a file of the Kinect v2 pathological-gait dataset (format in the module docstring)."""
    times, frames, states, dropped = [], [], [], []
    n_cols = 1 + 4 * len(JOINTS)
    for lineno, line in enumerate(_open_lines(path), 1):
        if not line.strip():
            continue
        parts = line.strip().split("\t")
        if len(parts) != n_cols:
            raise CaptureError(f"{path}: line {lineno}: expected {n_cols} tab-separated columns, got {len(parts)}")
        v = _numbers(parts, path, lineno)
        ids = v[1::4]
        if not np.isnan(ids).any() and not np.array_equal(ids, np.arange(len(JOINTS))):
            raise CaptureError(f"{path}: line {lineno}: joint ids are not 0..24 in order")
        xyz = np.stack([v[2::4], v[3::4], v[4::4]], axis=1)
        bad = _bad_value(xyz.ravel()) or ("bad time" if not (math.isfinite(v[0]) and v[0] >= 0) else None) \
            or ("NaN joint id" if np.isnan(ids).any() else None)
        if bad is not None:
            dropped.append({"line": lineno, "reason": bad})
            continue
        times.append(v[0])
        frames.append(xyz)
        states.append(np.full(len(JOINTS), TRACKED))
    times, wraps = unwrap_minute_clock(times)
    cap = _finish(path, times, frames, states, "z_up_floor", dropped, "pathological-tsv")
    cap.report["clock_wraps"] = wraps
    return cap


#: a timestamp this much [s] below the previous row's is the dataset's seconds-within-the-minute clock wrapping
CLOCK_WRAP_DROP = 30.0


def unwrap_minute_clock(times) -> tuple:
    """(times (F,) [s] in file order with 60 s added after each wrap of a seconds-within-the-minute clock, the
    number of wraps). The pathological-gait dataset's timestamps run e.g. 59.98 → 0.013: sorting them would put
    the walk's end before its start."""
    t = np.asarray(times, float)
    if len(t) < 2:
        return t, 0
    wrapped = np.diff(t) < -CLOCK_WRAP_DROP
    return t + 60.0 * np.concatenate([[0], np.cumsum(wrapped)]), int(wrapped.sum())


def read_warpgait_csv(path) -> Capture:
    """Read a warpgait Kinect CSV (format in the module docstring)."""
    lines = _open_lines(path)
    if not lines or lines[0].strip() != WARPGAIT_CSV_MAGIC:
        raise CaptureError(f"{path}: line 1: expected {WARPGAIT_CSV_MAGIC!r} (not a warpgait Kinect CSV)")
    header_expected = ["time"] + [f"{j}_{c}" for j in JOINTS for c in ("x", "y", "z", "state")]
    header_line = None
    times, frames, states, dropped = [], [], [], []
    for lineno, line in enumerate(lines[1:], 2):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in s.split(",")]
        if header_line is None:
            if parts != header_expected:
                wrong = next((f"column {i + 1} is {p!r}, expected {e!r}" for i, (p, e) in
                              enumerate(zip(parts, header_expected)) if p != e),
                             f"{len(parts)} columns, expected {len(header_expected)}")
                raise CaptureError(f"{path}: line {lineno}: bad header: {wrong}")
            header_line = lineno
            continue
        if len(parts) != len(header_expected):
            raise CaptureError(f"{path}: line {lineno}: expected {len(header_expected)} comma-separated columns, "
                               f"got {len(parts)}")
        v = _numbers(parts, path, lineno)
        st = v[4::4]
        if np.any(~np.isin(st, (0, 1, 2))):
            raise CaptureError(f"{path}: line {lineno}: tracking states must be 0, 1 or 2")
        xyz = np.stack([v[1::4], v[2::4], v[3::4]], axis=1)
        bad = _bad_value(xyz[st > 0].ravel()) or (None if math.isfinite(v[0]) else "bad time")
        if bad is not None:
            dropped.append({"line": lineno, "reason": bad})
            continue
        xyz[st == 0] = np.nan
        times.append(v[0])
        frames.append(xyz)
        states.append(st.astype(np.int8))
    if header_line is None:
        raise CaptureError(f"{path}: no header line (time,SpineBase_x,...)")
    return _finish(path, times, frames, states, "kinect_camera", dropped, "warpgait-csv")


def write_warpgait_csv(capture: Capture, path) -> Path:
    """Write ``capture`` (Kinect camera space) as a warpgait Kinect CSV, atomically."""
    import os
    import tempfile

    path = Path(path)
    header = ",".join(["time"] + [f"{j}_{c}" for j in JOINTS for c in ("x", "y", "z", "state")])
    rows = [WARPGAIT_CSV_MAGIC, f"# source: {capture.source or 'warpgait'}; Kinect camera space, metres", header]
    for f in range(capture.num_frames):
        cells = [f"{capture.time[f]:.6f}"]
        for j in range(len(JOINTS)):
            p = capture.positions[f, j]
            s = int(capture.tracking[f, j])
            cells += (["0", "0", "0", "0"] if s == 0 or not np.all(np.isfinite(p))
                      else [f"{p[0]:.5f}", f"{p[1]:.5f}", f"{p[2]:.5f}", str(s)])
        rows.append(",".join(cells))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # as open() would create it (mkstemp makes it 0600)
    with os.fdopen(fd, "w") as f:
        f.write("\n".join(rows) + "\n")
    os.replace(tmp, path)
    return path


def read_ntu_skeleton(path, fps: float = 30.0) -> Capture:
    """Read an NTU RGB+D ``.skeleton`` file (format in the module docstring)."""
    lines = _open_lines(path)
    pos = 0

    def next_line():
        nonlocal pos
        while pos < len(lines) and not lines[pos].strip():
            pos += 1
        if pos >= len(lines):
            raise CaptureError(f"{path}: line {pos + 1}: file ends early (truncated)")
        pos += 1
        return pos, lines[pos - 1].split()

    def ints(parts, lineno, n):
        if len(parts) != n or not all(p.lstrip("-").isdigit() for p in parts):
            raise CaptureError(f"{path}: line {lineno}: expected {n} integer(s), got {' '.join(parts)!r}")
        return [int(p) for p in parts]

    lineno, parts = next_line()
    (n_frames,) = ints(parts, lineno, 1)
    times, frames, states, dropped = [], [], [], []
    for f in range(n_frames):
        lineno, parts = next_line()
        (n_bodies,) = ints(parts, lineno, 1)
        chosen = None
        for _b in range(n_bodies):
            lineno, parts = next_line()
            if len(parts) != 10:
                raise CaptureError(f"{path}: line {lineno}: expected 10 body values, got {len(parts)}")
            lineno, parts = next_line()
            (n_joints,) = ints(parts, lineno, 1)
            if n_joints != len(JOINTS):
                raise CaptureError(f"{path}: line {lineno}: expected {len(JOINTS)} joints, got {n_joints}")
            xyz = np.zeros((n_joints, 3))
            st = np.zeros(n_joints, np.int8)
            for j in range(n_joints):
                lineno, parts = next_line()
                if len(parts) != 12:
                    raise CaptureError(f"{path}: line {lineno}: expected 12 joint values, got {len(parts)}")
                v = _numbers(parts, path, lineno)
                xyz[j] = v[:3]
                st[j] = int(v[11])
            if chosen is None:
                chosen = (xyz, st, lineno)
        if chosen is None:
            dropped.append({"line": lineno, "reason": "no body in frame"})
            continue
        xyz, st, lineno = chosen
        bad = _bad_value(xyz[st > 0].ravel())
        if bad is not None:
            dropped.append({"line": lineno, "reason": bad})
            continue
        xyz[st == 0] = np.nan
        times.append(f / fps)
        frames.append(xyz)
        states.append(st)
    return _finish(path, times, frames, states, "kinect_camera", dropped, "ntu-skeleton")


def read_capture(path) -> Capture:
    """Read any supported recording, chosen by content (warpgait CSV magic line), extension (``.skeleton`` →
    NTU, ``.c3d`` / ``.trc`` → gait-lab markers, :mod:`warpgait.capture.gaitlab`; ``.bvh``,
    :mod:`warpgait.capture.bvh`; ``.amc`` (its ``.asf`` beside it) or ``.asf`` (its one ``.amc`` beside it),
    :mod:`warpgait.capture.asfamc`) or else the pathological TSV layout."""
    p = Path(path)
    if p.suffix.lower() == ".skeleton":
        return read_ntu_skeleton(p)
    if p.suffix.lower() == ".c3d":
        from .gaitlab import read_c3d

        return read_c3d(p)
    if p.suffix.lower() == ".trc":
        from .gaitlab import read_trc

        return read_trc(p)
    if p.suffix.lower() == ".bvh":
        from .bvh import read_bvh

        return read_bvh(p)
    if p.suffix.lower() in (".amc", ".asf"):
        from .asfamc import read_amc, read_asf

        return read_amc(p) if p.suffix.lower() == ".amc" else read_asf(p)
    lines = _open_lines(p)
    if lines and lines[0].strip() == WARPGAIT_CSV_MAGIC:
        return read_warpgait_csv(p)
    first = next((ln for ln in lines if ln.strip()), "")
    if first.lstrip().startswith("{") and '"Frames"' in "\n".join(lines[:5]):
        return read_deepmimic(p)
    if "\t" in first:
        return read_pathological_tsv(p)
    raise CaptureError(f"{p}: line 1: unrecognized capture format (expected a warpgait Kinect CSV, an NTU "
                       ".skeleton file or a tab-separated pathological-gait file)")


#: DeepMimic humanoid3d joint → Kinect landmark, with an offset in that joint's frame [m] (the character's
#: shapes: the foot box spans x from −0.044 to 0.134 below the ankle, the head sphere sits 0.175 above the neck)
DEEPMIMIC_LANDMARKS = {
    "SpineBase": ("root", (0.0, 0.0, 0.0)), "SpineMid": ("chest", (0.0, 0.0, 0.0)),
    "SpineShoulder": ("neck", (0.0, 0.0, 0.0)), "Neck": ("neck", (0.0, 0.08, 0.0)), "Head": ("neck", (0.0, 0.175, 0.0)),
    "HipRight": ("right_hip", (0.0, 0.0, 0.0)), "KneeRight": ("right_knee", (0.0, 0.0, 0.0)),
    "AnkleRight": ("right_ankle", (0.0, 0.0, 0.0)), "FootRight": ("right_ankle", (0.11, -0.02, 0.0)),
    "HipLeft": ("left_hip", (0.0, 0.0, 0.0)), "KneeLeft": ("left_knee", (0.0, 0.0, 0.0)),
    "AnkleLeft": ("left_ankle", (0.0, 0.0, 0.0)), "FootLeft": ("left_ankle", (0.11, -0.02, 0.0)),
    "ShoulderRight": ("right_shoulder", (0.0, 0.0, 0.0)), "ElbowRight": ("right_elbow", (0.0, 0.0, 0.0)),
    "WristRight": ("right_wrist", (0.0, 0.0, 0.0)), "HandRight": ("right_wrist", (0.0, -0.07, 0.0)),
    "HandTipRight": ("right_wrist", (0.0, -0.15, 0.0)), "ThumbRight": ("right_wrist", (0.03, -0.05, 0.0)),
    "ShoulderLeft": ("left_shoulder", (0.0, 0.0, 0.0)), "ElbowLeft": ("left_elbow", (0.0, 0.0, 0.0)),
    "WristLeft": ("left_wrist", (0.0, 0.0, 0.0)), "HandLeft": ("left_wrist", (0.0, -0.07, 0.0)),
    "HandTipLeft": ("left_wrist", (0.0, -0.15, 0.0)), "ThumbLeft": ("left_wrist", (0.03, -0.05, 0.0)),
}
#: order of the joints' coordinates in a DeepMimic humanoid3d motion frame (after dt, root pos, root quat)
DEEPMIMIC_FRAME = (("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
                   ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1), ("left_ankle", 4),
                   ("left_shoulder", 4), ("left_elbow", 1))


def read_deepmimic(motion_path, character_path=None, cycles: int = 1) -> Capture:
    """A DeepMimic humanoid3d motion (JSON ``{"Loop", "Frames"}``) as Kinect-style landmarks (Y up, walking along
    +X, +Z the character's right: calibration finds these). ``character_path``: the humanoid3d character JSON
    (default ``humanoid3d.txt`` beside the motion). ``cycles`` > 1 repeats a wrapping clip, advancing the root by
    its displacement per cycle."""
    import json

    motion_path = Path(motion_path)
    character_path = Path(character_path) if character_path else motion_path.with_name("humanoid3d.txt")
    try:
        motion = json.loads(motion_path.read_text())
        character = json.loads(character_path.read_text())
    except FileNotFoundError as e:
        raise CaptureError(f"{e.filename}: no such file") from None
    except json.JSONDecodeError as e:
        raise CaptureError(f"{motion_path if 'Frames' not in str(e.doc)[:200] else character_path}: line {e.lineno}: "
                           f"invalid JSON ({e.msg})") from None
    frames = motion.get("Frames") if isinstance(motion, dict) else None
    if not isinstance(frames, list) or not frames:
        raise CaptureError(f"{motion_path}: field 'Frames' must be a non-empty list")
    width = 8 + sum(n for _, n in DEEPMIMIC_FRAME)
    try:
        joints = {j["Name"]: j for j in character["Skeleton"]["Joints"]}
    except (KeyError, TypeError):
        raise CaptureError(f"{character_path}: no Skeleton.Joints (not a DeepMimic character file)") from None
    data = []
    for k, fr in enumerate(frames):
        if not isinstance(fr, list) or len(fr) != width or not all(isinstance(x, (int, float)) for x in fr):
            raise CaptureError(f"{motion_path}: Frames[{k}]: expected {width} numbers")
        data.append(fr)
    data = np.array(data, float)
    if cycles > 1:
        shift = data[-1, 1:4] - data[0, 1:4]
        shift[1] = 0.0
        reps = [data[:-1] if c < cycles - 1 else data for c in range(cycles)]
        data = np.concatenate([r + np.concatenate([[0], c * shift, np.zeros(width - 4)]) for c, r in enumerate(reps)])

    def qmat(q):
        w, x, y, z = q / np.linalg.norm(q)
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    F = len(data)
    P = np.zeros((F, len(JOINTS), 3))
    for f in range(F):
        row = data[f]
        pose = {"root": (row[1:4], qmat(row[4:8]))}
        k = 8
        local = {}
        for name, n in DEEPMIMIC_FRAME:
            local[name] = row[k:k + n]
            k += n
        for name in ("chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
                     "right_wrist", "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow", "left_wrist"):
            j = joints[name]
            parent = [n for n, jj in joints.items() if jj["ID"] == j["Parent"]][0]
            pp, pR = pose[parent]
            pos = pp + pR @ np.array([j["AttachX"], j["AttachY"], j["AttachZ"]])
            v = local.get(name)
            if v is None:  # fixed joint
                R = pR
            elif len(v) == 4:
                R = pR @ qmat(v)
            else:  # revolute about the joint's z axis (DeepMimic's convention)
                c, s = np.cos(v[0]), np.sin(v[0])
                R = pR @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            pose[name] = (pos, R)
        for i, joint in enumerate(JOINTS):
            body, off = DEEPMIMIC_LANDMARKS[joint]
            p, R = pose[body]
            P[f, i] = p + R @ np.array(off)
    dt = float(data[0, 0])
    return Capture(np.arange(F) * dt, P, np.full((F, len(JOINTS)), TRACKED, np.int8), "deepmimic_y_up",
                   source=str(motion_path), report={"format": "deepmimic", "rows_read": F, "rows_dropped": 0,
                                                    "dropped": []})
