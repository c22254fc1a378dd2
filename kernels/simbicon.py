"""SIMBICON control for one world (Warp functions): targets from phase-parameterized trajectories with balance
feedback, PD torques with the world-frame root and the stance-hip rule, the finite-state machine, termination.
Semantics: :mod:`warpgait.controller`."""

import warp as wp

from .spatial import (ONE, ZERO, ang, heading_of, lin, quat_mul, quat_to_mat, quat_to_rotvec, rot_to_quat, rot_y,
                      wrap_angle)
from .articulation import joint_ndof
from .types import (JOINT_BALL, JOINT_HINGE, TERM_BODY_CONTACT, TERM_FALL, TERM_FLIGHT, TERM_HEADING, TERM_LEG_CROSSING,
                    TERM_NONFINITE, ControllerArrays, ControllerState, ModelArrays, Options, Scratch, StateArrays,
                    mat33, mat63, real, vec2, vec3, vec4, vec6)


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
def body_com_terms(m: ModelArrays, w: int, i: int, R: mat33, p: vec3, v: vec6, o: vec3):
    """Body ``i``'s mass [kg], COM [m] and COM velocity [m/s] (world) from its rotation, origin and spatial
    velocity about o."""
    c = p + R * m.body_com[w, i]
    return m.body_mass[w, i], c, lin(v) + wp.cross(ang(v), c - o)


@wp.func
def com_state(w: int, m: ModelArrays, st: StateArrays, scr: Scratch, com_vel: bool) -> vec6:
    """Whole-body COM position (first 3) and velocity (last 3; zero unless ``com_vel``)."""
    nb = m.body_parent.shape[0]
    o = vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])
    total = ZERO
    mc = vec3()
    mv = vec3()
    for i in range(nb):
        mass, c, vc = body_com_terms(m, w, i, scr.rot[w, i], scr.pos[w, i], scr.v[w, i], o)
        total += mass
        mc += mass * c
        if com_vel:
            mv += mass * vc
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
def stance_bodies(c: ControllerArrays, stance: int):
    """(stance foot, stance hip, swing foot, swing hip) body indices in ``stance`` (0 left, 1 right)."""
    if stance == 1:
        return c.foot_right, c.hip_right, c.foot_left, c.hip_left
    return c.foot_left, c.hip_left, c.foot_right, c.hip_right


@wp.func
def trajectory_body(c: ControllerArrays, t: int, stance: int) -> int:
    """The body (joint) trajectory ``t`` drives in ``stance``; 0 = the root target."""
    if stance == 1:
        return c.traj_body_right[t]
    return c.traj_body_left[t]


@wp.func
def trajectory_rotation(c: ControllerArrays, w: int, t: int, stance: int, phi: real, d: vec3, v: vec3) -> vec4:
    """Trajectory ``t``'s desired rotation at phase ``phi``: its components' spline angles (mirrored by stance
    where asked) plus balance feedback on the COM offset ``d`` [m] and velocity ``v`` [m/s] (heading frame)."""
    q = vec4(ONE, ZERO, ZERO, ZERO)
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
    return q


@wp.func
def joint_pd_torque(m: ModelArrays, c: ControllerArrays, w: int, i: int, Ri: mat33, Rp: mat33, v_i: vec6,
                    v_p: vec6, S: mat63, target: vec4, heading_frame: bool, Rh: mat33):
    """Joint ``i``'s PD torque [N·m] in world axes toward ``target`` (relative to the parent, or to the heading
    frame ``Rh`` when ``heading_frame``), limited per axis and projected on a hinge's or universal joint's axes;
    and the target as a joint-frame rotation when it was heading-relative (else ``target`` unchanged)."""
    R_jf = Rp * m.joint_rot_parent[i]
    Rd = quat_to_mat(target)
    R_joint_d = wp.transpose(m.joint_rot_parent[i]) * Rd
    target_out = target
    if heading_frame:
        R_joint_d = wp.transpose(R_jf) * Rh * Rd
        target_out = rot_to_quat(R_joint_d)
    R_joint = wp.transpose(R_jf) * Ri
    err = quat_to_rotvec(rot_to_quat(wp.transpose(R_joint) * R_joint_d))
    w_rel = wp.transpose(Ri) * (ang(v_i) - ang(v_p))
    tau_c = clamp_axes(c.kp[w, i] * err - c.kd[w, i] * w_rel, c.joint_torque_scale[i], c.joint_max_torque[i])
    tau = Ri * tau_c
    jt = m.joint_type[i]
    if jt != JOINT_BALL:
        # only the part along the joint's axes acts (hinge: 1, universal: 2 axes)
        a0 = vec3(S[0, 0], S[1, 0], S[2, 0])
        a1 = vec3(S[0, 1], S[1, 1], S[2, 1])
        tau = wp.dot(tau, a0) * a0
        if jt != JOINT_HINGE:
            tau = tau + wp.dot(Ri * tau_c, a1) * a1
    return tau, target_out


@wp.func
def on_leg_chain(m: ModelArrays, i: int, foot: int, hip: int) -> bool:
    """Whether body ``i`` is one of the joints from ``foot`` up to ``hip`` (see :func:`add_leg_force`)."""
    b = foot
    for _i in range(m.body_parent.shape[0]):
        if b == i:
            return True
        if b == hip or b <= 0:
            return False
        b = m.body_parent[b]
    return False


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
def lowest_contact_point(m: ModelArrays, foot: int, Rf: mat33, pf: vec3):
    """(height [m], world position [m]) of ``foot``'s lowest contact point from its rotation and origin (height 1e9
    when it has none)."""
    y_low = real(1.0e9)
    p = vec3()
    for k in range(m.contact_body.shape[0]):
        if m.contact_body[k] == foot:
            pk = pf + Rf * m.contact_pos[k]
            if pk[1] < y_low:
                y_low = pk[1]
                p = pk
    return y_low, p


@wp.func
def clearance_force(m: ModelArrays, c: ControllerArrays, w: int, phase: real, swing_foot: int, Rf: mat33,
                    pf: vec3, vf: vec6, o: vec3):
    """The swing-foot clearance force: (1 when it acts, its point = the swing foot's lowest contact point [m],
    the upward force [N]) from the foot's rotation, origin and spatial velocity."""
    cl = c.clearance[w]
    win = c.clearance_phase[w]
    if cl[3] <= ZERO or phase <= win[0] or phase >= win[1]:
        return int(0), vec3(), vec3()
    y_low, p = lowest_contact_point(m, swing_foot, Rf, pf)
    if y_low > real(1.0e8):
        return int(0), p, vec3()
    height = cl[0] * wp.sin(real(3.141592653589793) * (phase - win[0]) / (win[1] - win[0]))
    vy = (lin(vf) + wp.cross(ang(vf), p - o))[1]
    return int(1), p, vec3(ZERO, wp.clamp(cl[1] * (height - y_low) - cl[2] * vy, ZERO, cl[3]), ZERO)


@wp.func
def quat_between(u: vec3, t: vec3) -> vec4:
    """The shortest rotation (unit quaternion) turning direction ``u`` onto direction ``t`` (identity when
    either is zero or they are opposite)."""
    lu = wp.length(u)
    lt = wp.length(t)
    if lu < real(1e-9) or lt < real(1e-9):
        return vec4(ONE, ZERO, ZERO, ZERO)
    a = u / lu
    b = t / lt
    x = wp.cross(a, b)
    q = vec4(ONE + wp.dot(a, b), x[0], x[1], x[2])
    n = wp.length(q)
    if n < real(1e-9):
        return vec4(ONE, ZERO, ZERO, ZERO)
    return q / n


@wp.func
def swing_leg_lift(m: ModelArrays, c: ControllerArrays, w: int, phase: real, thigh: int, shank: int, foot: int,
                   Rh: mat33, R_pelvis: mat33, p_pelvis: vec3, R_foot: mat33, p_foot: vec3, q_hip: vec4,
                   q_knee: vec4):
    """The swing leg's hip and knee targets lifted by inverse kinematics so that its foot clears a height curve
    h(φ): (1 when they changed, the hip's heading-relative target, the knee's parent-relative target).

    Where the trajectories' own targets (``q_hip`` relative to the heading frame ``Rh``, ``q_knee`` to the thigh)
    would put the ankle lower than the height its foot's lowest contact point needs — h(φ) plus that point's
    current depth below the ankle — the ankle's target moves up by a weight (0…1) of the difference,
    its horizontal place kept (the balance feedback lives there): the knee bends about its hinge until the hip–ankle
    distance is the new one, and the thigh turns by the shortest rotation that points the leg at the new place.
    ``c.swing_lift[w]``: (weight, peak height h [m], phase start, phase end) of h(φ) = h·sin(π(φ − start) / (end −
    start)) inside the window."""
    lift_w = c.swing_lift[w]
    weight = lift_w[0]
    if weight <= ZERO or lift_w[1] <= ZERO or phase <= lift_w[2] or phase >= lift_w[3] \
            or m.joint_type[shank] != JOINT_HINGE:
        return int(0), q_hip, q_knee
    y_low, _p_low = lowest_contact_point(m, foot, R_foot, p_foot)
    if y_low > real(1.0e8):
        return int(0), q_hip, q_knee
    ankle_now = p_foot + R_foot * m.joint_pos_child[foot]
    need_y = lift_w[1] * wp.sin(real(3.141592653589793) * (phase - lift_w[2]) / (lift_w[3] - lift_w[2])) \
        + (ankle_now[1] - y_low)
    hip = p_pelvis + R_pelvis * m.joint_pos_parent[thigh]
    T = Rh * quat_to_mat(q_hip)  # the thigh's desired world rotation
    Kd = quat_to_mat(q_knee)
    k = m.joint_pos_parent[shank] - m.joint_pos_child[thigh]  # hip → knee, thigh frame
    a = Kd * (m.joint_pos_parent[foot] - m.joint_pos_child[shank])  # knee → ankle at the knee's target, thigh frame
    u = T * (k + a)  # hip → ankle at the targets, world
    lift = weight * (need_y - (hip[1] + u[1]))
    if lift <= ZERO:
        return int(0), q_hip, q_knee
    t = vec3(u[0], u[1] + lift, u[2])
    r = wp.length(t)
    # the knee's hinge angle change delta: |k + rot(n, delta) a| = r, i.e. A cos(delta) + B sin(delta) = C
    n = wp.normalize(m.joint_rot_parent[shank] * m.joint_axis0[shank])
    nk = wp.dot(n, k)
    na = wp.dot(n, a)
    A = wp.dot(k, a) - nk * na
    B = wp.dot(k, wp.cross(n, a))
    C = real(0.5) * (r * r - wp.dot(k, k) - wp.dot(a, a)) - nk * na
    R = wp.sqrt(A * A + B * B)
    if R < real(1e-9):
        return int(0), q_hip, q_knee
    base = wp.atan2(B, A)
    spread = wp.acos(wp.clamp(C / R, -ONE, ONE))
    d1 = wrap_angle(base + spread)
    d2 = wrap_angle(base - spread)
    delta = d1
    if wp.abs(d2) < wp.abs(d1):
        delta = d2
    q_turn = quat_axis_angle(n, delta)
    leg = k + quat_to_mat(q_turn) * a  # hip → ankle with the new knee, thigh frame
    T_new = quat_to_mat(quat_between(T * leg, t)) * T
    return int(1), rot_to_quat(wp.transpose(Rh) * T_new), quat_mul(q_turn, q_knee)


@wp.func
def swing_clearance(w: int, m: ModelArrays, st: StateArrays, scr: Scratch, c: ControllerArrays,
                    cs: ControllerState, swing_foot: int, swing_hip: int):
    """Add to cs.tau_world the swing leg's share of an upward force on the swing foot's lowest contact point."""
    o = vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])
    acts, p, force = clearance_force(m, c, w, cs.phase[w], swing_foot, scr.rot[w, swing_foot],
                                     scr.pos[w, swing_foot], scr.v[w, swing_foot], o)
    if acts != 0:
        add_leg_force(w, m, scr, cs, p, force, swing_foot, swing_hip, ONE)


@wp.func
def stance_force_acts(c: ControllerArrays, w: int, share: real):
    """Whether the stance leg carries a virtual force this step: gravity compensation or speed control on, and the
    stance foot loaded (``share`` > 0)."""
    return (c.support[w] > ZERO or c.speed_control[w][1] > ZERO) and share > ZERO


@wp.func
def support_force(opt: Options, c: ControllerArrays, w: int, share: real, total: real, mc: vec3, vcom: vec3,
                  Rh: mat33):
    """The stance leg's virtual force: (its point [m], its force [N]) — the gravity compensation, −fraction ·
    ``total`` · g, plus the speed control's forward force, gain · ``total`` · (speed − the COM velocity ``vcom``
    [m/s] along the heading frame ``Rh``'s forward axis) clamped to ±max force [N], both times ``share`` (the stance
    foot's fraction of the vertical ground force), at the centre ``mc`` / ``total`` of the mass ``total`` [kg]
    above the stance foot (``mc``: its moment [kg·m])."""
    force = -(c.support[w] * share * total) * opt.gravity
    sp = c.speed_control[w]
    if sp[1] > ZERO:
        forward = Rh * vec3(ZERO, ZERO, ONE)
        f = wp.clamp(sp[1] * total * (sp[0] - wp.dot(vcom, forward)), -sp[2], sp[2])
        force = force + (share * f) * forward
    return mc / total, force


@wp.func
def stance_support(w: int, m: ModelArrays, opt: Options, scr: Scratch, c: ControllerArrays, cs: ControllerState,
                   share: real, stance_foot: int, stance_hip: int, vcom: vec3, Rh: mat33):
    """Gravity compensation and speed control (Coros et al. 2010) through the stance leg: the joints from the stance
    foot up to the stance hip carry ``share`` (the stance foot's fraction of the sensed vertical ground force) of the
    virtual force of :func:`support_force` at the centre of the mass above the stance foot (the foot is the base);
    ``vcom``: the COM velocity [m/s], ``Rh``: the heading frame."""
    if not stance_force_acts(c, w, share):
        return
    total = ZERO
    mc = vec3()
    for i in range(m.body_parent.shape[0]):
        if i != stance_foot:
            mass = m.body_mass[w, i]
            total += mass
            mc += mass * (scr.pos[w, i] + scr.rot[w, i] * m.body_com[w, i])
    point, force = support_force(opt, c, w, share, total, mc, vcom, Rh)
    add_leg_force(w, m, scr, cs, point, force, stance_foot, stance_hip, -ONE)


@wp.func
def stance_share(ff: vec2, stance: int):
    """(whether a foot carries load, the stance foot's share of the vertical ground force) from the sensed
    left and right foot forces ``ff`` [N]."""
    f_stance = ff[0]
    f_swing = ff[1]
    if stance == 1:
        f_stance = ff[1]
        f_swing = ff[0]
    loaded = f_stance + f_swing > real(1e-6)
    r = ZERO
    if loaded:
        r = f_stance / (f_stance + f_swing)
    return loaded, r


@wp.func
def root_pd_torque(c: ControllerArrays, w: int, root_target: vec4, R0: mat33, v0: vec6):
    """The pelvis's world-frame PD torque [N·m] (world axes) toward the desired heading and ``root_target``, and
    that desired rotation."""
    Rd0 = rot_y(c.desired_heading[w]) * quat_to_mat(root_target)
    err0 = quat_to_rotvec(rot_to_quat(wp.transpose(R0) * Rd0))
    w0 = wp.transpose(R0) * ang(v0)
    return R0 * clamp_axes(c.kp[w, 0] * err0 - c.kd[w, 0] * w0, c.joint_torque_scale[0], c.joint_max_torque[0]), Rd0


@wp.func
def hip_with_makeup(c: ControllerArrays, hip: int, R_hip: mat33, tau_hip: vec3, share: real, makeup: vec3) -> vec3:
    """A hip's torque [N·m, world] with its ``share`` of the pelvis's makeup torque, limited per hip axis."""
    t_hip = wp.transpose(R_hip) * (tau_hip + share * makeup)
    tmax = c.joint_max_torque[hip]
    t_hip = vec3(wp.clamp(t_hip[0], -tmax, tmax), wp.clamp(t_hip[1], -tmax, tmax), wp.clamp(t_hip[2], -tmax, tmax))
    return R_hip * t_hip


@wp.func
def control_fade(c: ControllerArrays, pelvis_y: real) -> real:
    """1 down to 0 as the pelvis drops from ``fade_start`` to ``fade_end`` [m]."""
    return wp.clamp((pelvis_y - c.fade_end) / (c.fade_start - c.fade_end), ZERO, ONE)


@wp.func
def joint_control(m: ModelArrays, c: ControllerArrays, w: int, i: int, S: mat63, Ri: mat33, tau_world: vec3,
                  fade: real):
    """Joint ``i``'s controller generalized force and its PD stiffness and damping per DOF (zero-padded to 3),
    for the engine's implicit integration, from its world torque and the fade."""
    tau = fade * tau_world
    jt = m.joint_type[i]
    sc = c.joint_torque_scale[i]
    kp = fade * c.kp[w, i]
    kd = fade * c.kd[w, i]
    t_out = vec3()
    kp_out = vec3()
    kd_out = vec3()
    if jt == JOINT_BALL:
        tc = wp.transpose(Ri) * tau
        for k in range(3):
            t_out[k] = tc[k]
            kp_out[k] = kp * sc[k]
            kd_out[k] = kd * sc[k]
    else:
        nd = 2
        if jt == JOINT_HINGE:
            nd = 1
        for k in range(2):  # a constant range, unrolled (S and the outputs stay in registers)
            if k < nd:
                a = vec3(S[0, k], S[1, k], S[2, k])
                ac = wp.transpose(Ri) * a
                s_eff = sc[0] * ac[0] * ac[0] + sc[1] * ac[1] * ac[1] + sc[2] * ac[2] * ac[2]
                t_out[k] = wp.dot(tau, a)
                kp_out[k] = kp * s_eff
                kd_out[k] = kd * s_eff
    return t_out, kp_out, kd_out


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
    stance_foot, stance_hip, swing_foot, swing_hip = stance_bodies(c, stance)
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
        body = trajectory_body(c, t, stance)
        q = trajectory_rotation(c, w, t, stance, phi, d, v)
        if body == 0:
            root_target = q
        else:
            cs.target[w, body] = q
            if c.traj_frame[t] == 1:
                char_frame = char_frame | (wp.uint64(1) << wp.uint64(body))
    char_frame = char_frame | (wp.uint64(1) << wp.uint64(swing_hip))  # the swing hip is always heading-relative
    # the swing leg's targets lifted where the foot would not clear the lift's height curve
    swing_knee = m.body_parent[swing_foot]
    if swing_knee > 0 and m.body_parent[swing_knee] == swing_hip \
            and (char_frame >> wp.uint64(swing_knee)) & wp.uint64(1) == wp.uint64(0):
        par_hip = m.body_parent[swing_hip]
        lifted, q_hip, q_knee = swing_leg_lift(m, c, w, phi, swing_hip, swing_knee, swing_foot, Rh,
                                               scr.rot[w, par_hip], scr.pos[w, par_hip], scr.rot[w, swing_foot],
                                               scr.pos[w, swing_foot], cs.target[w, swing_hip],
                                               cs.target[w, swing_knee])
        if lifted != 0:
            cs.target[w, swing_hip] = q_hip
            cs.target[w, swing_knee] = q_knee

    # PD torques of every joint, world axes
    for i in range(1, nb):
        par = m.body_parent[i]
        tau, target = joint_pd_torque(m, c, w, i, scr.rot[w, i], scr.rot[w, par], scr.v[w, i], scr.v[w, par],
                                      scr.S[w, i], cs.target[w, i],
                                      (char_frame >> wp.uint64(i)) & wp.uint64(1) != wp.uint64(0), Rh)
        cs.target[w, i] = target
        cs.tau_world[w, i] = tau

    loaded, r = stance_share(cs.foot_force[w], stance)  # sensed after the previous step
    swing_clearance(w, m, st, scr, c, cs, swing_foot, swing_hip)
    stance_support(w, m, opt, scr, c, cs, r, stance_foot, stance_hip, vcom, Rh)

    # pelvis in the world frame, realized through the hips (SIMBICON's stance-hip rule, Cartwheel's split)
    tau_root, Rd0 = root_pd_torque(c, w, root_target, R0, scr.v[w, 0])
    cs.target[w, 0] = rot_to_quat(Rd0)
    if loaded:
        makeup = -tau_root
        for i in range(1, nb):
            if m.body_parent[i] == 0:
                makeup = makeup - cs.tau_world[w, i]
        cs.tau_world[w, stance_hip] = hip_with_makeup(c, stance_hip, scr.rot[w, stance_hip],
                                                      cs.tau_world[w, stance_hip], r, makeup)
        cs.tau_world[w, swing_hip] = hip_with_makeup(c, swing_hip, scr.rot[w, swing_hip],
                                                     cs.tau_world[w, swing_hip], ONE - r, makeup)

    # fade out as the pelvis drops, then map to generalized forces, and give the engine each joint's own PD
    # stiffness and damping per DOF, so that it integrates them implicitly (the stance-hip makeup and the root
    # torque stay explicit)
    fade = control_fade(c, scr.pos[w, 0][1])
    for i in range(1, nb):
        t_out, kp_out, kd_out = joint_control(m, c, w, i, scr.S[w, i], scr.rot[w, i], cs.tau_world[w, i], fade)
        vs = m.v_start[i]
        for k in range(joint_ndof(m.joint_type[i])):
            scr.tau_ctrl[w, vs + k] = t_out[k]
            scr.ctrl_kp[w, vs + k] = kp_out[k]
            scr.ctrl_kd[w, vs + k] = kd_out[k]


@wp.func
def fsm_transition(c: ControllerArrays, state: int, stance: int, phase: real, f_swing: real):
    """The FSM after a step: (state, stance, 1 if it transitioned, phase) from the advanced ``phase`` and the
    swing foot's vertical ground force [N]."""
    transition = phase >= ONE
    if c.state_transition[state] == 0:
        if phase > c.state_min_phase[state] and f_swing > c.state_min_force[state]:
            transition = True
    if transition:
        nxt = c.state_next[state]
        rule = c.state_stance[nxt]
        new_stance = stance
        if rule == 0:
            new_stance = 0
        elif rule == 1:
            new_stance = 1
        elif rule == 2:
            new_stance = 1 - stance
        return nxt, new_stance, int(1), ZERO
    return state, stance, int(0), phase


@wp.func
def termination_reason(c: ControllerArrays, w: int, finite: bool, com_y: real, com0_y: real, airborne: real,
                       probe_below: bool, R0: mat33, swing_pos: vec3, stance_pos: vec3, stance0: int) -> int:
    """TERM_* of a world after a step (0: running), from the new root state's finiteness, the COM height [m] of the
    step's evaluation and its initial one, the time no foot carried load [s], whether a body probe went below the
    ground, the pelvis rotation and the feet's origins [m] in the stance ``stance0`` the step began with."""
    heading0 = ZERO
    Rh = wp.identity(3, dtype=real)
    if c.max_heading_dev > ZERO or c.leg_crossing != 0:  # only these checks need the heading
        heading0 = heading_of(R0)
        Rh = rot_y(heading0)
    return termination_reason_heading(c, w, finite, com_y, com0_y, airborne, probe_below, heading0, Rh, swing_pos,
                                      stance_pos, stance0)


@wp.func
def termination_reason_heading(c: ControllerArrays, w: int, finite: bool, com_y: real, com0_y: real,
                               airborne: real, probe_below: bool, heading0: real, Rh: mat33, swing_pos: vec3,
                               stance_pos: vec3, stance0: int) -> int:
    """:func:`termination_reason` with the pelvis heading ``heading0`` [rad] and its frame ``Rh`` already at hand
    (the block kernel has the controller's, from the same pose)."""
    if not finite:
        return TERM_NONFINITE
    if com_y < c.fall_fraction * com0_y:
        return TERM_FALL
    if (c.max_airborne > ZERO and airborne > c.max_airborne) or (
            c.rise_fraction > ZERO and com_y > c.rise_fraction * com0_y):
        return TERM_FLIGHT
    if c.body_contact != 0 and probe_below:
        return TERM_BODY_CONTACT
    if c.max_heading_dev > ZERO:
        if wp.abs(wrap_angle(heading0 - c.desired_heading[w])) > c.max_heading_dev:
            return TERM_HEADING
    if c.leg_crossing != 0:
        dx = (wp.transpose(Rh) * (swing_pos - stance_pos))[0]
        # in left stance the swing (right) ankle must stay at smaller x (the character's right)
        if (stance0 == 0 and dx > real(0.02)) or (stance0 == 1 and dx < real(-0.02)):
            return TERM_LEG_CROSSING
    return int(0)


@wp.func
def probe_below_ground(c: ControllerArrays, p: int, R: mat33, pos: vec3) -> bool:
    """Whether body probe ``p`` (a sphere on a non-foot body) reaches below the ground, from its body's pose."""
    return (pos + R * c.probe_pos[p])[1] - c.probe_radius[p] < ZERO


@wp.func
def advance_fsm(c: ControllerArrays, cs: ControllerState, w: int, dt: real, f_left: real, f_right: real) -> int:
    """After a step of ``dt`` [s] that ended with vertical ground forces ``f_left``, ``f_right`` [N] on the feet:
    sense them, count the time airborne, advance the phase and take a transition at foot contact or time-out.
    Returns the stance the step began with."""
    stance0 = cs.stance[w]
    advance_fsm_from(c, cs, w, dt, f_left, f_right, cs.fsm_state[w], stance0, cs.phase[w])
    return stance0


@wp.func
def advance_fsm_from(c: ControllerArrays, cs: ControllerState, w: int, dt: real, f_left: real, f_right: real,
                     state: int, stance0: int, phase0: real) -> real:
    """:func:`advance_fsm` from the FSM's state, stance and phase at the step's start, already read; returns the
    time [s] no foot has carried load after the step (as stored)."""
    phase = phase0 + dt / c.state_duration[w, state]
    cs.foot_force[w] = vec2(f_left, f_right)
    airborne = ZERO
    if not (f_left + f_right > ZERO):  # (a NaN force counts as no load, as before)
        airborne = cs.airborne[w] + dt
    cs.airborne[w] = airborne
    f_swing = f_right
    if stance0 == 1:
        f_swing = f_left
    nxt, stance, stepped, phase = fsm_transition(c, state, stance0, phase, f_swing)
    cs.fsm_state[w] = nxt
    cs.stance[w] = stance
    cs.steps[w] = cs.steps[w] + stepped
    cs.phase[w] = phase
    return airborne


@wp.func
def simbicon_advance(w: int, m: ModelArrays, opt: Options, st: StateArrays, scr: Scratch, c: ControllerArrays,
                     cs: ControllerState):
    """After a step: advance the phase, take transitions at foot contact or time-out, check termination."""
    stance0 = advance_fsm(c, cs, w, opt.dt, foot_vertical_force(m, scr, w, c.foot_left),
                          foot_vertical_force(m, scr, w, c.foot_right))
    stance_foot, _stance_hip, swing_foot, _swing_hip = stance_bodies(c, stance0)

    # termination (on the state evaluated at the start of this step)
    probe_below = bool(False)
    if c.body_contact != 0:
        for p in range(c.probe_body.shape[0]):
            b = c.probe_body[p]
            if probe_below_ground(c, p, scr.rot[w, b], scr.pos[w, b]):
                probe_below = True
    reason = termination_reason(c, w, wp.isfinite(st.qpos[w, 0] + st.qpos[w, 1] + st.qpos[w, 2] + st.qvel[w, 0]),
                                cs.com[w][1], cs.com0_y[w], cs.airborne[w], probe_below, scr.rot[w, 0],
                                scr.pos[w, swing_foot], scr.pos[w, stance_foot], stance0)
    if reason != 0:
        cs.terminated[w] = reason
        cs.term_time[w] = st.time[w]
