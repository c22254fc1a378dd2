"""The capture stage's host side: one recording file → a calibrated capture, the personal model, stance and joint
coordinates (``capture/`` does the work; this module only chains it and turns its errors into one line).

Used by ``warpgait capture`` and ``warpgait optimize`` alike, so both read a file the same way."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import OptionError, WarpgaitError


@dataclass
class PreparedCapture:
    """A capture read, cleaned, calibrated and turned into model coordinates.

    ``calibrated``: the capture in the character frame (metres, X left, Y up, Z forward; time [s] from the first
    kept frame); ``stance``: {"left", "right"} per-frame contact flags (F,); ``qpos``: (F, nq) joint coordinates of
    ``model``; ``report``: rows read/dropped, frames, duration, detected frame; ``raw_report`` / ``cleaning``: the
    reader's and the cleaner's full reports; ``raw_frame``: the
    input file's coordinate frame as read."""

    path: str
    calibrated: object
    calibration: object
    model: object
    segments: dict
    stance: dict
    qpos: np.ndarray
    report: dict
    raw_report: dict | None = None
    cleaning: dict | None = None
    raw_frame: str | None = None
    fusion: dict | None = None
    ground_forces: np.ndarray | None = None  # (F, 2, 3) measured ground reaction per foot [N], calibrated frame


def capture_label(path) -> str:
    """How a capture input is named in messages: the path, or the paths joined by ', ' (several sensors)."""
    if isinstance(path, (list, tuple)):
        return ", ".join(str(p) for p in path)
    return str(getattr(path, "source", None) or path)


def _read(path) -> tuple:
    """(Capture, fusion report dict | None, the sensors' own captures | None) of a path, a list of paths (several
    sensors of one walk on a common clock, fused by :func:`warpgait.capture.fusion.fuse_captures`) or a Capture
    (used as it is)."""
    from .capture.fusion import fuse_captures
    from .capture.readers import read_capture
    from .capture.recording import Capture

    if isinstance(path, Capture):
        return path, None, None
    paths = [path] if isinstance(path, (str, Path)) else list(path)
    if len(paths) == 1:
        return read_capture(paths[0]), None, None
    views = [read_capture(p) for p in paths]
    capture, fusion = fuse_captures(views)
    return capture, fusion.to_dict(), views


def sensor_angles(views: list, model, height: float, dt: float) -> tuple:
    """([(name, time (F,) [s] on the walk's clock, qpos (F, nq) of ``model.in_dfs_order()``)], {name: why left
    out}) of the sensors of one walk: each sensor's capture cleaned (``dt`` [s]), calibrated (``height`` [m]) and
    turned into the tracking reference's angles (IK, noise-adaptive filter, no fixed low-pass); a view that cannot
    be calibrated or posed alone is left out."""
    from .capture.calibrate import calibrate
    from .capture.clean import clean
    from .capture.fusion import on_common_clock
    from .capture.motion import capture_qpos
    from .capture.recording import CaptureError

    model = model.in_dfs_order()
    caps, _ = on_common_clock(views)
    angles, left_out = [], {}
    for c in caps:
        name = str(c.source)
        try:
            cleaned = clean(c, dt=dt)
            calibrated, _ = calibrate(cleaned, height)
            q = capture_qpos(calibrated, model, cutoff=None, ik=True, denoise=True)
        except CaptureError as e:
            left_out[name] = str(e)
            continue
        angles.append((name, cleaned.report["kept"][0] + calibrated.time, q))
    return angles, left_out


def sensor_agreement(views: list, model, height: float, dt: float) -> dict:
    """How closely the sensors of one walk agree on its joint angles where they watched the same moments
    (:func:`warpgait.capture.agreement.view_agreement` of :func:`sensor_angles`), with ``views_left_out``. Its
    ``single_view_error_rad`` is the floor under any tracking RMS against one sensor's angles."""
    from .capture.agreement import view_agreement

    angles, left_out = sensor_angles(views, model, height, dt)
    out = view_agreement(model.in_dfs_order(), angles)
    out["views_left_out"] = left_out
    out["what"] = ("RMS difference of two sensors' joint angles (the tracking reference's: IK, noise-adaptive "
                   "filter) at the same moments, per overlapping pair; single_view_error_rad = median / sqrt(2), a "
                   "lower bound on one sensor's angle error where the two err independently")
    return out


def prepare_capture(path, height: float, mass: float, sex: str = "male", model=None, cutoff: float = 2.0,
                    dt: float = 1.0 / 24.0, stance_override=None, denoise: bool = True,
                    min_contacts: int = 2, grf="auto", foot_landmark: str = "capture") -> PreparedCapture:
    """Read → clean (resampled to ``dt`` [s]) → calibrate (scaled to ``height`` [m]) → personal model from the
    anthropometric tables and ``mass`` [kg] (unless ``model`` is given) → stance (detected, or the override file
    ``stance_override``) → joint coordinates (low-pass ``cutoff`` [Hz], noise-adaptive denoising unless
    ``denoise`` is False). Raises a :class:`~warpgait.errors.WarpgaitError` naming the file when the capture has
    fewer than ``min_contacts`` foot contacts (0: a static trial is accepted, its forward from the feet). ``path``: a recording file, a list of files (several sensors of one
    walk on a common clock, fused first by :func:`warpgait.capture.fusion.fuse_captures`; its report in
    ``fusion``) or a Capture.

    ``grf``: the measured ground reaction per foot (``ground_forces``, on the calibrated frames, each the mean over
    the frame's interval, NaN where a foot's force is not known — see
    :func:`warpgait.capture.forceplates.foot_ground_forces`): ``"auto"`` reads a C3D trial's force plates when it
    has any; a path reads an OpenSim GRF ``.mot`` file on the capture's clock; None: none.

    ``foot_landmark``: where the personal model puts the sensor's Foot landmark on the feet: ``"capture"``
    (default) locates it from the capture's flat-foot stance frames
    (:func:`warpgait.capture.personal.calibrate_foot_landmark`; ``report["foot_landmark"]``); ``"tables"`` keeps the
    tables' ball of the foot. A gait without a flat foot in stance (toe walking) must use ``"tables"``: its
    plantarflexion would otherwise be read as neutral. A given ``model`` is used as it is."""
    from .capture.calibrate import calibrate
    from .capture.clean import clean
    from .capture.motion import capture_qpos
    from .capture.personal import calibrate_foot_landmark, personal_model
    from .capture.stance import detect_stance, load_stance_override

    raw, fusion, views = _read(path)
    cleaned = clean(raw, dt=dt)
    calibrated, cal = calibrate(cleaned, height, allow_standing=min_contacts == 0)
    if foot_landmark not in ("capture", "tables"):
        raise OptionError(f"--foot-landmark: expected 'capture' or 'tables', got {foot_landmark!r}")
    segments, foot_report = None, None
    built = model is None
    if built:
        model, segments = personal_model(calibrated, height, mass, sex, name="personal")
    stance = load_stance_override(stance_override, calibrated) if stance_override else detect_stance(calibrated)
    if built and foot_landmark == "capture":
        model, foot_report = calibrate_foot_landmark(model, calibrated, stance)
    qpos = capture_qpos(calibrated, model, cutoff=cutoff, denoise=denoise)
    if views is not None:
        fusion["joint_angle_agreement"] = sensor_agreement(views, model, height, dt)
    contacts = sum(1 for s in ("left", "right") for f in range(1, len(stance[s])) if stance[s][f] and not stance[s][f - 1])
    if contacts < min_contacts:
        raise WarpgaitError(f"{capture_label(path)}: the capture is too short: {contacts} foot contact(s) found, at "
                            f"least {min_contacts} needed ({calibrated.time[-1]:.2f} s)")
    report = {"rows_read": raw.report.get("rows_read"), "rows_dropped": raw.report.get("rows_dropped"),
              "frames": int(calibrated.num_frames), "duration_s": float(calibrated.time[-1]),
              "frame": cal.to_dict()}
    if foot_report is not None:
        report["foot_landmark"] = foot_report
    forces = None
    plates = _force_plates(path, raw, grf)
    if plates is not None and plates.plates:
        from .capture.forceplates import foot_ground_forces

        forces, report["ground_forces"] = foot_ground_forces(
            plates, raw, calibrated.time, dt, rotation=cal.rotation, time_offset=float(cleaned.report["kept"][0]))
    return PreparedCapture(capture_label(path), calibrated, cal, model, segments, stance, qpos, report,
                           dict(raw.report), dict(cleaned.report), raw.frame, fusion, forces)


def _force_plates(path, raw, grf):
    """The trial's force plates (module ``capture.forceplates``) per ``grf`` (see :func:`prepare_capture`)."""
    from .capture.forceplates import c3d_force_plates, read_grf_mot

    if grf is None or grf is False:
        return None
    if grf == "auto":
        if isinstance(path, (str, Path)) and Path(path).suffix.lower() == ".c3d":
            return c3d_force_plates(path)
        return None
    return read_grf_mot(grf)
