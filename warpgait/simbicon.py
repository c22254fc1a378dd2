"""Host side of the SIMBICON controller: compile controller descriptions into device arrays for a batch.

Every world may carry its own controller parameters (state durations, knot values, component offsets and scales,
feedback gains cd/cv, PD gains, desired heading) as long as all worlds share one structure (states,
trajectories, components, knot counts, frames): that is what a CMA-ES population over controller parameters
needs.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .controller import Controller, ControllerError, resolve_joint
from .errors import OptionError
from .kernels import types as T
from .model import Model

TERMINATION_REASONS = {0: None, 1: "fall", 2: "body_contact", 3: "heading", 4: "leg_crossing", 5: "non_finite",
                       6: "flight"}
_STANCE_CODE = {"left": 0, "right": 1, "reverse": 2, "same": 3}


def _structure(c: Controller) -> tuple:
    return tuple((s.name, s.stance, s.transition, s.next_state,
                  tuple((t.joint, t.frame, tuple((tuple(k.axis), k.reverse_on, k.feedback is not None, len(k.knots),
                                                  tuple(kn[0] for kn in k.knots)) for k in t.components))
                        for t in s.trajectories)) for s in c.states)


def required_joints(model: Model) -> dict:
    """Body indices of the hips and feet (joints hip_l/r, ankle_l/r) a walking controller needs."""
    names = model.joint_names
    out = {}
    for key in ("hip_l", "hip_r", "ankle_l", "ankle_r"):
        if key not in names:
            raise ControllerError(f"the model has no joint {key!r}: a SIMBICON controller needs hip_l/r and ankle_l/r")
        out[key] = names.index(key)
    for key in ("ankle_l", "ankle_r"):
        body = model.bodies[out[key]] if len(model.bodies) > out[key] else None
        if body is None or len(body.contact_points) == 0:
            raise ControllerError(f"model {model.name!r}: the foot below joint {key!r} has no contact points, so a "
                                  "walking controller cannot detect foot contact (give its body contact_points)")
    return out


def ground_probes(model: Model, exclude: set) -> tuple:
    """Points (body, position, radius) whose lowest one bounds each non-foot body's shapes."""
    bodies, points, radii = [], [], []
    for i, b in enumerate(model.bodies):
        if i in exclude:
            continue
        for s in b.shapes:
            for p in s.lowest_points():
                bodies.append(i)
                points.append(p)
                radii.append(s.support_radius)
    return np.array(bodies, np.int32), np.array(points, float).reshape(-1, 3), np.array(radii, float)


def compile_controller(controllers, model: Model, device, num_worlds: int):
    """(ControllerArrays, ControllerState) for ``num_worlds`` worlds of ``model``.

    ``controllers``: one controller for every world, or a list with one per world (same structure)."""
    if isinstance(controllers, Controller):
        controllers = [controllers] * num_worlds
    if len(controllers) != num_worlds:
        raise OptionError(f"{len(controllers)} controllers for {num_worlds} worlds")
    names = model.joint_names
    for c in controllers:
        c.validate(joint_names=names, source=c.name)
    base = controllers[0]
    sig = _structure(base)
    for k, c in enumerate(controllers[1:], 1):
        if _structure(c) != sig:
            raise OptionError(f"world {k}: controller {c.name!r} does not share the structure of world 0's "
                              "(worlds may differ only in durations, knot values, offsets, scales, gains, heading)")
    special = required_joints(model)
    B = len(model.bodies)
    W = num_worlds

    def arr(data, dtype):
        return wp.array(np.asarray(data), dtype=dtype, device=device)

    state_names = [s.name for s in base.states]
    st_stance, st_trans, st_next, st_minphase, st_minforce, st_tstart, st_tcount = [], [], [], [], [], [], []
    tr_left, tr_right, tr_frame, tr_cstart, tr_ccount = [], [], [], [], []
    cp_axis, cp_rev, cp_kstart, cp_kcount, cp_hasfb, cp_fbaxis, cp_fblim = [], [], [], [], [], [], []
    knot_phase = []
    for i, s in enumerate(base.states):
        st_stance.append(_STANCE_CODE[s.stance])
        st_trans.append(0 if s.transition == "foot_contact" else 1)
        st_next.append(state_names.index(s.next_state) if s.next_state else i)
        st_minphase.append(s.min_phase)
        st_minforce.append(s.min_swing_force)
        st_tstart.append(len(tr_left))
        st_tcount.append(len(s.trajectories))
        for t in s.trajectories:
            where = f"{base.name}: state {s.name!r} trajectory {t.joint!r}"
            for stance, out in (("left", tr_left), ("right", tr_right)):
                j = resolve_joint(t.joint, stance, names, where=where)
                out.append(0 if j == "root" else names.index(j))
            tr_frame.append(1 if t.frame == "character" else 0)
            tr_cstart.append(len(cp_axis))
            tr_ccount.append(len(t.components))
            for comp in t.components:
                a = np.asarray(comp.axis, float)
                cp_axis.append(a / np.linalg.norm(a))
                cp_rev.append({None: 0, "left": 1, "right": 2}[comp.reverse_on])
                cp_kstart.append(len(knot_phase))
                cp_kcount.append(len(comp.knots))
                knot_phase.extend(k[0] for k in comp.knots)
                fb = comp.feedback
                cp_hasfb.append(0 if fb is None else 1)
                fa = np.array([0.0, 0, 1]) if fb is None else np.asarray(fb.axis, float) / np.linalg.norm(fb.axis)
                cp_fbaxis.append(fa)
                cp_fblim.append([-1e3, 1e3, -1e3, 1e3] if fb is None else [fb.d_min, fb.d_max, fb.v_min, fb.v_max])

    def per_world(fn):
        return np.array([fn(c) for c in controllers], dtype=float)

    def comps(c):
        return [comp for s in c.states for t in s.trajectories for comp in t.components]

    def gains(c, attr):
        out = []
        for i, b in enumerate(model.bodies):
            g = c.gains["root"] if i == 0 else c.gains_for(names[i])
            out.append(0.0 if g is None else getattr(g, attr))
        return out

    ca = T.ControllerArrays()
    ca.enabled = 1
    ca.state_stance = arr(st_stance, wp.int32)
    ca.state_transition = arr(st_trans, wp.int32)
    ca.state_next = arr(st_next, wp.int32)
    ca.state_min_phase = arr(st_minphase, T.real)
    ca.state_min_force = arr(st_minforce, T.real)
    ca.state_traj_start = arr(st_tstart, wp.int32)
    ca.state_traj_count = arr(st_tcount, wp.int32)
    ca.traj_body_left = arr(tr_left or [0], wp.int32)
    ca.traj_body_right = arr(tr_right or [0], wp.int32)
    ca.traj_frame = arr(tr_frame or [0], wp.int32)
    ca.traj_comp_start = arr(tr_cstart or [0], wp.int32)
    ca.traj_comp_count = arr(tr_ccount or [0], wp.int32)
    ca.comp_axis = arr(np.array(cp_axis or [[1.0, 0, 0]]).reshape(-1, 3), T.vec3)
    ca.comp_reverse = arr(cp_rev or [0], wp.int32)
    ca.comp_knot_start = arr(cp_kstart or [0], wp.int32)
    ca.comp_knot_count = arr(cp_kcount or [1], wp.int32)
    ca.comp_has_feedback = arr(cp_hasfb or [0], wp.int32)
    ca.comp_fb_axis = arr(np.array(cp_fbaxis or [[0, 0, 1.0]]).reshape(-1, 3), T.vec3)
    ca.comp_fb_limits = arr(np.array(cp_fblim or [[-1e3, 1e3, -1e3, 1e3]]).reshape(-1, 4), T.vec4)
    ca.knot_phase = arr(knot_phase or [0.0], T.real)
    max_t, scale = [], []
    for i in range(B):
        g = base.gains["root"] if i == 0 else base.gains_for(names[i])
        max_t.append(1e4 if g is None else g.max_torque)
        scale.append([1.0, 1.0, 1.0] if g is None else list(g.torque_scale))
    ca.joint_max_torque = arr(max_t, T.real)
    ca.joint_torque_scale = arr(np.array(scale), T.vec3)
    pb, pp, pr = ground_probes(model, {special["ankle_l"], special["ankle_r"]})
    ca.probe_body = arr(pb if len(pb) else np.zeros(1, np.int32), wp.int32)
    ca.probe_pos = arr(pp if len(pb) else np.zeros((1, 3)) + 1e3, T.vec3)
    ca.probe_radius = arr(pr if len(pb) else np.zeros(1), T.real)
    ca.hip_left, ca.hip_right = special["hip_l"], special["hip_r"]
    ca.foot_left, ca.foot_right = special["ankle_l"], special["ankle_r"]
    ca.fade_start, ca.fade_end = float(base.fade_start), float(base.fade_end)
    term = base.termination
    ca.fall_fraction = float(term.fall_com_fraction)
    ca.body_contact = 1 if term.body_contact else 0
    ca.max_airborne = -1.0 if term.max_airborne is None else float(term.max_airborne)
    ca.rise_fraction = -1.0 if term.rise_com_fraction is None else float(term.rise_com_fraction)
    ca.max_heading_dev = -1.0 if term.max_heading_deviation is None else float(term.max_heading_deviation)
    ca.leg_crossing = 1 if term.leg_crossing else 0
    ca.state_duration = arr(per_world(lambda c: [s.duration for s in c.states]).reshape(W, -1), T.real)
    ca.knot_value = arr(per_world(lambda c: [k[1] for comp in comps(c) for k in comp.knots] or [0.0]).reshape(W, -1),
                        T.real)
    ca.comp_offset = arr(per_world(lambda c: [comp.offset for comp in comps(c)] or [0.0]).reshape(W, -1), T.real)
    ca.comp_scale = arr(per_world(lambda c: [comp.scale for comp in comps(c)] or [1.0]).reshape(W, -1), T.real)
    ca.comp_cd = arr(per_world(lambda c: [comp.feedback.cd if comp.feedback else 0.0 for comp in comps(c)] or [0.0])
                     .reshape(W, -1), T.real)
    ca.comp_cv = arr(per_world(lambda c: [comp.feedback.cv if comp.feedback else 0.0 for comp in comps(c)] or [0.0])
                     .reshape(W, -1), T.real)
    ca.kp = arr(per_world(lambda c: gains(c, "kp")).reshape(W, B), T.real)
    ca.kd = arr(per_world(lambda c: gains(c, "kd")).reshape(W, B), T.real)
    ca.desired_heading = arr(per_world(lambda c: c.desired_heading).reshape(W), T.real)
    ca.clearance = arr(per_world(lambda c: [c.swing_clearance.height, c.swing_clearance.kp, c.swing_clearance.kd,
                                            c.swing_clearance.max_force]).reshape(W, 4), T.vec4)
    ca.clearance_phase = arr(per_world(lambda c: [c.swing_clearance.phase_start, c.swing_clearance.phase_end])
                             .reshape(W, 2), T.vec2)
    ca.swing_lift = arr(per_world(lambda c: [c.swing_lift.weight, c.swing_lift.height, c.swing_lift.phase_start,
                                             c.swing_lift.phase_end]).reshape(W, 4), T.vec4)
    ca.support = arr(per_world(lambda c: c.gravity_compensation).reshape(W), T.real)
    ca.speed_control = arr(per_world(lambda c: [c.speed_control.speed, c.speed_control.gain,
                                                c.speed_control.max_force] if c.speed_control.enabled
                                     else [0.0, 0.0, 0.0]).reshape(W, 3), T.vec3)

    cs = T.ControllerState()
    cs.fsm_state = wp.zeros(W, dtype=wp.int32, device=device)
    cs.stance = wp.zeros(W, dtype=wp.int32, device=device)
    cs.phase = wp.zeros(W, dtype=T.real, device=device)
    cs.steps = wp.zeros(W, dtype=wp.int32, device=device)
    cs.terminated = wp.zeros(W, dtype=wp.int32, device=device)
    cs.term_time = wp.zeros(W, dtype=T.real, device=device)
    cs.com0_y = wp.zeros(W, dtype=T.real, device=device)
    cs.airborne = wp.zeros(W, dtype=T.real, device=device)
    cs.com = wp.zeros(W, dtype=T.vec3, device=device)
    cs.foot_force = wp.zeros(W, dtype=T.vec2, device=device)
    cs.target = wp.zeros((W, B), dtype=T.vec4, device=device)
    cs.tau_world = wp.zeros((W, B), dtype=T.vec3, device=device)
    start = np.array([c.state_index(c.start_state) if c.start_state else 0 for c in controllers], np.int32)
    stance = np.array([0 if c.start_stance == "left" else 1 for c in controllers], np.int32)
    return ca, cs, start, stance


def disabled_controller(device, num_worlds: int, num_bodies: int):
    """Placeholder arrays for an engine without controller (``enabled`` = 0)."""
    ca = T.ControllerArrays()
    ca.enabled = 0
    for name, dtype in (("state_stance", wp.int32), ("state_transition", wp.int32), ("state_next", wp.int32),
                        ("state_min_phase", T.real), ("state_min_force", T.real), ("state_traj_start", wp.int32),
                        ("state_traj_count", wp.int32), ("traj_body_left", wp.int32), ("traj_body_right", wp.int32),
                        ("traj_frame", wp.int32), ("traj_comp_start", wp.int32), ("traj_comp_count", wp.int32),
                        ("comp_axis", T.vec3), ("comp_reverse", wp.int32), ("comp_knot_start", wp.int32),
                        ("comp_knot_count", wp.int32), ("comp_has_feedback", wp.int32), ("comp_fb_axis", T.vec3),
                        ("comp_fb_limits", T.vec4), ("knot_phase", T.real), ("joint_max_torque", T.real),
                        ("joint_torque_scale", T.vec3), ("probe_body", wp.int32), ("probe_pos", T.vec3),
                        ("probe_radius", T.real), ("desired_heading", T.real), ("clearance", T.vec4),
                        ("clearance_phase", T.vec2), ("swing_lift", T.vec4), ("support", T.real),
                        ("speed_control", T.vec3)):
        setattr(ca, name, wp.zeros(1, dtype=dtype, device=device))
    for name in ("state_duration", "knot_value", "comp_offset", "comp_scale", "comp_cd", "comp_cv", "kp", "kd"):
        setattr(ca, name, wp.zeros((1, 1), dtype=T.real, device=device))
    cs = T.ControllerState()
    for name, dtype in (("fsm_state", wp.int32), ("stance", wp.int32), ("phase", T.real), ("steps", wp.int32),
                        ("terminated", wp.int32), ("term_time", T.real), ("com0_y", T.real), ("airborne", T.real), ("com", T.vec3),
                        ("foot_force", T.vec2)):
        setattr(cs, name, wp.zeros(1, dtype=dtype, device=device))
    cs.target = wp.zeros((1, 1), dtype=T.vec4, device=device)
    cs.tau_world = wp.zeros((1, 1), dtype=T.vec3, device=device)
    return ca, cs
