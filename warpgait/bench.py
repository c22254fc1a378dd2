"""Benchmarks: warpgait against a peer measured in the same process (never timed assertions in tests).

``engine``: the standard model standing on the ground with a joint-space PD hold at dt = 1/2400 s.
warpgait advances N worlds per kernel launch; the peer is MuJoCo C (``mj_step`` with ``nstep``, one thread)
on the exported MJCF, N ``MjData`` stepped one after another, with the same PD done inside MuJoCo as joint
springs (``jnt_stiffness`` = KP toward ``qpos_spring`` = the initial pose, ``dof_damping`` = KD; ball joints
included) and MuJoCo's own soft contacts on the same contact points. Both integrate with (semi-implicit)
Euler; MuJoCo's Euler integrates the joint damping implicitly, warpgait the whole spring-damper.

``walk``: the canonical SIMBICON walk on the standard model (ground contact, dt = 1/2400 s) from its mid-stride
initial state. Peer: MuJoCo C stepping the exported MJCF from the same state with a joint-space PD controller
written in Python — every step, for every world, the stiffness part τ = kp·(q_target ⊖ q) on every non-root DOF
(ball joints through the quaternion difference) is computed in Python and written to ``qfrc_applied``, then one
``mj_step`` (world after world, each for the whole window); the damping part −kd·q̇ is MuJoCo's joint damping
(``dof_damping`` = kd), which MuJoCo's Euler integrates implicitly, as warpgait integrates its PD. Gains are the
walk's per-joint gains, targets warpgait's recorded desired pose of the same walk at the same simulated time.
This is the cost of "a SIMBICON-like PD controller in Python around MuJoCo"; the peer has no balance feedback,
so it is a cost comparison over a short window (≤ 0.5 s simulated), not a walking one. (Computing −kd·q̇
explicitly in Python as well diverges: at the ankle's second axis kd·dt = 16 N·m·s/rad × 1/2400 s = 0.0067 kg·m²
exceeds twice that DOF's inertia, 0.0015–0.0019 kg·m² (explicit Euler's stability limit); MuJoCo warns (BADQACC
at DOF 34/35 after 0.013 s) and resets the world again and again — ``explicit_damping=True`` of
:func:`_mujoco_walk_rate` reproduces that.)

Peer validity: after every peer run the bench checks that MuJoCo ran the benchmark's physics — no MuJoCo
warnings (``d.warning[mjWARN_BADQACC]`` etc., and no warning message; MuJoCo's messages are captured, never
written to ``MUJOCO_LOG.TXT``), no reset (every world's clock at the expected time; MuJoCo resets a world whose
accelerations blow up), a finite state, the final pelvis height within 0.7–1.3 × the initial one and a contact
count within [required, number of contact points] (standing: every contact point; walking: at least one). Each
row carries the result (``mujoco_valid``, ``mujoco_warnings``, ``mujoco_reset_worlds``,
``mujoco_final_pelvis_y_min/max``, ``mujoco_contacts_min/max``, ``mujoco_problems``); an invalid peer raises
:class:`PeerInvalid` (the CLI: one error line, exit status 1, after the table and the JSON are written).
Reported: world-steps per second of each and their ratio.
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import sys
import time

import numpy as np

from .device import kernel_build
from .errors import OptionError, WarpgaitError

DT = 1.0 / 2400.0
#: the final pelvis height must lie within these fractions of the initial one
PELVIS_RANGE = (0.7, 1.3)
#: the walk peer's window is at most this many steps (0.5 s): it has no balance feedback
WALK_PEER_MAX_STEPS = 1200


class PeerInvalid(WarpgaitError):
    """The MuJoCo peer did not run the benchmark's physics (warnings, resets or an insane final state).
    ``rows``: the benchmark's rows measured so far (the failing one last)."""

    def __init__(self, message: str, rows=None):
        super().__init__(message)
        self.rows = list(rows or [])


@contextlib.contextmanager
def _captured_mujoco_warnings():
    """Collect MuJoCo's warning messages in a list (instead of its default: print and append to
    ``MUJOCO_LOG.TXT`` in the working directory); the previous handler is restored afterwards."""
    import mujoco

    messages = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def _peer_model(model, dt=DT):
    import mujoco

    from .export.mjcf import model_to_mjcf

    return mujoco.MjModel.from_xml_string(model_to_mjcf(model, dt=dt))


def _contact_point_count(model) -> int:
    return int(sum(len(np.asarray(b.contact_points).reshape(-1, 3)) for b in model.bodies))


def peer_validity(m, datas, expected_time: float, pelvis0: float, contact_points: int, min_contacts: int,
                  messages=()) -> dict:
    """Whether the MuJoCo worlds ``datas`` (of model ``m``) ran the benchmark's physics: see the module
    docstring. Returns the row fields (``mujoco_valid``, ..., ``mujoco_problems``: one line per failed check)."""
    import mujoco

    names = [w.name.removeprefix("mjWARN_") for w in mujoco.mjtWarning.__members__.values()
             if w != mujoco.mjtWarning.mjNWARNING]
    warnings = {name: int(sum(d.warning[getattr(mujoco.mjtWarning, "mjWARN_" + name)].number for d in datas))
                for name in names}
    times = np.array([d.time for d in datas])
    reset = int(np.sum(np.abs(times - expected_time) > 0.5 * m.opt.timestep))
    finite = bool(all(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) for d in datas))
    y = np.array([d.qpos[1] for d in datas])
    ncon = np.array([d.ncon for d in datas])
    problems = []
    bad = {k: v for k, v in warnings.items() if v}
    if bad:
        problems.append("MuJoCo warnings " + ", ".join(f"{k} ×{v}" for k, v in bad.items()))
    if messages:
        problems.append(f"{len(messages)} MuJoCo warning message(s), first: {messages[0]!r}")
    if reset:
        problems.append(f"{reset} of {len(datas)} world(s) reset by MuJoCo (clock {times.min():.4f} s, "
                        f"expected {expected_time:.4f} s)")
    if not finite:
        problems.append("non-finite state")
    lo, hi = PELVIS_RANGE[0] * pelvis0, PELVIS_RANGE[1] * pelvis0
    if not (np.all(y >= lo) and np.all(y <= hi)):
        problems.append(f"final pelvis height {np.nanmin(y):.3f}–{np.nanmax(y):.3f} m outside [{lo:.3f}, {hi:.3f}] m "
                        f"({PELVIS_RANGE[0]}–{PELVIS_RANGE[1]} × the initial {pelvis0:.3f} m)")
    if not (np.all(ncon >= min_contacts) and np.all(ncon <= contact_points)):
        problems.append(f"final contact count {ncon.min()}–{ncon.max()} outside [{min_contacts}, {contact_points}]")
    return {"mujoco_valid": not problems, "mujoco_warnings": warnings, "mujoco_warning_messages": list(messages[:5]),
            "mujoco_reset_worlds": reset, "mujoco_final_time_s": float(times.min()),
            "mujoco_expected_time_s": float(expected_time), "mujoco_final_pelvis_y_min": float(np.nanmin(y)),
            "mujoco_final_pelvis_y_max": float(np.nanmax(y)), "mujoco_initial_pelvis_y": float(pelvis0),
            "mujoco_contacts_min": int(ncon.min()), "mujoco_contacts_max": int(ncon.max()),
            "mujoco_contact_points": contact_points, "mujoco_min_contacts_required": min_contacts,
            "mujoco_problems": problems}


def _warpgait_contacts(model, qpos) -> np.ndarray:
    """Contact points at or below the ground (y ≤ 0) per world of ``qpos`` (W, nq)."""
    from .kinematics import forward_kinematics

    model = model.in_dfs_order()
    out = []
    for q in np.atleast_2d(qpos):
        pos, rot = forward_kinematics(model, q)
        out.append(sum(int((pos[i] + rot[i] @ p)[1] <= 0.0) for i, b in enumerate(model.bodies)
                       for p in np.asarray(b.contact_points).reshape(-1, 3)))
    return np.array(out)


def _check_rows(rows, name):
    r = rows[-1]
    if not r.get("mujoco_valid", True):
        raise PeerInvalid(f"bench {name}: MuJoCo peer invalid at {r['worlds']} world(s): "
                          + "; ".join(r["mujoco_problems"]), rows)
    if not r.get("mjwarp_valid", True):
        raise PeerInvalid(f"bench {name}: MJWarp peer invalid at {r['worlds']} world(s): "
                          + "; ".join(r["mjwarp_problems"]), rows)


def _warpgait_rate(model, q0, n_worlds, steps, device, kp, kd, schedule="auto"):
    """(world-steps per second, final-state fields, final qpos (W, nq)) of the standing PD workload."""
    from .device import init_warp
    from .engine import Engine, SimOptions

    wp = init_warp()

    eng = Engine(model, SimOptions(dt=DT), device=device, worlds=n_worlds, schedule=schedule)
    eng.reset(q0)
    eng.set_pd(kp, kd)
    eng.step(10)  # compile / warm up
    wp.synchronize_device(eng.device)
    t = time.perf_counter()
    eng.step(steps)
    wp.synchronize_device(eng.device)
    elapsed = time.perf_counter() - t
    q = eng.qpos
    return n_worlds * steps / elapsed, dict(_warpgait_state(model, q), warpgait_schedule=eng.schedule), q


def _warpgait_state(model, q) -> dict:
    """warpgait's final state in the same terms as the peer's (finite, pelvis height, contact points down)."""
    ok = bool(np.all(np.isfinite(q)))
    c = _warpgait_contacts(model, q) if ok else np.array([-1])
    return {"warpgait_finite": ok, "warpgait_min_pelvis_y": float(q[:, 1].min()),
            "warpgait_max_pelvis_y": float(q[:, 1].max()), "warpgait_contacts_min": int(c.min()),
            "warpgait_contacts_max": int(c.max())}


def standing_peer_model(model, q0, kp, kd, dt=DT):
    """The peers' MjModel of the engine benchmark's workload: ``model``'s MJCF with every joint but the free root
    held at ``q0`` by MuJoCo's own joint springs (kp [N·m/rad]) and dampers (kd [N·m·s/rad]), integrated
    implicitly as warpgait's are."""
    import mujoco

    m = _peer_model(model, dt)
    m.qpos_spring[:] = q0
    m.jnt_stiffness[:] = kp
    m.dof_damping[:] = kd
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            m.jnt_stiffness[j] = 0
            m.dof_damping[m.jnt_dofadr[j]:m.jnt_dofadr[j] + 6] = 0
    return m


def _mujoco_rate(model, q0, n_worlds, steps, kp, kd, dt=DT):
    """MuJoCo C peer of the engine benchmark: (world-steps per second, validity fields)."""
    import mujoco

    m = standing_peer_model(model, q0, kp, kd, dt)
    warm = 10
    with _captured_mujoco_warnings() as messages:
        datas = []
        for _ in range(n_worlds):
            d = mujoco.MjData(m)
            d.qpos[:] = q0
            mujoco.mj_step(m, d, nstep=warm)
            datas.append(d)
        t = time.perf_counter()
        for d in datas:
            mujoco.mj_step(m, d, nstep=steps)
        elapsed = time.perf_counter() - t
    n_points = _contact_point_count(model)
    valid = peer_validity(m, datas, (warm + steps) * m.opt.timestep, float(q0[1]), n_points, n_points, messages)
    return n_worlds * steps / elapsed, valid


def bench_engine(worlds=(1, 20, 256), device="cpu", kp=1000.0, kd=100.0, seconds_per_case=2.0, peer=True,
                 check_peer=True, peer_dt=DT, on_row=None, repeat=1, mjwarp=False, mjwarp_steps=None,
                 schedules=("auto",)):
    """Rows of the engine benchmark per world count. ``repeat``: each case is run that many times, warpgait and
    the peer alternately, and each side's best rate is reported (all of them in ``*_runs``; on a busy machine
    the best is the least disturbed). ``peer_dt``: the MuJoCo peer's step (the benchmark's is 1/2400 s;
    anything else is not the same physics — for tests of the validity check). ``mjwarp``: MJWarp on ``device`` as a
    second peer (:mod:`warpgait.bench_mjwarp`; ``mjwarp_steps`` steps per case, default warpgait's). Raises
    :class:`PeerInvalid` when ``check_peer`` and a peer run is not valid. ``schedules``: the engine's kernel
    schedules to time (:class:`~warpgait.engine.Engine`); the row's ``warpgait_*`` fields are the first one's, and
    with several each gets ``warpgait_<schedule>_steps_per_s`` and its ratios, and ``schedules_max_qpos_diff`` says
    how far their final states are apart (the same physics: ~0)."""
    from .standard import standard_human, standing_qpos

    if not schedules:
        raise OptionError("--schedule: at least one schedule")

    model = standard_human()
    q0 = standing_qpos(model)
    rows = []
    for n in worlds:
        # size the run so each case takes roughly seconds_per_case on a ~200k world-steps/s engine
        steps = int(max(240, min(24000, seconds_per_case * 2.0e5 / n)))
        if device != "cpu":
            steps = 2400
        msteps = int(max(240, min(24000, seconds_per_case * 3.0e4 / n)))
        runs, mruns, valid = [], [], None
        by_schedule = {s: [] for s in schedules}
        final_q = {}
        for _ in range(max(1, repeat)):
            for s in schedules:
                rate, s_state, final_q[s] = _warpgait_rate(model, q0, n, steps, device, kp, kd, schedule=s)
                by_schedule[s].append(rate)
                if s == schedules[0]:
                    state = s_state
            runs = by_schedule[schedules[0]]
            if peer:
                mrate, valid = _mujoco_rate(model, q0, n, msteps, kp, kd, dt=peer_dt)
                mruns.append(mrate)
                if not valid["mujoco_valid"]:
                    break
        row = {"worlds": n, "steps": steps, "schedule": schedules[0], "warpgait_world_steps_per_s": max(runs),
               **state, "warpgait_runs": runs, **kernel_build()}
        if len(schedules) > 1:
            for s in schedules:
                row[f"warpgait_{s}_steps_per_s"] = max(by_schedule[s])
                row[f"warpgait_{s}_runs"] = by_schedule[s]
            row["schedules_max_qpos_diff"] = float(max(np.abs(final_q[s] - final_q[schedules[0]]).max()
                                                       for s in schedules))
        if peer:
            row.update(mujoco_world_steps_per_s=max(mruns), mujoco_steps=msteps, mujoco_runs=mruns,
                       ratio=max(runs) / max(mruns), **valid)
            if len(schedules) > 1:
                for s in schedules:
                    row[f"ratio_{s}"] = max(by_schedule[s]) / max(mruns)
        if mjwarp:
            from .bench_mjwarp import mjwarp_rate

            wsteps = mjwarp_steps or steps
            wruns = []
            for _ in range(max(1, repeat)):
                wrate, wvalid = mjwarp_rate(model, q0, n, wsteps, kp, kd, device, peer_dt, PELVIS_RANGE)
                wruns.append(wrate)
            row.update(mjwarp_world_steps_per_s=max(wruns), mjwarp_steps=wsteps, mjwarp_runs=wruns,
                       ratio_mjwarp=max(runs) / max(wruns), **wvalid)
            if len(schedules) > 1:
                for s in schedules:
                    row[f"ratio_mjwarp_{s}"] = max(by_schedule[s]) / max(wruns)
        rows.append(row)
        if on_row:
            on_row(rows)
        if check_peer:
            _check_rows(rows, "engine")
    return rows


def _mujoco_walk_rate(model, q0, v0, targets, kp, kd, n_worlds, steps, dt=DT, explicit_damping=False):
    """MuJoCo C + Python PD peer of the walk benchmark: (world-steps per second, validity fields).
    ``targets`` (F, nq): desired poses every 1/240 s. ``explicit_damping``: compute −kd·q̇ in Python too
    (diverges at this step: for the validity check's tests)."""
    import mujoco

    m = _peer_model(model, dt)
    if not explicit_damping:
        m.dof_damping[:] = kd  # MuJoCo's Euler integrates joint damping implicitly
    # per-DOF description of the joints: (qpos address, dof address, type)
    ball = mujoco.mjtJoint.mjJNT_BALL
    joints = [(int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), m.jnt_type[j] == ball) for j in range(m.njnt)
              if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE]
    frame_rate = 240.0
    err = np.zeros(3)
    tau = np.zeros(m.nv)

    # warpgait's desired pose at each step's simulated time (the recording's frame at or before it)
    frame = [min(int(s * dt * frame_rate + 1e-9), len(targets) - 1) for s in range(steps)]

    def advance(datas, steps):
        # world after world (each MjData stays in cache); the worlds are independent, as in warpgait
        for d in datas:
            q = d.qpos
            for s in range(steps):
                target = targets[frame[s]]
                if explicit_damping:
                    qd = d.qvel
                    for qa, da, is_ball in joints:
                        if is_ball:
                            mujoco.mju_subQuat(err, target[qa:qa + 4], q[qa:qa + 4])
                            tau[da:da + 3] = kp[da:da + 3] * err - kd[da:da + 3] * qd[da:da + 3]
                        else:
                            tau[da] = kp[da] * (target[qa] - q[qa]) - kd[da] * qd[da]
                else:
                    for qa, da, is_ball in joints:
                        if is_ball:
                            mujoco.mju_subQuat(err, target[qa:qa + 4], q[qa:qa + 4])
                            tau[da:da + 3] = kp[da:da + 3] * err
                        else:
                            tau[da] = kp[da] * (target[qa] - q[qa])
                d.qfrc_applied[:] = tau
                mujoco.mj_step(m, d)

    def start():
        d = mujoco.MjData(m)
        d.qpos[:] = q0
        d.qvel[:] = v0
        return d

    with _captured_mujoco_warnings() as messages:
        advance([start()], min(24, steps))  # warm up on a world that is thrown away
        datas = [start() for _ in range(n_worlds)]
        t = time.perf_counter()
        advance(datas, steps)
        elapsed = time.perf_counter() - t
    valid = peer_validity(m, datas, steps * m.opt.timestep, float(q0[1]), _contact_point_count(model), 1, messages)
    return n_worlds * steps / elapsed, valid


def bench_walk(worlds=(1, 20, 256), device="cpu", peer=True, seconds=2.0, initial_state=None, check_peer=True,
               on_row=None, peer_explicit_damping=False, repeat=1):
    """Rows of the walk benchmark per world count (``seconds`` simulated per case; ``repeat`` as in
    :func:`bench_engine`). Raises :class:`PeerInvalid` when ``check_peer`` and a peer run is not valid
    (``peer_explicit_damping``: the diverging explicit-damping peer, for tests of that check)."""
    from .device import init_warp
    from .engine import Engine, SimOptions
    from .standard import standard_human
    from .walks import canonical_walk, walk_initial_state

    wp = init_warp()
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = initial_state if initial_state is not None else walk_initial_state(model, controller, device=device)
    steps = max(1, round(seconds / DT))
    rows = []
    targets = kp = kd = None
    for n in worlds:
        eng = Engine(model, SimOptions(dt=DT), device=device, worlds=n, controller=controller)
        eng.reset(q0, v0)
        eng.step(1)
        wp.synchronize_device(eng.device)
        msteps = min(WALK_PEER_MAX_STEPS, max(240, 5 * steps // n))  # ≥ ~1 s of peer time from 20 worlds on
        if peer and targets is None:
            targets, kp, kd = _walk_targets(model, controller, q0, v0, WALK_PEER_MAX_STEPS * DT)
        runs, mruns, valid = [], [], None
        for _ in range(max(1, repeat)):
            eng.reset(q0, v0)
            t = time.perf_counter()
            eng.step(steps)
            wp.synchronize_device(eng.device)
            runs.append(n * steps / (time.perf_counter() - t))
            if peer:
                mrate, valid = _mujoco_walk_rate(model, q0, v0, targets, kp, kd, n, msteps,
                                                 explicit_damping=peer_explicit_damping)
                mruns.append(mrate)
                if not valid["mujoco_valid"]:
                    break
        status = eng.controller_status()
        row = {"worlds": n, "steps": steps, "warpgait_world_steps_per_s": max(runs),
               "warpgait_terminated": sum(1 for r in status["terminated"] if r), **_warpgait_state(model, eng.qpos),
               "warpgait_runs": runs, **kernel_build()}
        if peer:
            row.update(mujoco_world_steps_per_s=max(mruns), mujoco_steps=msteps, mujoco_runs=mruns,
                       ratio=max(runs) / max(mruns), **valid)
        rows.append(row)
        if on_row:
            on_row(rows)
        if check_peer:
            _check_rows(rows, "walk")
    return rows


def _walk_targets(model, controller, q0, v0, seconds):
    """Desired poses (F, nq) of the canonical walk in MuJoCo's qpos layout, and per-DOF gains (nv,)."""
    from .engine import Engine
    from .model import quat_to_matrix

    eng = Engine(model, controller=controller)
    eng.reset(q0, v0)
    rec = eng.simulate(seconds, record_dt=1 / 240)
    qs, vs = model.q_starts(), model.v_starts()
    targets = rec.qpos[0].copy()
    kp = np.zeros(model.nv)
    kd = np.zeros(model.nv)
    for i, b in enumerate(model.bodies):
        if i == 0:
            continue
        g = controller.gains_for(model.joint_names[i])
        if g is not None:
            kp[vs[i]:vs[i] + b.joint.nv] = g.kp
            kd[vs[i]:vs[i] + b.joint.nv] = g.kd
        for f in range(rec.num_frames):
            qd = rec.target[0, f, i]
            if b.joint.type == "ball":
                targets[f, qs[i]:qs[i] + 4] = qd
            else:
                R = quat_to_matrix(qd)
                # angle about each joint axis of the desired rotation (small-angle projection)
                rv = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) * 0.5
                for k, a in enumerate(b.joint.axes):
                    targets[f, qs[i] + k] = float(np.dot(rv, a))
    return targets, kp, kd


def bench_generation(worlds=(20,), device="cpu", duration=4.0, dt=1.0 / 1200.0, single_max=20, on_row=None,
                     loss: str = "default", mjwarp: bool = False, mjwarp_steps: int | None = None,
                     schedules=("auto",)):
    """One CMA-ES generation (ask → batched evaluation → tell) of a full fit (every body's mass and 3 inertias)
    on a twin target, per population size; and the same candidates evaluated one at a time through the same engine
    (a one-world engine, ``single_max`` candidates timed, the rest extrapolated). ``loss``: ``"default"`` (the
    identification's), ``"report"`` or ``"warpgait"``. ``mjwarp``: MJWarp's time for the same number of worlds and
    steps (λ worlds × duration/dt steps) of the engine bench's standing PD workload (it has no SIMBICON controller),
    from ``mjwarp_steps`` timed steps (default all of them), as ``mjwarp_s_per_generation``. ``schedules``: the
    engine's kernel schedules to time on the same candidates (the row's ``generation_s`` is the first one's; with
    several, ``generation_s_<schedule>`` each and ``schedules_max_loss_diff``, how far their losses are apart).
    The CMA-ES is the fit's own (:func:`warpgait.optimize.cma_strategy`); ``ask_tell_s`` its share of the
    generation."""
    from .device import init_warp
    from .engine import Engine, SimOptions, resolve_schedule
    from .loss import LossConfig, Target
    from .optimize import CMAConfig, cma_strategy
    from .params import BodyParameters
    from .population import BodyEvaluator
    from .standard import standard_human
    from .walks import canonical_walk, walk_initial_state

    init_warp()
    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    opt = SimOptions(dt=dt)
    q0, v0 = walk_initial_state(model, controller, options=opt, device=device)
    eng = Engine(model.with_added_mass("shank_r", 2.3), opt, controller=controller, device=device)
    eng.reset(q0, v0)
    target = Target.from_recording(eng.simulate(duration, record_dt=1 / 24))
    P = BodyParameters(model)
    loss_cfg = LossConfig() if loss == "default" else LossConfig.named(loss)
    rows = []
    if not schedules:
        raise OptionError("--schedule: at least one schedule")
    for lam in worlds:
        evs = {s: BodyEvaluator(P, controller, target, opt, loss_cfg, device=device, schedule=s) for s in schedules}
        ev = evs[schedules[0]]
        es = cma_strategy(P.x0, 0.03, lam, np.random.default_rng(1), CMAConfig())
        X0 = es.ask()
        for e in evs.values():
            e(X0)  # compile / warm up the engine of this size
        t = time.perf_counter()
        X = es.ask()
        ask_s = time.perf_counter() - t
        evaluation_s, losses = {}, {}
        for s, e in evs.items():
            t = time.perf_counter()
            losses[s] = e(X).loss
            evaluation_s[s] = time.perf_counter() - t
        t = time.perf_counter()
        es.tell(losses[schedules[0]])
        ask_s += time.perf_counter() - t
        gen = ask_s + evaluation_s[schedules[0]]
        per_schedule = {}
        if len(schedules) > 1:
            per_schedule = {f"generation_s_{s}": ask_s + evaluation_s[s] for s in schedules}
            per_schedule["schedules_max_loss_diff"] = float(max(np.abs(losses[s] - losses[schedules[0]]).max()
                                                                for s in schedules))
        block = {"block_dim": None}
        if eng.device.is_cuda:  # (on the CPU the batch is split over threads, no block size)
            eng_lam = ev.engine(lam)[0]
            block["block_dim"] = eng_lam.world_block_dim()
        if eng.device.is_cuda and block["block_dim"] != 256:  # the same batch with Warp's default block size
            eng_lam.block_dim = 256
            t = time.perf_counter()
            ev(X)
            block["evaluation_s_block256"] = time.perf_counter() - t
            eng_lam.block_dim = None
        one = BodyEvaluator(P, controller, target, opt, loss_cfg, device=device)
        one(X[:1])
        k = min(lam, single_max)
        t = time.perf_counter()
        for x in X[:k]:
            one(x[None])
        single = (time.perf_counter() - t) / k * lam
        rows.append({"popsize": lam, "generation_s": gen, "ask_tell_s": ask_s,
                     "simulated_s_per_generation": lam * duration,
                     "one_at_a_time_s": single, "one_at_a_time_timed": k, "ratio": single / gen,
                     "parameters": P.dim, "dt": dt, "loss": loss_cfg.preset + ("-norms" if loss_cfg.sum_norms else ""),
                     "cpu_threads": len(ev._chunks(lam, False)) if eng.device.is_cpu else None, **block,
                     "schedule": schedules[0],
                     "schedule_resolved": resolve_schedule(schedules[0], eng.device, lam, opt.integrator),
                     **per_schedule, **kernel_build()})
        if mjwarp:
            from .bench_mjwarp import mjwarp_rate
            from .standard import standing_qpos

            n_steps = int(round(duration / dt))
            rate, valid = mjwarp_rate(model, standing_qpos(model), lam, mjwarp_steps or n_steps, 1000.0, 100.0,
                                      device, dt, PELVIS_RANGE)
            rows[-1].update(mjwarp_s_per_generation=lam * n_steps / rate, mjwarp_world_steps_per_s=rate,
                            ratio_mjwarp=(lam * n_steps / rate) / gen, **valid)
        if on_row:
            on_row(rows)
    return rows


def _parse_worlds(text: str) -> list:
    """'1,20,256' → [1, 20, 256] (positive integers), or an OptionError naming --worlds."""
    try:
        worlds = [int(x) for x in text.split(",")]
    except ValueError:
        raise OptionError(f"--worlds: expected comma-separated positive integers, got {text!r}") from None
    if not worlds or any(w < 1 for w in worlds):
        raise OptionError(f"--worlds: expected comma-separated positive integers, got {text!r}")
    return worlds


def _parse_seconds(text: str) -> float:
    from .arguments import parse_positive

    return parse_positive(text, "--seconds")


def _parse_schedules(text: str) -> tuple:
    from .engine import SCHEDULES

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in names if t not in SCHEDULES]
    if not names or bad:
        raise OptionError(f"--schedule: expected a comma-separated list of {', '.join(SCHEDULES)}, got {text!r}")
    return tuple(dict.fromkeys(names))


def _validity_text(r: dict) -> str:
    """One line: the peer's validity in a row (warnings, resets, final pelvis height, contacts)."""
    warn = {k: v for k, v in r["mujoco_warnings"].items() if v}
    text = (f"{r['worlds']:>7}  MuJoCo peer {'valid' if r['mujoco_valid'] else 'INVALID'}: warnings "
            + (", ".join(f"{k} ×{v}" for k, v in warn.items()) if warn else "0")
            + f" (messages {len(r['mujoco_warning_messages'])}), resets {r['mujoco_reset_worlds']}, "
            f"final pelvis {r['mujoco_final_pelvis_y_min']:.3f}–{r['mujoco_final_pelvis_y_max']:.3f} m "
            f"(initial {r['mujoco_initial_pelvis_y']:.3f}), contacts {r['mujoco_contacts_min']}–"
            f"{r['mujoco_contacts_max']} of {r['mujoco_contact_points']} at t = {r['mujoco_final_time_s']:.3f} s; "
            f"warpgait pelvis {r['warpgait_min_pelvis_y']:.3f}–{r['warpgait_max_pelvis_y']:.3f} m, contacts "
            f"{r['warpgait_contacts_min']}–{r['warpgait_contacts_max']}")
    return text


def main(argv=None) -> int:
    from .arguments import OneLineParser

    p = OneLineParser(prog="warpgait bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workload", choices=("engine", "walk", "generation"))
    p.add_argument("--worlds", help="comma-separated world counts (default 1,20,256; generation: 20)")
    p.add_argument("--device", default="cpu", help="Warp device (default cpu; e.g. cuda:0)")
    p.add_argument("--no-peer", action="store_true", help="skip MuJoCo (e.g. on a GPU machine without it)")
    p.add_argument("--mjwarp", action="store_true",
                   help="engine, generation: also run MJWarp (mujoco-warp, `pip install warpgait[bench]`) on --device "
                        "as a peer (same MJCF, standing PD workload and dt, same number of worlds; CUDA-graph "
                        "captured on a GPU)")
    p.add_argument("--seconds", default="2",
                   help="walk: simulated seconds per case; engine: about this many wall seconds per case (default 2)")
    p.add_argument("--repeat", default="1",
                   help="engine, walk: run each case this many times (warpgait and peer alternately) and report "
                        "each side's best rate (default 1)")
    p.add_argument("--schedule", default="auto",
                   help="engine, generation: the engine's kernel schedules to time, comma-separated: auto (the faster "
                        "for the device and batch), world (one thread per world), block (one thread block per world, "
                        "a lane per body); default auto")
    p.add_argument("--json", help="also write the rows to this JSON file")
    p.add_argument("--loss", choices=("default", "report", "warpgait"), default="default",
                   help="generation: the loss preset (default: the identification's)")
    args = p.parse_args(argv)
    try:
        return _run(args)
    except PeerInvalid as e:
        print(f"warpgait bench: error: {e}", file=sys.stderr)
        return 1
    except WarpgaitError as e:
        print(f"warpgait bench: error: {e}", file=sys.stderr)
        return 2


def _write_json(path, rows):
    if path:
        from .runfolder import atomic_write_json
        atomic_write_json(path, rows)


def _run(args) -> int:
    worlds = _parse_worlds(args.worlds) if args.worlds is not None else None
    seconds = _parse_seconds(args.seconds)
    try:
        repeat = int(args.repeat)
    except ValueError:
        repeat = 0
    if repeat < 1:
        raise OptionError(f"--repeat: expected a positive integer, got {args.repeat!r}")
    if args.workload == "generation" and worlds and min(worlds) < 2:
        raise OptionError(f"--worlds: a CMA-ES generation needs a population of >= 2, got {args.worlds!r}")
    if args.workload == "generation":
        def progress(rows):
            r = rows[-1]
            print(f"popsize {r['popsize']}: generation {r['generation_s']:.3f} s (block {r['block_dim']}"
                  + (f"; {r['evaluation_s_block256']:.3f} s with blocks of 256" if "evaluation_s_block256" in r else "")
                  + f"), one at a time {r['one_at_a_time_s']:.3f} s (ratio {r['ratio']:.1f})"
                  + "".join(f"; schedule {k[len('generation_s_'):]} {v:.3f} s" for k, v in r.items()
                            if k.startswith("generation_s_"))
                  + (f"; losses of the schedules differ by {r['schedules_max_loss_diff']:.2g} at most"
                     if "schedules_max_loss_diff" in r else ""), flush=True)
            _write_json(args.json, rows)

        if args.mjwarp:
            from .bench_mjwarp import available

            if not available():
                raise OptionError("--mjwarp: mujoco-warp is not installed (pip install warpgait[bench])")
        rows = bench_generation(worlds or [20], device=args.device, on_row=progress, loss=args.loss,
                                mjwarp=args.mjwarp, schedules=_parse_schedules(args.schedule))
        print(f"CMA-ES generation: full fit ({rows[0]['parameters']} parameters), 4 s twin walk, dt 1/1200 s; "
              f"device {args.device}; {platform.processor() or platform.machine()}")
        print(f"{'popsize':>8} {'generation s':>13} {'sim s/gen':>10} {'one-by-one s':>13} {'ratio':>7}")
        for r in rows:
            print(f"{r['popsize']:>8} {r['generation_s']:>13.3f} {r['simulated_s_per_generation']:>10.0f} "
                  f"{r['one_at_a_time_s']:>13.3f} {r['ratio']:>7.2f}"
                  + (f"   MJWarp (standing PD, same worlds and steps) {r['mjwarp_s_per_generation']:.3f} s, "
                     f"ratio {r['ratio_mjwarp']:.2f}, peer {'valid' if r['mjwarp_valid'] else 'INVALID'}"
                     if "mjwarp_s_per_generation" in r else ""))
        _write_json(args.json, rows)
        for r in rows:
            if not r.get("mjwarp_valid", True):
                raise PeerInvalid(f"bench generation: MJWarp peer invalid at popsize {r['popsize']}: "
                                  + "; ".join(r["mjwarp_problems"]), rows)
        return 0
    worlds = worlds or [1, 20, 256]
    machine = platform.processor() or platform.machine()

    def save(rows):
        _write_json(args.json, rows)

    if args.workload == "walk":
        print(f"walk benchmark: canonical SIMBICON walk, ground contact, dt 1/2400 s, {seconds:g} s per case, "
              f"best of {repeat}; peer MuJoCo + Python PD (damping implicit in MuJoCo); device {args.device}; "
              f"{machine}", flush=True)
    else:
        print(f"engine benchmark: standard model standing, PD hold 1000/100, ground contact, dt 1/2400 s; "
              f"best of {repeat}; device {args.device}; {machine}", flush=True)
    try:
        if args.workload == "walk":
            rows = bench_walk(worlds, device=args.device, peer=not args.no_peer, seconds=seconds, on_row=save,
                              repeat=repeat)
        else:
            if args.mjwarp:
                from .bench_mjwarp import available

                if not available():
                    raise OptionError("--mjwarp: mujoco-warp is not installed (pip install warpgait[bench])")
            rows = bench_engine(worlds, device=args.device, peer=not args.no_peer, seconds_per_case=seconds,
                                on_row=save, repeat=repeat, mjwarp=args.mjwarp,
                                schedules=_parse_schedules(args.schedule))
        failure = None
    except PeerInvalid as e:
        rows, failure = e.rows, e
    print(f"{'worlds':>7} {'warpgait steps/s':>17} {'MuJoCo steps/s':>15} {'ratio':>7} {'peer':>8}"
          + (f" {'MJWarp steps/s':>15} {'ratio':>7} {'peer':>8}" if args.mjwarp else ""))
    for r in rows:
        mj = r.get("mujoco_world_steps_per_s")
        mj_text = f"{mj:,.0f}" if mj else "-"
        ratio_text = f"{r['ratio']:.2f}" if mj else "-"
        peer_text = ("valid" if r["mujoco_valid"] else "INVALID") if mj else "-"
        line = (f"{r['worlds']:>7} {r['warpgait_world_steps_per_s']:>17,.0f} {mj_text:>15} {ratio_text:>7} "
                f"{peer_text:>8}")
        if "mjwarp_world_steps_per_s" in r:
            line += (f" {r['mjwarp_world_steps_per_s']:>15,.0f} {r['ratio_mjwarp']:>7.2f} "
                     f"{'valid' if r['mjwarp_valid'] else 'INVALID':>8}")
        print(line)
        if "schedules_max_qpos_diff" in r:
            for key in (k for k in r if k.startswith("warpgait_") and k.endswith("_steps_per_s")
                        and k != "warpgait_world_steps_per_s"):
                name = key[len("warpgait_"):-len("_steps_per_s")]
                print(f"{'':>7}   schedule {name}: {r[key]:,.0f} world-steps/s"
                      + (f", ratio MuJoCo {r['ratio_' + name]:.2f}" if f"ratio_{name}" in r else "")
                      + (f", ratio MJWarp {r['ratio_mjwarp_' + name]:.2f}" if f"ratio_mjwarp_{name}" in r else ""))
            print(f"{'':>7}   final qpos of the schedules differ by {r['schedules_max_qpos_diff']:.2g} at most")
    for r in rows:
        if "mujoco_valid" in r:
            print(_validity_text(r))
            for problem in r["mujoco_problems"]:
                print(f"{'':>9}problem: {problem}")
    _write_json(args.json, rows)
    if failure is not None:
        raise failure
    return 0
