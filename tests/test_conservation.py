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
    assert dP <= 1e-7 and dL <= 1e-7  # measured ≤ 3.5e-8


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
    # measured 2.09e-4, 1.04e-4, 5.22e-5: ratios 2.0 and 2.0
    assert 1.8 < drifts[0] / drifts[1] < 2.2 and 1.8 < drifts[1] / drifts[2] < 2.2
    assert drifts[1] <= 2e-4


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_energy_conserved_with_gravity(integrator):
    """Free fall from 1 m with random joint velocities, no ground, 2 s at dt 1/2400. The energy change |ΔE| of
    kinetic + potential is measured against the motion's own energy, the initial kinetic energy K0 (112 J; the
    fall turns a further 15 kJ of potential into kinetic), not against the absolute potential, which depends on
    where zero height is. RK4: |ΔE| ≤ 1e-8·K0 (measured 2.5e-9). Semi-implicit Euler moves positions with the
    end-of-step velocity, so a falling COM lags the exact parabola by g·t·dt/2 and the energy falls by
    m·g²·t·dt/2 (2.81 J after 2 s, 2.5e-2·K0): that is its whole drift here, to within 5e-4·K0 (measured
    1.7e-4·K0, 0.02 J); the rest, the joints' motion, stays bounded."""
    model = standard_human()
    rng = np.random.default_rng(3)
    q = standing_qpos(model, 1.0)
    v = rng.normal(size=model.nv) * 0.5
    dt = 1 / 2400
    eng = Engine(model, _passive(integrator, (0, -9.81, 0), dt), device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(2.0, record_dt=0.05)
    twin = MujocoTwin(model)
    _, _, E = _invariants(rec, twin)
    kinetic0 = E[0] - twin.momentum_energy(q, np.zeros_like(v))[2]
    fall = E[0] - twin.momentum_energy(rec.qpos[0, -1], np.zeros_like(v))[2] - kinetic0
    dE = E - E[0]
    lag = model.total_mass * 9.81 ** 2 * rec.time[0] * dt / 2  # Euler's energy loss of a falling point mass
    drift = np.abs(dE).max() / kinetic0
    beyond_lag = np.abs(dE + lag).max() / kinetic0
    print(f"{integrator}: |ΔE| ≤ {np.abs(dE).max():.3g} J = {drift:.2e} of the initial kinetic {kinetic0:.1f} J "
          f"(potential turned into kinetic {fall:.0f} J); beyond the COM lag m·g²·t·dt/2 ({lag[-1]:.3f} J): "
          f"{beyond_lag:.2e}")
    assert 100 < kinetic0 < 125 and fall > 1e4  # the scales the bounds refer to
    if integrator == "rk4":
        assert drift <= 1e-8
    else:
        assert 0.02 <= drift <= 0.05
        assert beyond_lag <= 5e-4
