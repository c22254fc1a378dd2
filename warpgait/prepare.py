"""The capture stage's host side: one recording file → a calibrated capture, the personal model, stance and joint
coordinates (``capture/`` does the work; this module only chains it and turns its errors into one line).

Used by ``warpgait capture`` and ``warpgait optimize`` alike, so both read a file the same way."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import WarpgaitError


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
    """(Capture, fusion report dict | None) of a path, a list of paths (several sensors of one walk on a common
    clock, fused by :func:`warpgait.capture.fusion.fuse_captures`) or a Capture (used as it is)."""
    from .capture.fusion import read_and_fuse
    from .capture.recording import Capture

    if isinstance(path, Capture):
        return path, None
    capture, fusion = read_and_fuse(path)
    return capture, (fusion.to_dict() if fusion is not None else None)


def prepare_capture(path, height: float, mass: float, sex: str = "male", model=None, cutoff: float = 2.0,
                    dt: float = 1.0 / 24.0, stance_override=None, denoise: bool = True,
                    min_contacts: int = 2, grf="auto") -> PreparedCapture:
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
    has any; a path reads an OpenSim GRF ``.mot`` file on the capture's clock; None: none."""
    from .capture.calibrate import calibrate
    from .capture.clean import clean
    from .capture.motion import capture_qpos
    from .capture.personal import personal_model
    from .capture.stance import detect_stance, load_stance_override

    raw, fusion = _read(path)
    cleaned = clean(raw, dt=dt)
    calibrated, cal = calibrate(cleaned, height, allow_standing=min_contacts == 0)
    segments = None
    if model is None:
        model, segments = personal_model(calibrated, height, mass, sex, name="personal")
    stance = load_stance_override(stance_override, calibrated) if stance_override else detect_stance(calibrated)
    qpos = capture_qpos(calibrated, model, cutoff=cutoff, denoise=denoise)
    contacts = sum(1 for s in ("left", "right") for f in range(1, len(stance[s])) if stance[s][f] and not stance[s][f - 1])
    if contacts < min_contacts:
        raise WarpgaitError(f"{capture_label(path)}: the capture is too short: {contacts} foot contact(s) found, at "
                            f"least {min_contacts} needed ({calibrated.time[-1]:.2f} s)")
    report = {"rows_read": raw.report.get("rows_read"), "rows_dropped": raw.report.get("rows_dropped"),
              "frames": int(calibrated.num_frames), "duration_s": float(calibrated.time[-1]),
              "frame": cal.to_dict()}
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
