"""Conservation laws, with MuJoCo computing momentum and energy of warpgait's recorded states."""

import numpy as np
import pytest

from conftest import MujocoTwin, random_model, random_state
from warpgait import Engine, SimOptions, standard_human, standing_qpos

pytest.importorskip("mujoco")


def _invariants(rec, twin):
    out = [twin.momentum_energy(rec.qpos[0, f], rec.qvel[0, f]) for f in range(rec.num_frames)]
    return (np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([o[2] for o in out]))


def _passive(integrator, gravity, dt=1 / 2400):
    return SimOptions(dt=dt, gravity=gravity, ground=False, limit_stiffness=0, limit_damping=0, integrator=integrator)


@pytest.mark.parametrize("seed", [0, 1])
def test_momentum_conserved_without_gravity_rk4(seed):
    rng = np.random.default_rng(seed)
    model = random_model(rng, 8)
    q, v = random_state(rng, model, vel_scale=1.0)
    eng = Engine(model, _passive("rk4", (0, 0, 0)), device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(2.0, record_dt=0.05)
    P, L, _ = _invariants(rec, MujocoTwin(model, gravity=(0, 0, 0)))
    dP = np.abs(P - P[0]).max() / np.linalg.norm(P[0])
    dL = np.abs(L - L[0]).max() / np.linalg.norm(L[0])
    print(f"rk4 seed {seed}: linear momentum drift {dP:.2e}, angular {dL:.2e}")
    assert dP <= 1e-4 and dL <= 1e-4


def test_momentum_drift_of_euler_is_first_order():
    """Semi-implicit Euler does not conserve momentum exactly: its drift must shrink ~linearly with dt."""
    rng = np.random.default_rng(0)
    model = random_model(rng, 8)
    q, v = random_state(rng, model, vel_scale=1.0)
    drifts = []
    for dt in (1 / 1200, 1 / 2400, 1 / 4800):
        eng = Engine(model, _passive("euler", (0, 0, 0), dt), device="cpu")
        eng.reset(q, v)
        rec = eng.simulate(1.0, record_dt=0.05)
        _, L, _ = _invariants(rec, MujocoTwin(model, gravity=(0, 0, 0)))
        drifts.append(np.abs(L - L[0]).max() / np.linalg.norm(L[0]))
    print("euler angular momentum drift at dt 1/1200, 1/2400, 1/4800:", ", ".join(f"{d:.2e}" for d in drifts))
    assert drifts[2] < drifts[1] < drifts[0]
    assert 1.6 < drifts[0] / drifts[1] < 2.5 and 1.6 < drifts[1] / drifts[2] < 2.5
    assert drifts[1] < 1e-3


@pytest.mark.parametrize("integrator,limit", [("rk4", 1e-5), ("euler", 5e-3)])
def test_energy_conserved_with_gravity(integrator, limit):
    """Total energy (potential from the ground up) drifts ≤ 0.5 % over 2 s at dt 1/2400 (RK4: ≤ 1e-5)."""
    model = standard_human()
    rng = np.random.default_rng(3)
    q = standing_qpos(model, 1.0)
    v = rng.normal(size=model.nv) * 0.5
    eng = Engine(model, _passive(integrator, (0, -9.81, 0)), device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(2.0, record_dt=0.05)
    _, _, E = _invariants(rec, MujocoTwin(model))
    kinetic0 = E[0] - MujocoTwin(model).momentum_energy(q, np.zeros_like(v))[2]
    drift_total = np.abs(E - E[0]).max() / abs(E[0])
    drift_kinetic = np.abs(E - E[0]).max() / kinetic0
    print(f"{integrator}: energy drift {drift_total:.2e} of the total {E[0]:.1f} J, {drift_kinetic:.2e} of the "
          f"initial kinetic {kinetic0:.1f} J")
    assert drift_total <= limit
