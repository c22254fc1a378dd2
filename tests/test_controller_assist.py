"""The controller's virtual-force assists: swing-foot clearance, stance-leg gravity compensation and speed control.

Each is checked against the Jacobian-transpose mapping it claims (virtual power, or the torque formula per joint
axis), for being exactly off by default, for its file round trip and validation, and for what it is for."""

import json

import numpy as np
import pytest

from warpgait import Engine, SimOptions
from warpgait.controller import Controller, ControllerError, SpeedControl, SwingClearance
from warpgait.convert import _template_values
from warpgait.model import quat_to_matrix
from warpgait.walk_calibration import ASSIST_AT_FULL_BLEND, apply_settings, settings_from_unit, unit_from_settings
from warpgait.walks import canonical_walk


def _pair(model, base, assisted, qpos, qvel, stance=0, phase=0.5, foot_force=None):
    """Controller torques (2, nv) of world 0 (``base``) and world 1 (``assisted``) at one state."""
    eng = Engine(model, SimOptions(), device="cpu", worlds=2, controller=[base, assisted])
    eng.reset(np.repeat(qpos[None], 2, 0), np.repeat(qvel[None], 2, 0))
    eng.set_controller_state(stance=stance, phase=phase)
    if foot_force is not None:
        eng.controller_state.foot_force.assign(np.repeat(np.asarray(foot_force, float)[None], 2, 0))
    eng.forward()
    return eng, eng.scratch.tau_ctrl.numpy().copy()


def _leg_dofs(model, side):
    vs = model.v_starts()
    out = []
    for j in (f"hip_{side}", f"knee_{side}", f"ankle_{side}"):
        i = model.joint_index(j)
        out.extend(range(vs[i], vs[i] + model.bodies[i].joint.nv))
    return out


def test_off_by_default_and_bitwise_unchanged(walk):
    model, ctrl, q0, v0 = walk
    off = canonical_walk()
    assert not off.swing_clearance.enabled and off.gravity_compensation == 0.0
    assert "swing_clearance" not in off.to_dict() and "gravity_compensation" not in off.to_dict()
    explicit = canonical_walk()
    explicit.swing_clearance = SwingClearance(height=0.1, kp=2000.0, kd=100.0, max_force=0.0)  # max_force 0: off
    eng = Engine([model, model], SimOptions(), device="cpu", controller=[off, explicit])
    eng.reset(np.repeat(q0[None], 2, 0), np.repeat(v0[None], 2, 0))
    rec = eng.simulate(1.0, record_dt=1 / 60)
    assert np.array_equal(rec.qpos[0], rec.qpos[1])


def test_swing_clearance_is_the_jacobian_transpose_of_its_force(walk):
    """Feet in the air (no makeup): the added torques do the virtual power F·v_p of the foot's lowest point for any
    swing-leg joint velocity, and touch no other DOF."""
    model, ctrl, q0, _ = walk
    q = q0.copy()
    q[1] += 0.3  # both feet off the ground
    assisted = canonical_walk()
    assisted.swing_clearance = SwingClearance(height=1.0, kp=150.0, kd=0.0, max_force=1000.0,
                                              phase_start=0.0, phase_end=1.0)
    rng = np.random.default_rng(3)
    swing = _leg_dofs(model, "r")  # left stance: the right leg swings
    qd = np.zeros(model.nv)
    qd[swing] = rng.normal(0.0, 1.0, len(swing))
    eng, tau = _pair(model, canonical_walk(), assisted, q, qd, stance=0, phase=0.5)
    d_tau = tau[1] - tau[0]
    others = np.setdiff1d(np.arange(model.nv), swing)
    assert np.abs(d_tau[others]).max() < 1e-9
    # the lowest contact point of the right foot and its velocity from the engine's own kinematics
    foot = model.joint_index("ankle_r")
    pos, rot, v = (eng.scratch.pos.numpy()[0], eng.scratch.rot.numpy()[0], eng.scratch.v.numpy()[0])
    pts = [pos[foot] + rot[foot] @ np.asarray(p) for p in model.bodies[foot].contact_points]
    p = min(pts, key=lambda x: x[1])
    o = q[:3]
    v_p = v[foot][3:] + np.cross(v[foot][:3], p - o)
    force = 150.0 * (1.0 - p[1])  # h(0.5) = height · sin(π/2)
    assert 20.0 < force < 1000.0
    assert d_tau @ qd == pytest.approx(force * v_p[1], rel=1e-9, abs=1e-9)
    assert np.abs(d_tau[swing]).max() > 1.0


def _above_stance_foot(model, eng, foot_joint="ankle_l"):
    """(centre [m], mass [kg]) of every body but the stance foot, world 0 of ``eng``'s last forward pass."""
    pos, rot = eng.scratch.pos.numpy()[0], eng.scratch.rot.numpy()[0]
    masses = np.array([b.mass for b in model.bodies])
    coms = np.array([pos[i] + rot[i] @ np.asarray(b.com) for i, b in enumerate(model.bodies)])
    keep = np.arange(len(masses)) != model.joint_index(foot_joint)
    return (masses[keep, None] * coms[keep]).sum(0) / masses[keep].sum(), masses[keep].sum()


def _assert_stance_leg_torques(model, eng, d_tau, p, F, what=""):
    """Each stance (left) knee/ankle axis carries −((p − o) × F) · axis, and the swing knee and ankle nothing."""
    pos, S = eng.scratch.pos.numpy()[0], eng.scratch.S.numpy()[0]
    vs = model.v_starts()
    for joint in ("knee_l", "ankle_l"):
        i = model.joint_index(joint)
        expected = -np.cross(p - pos[i], F)
        for k in range(model.bodies[i].joint.nv):
            assert d_tau[vs[i] + k] == pytest.approx(S[i][:3, k] @ expected, rel=1e-9, abs=1e-9), (joint, what)
    assert np.abs(d_tau[_leg_dofs(model, "r")[3:]]).max() < 1e-9, what  # the swing knee and ankle carry nothing


def test_gravity_compensation_torques_on_the_stance_knee_and_ankle(walk):
    """Single support (the sensed force all on the stance foot): each stance knee/ankle axis gets −a·((p − o) × F)
    with F = fraction · g · (mass of every body but the stance foot), upward at that mass's centre."""
    model, ctrl, q0, _ = walk
    assisted = canonical_walk()
    assisted.gravity_compensation = 0.5
    eng, tau = _pair(model, canonical_walk(), assisted, q0, np.zeros(model.nv), stance=0, phase=0.3,
                     foot_force=[700.0, 0.0])
    d_tau = tau[1] - tau[0]
    p, mass = _above_stance_foot(model, eng)
    _assert_stance_leg_torques(model, eng, d_tau, p, np.array([0.0, 0.5 * 9.81 * mass, 0.0]))
    assert abs(d_tau[model.v_starts()[model.joint_index("knee_l")]]) > 1.0


def test_speed_control_torques_on_the_stance_knee_and_ankle(walk):
    """Single support, the body at rest: each stance knee/ankle axis gets −a·((p − o) × F) with F the clamped forward
    force along the pelvis's heading at the centre of every body but the stance foot; in double support its share of
    it; nothing on the swing leg; the gravity compensation's force adds to it."""
    model, ctrl, q0, _ = walk
    for share, gravity in ((1.0, 0.0), (0.25, 0.0), (1.0, 0.3)):
        assisted = canonical_walk()
        assisted.speed_control = SpeedControl(speed=1.5, gain=10.0, max_force=45.0)  # 10 · M · 1.5 ≫ 45: clamped
        assisted.gravity_compensation = gravity
        eng, tau = _pair(model, canonical_walk(), assisted, q0, np.zeros(model.nv), stance=0, phase=0.3,
                         foot_force=[700.0 * share, 700.0 * (1 - share)])
        d_tau = tau[1] - tau[0]
        p, mass = _above_stance_foot(model, eng)
        R0 = eng.scratch.rot.numpy()[0][0]
        heading = np.arctan2(R0[0, 2], R0[2, 2])
        forward = np.array([np.sin(heading), 0.0, np.cos(heading)])
        F = share * (45.0 * forward + np.array([0.0, gravity * 9.81 * mass, 0.0]))
        _assert_stance_leg_torques(model, eng, d_tau, p, F, (share, gravity))
        assert abs(d_tau[model.v_starts()[model.joint_index("ankle_l")]]) > 5.0 * share


def test_speed_control_moves_the_walk_toward_its_speed(walk):
    """The canonical walk (1.20 m/s) asked for 0.9 and 1.4 m/s with a 30 N force: it walks slower and faster,
    keeps walking, and the block schedule walks it bit for bit as the serial step (measured over the last 5 of
    10 s: 1.02 and 1.32 m/s)."""
    model, _, q0, v0 = walk
    cs = [canonical_walk() for _ in range(3)]
    cs[1].speed_control = SpeedControl(speed=0.9, gain=10.0, max_force=30.0)
    cs[2].speed_control = SpeedControl(speed=1.4, gain=10.0, max_force=30.0)
    recs = []
    for schedule in ("world", "block"):
        eng = Engine([model] * 3, SimOptions(), device="cpu", controller=cs, schedule=schedule)
        eng.reset(np.repeat(q0[None], 3, 0), np.repeat(v0[None], 3, 0))
        recs.append(eng.simulate(10.0, record_dt=1 / 24))
    rec = recs[0]
    assert not rec.terminated.any()
    n = rec.com_pos.shape[1]
    speed = (rec.com_pos[:, -1, 2] - rec.com_pos[:, n // 2, 2]) / ((n - 1 - n // 2) / 24)
    assert speed[1] < speed[0] - 0.1 and speed[2] > speed[0] + 0.05, speed
    np.testing.assert_array_equal(recs[1].qpos, rec.qpos)


def test_swing_clearance_lifts_the_swing_foot(walk):
    """Asked for more clearance than the canonical walk's own (its toe clears ~11 cm in mid-swing), the swing
    foot's lowest point rises (measured: +1.6 cm with a 0.25 m peak, 2000 N/m, 400 N) and the walk goes on."""
    model, _, q0, v0 = walk
    base, lifted = canonical_walk(), canonical_walk()
    lifted.swing_clearance = SwingClearance(height=0.25, kp=2000.0, kd=100.0, max_force=400.0)
    eng = Engine([model, model], SimOptions(), device="cpu", controller=[base, lifted])
    eng.reset(np.repeat(q0[None], 2, 0), np.repeat(v0[None], 2, 0))
    rec = eng.simulate(3.0, record_dt=1 / 240)
    assert not rec.terminated[:, -1].any()
    feet = [model.joint_index("ankle_l"), model.joint_index("ankle_r")]
    lowest = []
    for w in range(2):
        y = []
        for f, s in enumerate(1 - rec.stance[w]):  # the swing foot of each frame
            b = feet[s]
            R = quat_to_matrix(rec.body_quat[w, f, b])
            y.append(min((rec.body_pos[w, f, b] + R @ p)[1] for p in model.bodies[b].contact_points))
        mid = (rec.phase[w] > 0.3) & (rec.phase[w] < 0.6)
        lowest.append(np.asarray(y)[mid].mean())
    assert lowest[1] > lowest[0] + 0.01, lowest


def test_file_round_trip_and_validation(tmp_path):
    c = canonical_walk()
    c.swing_clearance = SwingClearance(height=0.08, kp=2000.0, kd=100.0, max_force=400.0, phase_start=0.1,
                                       phase_end=0.7)
    c.gravity_compensation = 0.4
    c.speed_control = SpeedControl(speed=0.9, gain=10.0, max_force=30.0)
    back = Controller.load(c.save(tmp_path / "c.json"))
    assert back.swing_clearance == c.swing_clearance and back.gravity_compensation == 0.4
    assert back.speed_control == c.speed_control
    assert "speed_control" not in canonical_walk().to_dict()  # off: files without it stay as they were
    for mutate, needle in ((lambda d: d["swing_clearance"].__setitem__("kp", -1), "swing_clearance.kp"),
                           (lambda d: d["swing_clearance"].__setitem__("phase_end", 0.05), "phase_start/phase_end"),
                           (lambda d: d["swing_clearance"].__setitem__("lift", 1), "unknown field(s): lift"),
                           (lambda d: d.__setitem__("gravity_compensation", 3.0), "gravity_compensation"),
                           (lambda d: d["speed_control"].__setitem__("gain", -1.0), "speed_control.gain"),
                           (lambda d: d["speed_control"].__setitem__("speed", float("nan")), "speed_control.speed"),
                           (lambda d: d["speed_control"].__setitem__("lean", 1), "unknown field(s): lean")):
        d = json.loads(json.dumps(c.to_dict()))
        mutate(d)
        with pytest.raises(ControllerError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            Controller.from_dict(d, source="c.json")


def test_the_legs_blend_switches_the_assists_on_in_proportion():
    tmpl = canonical_walk()
    grid = np.linspace(0.0, 1.0, 6)
    vals = _template_values(tmpl, grid)
    s = settings_from_unit(unit_from_settings({}))
    neutral = apply_settings(tmpl, s, grid, vals, vals, 0.6)
    assert not neutral.swing_clearance.enabled and neutral.gravity_compensation == 0.0
    assert neutral.to_dict() == apply_settings(tmpl, s, grid, vals, vals, 0.6).to_dict()
    a = ASSIST_AT_FULL_BLEND
    for blend, share in ((0.5, 0.5), (1.0, 1.0), (1.2, 1.0)):
        c = apply_settings(tmpl, dict(s, blend_legs=blend), grid, vals, vals, 0.6)
        assert c.swing_clearance.enabled and c.swing_clearance.height == pytest.approx(a["height"] * share)
        assert c.swing_clearance.kp == a["kp"] and c.swing_clearance.max_force == a["max_force"]
        assert c.gravity_compensation == pytest.approx(a["gravity_compensation"] * share)
        Controller.from_dict(c.to_dict())  # valid and round-trips
