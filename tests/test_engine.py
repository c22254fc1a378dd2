"""Engine behaviour: ground contact and standing, batching, recording, options."""

import json

import numpy as np
import pytest

from conftest import random_model, random_state
from warpgait import Engine, OptionError, SimOptions, standard_human, standing_qpos
from warpgait.model import mass_varied_population
from warpgait.recording import Recording


def test_standard_model_stands_five_seconds_with_pd_hold():
    model = standard_human(1.75, 70.0, "male")
    eng = Engine(model, SimOptions(), device="cpu")
    eng.reset(standing_qpos(model))
    eng.set_pd(1000.0, 100.0)
    rec = eng.simulate(5.0)
    y = rec.qpos[0, :, 1]
    assert np.all(np.isfinite(rec.qpos))
    change, settled = np.abs(y - y[0]).max(), np.ptp(y[len(y) // 2:])
    print(f"pelvis height: largest change {change * 1000:.2f} mm, {(y[-1] - y[0]) * 1000:.2f} mm at 5 s, range over "
          f"the last 2.5 s {settled * 1000:.3f} mm; deepest contact {rec.contact_depth[0, -1].max() * 1000:.2f} mm")
    # measured: 1.44 mm largest change, 1.29 mm lower at 5 s, 0.075 mm over the last 2.5 s, heels 1.48 mm deep
    assert change <= 0.002, f"pelvis height changed by {change * 1000:.2f} mm"
    assert 0.001 <= y[0] - y[-1] <= 0.0016 and settled <= 0.0005  # it sinks into the contact springs and stays
    assert rec.contact_depth[0, -1].max() <= 0.002
    # the ground carries the body weight (measured to 6.5e-6)
    assert rec.contact_force[0, -1, :, 1].sum() == pytest.approx(model.total_mass * 9.81, rel=1e-4)


def test_batched_worlds_equal_single_world_runs_exactly():
    base = standard_human()
    rng = np.random.default_rng(0)
    models = mass_varied_population(base, 4, 0.2, seed=rng)
    q0 = standing_qpos(base, 0.02)
    v0 = rng.normal(size=(4, base.nv)) * 0.2
    batch = Engine(models, SimOptions(), device="cpu")
    batch.reset(q0, v0)
    batch.set_pd(800.0, 80.0)
    rec = batch.simulate(0.5)
    for w, m in enumerate(models):
        single = Engine(m, SimOptions(), device="cpu")
        single.reset(q0, v0[w])
        single.set_pd(800.0, 80.0)
        r1 = single.simulate(0.5)
        np.testing.assert_array_equal(rec.qpos[w], r1.qpos[0])
        np.testing.assert_array_equal(rec.contact_force[w], r1.contact_force[0])
    assert not np.array_equal(rec.qpos[0], rec.qpos[1])  # the worlds really differ


def test_recording_layout_and_npz_roundtrip(tmp_path):
    model = standard_human()
    eng = Engine(model, SimOptions(), device="cpu", worlds=2)
    eng.reset(standing_qpos(model))
    eng.set_pd(1000.0, 100.0)
    rec = eng.simulate(0.5, record_dt=1 / 24)
    W, F, B, C = 2, 13, len(model.bodies), 8
    assert rec.qpos.shape == (W, F, model.nq) and rec.qvel.shape == (W, F, model.nv)
    assert rec.body_pos.shape == (W, F, B, 3) and rec.body_quat.shape == (W, F, B, 4)
    assert rec.contact_force.shape == (W, F, C, 3) and rec.com_pos.shape == (W, F, 3)
    np.testing.assert_allclose(rec.time[0], np.arange(F) / 24, atol=1e-9)
    # body 0 pose is the root's qpos
    np.testing.assert_allclose(rec.body_pos[:, :, 0], rec.qpos[:, :, :3], atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(rec.body_quat[:, :, 0] * rec.qpos[:, :, 3:7], -1)), 1, atol=1e-9)
    path = rec.save_npz(tmp_path / "rec.npz")
    back = Recording.load_npz(path)
    np.testing.assert_array_equal(back.qpos, rec.qpos)
    assert back.meta["qpos_names"][:3] == ["pelvis:x", "pelvis:y", "pelvis:z"]


def test_com_recording_matches_host_kinematics():
    from warpgait.kinematics import center_of_mass

    rng = np.random.default_rng(4)
    model = random_model(rng, 7)
    q, v = random_state(rng, model)
    eng = Engine(model, SimOptions(ground=False), device="cpu")
    eng.reset(q, v)
    rec = eng.simulate(0.1, record_dt=0.05)
    for f in range(rec.num_frames):
        np.testing.assert_allclose(rec.com_pos[0, f], center_of_mass(model, rec.qpos[0, f]), atol=1e-10)
    # COM velocity is the derivative of the COM position: semi-implicit Euler moves positions with the
    # end-of-step velocity, so the finite difference over one step equals the velocity at its end
    eng.reset(q, v)
    r2 = eng.simulate(0.002, record_dt=1 / 2400)
    fd = (r2.com_pos[0, 1:] - r2.com_pos[0, :-1]) * 2400
    np.testing.assert_allclose(fd, r2.com_vel[0, 1:], atol=5e-4)


def test_joint_limits_hold_a_hinge():
    model = standard_human()
    q = standing_qpos(model, 0.3)
    eng = Engine(model, SimOptions(ground=False, gravity=(0, 0, 0)), device="cpu")
    i = model.index("shank_l")
    vs = model.v_starts()[i]
    v = np.zeros(model.nv)
    v[vs] = -5.0  # drive the knee into hyper-extension (lower limit 0)
    eng.reset(q, v)
    rec = eng.simulate(1.0, record_dt=0.01)
    knee = rec.qpos[0, :, model.q_starts()[i]]
    assert knee.min() > -0.15 and knee[-1] > -0.05


def _block(mass=10.0):
    """A single free body with 4 contact points 5 cm below its COM (a block resting on its corners)."""
    from warpgait.model import Body, Joint, Model

    corners = np.array([[sx * 0.2, -0.05, sz * 0.2] for sx in (-1, 1) for sz in (-1, 1)])
    return Model("block", [Body("block", None, Joint("free"), mass, np.zeros(3), np.array([0.2, 0.3, 0.2]),
                                contact_points=corners)]).validate()


@pytest.mark.parametrize("friction", [0.8, 0.2])
def test_coulomb_friction_on_a_tilted_ground(friction):
    """Gravity tilted by atan(0.3): a block sticks when μ > 0.3 and otherwise slides with a = g_t − μ·g_n."""
    g_n, g_t = 9.81, 0.3 * 9.81
    block = _block()
    q = block.zero_qpos()
    q[1] = 0.05 - 10.0 * 9.81 / 4 / 1e5  # resting at its static sink
    eng = Engine(block, SimOptions(friction=friction, gravity=(0.0, -g_n, g_t)), device="cpu")
    eng.reset(q)
    rec = eng.simulate(1.0, record_dt=0.05)
    z = rec.qpos[0, :, 2]
    if friction > 0.3:  # only the tangential spring's stretch: measured 0.15 mm
        assert abs(z[-1] - z[0]) < 3e-4, f"block crept {abs(z[-1] - z[0]) * 1000:.2f} mm"
    else:
        # fit z = z0 + a t²/2 over the last half (after the stick spring has let go)
        t = rec.time[0]
        a = np.polyfit(t[10:], z[10:], 2)[0] * 2
        assert a == pytest.approx(g_t - friction * g_n, rel=1e-9)  # measured 1e-13


def test_bad_options_are_rejected():
    model = standard_human()
    with pytest.raises(OptionError, match="dt"):
        Engine(model, SimOptions(dt=-1.0), device="cpu")
    eng = Engine(model, SimOptions(), device="cpu")
    with pytest.raises(OptionError, match="record[-_]dt"):  # the engine names the argument record_dt
        eng.simulate(1.0, record_dt=1 / 2400 * 2.5)
    with pytest.raises(OptionError, match="qpos"):
        eng.reset(np.zeros(model.nq + 1))
    other = standard_human(1.6, 60.0)
    with pytest.raises(OptionError, match="skeleton"):
        Engine([model, other], device="cpu")


def test_repeated_simulations_reuse_buffers_and_agree():
    """A generation allocates nothing: set_inertial writes the model arrays in place and the record buffers of a
    simulation length are reused; results are those of a fresh engine, and a host recording taken earlier is
    not overwritten by the next simulation."""
    from warpgait import Engine, SimOptions, standard_human, standing_qpos

    m = standard_human()
    q0 = standing_qpos(m)
    heavy = m.with_added_mass("trunk", 5.0)

    def run(engine, model):
        inertials = ([b.mass for b in model.bodies], [b.com for b in model.bodies],
                     [b.inertia_matrix() for b in model.bodies])
        engine.set_inertial(*inertials)
        engine.reset(q0)
        engine.set_pd(1000.0, 100.0)
        return engine.simulate_on_device(0.1, 1 / 24)

    e = Engine(m, SimOptions(), worlds=2, device="cpu")
    arrays = (e.model_arrays.body_mass, e.model_arrays.body_com, e.model_arrays.body_inertia)
    first = run(e, m)
    host_first = e.to_recording(first, 1 / 24)
    second = run(e, heavy)
    assert second is first  # the same record buffers
    assert (e.model_arrays.body_mass, e.model_arrays.body_com, e.model_arrays.body_inertia) == arrays
    fresh = Engine(heavy, SimOptions(), worlds=2, device="cpu")
    fresh.reset(q0)
    fresh.set_pd(1000.0, 100.0)
    np.testing.assert_array_equal(second.qpos.numpy(), fresh.simulate_on_device(0.1, 1 / 24).qpos.numpy())
    again = Engine(m, SimOptions(), worlds=2, device="cpu")
    again.reset(q0)
    again.set_pd(1000.0, 100.0)
    np.testing.assert_array_equal(host_first.qpos, again.simulate(0.1, 1 / 24).qpos)


def test_cuda_graph_key_follows_the_launch_arguments():
    """A captured CUDA graph replays its launches with the arguments of its capture, so its cache key is every
    array address and scalar field of the launch's structs: unchanged by in-place writes (set_inertial, reset,
    set_pd: a generation replays its graph), changed by a replaced array or a changed option. On the CPU no graph
    is captured; graphs pause while a lockstep hub's fits share the device from several threads."""
    import threading

    import warp as wp

    import warpgait.engine as engine_module
    from warpgait.engine import _argument_fingerprint, cuda_graphs_paused
    from warpgait.lockstep import Lockstep

    m = standard_human()
    e = Engine(m, SimOptions(), worlds=2, device="cpu")
    key = _argument_fingerprint(e._args() + e._ctrl_args())
    e.set_inertial(e.model_arrays.body_mass.numpy() * 1.1, e.model_arrays.body_com.numpy(),
                   e.model_arrays.body_inertia.numpy())
    e.reset(standing_qpos(m))
    e.set_pd(500.0, 50.0)
    assert _argument_fingerprint(e._args() + e._ctrl_args()) == key
    e.state.qpos = wp.array(e.state.qpos.numpy(), dtype=e.state.qpos.dtype, device="cpu")  # a new array
    assert _argument_fingerprint(e._args() + e._ctrl_args()) != key
    key = _argument_fingerprint(e._args() + e._ctrl_args())
    e.options_struct.dt = e.options_struct.dt * 0.5
    assert _argument_fingerprint(e._args() + e._ctrl_args()) != key
    e.simulate_on_device(0.05, 1 / 24)
    assert e.cuda_graphs and e._graphs == {}  # the CPU issues its launches one by one
    seen = []
    with cuda_graphs_paused():
        with cuda_graphs_paused():
            seen.append(engine_module._graph_pauses)
        seen.append(engine_module._graph_pauses)
    seen.append(engine_module._graph_pauses)
    hub = Lockstep()
    hub.run([lambda: seen.append((threading.current_thread().name, engine_module._graph_pauses))])
    assert seen[:3] == [2, 1, 0] and seen[3] == ("lockstep-0", 1) and engine_module._graph_pauses == 0


def test_failed_cuda_graph_capture_falls_back_to_launches(monkeypatch):
    """A CUDA graph capture that fails (a driver or stream that refuses it) runs nothing; the simulation then issues
    its launches one by one, with the same recording, warns once and does not try again (the capture is forced
    here on the CPU, where it cannot work)."""
    import warp as wp

    m = standard_human()

    def run(engine):
        engine.reset(standing_qpos(m))
        engine.set_pd(1000.0, 100.0)
        return engine.simulate_on_device(0.1, 1 / 24).qpos.numpy().copy()

    plain = run(Engine(m, SimOptions(), worlds=2, device="cpu"))
    e = Engine(m, SimOptions(), worlds=2, device="cpu")
    monkeypatch.setattr(Engine, "_graphs_usable", lambda self: self.cuda_graphs)
    captures = []

    class RefusingCapture:
        def __init__(self, device):
            captures.append(device)

        def __enter__(self):
            raise RuntimeError("stream capture refused")

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(wp, "ScopedCapture", RefusingCapture)
    with pytest.warns(RuntimeWarning, match="CUDA graph capture failed"):
        first = run(e)
    np.testing.assert_array_equal(first, plain)
    assert e.cuda_graphs is False and e._graphs == {}
    np.testing.assert_array_equal(run(e), plain)  # no second try
    assert len(captures) == 1


@pytest.mark.slow
def test_float32_engine_agrees_with_float64(tmp_path):
    """WARPGAIT_PRECISION=float32 builds every kernel in float32 (its own process): standing 1 s and walking 1 s
    agree with float64 to well below the capture's noise (measured 4 s walk: bench/results/precision_cpu.json)."""
    import os
    import subprocess
    import sys

    script = (
        "import numpy as np, sys\n"
        "from warpgait import Engine, SimOptions, standard_human, standing_qpos\n"
        "from warpgait.walks import canonical_walk, walk_initial_state\n"
        "m = standard_human(); q0 = standing_qpos(m)\n"
        "e = Engine(m, SimOptions(), device='cpu'); e.reset(q0); e.set_pd(1000, 100)\n"
        "a = e.simulate(1.0, 1 / 24).qpos[0]\n"
        "c = canonical_walk(); o = SimOptions(dt=1 / 1200); q, v = walk_initial_state(m, c, options=o)\n"
        "w = Engine(m, o, device='cpu', controller=c); w.reset(q, v)\n"
        "b = w.simulate(1.0, 1 / 24).qpos[0]\n"
        "np.savez(sys.argv[1], stand=a.astype(float), walk=b.astype(float))\n")
    out = {}
    for prec in ("float64", "float32"):
        path = tmp_path / f"{prec}.npz"
        subprocess.run([sys.executable, "-c", script, str(path)], check=True, timeout=900,
                       env=dict(os.environ, WARPGAIT_PRECISION=prec))
        out[prec] = np.load(path)
    assert np.abs(out["float64"]["stand"] - out["float32"]["stand"]).max() < 1e-5
    d = np.abs(out["float64"]["walk"] - out["float32"]["walk"])
    assert d[:, :3].max() < 1e-3 and d[:, 7:].max() < 0.02, (d[:, :3].max(), d[:, 7:].max())


def test_precision_setting_is_checked():
    import os
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-c", "import warpgait.kernels.types"], capture_output=True, text=True,
                       env=dict(os.environ, WARPGAIT_PRECISION="float16"))
    assert p.returncode != 0 and "WARPGAIT_PRECISION" in p.stderr
    p = subprocess.run([sys.executable, "-c", "import warpgait.kernels.types"], capture_output=True, text=True,
                       env=dict(os.environ, WARPGAIT_FAST_MATH="maybe"))
    assert p.returncode != 0 and "WARPGAIT_FAST_MATH" in p.stderr
    # through the CLI: one line naming the variable, exit 2 (WARPGAIT_CUDA_OUTPUT: read where Warp starts)
    for var, value in (("WARPGAIT_PRECISION", "float16"), ("WARPGAIT_FAST_MATH", "maybe"), ("WARPGAIT_CUDA_OUTPUT", "elf")):
        p = subprocess.run([sys.executable, "-m", "warpgait.cli", "simulate", "--seconds", "0.1"],
                           capture_output=True, text=True, env=dict(os.environ, **{var: value}))
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-1500:]
        assert len(p.stderr.strip().splitlines()) == 1 and var in p.stderr, p.stderr


def test_fast_math_setting_reaches_every_engine_kernel():
    """WARPGAIT_FAST_MATH=1 sets Warp's fast_math option on the module of every kernel the engine and the loss
    launch (the world kernels, the block kernel, the loss kernels), and on no module without it; the CPU compiler
    ignores the option, so a CPU step is the same either way."""
    import os
    import subprocess
    import sys

    script = (
        "import json, sys\n"
        "import numpy as np\n"
        "from warpgait import Engine, SimOptions, standard_human, standing_qpos\n"
        "from warpgait.kernels import block_step, loss, step\n"
        "kernels = [step.step_kernel, step.record_kernel, loss.loss_integrand_kernel, loss.loss_finalize_kernel,\n"
        "           block_step.make_block_step_kernel(15, 8)]\n"
        "m = standard_human(); e = Engine(m, SimOptions(), device='cpu'); e.reset(standing_qpos(m))\n"
        "e.set_pd(1000, 100); e.step(50)\n"
        "np.save(sys.argv[1], e.state.qpos.numpy())\n"
        "print(json.dumps([bool(k.module.options.get('fast_math')) for k in kernels]))\n")
    qpos = {}
    for flag in ("0", "1"):
        path = f"{os.environ.get('TMPDIR', '/tmp')}/fast_math_{os.getpid()}_{flag}.npy"
        p = subprocess.run([sys.executable, "-c", script, path], capture_output=True, text=True, timeout=600,
                           env=dict(os.environ, WARPGAIT_FAST_MATH=flag))
        assert p.returncode == 0, p.stderr[-2000:]
        assert json.loads(p.stdout.strip().splitlines()[-1]) == [flag == "1"] * 5
        qpos[flag] = np.load(path)
        os.remove(path)
    assert np.array_equal(qpos["0"], qpos["1"])


def test_two_threads_first_walks_in_a_fresh_process():
    """Two threads of a fresh process each settle a walk (their engines' first launches overlap): Warp loads a
    module at its first launch, and two threads loading one module at once crashed Warp's CPU loader (SIGSEGV in 4
    runs of 4 before warpgait.device.launch held first launches under a lock). Both threads' states equal a serial
    run's."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent("""
        import threading, numpy as np
        from warpgait.standard import standard_human
        from warpgait.walks import canonical_walk, walk_initial_state
        model, c = standard_human(), canonical_walk()
        out = [None, None]
        def work(k):
            out[k] = walk_initial_state(model, c, settle=1.0)
        threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
        [t.start() for t in threads]
        [t.join() for t in threads]
        serial = walk_initial_state(model, c, settle=1.0)
        assert all(np.array_equal(o[0], serial[0]) and np.array_equal(o[1], serial[1]) for o in out), out
        print("same")
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("same"), (r.returncode, r.stderr[-2000:])
