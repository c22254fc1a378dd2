"""Forward dynamics and trajectories against MuJoCo on the exported MJCF (contacts off)."""

import numpy as np
import pytest

from conftest import MujocoTwin, random_model, random_state
from warpgait import Engine, SimOptions, standard_human, standing_qpos

pytest.importorskip("mujoco")

NO_CONTACT = SimOptions(ground=False, limit_stiffness=0.0, limit_damping=0.0)

# bounds ≈ 10–25× the measured values (docs/engine.md "Verification"): relative qacc error (measured worst 4.1e-12),
# body positions after 0.25 s with Euler (measured ≤ 1.8e-12 m) and with RK4 (measured 1.3e-8 m)
QACC_REL = 1e-10
EULER_POS_M = 2e-11
RK4_POS_M = 1e-7


def test_qacc_matches_mujoco_for_random_models():
    rng = np.random.default_rng(1234)
    worst = 0.0
    for trial in range(60):
        model = random_model(rng, int(rng.integers(2, 14)))
        W = 3  # a few random states per model, all worlds in one batch
        states = [random_state(rng, model) for _ in range(W)]
        qfrc = rng.normal(size=(W, model.nv)) * 5
        xfrc = rng.normal(size=(W, len(model.bodies), 6)) * 3
        eng = Engine(model, NO_CONTACT, device="cpu", worlds=W)
        eng.reset(np.stack([s[0] for s in states]), np.stack([s[1] for s in states]))
        eng.set_generalized_force(qfrc)
        eng.set_body_wrench(xfrc[..., :3], xfrc[..., 3:])
        qacc = eng.forward()
        twin = MujocoTwin(model)
        for w in range(W):
            twin.set(states[w][0], states[w][1], qfrc[w], xfrc[w])
            ref = twin.forward()
            err = np.linalg.norm(qacc[w] - ref) / np.linalg.norm(ref)
            worst = max(worst, err)
            assert err <= QACC_REL, f"model {trial} world {w}: relative qacc error {err:.2e}"
    print(f"worst relative qacc error over 180 random states: {worst:.2e}")


def test_standard_model_qacc_matches_mujoco():
    model = standard_human(1.75, 70.0, "male")
    rng = np.random.default_rng(7)
    q, v = random_state(rng, model)
    eng = Engine(model, NO_CONTACT, device="cpu")
    eng.reset(q, v)
    twin = MujocoTwin(model)
    twin.set(q, v)
    ref = twin.forward()
    err = np.linalg.norm(eng.forward()[0] - ref) / np.linalg.norm(ref)
    print(f"standard model: relative qacc error {err:.2e}")
    assert err <= QACC_REL


def _mujoco_rollout(twin, q, v, steps, every):
    twin.set(q, v)
    twin.mujoco.mj_kinematics(twin.m, twin.d)
    out = [twin.d.xpos[1:].copy()]
    for s in range(1, steps + 1):
        twin.mujoco.mj_step(twin.m, twin.d)
        if s % every == 0:
            twin.mujoco.mj_kinematics(twin.m, twin.d)
            out.append(twin.d.xpos[1:].copy())
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trajectory_matches_mujoco(seed):
    rng = np.random.default_rng(100 + seed)
    model = random_model(rng, 10)
    q, v = random_state(rng, model, vel_scale=0.5)
    dt, record_dt = 1 / 2400, 1 / 240
    eng = Engine(model, SimOptions(dt=dt, ground=False, limit_stiffness=0, limit_damping=0), device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(0.25, record_dt=record_dt)
    twin = MujocoTwin(model, dt=dt)
    ref = _mujoco_rollout(twin, q, v, 600, 10)
    err = np.abs(rec.body_pos[0] - ref).max()
    print(f"seed {seed}: max body position difference {err:.2e} m")
    assert err <= EULER_POS_M, f"max body position difference {err:.2e} m"


def test_standard_model_falling_trajectory_matches_mujoco():
    model = standard_human()
    rng = np.random.default_rng(5)
    q = standing_qpos(model, 0.5)
    v = rng.normal(size=model.nv) * 0.5
    eng = Engine(model, NO_CONTACT, device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(0.25, record_dt=1 / 240)
    twin = MujocoTwin(model)
    ref = _mujoco_rollout(twin, q, v, 600, 10)
    err = np.abs(rec.body_pos[0] - ref).max()
    print(f"standard model falling: max body position difference {err:.2e} m")
    assert err <= EULER_POS_M


def test_rk4_trajectory_matches_mujoco_rk4():
    rng = np.random.default_rng(77)
    model = random_model(rng, 10)
    q, v = random_state(rng, model, vel_scale=0.5)
    dt = 1 / 600
    eng = Engine(model, SimOptions(dt=dt, ground=False, limit_stiffness=0, limit_damping=0, integrator="rk4"),
                 device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(0.25, record_dt=dt * 6)
    ref = _mujoco_rollout(MujocoTwin(model, dt=dt, integrator="RK4"), q, v, 150, 6)
    err = np.abs(rec.body_pos[0] - ref).max()
    print(f"rk4: max body position difference {err:.2e} m")
    assert err <= RK4_POS_M
