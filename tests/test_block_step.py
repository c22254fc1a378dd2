"""The block-per-world schedule (one thread block per world, a lane per body and contact point, the tree's levels in
order, the SIMBICON controller in the same lanes: warpgait.kernels.block_step) against the one-thread-per-world step
it re-schedules. On the CPU the block's
lanes run as Warp's cooperative fibers, so these tests run the same code a GPU runs, lanes, barriers and shared
tiles included; they must agree with the serial step bit for bit (same functions, same summation order)."""

import numpy as np
import pytest

from conftest import random_model, random_state
from warpgait import Engine, OptionError, SimOptions, standard_human, standing_qpos
from warpgait.bench import bench_engine
from warpgait.controller import SwingClearance
from warpgait.kernels.block_step import block_lanes
from warpgait.model import mass_varied_population
from warpgait.walks import canonical_walk, walk_initial_state


def _run(model, schedule, q0, v0, setup, steps, options):
    eng = Engine(model, options, device="cpu", worlds=len(q0), schedule=schedule)
    eng.reset(q0, v0)
    setup(eng)
    for n in steps:  # several launches: the state must carry over between them
        eng.step(n)
    st, scr = eng.state, eng.scratch
    return {"qpos": eng.qpos, "qvel": eng.qvel, "time": eng.time, "anchor": st.contact_anchor.numpy(),
            "active": st.contact_active.numpy(), "impulse": scr.contact_impulse.numpy(),
            "impulse_time": scr.impulse_time.numpy(), "qacc": scr.qacc.numpy(),
            "contact_force": scr.contact_force.numpy()}


def _assert_same_recording(a, b):
    """Every array of two recordings equal (the record kernel's fields: state, poses, COM, torques, contacts,
    controller)."""
    names = [n for n, x in vars(b).items() if isinstance(x, np.ndarray)]
    assert {"qpos", "body_quat", "com_vel", "contact_pos", "contact_force_mean", "time"} <= set(names)
    for name in names:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("n_bodies,seed,wide", [(2, 0, False), (9, 1, False), (20, 2, False), (40, 3, False),
                                                (14, 4, True)])
def test_block_schedule_equals_the_serial_step_on_random_trees(n_bodies, seed, wide):
    """Random trees (ball, hinge, universal joints; limits; 2 contact points a body, many of them in the ground),
    random PD targets and gains, feed-forward forces on every DOF (the root's included) and body wrenches; 40
    bodies (78 contact points) need 96 lanes, three warps a world. The wide tree's levels hold more bodies than a
    32-lane block has groups of six lanes for the ABA's pass 2 (a row of a body's 6×6 algebra a lane), so that
    pass takes several rounds a level."""
    rng = np.random.default_rng(seed)
    model = random_model(rng, n_bodies, contact_points=True, limits=True, wide=wide)
    if wide:
        depth = [0] * n_bodies
        for i, par in enumerate(model.parent_indices):
            depth[i] = 0 if par < 0 else depth[par] + 1
        assert max(np.bincount(depth)) > block_lanes(n_bodies, 2 * (n_bodies - 1)) // 6
    W = 3
    states = [random_state(rng, model, 0.5) for _ in range(W)]
    q0 = np.array([q for q, _ in states])
    q0[:, 1] = rng.uniform(-0.05, 0.1, W)  # roots near the ground: contacts make and break
    v0 = np.array([v for _, v in states])
    kp, kd = rng.uniform(5, 50, (W, model.nv)), rng.uniform(0.5, 5, (W, model.nv))
    target = np.array([random_state(rng, model)[0] for _ in range(W)])
    tau = rng.normal(scale=2.0, size=(W, model.nv))
    force, torque = rng.normal(scale=5.0, size=(W, n_bodies, 3)), rng.normal(scale=1.0, size=(W, n_bodies, 3))

    def setup(eng):
        eng.set_pd(kp, kd, target)
        eng.set_generalized_force(tau)
        eng.set_body_wrench(force, torque)

    opt = SimOptions(dt=1 / 2400, friction=0.3)
    a = _run(model, "world", q0, v0, setup, (1, 150, 49), opt)
    b = _run(model, "block", q0, v0, setup, (1, 150, 49), opt)
    assert np.all(np.isfinite(a["qpos"]))
    touched = np.abs(a["impulse"]).sum(axis=-1) > 0  # points that were in the ground at some step
    assert touched.any() and not touched.all()
    for key in a:
        np.testing.assert_array_equal(b[key], a[key], err_msg=key)
    lanes = block_lanes(n_bodies, 2 * (n_bodies - 1))
    assert lanes % 32 == 0 and lanes >= 2 * (n_bodies - 1) and lanes - 32 < max(n_bodies, 2 * (n_bodies - 1))


def test_block_schedule_records_the_same_standing_walk_state():
    """The standard model from a walking state held by PD, through ``simulate`` (the record kernel between the
    block launches): every recorded field, the force plates' mean forces (the impulses the block step
    accumulates) included, is the serial schedule's."""
    model = standard_human()
    rng = np.random.default_rng(5)
    q0 = np.repeat(standing_qpos(model)[None], 2, axis=0)
    v0 = rng.normal(scale=0.3, size=(2, model.nv))
    recs = []
    for schedule in ("world", "block"):
        eng = Engine(model, SimOptions(), device="cpu", worlds=2, schedule=schedule)
        eng.reset(q0, v0)
        eng.set_pd(600.0, 60.0)
        recs.append(eng.simulate(0.3, record_dt=1 / 60))
    _assert_same_recording(recs[1], recs[0])
    assert recs[0].contact_force_mean[:, 1:, :, 1].sum(axis=-1).min() > 0.5 * model.total_mass * 9.81


def test_block_schedule_walks_the_serial_walk_with_assists_and_falls():
    """SIMBICON in the lanes: the canonical walk with swing-foot clearance and stance-leg gravity compensation on
    five mass-varied worlds, two of them pushed so that they fall (frozen from then on) — recorded motion, torques,
    plate forces, targets, FSM and termination are the serial controller's, bit for bit."""
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    controller.swing_clearance = SwingClearance(0.08, 3000.0, 60.0, 200.0, 0.05, 0.8)
    controller.gravity_compensation = 0.4
    models = mass_varied_population(model, 5, 0.3, seed=3)
    v = np.repeat(v0[None], 5, axis=0)
    v[3, 0] += 5.0  # sideways
    v[4, 2] -= 3.0  # backwards
    out = []
    for schedule in ("world", "block"):
        eng = Engine(models, SimOptions(), controller=controller, schedule=schedule)
        eng.reset(np.repeat(q0[None], 5, axis=0), v)
        out.append((eng.simulate(1.2, record_dt=1 / 48), eng.controller_status()))
    (ra, sa), (rb, sb) = out
    _assert_same_recording(rb, ra)
    assert ra.target.shape[0] == 5 and ra.terminated.shape[0] == 5  # the controller's fields were recorded
    assert sb == sa
    assert sa["terminated"][3:] == ["fall", "fall"] and sa["terminated"][:3] == [None] * 3
    assert min(sa["steps"][:3]) >= 2  # the others walked through foot-contact transitions


def test_block_kernel_compiles_the_assists_in_only_where_a_world_uses_them():
    """An engine none of whose worlds uses the swing-foot clearance force or the stance leg's gravity compensation
    runs the block kernel with them compiled out (every twin fit's); a world without them walks bit for bit the
    same in it as in the kernel with them compiled in (beside a world that uses them)."""
    model = standard_human()
    plain = canonical_walk()
    q0, v0 = walk_initial_state(model, plain)
    assisted = canonical_walk()
    assisted.swing_clearance = SwingClearance(0.08, 3000.0, 60.0, 200.0, 0.05, 0.8)
    supported = canonical_walk()
    supported.gravity_compensation = 0.4
    recs = []
    for second in (plain, assisted, supported):
        eng = Engine([model, model], SimOptions(), controller=[plain, second], schedule="block")
        assert eng.assists == (second is not plain)
        eng.reset(np.repeat(q0[None], 2, axis=0), np.repeat(v0[None], 2, axis=0))
        recs.append(eng.simulate(1.0, record_dt=1 / 48))
    for rec in recs[1:]:
        np.testing.assert_array_equal(rec.qpos[0], recs[0].qpos[0])
        np.testing.assert_array_equal(rec.tau[0], recs[0].tau[0])
        assert not np.array_equal(rec.tau[1], rec.tau[0])  # the assisted world was assisted


def _record_launches(monkeypatch):
    """Every wp.launch from here on, as (module name, kernel key, block_dim keyword or None), in order."""
    import warp as wp

    launches = []
    launch = wp.launch

    def spy(kernel, *args, **kwargs):
        launches.append((kernel.module.name, kernel.key, kwargs.get("block_dim")))
        return launch(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", spy)
    return launches


def test_block_schedule_never_launches_a_kernel_of_the_serial_step_module(monkeypatch):
    """A walking engine on the block schedule (reset, steps, a recorded walk) launches no kernel of
    warpgait.kernels.step: Warp compiles a module whole on its first launch, and that module's one-thread-per-world
    RK4 step with the controller inlined is minutes of NVRTC and ptxas for sm_90 (its controller set-up kernel, once
    in it, made every fresh GPU machine compile it before a fit's first walk)."""
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)  # (settled on the CPU's own schedule, the serial one)
    launches = _record_launches(monkeypatch)
    eng = Engine(model, SimOptions(), controller=controller, schedule="block")
    eng.reset(q0, v0)
    eng.step(3)
    eng.simulate(0.05, record_dt=1 / 48)
    launched = {module for module, _, _ in launches}
    assert "warpgait.kernels.reset" in launched
    assert any("block_step" in name for name in launched)
    assert "warpgait.kernels.step" not in launched, sorted(launched)


def test_world_schedule_launches_the_serial_step_module_at_one_block_size(monkeypatch):
    """On the world schedule the step, record and forward kernels (one Warp module) launch with the engine's one
    block size (Engine.world_block_dim): Warp compiles a module once per block size, so a record kernel at Warp's
    default 256 beside a step kernel at 32 (every GPU batch up to 4,224 worlds) compiled that module twice."""
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    eng = Engine(model, SimOptions(), controller=controller, schedule="world")
    eng.block_dim = 64  # as a GPU's ⌈W / SMs⌉ would be; the CPU ignores it
    launches = _record_launches(monkeypatch)
    eng.reset(q0, v0)
    eng.simulate(0.05, record_dt=1 / 48)
    eng.forward()
    sizes = [(key, block_dim) for module, key, block_dim in launches if module == "warpgait.kernels.step"]
    assert {key for key, _ in sizes} == {"step_kernel", "record_kernel", "forward_kernel"}
    assert {size for _, size in sizes} == {64}, sizes


def test_instrumented_block_kernel_is_the_same_physics():
    """The phase-timing variant (Engine.block_phase_cycles) walks the plain block kernel's walk bit for bit, falls
    and frozen worlds included, and reports one count per phase (the CPU has no multiprocessor clock: zeros)."""
    from warpgait.kernels.block_step import PHASES

    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    models = mass_varied_population(model, 3, 0.3, seed=4)
    v = np.repeat(v0[None], 3, axis=0)
    v[2, 0] += 5.0  # falls sideways inside the run
    engines = []
    for _ in range(2):
        eng = Engine(models, SimOptions(), controller=controller, schedule="block")
        eng.reset(np.repeat(q0[None], 3, axis=0), v)
        engines.append(eng)
    plain, timed = engines
    for _ in range(3):
        plain.step(400)
    cycles = timed.block_phase_cycles(400, launches=3)
    assert list(cycles) == list(PHASES) and all(c == 0.0 for c in cycles.values())
    np.testing.assert_array_equal(timed.qpos, plain.qpos)
    np.testing.assert_array_equal(timed.qvel, plain.qvel)
    assert timed.controller_status() == plain.controller_status()
    assert plain.controller_status()["terminated"][2] == "fall"
    with pytest.raises(OptionError, match="block_phase_cycles: the engine runs schedule 'world'"):
        Engine(model, schedule="world").block_phase_cycles(1)


def test_block_schedule_says_what_it_does_not_do():
    model = standard_human()
    with pytest.raises(OptionError, match="schedule: expected one of auto, world, block, got 'warp'"):
        Engine(model, schedule="warp")
    with pytest.raises(OptionError, match="schedule 'block': the Euler integrator only"):
        Engine(model, SimOptions(integrator="rk4"), schedule="block")


def test_engine_bench_times_both_schedules_on_the_same_physics():
    rows = bench_engine(worlds=(2,), peer=False, seconds_per_case=0.01, schedules=("world", "block"))
    r = rows[0]
    assert r["schedules_max_qpos_diff"] == 0.0
    assert r["warpgait_block_steps_per_s"] > 0 and r["warpgait_world_steps_per_s"] == r["warpgait_world_steps_per_s"]
    assert r["warpgait_min_pelvis_y"] > 0.9  # it stood


def test_a_population_scores_the_same_on_both_schedules():
    """What CMA-ES calls once per generation (warpgait.population.BodyEvaluator): the same losses and terms."""
    from warpgait.loss import LossConfig, Target
    from warpgait.params import BodyParameters
    from warpgait.population import BodyEvaluator

    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    eng = Engine(model.with_added_mass("shank_r", 2.3), SimOptions(), controller=controller)
    eng.reset(q0, v0)
    target = Target.from_recording(eng.simulate(0.6))
    P = BodyParameters(model)
    X = np.clip(P.x0 + np.random.default_rng(0).normal(scale=0.05, size=(3, P.dim)), 0, 1)
    a, b = (BodyEvaluator(P, controller, target, SimOptions(), LossConfig(), schedule=s)(X)
            for s in ("world", "block"))
    np.testing.assert_array_equal(b.loss, a.loss)
    np.testing.assert_array_equal(b.terms, a.terms)
    assert np.ptp(a.loss) > 0


def test_the_identification_config_carries_the_schedule_to_its_evaluators():
    """``[identify] schedule = "block"`` (``warpgait optimize --schedule block``): the fit stages' evaluators run
    the block schedule and score exactly as the default's — here with per-world initial states and replica frame
    weights, as the change search and the bootstrap use them."""
    from warpgait.identify import IdentifyConfig
    from warpgait.initial_state import InitialStateParameters
    from warpgait.params import AddedMassParameters, CombinedParameters
    from warpgait.twin import make_target, truth_model

    cfg = IdentifyConfig.from_dict({"schedule": "block", "duration": 0.5})
    assert cfg.schedule == "block" and IdentifyConfig.from_dict(cfg.to_dict()).schedule == "block"
    assert IdentifyConfig().schedule == "auto"
    with pytest.raises(OptionError, match="config.schedule: expected one of auto, world, block, got 'gpu'"):
        IdentifyConfig.from_dict({"schedule": "gpu"})
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    tgt = make_target(model, truth_model(model, [("forearm_r", 1.5, None)]), controller, q0, v0, cfg)
    P = CombinedParameters(AddedMassParameters(model, ["forearm_r", "trunk"], total_added=1.5),
                           InitialStateParameters(model, tgt.qpos0, tgt.qvel0))
    X = np.random.default_rng(0).random((4, P.dim))
    weights = np.random.default_rng(1).integers(0, 3, (2, tgt.num_frames)).astype(float)
    block = cfg.evaluator(P, controller, tgt, 0.5, frame_weights=weights)
    world = IdentifyConfig.from_dict({"duration": 0.5, "schedule": "world"}).evaluator(P, controller, tgt, 0.5,
                                                                                        frame_weights=weights)
    assert block.schedule == "block" and world.schedule == "world"
    a, b = world(X), block(X)
    np.testing.assert_array_equal(b.loss, a.loss)
    np.testing.assert_array_equal(b.terms, a.terms)


def test_auto_schedule_takes_the_one_measured_faster():
    """"auto" (the default): the one-thread-per-world kernel on the CPU and with RK4; on a GPU the block schedule up
    to 8 worlds per multiprocessor (on the H200 it was 3.9x faster at 20 worlds and 3.7x at 256, and 2.2x slower at
    4,096: bench/results/engine_schedules_tiles_cuda_h200.json)."""
    from types import SimpleNamespace

    from warpgait.engine import resolve_schedule

    h200 = SimpleNamespace(is_cuda=True, sm_count=132)
    cpu = SimpleNamespace(is_cuda=False)
    assert resolve_schedule("auto", h200, 20) == "block" and resolve_schedule("auto", h200, 1056) == "block"
    assert resolve_schedule("auto", h200, 1057) == "world" and resolve_schedule("auto", h200, 4096) == "world"
    assert resolve_schedule("auto", h200, 20, "rk4") == "world"
    assert resolve_schedule("auto", cpu, 20) == "world" and resolve_schedule("block", cpu, 20) == "block"
    assert Engine(standard_human()).schedule == "world"  # this machine's CPU
    with pytest.raises(OptionError, match="schedule: expected one of auto, world, block"):
        resolve_schedule("fast", cpu, 1)


@pytest.mark.parametrize("termination, seconds, expected", [
    ({"max_heading_deviation": 0.3, "leg_crossing": True, "fall_com_fraction": 0.5}, 1.0, {"heading", "leg_crossing"}),
    ({"fall_com_fraction": 0.3}, 1.5, {"body_contact"}),
])
def test_block_schedule_terminates_as_the_serial_step(termination, seconds, expected):
    """The termination checks the block kernel spreads over its lanes (body probes) or takes from the controller
    (the pelvis heading) end the same worlds at the same step for the same reason as the serial step: heading
    deviation and leg crossing, and a body touching the ground."""
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)  # (settled with the default checks)
    for k, val in termination.items():
        setattr(controller.termination, k, val)
    v = np.repeat(v0[None], 6, axis=0)
    v[1, 4] += 3.0  # yaw rate
    v[2, 0] += 2.0  # sideways, both ways
    v[3, 0] -= 2.0
    v[4, 2] += 3.0  # forwards
    v[5, 3] += 4.0  # pitch rate
    out = []
    for schedule in ("world", "block"):
        eng = Engine(model, SimOptions(), worlds=6, controller=controller, schedule=schedule)
        eng.reset(np.repeat(q0[None], 6, axis=0), v)
        out.append((eng.simulate(seconds, record_dt=1 / 48), eng.controller_status()))
    (ra, sa), (rb, sb) = out
    _assert_same_recording(rb, ra)
    assert sb == sa
    assert expected <= set(sa["terminated"])
