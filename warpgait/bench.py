"""Benchmarks: warpgait against a peer measured in the same process (never timed assertions in tests).

``engine``: the standard model standing on the ground with a joint-space PD hold at dt = 1/2400 s.
warpgait advances N worlds per kernel launch; the peer is MuJoCo C (``mj_step`` with ``nstep``, one thread)
on the exported MJCF, N ``MjData`` stepped one after another, with the same PD done inside MuJoCo as joint
springs (``jnt_stiffness`` = KP toward ``qpos_spring`` = the initial pose, ``dof_damping`` = KD; ball joints
included) and MuJoCo's own soft contacts on the same contact points. Both integrate with (semi-implicit)
Euler, damping implicit. Reported: world-steps per second of each and their ratio.
"""

from __future__ import annotations

import argparse
import json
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="warpgait bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workload", choices=("engine",))
    p.add_argument("--worlds", default="1,20,256", help="comma-separated world counts (default 1,20,256)")
    p.add_argument("--device", default="cpu", help="Warp device (default cpu; e.g. cuda:0)")
    p.add_argument("--no-peer", action="store_true", help="skip MuJoCo (e.g. on a GPU machine without it)")
    p.add_argument("--json", help="also write the rows to this JSON file")
    args = p.parse_args(argv)
    worlds = [int(x) for x in args.worlds.split(",")]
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
