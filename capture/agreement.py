"""Joint-angle differences: between two series of a model's coordinates, and between the views of several sensors
that watched the same moments of one walk.

:func:`joint_angle_error` / :func:`joint_rms` are the measure of every tracking number (a simulated walk against
the captured angles, :mod:`warpgait.walk_calibration`): ball (and free) joints by the geodesic angle between the
two orientations, hinges and universal joints by the norm of the angle differences.

:func:`view_agreement` applies the same measure to two sensors' estimates of the same angles. Where the two views'
errors are independent and equally large, the RMS of their difference is √2 × the error of one view's angles; an
error both share (the sensor's skeleton model, a landmark's bias, the joint model) cancels in the difference, so
difference / √2 is a **lower bound** on a single view's error — and on the tracking RMS that a walk which moved
exactly like the person could reach against that view.
"""

from __future__ import annotations

import numpy as np

#: the joints every tracking number reports
TRACKED_JOINTS = ("hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r")


def joint_angle_error(joint, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F,) angle [rad] between two series of one joint's coordinates: the geodesic angle between orientations
    for ball (and free: its rotation part) joints, the norm of the angle differences otherwise."""
    if joint.type in ("ball", "free"):
        k = 3 if joint.type == "free" else 0
        qa, qb = a[:, k:k + 4], b[:, k:k + 4]
        dot = np.abs(np.sum(qa * qb, -1)) / (np.linalg.norm(qa, axis=-1) * np.linalg.norm(qb, axis=-1))
        return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    return np.linalg.norm(a - b, axis=-1)


def _joint_columns(model, joints):
    """(name, Joint, its qpos slice) of each of ``joints``."""
    qs = model.q_starts()
    for j in joints:
        i = model.joint_index(j)
        jt = model.bodies[i].joint
        yield j, jt, slice(qs[i], qs[i] + jt.nq)


def joint_rms(model, a: np.ndarray, b: np.ndarray, joints=TRACKED_JOINTS) -> dict:
    """{joint: RMS [rad]} of :func:`joint_angle_error` between two (F, nq) series of the model's coordinates."""
    return {j: float(np.sqrt(np.mean(joint_angle_error(jt, a[:, sl], b[:, sl]) ** 2)))
            for j, jt, sl in _joint_columns(model, joints)}


def still_pose(model, qpos: np.ndarray, joints=TRACKED_JOINTS, iterations: int = 30) -> np.ndarray:
    """(nq,) the single pose closest to a (F, nq) series of the model's coordinates by :func:`joint_rms`, joint by
    joint: a ball joint's geodesic (Karcher) mean orientation, which minimizes the RMS of the geodesic angle (a few
    Gauss–Newton steps from the chordal mean), a hinge's or universal joint's mean angles; the other coordinates
    are the series' first frame. A walk's tracking RMS above :func:`still_pose_rms` is no closer to the capture
    than standing still in this pose."""
    from scipy.spatial.transform import Rotation

    out = np.array(qpos[0], dtype=float, copy=True)
    for _, jt, sl in _joint_columns(model, joints):
        if jt.type == "ball":
            q = qpos[:, sl]
            rots = Rotation.from_quat(q[:, [1, 2, 3, 0]])  # (w, x, y, z) → scipy's (x, y, z, w)
            mean = rots.mean()
            for _ in range(iterations):
                step = (mean.inv() * rots).as_rotvec().mean(axis=0)
                mean = mean * Rotation.from_rotvec(step)
                if np.linalg.norm(step) < 1e-12:
                    break
            x, y, z, w = mean.as_quat()
            out[sl] = (w, x, y, z)
        elif jt.type in ("hinge", "universal"):
            out[sl] = qpos[:, sl].mean(axis=0)
    return out


def still_pose_baseline(model, qpos: np.ndarray, joints=TRACKED_JOINTS) -> tuple:
    """({joint: RMS [rad]}, {joint: {angle: RMS [rad]}}) of a (F, nq) series against its :func:`still_pose`, per
    joint (:func:`joint_rms`) and angle by angle (:func:`joint_axis_rms`): the tracking RMS a character would score
    that did not move at all, in the best single pose — the baseline a walk's tracking must beat to follow the
    capture's motion at all (it is also the RMS size of each joint's motion about its mean, noise included)."""
    still = np.broadcast_to(still_pose(model, qpos, joints), qpos.shape)
    return joint_rms(model, still, qpos, joints), joint_axis_rms(model, still, qpos, joints)


def still_pose_rms(model, qpos: np.ndarray, joints=TRACKED_JOINTS) -> dict:
    """:func:`still_pose_baseline` per joint: {joint: RMS [rad]}."""
    return still_pose_baseline(model, qpos, joints)[0]


def still_pose_axis_rms(model, qpos: np.ndarray, joints=TRACKED_JOINTS) -> dict:
    """:func:`still_pose_baseline` angle by angle ({joint: {angle: RMS [rad]}}): the baseline of a walk's
    ``tracking_rms_rad_by_angle``."""
    return still_pose_baseline(model, qpos, joints)[1]


#: a ball joint's anatomical angles: the Cardan sequence X (flexion/extension: the left–right axis), Z
#: (ab/adduction: the forward axis), Y (axial rotation: the segment's long axis) of its rotation relative to the
#: T-pose, R = Rx(flexion)·Rz(adduction)·Ry(rotation) — the hip's sequence of the ISB recommendation (Wu et al.
#: 2002) in this project's axes (X left, Y up, Z forward)
BALL_AXES = ("flexion", "adduction", "rotation")


def ball_joint_angles(quat: np.ndarray) -> np.ndarray:
    """(F, 3) [rad] flexion, adduction, axial rotation (:data:`BALL_AXES`) of (F, 4) joint quaternions (w, x, y, z)."""
    from ..kinematics import quat_to_matrix_batch

    R = quat_to_matrix_batch(quat)  # R = Rx·Rz·Ry: R[2,1]/R[1,1], −R[0,1], R[0,2]/R[0,0] give the three angles
    return np.stack([np.arctan2(R[..., 2, 1], R[..., 1, 1]), np.arcsin(np.clip(-R[..., 0, 1], -1.0, 1.0)),
                     np.arctan2(R[..., 0, 2], R[..., 0, 0])], -1)


def joint_axis_differences(model, a: np.ndarray, b: np.ndarray, joints=TRACKED_JOINTS) -> dict:
    """{joint: {angle: (F,) a − b [rad]}} of two (F, nq) series of the model's coordinates, angle by angle: a ball
    joint's :data:`BALL_AXES` (Cardan angles of each series, :func:`ball_joint_angles`, the difference wrapped
    into [−π, π)), a hinge's ``"flexion"``, a universal joint's ``"flexion"`` (its first axis) and
    ``"inversion"`` (its second)."""
    out = {}
    for j, jt, sl in _joint_columns(model, joints):
        if jt.type == "ball":
            d = ball_joint_angles(a[:, sl]) - ball_joint_angles(b[:, sl])
            d = (d + np.pi) % (2 * np.pi) - np.pi
            names = BALL_AXES
        elif jt.type in ("hinge", "universal"):
            d = a[:, sl] - b[:, sl]
            names = ("flexion", "inversion")[:jt.nq]
        else:
            continue
        out[j] = {n: d[:, k] for k, n in enumerate(names)}
    return out


def joint_axis_stats(model, a: np.ndarray, b: np.ndarray, joints=TRACKED_JOINTS) -> tuple:
    """({joint: {angle: RMS [rad]}}, {joint: {angle: mean [rad]}}) of the differences a − b angle by angle
    (:func:`joint_axis_differences`, computed once): :func:`joint_axis_rms` and :func:`joint_axis_bias` together."""
    d = joint_axis_differences(model, a, b, joints)
    return ({j: {n: float(np.sqrt(np.mean(x ** 2))) for n, x in angles.items()} for j, angles in d.items()},
            {j: {n: float(np.mean(x)) for n, x in angles.items()} for j, angles in d.items()})


def joint_axis_rms(model, a: np.ndarray, b: np.ndarray, joints=TRACKED_JOINTS) -> dict:
    """{joint: {angle: RMS [rad]}} of the differences between two (F, nq) series of the model's coordinates, angle
    by angle (:func:`joint_axis_differences`), as a gait lab compares joint-angle curves. Where an axis is poorly
    seen by the sensor (a thigh's axial rotation from Kinect's joint centres), this separates its error from the
    others, which :func:`joint_rms`'s one geodesic angle per joint mixes."""
    return joint_axis_stats(model, a, b, joints)[0]


def joint_axis_bias(model, a: np.ndarray, b: np.ndarray, joints=TRACKED_JOINTS) -> dict:
    """{joint: {angle: mean of a − b [rad]}} (:func:`joint_axis_differences`): the part of each angle's difference
    that is a constant offset — a posture unlike the other's (a knee bent more throughout) rather than a curve of
    another shape. The RMS of :func:`joint_axis_rms` is √(bias² + the differences' variance)."""
    return joint_axis_stats(model, a, b, joints)[1]


def interpolate_qpos(model, t_src: np.ndarray, q_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(len(t), nq) the coordinates ``q_src`` (F, nq) at times ``t_src`` (F,) [s], linearly interpolated at ``t``;
    each quaternion series is first made continuous in sign, the interpolated quaternions renormalized."""
    q_src = np.array(q_src, float)
    qs = model.q_starts()
    quats = []
    for i, b in enumerate(model.bodies):
        if b.joint.type not in ("ball", "free"):
            continue
        k = qs[i] + (3 if b.joint.type == "free" else 0)
        quats.append(slice(k, k + 4))
        block = q_src[:, k:k + 4]
        flip = np.concatenate([[1.0], np.sign(np.sum(block[1:] * block[:-1], axis=1) + 1e-300)])
        block *= np.cumprod(flip)[:, None]
    out = np.stack([np.interp(t, t_src, q_src[:, c]) for c in range(q_src.shape[1])], axis=1)
    for s in quats:
        out[:, s] /= np.linalg.norm(out[:, s], axis=1, keepdims=True)
    return out


def view_agreement(model, views: list, min_overlap: float = 0.5, joints=TRACKED_JOINTS) -> dict:
    """How closely several sensors' views of one walk agree on the joint angles at the same moments.

    Args:
        model: the model whose coordinates every view is in.
        views: [(name, time (F_k,) [s] on the views' common clock, qpos (F_k, nq))].
        min_overlap: [s] of common time for a pair to be compared.
        joints: the joints compared.

    Returns ``{"pairs": [{"views": [a, b], "overlap_s", "frames", "rms_difference_rad": {joint}}],
    "median_rms_difference_rad": {joint kind (hip, knee, ankle, … both sides pooled)}, "single_view_error_rad":
    {kind: that / √2, the lower bound on one view's error; module docstring}}`` — empty medians where no pair
    overlaps ≥ ``min_overlap``. The second view of a pair is interpolated at the first one's frames inside the
    overlap (:func:`interpolate_qpos`)."""
    pairs = []
    for a in range(len(views)):
        for b in range(a + 1, len(views)):
            (na, ta, qa), (nb, tb, qb) = views[a], views[b]
            lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
            if hi - lo < min_overlap:
                continue
            sel = (ta >= lo) & (ta <= hi)
            rms = joint_rms(model, qa[sel], interpolate_qpos(model, tb, qb, ta[sel]), joints)
            pairs.append({"views": [na, nb], "overlap_s": float(hi - lo), "frames": int(sel.sum()),
                          "rms_difference_rad": rms})
    kinds = {}
    for j in joints:
        kinds.setdefault(j.rsplit("_", 1)[0] if j[-2:] in ("_l", "_r") else j, []).append(j)
    med = {k: float(np.median([p["rms_difference_rad"][j] for p in pairs for j in js])) for k, js in kinds.items()
           } if pairs else {}
    return {"pairs": pairs, "median_rms_difference_rad": med,
            "single_view_error_rad": {k: v / np.sqrt(2.0) for k, v in med.items()}}


__all__ = ["BALL_AXES", "TRACKED_JOINTS", "ball_joint_angles", "interpolate_qpos", "joint_angle_error",
           "joint_axis_bias", "joint_axis_differences", "joint_axis_rms", "joint_axis_stats", "joint_rms",
           "view_agreement"]
