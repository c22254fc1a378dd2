"""The tracking measures: a ball joint's anatomical (Cardan) angles and the RMS of joint angles angle by angle."""

import numpy as np
from scipy.spatial.transform import Rotation

from warpgait.capture.agreement import (BALL_AXES, ball_joint_angles, joint_axis_bias, joint_axis_rms,
                                       joint_rms, still_pose, still_pose_axis_rms, still_pose_rms)
from warpgait.standard import standard_human, standing_qpos


def _wxyz(rotation: Rotation) -> np.ndarray:
    return rotation.as_quat()[:, [3, 0, 1, 2]]


def test_ball_joint_angles_are_the_x_z_y_cardan_angles():
    rng = np.random.default_rng(4)
    angles = rng.uniform(-1.0, 1.0, (200, 3)) * np.array([1.5, 1.2, 1.5])  # |adduction| < π/2: a unique sequence
    q = _wxyz(Rotation.from_euler("XZY", angles))  # intrinsic X, then Z, then Y: R = Rx·Rz·Ry
    np.testing.assert_allclose(ball_joint_angles(q), angles, atol=1e-12)
    np.testing.assert_allclose(ball_joint_angles(-q), angles, atol=1e-12)  # q and −q: one rotation
    # each elementary rotation is its own angle alone
    for k, axis in enumerate("XZY"):
        one = np.zeros((5, 3))
        one[:, k] = np.linspace(-1.0, 1.0, 5)
        np.testing.assert_allclose(ball_joint_angles(_wxyz(Rotation.from_euler(axis, one[:, k:k + 1]))), one, atol=1e-12)


def test_joint_axis_rms_puts_each_error_on_its_angle():
    model = standard_human(1.75, 70.0)
    qs = model.q_starts()
    F = 120
    a = np.repeat(standing_qpos(model)[None], F, axis=0)
    t = np.linspace(0.0, 2.0, F)
    hip = qs[model.joint_index("hip_l")]
    knee = qs[model.joint_index("knee_r")]
    ankle = qs[model.joint_index("ankle_r")]
    flexion = 0.5 * np.sin(2 * np.pi * t)
    a[:, hip:hip + 4] = _wxyz(Rotation.from_euler("XZY", np.stack([flexion, 0.1 + 0 * t, 0 * t], -1)))
    b = a.copy()
    twist = 0.3 * np.cos(2 * np.pi * t)  # the hip's axial rotation alone differs
    b[:, hip:hip + 4] = _wxyz(Rotation.from_euler("XZY", np.stack([flexion, 0.1 + 0 * t, twist], -1)))
    b[:, knee] += 0.2
    b[:, ankle + 1] -= 0.05  # the ankle's inversion (second axis) alone
    by = joint_axis_rms(model, a, b)
    assert set(by["hip_l"]) == set(BALL_AXES)
    np.testing.assert_allclose(by["hip_l"]["rotation"], np.sqrt(np.mean(twist ** 2)), rtol=1e-9)
    assert by["hip_l"]["flexion"] < 1e-9 and by["hip_l"]["adduction"] < 1e-9
    assert by["hip_r"] == {"flexion": 0.0, "adduction": 0.0, "rotation": 0.0}
    assert set(by["knee_r"]) == {"flexion"} and abs(by["knee_r"]["flexion"] - 0.2) < 1e-12
    assert abs(by["ankle_r"]["inversion"] - 0.05) < 1e-12 and by["ankle_r"]["flexion"] == 0.0
    # a pure axial rotation is also the whole geodesic angle of the joint
    assert abs(joint_rms(model, a, b)["hip_l"] - by["hip_l"]["rotation"]) < 1e-9
    # the offsets (a − b): the knee's and the ankle's constant ones whole, the twist's cosine none
    bias = joint_axis_bias(model, a, b)
    assert abs(bias["knee_r"]["flexion"] + 0.2) < 1e-12 and abs(bias["ankle_r"]["inversion"] - 0.05) < 1e-12
    assert abs(bias["hip_l"]["rotation"]) < 0.3 * 0.02 and bias["hip_l"]["flexion"] == 0.0
    # RMS² = bias² + variance, angle by angle
    b[:, knee] += 0.1 * np.sin(2 * np.pi * t)
    by, bias = joint_axis_rms(model, a, b), joint_axis_bias(model, a, b)
    d = a[:, knee] - b[:, knee]
    np.testing.assert_allclose(by["knee_r"]["flexion"] ** 2, bias["knee_r"]["flexion"] ** 2 + np.var(d), rtol=1e-12)


def test_still_pose_is_the_closest_single_pose():
    """The still-pose baseline: a hinge's mean angle (its RMS is the angle's standard deviation), a ball joint's
    orientation that no nearby orientation beats (the geodesic mean), and 0 for a joint that does not move."""
    model = standard_human(1.75, 70.0)
    qs = model.q_starts()
    rng = np.random.default_rng(7)
    F = 400
    q = np.repeat(standing_qpos(model)[None], F, axis=0)
    t = np.linspace(0.0, 3.0, F)
    hip = qs[model.joint_index("hip_l")]
    knee = qs[model.joint_index("knee_r")]
    angles = np.stack([0.2 + 0.6 * np.sin(2 * np.pi * t), 0.1 * np.cos(2 * np.pi * t), 0.3 * rng.standard_normal(F)], -1)
    q[:, hip:hip + 4] = _wxyz(Rotation.from_euler("XZY", angles))
    q[:, knee] = 0.4 + 0.5 * np.sin(2 * np.pi * t + 1.0) + 0.05 * rng.standard_normal(F)
    base = still_pose_rms(model, q)
    np.testing.assert_allclose(base["knee_r"], np.std(q[:, knee]), rtol=1e-12)
    assert base["hip_r"] < 1e-7 and base["ankle_l"] < 1e-12
    still = still_pose(model, q)
    sl = slice(hip, hip + 4)
    for _ in range(20):  # every small turn of the mean orientation scores worse
        other = still.copy()
        turn = Rotation.from_rotvec(rng.normal(0.0, 0.02, 3))
        other[sl] = (Rotation.from_quat(still[sl][[1, 2, 3, 0]]) * turn).as_quat()[[3, 0, 1, 2]]
        assert joint_rms(model, np.broadcast_to(other, q.shape), q)["hip_l"] > base["hip_l"]
    assert 0.3 < base["hip_l"] < 0.8
    by = still_pose_axis_rms(model, q)  # angle by angle: the hinge's one angle is the joint; the hip's flexion its own
    assert by["knee_r"]["flexion"] == base["knee_r"]
    assert abs(by["hip_l"]["flexion"] - np.std(angles[:, 0])) < 0.1 * np.std(angles[:, 0])
    assert set(by["hip_l"]) == set(BALL_AXES) and by["hip_r"]["rotation"] < 1e-7
