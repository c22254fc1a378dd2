"""MJWarp (``mujoco-warp``, optional: ``pip install warpgait[bench]``) as a peer of ``bench engine``: the same
exported MJCF, the same standing PD workload as the MuJoCo C peer (joint springs and dampers at the held pose, so
MJWarp integrates them implicitly as warpgait does), the same dt, N worlds in one batch, CUDA-graph captured on a
GPU. After the timed run its validity is checked as the C peer's is: finite state, every world's clock at
steps × dt, final pelvis height within the bench's range, no contact or constraint overflow, contact count per
world within [1, contact points]."""

from __future__ import annotations

import time

import numpy as np


def available() -> bool:
    try:
        import mujoco_warp  # noqa: F401
    except ImportError:
        return False
    return True


def mjwarp_rate(model, q0, n_worlds: int, steps: int, kp: float, kd: float, device: str, dt: float,
                pelvis_range: tuple, warm: int = 10) -> tuple:
    """(world-steps per second, validity fields ``mjwarp_*``) of ``n_worlds`` standing worlds for ``steps``."""
    import mujoco
    import mujoco_warp as mjw

    from .bench import _contact_point_count, standing_peer_model
    from .device import init_warp

    wp = init_warp()
    m = standing_peer_model(model, q0, kp, kd, dt)
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    points = _contact_point_count(model)
    with wp.ScopedDevice(device):
        mm = mjw.put_model(m)
        dd = mjw.put_data(m, d, nworld=n_worlds, nconmax=2 * points, njmax=8 * points)
        for _ in range(warm):
            mjw.step(mm, dd)
        graph = None
        if wp.get_device(device).is_cuda:
            with wp.ScopedCapture() as capture:
                mjw.step(mm, dd)
            graph = capture.graph  # a capture records the step without running it
        steps_done = warm
        wp.synchronize()
        t = time.perf_counter()
        for _ in range(steps):
            if graph is not None:
                wp.capture_launch(graph)
            else:
                mjw.step(mm, dd)
        wp.synchronize()
        elapsed = time.perf_counter() - t
        steps_done += steps
        valid = _validity(dd, steps_done, float(q0[1]), points, pelvis_range, m.opt.timestep)
    return n_worlds * steps / elapsed, valid


def accumulated_clock(steps: int, dt: float, dtype) -> float:
    """The clock after ``steps`` additions of ``dt`` [s] in ``dtype`` (MJWarp's float32 ``time += timestep``: its
    rounding drifts by ~3.5e-5 s over 2,400 steps of 1/2400 s, while a missed step is off by a whole dt)."""
    steps = int(steps)
    return float(np.add.accumulate(np.full(steps, dt, dtype))[-1]) if steps > 0 else 0.0  # one add at a time


def _validity(dd, steps_done: int, pelvis0: float, points: int, pelvis_range: tuple, dt: float) -> dict:
    qpos, qvel, times = dd.qpos.numpy(), dd.qvel.numpy(), dd.time.numpy()
    expected_time = accumulated_clock(steps_done, dt, times.dtype)
    W = qpos.shape[0]
    nacon = int(np.asarray(dd.nacon.numpy()).ravel()[0])
    naconmax = int(dd.naconmax)
    nefc = np.asarray(dd.nefc.numpy()).ravel()
    problems = []
    finite = bool(np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)))
    if not finite:
        problems.append("non-finite state")
    off = int(np.sum(np.abs(times - expected_time) > 0.5 * dt))
    if off:
        problems.append(f"{off} of {W} world(s) with clock {times.min():.4f} s, expected {expected_time:.4f} s")
    y = qpos[:, 1]
    lo, hi = pelvis_range[0] * pelvis0, pelvis_range[1] * pelvis0
    if not (np.all(y >= lo) and np.all(y <= hi)):
        problems.append(f"final pelvis height {np.nanmin(y):.3f}–{np.nanmax(y):.3f} m outside [{lo:.3f}, {hi:.3f}] m")
    if nacon > naconmax:
        problems.append(f"contact overflow: {nacon} contacts > naconmax {naconmax}")
    if np.any(nefc > dd.njmax):
        problems.append(f"constraint overflow: nefc {int(nefc.max())} > njmax {dd.njmax}")
    per_world = nacon / W
    if not (1 <= per_world <= points):
        problems.append(f"{per_world:.1f} contacts per world, outside [1, {points}]")
    return {"mjwarp_valid": not problems, "mjwarp_final_time_s": float(times.min()),
            "mjwarp_expected_time_s": float(expected_time), "mjwarp_final_pelvis_y_min": float(np.nanmin(y)),
            "mjwarp_final_pelvis_y_max": float(np.nanmax(y)), "mjwarp_contacts_per_world": per_world,
            "mjwarp_contact_points": points, "mjwarp_problems": problems}
