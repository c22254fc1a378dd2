"""Shared test helpers: random articulated models and states, a MuJoCo twin of a model."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.dirname(__file__), "..", ".warp_cache"))

from warpgait.model import Body, Joint, Model  # noqa: E402

SHARED_DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")


def random_unit(rng, n=3):
    v = rng.normal(size=n)
    return v / np.linalg.norm(v)


def random_inertia(rng):
    while True:
        I = rng.uniform(0.005, 0.5, size=3)
        if all(I[k] <= I[(k + 1) % 3] + I[(k + 2) % 3] for k in range(3)):
            return I


def random_model(rng, n_bodies: int, contact_points: bool = False, limits: bool = False, wide: bool = False) -> Model:
    """A random tree: free root; ball, hinge or universal joints; random frames, masses, COMs, inertias. ``wide``:
    every body's parent is the root or the first body (two wide levels)."""
    bodies = [Body("b0", None, Joint("free"), float(rng.uniform(1, 10)), rng.uniform(-0.1, 0.1, 3),
                   random_inertia(rng), random_unit(rng, 4))]
    for i in range(1, n_bodies):
        jt = rng.choice(["ball", "hinge", "universal"])
        j = Joint(str(jt), pos_parent=rng.uniform(-0.3, 0.3, 3), quat_parent=random_unit(rng, 4),
                  pos_child=rng.uniform(-0.1, 0.1, 3))
        if jt == "hinge":
            j.axes = [random_unit(rng)]
        elif jt == "universal":
            a0 = random_unit(rng)
            a1 = random_unit(rng)
            a1 = a1 - 0.5 * np.dot(a1, a0) * a0
            j.axes = [a0, a1 / np.linalg.norm(a1)]
        n = j.nv if jt != "ball" else 0
        j.lower = [-0.5] * n if limits else [-np.inf] * n
        j.upper = [0.5] * n if limits else [np.inf] * n
        parent = f"b{int(rng.integers(0, min(i, 2) if wide else i))}"
        bodies.append(Body(f"b{i}", parent, j, float(rng.uniform(0.2, 8)), rng.uniform(-0.2, 0.2, 3),
                           random_inertia(rng), random_unit(rng, 4),
                           contact_points=rng.uniform(-0.1, 0.1, (2, 3)) if contact_points else np.zeros((0, 3))))
    # depth-first order, the order of the engine's and MuJoCo's coordinates
    return Model("random", bodies).validate().in_dfs_order()


def random_state(rng, model: Model, vel_scale: float = 1.0):
    q = model.zero_qpos()
    qs = model.q_starts()
    for i, b in enumerate(model.bodies):
        t = b.joint.type
        if t == "free":
            q[qs[i]:qs[i] + 3] = rng.uniform(-1, 1, 3)
            q[qs[i] + 3:qs[i] + 7] = random_unit(rng, 4)
        elif t == "ball":
            q[qs[i]:qs[i] + 4] = random_unit(rng, 4)
        else:
            q[qs[i]:qs[i] + b.joint.nv] = rng.uniform(-1.5, 1.5, b.joint.nv)
    return q, rng.normal(size=model.nv) * vel_scale


class MujocoTwin:
    """MuJoCo loaded from warpgait's MJCF export (the independent reference engine)."""

    def __init__(self, model: Model, dt: float = 1 / 2400, gravity=(0, -9.81, 0), contact: bool = False,
                 limits: bool = False, integrator: str = "Euler"):
        mujoco = pytest.importorskip("mujoco")
        from warpgait.export.mjcf import model_to_mjcf

        self.mujoco = mujoco
        self.m = mujoco.MjModel.from_xml_string(model_to_mjcf(model, dt=dt, gravity=gravity, limits=limits))
        if not contact:
            self.m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self.m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        self.m.opt.integrator = {"Euler": mujoco.mjtIntegrator.mjINT_EULER,
                                 "RK4": mujoco.mjtIntegrator.mjINT_RK4}[integrator]
        self.d = mujoco.MjData(self.m)

    def set(self, qpos, qvel, qfrc=None, xfrc=None):
        self.d.qpos[:] = qpos
        self.d.qvel[:] = qvel
        self.d.qfrc_applied[:] = 0 if qfrc is None else qfrc
        self.d.xfrc_applied[:] = 0
        if xfrc is not None:
            self.d.xfrc_applied[1:] = xfrc  # body 0 is MuJoCo's world

    def forward(self):
        self.mujoco.mj_forward(self.m, self.d)
        return self.d.qacc.copy()

    def momentum_energy(self, qpos, qvel):
        """(linear momentum (3,), angular momentum about the world origin (3,), kinetic + potential energy)."""
        mj = self.mujoco
        self.set(qpos, qvel)
        mj.mj_forward(self.m, self.d)
        mj.mj_subtreeVel(self.m, self.d)
        mass = self.m.body_subtreemass[1]
        com = self.d.subtree_com[1]
        P = mass * self.d.subtree_linvel[1]
        L = self.d.subtree_angmom[1] + np.cross(com, P)
        return P, L, float(self.d.energy[0] + self.d.energy[1])


@pytest.fixture(scope="session")
def simulated():
    """The canonical walk of the standard model (1.75 m, 70 kg), 8 s recorded at 120 Hz: (model, recording)."""
    from warpgait import Engine, SimOptions, standard_human
    from warpgait.walks import canonical_walk, walk_initial_state

    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    eng = Engine(model, SimOptions(), controller=controller)
    eng.reset(*walk_initial_state(model, controller))
    return model, eng.simulate(8.0, record_dt=1 / 120)


@pytest.fixture(scope="session")
def walk():
    """Standard model, canonical walk at the identification's dt 1/1200 from its limit-cycle state:
    (model, controller, q0, v0)."""
    from warpgait import standard_human
    from warpgait.engine import SimOptions
    from warpgait.walks import canonical_walk, walk_initial_state

    model = standard_human(1.75, 70.0)
    c = canonical_walk()
    q0, v0 = walk_initial_state(model, c, options=SimOptions(dt=1 / 1200))
    return model, c, q0, v0


def heading_frame(positions, heading, bodies):
    """Body positions (F, B, 3) of ``bodies`` relative to body 0, rotated by −heading (F,) about +Y: the numpy
    references' character frame."""
    d = positions[:, bodies] - positions[:, :1]
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    return np.stack([c * d[..., 0] - s * d[..., 2], d[..., 1], s * d[..., 0] + c * d[..., 2]], -1)


def reference_integral(E, cfg, record_dt):
    """The numpy references' loss from error norms E (F, 9): trapezoid ∫ 1 − exp(−c‖E‖) dt, then W·{x}_H.
    Returns (terms (9,), integrals (9,))."""
    from warpgait.loss import TERMS

    h = np.full(len(E), record_dt)
    h[0] = h[-1] = record_dt / 2
    c = np.array([cfg.scale[t] for t in TERMS])
    integral = (h[:, None] * (1 - np.exp(-c * E))).sum(0)
    W = np.array([cfg.weight[t] for t in TERMS])
    H = np.array([cfg.threshold[t] for t in TERMS])
    return W * np.maximum(integral - H, 0), integral
