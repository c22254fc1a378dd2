"""Gait-lab marker files → :class:`~warpgait.capture.recording.Capture`: C3D (through ``ezc3d``) and OpenSim /
Motion Analysis ``.trc`` (a small reader here: a plain tab-separated text format). The markers become
warpgait's landmarks by :mod:`warpgait.capture.markers`; the force plates are read by
:mod:`warpgait.capture.forceplates`.

* **Units** from POINT:UNITS (C3D) or the TRC header's ``Units`` (mm, cm or m) → metres.
* **Axes**: the vertical axis is detected from the data (the lab axis closest to the feet→head direction,
  medians over frames; gait labs use Z up, OpenSim Y up) and named in ``frame`` (``z_up_floor``,
  ``y_up_floor``, …); calibration (:mod:`warpgait.capture.calibrate`) then finds forward and scale as for any
  capture. The C3D's POINT:X_SCREEN/Y_SCREEN (the lab's declared display axes) are reported beside it.
* **Subject**: body mass [kg] and height [m] from the C3D parameters (PROCESSING:Bodymass / Height — Vicon
  Nexus; SUBJECTS:WEIGHT/HEIGHT and others where present), reported as ``report["subject"] = {"mass_kg",
  "height_m", "from"}`` for ``warpgait capture``/``optimize`` to use when ``--mass/--height`` are not given;
  for a TRC the OpenSim scale setup XML beside it (``<mass>``, ``<height>`` in mm) when there is exactly one.
* **Static trial**: a TRC walk is read with the static trial beside it (a ``*static*.trc`` in the same folder,
  if exactly one) for the markers only the static trial has (:func:`warpgait.capture.markers.add_static_markers`).
* Points that are not markers (Plug-in Gait's model outputs: angles, forces, moments, powers, the bones'
  ``…O/A/L/P`` points, CentreOfMass) are ignored: only the labels the marker sets name are used.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .kinect import JOINTS
from .markers import landmarks_from_markers
from .recording import Capture, CaptureError

UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
AXES = ("x", "y", "z")
#: C3D parameters holding the subject's mass [kg] and height (mm when > 3, else m), first found wins
MASS_PARAMS = (("PROCESSING", "Bodymass"), ("PROCESSING", "BODYMASS"), ("PROCESSING", "Mass"),
               ("SUBJECTS", "WEIGHT"), ("SUBJECTS", "MASS"), ("SUBJECT", "WEIGHT"), ("SUBJECT", "MASS"))
HEIGHT_PARAMS = (("PROCESSING", "Height"), ("PROCESSING", "HEIGHT"), ("SUBJECTS", "HEIGHT"), ("SUBJECT", "HEIGHT"))
WIDTH_PARAMS = ("LKneeWidth", "RKneeWidth", "LAnkleWidth", "RAnkleWidth", "LElbowWidth", "RElbowWidth",
                "LWristWidth", "RWristWidth")


def open_c3d(path):
    """The ezc3d object of a C3D file; a missing, unreadable or truncated file → one :class:`CaptureError`."""
    path = Path(path)
    if not path.is_file():
        raise CaptureError(f"{path}: no such file")
    try:
        import ezc3d
    except ImportError:
        raise CaptureError(f"{path}: reading C3D needs the 'ezc3d' package (pip install ezc3d)") from None
    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=False)
    except Exception as e:  # ezc3d raises RuntimeError/IOError with its own text
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CaptureError(f"{path}: not a readable C3D file ({msg}); truncated?") from None


def _value(params, group, name):
    g = params.get(group)
    if not g:
        return None
    for k, v in g.items():
        if k.lower() == name.lower() and isinstance(v, dict):
            return v.get("value")
    return None


def _number(v):
    try:
        a = np.ravel(np.asarray(v, float))
    except (TypeError, ValueError):
        return None
    return float(a[0]) if a.size and np.isfinite(a[0]) and a[0] > 0 else None


def c3d_subject(params) -> dict:
    """{"mass_kg", "height_m", "from"} from the C3D parameters (None where absent)."""
    out = {"mass_kg": None, "height_m": None, "from": {}}
    for g, n in MASS_PARAMS:
        m = _number(_value(params, g, n))
        if m is not None:
            out["mass_kg"], out["from"]["mass"] = m, f"{g}:{n}"
            break
    for g, n in HEIGHT_PARAMS:
        h = _number(_value(params, g, n))
        if h is not None:
            out["height_m"], out["from"]["height"] = (h / 1000.0 if h > 3 else h), f"{g}:{n}"
            break
    name = _value(params, "SUBJECTS", "NAMES")
    if name:
        out["name"] = str(name[0]).strip()
    return out


def _up_axis(P: np.ndarray) -> tuple:
    """(index, sign) of the lab axis closest to the feet→head direction of landmarks P (F, 25, 3)."""
    idx = {n: i for i, n in enumerate(JOINTS)}
    top = [idx[n] for n in ("Head", "SpineShoulder", "SpineBase") if np.isfinite(P[:, idx[n]]).any()]
    feet = [idx[n] for n in ("AnkleLeft", "AnkleRight", "FootLeft", "FootRight")]
    d = np.nanmedian(P[:, top[0]], axis=0) - np.nanmedian(np.nanmean(P[:, feet], axis=1), axis=0)
    k = int(np.argmax(np.abs(d)))
    return k, 1 if d[k] > 0 else -1


def _capture(path, time, markers, widths, static, subject, fmt, extra) -> Capture:
    P, st, rep = landmarks_from_markers(markers, str(path), widths, static)
    k, sign = _up_axis(P)
    frame = f"{AXES[k]}_up_floor" if sign > 0 else f"{AXES[k]}_down_floor"
    report = {"format": fmt, "rows_read": len(time), "rows_dropped": 0, "dropped": [], "subject": subject,
              "up_axis_detected": ("+" if sign > 0 else "-") + AXES[k], "landmarks": rep, **extra}
    return Capture(np.asarray(time, float), P, st, frame, JOINTS, str(path), report)


def read_c3d(path) -> Capture:
    """Read a C3D gait-lab trial (module docstring): landmarks on the point clock, subject mass/height and the
    force-plate summary in the report (plates: :func:`warpgait.capture.forceplates.c3d_force_plates`)."""
    path = Path(path)
    c = open_c3d(path)
    params = c["parameters"]
    labels = list(_value(params, "POINT", "LABELS") or [])
    for extra_group in ("LABELS2", "LABELS3", "LABELS4"):
        labels += list(_value(params, "POINT", extra_group) or [])
    units = str((_value(params, "POINT", "UNITS") or ["mm"])[0]).strip().lower()
    if units not in UNIT_SCALE:
        raise CaptureError(f"{path}: POINT:UNITS {units!r} is not mm, cm or m")
    u = UNIT_SCALE[units]
    pts = np.asarray(c["data"]["points"], float)  # (4, N, F)
    if pts.shape[1] == 0 or pts.shape[2] < 2:
        raise CaptureError(f"{path}: POINT: {pts.shape[2]} frame(s) of {pts.shape[1]} point(s); need a trial")
    labels = labels[:pts.shape[1]]
    xyz = np.transpose(pts[:3], (2, 1, 0)) * u  # (F, N, 3)
    resid = c["data"].get("meta_points", {}).get("residuals")
    if resid is not None:
        r = np.asarray(resid, float)
        r = r[0] if r.ndim == 3 else r  # (N, F)
        if r.shape == xyz.shape[1::-1]:
            xyz[r.T < 0] = np.nan  # a negative residual marks an invalid point
    xyz[np.all(xyz == 0, axis=2)] = np.nan  # a (0, 0, 0) point is a gap in C3D
    markers = {}
    for i, lab in enumerate(labels):
        lab = str(lab).strip()
        if lab and lab not in markers:
            markers[lab] = xyz[:, i]
    rate = float(c["header"]["points"]["frame_rate"])
    first = int(c["header"]["points"]["first_frame"])
    time = (first + np.arange(xyz.shape[0])) / rate
    widths = {}
    for n in WIDTH_PARAMS:
        w = _number(_value(params, "PROCESSING", n))
        if w is not None:
            widths[n] = w * 1e-3
    d = _number(_value(params, "PROCESSING", "Marker Diameter"))
    if d is not None:
        widths["MarkerDiameter"] = d * 1e-3
    subject = c3d_subject(params)
    fp_used = _number(_value(params, "FORCE_PLATFORM", "USED"))
    extra = {"point_rate_hz": rate, "units": units, "first_frame": first,
             "screen_axes": [str((_value(params, "POINT", a) or [""])[0]) for a in ("X_SCREEN", "Y_SCREEN")],
             "force_plates": int(fp_used or 0), "widths_m": widths}
    if "CentreOfMass" in markers:
        extra["has_centre_of_mass"] = True
    return _capture(path, time, markers, widths, None, subject, "c3d", extra)


def c3d_point(path, label: str) -> np.ndarray | None:
    """(F, 3) [m] of one C3D point (e.g. a Plug-in Gait output such as CentreOfMass or LFEO), None if absent."""
    c = open_c3d(path)
    labels = [str(x).strip() for x in (_value(c["parameters"], "POINT", "LABELS") or [])]
    labels += [str(x).strip() for x in (_value(c["parameters"], "POINT", "LABELS2") or [])]
    if label not in labels:
        return None
    u = UNIT_SCALE[str((_value(c["parameters"], "POINT", "UNITS") or ["mm"])[0]).strip().lower()]
    p = np.asarray(c["data"]["points"], float)[:3, labels.index(label)].T * u
    p[np.all(p == 0, axis=1)] = np.nan
    return p


def read_trc_markers(path) -> tuple:
    """(time (F,) [s], {label: (F, 3) [m]}, header dict) of a ``.trc`` file. Layout: line 1 ``PathFileType``;
    line 2 header names, line 3 their values (DataRate, NumFrames, NumMarkers, Units, …); line 4 ``Frame#
    Time name1 <tab><tab> name2 …``; line 5 ``X1 Y1 Z1 …``; then (after an optional blank line) one
    tab-separated row per frame, empty cells for occluded markers."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="strict").splitlines()
    except FileNotFoundError:
        raise CaptureError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CaptureError(f"{path}: cannot read ({e})") from None
    if not lines or not lines[0].startswith("PathFileType"):
        raise CaptureError(f"{path}: line 1: expected 'PathFileType' (not a .trc file)")
    if len(lines) < 5:
        raise CaptureError(f"{path}: line {len(lines)}: the header ends early (5 lines needed)")
    keys, vals = lines[1].split("\t"), lines[2].split("\t")
    keys = [k.strip() for k in keys]
    vals = [v.strip() for v in vals if v.strip() != ""] if len(vals) != len(keys) else [v.strip() for v in vals]
    header = dict(zip(keys, vals))
    units = header.get("Units", "mm").lower()
    if units not in UNIT_SCALE:
        raise CaptureError(f"{path}: line 3: Units {units!r} is not mm, cm or m")
    names = [n.strip() for n in lines[3].split("\t")]
    if len(names) < 2 or names[0].lower() != "frame#" or names[1].lower() != "time":
        raise CaptureError(f"{path}: line 4: expected 'Frame#<tab>Time<tab><markers>…'")
    labels = [n for n in names[2:] if n]
    try:
        n_markers = int(float(header.get("NumMarkers", len(labels))))
        n_frames = int(float(header.get("NumFrames", -1)))
    except ValueError:
        raise CaptureError(f"{path}: line 3: NumMarkers/NumFrames are not numbers") from None
    if n_markers != len(labels):
        raise CaptureError(f"{path}: line 4: {len(labels)} marker names, the header says NumMarkers={n_markers}")
    width = 2 + 3 * len(labels)
    rows, times = [], []
    for k, ln in enumerate(lines[5:], 6):
        if not ln.strip():
            continue
        parts = ln.rstrip("\r\n").split("\t")
        if len(parts) > width and not any(p.strip() for p in parts[width:]):
            parts = parts[:width]
        if len(parts) < 2:
            raise CaptureError(f"{path}: line {k}: expected {width} tab-separated cells, got {len(parts)}")
        parts += [""] * (width - len(parts))
        if len(parts) != width:
            raise CaptureError(f"{path}: line {k}: expected {width} tab-separated cells, got {len(parts)}")
        try:
            times.append(float(parts[1]))
            rows.append([float(p) if p.strip() else np.nan for p in parts[2:]])
        except ValueError:
            bad = next(p for p in parts if p.strip() and not re.fullmatch(r"[-+0-9.eE]+|nan|NaN", p.strip()))
            raise CaptureError(f"{path}: line {k}: {bad!r} is not a number") from None
    if n_frames >= 0 and len(rows) != n_frames:
        raise CaptureError(f"{path}: {len(rows)} frame rows, the header says NumFrames={n_frames} (truncated?)")
    if len(rows) < 2:
        raise CaptureError(f"{path}: {len(rows)} frame row(s); need a trial")
    xyz = np.array(rows).reshape(len(rows), len(labels), 3) * UNIT_SCALE[units]
    return np.array(times), {lab: xyz[:, i] for i, lab in enumerate(labels)}, header


def opensim_subject(folder) -> dict:
    """{"mass_kg", "height_m", "from"} from the one OpenSim scale setup XML (``<mass>``, ``<height>`` in mm) in
    ``folder`` (None where absent or ambiguous)."""
    import xml.etree.ElementTree as ET

    out = {"mass_kg": None, "height_m": None, "from": {}}
    cands = []
    for p in sorted(Path(folder).glob("*.xml")):
        try:
            root = ET.parse(p).getroot()
        except (ET.ParseError, OSError):
            continue
        if root.find(".//ScaleTool") is not None or root.tag == "ScaleTool":
            cands.append((p, root))
    if len(cands) != 1:
        return out
    p, root = cands[0]
    m, h = root.find(".//ScaleTool/mass"), root.find(".//ScaleTool/height")
    if m is not None and _number(m.text) is not None:
        out["mass_kg"], out["from"]["mass"] = _number(m.text), f"{p.name}: <mass>"
    if h is not None and _number(h.text) is not None:
        hv = _number(h.text)
        out["height_m"], out["from"]["height"] = (hv / 1000.0 if hv > 3 else hv), f"{p.name}: <height>"
    return out


def find_static_trial(path) -> Path | None:
    """The one ``*static*.trc`` beside ``path`` (not ``path`` itself), or None."""
    path = Path(path)
    if "static" in path.name.lower():
        return None
    cands = [p for p in path.parent.glob("*.trc") if "static" in p.name.lower() and p != path]
    return cands[0] if len(cands) == 1 else None


def read_trc(path, static="auto") -> Capture:
    """Read an OpenSim/Motion Analysis ``.trc`` marker file as a Capture. ``static``: a static trial's .trc
    for the markers only it has; ``"auto"`` (default) takes the one ``*static*.trc`` beside the file, None
    none."""
    path = Path(path)
    time, markers, header = read_trc_markers(path)
    static_path = find_static_trial(path) if static == "auto" else (Path(static) if static else None)
    static_markers = read_trc_markers(static_path)[1] if static_path else None
    subject = opensim_subject(path.parent)
    extra = {"point_rate_hz": float(header.get("DataRate", 0) or 0), "units": header.get("Units", "mm").lower(),
             "static_trial": str(static_path) if static_path else None}
    return _capture(path, time, markers, {}, static_markers, subject, "trc", extra)


def subject_of(path) -> dict:
    """{"mass_kg", "height_m", "from"} that a gait-lab file states about its subject (C3D parameters; the
    OpenSim scale setup XML beside a .trc); all None for other formats or when absent. ``path`` may be a list
    (several files of one walk): the first that states a value wins."""
    paths = [path] if isinstance(path, (str, Path)) else list(path)
    paths = [q.strip() for p in paths for q in ([str(p)] if Path(p).is_file() else str(p).split(",")) if q.strip()]
    out = {"mass_kg": None, "height_m": None, "from": {}}
    for p in map(Path, paths):
        suffix = p.suffix.lower()
        if suffix == ".c3d":
            s = c3d_subject(open_c3d(p)["parameters"])
        elif suffix == ".trc":
            s = opensim_subject(p.parent)
        else:
            continue
        for k, key in (("mass_kg", "mass"), ("height_m", "height")):
            if out[k] is None and s[k] is not None:
                out[k], out["from"][key] = s[k], f"{p.name}: {s['from'][key]}"
    return out


def fill_subject(path, height, mass) -> tuple:
    """(height [m], mass [kg], note) with a missing ``height``/``mass`` taken from the file's own subject data
    (:func:`subject_of`); note says what was taken ('' if nothing)."""
    if height is not None and mass is not None:
        return height, mass, ""
    s = subject_of(path)
    taken = []
    if height is None and s["height_m"] is not None:
        height = s["height_m"]
        taken.append(f"height {height:.3f} m ({s['from']['height']})")
    if mass is None and s["mass_kg"] is not None:
        mass = s["mass_kg"]
        taken.append(f"mass {mass:.1f} kg ({s['from']['mass']})")
    return height, mass, ("from the file: " + ", ".join(taken)) if taken else ""
