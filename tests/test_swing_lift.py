"""The swing lift: the swing leg's hip and knee targets raised by two-link inverse kinematics so that the swing
foot follows a height curve (``Controller.swing_lift``, :func:`warpgait.kernels.simbicon.swing_leg_lift`).

Checked against its own geometry (forward kinematics of the targets it writes, on the host), for being exactly off
by default, for what it is for in a walk, and for its file round trip and validation."""

import json
import math

import numpy as np
import pytest

from warpgait import Engine, SimOptions
from warpgait.controller import Controller, ControllerError, SwingLift
from warpgait.model import quat_to_matrix
from warpgait.walks import canonical_walk


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _targets(model, controllers, qpos, stance=0, phase=0.5):
    """Each world's recorded targets (W, B, 4) and the engine after one evaluation at ``phase``."""
    W = len(controllers)
    eng = Engine(model, SimOptions(), device="cpu", worlds=W, controller=controllers)
    eng.reset(np.repeat(qpos[None], W, 0), np.zeros((W, model.nv)))
    eng.set_controller_state(stance=stance, phase=phase)
    eng.forward()
    return eng, eng.controller_state.target.numpy().copy()


def _swing_ankle(model, eng, target, w, side="r"):
    """World position of the swing ankle when the swing hip and knee sit at their recorded targets (the hip's is
    stored in its joint frame, the knee's relative to the thigh), from the current pelvis pose."""
    thigh, shank, foot = (model.joint_index(f"{j}_{side}") for j in ("hip", "knee", "ankle"))
    pelvis = model.body_names.index(model.bodies[thigh].parent)
    rot, pos = eng.scratch.rot.numpy()[w], eng.scratch.pos.numpy()[w]
    jt, jk, jf = (model.bodies[b].joint for b in (thigh, shank, foot))
    T = rot[pelvis] @ quat_to_matrix(jt.quat_parent) @ quat_to_matrix(target[w, thigh])
    S = T @ quat_to_matrix(target[w, shank])
    hip = pos[pelvis] + rot[pelvis] @ jt.pos_parent
    return hip + T @ (jk.pos_parent - jt.pos_child) + S @ (jf.pos_parent - jk.pos_child)


def test_off_by_default_and_bitwise_unchanged(walk):
    model, _, q0, v0 = walk
    off = canonical_walk()
    assert not off.swing_lift.enabled and "swing_lift" not in off.to_dict()
    explicit = canonical_walk()
    explicit.swing_lift = SwingLift(weight=0.0, height=0.3)  # weight 0: off
    eng = Engine([model, model], SimOptions(), device="cpu", controller=[off, explicit])
    eng.reset(np.repeat(q0[None], 2, 0), np.repeat(v0[None], 2, 0))
    rec = eng.simulate(1.0, record_dt=1 / 60)
    assert np.array_equal(rec.qpos[0], rec.qpos[1])


@pytest.mark.parametrize("weight", [1.0, 0.4])
def test_lifted_targets_put_the_ankle_on_the_height_curve(walk, weight):
    """Feet in the air, a curve far above the template's swing foot: the lifted targets' ankle (forward kinematics
    on the host) rises by ``weight`` of what the curve asks — its peak plus the foot's lowest point's depth below
    the ankle — at the same horizontal place; the knee turns about its hinge only; no other target moves."""
    model, _, q0, _ = walk
    q = q0.copy()
    q[1] += 0.3
    lifted = canonical_walk()
    lifted.swing_lift = SwingLift(weight=weight, height=0.6, phase_start=0.0, phase_end=1.0)
    eng, target = _targets(model, [canonical_walk(), lifted], q, stance=0, phase=0.5)
    base, up = (_swing_ankle(model, eng, target, w) for w in (0, 1))
    foot = model.joint_index("ankle_r")
    rot, pos = eng.scratch.rot.numpy()[1], eng.scratch.pos.numpy()[1]
    ankle_now = pos[foot] + rot[foot] @ model.bodies[foot].joint.pos_child
    y_low = min((pos[foot] + rot[foot] @ p)[1] for p in model.bodies[foot].contact_points)
    need = 0.6 * math.sin(math.pi * 0.5) + (ankle_now[1] - y_low)
    assert need > base[1] + 0.2  # the curve asks for a real lift
    assert up[1] == pytest.approx(base[1] + weight * (need - base[1]), abs=1e-9)
    np.testing.assert_allclose(up[[0, 2]], base[[0, 2]], atol=1e-9)
    knee = model.joint_index("knee_r")
    turn = quat_to_matrix(target[1, knee]) @ quat_to_matrix(target[0, knee]).T
    axis = quat_to_matrix(model.bodies[knee].joint.quat_parent) @ np.asarray(model.bodies[knee].joint.axes[0])
    np.testing.assert_allclose(turn @ axis, axis, atol=1e-9)  # a rotation about the hinge's axis
    assert np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) > 10.0
    others = [b for b in range(len(model.bodies)) if b not in (model.joint_index("hip_r"), knee)]
    np.testing.assert_array_equal(target[1, others], target[0, others])


def test_no_lift_where_the_targets_already_clear_the_curve(walk):
    """A curve below where the trajectories put the foot, or a phase outside its window, leaves every target as
    the trajectories give it."""
    model, _, q0, _ = walk
    q = q0.copy()
    q[1] += 0.3
    low, outside = canonical_walk(), canonical_walk()
    low.swing_lift = SwingLift(weight=1.0, height=0.01, phase_start=0.0, phase_end=1.0)
    outside.swing_lift = SwingLift(weight=1.0, height=0.6, phase_start=0.6, phase_end=0.9)
    _, target = _targets(model, [canonical_walk(), low, outside], q, stance=0, phase=0.5)
    np.testing.assert_array_equal(target[1], target[0])
    np.testing.assert_array_equal(target[2], target[0])


def _mid_swing_lowest_point(model, rec, w):
    feet = [model.joint_index("ankle_l"), model.joint_index("ankle_r")]
    y = []
    for f, s in enumerate(1 - rec.stance[w]):
        b = feet[s]
        R = quat_to_matrix(rec.body_quat[w, f, b])
        y.append(min((rec.body_pos[w, f, b] + R @ p)[1] for p in model.bodies[b].contact_points))
    mid = (rec.phase[w] > 0.3) & (rec.phase[w] < 0.6)
    return float(np.asarray(y)[mid].mean())


def test_swing_lift_keeps_the_swing_foot_up_in_a_walk(walk):
    """Asked for more than the canonical walk's own clearance (its toe clears ~11 cm in mid-swing), the swing
    foot's lowest point in mid-swing rises (measured: +2.7 cm with a 0.2 m peak; the PD lags its targets) and the
    walk goes on, on both schedules alike, bit for bit."""
    model, _, q0, v0 = walk
    lifted = canonical_walk()
    lifted.swing_lift = SwingLift(weight=1.0, height=0.2, phase_start=0.05, phase_end=0.9)
    recs = []
    for schedule in ("world", "block"):
        eng = Engine([model, model], SimOptions(), device="cpu", controller=[canonical_walk(), lifted],
                     schedule=schedule)
        eng.reset(np.repeat(q0[None], 2, 0), np.repeat(v0[None], 2, 0))
        recs.append(eng.simulate(3.0, record_dt=1 / 240))
    rec = recs[0]
    assert not rec.terminated[:, -1].any()
    lowest = [_mid_swing_lowest_point(model, rec, w) for w in range(2)]
    assert lowest[1] > lowest[0] + 0.02, lowest
    np.testing.assert_array_equal(recs[1].qpos, recs[0].qpos)


def test_block_kernel_compiles_the_lift_in_only_where_a_world_lifts(walk):
    """An engine none of whose worlds lifts runs the block kernel with the lift compiled out (the kernel every fit
    runs); that kernel walks a non-lifting world bit for bit as the kernel with the lift compiled in does."""
    model, _, q0, v0 = walk
    lifted = canonical_walk()
    lifted.swing_lift = SwingLift(weight=1.0, height=0.2, phase_start=0.05, phase_end=0.9)
    zero_weight = canonical_walk()
    zero_weight.swing_lift = SwingLift(weight=0.0, height=0.2)
    plain = Engine([model, model], SimOptions(), device="cpu", controller=[canonical_walk(), zero_weight],
                   schedule="block")
    mixed = Engine([model, model], SimOptions(), device="cpu", controller=[canonical_walk(), lifted],
                   schedule="block")
    assert not plain.swing_lift and mixed.swing_lift
    assert not Engine(model, SimOptions(), device="cpu").swing_lift  # no controller
    recs = []
    for eng in (plain, mixed):
        eng.reset(np.repeat(q0[None], 2, 0), np.repeat(v0[None], 2, 0))
        recs.append(eng.simulate(1.0, record_dt=1 / 60))
    np.testing.assert_array_equal(recs[0].qpos[0], recs[1].qpos[0])
    np.testing.assert_array_equal(recs[0].target[0], recs[1].target[0])
    assert not np.array_equal(recs[1].qpos[1], recs[1].qpos[0])  # the lifting world did lift


def test_file_round_trip_and_validation(tmp_path):
    c = canonical_walk()
    c.swing_lift = SwingLift(weight=0.7, height=0.06, phase_start=0.1, phase_end=0.85)
    back = Controller.load(c.save(tmp_path / "c.json"))
    assert back.swing_lift == c.swing_lift
    for mutate, needle in ((lambda d: d["swing_lift"].__setitem__("weight", 1.5), "swing_lift.weight"),
                           (lambda d: d["swing_lift"].__setitem__("height", -0.1), "swing_lift.height"),
                           (lambda d: d["swing_lift"].__setitem__("phase_end", 0.05), "phase_start/phase_end"),
                           (lambda d: d["swing_lift"].__setitem__("gain", 1), "unknown field(s): gain")):
        d = json.loads(json.dumps(c.to_dict()))
        mutate(d)
        with pytest.raises(ControllerError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            Controller.from_dict(d, source="c.json")
