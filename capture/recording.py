"""A captured skeleton motion (numpy): joint positions over time with tracking states and provenance."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import WarpgaitError
from .kinect import JOINTS


class CaptureError(WarpgaitError):
    """Bad capture input; the message names the file and line (or field)."""


@dataclass
class Capture:
    """Joint positions of one recording.

    Attributes:
        time: (F,) [s], increasing.
        positions: (F, J, 3) [m] in ``frame``; NaN where a joint is missing.
        tracking: (F, J) int8, 0 not tracked, 1 inferred, 2 tracked.
        frame: coordinate frame of ``positions``: ``kinect_camera`` (Y up, +Z toward the subject),
            ``z_up_floor`` (a floor frame with Z up), ``character`` (X left, Y up, Z forward, after calibration).
        joint_names: J names (Kinect v2 order by default).
        source: file it was read from.
        report: what reading and cleaning did (dropped rows with their line numbers and reasons, gaps, ...).
        source_time: (S,) [s] on the same clock as ``time``: the frames the positions were linearly interpolated
            from when :func:`~warpgait.capture.clean.clean` resampled them (None: not resampled). The noise
            model (:mod:`warpgait.capture.noise`) needs it.
    """

    time: np.ndarray
    positions: np.ndarray
    tracking: np.ndarray
    frame: str
    joint_names: tuple = JOINTS
    source: str = ""
    report: dict = field(default_factory=dict)
    source_time: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return len(self.time)

    def joint(self, name: str) -> np.ndarray:
        """(F, 3) positions of a joint."""
        return self.positions[:, self.joint_names.index(name)]

    def subset(self, index) -> "Capture":
        return Capture(self.time[index], self.positions[index], self.tracking[index], self.frame, self.joint_names,
                       self.source, dict(self.report), self.source_time)
