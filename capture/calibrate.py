"""Calibration of a capture into warpgait's character frame (the founding report's §3.3.3).

1. **Up**: the direction from the feet to the head (medians over frames); the source axis closest to it is
   reported as the detected up axis (``+z`` for the floor-aligned pathological files, ``+y`` for Kinect camera
   space).
2. **Forward and tilt**: the least-squares line through the SpineBase trajectory (principal direction, oriented
   along the motion) is the walking direction; the up vector is made orthogonal to it, which removes the tilt
   of the floor or sensor about the left axis. Left = up × forward. The rotation has determinant +1: a camera
   recording of a subject walking toward the sensor (facing −Z) becomes a 180° rotation about Y, never a
   reflection.
3. **Scale** to the given real height. The stature is measured from segment lengths, which do not depend on
   posture (a walking head is lower than a standing one, and more so in a crouched gait): medians over frames of
   shank (knee→ankle) + thigh (hip→knee, both sides averaged) + SpineBase→SpineShoulder + 2 × SpineShoulder→Head
   (the Head joint sits mid-head), divided by 1 − :data:`ANKLE_HEIGHT_FRACTION` (the ankle's height above the
   sole, as in the standard model).
4. **Origin** between the feet (FootLeft/FootRight midpoint) in the first frame, on the floor; the floor lies
   ``foot_joint_height`` (default 0.03 m, the Kinect foot joints' height above the sole) below the stance foot's
   level: the median over frames of the lower Foot joint, each foot's height low-passed at 2 Hz (the lower foot
   is the one on the floor most of the time; a low percentile of the raw heights, as before, read the floor
   4 cm too low with 3 cm of foot noise), i.e. the report's "minus ε in Y".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .noise import measured_noise, sample_rate, segment_length
from .recording import Capture, CaptureError

#: ankle joint height above the sole as a fraction of stature (Drillis & Contini; the standard model's value)
ANKLE_HEIGHT_FRACTION = 0.039
AXIS_NAMES = ("x", "y", "z")


@dataclass
class Calibration:
    """Source → character transform: ``p_char = scale · R · (p_src − origin)``."""

    rotation: np.ndarray  # (3, 3), rows = left, up, forward in source coordinates
    origin: np.ndarray  # (3,) source coordinates [m]
    scale: float
    up_axis: str  # detected source up axis, e.g. '+z'
    forward_axis: str  # source axis closest to the walking direction, e.g. '+y'
    tilt_deg: float  # angle between the feet→head direction and the corrected up
    heading_deg: float  # walking direction about the up axis, from the source's forward axis
    measured_height: float  # [m] before scaling
    height: float  # [m] the real height given

    def to_dict(self) -> dict:
        return {"rotation": self.rotation.tolist(), "origin": self.origin.tolist(), "scale": self.scale,
                "up_axis": self.up_axis, "forward_axis": self.forward_axis, "tilt_deg": self.tilt_deg,
                "heading_deg": self.heading_deg, "measured_height_m": self.measured_height, "height_m": self.height}

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.scale * (np.asarray(points) - self.origin) @ self.rotation.T


def _axis_label(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + AXIS_NAMES[k]


def _steady(capture: Capture, x: np.ndarray) -> np.ndarray:
    """``x`` (F,) low-passed at 2 Hz where the capture is uniformly sampled and complete (else as it is): the
    floor is read from foot heights, and per-frame noise would move a low percentile of them down."""
    from .motion import lowpass

    try:
        fs = sample_rate(capture)
    except CaptureError:
        return x
    if len(x) < 16 or not np.all(np.isfinite(x)):
        return x
    return lowpass(x, fs, 2.0)


def measured_stature(capture: Capture) -> float:
    """Stature [capture units] from posture-independent segment lengths (see the module docstring), each a
    noise-corrected median distance (:func:`warpgait.capture.noise.segment_length`)."""
    noise = measured_noise(capture)

    def seg(a, b):
        length, d = segment_length(capture, a, b, noise)
        if len(d) == 0:
            raise CaptureError(f"{capture.source}: {a}→{b} is never seen; cannot measure the stature")
        return length

    legs = np.mean([seg(f"Knee{s}", f"Ankle{s}") + seg(f"Hip{s}", f"Knee{s}") for s in ("Left", "Right")])
    return (legs + seg("SpineBase", "SpineShoulder") + 2 * seg("SpineShoulder", "Head")) / (1 - ANKLE_HEIGHT_FRACTION)


def calibrate(capture: Capture, height: float, foot_joint_height: float = 0.03) -> tuple:
    """(calibrated Capture in the ``character`` frame, :class:`Calibration`)."""
    if not (0.5 < height < 2.6):
        raise CaptureError(f"{capture.source}: height {height} m is outside 0.5–2.6 m")
    P = capture.positions
    head = np.nanmedian(capture.joint("Head"), axis=0)
    feet = 0.5 * (capture.joint("FootLeft") + capture.joint("FootRight"))
    up0 = head - np.nanmedian(feet, axis=0)
    if not np.all(np.isfinite(up0)) or np.linalg.norm(up0) < 0.5:
        raise CaptureError(f"{capture.source}: cannot find the up direction (head–feet distance "
                           f"{np.linalg.norm(up0):.2f} m)")
    up0 /= np.linalg.norm(up0)
    base = capture.joint("SpineBase")
    ok = np.all(np.isfinite(base), axis=1)
    if ok.sum() < 3:
        raise CaptureError(f"{capture.source}: too few SpineBase samples to find the walking direction")
    c = base[ok] - base[ok].mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    fwd = vt[0]
    if np.dot(base[ok][-1] - base[ok][0], fwd) < 0:
        fwd = -fwd
    travel = float(np.dot(base[ok][-1] - base[ok][0], fwd))
    if travel < 0.3:
        raise CaptureError(f"{capture.source}: the subject moves only {travel:.2f} m; a walk is needed to find "
                           "the walking direction")
    up = up0 - np.dot(up0, fwd) * fwd
    up /= np.linalg.norm(up)
    left = np.cross(up, fwd)
    R = np.stack([left, up, fwd])
    tilt = float(np.degrees(np.arccos(np.clip(np.dot(up0, up), -1, 1))))
    # floor and scale
    foot_h = np.minimum(_steady(capture, capture.joint("FootLeft") @ up), _steady(capture, capture.joint("FootRight") @ up))
    measured = measured_stature(capture)
    scale = height / measured
    floor = float(np.nanmedian(foot_h)) - foot_joint_height / scale
    mid0 = feet[np.nonzero(np.all(np.isfinite(feet), axis=1))[0][0]]
    origin = mid0 - (np.dot(mid0, up) - floor) * up
    # heading: the walking direction's angle about up from the source axis closest to it
    fwd_label = _axis_label(fwd)
    k = AXIS_NAMES.index(fwd_label[1])
    ref = np.zeros(3)
    ref[k] = 1.0 if fwd_label[0] == "+" else -1.0
    ref = ref - np.dot(ref, up) * up
    heading = float(np.degrees(np.arctan2(np.dot(np.cross(ref, fwd), up), np.dot(ref, fwd))))
    cal = Calibration(rotation=R, origin=origin, scale=float(scale), up_axis=_axis_label(up0),
                      forward_axis=fwd_label, tilt_deg=tilt, heading_deg=heading, measured_height=float(measured),
                      height=float(height))
    out = Capture(capture.time.copy(), cal.apply(P), capture.tracking.copy(), "character", capture.joint_names,
                  capture.source, dict(capture.report, calibration=cal.to_dict()), capture.source_time)
    # sanity: the left hip must end up on the character's left (+X); otherwise the recording is mirrored
    lx = np.nanmedian(out.joint("HipLeft")[:, 0] - out.joint("HipRight")[:, 0])
    if not lx > 0:
        raise CaptureError(f"{capture.source}: HipLeft lies right of HipRight after calibration "
                           "(a mirrored recording or swapped left/right joints)")
    return out, cal
