"""Calibration of a capture into warpgait's character frame (the founding report's §3.3.3).

1. **Up**: the direction from the feet to the head (medians over frames); the source axis closest to it is
   reported as the detected up axis (``+z`` for the floor-aligned pathological files, ``+y`` for Kinect camera
   space).
2. **Forward and tilt**: the least-squares line through the SpineBase trajectory (principal direction, oriented
   along the motion) is the walking direction (a treadmill walk, whose pelvis stays in place, is first made the
   equivalent overground walk: see :func:`treadmill_belt`); the up vector is made orthogonal to it, which removes the tilt
   of the floor or sensor about the left axis. Left = up × forward. The rotation has determinant +1: a camera
   recording of a subject walking toward the sensor (facing −Z) becomes a 180° rotation about Y, never a
   reflection.
3. **Scale** to the given real height (Kinect and animation skeletons, whose size is only nominal: a Kinect
   skeleton's joints sit inside the body by a person-dependent amount). The stature is measured from segment
   lengths, which do not depend on posture (a walking head is lower than a standing one, and more so in a
   crouched gait): medians over frames of shank (knee→ankle) + thigh (hip→knee, both sides averaged) +
   SpineBase→SpineShoulder + 2 × SpineShoulder→Head (the Head joint sits mid-head), divided by
   1 − :data:`ANKLE_HEIGHT_FRACTION` (the ankle's height above the sole, as in the standard model).
   **Gait-lab markers** (C3D, TRC: :data:`TRUE_SCALE_FORMATS`) are *not* rescaled: their joint centres come from
   markers in the file's stated units, which are exact, so the legs and trunk keep their measured lengths and the
   personal model's head takes the rest of the given height. Their head landmark is a head-marker centroid (or
   inferred), not mid-head, so their measured stature — reported beside the given height as a check, and the
   height where none is given — is (legs + SpineBase→SpineShoulder) / (1 − ankle fraction − de Leva's C7→vertex
   fraction, :data:`HEAD_FRACTION`).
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
#: de Leva's (1996) head + neck, vertex → C7 (cervicale): 242.9 mm of the male reference's 1741 mm stature
HEAD_FRACTION = 242.9 / 1741.0
#: capture formats whose landmarks are joint centres from markers in exact units: calibrated without rescaling
TRUE_SCALE_FORMATS = ("c3d", "trc")
#: largest relative difference between the stature measured from exact-scale markers and the given height (the
#: estimate reads −8 … −1 % on the shared gait-lab trials): beyond it the height or the file is wrong
STATURE_TOLERANCE = 0.15
AXIS_NAMES = ("x", "y", "z")


@dataclass
class Calibration:
    """Source → character transform: ``p_char = scale · R · (p_src − origin)``."""

    rotation: np.ndarray  # (3, 3), rows = left, up, forward in source coordinates
    origin: np.ndarray  # (3,) source coordinates [m]
    scale: float  # 1 for exact-scale captures (gait-lab markers), else height / measured_height
    up_axis: str  # detected source up axis, e.g. '+z'
    forward_axis: str  # source axis closest to the walking direction, e.g. '+y'
    tilt_deg: float  # angle between the feet→head direction and the corrected up
    heading_deg: float  # walking direction about the up axis, from the source's forward axis
    measured_height: float  # [m] before scaling
    height: float  # [m] the real height given
    treadmill_speed: float = 0.0  # [m/s, source units] belt speed added along forward (0: overground)
    standing: bool = False  # a static trial: forward from the feet's direction

    def to_dict(self) -> dict:
        return {"rotation": self.rotation.tolist(), "origin": self.origin.tolist(), "scale": self.scale,
                "up_axis": self.up_axis, "forward_axis": self.forward_axis, "tilt_deg": self.tilt_deg,
                "heading_deg": self.heading_deg, "measured_height_m": self.measured_height, "height_m": self.height,
                "stature_error": self.measured_height * self.scale / self.height - 1,
                "treadmill_speed_m_s": self.treadmill_speed * self.scale, "standing": self.standing}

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


def _walking_direction(base: np.ndarray, along: np.ndarray | None = None) -> tuple:
    """(unit direction, travel [capture units]) of the least-squares line through SpineBase samples (N, 3),
    oriented along the motion (or along ``along``)."""
    _, _, vt = np.linalg.svd(base - base.mean(0), full_matrices=False)
    fwd = vt[0]
    if np.dot(base[-1] - base[0] if along is None else along, fwd) < 0:
        fwd = -fwd
    return fwd, float(np.dot(base[-1] - base[0], fwd))


def _feet_to_head(capture: Capture) -> np.ndarray:
    """Unit direction from the feet to the head (medians over frames): the up direction before the tilt is removed."""
    head = np.nanmedian(capture.joint("Head"), axis=0)
    up0 = head - np.nanmedian(0.5 * (capture.joint("FootLeft") + capture.joint("FootRight")), axis=0)
    if not np.all(np.isfinite(up0)) or np.linalg.norm(up0) < 0.5:
        raise CaptureError(f"{capture.source}: cannot find the up direction (head–feet distance "
                           f"{np.linalg.norm(up0):.2f} m)")
    return up0 / np.linalg.norm(up0)


def vertical(capture: Capture) -> np.ndarray:
    """The capture's up direction (unit, its own frame) as :func:`calibrate` finds it: feet → head, made
    orthogonal to the SpineBase trajectory line where the subject travels ≥ 0.3 m (else feet → head as it is).
    Raises :class:`CaptureError` where it cannot be found."""
    up0 = _feet_to_head(capture)
    base = capture.joint("SpineBase")
    base = base[np.all(np.isfinite(base), axis=1)]
    if len(base) < 3:
        return up0
    fwd, travel = _walking_direction(base)
    if travel < 0.3:
        return up0
    up = up0 - np.dot(up0, fwd) * fwd
    return up / np.linalg.norm(up)


def _toes_forward(capture: Capture, up: np.ndarray) -> np.ndarray:
    """The horizontal direction the toes point (median Foot − Ankle of both feet), for a standing trial."""
    toes = np.concatenate([capture.joint(f"Foot{s}") - capture.joint(f"Ankle{s}") for s in ("Left", "Right")])
    toes = toes[np.all(np.isfinite(toes), axis=1)]
    fwd = np.median(toes, axis=0) if len(toes) else np.full(3, np.nan)
    fwd = fwd - np.dot(fwd, up) * up
    if not np.all(np.isfinite(fwd)) or np.linalg.norm(fwd) < 1e-3:
        raise CaptureError(f"{capture.source}: a standing trial whose feet give no forward direction")
    return fwd / np.linalg.norm(fwd)


#: [m/s] the slowest belt a treadmill walk is recognized by (slower: a static trial)
MIN_BELT_SPEED = 0.3


def treadmill_belt(capture: Capture, up: np.ndarray) -> tuple:
    """(speed [m/s, capture units], direction (3,)) of a treadmill belt under a walk whose pelvis stays in place.
    The direction is the principal horizontal direction of the ankles' motion relative to SpineBase, oriented the
    way the toes point (Foot − Ankle). The speed is the one that makes the stance foot stand still: over a grid of
    0–3 m/s (5 mm/s), the speed v minimizing the median over frames of the slowest horizontal speed, with v added
    along the direction, of the four foot landmarks (Ankle, Foot; low-passed at 6 Hz) — a stance foot's heel
    (heel rocker) or toe (toe rocker) is still on the ground, and the belt carries it backward. Measured on the
    embedded Kinect samples made into treadmill walks: −6 % and −3 % of the true speed (Kinect noise; 0.01–0.03
    m/s on the overground originals). A treadmill walk is the overground walk seen from a frame moving at the
    belt speed (the belt's drag on a stance foot is a ground reaction like any other), so the calibration adds
    that motion back."""
    from .motion import lowpass

    t = capture.time
    up = np.asarray(up, float) / np.linalg.norm(up)
    base = capture.joint("SpineBase")

    def horizontal(v):
        return v - (v @ up)[..., None] * up

    rel = np.concatenate([horizontal(capture.joint(f"Ankle{s}") - base) for s in ("Left", "Right")])
    rel = rel[np.all(np.isfinite(rel), axis=1)]
    if len(rel) < 10:
        return 0.0, np.zeros(3)
    _, _, vt = np.linalg.svd(rel - rel.mean(0), full_matrices=False)
    d = horizontal(vt[0])
    d /= np.linalg.norm(d)
    toes = np.concatenate([horizontal(capture.joint(f"Foot{s}") - capture.joint(f"Ankle{s}")) @ d
                           for s in ("Left", "Right")])
    if np.nanmedian(toes) < 0:
        d = -d
    try:
        fs = sample_rate(capture)
    except CaptureError:
        fs = None
    vel = []
    for j in ("AnkleLeft", "FootLeft", "AnkleRight", "FootRight"):
        p = capture.joint(j)
        if fs is not None and len(t) >= 16 and np.all(np.isfinite(p)):
            p = np.stack([lowpass(p[:, k], fs, 6.0) for k in range(3)], 1)
        vel.append(horizontal(np.gradient(p, t, axis=0)))
    vel = np.stack(vel, 1)  # (F, 4, 3)
    vel = vel[np.all(np.isfinite(vel), axis=(1, 2))]
    if len(vel) < 10:
        return 0.0, d
    grid = np.arange(0.0, 3.0, 0.005)
    cost = [np.median(np.min(np.linalg.norm(vel + g * d, axis=-1), axis=1)) for g in grid]
    return float(grid[int(np.argmin(cost))]), d


def measured_stature(capture: Capture) -> float:
    """Stature [capture units] from posture-independent segment lengths (see the module docstring, step 3), each
    a noise-corrected median distance (:func:`warpgait.capture.noise.segment_length`)."""
    noise = measured_noise(capture)

    def seg(a, b):
        length, d = segment_length(capture, a, b, noise)
        if len(d) == 0:
            raise CaptureError(f"{capture.source}: {a}→{b} is never seen; cannot measure the stature")
        return length

    legs = np.mean([seg(f"Knee{s}", f"Ankle{s}") + seg(f"Hip{s}", f"Knee{s}") for s in ("Left", "Right")])
    if true_scale(capture):  # a head-marker centroid is not mid-head: the head from de Leva's proportion
        return (legs + seg("SpineBase", "SpineShoulder")) / (1 - ANKLE_HEIGHT_FRACTION - HEAD_FRACTION)
    return (legs + seg("SpineBase", "SpineShoulder") + 2 * seg("SpineShoulder", "Head")) / (1 - ANKLE_HEIGHT_FRACTION)


def true_scale(capture: Capture) -> bool:
    """Whether the capture's lengths are exact (gait-lab markers in stated units) and keep their scale."""
    return capture.report.get("format") in TRUE_SCALE_FORMATS


def calibrate(capture: Capture, height: float, foot_joint_height: float = 0.03, allow_standing: bool = False) -> tuple:
    """(calibrated Capture in the ``character`` frame, :class:`Calibration`). ``allow_standing``: a trial that
    neither travels nor walks on a treadmill (a static calibration trial) is calibrated with forward = the
    direction the toes point (median Foot − Ankle), instead of refused."""
    if not (0.5 < height < 2.6):
        raise CaptureError(f"{capture.source}: height {height} m is outside 0.5–2.6 m")
    P = capture.positions
    feet = 0.5 * (capture.joint("FootLeft") + capture.joint("FootRight"))
    up0 = _feet_to_head(capture)
    base = capture.joint("SpineBase")
    ok = np.all(np.isfinite(base), axis=1)
    if ok.sum() < 3:
        raise CaptureError(f"{capture.source}: too few SpineBase samples to find the walking direction")
    fwd, travel = _walking_direction(base[ok])
    belt = 0.0
    standing = False
    if travel < 0.3:
        belt, belt_dir = treadmill_belt(capture, up0)
        if belt >= MIN_BELT_SPEED:  # the equivalent overground walk: every point carried forward at the belt speed
            P = P + belt * (capture.time - capture.time[0])[:, None, None] * belt_dir
            capture = Capture(capture.time, P, capture.tracking, capture.frame, capture.joint_names, capture.source,
                              dict(capture.report), capture.source_time)
            fwd, _ = _walking_direction(capture.joint("SpineBase")[ok], along=belt_dir)
        elif allow_standing:  # a standing (static) trial: forward is where the toes point
            standing = True
            fwd = _toes_forward(capture, up0)
        else:
            raise CaptureError(f"{capture.source}: the subject moves only {travel:.2f} m and its feet show no "
                               f"treadmill belt (stance feet move {belt:.2f} m/s); a walk is needed to find the "
                               "walking direction")
    up = up0 - np.dot(up0, fwd) * fwd
    up /= np.linalg.norm(up)
    left = np.cross(up, fwd)
    R = np.stack([left, up, fwd])
    tilt = float(np.degrees(np.arccos(np.clip(np.dot(up0, up), -1, 1))))
    # floor and scale
    foot_h = np.minimum(_steady(capture, capture.joint("FootLeft") @ up), _steady(capture, capture.joint("FootRight") @ up))
    measured = measured_stature(capture)
    if true_scale(capture) and abs(measured / height - 1) > STATURE_TOLERANCE:
        raise CaptureError(f"{capture.source}: its markers give a stature of {measured:.2f} m, "
                           f"{100 * (measured / height - 1):+.0f} % of the height {height:.2f} m (more than "
                           f"±{100 * STATURE_TOLERANCE:.0f} % apart: a wrong height, or another person's file)")
    scale = 1.0 if true_scale(capture) else height / measured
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
                      height=float(height), treadmill_speed=float(belt), standing=standing)
    out = Capture(capture.time.copy(), cal.apply(P), capture.tracking.copy(), "character", capture.joint_names,
                  capture.source, dict(capture.report, calibration=cal.to_dict()), capture.source_time)
    # sanity: the left hip must end up on the character's left (+X); otherwise the recording is mirrored
    lx = np.nanmedian(out.joint("HipLeft")[:, 0] - out.joint("HipRight")[:, 0])
    if not lx > 0:
        raise CaptureError(f"{capture.source}: HipLeft lies right of HipRight after calibration "
                           "(a mirrored recording or swapped left/right joints)")
    return out, cal
