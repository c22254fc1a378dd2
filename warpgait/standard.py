"""The standard human model: 17 bodies built from height, mass and sex with de Leva 1996 parameters.

Joint names (for controllers): root, spine (pelvis→trunk), neck, shoulder, elbow, wrist, hip, knee, ankle
(``_l``/``_r``).

Geometry (T-pose, every body frame aligned with the world; X left, Y up, Z forward):

* Segment lengths are de Leva's reference lengths scaled by ``height / reference height``; the head
  (suprasternale → vertex) takes what remains of the height above the trunk, so the model is exactly
  ``height`` tall from sole to vertex.
* ``pelvis`` (root) ≈ de Leva's lower trunk (mid-hip → omphalion); its frame origin is the mid-hip joint
  centre. ``trunk`` = middle + upper trunk (omphalion → suprasternale), combined by the parallel-axis theorem.
* Every other body's frame origin is its proximal joint centre. Legs hang along −Y, arms point along ±X.
* Not in de Leva (documented guesses): ankle height 0.039·H (Drillis & Contini), hip joint centres
  0.097·H apart, shoulder joint centres 0.21·H apart and 0.0094·H below the suprasternale (de Leva's
  trunk vs trunk3 lengths), foot heel at 22 % of foot length behind the ankle, collision radii.
"""

from __future__ import annotations

import numpy as np

from .anthropometry import REFERENCE, table
from .errors import ModelError
from .model import Body, Joint, Model, Shape

#: body names in the model's (depth-first) order
BODY_NAMES = (
    "pelvis", "trunk", "head",
    "upper_arm_l", "forearm_l", "hand_l", "upper_arm_r", "forearm_r", "hand_r",
    "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r",
)


def _vertical_inertia(mass, seg, length):
    """Principal inertia [kg·m²] (X, Y, Z) of a segment whose long axis is Y."""
    return mass * (np.array([seg.r_transverse_pct, seg.r_longitudinal_pct, seg.r_sagittal_pct]) * 0.01 * length) ** 2


def _lateral_inertia(mass, seg, length):
    """Principal inertia (X, Y, Z) of an arm segment in the T-pose (long axis X, medio-lateral axis now Y)."""
    return mass * (np.array([seg.r_longitudinal_pct, seg.r_transverse_pct, seg.r_sagittal_pct]) * 0.01 * length) ** 2


#: segment lengths a personal model may set (metres): joint-centre distances, and joint-centre spacings
LENGTH_KEYS = ("thigh", "shank", "upper_arm", "forearm", "hand", "pelvis_trunk", "hip_width", "shoulder_width")


def standard_human(height: float = 1.75, mass: float = 70.0, sex: str = "male", name: str | None = None,
                   lengths: dict | None = None) -> Model:
    """Build the standard model.

    Args:
        height: standing height [m] (0.5–2.5).
        mass: body mass [kg] (10–300).
        sex: ``'male'`` or ``'female'`` (selects de Leva's table).
        lengths: measured lengths [m] replacing the scaled de Leva ones (a personal model, see
            ``warpgait.capture.personal``): any of :data:`LENGTH_KEYS` — ``thigh`` hip→knee, ``shank`` knee→ankle,
            ``upper_arm`` shoulder→elbow, ``forearm`` elbow→wrist, ``hand`` wrist→hand centre, ``pelvis_trunk``
            mid-hip → suprasternale (split between pelvis and trunk in de Leva's proportion), ``hip_width`` and
            ``shoulder_width`` (joint-centre spacings). Mass fractions, COM fractions and radii of gyration stay
            de Leva's, applied to these lengths.

    Returns:
        A validated :class:`~warpgait.model.Model`: pelvis (free root), trunk, head, and per side upper_arm,
        forearm, hand, thigh, shank, foot (``_l``/``_r``), 4 ground-contact points per foot.
    """
    if not (0.5 <= height <= 2.5):
        raise ModelError(f"--height: {height} m is outside 0.5–2.5 m")
    if not (10.0 <= mass <= 300.0):
        raise ModelError(f"--mass: {mass} kg is outside 10–300 kg")
    if sex not in REFERENCE:
        raise ModelError(f"--sex: expected 'male' or 'female', got {sex!r}")
    T = table(sex)
    s = height / REFERENCE[sex][0]
    L = {k: seg.length(s) for k, seg in T.items()}
    # de Leva's percentages sum to 100 % (male) and 99.99 % (female): normalize so the model weighs `mass`
    used = ("lower_trunk", "middle_trunk", "upper_trunk", "head2") + ("upper_arm", "forearm", "hand", "thigh",
                                                                     "shank2", "foot") * 2
    total_pct = sum(T[k].mass_pct for k in used)
    m = {k: seg.mass_pct / total_pct * mass for k, seg in T.items()}

    hip_dx = 0.5 * 0.097 * height
    shoulder_dx = 0.5 * 0.21 * height
    if lengths:
        unknown = set(lengths) - set(LENGTH_KEYS)
        if unknown:
            raise ModelError(f"lengths: unknown segment(s) {', '.join(sorted(unknown))} (known: {', '.join(LENGTH_KEYS)})")
        for key, value in lengths.items():
            if not (0.01 < float(value) < 1.5):
                raise ModelError(f"lengths.{key}: {value} m is not a plausible segment length")
        L["thigh"] = lengths.get("thigh", L["thigh"])
        L["shank2"] = lengths.get("shank", L["shank2"])
        L["upper_arm"] = lengths.get("upper_arm", L["upper_arm"])
        L["forearm"] = lengths.get("forearm", L["forearm"])
        L["hand"] = lengths.get("hand", L["hand"])
        if "pelvis_trunk" in lengths:
            total = L["lower_trunk"] + L["middle_trunk"] + L["upper_trunk"]
            for k in ("lower_trunk", "middle_trunk", "upper_trunk"):
                L[k] = L[k] / total * lengths["pelvis_trunk"]
        hip_dx = 0.5 * lengths.get("hip_width", 2 * hip_dx)
        shoulder_dx = 0.5 * lengths.get("shoulder_width", 2 * shoulder_dx)
    ankle_h = 0.039 * height
    hip_y = ankle_h + L["shank2"] + L["thigh"]
    l_pelvis = L["lower_trunk"]
    l_trunk = L["middle_trunk"] + L["upper_trunk"]
    suprasternale_y = hip_y + l_pelvis + l_trunk
    l_head = height - suprasternale_y
    if l_head < 0.1 * height:
        raise ModelError(f"lengths: legs and trunk ({suprasternale_y:.2f} m) leave too little of the "
                         f"{height:.2f} m height for the head")
    shoulder_y = l_trunk - 0.0094 * height  # in the trunk frame (origin at the omphalion)

    bodies = []

    def add(name, parent, joint, mass_kg, com, inertia, shapes=(), contacts=None):
        bodies.append(Body(name=name, parent=parent, joint=joint, mass=float(mass_kg), com=np.asarray(com, float),
                           inertia=np.asarray(inertia, float), shapes=list(shapes),
                           contact_points=np.zeros((0, 3)) if contacts is None else np.asarray(contacts, float)))

    def vec(*v):
        return np.array(v, dtype=float)

    # pelvis: lower trunk, COM at 61.15 % from the omphalion (cranial end)
    seg = T["lower_trunk"]
    add("pelvis", None, Joint("free"), m["lower_trunk"], vec(0, (1 - seg.com_pct / 100) * l_pelvis, 0),
        _vertical_inertia(m["lower_trunk"], seg, l_pelvis),
        [Shape("box", pos=vec(0, 0.5 * l_pelvis, 0), half_extents=vec(hip_dx + 0.04 * s, 0.5 * l_pelvis + 0.02 * s, 0.09 * s))])

    # trunk: middle (xiphoid→omphalion) + upper (suprasternale→xiphoid), combined about their joint COM
    mid, up = T["middle_trunk"], T["upper_trunk"]
    c_mid = vec(0, (1 - mid.com_pct / 100) * L["middle_trunk"], 0)
    c_up = vec(0, L["middle_trunk"] + (1 - up.com_pct / 100) * L["upper_trunk"], 0)
    m_tr = m["middle_trunk"] + m["upper_trunk"]
    c_tr = (m["middle_trunk"] * c_mid + m["upper_trunk"] * c_up) / m_tr
    I_tr = np.zeros(3)
    for mm, seg_, ll, cc in ((m["middle_trunk"], mid, L["middle_trunk"], c_mid), (m["upper_trunk"], up, L["upper_trunk"], c_up)):
        d = cc - c_tr
        I_tr += _vertical_inertia(mm, seg_, ll) + mm * (np.dot(d, d) - d * d)
    add("trunk", "pelvis", Joint("ball", pos_parent=vec(0, l_pelvis, 0), cone=0.8, damping=0.0), m_tr, c_tr, I_tr,
        [Shape("box", pos=vec(0, 0.5 * l_trunk, 0), half_extents=vec(shoulder_dx - 0.02 * s, 0.5 * l_trunk, 0.1 * s))])

    # head + neck (de Leva head2: vertex → C7), COM 50.02 % from the vertex
    seg = T["head2"]
    add("head", "trunk", Joint("ball", pos_parent=vec(0, l_trunk, 0), cone=1.0), m["head2"],
        vec(0, (1 - seg.com_pct / 100) * l_head, 0), _vertical_inertia(m["head2"], seg, L["head2"]),
        [Shape("sphere", pos=vec(0, 0.62 * l_head, 0.01 * s), radius=0.1 * s)])

    for side, sx in (("l", 1.0), ("r", -1.0)):
        # arm: shoulder (ball) → elbow (hinge, flexion positive) → wrist (universal: flexion, deviation)
        ua, fa, hd = T["upper_arm"], T["forearm"], T["hand"]
        elbow_axis = vec(0, -sx, 0)  # a positive angle swings the forearm forward (+Z)
        add(f"upper_arm_{side}", "trunk", Joint("ball", pos_parent=vec(sx * shoulder_dx, shoulder_y, 0), cone=2.8),
            m["upper_arm"], vec(sx * ua.com_pct / 100 * L["upper_arm"], 0, 0), _lateral_inertia(m["upper_arm"], ua, L["upper_arm"]),
            [Shape("capsule", p0=vec(0, 0, 0), p1=vec(sx * L["upper_arm"], 0, 0), radius=0.045 * s)])
        add(f"forearm_{side}", f"upper_arm_{side}",
            Joint("hinge", pos_parent=vec(sx * L["upper_arm"], 0, 0), axes=[elbow_axis], lower=[0.0], upper=[2.6]),
            m["forearm"], vec(sx * fa.com_pct / 100 * L["forearm"], 0, 0), _lateral_inertia(m["forearm"], fa, L["forearm"]),
            [Shape("capsule", p0=vec(0, 0, 0), p1=vec(sx * L["forearm"], 0, 0), radius=0.04 * s)])
        add(f"hand_{side}", f"forearm_{side}",
            Joint("universal", pos_parent=vec(sx * L["forearm"], 0, 0), axes=[elbow_axis, vec(0, 0, 1)],
                  lower=[-1.2, -0.5], upper=[1.2, 0.5]),
            m["hand"], vec(sx * hd.com_pct / 100 * L["hand"], 0, 0), _lateral_inertia(m["hand"], hd, L["hand"]),
            [Shape("capsule", p0=vec(0, 0, 0), p1=vec(sx * 1.6 * L["hand"], 0, 0), radius=0.03 * s)])

        # leg: hip (ball) → knee (hinge about X, flexion positive) → ankle (universal: X, then ±Z)
        th, sh, ft = T["thigh"], T["shank2"], T["foot"]
        add(f"thigh_{side}", "pelvis", Joint("ball", pos_parent=vec(sx * hip_dx, 0, 0), cone=2.0),
            m["thigh"], vec(0, -th.com_pct / 100 * L["thigh"], 0), _vertical_inertia(m["thigh"], th, L["thigh"]),
            [Shape("capsule", p0=vec(0, -0.05 * s, 0), p1=vec(0, -L["thigh"], 0), radius=0.07 * s)])
        add(f"shank_{side}", f"thigh_{side}",
            Joint("hinge", pos_parent=vec(0, -L["thigh"], 0), axes=[vec(1, 0, 0)], lower=[0.0], upper=[2.5]),
            m["shank2"], vec(0, -sh.com_pct / 100 * L["shank2"], 0), _vertical_inertia(m["shank2"], sh, L["shank2"]),
            [Shape("capsule", p0=vec(0, -0.04 * s, 0), p1=vec(0, -L["shank2"] + 0.05 * s, 0), radius=0.05 * s)])
        lf = L["foot"]
        heel_z, toe_z = -0.22 * lf, 0.78 * lf
        # foot: long axis Z, inertia (X, Y, Z) = (medio-lateral, vertical, longitudinal) radii
        I_ft = m["foot"] * (np.array([ft.r_transverse_pct, ft.r_sagittal_pct, ft.r_longitudinal_pct]) * 0.01 * lf) ** 2
        contacts = [[sx * 0.025 * s, -ankle_h, heel_z + 0.02 * s], [-sx * 0.025 * s, -ankle_h, heel_z + 0.02 * s],
                    [sx * 0.04 * s, -ankle_h, 0.55 * lf], [-sx * 0.03 * s, -ankle_h, 0.55 * lf]]
        add(f"foot_{side}", f"shank_{side}",
            Joint("universal", pos_parent=vec(0, -L["shank2"], 0), axes=[vec(1, 0, 0), vec(0, 0, sx)],
                  lower=[-0.9, -0.6], upper=[0.9, 0.6]),
            m["foot"], vec(0, -0.45 * ankle_h, heel_z + ft.com_pct / 100 * lf), I_ft,
            [Shape("box", pos=vec(0, -0.5 * ankle_h, 0.5 * (heel_z + toe_z)), half_extents=vec(0.045 * s, 0.5 * ankle_h, 0.5 * lf))],
            contacts)

    joint_names = {"pelvis": "root", "trunk": "spine", "head": "neck"}
    for side in ("l", "r"):
        joint_names.update({f"upper_arm_{side}": f"shoulder_{side}", f"forearm_{side}": f"elbow_{side}",
                            f"hand_{side}": f"wrist_{side}", f"thigh_{side}": f"hip_{side}",
                            f"shank_{side}": f"knee_{side}", f"foot_{side}": f"ankle_{side}"})
    for b in bodies:
        b.joint.name = joint_names[b.name]
    by_name = {b.name: b for b in bodies}
    model = Model(name=name or f"standard_{sex}_{height:.2f}m_{mass:.1f}kg", bodies=[by_name[n] for n in BODY_NAMES])
    return model.validate()


def standing_qpos(model: Model, clearance: float = 0.0) -> np.ndarray:
    """MuJoCo-layout qpos of the zero pose with the root raised so the lowest contact point is at ``clearance`` [m].

    Arms stay in the T-pose. Uses the model's zero-pose forward kinematics (all joints at zero).
    """
    from .kinematics import zero_pose_positions

    q = model.zero_qpos()
    pos = zero_pose_positions(model)
    lowest = min((pos[i][1] + p[1] for i, b in enumerate(model.bodies) for p in b.contact_points), default=0.0)
    q[1] = clearance - lowest
    return q
