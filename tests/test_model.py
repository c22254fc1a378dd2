"""Character model: the standard human, JSON round trip and validation errors."""

import json

import numpy as np
import pytest

from warpgait import Model, ModelError, standard_human
from warpgait.anthropometry import table
from warpgait.kinematics import forward_kinematics, forward_kinematics_batch
from warpgait.standard import BODY_NAMES, standing_qpos


@pytest.mark.parametrize("sex", ["male", "female"])
def test_standard_model_follows_de_leva(sex):
    m = standard_human(1.75, 70.0, sex)
    assert m.body_names == list(BODY_NAMES)
    assert m.total_mass == pytest.approx(70.0, rel=1e-9)
    T = table(sex)
    assert m.body("thigh_l").mass == pytest.approx(70.0 * T["thigh"].mass_pct / 100, rel=2e-4)
    assert m.body("trunk").mass == pytest.approx(70.0 * (T["middle_trunk"].mass_pct + T["upper_trunk"].mass_pct) / 100,
                                                 rel=2e-4)
    # the thigh's COM lies at de Leva's fraction of the scaled thigh length below the hip
    L = T["thigh"].length(1.75 / (1.741 if sex == "male" else 1.735))
    assert m.body("thigh_l").com[1] == pytest.approx(-T["thigh"].com_pct / 100 * L)
    # radius of gyration about the long axis
    r = np.sqrt(m.body("thigh_l").inertia[1] / m.body("thigh_l").mass) / L
    assert r == pytest.approx(T["thigh"].r_longitudinal_pct / 100)


def test_standard_model_geometry_and_frames():
    m = standard_human(1.75, 70.0)
    q = standing_qpos(m)
    pos, rot = forward_kinematics(m, q)
    names = m.body_names
    # T-pose: every body frame aligned with the world
    assert np.allclose(rot, np.eye(3))
    # X is the character's left: left limbs at +X
    assert pos[names.index("thigh_l")][0] > 0 > pos[names.index("thigh_r")][0]
    assert pos[names.index("hand_l")][0] > 0.5
    # soles on the ground, height from sole to vertex = 1.75 m
    soles = [pos[i][1] + p[1] for i, b in enumerate(m.bodies) for p in b.contact_points]
    assert min(soles) == pytest.approx(0.0, abs=1e-12)
    head = m.body("head")
    top = pos[names.index("head")][1] + head.shapes[0].pos[1] + head.shapes[0].radius
    assert 1.6 < top < 1.9
    # toes point forward (+Z)
    foot = m.body("foot_l")
    assert foot.contact_points[:, 2].max() > 0.1


def test_json_roundtrip(tmp_path):
    m = standard_human(1.62, 55.0, "female").with_added_mass("trunk", 9.5, [0, 0.2, -0.1])
    p = tmp_path / "m.json"
    m.save_json(p)
    back = Model.load_json(p)
    assert back.body_names == m.body_names
    for a, b in zip(m.bodies, back.bodies):
        assert a.mass == pytest.approx(b.mass)
        np.testing.assert_allclose(a.inertia_matrix(), b.inertia_matrix(), atol=1e-12)
        assert a.joint.type == b.joint.type
        np.testing.assert_allclose(a.joint.lower, b.joint.lower)


def test_added_mass_parallel_axis():
    m = standard_human()
    b0 = m.body("shank_r")
    m2 = m.with_added_mass("shank_r", 2.3, [0.0, -0.35, 0.0])
    b = m2.body("shank_r")
    assert b.mass == pytest.approx(b0.mass + 2.3)
    np.testing.assert_allclose(b.com, (b0.mass * b0.com + 2.3 * np.array([0, -0.35, 0])) / b.mass)
    # inertia about the new COM = old inertia shifted + point mass
    d0, d1 = b0.com - b.com, np.array([0, -0.35, 0]) - b.com
    shift = lambda mass, d: mass * (d @ d * np.eye(3) - np.outer(d, d))  # noqa: E731
    np.testing.assert_allclose(b.inertia_matrix(), b0.inertia_matrix() + shift(b0.mass, d0) + shift(2.3, d1), atol=1e-12)


def _bad(tmp_path, mutate):
    d = standard_human().to_dict()
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize("mutate,message", [
    (lambda d: d["bodies"][3].__setitem__("mass", -1.0), r"bodies\[3\] \(upper_arm_l\)\.mass"),
    (lambda d: d["bodies"][3].__setitem__("mass", 0), r"mass: must be a positive"),
    (lambda d: d["bodies"][5].__setitem__("inertia", [1.0, 0.1, 0.1]), r"triangle inequality"),
    (lambda d: d["bodies"][4].__setitem__("parent", "nope"), r"unknown parent 'nope'"),
    (lambda d: d["bodies"][4]["joint"].__setitem__("type", "slider"), r"unknown joint type 'slider'"),
    (lambda d: (d["bodies"][1].__setitem__("parent", "head")), r"(cycle|listed after)"),
    (lambda d: d["bodies"][2].__setitem__("com", [0, 1]), r"com: expected 3 numbers"),
    (lambda d: d["bodies"][2].__setitem__("mass", "heavy"), r"mass: not a number"),
    (lambda d: d["bodies"][2].__setitem__("name", d["bodies"][1]["name"]), r"duplicate body name"),
    (lambda d: d["bodies"][0]["joint"].__setitem__("type", "ball"), r"root needs a 'free' joint"),
])
def test_bad_model_json_names_the_field(tmp_path, mutate, message):
    p = _bad(tmp_path, mutate)
    with pytest.raises(ModelError, match=message) as e:
        Model.load_json(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_cycle_detected():
    d = standard_human().to_dict()
    d["bodies"][1]["parent"] = "head"  # trunk <- head <- trunk
    with pytest.raises(ModelError, match="cycle"):
        Model.from_dict(d)


def test_invalid_json_reports_line(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"bodies": [\n  {"name": "a",\n  }]}')
    with pytest.raises(ModelError, match=r"line 3"):
        Model.load_json(p)


def test_batched_kinematics_and_retraction_equal_the_per_pose_ones():
    """The inverse kinematics fits every frame at once through forward_kinematics_batch and retract_batch: per pose
    they must be the per-pose functions (to round-off), on a model with ball, hinge and universal joints."""
    from conftest import random_model
    from scipy.spatial.transform import Rotation

    from warpgait.capture.ik import retract, retract_batch

    rng = np.random.default_rng(4)
    for model in (standard_human().in_dfs_order(), random_model(rng, 9)):
        Q = retract_batch(model, np.tile(model.zero_qpos(), (6, 1)), rng.normal(scale=0.4, size=(6, model.nv)))
        D = rng.normal(scale=0.2, size=(6, model.nv))
        D[0] = 0.0  # a zero step (the small-angle branch of the exponential)
        pos, rot = forward_kinematics_batch(model, Q)
        moved = retract_batch(model, Q, D)
        qs, vs = model.q_starts(), model.v_starts()
        for f in range(len(Q)):
            p, R = forward_kinematics(model, Q[f])
            np.testing.assert_allclose(pos[f], p, atol=1e-14)
            np.testing.assert_allclose(rot[f], R, atol=1e-14)
            np.testing.assert_allclose(retract(model, Q[f], D[f]), moved[f], atol=0)
            for i, b in enumerate(model.bodies):  # the retraction: quaternions rotate by exp(δ) in the body frame
                t, q, d = b.joint.type, qs[i], vs[i]
                if t in ("free", "ball"):
                    k = 3 if t == "free" else 0
                    want = Rotation.from_quat(Q[f, q + k:q + k + 4], scalar_first=True) \
                        * Rotation.from_rotvec(D[f, d + k:d + k + 3])
                    got = Rotation.from_quat(moved[f, q + k:q + k + 4], scalar_first=True)
                    assert (want.inv() * got).magnitude() < 1e-12
                    if t == "free":
                        np.testing.assert_allclose(moved[f, q:q + 3], Q[f, q:q + 3] + D[f, d:d + 3], atol=1e-15)
                else:
                    n = b.joint.nv
                    np.testing.assert_allclose(moved[f, q:q + n], Q[f, q:q + n] + D[f, d:d + n], atol=1e-15)
