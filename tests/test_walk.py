"""The SIMBICON controller and the canonical walk: long walks, pushes, body changes, symmetry, batching."""

import json
import subprocess
import sys

import numpy as np
import pytest

from warpgait import Engine, SimOptions, standard_human
from warpgait.controller import Component, Controller, ControllerError, Gains, State, Trajectory, catmull_rom
from warpgait.engine import Push
from warpgait.gait import steps, walk_summary
from warpgait.model import mass_varied_population, quat_to_matrix
from warpgait.walks import canonical_walk, walk_initial_state


@pytest.fixture(scope="module")
def walk():
    model = standard_human(1.75, 70.0, "male")
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    return model, controller, q0, v0


def _run(models, controller, q0, v0, seconds, pushes=(), record_dt=1 / 24, device="cpu"):
    eng = Engine(models, SimOptions(), device=device, controller=controller)
    eng.reset(q0, v0)
    rec = eng.simulate(seconds, record_dt=record_dt, pushes=pushes)
    return eng, rec


def _assert_walked(rec, worlds=None, label=""):
    for w in range(rec.num_worlds) if worlds is None else worlds:
        s = walk_summary(rec, world=w)
        assert not s["terminated"], f"{label} world {w}: {s['termination_reason']} at {s['termination_time_s']:.2f} s"


def test_canonical_walk_30s(walk):
    model, controller, q0, v0 = walk
    _, rec = _run(model, controller, q0, v0, 30.0)
    s = walk_summary(rec)
    print("30 s walk:", json.dumps(s))
    # measured: 1.197 m/s, 5 s windows 1.195–1.197 m/s, heading drift −1.30°, largest deviation 1.96°, 71 steps
    assert not s["terminated"]
    assert 1.17 <= s["mean_speed_m_s"] <= 1.23
    assert abs(s["heading_drift_deg"]) <= 2.0 and s["max_heading_deviation_deg"] <= 2.5
    assert 69 <= s["steps"] <= 73
    # steady: the speed of each 5 s window stays within 0.03 m/s of the mean
    z = rec.qpos[0, :, 2]
    win = 5 * 24
    for a in range(0, rec.num_frames - win, win):
        v = (z[a + win] - z[a]) / 5.0
        assert abs(v - s["mean_speed_m_s"]) <= 0.03, f"window at {a / 24:.0f} s: {v:.3f} m/s"


@pytest.mark.parametrize("force", [(200.0, 0, 0), (-200.0, 0, 0), (0, 0, 300.0), (0, 0, -300.0)],
                         ids=["lateral_left", "lateral_right", "forward", "backward"])
def test_pushes_every_4s(walk, force):
    model, controller, q0, v0 = walk
    pushes = [Push(t, "trunk", force, 0.2) for t in np.arange(2.0, 20.0, 4.0)]
    _, rec = _run(model, controller, q0, v0, 20.0, pushes=pushes)
    _assert_walked(rec, label=f"push {force}")


@pytest.mark.parametrize("height", [1.55, 1.75, 1.95])
def test_heights_and_masses(height):
    controller = canonical_walk()
    for mass in (50.0, 75.0, 100.0):
        model = standard_human(height, mass)
        q0, v0 = walk_initial_state(model, controller)
        _, rec = _run(model, controller, q0, v0, 20.0)
        _assert_walked(rec, label=f"{height} m {mass} kg")


def test_hung_weights(walk):
    model, controller, q0, v0 = walk
    ankle = model.with_added_mass("shank_r", 2.3, [0.0, -0.38, 0.0])
    vest = model.with_added_mass("trunk", 9.5)
    wrist = model.with_added_mass("forearm_r", 1.5, [-0.24, 0.0, 0.0])
    allthree = ankle.with_added_mass("trunk", 9.5).with_added_mass("forearm_r", 1.5, [-0.24, 0.0, 0.0])
    _, rec = _run([ankle, vest, wrist, allthree], controller, q0, v0, 20.0)
    _assert_walked(rec, label="weights")


def test_twenty_worlds_with_random_segment_masses(walk):
    model, controller, q0, v0 = walk
    models = mass_varied_population(model, 20, 0.2, seed=42)
    _, rec = _run(models, controller, q0, v0, 20.0)
    _assert_walked(rec, label="mass ±20 %")


def test_mirror_symmetry(walk):
    model, controller, q0, v0 = walk
    _, rec = _run(model, controller, q0, v0, 12.0, record_dt=1 / 480)
    st = steps(rec)[2:]
    left = [s for s in st if s["stance"] == "left"]
    right = [s for s in st if s["stance"] == "right"]
    assert len(left) >= 8 and len(right) >= 8
    dl, dr = np.mean([s["duration"] for s in left]), np.mean([s["duration"] for s in right])
    ll, lr = np.mean([s["length"] for s in left]), np.mean([s["length"] for s in right])
    print(f"step durations L {dl:.4f} s R {dr:.4f} s; lengths L {ll:.4f} m R {lr:.4f} m")
    # measured 0.4179 / 0.4191 s (0.3 % apart) and 0.5006 / 0.5007 m (0.02 % apart)
    assert abs(dl - dr) / (0.5 * (dl + dr)) <= 0.01
    assert abs(ll - lr) / (0.5 * (ll + lr)) <= 0.005
    assert 0.41 <= min(dl, dr) and max(dl, dr) <= 0.43 and 0.49 <= min(ll, lr) and max(ll, lr) <= 0.51


def test_batched_controllers_equal_single_runs(walk):
    model, controller, q0, v0 = walk
    variants = []
    for k in range(3):
        c = canonical_walk()
        hip = c.states[0].trajectories[0]
        hip.components[1].feedback.cd *= 1.0 + 0.1 * k
        c.states[0].duration *= 1.0 + 0.05 * k
        c.gains["knee"] = Gains(c.gains["knee"].kp * (1 + 0.1 * k), c.gains["knee"].kd)
        variants.append(c)
    _, batch = _run([model] * 3, variants, q0, v0, 3.0)
    for k, c in enumerate(variants):
        _, single = _run(model, c, q0, v0, 3.0)
        np.testing.assert_array_equal(batch.qpos[k], single.qpos[0])
        np.testing.assert_array_equal(batch.target[k], single.target[0])
    assert not np.array_equal(batch.qpos[0], batch.qpos[2])


def test_recording_has_controller_channels(walk):
    model, controller, q0, v0 = walk
    _, rec = _run(model, controller, q0, v0, 2.0, record_dt=1 / 120)
    assert set(np.unique(rec.stance[0])) == {0, 1}
    assert rec.phase.min() >= 0 and rec.phase.max() <= 1.0 + 1e-9
    assert rec.target.shape == (1, rec.num_frames, len(model.bodies), 4)
    np.testing.assert_allclose(np.linalg.norm(rec.target[0], axis=-1), 1.0, atol=1e-9)
    # the recorded knee target equals the swing-knee spline of the controller at the recorded phase
    knee = controller.states[0].trajectories[1]
    assert knee.joint == "SWING_knee"
    for f in range(0, rec.num_frames, 7):
        body = model.index("shank_r" if rec.stance[0, f] == 0 else "shank_l")
        R = quat_to_matrix(rec.target[0, f, body])
        angle = np.arctan2(R[2, 1], R[1, 1])
        comp = knee.components[0]
        expected = comp.offset + comp.scale * catmull_rom(comp.knots, min(rec.phase[0, f], 1.0))
        assert angle == pytest.approx(expected, abs=1e-9)
    contact = rec.foot_contact[0]
    assert contact.shape == (rec.num_frames, 2) and contact.any(0).all()


def test_termination_freezes_the_world(walk):
    model, controller, q0, v0 = walk
    strong = [Push(1.0, "trunk", (0.0, 0.0, 2500.0), 0.3)]
    eng, rec = _run(model, controller, q0, v0, 4.0, pushes=strong)
    s = walk_summary(rec)
    assert s["terminated"] and s["termination_reason"] in ("fall", "body_contact")
    assert 1.0 < s["termination_time_s"] < 3.0
    last = rec.qpos[0, -1]
    np.testing.assert_array_equal(rec.qpos[0, -5], last)  # frozen


def test_controller_roundtrip_json_and_toml(tmp_path):
    c = canonical_walk()
    p = c.save(tmp_path / "walk.json")
    back = Controller.load(p)
    assert back.to_dict() == c.to_dict()
    toml = tmp_path / "c.toml"
    toml.write_text('''
name = "stand"
[gains.root]
kp = 3000.0
kd = 300.0
[[states]]
name = "hold"
duration = 1.0
transition = "time"
[[states.trajectories]]
joint = "STANCE_knee"
[[states.trajectories.components]]
axis = [1.0, 0.0, 0.0]
knots = [[0.0, 0.1], [1.0, 0.2]]
''')
    c2 = Controller.load(toml)
    assert c2.states[0].trajectories[0].components[0].knots == [[0.0, 0.1], [1.0, 0.2]]


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d["states"][0].__setitem__("duration", -1), "states[0] (step).duration"),
    (lambda d: d["states"][0].__setitem__("stance", "sideways"), "states[0] (step).stance"),
    (lambda d: d["states"][0]["trajectories"][1]["components"][0].__setitem__("knots", [[0.5, 1], [0.2, 1]]),
     "phases must increase"),
    (lambda d: d["states"][0]["trajectories"][1]["components"][0].__setitem__("knots", [[1.5, 1]]),
     "phases, not seconds"),
    (lambda d: d["states"][0]["trajectories"][0].__setitem__("joint", "SWING_tail"), "SWING_tail"),
    (lambda d: d["gains"].__setitem__("knee", {"kp": "stiff", "kd": 1}), "gains.knee.kp"),
    (lambda d: d["gains"].pop("root"), "gains.root"),
    (lambda d: d["states"][0].__setitem__("colour", "red"), "unknown field(s): colour"),
])
def test_malformed_controller_one_line(tmp_path, mutate, needle):
    d = canonical_walk().to_dict()
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    r = subprocess.run([sys.executable, "-m", "warpgait.cli", "simulate", "--controller", str(p), "--seconds", "0.1",
                        "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_unknown_joint_in_direct_api():
    c = Controller("x", [State("s", 1.0, trajectories=[Trajectory("elbow_x", [Component([1, 0, 0], [[0, 0]])])])],
                   {"root": Gains(1, 1)})
    with pytest.raises(ControllerError, match="elbow_x"):
        Engine(standard_human(), controller=c)


def test_cli_walk_with_population_and_push(tmp_path):
    out = tmp_path / "walk"
    r = subprocess.run([sys.executable, "-m", "warpgait.cli", "simulate", "--controller", "walk", "--seconds", "4",
                        "--push", "2,trunk,0,0,250,0.2", "--population", "3", "--vary-mass", "0.1", "--seed", "1",
                        "--add-mass", "trunk=9.5", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert len(s["per_world"]) == 3 and s["terminated_worlds"] == 0
    for w in s["per_world"]:
        assert w["steps"] >= 6 and 0.7 < w["mean_speed_m_s"] < 1.6 and abs(w["heading_drift_deg"]) < 10
    assert len({round(w["mass_kg"], 3) for w in s["per_world"]}) == 3
    for f in ("recording.npz", "motion.usda", "population.usda", "controller.json"):
        assert (out / f).exists()


def test_recording_does_not_change_the_motion(walk):
    """Recording is read-only: the same walk recorded every 1/24 s and every 1/240 s is identical."""
    model, controller, q0, v0 = walk
    _, coarse = _run(model, controller, q0, v0, 2.0, record_dt=1 / 24)
    _, fine = _run(model, controller, q0, v0, 2.0, record_dt=1 / 240)
    np.testing.assert_array_equal(coarse.qpos[0], fine.qpos[0, ::10])
