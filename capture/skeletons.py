"""Animated skeletons (BVH, CMU ASF/AMC) → warpgait's landmarks (the Kinect v2 25 joints), by joint names.

Input: the world positions of a skeleton's joints ``{name: (F, 3)}`` in metres — a joint's position is the
*start* of the segment it names (BVH: the joint's origin; ASF: the parent bone's end), so ``LeftUpLeg`` /
``lfemur`` is the hip centre — and the segments' free ends ``{name: (F, 3)}`` (BVH ``End Site``, ASF bone
ends). Names are matched after :func:`normalize`: lower case, any ``prefix:`` dropped (Mixamo's
``mixamorig:``), ``_ - . space`` removed; the first alias found wins (table in docs/capture.md):

=================  ==============================================================  ===========================
landmark           joint (start of)                                                 CMU ASF bone
=================  ==============================================================  ===========================
HipLeft            LeftUpLeg, LeftThigh, LeftUpperLeg, LeftHip, LThigh, LHip        lfemur
KneeLeft           LeftLeg, LeftKnee, LeftShin, LeftLowerLeg, LeftCalf, LKnee       ltibia
AnkleLeft          LeftFoot, LeftAnkle, LAnkle, LFoot                               lfoot
FootLeft           LeftToeBase, LeftToe, LeftToes, LToe                             ltoes
SpineShoulder      Neck, LowerNeck, Neck0 (base of the neck)                        lowerneck
ShoulderLeft       LeftArm, LeftUpperArm, LUpperArm; else LeftShoulder              lhumerus
ElbowLeft          LeftForeArm, LeftElbow, LeftLowerArm, LForeArm, LElbow           lradius
WristLeft          LeftWrist, LeftHand, LWrist                                      lwrist
HandLeft           LeftFingerBase, LeftHandMiddle1, LeftHandIndex1                  lfingers (= lhand's end)
Head (base, top)   Head; its End Site / HeadTop_End / HeadEnd                        head (start, end)
=================  ==============================================================  ===========================

(and Right… / r… alike). ``LeftShoulder`` is the clavicle joint in CMU, Mixamo and Truebones skeletons, so it is
the shoulder only where no upper-arm joint exists. ``LHipJoint`` / ``lhipjoint`` (CMU: root → hip) is not the hip.

Rules (tracking state 2 = from joints, 1 = inferred, 0 / NaN = the skeleton cannot give it):

* **SpineBase** — mid hip joints (warpgait's pelvis origin is mid-hip, as for the marker sets);
  **SpineMid** — midway SpineBase–SpineShoulder; **Neck** — midway SpineShoulder–head base;
* **Head** — the middle of the head segment (head joint → its end); without an end, inferred: the head base
  + half the neck (SpineShoulder → head base) further up; without a head joint, inferred 0.45 trunk lengths
  above SpineShoulder (as :mod:`warpgait.capture.markers`), Neck then midway;
* **Foot** — the toe joint; without one, the ankle joint's End Site (state 2); else missing;
* **Hand** — the finger-base joint; else the wrist joint's End Site; else inferred 0.08 m along the forearm;
  **HandTip**, **Thumb** inferred from wrist and hand as for the marker sets (a hand held along the
  left-right axis, as in a T-pose: the thumb 4 cm toward the feet).

The pelvis and both legs (hip, knee, ankle, foot) are required: missing ones → one :class:`CaptureError`
naming them and the joints that were looked for.

**Units**: :func:`detect_unit` reads the skeleton's stature from its legs (thigh + shank = 0.491 of the
stature, Winter 2009) and picks the length unit (m, CMU ASF unit = 1/0.45 in, inch, cm, mm) that makes it
closest to 1.7 m; the calibration later scales the capture to the subject's real height, so this only needs
the right order of magnitude. **Up**: the axis closest to the feet → head direction, named in ``frame``
(``y_up_floor`` for BVH/ASF, which are Y up) as for the gait-lab files.
"""

from __future__ import annotations

import math
import re

import numpy as np

from .kinect import INFERRED, JOINTS, TRACKED
from .markers import HAND_LENGTH, _medial, _unit, landmark_table
from .recording import Capture, CaptureError

#: candidate length units [m per file unit]; detect_unit picks the one making the stature closest to 1.7 m
UNITS = {"m": 1.0, "cmu": 0.0254 / 0.45, "inch": 0.0254, "cm": 0.01, "mm": 0.001}
#: thigh + shank length as a fraction of stature (Winter 2009: 0.245 + 0.246)
LEG_FRACTION = 0.491
TYPICAL_STATURE = 1.7  # m

_SIDE = {"L": ("left", "l"), "R": ("right", "r")}
#: role → aliases; '{s}' is the side word (left/right or l/r), tried with both
ROLES = {
    "hip": ("{s}upleg", "{s}thigh", "{s}upperleg", "{s}hip", "{s}femur"),
    "knee": ("{s}leg", "{s}knee", "{s}shin", "{s}lowerleg", "{s}calf", "{s}tibia"),
    "ankle": ("{s}foot", "{s}ankle"),
    "toe": ("{s}toebase", "{s}toe", "{s}toes"),
    "shoulder": ("{s}arm", "{s}upperarm", "{s}humerus", "{s}shoulder"),
    "elbow": ("{s}forearm", "{s}elbow", "{s}lowerarm", "{s}radius"),
    "wrist": ("{s}wrist", "{s}hand"),
    "hand": ("{s}fingers", "{s}fingerbase", "{s}handmiddle1", "{s}handindex1"),
}
CENTRAL_ROLES = {
    "neck_base": ("lowerneck", "neck", "neck0"),
    "head": ("head",),
    "head_top": ("headtopend", "headend", "headtop", "headsite"),
}
LEG_ROLES = ("hip", "knee", "ankle")


def normalize(name: str) -> str:
    """A joint name for matching: lower case, ``prefix:`` dropped, ``_ - . space`` removed."""
    return re.sub(r"[_\-. ]", "", name.split(":")[-1]).lower()


def _aliases(role: str, S: str | None) -> list:
    if S is None:
        return list(CENTRAL_ROLES[role])
    return [a.format(s=w) for w in _SIDE[S] for a in ROLES[role]]


class _Joints:
    def __init__(self, joints: dict, ends: dict):
        self.joints = {normalize(k): (k, v) for k, v in joints.items()}
        self.ends = {normalize(k): (k, v) for k, v in ends.items()}
        self.used = {}

    def find(self, role, S=None, landmark=None):
        for a in _aliases(role, S):
            if a in self.joints:
                name, v = self.joints[a]
                if landmark:
                    self.used[landmark] = name
                return v, name
        return None, None

    def end(self, name):
        hit = self.ends.get(normalize(name)) if name else None
        return None if hit is None else hit[1]


def leg_lengths(joints: dict) -> list:
    """Median thigh + shank lengths (file units) of the sides whose hip, knee and ankle joints are found."""
    js = _Joints(joints, {})
    out = []
    for S in ("L", "R"):
        h, k, a = (js.find(r, S)[0] for r in LEG_ROLES)
        if h is not None and k is not None and a is not None:
            out.append(float(np.nanmedian(np.linalg.norm(k - h, axis=-1) + np.linalg.norm(a - k, axis=-1))))
    return out


def detect_unit(joints: dict) -> tuple:
    """(unit name, metres per file unit, stature in file units) from the legs (module docstring); (None, None,
    None) when no leg is found."""
    legs = [x for x in leg_lengths(joints) if x > 0 and math.isfinite(x)]
    if not legs:
        return None, None, None
    stature = float(np.mean(legs)) / LEG_FRACTION
    name = min(UNITS, key=lambda u: abs(math.log(stature * UNITS[u] / TYPICAL_STATURE)))
    return name, UNITS[name], stature


def landmarks_from_joints(joints: dict, ends: dict, source: str = "") -> tuple:
    """(positions (F, 25, 3), tracking (F, 25) int8, report) from joint positions ``{name: (F, 3)}`` and segment
    ends ``{name: (F, 3)}`` [m] (module docstring). Raises :class:`CaptureError` when the pelvis or a leg is
    missing."""
    js = _Joints(joints, ends)
    F = next(iter(joints.values())).shape[0]
    methods = {}
    P, st, put = landmark_table(F, methods)
    idx = {n: i for i, n in enumerate(JOINTS)}

    side_name = {"L": "Left", "R": "Right"}
    missing = []
    hips = {}
    for S in ("L", "R"):
        s = side_name[S]
        for role, lm in (("hip", f"Hip{s}"), ("knee", f"Knee{s}"), ("ankle", f"Ankle{s}")):
            v, name = js.find(role, S, lm)
            if v is None:
                missing.append(f"{lm} ({' / '.join(_aliases(role, S)[:3])} …)")
            put(lm, v, method=name)
            if role == "hip":
                hips[S] = v
        toe, name = js.find("toe", S, f"Foot{s}")
        if toe is None:
            _, ankle_name = js.find("ankle", S)
            toe = js.end(ankle_name)
            name = f"{ankle_name} end site" if toe is not None else None
        if toe is None:
            missing.append(f"Foot{s} ({' / '.join(_aliases('toe', S)[:3])} … or an end site below the ankle)")
        put(f"Foot{s}", toe, method=name)
    if missing:
        found = ", ".join(sorted(k for k, _ in js.joints.values())[:12])
        raise CaptureError(f"{source}: joints needed for the pelvis and legs are missing: {'; '.join(missing)} "
                           f"(the skeleton has: {found}{' …' if len(js.joints) > 12 else ''})")
    base = 0.5 * (hips["L"] + hips["R"])
    put("SpineBase", base, method="mid hip joints")
    ml_left = _unit(hips["L"] - hips["R"])
    sps, _ = js.find("neck_base", None, "SpineShoulder")
    head_base, head_name = js.find("head", None)
    put("SpineShoulder", sps, method=js.used.get("SpineShoulder"))
    if sps is not None:
        put("SpineMid", 0.5 * (base + sps), method="midway SpineBase-SpineShoulder")
        top = js.end(head_name)
        if top is None:
            top, _ = js.find("head_top", None)
        if head_base is not None and top is not None:
            put("Head", 0.5 * (head_base + top), method=f"middle of {head_name} segment")
            put("Neck", 0.5 * (sps + head_base), method="midway SpineShoulder-head base")
        elif head_base is not None:
            put("Head", head_base + 0.5 * (head_base - sps), INFERRED, "inferred: half a neck above the head base")
            put("Neck", 0.5 * (sps + head_base), method="midway SpineShoulder-head base")
        else:
            head = sps + 0.45 * (sps - base)
            put("Head", head, INFERRED, "inferred along the trunk")
            put("Neck", 0.5 * (sps + head), INFERRED, "midway SpineShoulder-Head")
    for S in ("L", "R"):
        s = side_name[S]
        sho, n_sho = js.find("shoulder", S, f"Shoulder{s}")
        elbow, _ = js.find("elbow", S, f"Elbow{s}")
        wrist, n_wrist = js.find("wrist", S, f"Wrist{s}")
        put(f"Shoulder{s}", sho, method=n_sho)
        put(f"Elbow{s}", elbow, method=js.used.get(f"Elbow{s}"))
        put(f"Wrist{s}", wrist, method=n_wrist)
        if wrist is None or elbow is None:
            continue
        hand, n_hand = js.find("hand", S, f"Hand{s}")
        state, how = TRACKED, n_hand
        if hand is None and js.end(n_wrist) is not None:
            hand, how = js.end(n_wrist), f"{n_wrist} end site"
        if hand is None:
            hand, state, how = wrist + HAND_LENGTH * _unit(wrist - elbow), INFERRED, \
                "inferred: wrist + 0.08 m along the forearm"
        put(f"Hand{s}", hand, state, how)
        put(f"HandTip{s}", wrist + 1.6 * (hand - wrist), INFERRED, "inferred")
        side_dir = _medial(ml_left, hand - wrist, S)
        flat = ~np.all(np.isfinite(side_dir), axis=1) | (np.linalg.norm(side_dir, axis=1) < 0.5)
        if flat.any() and sps is not None:  # a hand along the left-right axis (T-pose): the thumb points down
            a = _unit(hand - wrist)
            d = base - sps
            side_dir[flat] = _unit(d - np.sum(d * a, -1, keepdims=True) * a)[flat]
        put(f"Thumb{s}", wrist + 0.6 * (hand - wrist) + 0.04 * side_dir, INFERRED, "inferred")
    report = {"joints_used": dict(js.used), "methods": methods,
              "landmarks_missing": [n for n in JOINTS if not (st[:, idx[n]] > 0).any()]}
    return P, st, report


def skeleton_capture(path, time, joints: dict, ends: dict, unit_m: float, fmt: str, extra: dict) -> Capture:
    """A :class:`Capture` of the landmarks of an animated skeleton (joint positions and ends in file units,
    ``unit_m`` metres per unit), its vertical axis detected and named in ``frame``."""
    from .gaitlab import AXES, _up_axis

    joints = {k: v * unit_m for k, v in joints.items()}
    ends = {k: v * unit_m for k, v in ends.items()}
    P, st, rep = landmarks_from_joints(joints, ends, str(path))
    k, sign = _up_axis(P)
    frame = f"{AXES[k]}_up_floor" if sign > 0 else f"{AXES[k]}_down_floor"
    legs = leg_lengths(joints)
    report = {"format": fmt, "rows_read": len(time), "rows_dropped": 0, "dropped": [],
              "up_axis_detected": ("+" if sign > 0 else "-") + AXES[k], "unit_m": unit_m,
              "stature_from_legs_m": float(np.mean(legs)) / LEG_FRACTION if legs else None,
              "landmarks": rep, **extra}
    return Capture(np.asarray(time, float), P, st, frame, JOINTS, str(path), report)
