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


def kinect_landmarks(model: Model) -> dict:
    """Kinect joint → (body name, point in that body's frame [m]) on ``model`` (the standard model's layout)."""
    b = model.body
    lm = {}
    for side, s in (("Left", "l"), ("Right", "r")):
        sx = 1.0 if s == "l" else -1.0
        lm[f"Hip{side}"] = (f"thigh_{s}", np.zeros(3))
        lm[f"Knee{side}"] = (f"shank_{s}", np.zeros(3))
        lm[f"Ankle{side}"] = (f"foot_{s}", np.zeros(3))
        foot = b(f"foot_{s}")
        ball = foot.contact_points[2].copy()
        ball[0] = 0.0
        ball[1] += 0.03  # the foot joint sits ~3 cm above the sole (calibrate.foot_joint_height)
        lm[f"Foot{side}"] = (f"foot_{s}", ball)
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
