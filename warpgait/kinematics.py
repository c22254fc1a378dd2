"""Forward kinematics on the host (numpy), MuJoCo qpos layout. The engine's own FK runs in Warp kernels;
this reference serves exporters (rest poses), initial states and tests."""

from __future__ import annotations

import numpy as np

from .model import Model, quat_to_matrix


def _axis_angle(axis, angle) -> np.ndarray:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def joint_rotation(joint, q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a non-free joint for its position coordinates ``q``."""
    if joint.type == "ball":
        return quat_to_matrix(q)
    if joint.type == "hinge":
        return _axis_angle(joint.axes[0], q[0])
    return _axis_angle(joint.axes[0], q[0]) @ _axis_angle(joint.axes[1], q[1])


def forward_kinematics(model: Model, qpos: np.ndarray) -> tuple:
    """Body-frame poses in world for one MuJoCo-layout ``qpos`` (nq,).

    Returns:
        (positions (B, 3) [m], rotation matrices (B, 3, 3)).
    """
    B = len(model.bodies)
    pos = np.zeros((B, 3))
    rot = np.zeros((B, 3, 3))
    parents = model.parent_indices
    k = 0
    for i, b in enumerate(model.bodies):
        j = b.joint
        qi = np.asarray(qpos[k:k + j.nq], float)
        k += j.nq
        if j.type == "free":
            pos[i], rot[i] = qi[:3], quat_to_matrix(qi[3:7])
            continue
        p = parents[i]
        R_joint = rot[p] @ quat_to_matrix(j.quat_parent)
        anchor = pos[p] + rot[p] @ j.pos_parent
        rot[i] = R_joint @ joint_rotation(j, qi)
        pos[i] = anchor - rot[i] @ j.pos_child
    return pos, rot


def quat_to_matrix_batch(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (w, x, y, z; normalized first), as
    :func:`warpgait.model.quat_to_matrix` for each."""
    q = np.asarray(q, float)
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _axis_angle_batch(axis, angle: np.ndarray) -> np.ndarray:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    angle = np.asarray(angle, float)[..., None, None]
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def _joint_rotation_batch(joint, q: np.ndarray) -> np.ndarray:
    if joint.type == "ball":
        return quat_to_matrix_batch(q)
    if joint.type == "hinge":
        return _axis_angle_batch(joint.axes[0], q[..., 0])
    return _axis_angle_batch(joint.axes[0], q[..., 0]) @ _axis_angle_batch(joint.axes[1], q[..., 1])


def forward_kinematics_batch(model: Model, qpos: np.ndarray) -> tuple:
    """:func:`forward_kinematics` of many poses at once: ``qpos`` (N, nq) → (positions (N, B, 3) [m], rotation
    matrices (N, B, 3, 3)); the same arithmetic per pose, vectorized over N."""
    qpos = np.asarray(qpos, float)
    n = len(qpos)
    B = len(model.bodies)
    pos = np.zeros((n, B, 3))
    rot = np.zeros((n, B, 3, 3))
    parents = model.parent_indices
    k = 0
    for i, b in enumerate(model.bodies):
        j = b.joint
        qi = qpos[:, k:k + j.nq]
        k += j.nq
        if j.type == "free":
            pos[:, i], rot[:, i] = qi[:, :3], quat_to_matrix_batch(qi[:, 3:7])
            continue
        p = parents[i]
        R_joint = rot[:, p] @ quat_to_matrix(j.quat_parent)
        anchor = pos[:, p] + rot[:, p] @ np.asarray(j.pos_parent, float)
        rot[:, i] = R_joint @ _joint_rotation_batch(j, qi)
        pos[:, i] = anchor - rot[:, i] @ np.asarray(j.pos_child, float)
    return pos, rot


def zero_pose_positions(model: Model) -> np.ndarray:
    """Body-frame origins (B, 3) [m] in the zero pose with the root at the world origin."""
    return forward_kinematics(model, model.zero_qpos())[0]


def center_of_mass(model: Model, qpos: np.ndarray) -> np.ndarray:
    """Whole-body centre of mass [m] (3,)."""
    pos, rot = forward_kinematics(model, qpos)
    masses = np.array([b.mass for b in model.bodies])
    coms = np.array([pos[i] + rot[i] @ b.com for i, b in enumerate(model.bodies)])
    return (masses[:, None] * coms).sum(0) / masses.sum()
