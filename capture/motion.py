"""Joint rotations of a calibrated capture relative to the T-pose, low-pass filtered, as model coordinates.

**Segment orientations** (the founding report's Algorithm 1, "from → to", plus twist): each body's rotation takes
its T-pose direction of a primary landmark pair onto the captured one exactly, and turns about it so that a
secondary direction matches as well as it can (the twist). Primary / secondary directions per body:

=============  ==============================  ===============================================
body           primary                         secondary (twist)
=============  ==============================  ===============================================
pelvis         SpineBase → SpineMid (up)       HipRight → HipLeft (left)
trunk          SpineMid → SpineShoulder        ShoulderRight → ShoulderLeft
head           SpineShoulder → Head            the trunk's left axis
upper_arm      Shoulder → Elbow                elbow axis (upper arm × forearm), else the trunk's
forearm        Elbow → Wrist                   elbow axis
hand           Wrist → Hand                    Wrist → Thumb
thigh          Hip → Knee                      knee axis (thigh × shank), else the pelvis's left
shank          Knee → Ankle                    knee axis
foot           Ankle → Foot                    the shank's left axis
=============  ==============================  ===============================================

Joint rotations are child relative to parent (the standard model's joint frames are world-aligned in the
T-pose); they become MuJoCo-layout coordinates: ball quaternions, hinge angles (the rotation's component about
the hinge axis) and universal angle pairs. :func:`capture_qpos` refines them by whole-skeleton IK weighted by
each landmark's measured noise (:mod:`warpgait.capture.ik`, :mod:`warpgait.capture.noise`), smooths every
rotation coordinate by how much of it is movement rather than noise (:mod:`warpgait.capture.denoise`), and
finally runs the report's zero-phase Butterworth low-pass (default 2 Hz, order 2) on every quaternion
(hemisphere-continuous, renormalized) and on the root position.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, filtfilt

from ..kinematics import forward_kinematics
from ..model import Model, matrix_to_quat, quat_to_matrix
from .recording import Capture, CaptureError


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n < 1e-12, 1.0, n)


def _frame(primary, secondary):
    """(F, 3, 3) orthonormal frames with column 0 along ``primary`` and column 1 along ``secondary`` ⊥ primary."""
    p = _unit(primary)
    s = secondary - np.sum(secondary * p, -1, keepdims=True) * p
    s = _unit(s)
    return np.stack([p, s, np.cross(p, s)], axis=-1)


def _fill_unreliable(axis: np.ndarray, ok: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Replace axis samples where ``ok`` is False by the nearest reliable sample in time (or ``fallback``)."""
    if ok.all():
        return axis
    if not ok.any():
        return fallback
    idx = np.nonzero(ok)[0]
    nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(ok))), 0, len(idx) - 1)]
    prev = idx[np.clip(np.searchsorted(idx, np.arange(len(ok))) - 1, 0, len(idx) - 1)]
    pick = np.where(np.abs(prev - np.arange(len(ok))) < np.abs(nearest - np.arange(len(ok))), prev, nearest)
    return np.where(ok[:, None], axis, axis[pick])


def _universal_child(R_parent: np.ndarray, joint, v_tpose: np.ndarray, v_now: np.ndarray) -> np.ndarray:
    """(F, 3, 3) child rotations R_parent · R(a0, q0) · R(a1, q1) of a universal joint whose angles turn the
    child's T-pose vector ``v_tpose`` onto the captured direction ``v_now`` (Gauss-Newton per frame)."""
    a0, a1 = (np.asarray(a, float) for a in joint.axes)
    v0 = v_tpose / np.linalg.norm(v_tpose)
    target = np.einsum("fji,fj->fi", R_parent, _unit(v_now))  # in the parent (joint) frame
    F = len(target)
    q = np.zeros((F, 2))

    def apply(q):
        return np.einsum("fij,fjk,k->fi", _axis_angle_mats(a0, q[:, 0]), _axis_angle_mats(a1, q[:, 1]), v0)

    for _ in range(12):
        r = apply(q) - target
        J = np.empty((F, 3, 2))
        for k in range(2):
            dq = np.zeros((F, 2))
            dq[:, k] = 1e-6
            J[:, :, k] = (apply(q + dq) - apply(q)) / 1e-6
        JtJ = np.einsum("fik,fil->fkl", J, J) + 1e-9 * np.eye(2)
        q -= np.linalg.solve(JtJ, np.einsum("fik,fi->fk", J, r)[..., None])[..., 0]
    return R_parent @ _axis_angle_mats(a0, q[:, 0]) @ _axis_angle_mats(a1, q[:, 1])


def _tpose_landmarks(model: Model) -> dict:
    """World positions of the Kinect landmarks in the model's T-pose (root at the origin)."""
    from .personal import kinect_landmarks

    pos, rot = forward_kinematics(model, model.zero_qpos())
    names = model.body_names
    return {j: pos[names.index(b)] + rot[names.index(b)] @ p for j, (b, p) in kinect_landmarks(model).items()}


def segment_rotations(capture: Capture, model: Model) -> dict:
    """Body name → (F, 3, 3) world rotation of each body over the capture (character frame)."""
    if capture.frame != "character":
        raise CaptureError(f"{capture.source}: joint rotations need a calibrated capture (frame 'character')")
    J = capture.joint
    T = _tpose_landmarks(model)
    F = capture.num_frames
    out = {}

    def solve(body, a, b, sec_now, sec_t):
        p_now = J(b) - J(a)
        p_t = np.broadcast_to(T[b] - T[a], (F, 3))
        Fm = _frame(p_now, sec_now)
        F0 = _frame(p_t, np.broadcast_to(sec_t, (F, 3)))
        out[body] = Fm @ np.swapaxes(F0, -1, -2)

    X = np.array([1.0, 0.0, 0.0])
    solve("pelvis", "SpineBase", "SpineMid", J("HipLeft") - J("HipRight"), T["HipLeft"] - T["HipRight"])
    solve("trunk", "SpineMid", "SpineShoulder", J("ShoulderLeft") - J("ShoulderRight"),
          T["ShoulderLeft"] - T["ShoulderRight"])
    solve("head", "SpineShoulder", "Head", out["trunk"] @ X, X)
    bodies = {b.name: b for b in model.bodies}
    for side, s in (("Left", "l"), ("Right", "r")):
        sx = 1.0 if s == "l" else -1.0
        # arm: the elbow axis (upper arm × forearm) is the model's elbow axis (flexion positive) on either side;
        # straight elbows leave it undefined: take the nearest frame where it is defined
        ua, fa = J(f"Elbow{side}") - J(f"Shoulder{side}"), J(f"Wrist{side}") - J(f"Elbow{side}")
        elbow = np.cross(ua, fa)
        bent = np.linalg.norm(elbow, axis=-1) > 0.1 * np.linalg.norm(ua, axis=-1) * np.linalg.norm(fa, axis=-1)
        elbow = _fill_unreliable(elbow, bent, out["trunk"] @ np.array([0.0, -sx, 0.0]))
        elbow_t = np.array([0.0, -sx, 0.0])
        solve(f"upper_arm_{s}", f"Shoulder{side}", f"Elbow{side}", elbow, elbow_t)
        solve(f"forearm_{s}", f"Elbow{side}", f"Wrist{side}", elbow, elbow_t)
        # the wrist cannot twist (universal joint): the hand is the forearm turned by its two angles
        out[f"hand_{s}"] = _universal_child(out[f"forearm_{s}"], bodies[f"hand_{s}"].joint,
                                            T[f"Hand{side}"] - T[f"Wrist{side}"], J(f"Hand{side}") - J(f"Wrist{side}"))
        # leg: neither the knee (hinge) nor the ankle (universal) can twist about the shank, so the foot's
        # direction fixes the shank's twist, and the thigh shares the shank's knee axis (X)
        solve(f"shank_{s}", f"Knee{side}", f"Ankle{side}", J(f"Foot{side}") - J(f"Ankle{side}"),
              T[f"Foot{side}"] - T[f"Ankle{side}"])
        solve(f"thigh_{s}", f"Hip{side}", f"Knee{side}", out[f"shank_{s}"] @ X, X)
        out[f"foot_{s}"] = _universal_child(out[f"shank_{s}"], bodies[f"foot_{s}"].joint,
                                            T[f"Foot{side}"] - T[f"Ankle{side}"], J(f"Foot{side}") - J(f"Ankle{side}"))
    return out


def _angle_about(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Rotation angle about ``axis`` of rotations R (F, 3, 3) (swing-twist: the twist part's angle)."""
    q = np.array([matrix_to_quat(r) for r in R])
    proj = q[:, 1:] @ axis
    return 2.0 * np.arctan2(proj, q[:, 0])


def _axis_angle_mats(axis, angles):
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def lowpass(x: np.ndarray, fs: float, cutoff: float = 2.0, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (filtfilt); short signals are padded as far as possible."""
    if cutoff <= 0 or cutoff >= 0.5 * fs:
        raise CaptureError(f"low-pass cut-off {cutoff} Hz must be in (0, {0.5 * fs}) Hz at {fs} Hz")
    b, a = butter(order, cutoff / (0.5 * fs))
    pad = min(3 * max(len(a), len(b)), len(x) - 1)
    return filtfilt(b, a, x, axis=0, padlen=pad)


def lowpass_quaternions(q: np.ndarray, fs: float, cutoff: float = 2.0) -> np.ndarray:
    """Butterworth low-pass of quaternions (F, 4): hemisphere continuity, filter, renormalize."""
    q = np.array(q, float)
    for f in range(1, len(q)):
        if np.dot(q[f], q[f - 1]) < 0:
            q[f] = -q[f]
    q = lowpass(q, fs, cutoff)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


#: body → its joint coordinates the Kinect landmarks barely see, with the prior SD [rad] that holds them at
#: zero: the ankle's inversion (second axis) moves the Foot landmark, 5 cm below the ankle, sideways by 5 cm per
#: radian, which noise of a few cm (and a leg's twist) hides; walking inverts a foot by a few degrees.
HELD_COORDINATES = {"foot_l": {1: 0.2}, "foot_r": {1: 0.2}}
#: prior SD [rad, m] of every other coordinate about the segment-wise estimate (weak: a landmark's noise over 1 m)
PRIOR_SD = 0.5
#: fewest and most a landmark's noise SD is taken to be [m] (noise-free input, or a landmark that barely moves)
NOISE_RANGE_M = (0.001, 0.1)


def ik_prior(model: Model) -> np.ndarray:
    """(nv,) prior SD of every tangent coordinate for :func:`warpgait.capture.ik.fit_frames`."""
    sd = np.full(model.nv, PRIOR_SD)
    vs = model.v_starts()
    for name, held in HELD_COORDINATES.items():
        if name in model.body_names:
            for k, v in held.items():
                sd[vs[model.index(name)] + k] = v
    return sd


def capture_noise(capture: Capture) -> np.ndarray:
    """(25,) landmark noise SD [m] used to weigh the IK (:func:`warpgait.capture.noise.landmark_noise`, clipped
    to :data:`NOISE_RANGE_M`; landmarks it cannot measure take the median)."""
    from .noise import measured_noise

    sigma = measured_noise(capture)
    med = np.nanmedian(sigma) if np.isfinite(sigma).any() else 0.01
    return np.clip(np.where(np.isfinite(sigma), sigma, med), *NOISE_RANGE_M)


def capture_qpos(capture: Capture, model: Model, cutoff: float | None = 2.0, ik: bool = True,
                 denoise: bool = True) -> np.ndarray:
    """MuJoCo-layout qpos (F, nq) of ``model`` following a calibrated capture: segment-wise rotations, refined by
    whole-skeleton inverse kinematics weighted by the landmarks' measured noise (``ik``,
    :mod:`warpgait.capture.ik`), each rotation coordinate smoothed by the noise-adaptive Wiener filter
    (``denoise``, :mod:`warpgait.capture.denoise`), then low-pass filtered at ``cutoff`` Hz (``None``: not)."""
    from .noise import noise_shape, sample_rate

    model = model.in_dfs_order()
    q = _segmentwise_qpos(capture, model)
    if ik:
        from .ik import fit_frames

        q = fit_frames(model, capture.positions, capture.tracking, q, sigma=capture_noise(capture),
                       prior_sd=ik_prior(model))
    fs = sample_rate(capture) if (denoise or cutoff) else None
    if denoise:
        from .denoise import denoise_qpos

        q = denoise_qpos(model, q, fs, noise_shape(capture))
    if not cutoff:
        return q
    out = q.copy()
    qs = model.q_starts()
    for i, b in enumerate(model.bodies):
        j = b.joint
        if j.type == "free":
            out[:, qs[i]:qs[i] + 3] = lowpass(q[:, qs[i]:qs[i] + 3], fs, cutoff)
            out[:, qs[i] + 3:qs[i] + 7] = lowpass_quaternions(q[:, qs[i] + 3:qs[i] + 7], fs, cutoff)
        elif j.type == "ball":
            out[:, qs[i]:qs[i] + 4] = lowpass_quaternions(q[:, qs[i]:qs[i] + 4], fs, cutoff)
        else:
            out[:, qs[i]:qs[i] + j.nv] = lowpass(np.unwrap(q[:, qs[i]:qs[i] + j.nv], axis=0), fs, cutoff)
    return out


def _segmentwise_qpos(capture: Capture, model: Model) -> np.ndarray:
    """Unfiltered qpos from the segment rotations; :data:`HELD_COORDINATES` at zero."""
    R = segment_rotations(capture, model)
    names = model.body_names
    parents = model.parent_indices
    F = capture.num_frames
    qpos = np.zeros((F, model.nq))
    qs = model.q_starts()
    for i, b in enumerate(model.bodies):
        j = b.joint
        if j.type == "free":
            qpos[:, qs[i]:qs[i] + 3] = capture.joint("SpineBase")  # the pelvis origin (mid-hip)
            qpos[:, qs[i] + 3:qs[i] + 7] = np.array([matrix_to_quat(r) for r in R[b.name]])
            continue
        Rp = R[names[parents[i]]] @ quat_to_matrix(j.quat_parent)
        rel = np.swapaxes(Rp, -1, -2) @ R[b.name]
        if j.type == "ball":
            qpos[:, qs[i]:qs[i] + 4] = np.array([matrix_to_quat(r) for r in rel])
        elif j.type == "hinge":
            qpos[:, qs[i]] = np.unwrap(_angle_about(rel, j.axes[0]))
        else:
            a0, a1 = j.axes
            # first angle: turn a1 about a0 onto the rotated a1; second: what remains about a1
            ra1 = rel @ a1
            perp = ra1 - np.outer(ra1 @ a0, a0)
            ref = a1 - np.dot(a1, a0) * a0
            q0 = np.arctan2(np.cross(ref, perp) @ a0, perp @ ref)
            rest = np.swapaxes(_axis_angle_mats(a0, q0), -1, -2) @ rel
            qpos[:, qs[i]] = np.unwrap(q0)
            qpos[:, qs[i] + 1] = np.unwrap(_angle_about(rest, a1))
        for k in HELD_COORDINATES.get(b.name, {}):
            qpos[:, qs[i] + k] = 0.0
    return qpos
