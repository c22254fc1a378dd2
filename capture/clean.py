"""Cleaning a capture: missing joints, short and long gaps, uniform resampling.

* Joints not tracked (state 0, NaN positions) and dropped frames leave gaps. Gaps up to ``max_gap`` seconds
  (default 0.25 s, about 7 Kinect frames) are filled by linear interpolation per joint. Longer gaps split the
  recording; the longest piece without such a gap is kept and the others are reported (a walk with a
  one-second hole is two walks, not one to be invented).
* Inferred joints (state 1) are kept; their share is reported.
* The result is resampled to a uniform interval ``dt`` (default 1/24 s, the founding report's rate) by linear
  interpolation; tracking states take the nearest original frame.
"""

from __future__ import annotations

import numpy as np

from .kinect import INFERRED
from .recording import Capture, CaptureError


def _segments(ok: np.ndarray) -> list:
    """(start, stop) runs of True."""
    runs, start = [], None
    for i, v in enumerate(ok):
        if v and start is None:
            start = i
        if not v and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(ok)))
    return runs


def clean(capture: Capture, dt: float = 1.0 / 24.0, max_gap: float = 0.25, min_duration: float = 0.5) -> Capture:
    """Fill short gaps, cut at long ones (keep the longest piece), resample to ``dt``; see the module docstring."""
    if not (dt > 0 and max_gap >= 0):
        raise CaptureError(f"{capture.source}: dt must be > 0 and max_gap >= 0")
    t = np.asarray(capture.time, float)
    pos = np.array(capture.positions, float)
    F, J = pos.shape[:2]
    if F < 2:
        raise CaptureError(f"{capture.source}: only {F} valid frame(s); need at least 2")
    report = dict(capture.report)
    missing = ~np.all(np.isfinite(pos), axis=2)  # (F, J)
    report["missing_joint_samples"] = int(missing.sum())
    report["inferred_joint_samples"] = int((capture.tracking == INFERRED).sum())
    # per joint: fill short gaps, mark frames inside long gaps as unusable
    usable = np.ones(F, bool)
    filled = 0
    for j in range(J):
        m = missing[:, j]
        if not m.any():
            continue
        good = np.nonzero(~m)[0]
        if len(good) < 2:
            raise CaptureError(f"{capture.source}: joint {capture.joint_names[j]} is missing in nearly every frame")
        for a, b in _segments(m):
            t0 = t[a - 1] if a > 0 else -np.inf
            t1 = t[b] if b < F else np.inf
            if t1 - t0 <= max_gap:
                for k in range(3):
                    pos[a:b, j, k] = np.interp(t[a:b], t[good], pos[good, j, k])
                filled += b - a
            else:
                usable[a:b] = False
    report["filled_joint_samples"] = filled
    # dropped frames: a jump in time longer than max_gap cuts the recording
    cut = np.nonzero(np.diff(t) > max_gap)[0]
    pieces = []
    for a, b in _segments(usable):
        edges = [a] + [c + 1 for c in cut if a <= c < b - 1] + [b]
        pieces += [(edges[i], edges[i + 1]) for i in range(len(edges) - 1)]
    pieces = [p for p in pieces if p[1] - p[0] >= 2]
    if not pieces:
        raise CaptureError(f"{capture.source}: no stretch of the recording without a gap longer than {max_gap} s")
    a, b = max(pieces, key=lambda p: t[p[1] - 1] - t[p[0]])
    report["pieces"] = [[float(t[p[0]]), float(t[p[1] - 1])] for p in pieces]
    report["kept"] = [float(t[a]), float(t[b - 1])]
    duration = t[b - 1] - t[a]
    if duration < min_duration:
        raise CaptureError(f"{capture.source}: the longest usable stretch lasts {duration:.2f} s "
                           f"(< {min_duration} s)")
    tt = t[a:b]
    n = int(np.floor((tt[-1] - tt[0]) / dt + 1e-9)) + 1
    new_t = tt[0] + dt * np.arange(n)
    new_pos = np.empty((n, J, 3))
    for j in range(J):
        for k in range(3):
            new_pos[:, j, k] = np.interp(new_t, tt, pos[a:b, j, k])
    nearest = np.clip(np.searchsorted(tt, new_t), 0, len(tt) - 1)
    report["resampled_dt"] = dt
    report["frames"] = n
    return Capture(new_t - new_t[0], new_pos, capture.tracking[a:b][nearest], capture.frame, capture.joint_names,
                   capture.source, report, source_time=tt - new_t[0])
