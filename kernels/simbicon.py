"""SIMBICON control for one world (Warp functions): targets from phase-parameterized trajectories with balance
feedback, PD torques with the world-frame root and the stance-hip rule, the finite-state machine, termination.
Semantics: :mod:`warpgait.controller`."""

import warp as wp

from .spatial import (ONE, ZERO, ang, heading_of, lin, quat_mul, quat_to_mat, quat_to_rotvec, rot_to_quat, rot_y,
                      wrap_angle)
from .types import (JOINT_BALL, JOINT_HINGE, TERM_BODY_CONTACT, TERM_FALL, TERM_FLIGHT, TERM_HEADING, TERM_LEG_CROSSING,
                    TERM_NONFINITE, ControllerArrays, ControllerState, ModelArrays, Options, Scratch, StateArrays,
                    real, vec2, vec3, vec4, vec6)


@wp.func
def catmull_rom(phase: wp.array(dtype=real), value: wp.array2d(dtype=real), w: int, start: int, count: int,
                t: real) -> real:
    """Catmull-Rom spline through knots (phase[i], value[w, i]), i in [start, start + count); held constant
    before the first and after the last knot (Cartwheel's evaluate_catmull_rom, tension 0)."""
    last = start + count - 1
    if count == 1 or t <= phase[start]:
        return value[w, start]
    if t >= phase[last]:
        return value[w, last]
    j = start + 1
    while phase[j] <= t:
        j += 1
    i1 = j - 1
    i0 = wp.max(i1 - 1, start)
    i3 = wp.min(j + 1, last)
    t0 = phase[i0]
    t1 = phase[i1]
    t2 = phase[j]
    t3 = phase[i3]
    p0 = value[w, i0]
    p1 = value[w, i1]
    p2 = value[w, j]
    p3 = value[w, i3]
    h = t2 - t1
    m1 = (p2 - p0) / wp.max(t2 - t0, real(1e-9)) * h
    m2 = (p3 - p1) / wp.max(t3 - t1, real(1e-9)) * h
    u = (t - t1) / h
    u2 = u * u
    u3 = u2 * u
    return (real(2.0) * u3 - real(3.0) * u2 + ONE) * p1 + (u3 - real(2.0) * u2 + u) * m1 \
        + (real(3.0) * u2 - real(2.0) * u3) * p2 + (u3 - u2) * m2


@wp.func
def quat_axis_angle(axis: vec3, angle: real) -> vec4:
    s = wp.sin(real(0.5) * angle)
    return vec4(wp.cos(real(0.5) * angle), s * axis[0], s * axis[1], s * axis[2])


@wp.func
def com_state(w: int, m: ModelArrays, st: StateArrays, scr: Scratch, com_vel: bool) -> vec6:
    """Whole-body COM position (first 3) and velocity (last 3; zero unless ``com_vel``)."""
    nb = m.body_parent.shape[0]
    o = vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])
    total = ZERO
    mc = vec3()
    mv = vec3()
    for i in range(nb):
        mass = m.body_mass[w, i]
        c = scr.pos[w, i] + scr.rot[w, i] * m.body_com[w, i]
        total += mass
        mc += mass * c
        if com_vel:
            v = scr.v[w, i]
            mv += mass * (lin(v) + wp.cross(ang(v), c - o))
    c = mc / total
    vc = mv / total
    return vec6(c[0], c[1], c[2], vc[0], vc[1], vc[2])


@wp.func
def foot_vertical_force(m: ModelArrays, scr: Scratch, w: int, foot: int) -> real:
    f = ZERO
    for k in range(m.contact_body.shape[0]):
        if m.contact_body[k] == foot:
            f += scr.contact_force[w, k][1]
    return f


@wp.func
def clamp_axes(t: vec3, scale: vec3, limit: real) -> vec3:
    return vec3(wp.clamp(t[0] * scale[0], -limit, limit), wp.clamp(t[1] * scale[1], -limit, limit),
                wp.clamp(t[2] * scale[2], -limit, limit))


@wp.func
def add_leg_force(w: int, m: ModelArrays, scr: Scratch, cs: ControllerState, p: vec3, force: vec3, foot: int,
                  hip: int, sign: real):
    """Jacobian transpose of a force at point p [m] through one leg: every joint from ``foot`` up to ``hip`` adds
    sign · (p − o_j) × force to cs.tau_world (sign +1: the force acts on the foot's side of the chain, the pelvis
    the base; −1: on the pelvis's side, the foot the base)."""
    b = foot
    for _i in range(m.body_parent.shape[0]):
        cs.tau_world[w, b] = cs.tau_world[w, b] + sign * wp.cross(p - scr.pos[w, b], force)
        if b == hip or b <= 0:
            break
        b = m.body_parent[b]


@wp.func
def swing_clearance(w: int, m: ModelArrays, st: StateArrays, scr: Scratch, c: ControllerArrays,
                    cs: ControllerState, swing_foot: int, swing_hip: int):
    """Add to cs.tau_world the swing leg's share of an upward force on the swing foot's lowest contact point."""
    cl = c.clearance[w]
    if cl[3] <= ZERO:
        return
    win = c.clearance_phase[w]
    phase = cs.phase[w]
    if phase <= win[0] or phase >= win[1]:
        return
    y_low = real(1.0e9)
    p = vec3()
    for k in range(m.contact_body.shape[0]):
        if m.contact_body[k] == swing_foot:
            pk = scr.pos[w, swing_foot] + scr.rot[w, swing_foot] * m.contact_pos[k]
            if pk[1] < y_low:
                y_low = pk[1]
                p = pk
    if y_low > real(1.0e8):
        return
    height = cl[0] * wp.sin(real(3.141592653589793) * (phase - win[0]) / (win[1] - win[0]))
    o = vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])
    vf = scr.v[w, swing_foot]
    vy = (lin(vf) + wp.cross(ang(vf), p - o))[1]
    force = vec3(ZERO, wp.clamp(cl[1] * (height - y_low) - cl[2] * vy, ZERO, cl[3]), ZERO)
    add_leg_force(w, m, scr, cs, p, force, swing_foot, swing_hip, ONE)


@wp.func
def stance_support(w: int, m: ModelArrays, opt: Options, scr: Scratch, c: ControllerArrays, cs: ControllerState,
                   share: real, stance_foot: int, stance_hip: int):
    """Gravity compensation (Coros et al. 2010) through the stance leg: the joints from the stance foot up to the
    stance hip carry ``share`` (the stance foot's fraction of the sensed vertical ground force) of the virtual
    force −fraction · g · (mass above the stance foot) at that mass's centre (the foot is the base)."""
    frac = c.support[w]
    if frac <= ZERO or share <= ZERO:
        return
    total = ZERO
    mc = vec3()
    for i in range(m.body_parent.shape[0]):
        if i != stance_foot:
            mass = m.body_mass[w, i]
            total += mass
            mc += mass * (scr.pos[w, i] + scr.rot[w, i] * m.body_com[w, i])
    force = -(frac * share * total) * opt.gravity
    add_leg_force(w, m, scr, cs, mc / total, force, stance_foot, stance_hip, -ONE)


@wp.func
def simbicon_torques(w: int, m: ModelArrays, opt: Options, st: StateArrays, scr: Scratch, c: ControllerArrays,
                     cs: ControllerState):
    """Controller torques of the current state into scr.tau_ctrl (generalized forces, MuJoCo layout)."""
    nb = m.body_parent.shape[0]
    nv = scr.tau_ctrl.shape[1]
    for j in range(nv):
        scr.tau_ctrl[w, j] = ZERO
        scr.ctrl_kp[w, j] = ZERO
        scr.ctrl_kd[w, j] = ZERO
    stance = cs.stance[w]
    state = cs.fsm_state[w]
    phi = wp.min(cs.phase[w], ONE)

    cv6 = com_state(w, m, st, scr, True)
    com = vec3(cv6[0], cv6[1], cv6[2])
    vcom = vec3(cv6[3], cv6[4], cv6[5])
    cs.com[w] = com
    R0 = scr.rot[w, 0]
    Rh = rot_y(heading_of(R0))
    stance_foot = c.foot_left
    stance_hip = c.hip_left
    swing_hip = c.hip_right
    if stance == 1:
        stance_foot = c.foot_right
        stance_hip = c.hip_right
        swing_hip = c.hip_left
    d = wp.transpose(Rh) * (com - scr.pos[w, stance_foot])
    v = wp.transpose(Rh) * vcom

    # targets: identity (zero pose) relative to the parent unless a trajectory says otherwise
    identity = vec4(ONE, ZERO, ZERO, ZERO)
    for i in range(nb):
        cs.target[w, i] = identity
    root_target = identity
    char_frame = wp.uint64(0)  # bit i: body i's target is heading-relative
    t_start = c.state_traj_start[state]
    for t in range(t_start, t_start + c.state_traj_count[state]):
        body = c.traj_body_left[t]
        if stance == 1:
            body = c.traj_body_right[t]
        q = identity
        for k in range(c.traj_comp_start[t], c.traj_comp_start[t] + c.traj_comp_count[t]):
            angle = c.comp_offset[w, k] + c.comp_scale[w, k] * catmull_rom(
                c.knot_phase, c.knot_value, w, c.comp_knot_start[k], c.comp_knot_count[k], phi)
            rev = c.comp_reverse[k]
            if (rev == 1 and stance == 0) or (rev == 2 and stance == 1):
                angle = -angle
            if c.comp_has_feedback[k] != 0:
                a = c.comp_fb_axis[k]
                lim = c.comp_fb_limits[k]
                angle += c.comp_cd[w, k] * wp.clamp(wp.dot(d, a), lim[0], lim[1]) \
                    + c.comp_cv[w, k] * wp.clamp(wp.dot(v, a), lim[2], lim[3])
            q = quat_mul(quat_axis_angle(c.comp_axis[k], angle), q)
        if body == 0:
            root_target = q
        else:
            cs.target[w, body] = q
            if c.traj_frame[t] == 1:
                char_frame = char_frame | (wp.uint64(1) << wp.uint64(body))
    char_frame = char_frame | (wp.uint64(1) << wp.uint64(swing_hip))  # the swing hip is always heading-relative

    # PD torques of every joint, world axes
    for i in range(1, nb):
        par = m.body_parent[i]
        Ri = scr.rot[w, i]
        R_jf = scr.rot[w, par] * m.joint_rot_parent[i]
        Rd = quat_to_mat(cs.target[w, i])
        R_joint_d = wp.transpose(m.joint_rot_parent[i]) * Rd
        if (char_frame >> wp.uint64(i)) & wp.uint64(1) != wp.uint64(0):
            R_joint_d = wp.transpose(R_jf) * Rh * Rd
            cs.target[w, i] = rot_to_quat(R_joint_d)
        R_joint = wp.transpose(R_jf) * Ri
        err = quat_to_rotvec(rot_to_quat(wp.transpose(R_joint) * R_joint_d))
        w_rel = wp.transpose(Ri) * (ang(scr.v[w, i]) - ang(scr.v[w, par]))
        tau_c = clamp_axes(c.kp[w, i] * err - c.kd[w, i] * w_rel, c.joint_torque_scale[i], c.joint_max_torque[i])
        tau = Ri * tau_c
        jt = m.joint_type[i]
        if jt != JOINT_BALL:
            # only the part along the joint's axes acts (hinge: 1, universal: 2 axes)
            S = scr.S[w, i]
            a0 = vec3(S[0, 0], S[1, 0], S[2, 0])
            a1 = vec3(S[0, 1], S[1, 1], S[2, 1])
            tau = wp.dot(tau, a0) * a0
            if jt != JOINT_HINGE:
                tau = tau + wp.dot(Ri * tau_c, a1) * a1
        cs.tau_world[w, i] = tau

    ff = cs.foot_force[w]  # sensed after the previous step
    f_stance = ff[0]
    f_swing = ff[1]
    swing_foot = c.foot_right
    if stance == 1:
        f_stance = ff[1]
        f_swing = ff[0]
        swing_foot = c.foot_left
    loaded = f_stance + f_swing > real(1e-6)
    r = ZERO  # the stance foot's share of the vertical ground force
    if loaded:
        r = f_stance / (f_stance + f_swing)
    swing_clearance(w, m, st, scr, c, cs, swing_foot, swing_hip)
    stance_support(w, m, opt, scr, c, cs, r, stance_foot, stance_hip)

    # pelvis in the world frame, realized through the hips (SIMBICON's stance-hip rule, Cartwheel's split)
    Rd0 = rot_y(c.desired_heading[w]) * quat_to_mat(root_target)
    cs.target[w, 0] = rot_to_quat(Rd0)
    err0 = quat_to_rotvec(rot_to_quat(wp.transpose(R0) * Rd0))
    w0 = wp.transpose(R0) * ang(scr.v[w, 0])
    tau_root = R0 * clamp_axes(c.kp[w, 0] * err0 - c.kd[w, 0] * w0, c.joint_torque_scale[0], c.joint_max_torque[0])
    if loaded:
        makeup = -tau_root
        for i in range(1, nb):
            if m.body_parent[i] == 0:
                makeup = makeup - cs.tau_world[w, i]
        for side in range(2):
            hip = stance_hip
            share = r
            if side == 1:
                hip = swing_hip
                share = ONE - r
            R_hip = scr.rot[w, hip]
            t_hip = wp.transpose(R_hip) * (cs.tau_world[w, hip] + share * makeup)
            tmax = c.joint_max_torque[hip]
            t_hip = vec3(wp.clamp(t_hip[0], -tmax, tmax), wp.clamp(t_hip[1], -tmax, tmax),
                         wp.clamp(t_hip[2], -tmax, tmax))
            cs.tau_world[w, hip] = R_hip * t_hip

    # fade out as the pelvis drops, then map to generalized forces
    fade = wp.clamp((scr.pos[w, 0][1] - c.fade_end) / (c.fade_start - c.fade_end), ZERO, ONE)
    # ... and give the engine each joint's own PD stiffness and damping per DOF, so that it integrates them
    # implicitly (the stance-hip makeup and the root torque stay explicit)
    for i in range(1, nb):
        tau = fade * cs.tau_world[w, i]
        vs = m.v_start[i]
        jt = m.joint_type[i]
        S = scr.S[w, i]
        Ri = scr.rot[w, i]
        sc = c.joint_torque_scale[i]
        kp = fade * c.kp[w, i]
        kd = fade * c.kd[w, i]
        if jt == JOINT_BALL:
            tc = wp.transpose(Ri) * tau
            for k in range(3):
                scr.tau_ctrl[w, vs + k] = tc[k]
                scr.ctrl_kp[w, vs + k] = kp * sc[k]
                scr.ctrl_kd[w, vs + k] = kd * sc[k]
        else:
            nd = 2
            if jt == JOINT_HINGE:
                nd = 1
            for k in range(nd):
                a = vec3(S[0, k], S[1, k], S[2, k])
                ac = wp.transpose(Ri) * a
                s_eff = sc[0] * ac[0] * ac[0] + sc[1] * ac[1] * ac[1] + sc[2] * ac[2] * ac[2]
                scr.tau_ctrl[w, vs + k] = wp.dot(tau, a)
                scr.ctrl_kp[w, vs + k] = kp * s_eff
                scr.ctrl_kd[w, vs + k] = kd * s_eff


@wp.func
def simbicon_advance(w: int, m: ModelArrays, opt: Options, st: StateArrays, scr: Scratch, c: ControllerArrays,
                     cs: ControllerState):
    """After a step: advance the phase, take transitions at foot contact or time-out, check termination."""
    state = cs.fsm_state[w]
    stance0 = cs.stance[w]
    stance = stance0
    phase = cs.phase[w] + opt.dt / c.state_duration[w, state]
    swing_foot = c.foot_right
    stance_foot = c.foot_left
    if stance == 1:
        swing_foot = c.foot_left
        stance_foot = c.foot_right
    f_left = foot_vertical_force(m, scr, w, c.foot_left)
    f_right = foot_vertical_force(m, scr, w, c.foot_right)
    cs.foot_force[w] = vec2(f_left, f_right)
    if f_left + f_right > ZERO:
        cs.airborne[w] = ZERO
    else:
        cs.airborne[w] = cs.airborne[w] + opt.dt
    f_swing = f_right
    if stance == 1:
        f_swing = f_left
    transition = phase >= ONE
    if c.state_transition[state] == 0:
        if phase > c.state_min_phase[state] and f_swing > c.state_min_force[state]:
            transition = True
    if transition:
        nxt = c.state_next[state]
        rule = c.state_stance[nxt]
        if rule == 0:
            stance = 0
        elif rule == 1:
            stance = 1
        elif rule == 2:
            stance = 1 - stance
        cs.fsm_state[w] = nxt
        cs.stance[w] = stance
        cs.steps[w] = cs.steps[w] + 1
        phase = ZERO
    cs.phase[w] = phase

    # termination (on the state evaluated at the start of this step)
    reason = int(0)
    if not wp.isfinite(st.qpos[w, 0] + st.qpos[w, 1] + st.qpos[w, 2] + st.qvel[w, 0]):
        reason = TERM_NONFINITE
    elif cs.com[w][1] < c.fall_fraction * cs.com0_y[w]:
        reason = TERM_FALL
    elif (c.max_airborne > ZERO and cs.airborne[w] > c.max_airborne) or (
            c.rise_fraction > ZERO and cs.com[w][1] > c.rise_fraction * cs.com0_y[w]):
        reason = TERM_FLIGHT
    else:
        if c.body_contact != 0:
            for p in range(c.probe_body.shape[0]):
                b = c.probe_body[p]
                y = (scr.pos[w, b] + scr.rot[w, b] * c.probe_pos[p])[1] - c.probe_radius[p]
                if y < ZERO:
                    reason = TERM_BODY_CONTACT
        if reason == 0 and c.max_heading_dev > ZERO:
            if wp.abs(wrap_angle(heading_of(scr.rot[w, 0]) - c.desired_heading[w])) > c.max_heading_dev:
                reason = TERM_HEADING
        if reason == 0 and c.leg_crossing != 0:
            Rh = rot_y(heading_of(scr.rot[w, 0]))
            dx = (wp.transpose(Rh) * (scr.pos[w, swing_foot] - scr.pos[w, stance_foot]))[0]
            # in left stance the swing (right) ankle must stay at smaller x (the character's right)
            if (stance0 == 0 and dx > real(0.02)) or (stance0 == 1 and dx < real(-0.02)):
                reason = TERM_LEG_CROSSING
    if reason != 0:
        cs.terminated[w] = reason
        cs.term_time[w] = st.time[w]
