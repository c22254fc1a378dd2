"""Personal model from a calibrated capture: measured segment lengths (median over frames corrected for the
landmarks' noise, left/right symmetrized) + de Leva mass fractions × the person's mass, COM fractions and radii
of gyration × the measured lengths, the standard model's joints, collision shapes and contact points (``warpgait.standard``).

Kinect landmark ↔ model joint (also the placement :mod:`warpgait.capture.synthetic` uses):
Hip → hip joint centre, Knee → knee, Ankle → ankle, Shoulder → shoulder, Elbow → elbow, Wrist → wrist,
Hand → the hand's end point (wrist + de Leva hand length), SpineBase → mid-hip, SpineShoulder → suprasternale.
"""

from __future__ import annotations

import numpy as np

from ..model import Model
from ..standard import standard_human
from .noise import measured_noise, segment_length
from .recording import Capture, CaptureError

#: segment → (proximal, distal) Kinect joints, one pair per side ('{s}' = Left/Right)
SEGMENTS = {
    "thigh": ("Hip{s}", "Knee{s}"),
    "shank": ("Knee{s}", "Ankle{s}"),
    "upper_arm": ("Shoulder{s}", "Elbow{s}"),
    "forearm": ("Elbow{s}", "Wrist{s}"),
    "hand": ("Wrist{s}", "Hand{s}"),
}
SPANS = {
    "pelvis_trunk": ("SpineBase", "SpineShoulder"),
    "hip_width": ("HipLeft", "HipRight"),
    "shoulder_width": ("ShoulderLeft", "ShoulderRight"),
}


def measure_segments(capture: Capture) -> dict:
    """Per segment: median length over frames [m] (sides averaged), per-side medians and the frame-to-frame SD.
    The medians are corrected for the landmarks' noise, which makes a distance read long
    (:func:`warpgait.capture.noise.segment_length`)."""
    if capture.frame != "character":
        raise CaptureError(f"{capture.source}: measure segments on a calibrated capture (frame 'character')")
    noise = measured_noise(capture)
    out = {}

    def length(a, b, seg):
        med, d = segment_length(capture, a, b, noise)
        if len(d) == 0:
            raise CaptureError(f"{capture.source}: {seg} ({a}→{b}) is never seen")
        return med, d

    for seg, (a, b) in SEGMENTS.items():
        sides = {s: length(a.format(s=s), b.format(s=s), seg) for s in ("Left", "Right")}
        med = {s: v[0] for s, v in sides.items()}
        out[seg] = {"length": 0.5 * (med["Left"] + med["Right"]), "left": med["Left"], "right": med["Right"],
                    "sd": float(np.std(np.concatenate([v[1] for v in sides.values()])))}
    for seg, (a, b) in SPANS.items():
        med, d = length(a, b, seg)
        out[seg] = {"length": med, "sd": float(np.std(d))}
    return out


def personal_model(capture: Capture, height: float, mass: float, sex: str = "male", name: str | None = None) -> tuple:
    """(Model, measured segments) for a calibrated capture of a person of ``height`` [m] and ``mass`` [kg]."""
    seg = measure_segments(capture)
    lengths = {k: v["length"] for k, v in seg.items()}
    model = standard_human(height, mass, sex, name=name or "personal", lengths=lengths)
    return model, seg


#: the foot body's site of Kinect's Foot landmark when a capture measured it (:func:`calibrate_foot_landmark`)
FOOT_SITE = "kinect_Foot"


def default_foot_landmark(foot) -> np.ndarray:
    """Where the tables put Kinect's Foot landmark on a foot body (its frame [m]): above the ball contact point,
    3 cm over the sole (``calibrate.foot_joint_height``), on the foot's mid-line."""
    ball = np.asarray(foot.contact_points[2], float).copy()
    ball[0] = 0.0
    ball[1] += 0.03
    return ball


def foot_landmark(foot) -> np.ndarray:
    """Kinect's Foot landmark on a foot body (its frame [m]): the measured site :data:`FOOT_SITE` when the model
    has one, else :func:`default_foot_landmark`."""
    site = foot.sites.get(FOOT_SITE)
    return np.asarray(site, float).copy() if site is not None else default_foot_landmark(foot)


#: flat-foot frames of a stance: this fraction of a side's stance frames whose Ankle and Foot landmarks move least
FLAT_FOOT_SHARE = 0.4
#: the capture's Foot landmark replaces the default when they are apart by more than this many standard errors of
#: the capture's estimate (in either coordinate), each at least :data:`FOOT_LANDMARK_TOLERANCE_M`: a capture that
#: agrees with the tables within its noise keeps them
FOOT_LANDMARK_SIGNIFICANCE = 3.0
#: [m] the least standard error counted: a landmark's placement is not known better than this (a noise-free walk's
#: flat-foot frames are level to ~3 mm, not exactly)
FOOT_LANDMARK_TOLERANCE_M = 0.005


def calibrate_foot_landmark(model: Model, capture: Capture, stance: dict) -> tuple:
    """(model, report): Kinect's Foot landmark located on the feet from the capture's flat-foot frames — a static
    calibration by the foot itself: while a foot stands flat (its stance frames whose Ankle and Foot landmarks
    move least, :data:`FLAT_FOOT_SHARE`), the foot body is level and points along the walk, so the landmark's
    height below the Ankle landmark and its distance ahead of it are the site's height and forward offset in the
    foot's frame. Kinect puts its Foot joint nearer and lower than the tables' ball of the foot (on the dataset of
    ``shared/data/kinect2-pathological``: 8–10 cm ahead and 6–7 cm below the ankle, against the tables' 14 and 3.6
    cm, so every flat foot read ~22° toes-down, and the ankle angles with it). Sides pooled (the model is
    symmetric). The returned model is a copy with the site :data:`FOOT_SITE` on both feet when the estimate is
    :data:`FOOT_LANDMARK_SIGNIFICANCE` standard errors from the default, else ``model`` itself.

    ``stance``: {"left", "right"} (F,) contact flags. ``report``: ``{"used", "offset_m": [up, forward] of the
    capture, "default_m", "standard_error_m", "frames", "pitch_deg": the landmark's angle below the ankle's
    horizontal, "default_pitch_deg"}``, or ``{"used": False, "reason"}``."""
    import copy

    ups, fwds = [], []
    for side, key in (("Left", "left"), ("Right", "right")):
        on = np.asarray(stance[key], bool)
        a, f = capture.joint(f"Ankle{side}"), capture.joint(f"Foot{side}")
        ok = on & np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(f), axis=1)
        if ok.sum() < 5:
            continue
        speed = np.full(len(a), np.inf)
        idx = np.nonzero(ok)[0]
        speed[idx] = (np.linalg.norm(np.gradient(a[idx], axis=0), axis=1)
                      + np.linalg.norm(np.gradient(f[idx], axis=0), axis=1))
        flat = ok & (speed <= np.quantile(speed[idx], FLAT_FOOT_SHARE))
        v = f[flat] - a[flat]
        ups.append(v[:, 1])
        fwds.append(np.hypot(v[:, 0], v[:, 2]))
    if not ups:
        return model, {"used": False, "reason": "no stance frames with both Ankle and Foot landmarks seen"}
    up, fwd = np.concatenate(ups), np.concatenate(fwds)
    est = np.array([np.median(up), np.median(fwd)])
    se = np.array([1.253 * 1.4826 * np.median(np.abs(x - np.median(x))) / np.sqrt(len(x)) for x in (up, fwd)])
    d = default_foot_landmark(model.body("foot_l"))
    ankle_to_default = np.array([d[1], np.hypot(d[0], d[2])])
    limit = FOOT_LANDMARK_SIGNIFICANCE * np.maximum(se, FOOT_LANDMARK_TOLERANCE_M)
    used = bool(np.any(np.abs(est - ankle_to_default) > limit))
    report = {"used": used, "offset_m": est.tolist(), "default_m": ankle_to_default.tolist(),
              "standard_error_m": se.tolist(), "frames": int(len(up)),
              "pitch_deg": float(np.degrees(np.arctan2(-est[0], est[1]))),
              "default_pitch_deg": float(np.degrees(np.arctan2(-ankle_to_default[0], ankle_to_default[1])))}
    if not used:
        return model, report
    out = copy.deepcopy(model)
    for s in ("l", "r"):
        out.body(f"foot_{s}").sites[FOOT_SITE] = np.array([0.0, est[0], est[1]])
    return out, report


def kinect_landmarks(model: Model) -> dict:
    """Kinect joint → (body name, point in that body's frame [m]) on ``model`` (the standard model's layout)."""
    b = model.body
    lm = {}
    for side, s in (("Left", "l"), ("Right", "r")):
        sx = 1.0 if s == "l" else -1.0
        lm[f"Hip{side}"] = (f"thigh_{s}", np.zeros(3))
        lm[f"Knee{side}"] = (f"shank_{s}", np.zeros(3))
        lm[f"Ankle{side}"] = (f"foot_{s}", np.zeros(3))
        lm[f"Foot{side}"] = (f"foot_{s}", foot_landmark(b(f"foot_{s}")))
        lm[f"Shoulder{side}"] = (f"upper_arm_{s}", np.zeros(3))
        lm[f"Elbow{side}"] = (f"forearm_{s}", np.zeros(3))
        lm[f"Wrist{side}"] = (f"hand_{s}", np.zeros(3))
        l_hand = abs(b(f"hand_{s}").shapes[0].p1[0]) / 1.6  # the standard hand capsule spans 1.6 hand lengths
        lm[f"Hand{side}"] = (f"hand_{s}", np.array([sx * l_hand, 0.0, 0.0]))
        lm[f"HandTip{side}"] = (f"hand_{s}", np.array([sx * 1.6 * l_hand, 0.0, 0.0]))
        lm[f"Thumb{side}"] = (f"hand_{s}", np.array([sx * 0.6 * l_hand, 0.0, 0.04]))
    lm["SpineBase"] = ("pelvis", np.zeros(3))
    lm["SpineMid"] = ("trunk", np.zeros(3))
    lm["SpineShoulder"] = ("head", np.zeros(3))
    head = b("head")
    lm["Head"] = ("head", head.com.copy())
    lm["Neck"] = ("head", 0.5 * head.com)
    return lm
