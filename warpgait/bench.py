"""Benchmarks: warpgait against a peer measured in the same process (never timed assertions in tests).

``walk``: the canonical SIMBICON walk on the standard model (ground contact, dt = 1/2400 s) from its mid-stride
initial state. Peer: MuJoCo C stepping the exported MJCF with a joint-space PD controller written in Python —
every step, for every world: τ = kp·(q_target ⊖ q) − kd·q̇ on every non-root DOF (ball joints through the
quaternion difference, numpy), with the walk's per-joint gains and targets taken from warpgait's recorded
desired pose of the same walk at that time, written to ``qfrc_applied``, then one ``mj_step``. This is the
cost of "a SIMBICON-like PD controller in Python around MuJoCo"; the peer has no balance feedback, so it is a
cost comparison, not a walking one.

``engine``: the standard model standing on the ground with a joint-space PD hold at dt = 1/2400 s.
warpgait advances N worlds per kernel launch; the peer is MuJoCo C (``mj_step`` with ``nstep``, one thread)
on the exported MJCF, N ``MjData`` stepped one after another, with the same PD done inside MuJoCo as joint
springs (``jnt_stiffness`` = KP toward ``qpos_spring`` = the initial pose, ``dof_damping`` = KD; ball joints
included) and MuJoCo's own soft contacts on the same contact points. Both integrate with (semi-implicit)
Euler, damping implicit. Reported: world-steps per second of each and their ratio.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np


def _warpgait_rate(model, q0, n_worlds, steps, device, kp, kd):
    from .device import init_warp
    from .engine import Engine, SimOptions

    wp = init_warp()

    eng = Engine(model, SimOptions(), device=device, worlds=n_worlds)
    eng.reset(q0)
    eng.set_pd(kp, kd)
    eng.step(10)  # compile / warm up
    wp.synchronize_device(eng.device)
    t = time.perf_counter()
    eng.step(steps)
    wp.synchronize_device(eng.device)
    elapsed = time.perf_counter() - t
    y = eng.qpos[:, 1]
    return n_worlds * steps / elapsed, bool(np.all(np.isfinite(y))), float(y.min())


def _mujoco_rate(model, q0, n_worlds, steps, kp, kd):
    import mujoco

    from .export.mjcf import model_to_mjcf

    m = mujoco.MjModel.from_xml_string(model_to_mjcf(model, dt=1 / 2400))
    m.qpos_spring[:] = q0
    m.jnt_stiffness[:] = kp
    m.dof_damping[:] = kd
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            m.jnt_stiffness[j] = 0
            m.dof_damping[m.jnt_dofadr[j]:m.jnt_dofadr[j] + 6] = 0
    datas = []
    for _ in range(n_worlds):
        d = mujoco.MjData(m)
        d.qpos[:] = q0
        mujoco.mj_step(m, d, nstep=10)
        datas.append(d)
    t = time.perf_counter()
    for d in datas:
        mujoco.mj_step(m, d, nstep=steps)
    elapsed = time.perf_counter() - t
    y = np.array([d.qpos[1] for d in datas])
    return n_worlds * steps / elapsed, bool(np.all(np.isfinite(y))), float(y.min())


def bench_engine(worlds=(1, 20, 256), device="cpu", kp=1000.0, kd=100.0, seconds_per_case=2.0, peer=True):
    from .standard import standard_human, standing_qpos

    model = standard_human()
    q0 = standing_qpos(model)
    rows = []
    for n in worlds:
        # size the run so each case takes roughly seconds_per_case on a ~200k world-steps/s engine
        steps = int(max(240, min(24000, seconds_per_case * 2.0e5 / n)))
        if device != "cpu":
            steps = 2400
        rate, ok, ymin = _warpgait_rate(model, q0, n, steps, device, kp, kd)
        row = {"worlds": n, "steps": steps, "warpgait_world_steps_per_s": rate, "warpgait_min_pelvis_y": ymin,
               "warpgait_finite": ok}
        if peer:
            msteps = int(max(240, min(24000, seconds_per_case * 3.0e4 / n)))
            mrate, mok, mymin = _mujoco_rate(model, q0, n, msteps, kp, kd)
            row.update(mujoco_world_steps_per_s=mrate, mujoco_steps=msteps, mujoco_min_pelvis_y=mymin,
                       ratio=rate / mrate)
        rows.append(row)
    return rows


def _mujoco_walk_rate(model, q0, v0, targets, kp, kd, n_worlds, steps):
    import mujoco

    from .export.mjcf import model_to_mjcf

    m = mujoco.MjModel.from_xml_string(model_to_mjcf(model, dt=1 / 2400))
    # per-DOF description of the joints: (qpos address, dof address, type)
    joints = [(m.jnt_qposadr[j], m.jnt_dofadr[j], m.jnt_type[j]) for j in range(m.njnt)
              if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE]
    datas = []
    for _ in range(n_worlds):
        d = mujoco.MjData(m)
        d.qpos[:] = q0
        d.qvel[:] = v0
        datas.append(d)
    err = np.zeros(3)
    t = time.perf_counter()
    for s in range(steps):
        target = targets[min(s * len(targets) // max(steps, 1), len(targets) - 1)]
        for d in datas:
            tau = np.zeros(m.nv)
            for qa, da, jt in joints:
                if jt == mujoco.mjtJoint.mjJNT_BALL:
                    mujoco.mju_subQuat(err, target[qa:qa + 4], d.qpos[qa:qa + 4])
                    tau[da:da + 3] = kp[da:da + 3] * err - kd[da:da + 3] * d.qvel[da:da + 3]
                else:
                    tau[da] = kp[da] * (target[qa] - d.qpos[qa]) - kd[da] * d.qvel[da]
            d.qfrc_applied[:] = tau
            mujoco.mj_step(m, d)
    return n_worlds * steps / (time.perf_counter() - t)


def bench_walk(worlds=(1, 20, 256), device="cpu", peer=True, seconds=2.0, initial_state=None):
    from .device import init_warp
    from .engine import Engine, SimOptions
    from .standard import standard_human
    from .walks import canonical_walk, walk_initial_state

    wp = init_warp()
    model = standard_human()
    controller = canonical_walk()
    q0, v0 = initial_state if initial_state is not None else walk_initial_state(model, controller, device=device)
    steps = int(round(seconds * 2400))
    rows = []
    targets = kp = kd = None
    for n in worlds:
        eng = Engine(model, SimOptions(), device=device, worlds=n, controller=controller)
        eng.reset(q0, v0)
        eng.step(1)
        wp.synchronize_device(eng.device)
        eng.reset(q0, v0)
        t = time.perf_counter()
        eng.step(steps)
        wp.synchronize_device(eng.device)
        rate = n * steps / (time.perf_counter() - t)
        status = eng.controller_status()
        row = {"worlds": n, "steps": steps, "warpgait_world_steps_per_s": rate,
               "warpgait_terminated": sum(1 for r in status["terminated"] if r)}
        if peer:
            if targets is None:
                targets, kp, kd = _walk_targets(model, controller, q0, v0, seconds)
            msteps = max(240, int(steps / max(n, 1) // 4))
            mrate = _mujoco_walk_rate(model, q0, v0, targets, kp, kd, n, msteps)
            row.update(mujoco_world_steps_per_s=mrate, mujoco_steps=msteps, ratio=rate / mrate)
        rows.append(row)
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
                     loss: str = "default"):
    """One CMA-ES generation (ask → batched evaluation → tell) of a full fit (every body's mass and 3 inertias)
    on a twin target, per population size; and the same candidates evaluated one at a time through the same engine
    (a one-world engine, ``single_max`` candidates timed, the rest extrapolated). ``loss``: ``"default"`` (the
    identification's), ``"report"`` or ``"warpgait"``."""
    import cma

    from .device import init_warp
    from .engine import Engine, SimOptions
    from .loss import LossConfig, Target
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
    for lam in worlds:
        ev = BodyEvaluator(P, controller, target, opt, loss_cfg, device=device)
        es = cma.CMAEvolutionStrategy(P.x0.tolist(), 0.03, {"popsize": lam, "bounds": [0, 1], "verbose": -9,
                                                             "seed": 1})
        ev(np.array(es.ask()))  # compile / warm up the engine of this size
        t = time.perf_counter()
        X = np.array(es.ask())
        f = ev(X).loss
        es.tell(list(X), f.tolist())
        gen = time.perf_counter() - t
        eng_lam = ev.engine(lam)[0]
        block = {"block_dim": eng_lam.world_block_dim()}
        if eng_lam.device.is_cuda and block["block_dim"] != 256:  # the same batch with Warp's default block size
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
        rows.append({"popsize": lam, "generation_s": gen, "simulated_s_per_generation": lam * duration,
                     "one_at_a_time_s": single, "one_at_a_time_timed": k, "ratio": single / gen,
                     "parameters": P.dim, "dt": dt, "loss": loss_cfg.preset + ("-norms" if loss_cfg.sum_norms else ""),
                     **block})
        if on_row:
            on_row(rows)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="warpgait bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workload", choices=("engine", "walk", "generation"))
    p.add_argument("--worlds", default="1,20,256", help="comma-separated world counts (default 1,20,256)")
    p.add_argument("--device", default="cpu", help="Warp device (default cpu; e.g. cuda:0)")
    p.add_argument("--no-peer", action="store_true", help="skip MuJoCo (e.g. on a GPU machine without it)")
    p.add_argument("--json", help="also write the rows to this JSON file")
    p.add_argument("--loss", choices=("default", "report", "warpgait"), default="default",
                   help="generation: the loss preset (default: the identification's)")
    args = p.parse_args(argv)
    worlds = [int(x) for x in args.worlds.split(",")]
    if args.workload == "generation":
        def progress(rows):
            r = rows[-1]
            print(f"popsize {r['popsize']}: generation {r['generation_s']:.3f} s (block {r['block_dim']}"
                  + (f"; {r['evaluation_s_block256']:.3f} s with blocks of 256" if "evaluation_s_block256" in r else "")
                  + f"), one at a time {r['one_at_a_time_s']:.3f} s (ratio {r['ratio']:.1f})", flush=True)
            if args.json:
                from .runfolder import atomic_write_json
                atomic_write_json(args.json, rows)

        rows = bench_generation(worlds if args.worlds != "1,20,256" else [20], device=args.device, on_row=progress,
                                loss=args.loss)
        print(f"CMA-ES generation: full fit ({rows[0]['parameters']} parameters), 4 s twin walk, dt 1/1200 s; "
              f"device {args.device}; {platform.processor() or platform.machine()}")
        print(f"{'popsize':>8} {'generation s':>13} {'sim s/gen':>10} {'one-by-one s':>13} {'ratio':>7}")
        for r in rows:
            print(f"{r['popsize']:>8} {r['generation_s']:>13.3f} {r['simulated_s_per_generation']:>10.0f} "
                  f"{r['one_at_a_time_s']:>13.3f} {r['ratio']:>7.2f}")
        if args.json:
            from .runfolder import atomic_write_json
            atomic_write_json(args.json, rows)
        return 0
    if args.workload == "walk":
        rows = bench_walk(worlds, device=args.device, peer=not args.no_peer)
        print(f"walk benchmark: canonical SIMBICON walk, ground contact, dt 1/2400 s; peer MuJoCo + Python PD; "
              f"device {args.device}; {platform.processor() or platform.machine()}")
    else:
        rows = bench_engine(worlds, device=args.device, peer=not args.no_peer)
        print(f"engine benchmark: standard model standing, PD hold 1000/100, ground contact, dt 1/2400 s; "
              f"device {args.device}; {platform.processor() or platform.machine()}")
    print(f"{'worlds':>7} {'warpgait steps/s':>17} {'MuJoCo steps/s':>15} {'ratio':>7}")
    for r in rows:
        mj = r.get("mujoco_world_steps_per_s")
        mj_text = f"{mj:,.0f}" if mj else "-"
        ratio_text = f"{r['ratio']:.2f}" if mj else "-"
        print(f"{r['worlds']:>7} {r['warpgait_world_steps_per_s']:>17,.0f} {mj_text:>15} {ratio_text:>7}")
    if args.json:
        from .runfolder import atomic_write_json
        atomic_write_json(args.json, rows)
    return 0
