"""The exported UsdPhysics model in an independent importer: Newton's (``newton`` + ``newton-usd-schemas``, test-only
dependencies; skipped cleanly when they cannot be imported). It must load with the same bodies, masses and body
positions (forward kinematics), fall freely as a rigid system should, and simulate on the ground."""

import tempfile
from pathlib import Path

import numpy as np
import pytest

newton = pytest.importorskip("newton")
pytest.importorskip("newton_usd_schemas")


@pytest.fixture(scope="module", autouse=True)
def _quick_compile():
    """Newton's collision and XPBD kernels compiled at -O0: a few hundred steps need no optimized code, and their
    compilation at the default level is most of this module's time on a fresh kernel cache."""
    import warp as wp

    level = wp.config.optimization_level
    wp.config.optimization_level = 0
    yield
    wp.config.optimization_level = level


@pytest.fixture(scope="module")
def imported():
    from warpgait.export.usd import export_model_usd
    from warpgait.standard import standard_human

    model = standard_human(1.75, 70.0).in_dfs_order()
    path = Path(tempfile.mkdtemp()) / "standard.usda"
    export_model_usd(model, path, name="standard")
    return model, path


def _builder(path, ground: bool):
    b = newton.ModelBuilder()
    b.add_usd(str(path))
    if ground:
        b.add_ground_plane()
    return b, b.finalize(device="cpu")


def _com(model, state):
    from scipy.spatial.transform import Rotation

    mass, com = model.body_mass.numpy(), model.body_com.numpy()
    q = state.body_q.numpy()
    return (mass[:, None] * (q[:, :3] + Rotation.from_quat(q[:, 3:7]).apply(com))).sum(0) / mass.sum()


def test_newton_loads_the_same_bodies_masses_and_pose(imported):
    from warpgait.kinematics import forward_kinematics

    model, path = imported
    b, nm = _builder(path, ground=False)
    names = [lab.rsplit("/", 1)[-1] for lab in b.body_label]
    assert sorted(names) == sorted(model.body_names)
    order = [model.body_names.index(n) for n in names]  # Newton's body order → warpgait's
    np.testing.assert_allclose(nm.body_mass.numpy(), [model.bodies[i].mass for i in order], rtol=1e-6)
    state = nm.state()
    newton.eval_fk(nm, nm.joint_q, nm.joint_qd, state)
    q = state.body_q.numpy()
    p, _ = forward_kinematics(model, model.zero_qpos())
    # Newton is Z-up: warpgait's (x, y, z) (Y up) is Newton's (x, −z, y) (a +90° turn about X), the root where the
    # USD places it
    mapped = np.stack([p[:, 0], -p[:, 2], p[:, 1]], 1)[order]
    np.testing.assert_allclose(q[:, :3] - q[:1, :3], mapped - mapped[:1], atol=1e-5)


def test_newton_free_fall_and_ground(imported):
    """XPBD without a ground: the COM falls as g (½ g T², to the integrator's O(dt)) and the joints hold the body
    together; on a ground plane: 0.5 s of the unactuated body settling, finite, nothing through the floor."""
    _, path = imported
    _, nm = _builder(path, ground=False)
    s0, s1, ctl = nm.state(), nm.state(), nm.control()
    newton.eval_fk(nm, nm.joint_q, nm.joint_qd, s0)
    c0 = _com(nm, s0)
    q0 = s0.body_q.numpy()
    solver = newton.solvers.SolverXPBD(nm)
    dt, n = 1 / 1200, 240
    for _ in range(n):
        s0.clear_forces()
        solver.step(s0, s1, ctl, None, dt)
        s0, s1 = s1, s0
    dz = _com(nm, s0) - c0
    assert dz[2] == pytest.approx(-0.5 * 9.81 * (n * dt) ** 2, rel=3 / n)
    assert np.abs(dz[:2]).max() < 1e-6
    q = s0.body_q.numpy()
    np.testing.assert_allclose(q[:, :3] - q[:1, :3], q0[:, :3] - q0[:1, :3], atol=2e-3)  # a rigid fall
    _, nm = _builder(path, ground=True)
    s0, s1, ctl = nm.state(), nm.state(), nm.control()
    newton.eval_fk(nm, nm.joint_q, nm.joint_qd, s0)
    solver = newton.solvers.SolverXPBD(nm)
    pipe = newton.CollisionPipeline(nm)
    contacts = pipe.contacts()
    for _ in range(600):
        s0.clear_forces()
        pipe.collide(s0, contacts)
        solver.step(s0, s1, ctl, contacts, dt)
        s0, s1 = s1, s0
    q = s0.body_q.numpy()
    assert np.isfinite(q).all() and q[:, 2].min() > 0.0
