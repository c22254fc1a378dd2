"""Gait metrics of recorded walks (numpy): distance, speed, heading, steps and their durations and lengths."""

from __future__ import annotations

import numpy as np

from .model import quat_to_matrix


def heading_angles(root_quat: np.ndarray) -> np.ndarray:
    """Heading [rad] about +Y (0 = facing +Z) of root quaternions (..., 4) w-x-y-z."""
    q = np.asarray(root_quat, float)
    flat = q.reshape(-1, 4)
    out = np.array([np.arctan2(R[0, 2], R[2, 2]) for R in (quat_to_matrix(x) for x in flat)])
    return out.reshape(q.shape[:-1])


def steps(rec, world: int = 0, foot_bodies=None) -> list:
    """Steps of a controlled recording: one dict per completed stance phase with its ``stance`` side, ``start`` and
    ``duration`` [s], and ``length`` [m] (distance along the walking direction from the previous stance ankle
    to this one). Needs ``rec.stance``; resolution is the recording interval."""
    st = rec.stance[world]
    t = rec.time[world]
    if st.size == 0:
        return []
    change = np.nonzero(np.diff(st) != 0)[0] + 1
    if foot_bodies is None:
        names = rec.body_names
        foot_bodies = (names.index("foot_l"), names.index("foot_r"))
    term = rec.terminated[world]
    out = []
    heading = heading_angles(rec.qpos[world, :, 3:7])
    for a, b in zip(change[:-1], change[1:]):
        if term[b]:
            break
        side = int(st[a])
        foot = rec.body_pos[world, a:b, foot_bodies[side]]
        out.append({"stance": "left" if side == 0 else "right", "start": float(t[a]), "duration": float(t[b] - t[a]),
                    "ankle": foot[len(foot) // 2].tolist(), "heading": float(heading[a])})
    for prev, cur in zip(out[:-1], out[1:]):
        d = np.asarray(cur["ankle"]) - np.asarray(prev["ankle"])
        h = cur["heading"]
        cur["length"] = float(d[2] * np.cos(h) + d[0] * np.sin(h))
    return out[1:]


def walk_summary(rec, status: dict | None = None, world: int = 0) -> dict:
    """Per-world summary: termination, distance walked, mean speed, steps, heading drift."""
    status = status or rec.meta.get("status", {})
    t = rec.time[world]
    term = rec.terminated[world] if rec.terminated.size else np.zeros(len(t), int)
    end = int(np.argmax(term > 0)) if np.any(term > 0) else len(t) - 1
    p = rec.qpos[world, :, :3]
    horiz = p[end, [0, 2]] - p[0, [0, 2]]
    heading = heading_angles(rec.qpos[world, : end + 1, 3:7])
    dh = np.degrees(np.unwrap(heading) - heading[0])
    duration = float(t[end] - t[0])
    reason = (status.get("terminated") or [None] * (world + 1))[world]
    tt = (status.get("termination_time") or [None] * (world + 1))[world]
    return {
        "terminated": reason is not None,
        "termination_reason": reason,
        "termination_time_s": tt,
        "duration_s": duration,
        "distance_m": float(np.linalg.norm(horiz)),
        "forward_distance_m": float(horiz[1]),
        "mean_speed_m_s": float(np.linalg.norm(horiz) / duration) if duration > 0 else 0.0,
        "steps": int((status.get("steps") or [0] * (world + 1))[world]),
        "heading_drift_deg": float(dh[-1]),
        "max_heading_deviation_deg": float(np.abs(dh).max()),
    }
