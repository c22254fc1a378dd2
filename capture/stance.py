"""Automatic stance detection from foot height and speed, with hysteresis (the founding report did it by hand).

A foot is in contact when its lowest landmark (Ankle/Foot) is low and slow: it enters contact when height
< ``h_on`` and horizontal speed < ``v_on``, and leaves it when height > ``h_off`` or speed > ``v_off``
(hysteresis, so noise does not flicker the state). Heights are relative to the capture's floor (calibrated
frame, y = 0) and the thresholds are relative to the foot landmarks' own low level: h_on = p10 + 4 cm,
h_off = p10 + 7 cm (p10 = 10th percentile of the foot's height over the capture), v_on = 0.8 m/s,
v_off = 1.2 m/s (the lowest landmark's horizontal speed after a 6 Hz zero-phase low-pass; these defaults were
chosen on synthetic Kinect captures of the canonical walk at 24 Hz, where they are right on 98 % of frames
without noise and 96 % with 1.5 cm noise). Short contacts or gaps (< ``min_duration``, 0.1 s) are removed.
An override file (JSON ``{"left": [[t0, t1], ...], "right": [...]}``, seconds of the cleaned capture's clock —
0 at its first kept frame — or, with ``"clock": "file"``, of the recording's own clock) replaces the detection.
"""

from __future__ import annotations

import numpy as np

from .motion import lowpass
from .recording import Capture, CaptureError


def _hysteresis(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    state = np.zeros(len(low), bool)
    on = bool(low[0])
    for i in range(len(low)):
        if on and high[i]:
            on = False
        elif not on and low[i]:
            on = True
        state[i] = on
    return state


def _remove_short(x: np.ndarray, n: int) -> np.ndarray:
    x = x.copy()
    for value in (True, False):
        i = 0
        while i < len(x):
            j = i
            while j < len(x) and x[j] == x[i]:
                j += 1
            if x[i] == value and j - i < n and i > 0 and j < len(x):
                x[i:j] = not value
            i = j
    return x


def detect_stance(capture: Capture, v_on: float = 0.8, v_off: float = 1.2, dh_on: float = 0.04,
                  dh_off: float = 0.07, min_duration: float = 0.1, smooth_hz: float = 6.0) -> dict:
    """{'left': (F,) bool, 'right': (F,) bool} foot contact per frame of a calibrated capture."""
    if capture.frame != "character":
        raise CaptureError(f"{capture.source}: stance detection needs a calibrated capture (frame 'character')")
    dt = float(np.median(np.diff(capture.time)))
    out = {}
    for side in ("Left", "Right"):
        pts = np.stack([capture.joint(f"Ankle{side}"), capture.joint(f"Foot{side}")])  # (2, F, 3)
        pts = np.stack([lowpass(p, 1 / dt, min(smooth_hz, 0.45 / dt)) for p in pts])
        h = pts[..., 1].min(0)
        vel = np.gradient(pts[..., [0, 2]], dt, axis=1)
        speed = np.linalg.norm(vel, axis=-1).min(0)
        base = np.percentile(h, 10)
        low = (h < base + dh_on) & (speed < v_on)
        high = (h > base + dh_off) | (speed > v_off)
        out[side.lower()] = _remove_short(_hysteresis(low, high), max(1, int(round(min_duration / dt))))
    return out


def load_stance_override(path, capture: Capture) -> dict:
    """Per-frame contacts of ``capture`` from an override file (see the module docstring).

    Times are seconds of the cleaned capture's clock (0 at its first kept frame, as in ``capture_clean.npz``), or,
    with ``"clock": "file"``, of the recording file's own clock (the cleaner's ``kept`` span maps one to the
    other)."""
    from ..textfiles import read_structured

    d = read_structured(path, CaptureError, "stance override file ({\"left\": [[t0, t1], ...], \"right\": [...]})")
    unknown = sorted(set(d) - {"left", "right", "clock"})
    if unknown:
        raise CaptureError(f"{path}: unknown field(s) {', '.join(map(repr, unknown))} (left, right, clock)")
    clock = d.get("clock", "capture")
    if clock not in ("capture", "file"):
        raise CaptureError(f"{path}: field 'clock' must be \"capture\" or \"file\", got {clock!r}")
    time = np.asarray(capture.time, float)
    if clock == "file":
        time = time + float((capture.report or {}).get("kept", [0.0])[0])
    out = {}
    for side in ("left", "right"):
        spans = d.get(side)
        if not isinstance(spans, list):
            raise CaptureError(f"{path}: field {side!r} must be a list of [start, end] seconds")
        flags = np.zeros(len(time), bool)
        for k, span in enumerate(spans):
            if not (isinstance(span, list) and len(span) == 2
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in span)
                    and span[0] <= span[1]):
                raise CaptureError(f"{path}: {side}[{k}]: expected [start, end] finite seconds with start <= end, "
                                   f"got {span!r}")
            flags |= (time >= span[0]) & (time <= span[1])
        out[side] = flags
    if not any(out[s].any() for s in out):
        raise CaptureError(f"{path}: no frame of the capture ({time[0]:.2f}–{time[-1]:.2f} s, {clock} clock) "
                           "lies in any stance span")
    return out
