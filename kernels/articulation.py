"""Articulated-body dynamics for one world (Warp functions): kinematics, generalized and body forces,
Featherstone's articulated-body algorithm (ABA) and semi-implicit Euler integration.

Formulation: spatial vectors in world axes about the reference point o = the root body's origin at the
current instant. With world-aligned axes no coordinate transforms are needed between parent and child
(articulated inertias of children are added to their parent as they are), and with o at the root the
lever arms stay within the character's size wherever it walks. Motion subspaces move with the bodies:
S(t)·q̇ has the derivative v_parent ×m (S q̇) (plus, for a universal joint, s₀q̇₀ ×m s₁q̇₁), which is the
velocity-product term c of each body. The root's free joint uses MuJoCo's coordinates (linear velocity of
the root origin in world, angular velocity in the root frame).
"""

import warp as wp

from .spatial import (ONE, ZERO, ang, axis_angle_mat, cross_force, cross_motion, force_at, lin, mat63_cols, motion_axis, quat_conj, quat_integrate, quat_mul, quat_to_mat, quat_to_rotvec,
                      solve_spd66, spatial_inertia, sv)
from .types import (JOINT_BALL, JOINT_FREE, JOINT_HINGE, ControlArrays, ModelArrays, Options,
                    Scratch, StateArrays, mat13, mat16, mat33, mat63, mat66, real, vec3, vec4, vec6)


@wp.func
def joint_ndof(jt: int) -> int:
    if jt == JOINT_FREE:
        return 6
    if jt == JOINT_BALL:
        return 3
    if jt == JOINT_HINGE:
        return 1
    return 2


@wp.func
def read_quat(q: wp.array2d(dtype=real), w: int, k: int) -> vec4:
    return vec4(q[w, k], q[w, k + 1], q[w, k + 2], q[w, k + 3])


@wp.func
def read_dofs(qd: wp.array2d(dtype=real), w: int, k: int, n: int) -> vec3:
    """Up to 3 consecutive entries from column k, zero-padded to 3."""
    r = vec3()
    for j in range(3):  # a constant range, unrolled: r stays in registers (indexed at run time it would not)
        if j < n:
            r[j] = qd[w, k + j]
    return r


@wp.func
def root_origin(st: StateArrays, w: int) -> vec3:
    return vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])


@wp.func
def read_joint_coords(q: wp.array2d(dtype=real), w: int, qs: int, jt: int) -> vec4:
    """A non-root joint's position coordinates from column ``qs``: the quaternion of a ball joint, else the
    joint's 1–2 angles in the first components (the rest zero)."""
    if jt == JOINT_BALL:
        return read_quat(q, w, qs)
    r = vec4()
    n = joint_ndof(jt)
    for k in range(2):  # a hinge's or universal joint's 1-2 angles (a constant range: see read_dofs)
        if k < n:
            r[k] = q[w, qs + k]
    return r


@wp.func
def root_motion(p: vec3, quat: vec4, v_lin: vec3, w_local: vec3):
    """The free root's rotation, origin, spatial velocity and velocity-product acceleration from its MuJoCo
    coordinates (origin ``p`` [m], ``quat``, linear velocity [m/s] in world, angular velocity [rad/s] in the
    root frame)."""
    R = quat_to_mat(quat)
    omega = R * w_local
    return R, p, sv(omega, v_lin), sv(vec3(), -wp.cross(omega, v_lin))


@wp.func
def joint_rotations(m: ModelArrays, i: int, jt: int, qa: vec4):
    """Body ``i``'s joint rotations from its coordinates ``qa``, which need nothing of the parent: a ball joint's
    quaternion as a matrix, a hinge's rotation about its axis, a universal joint's two (the second identity
    otherwise). :func:`child_motion_from` composes them with the parent's pose; the block schedule computes them for
    every lane before its level loop (the trigonometry once, not once a level)."""
    J0 = wp.identity(3, dtype=real)
    J1 = wp.identity(3, dtype=real)
    if jt == JOINT_BALL:
        J0 = quat_to_mat(qa)
    elif jt == JOINT_HINGE:
        J0 = axis_angle_mat(m.joint_axis0[i], qa[0])
    else:
        J0 = axis_angle_mat(m.joint_axis0[i], qa[0])
        J1 = axis_angle_mat(m.joint_axis1[i], qa[1])
    return J0, J1


@wp.func
def child_motion_from(m: ModelArrays, i: int, jt: int, Rp: mat33, pos_p: vec3, v_par: vec6, o: vec3, J0: mat33,
                      J1: mat33, qd: vec3):
    """:func:`child_motion` from the joint's rotations (:func:`joint_rotations`)."""
    R_jf = Rp * m.joint_rot_parent[i]
    anchor = pos_p + Rp * m.joint_pos_parent[i]
    r = anchor - o
    zero6 = vec6()
    R = R_jf
    s0 = zero6
    s1 = zero6
    s2 = zero6
    if jt == JOINT_BALL:
        R = R_jf * J0
        s0 = motion_axis(vec3(R[0, 0], R[1, 0], R[2, 0]), r)
        s1 = motion_axis(vec3(R[0, 1], R[1, 1], R[2, 1]), r)
        s2 = motion_axis(vec3(R[0, 2], R[1, 2], R[2, 2]), r)
    elif jt == JOINT_HINGE:
        s0 = motion_axis(R_jf * m.joint_axis0[i], r)
        R = R_jf * J0
    else:
        s0 = motion_axis(R_jf * m.joint_axis0[i], r)
        R_mid = R_jf * J0
        s1 = motion_axis(R_mid * m.joint_axis1[i], r)
        R = R_mid * J1
    S = mat63_cols(s0, s1, s2)
    vJ = S * qd
    c = cross_motion(v_par, vJ)
    if jt != JOINT_BALL and jt != JOINT_HINGE:
        c = c + cross_motion(s0 * qd[0], s1 * qd[1])
    return R, anchor - R * m.joint_pos_child[i], S, v_par + vJ, c


@wp.func
def child_motion(m: ModelArrays, i: int, jt: int, Rp: mat33, pos_p: vec3, v_par: vec6, o: vec3, qa: vec4,
                 qd: vec3):
    """Body ``i``'s rotation, origin, motion subspace S, spatial velocity and velocity-product acceleration c
    from its parent's rotation, origin and spatial velocity and its joint's coordinates ``qa``
    (:func:`read_joint_coords`) and rates ``qd`` (zero-padded)."""
    J0, J1 = joint_rotations(m, i, jt, qa)
    return child_motion_from(m, i, jt, Rp, pos_p, v_par, o, J0, J1, qd)


@wp.func
def kinematics(w: int, m: ModelArrays, st: StateArrays, scr: Scratch):
    """Body poses, motion subspaces S, spatial velocities v and velocity-product accelerations c."""
    nb = m.body_parent.shape[0]
    o = root_origin(st, w)
    for i in range(nb):
        jt = m.joint_type[i]
        qs = m.q_start[i]
        vs = m.v_start[i]
        if jt == JOINT_FREE:
            R, p, v, c = root_motion(vec3(st.qpos[w, qs], st.qpos[w, qs + 1], st.qpos[w, qs + 2]),
                                     read_quat(st.qpos, w, qs + 3), read_dofs(st.qvel, w, vs, 3),
                                     read_dofs(st.qvel, w, vs + 3, 3))
            scr.rot[w, i] = R
            scr.pos[w, i] = p
            scr.S[w, i] = mat63()
            scr.v[w, i] = v
            scr.c[w, i] = c
        else:
            par = m.body_parent[i]
            R, p, S, v, c = child_motion(m, i, jt, scr.rot[w, par], scr.pos[w, par], scr.v[w, par], o,
                                         read_joint_coords(st.qpos, w, qs, jt),
                                         read_dofs(st.qvel, w, vs, joint_ndof(jt)))
            scr.rot[w, i] = R
            scr.pos[w, i] = p
            scr.S[w, i] = S
            scr.v[w, i] = v
            scr.c[w, i] = c


@wp.func
def limit_force(excess: real, rate: real, stiffness: real, damping: real) -> real:
    """Restoring force magnitude of a violated limit (excess > 0 into the violation, rate along it)."""
    f = stiffness * excess + damping * rate
    return wp.max(f, ZERO)


@wp.func
def joint_force(w: int, m: ModelArrays, opt: Options, ctl: ControlArrays, i: int, jt: int, qa: vec4, qd: vec3,
                tau_ctrl: vec3, kp_ctrl: vec3, kd_ctrl: vec3, h: real):
    """Generalized force of non-root joint ``i`` (zero-padded to 3): feed-forward + controller torques
    ``tau_ctrl`` + joint-space PD + viscous damping + limit penalties, and its implicit spring-damper
    inertia ``h·kd + h²·kp`` (``kp_ctrl``/``kd_ctrl``: the controller's gains of these DOFs). See
    :func:`joint_forces`."""
    qs = m.q_start[i]
    vs = m.v_start[i]
    tau = vec3()
    arm = vec3()
    if jt == JOINT_BALL:
        err = quat_to_rotvec(quat_mul(quat_conj(qa), read_quat(ctl.qpos_target, w, qs)))
        for k in range(3):
            d = vs + k
            tau[k] = ctl.tau_ff[w, d] + tau_ctrl[k] + ctl.kp[w, d] * err[k] \
                - (ctl.kd[w, d] + m.dof_damping[d]) * qd[k]
        cone = m.joint_cone[i]
        if cone >= ZERO:
            rv = quat_to_rotvec(qa)
            theta = wp.length(rv)
            if theta > cone:
                n = rv / theta
                tau = tau - limit_force(theta - cone, wp.dot(qd, n), opt.limit_stiffness, opt.limit_damping) * n
        for k in range(3):
            d = vs + k
            arm[k] = h * (ctl.kd[w, d] + kd_ctrl[k] + m.dof_damping[d]) + h * h * (ctl.kp[w, d] + kp_ctrl[k])
    else:
        for k in range(joint_ndof(jt)):
            d = vs + k
            qk = qa[k]
            qdk = qd[k]
            t = ctl.tau_ff[w, d] + tau_ctrl[k] + ctl.kp[w, d] * (ctl.qpos_target[w, qs + k] - qk) \
                - (ctl.kd[w, d] + m.dof_damping[d]) * qdk
            a = h * (ctl.kd[w, d] + kd_ctrl[k] + m.dof_damping[d]) + h * h * (ctl.kp[w, d] + kp_ctrl[k])
            lo = m.dof_lower[d]
            hi = m.dof_upper[d]
            if qk < lo:
                t = t + limit_force(lo - qk, -qdk, opt.limit_stiffness, opt.limit_damping)
                a = a + h * opt.limit_damping + h * h * opt.limit_stiffness
            if qk > hi:
                t = t - limit_force(qk - hi, qdk, opt.limit_stiffness, opt.limit_damping)
                a = a + h * opt.limit_damping + h * h * opt.limit_stiffness
            tau[k] = t
            arm[k] = a
    return tau, arm


@wp.func
def joint_forces(w: int, m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                 h: real):
    """scr.tau = feed-forward + controller torques (scr.tau_ctrl) + joint-space PD + viscous damping +
    joint-limit penalties (MuJoCo layout).

    With ``h`` = dt the spring-dampers are integrated implicitly per DOF: τ(q + h·q̇', q̇') linearized gives
    the extra joint-space inertia ``h·kd + h²·kp`` (scr.arm), added to the ABA's D like rotor armature. This
    keeps stiff PD gains on light segments stable at any gain; ``h`` = 0 gives the explicit dynamics."""
    nb = m.body_parent.shape[0]
    for i in range(nb):
        jt = m.joint_type[i]
        vs = m.v_start[i]
        if jt == JOINT_FREE:
            for k in range(6):
                scr.tau[w, vs + k] = ctl.tau_ff[w, vs + k] + scr.tau_ctrl[w, vs + k]
                scr.arm[w, vs + k] = ZERO
        else:
            nd = joint_ndof(jt)
            tau, arm = joint_force(w, m, opt, ctl, i, jt, read_joint_coords(st.qpos, w, m.q_start[i], jt),
                                   read_dofs(st.qvel, w, vs, nd), read_dofs(scr.tau_ctrl, w, vs, nd),
                                   read_dofs(scr.ctrl_kp, w, vs, nd), read_dofs(scr.ctrl_kd, w, vs, nd), h)
            for k in range(nd):
                scr.tau[w, vs + k] = tau[k]
                scr.arm[w, vs + k] = arm[k]


@wp.func
def body_inertia_bias(w: int, m: ModelArrays, opt: Options, ctl: ControlArrays, i: int, R: mat33, p: vec3,
                      v: vec6, o: vec3):
    """Body ``i``'s spatial inertia about o and its bias force v ×f Iv − f_ext (gravity and the external
    wrench; no contact), from its rotation, origin ``p`` and spatial velocity."""
    mass = m.body_mass[w, i]
    com = p + R * m.body_com[w, i] - o
    M = spatial_inertia(mass, com, R * m.body_inertia[w, i] * wp.transpose(R))
    f_ext = force_at(com, mass * opt.gravity + ctl.body_force[w, i]) + sv(ctl.body_torque[w, i], vec3())
    return M, cross_force(v, M * v) - f_ext


@wp.func
def contact_point_force(opt: Options, x: vec3, o: vec3, v_body: vec6, anchor: vec3, was_active: int):
    """Ground force [N] on a contact point at ``x`` of a body moving with ``v_body`` (spatial, about o), its
    stick anchor after this evaluation, whether it is in contact, and its depth [m] (> 0 in contact)."""
    depth = -x[1]
    F = vec3()
    active = 0
    new_anchor = anchor
    if opt.ground != 0 and depth > ZERO:
        r = x - o
        vp = lin(v_body) + wp.cross(ang(v_body), r)
        fn = wp.max(opt.contact_stiffness * depth - opt.contact_damping * vp[1], ZERO)
        if was_active == 0:
            new_anchor = vec3(x[0], ZERO, x[2])
        ft = -opt.tangent_stiffness * vec3(x[0] - new_anchor[0], ZERO, x[2] - new_anchor[2]) \
            - opt.tangent_damping * vec3(vp[0], ZERO, vp[2])
        limit = opt.friction * fn
        mag = wp.length(ft)
        if mag > limit:
            # sliding: Coulomb force along the stick force; re-seat the anchor so the spring alone gives it
            if mag > ZERO:
                ft = ft * (limit / mag)
            new_anchor = vec3(x[0] + ft[0] / opt.tangent_stiffness, ZERO, x[2] + ft[2] / opt.tangent_stiffness)
        F = vec3(ft[0], fn, ft[2])
        active = 1
    return F, new_anchor, active, depth


@wp.func
def body_forces(w: int, m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                update_contacts: int):
    """Spatial inertias (into scr.IA) and bias forces v ×f Iv − f_ext (into scr.pA), with gravity,
    external wrenches and ground contact. ``update_contacts`` = 1 advances the stick anchors (a step);
    0 leaves the state untouched (an evaluation for recording or tests)."""
    nb = m.body_parent.shape[0]
    o = root_origin(st, w)
    for i in range(nb):
        M, pA = body_inertia_bias(w, m, opt, ctl, i, scr.rot[w, i], scr.pos[w, i], scr.v[w, i], o)
        scr.IA[w, i] = M
        scr.pA[w, i] = pA
    nc = m.contact_body.shape[0]
    for k in range(nc):
        b = m.contact_body[k]
        x = scr.pos[w, b] + scr.rot[w, b] * m.contact_pos[k]
        F, anchor, active, depth = contact_point_force(opt, x, o, scr.v[w, b], st.contact_anchor[w, k],
                                                       st.contact_active[w, k])
        if active != 0:
            scr.pA[w, b] = scr.pA[w, b] - force_at(x - o, F)
        if update_contacts != 0:
            st.contact_anchor[w, k] = anchor
            st.contact_active[w, k] = active
        scr.contact_force[w, k] = F
        scr.contact_depth[w, k] = depth


@wp.func
def aba_articulate(S: mat63, IA: mat66, pA: vec6, c: vec6, tau: vec3, arm: vec3, nd: int):
    """ABA pass 2 for one body whose articulated inertia ``IA`` and bias force ``pA`` hold its subtree:
    U = IA·S, D⁻¹ (with the implicit armature ``arm``), u = τ − Sᵀ·pA, and the inertia and bias force it
    passes to its parent."""
    U = IA * S
    D = wp.transpose(S) * U
    for k in range(3):
        if k < nd:
            D[k, k] = D[k, k] + arm[k]
        else:
            D[k, k] = ONE
    Dinv = wp.inverse(D)
    u = tau - wp.transpose(S) * pA
    UDinv = U * Dinv
    Ia = IA - UDinv * wp.transpose(U)
    pa = pA + Ia * c + UDinv * u
    return U, Dinv, u, Ia, pa


@wp.func
def row6(v: vec6) -> mat16:
    """``v`` as a 1×6 matrix (set entry by entry: Warp's 1×N constructor from N scalars is ambiguous in C++)."""
    m = mat16()
    for k in range(6):
        m[0, k] = v[k]
    return m


@wp.func
def row3(v: vec3) -> mat13:
    """``v`` as a 1×3 matrix."""
    m = mat13()
    for k in range(3):
        m[0, k] = v[k]
    return m


@wp.func
def aba_articulate_u_row(IA_r: vec6, S: mat63) -> vec3:
    """Row r of :func:`aba_articulate`'s U = IA·S from row r of IA (the same operations, bit for bit): the first
    half of its work on a lane that owns one row of a body's 6×6 algebra (:mod:`.block_step`)."""
    row = row6(IA_r) * S
    return vec3(row[0, 0], row[0, 1], row[0, 2])


@wp.func
def aba_articulate_row(S: mat63, U: mat63, pA: vec6, IA_r: vec6, pA_r: real, U_r: vec3, c: vec6, tau: vec3,
                       arm: vec3, nd: int):
    """Row r of :func:`aba_articulate`'s results from the whole U and pA (every row lane's
    :func:`aba_articulate_u_row`, exchanged) and this lane's rows IA_r, pA_r, U_r: D⁻¹ and u (the same on every
    lane of the body), row r of the inertia passed to the parent and component r of its bias force — the same
    operations as the whole-matrix form, bit for bit."""
    D = wp.transpose(S) * U
    for k in range(3):
        if k < nd:
            D[k, k] = D[k, k] + arm[k]
        else:
            D[k, k] = ONE
    Dinv = wp.inverse(D)
    u = tau - wp.transpose(S) * pA
    UDinv_r = row3(U_r) * Dinv
    Ia_m = row6(IA_r) - UDinv_r * wp.transpose(U)
    Ia_r = vec6(Ia_m[0, 0], Ia_m[0, 1], Ia_m[0, 2], Ia_m[0, 3], Ia_m[0, 4], Ia_m[0, 5])
    pa_r = pA_r + (Ia_m * c)[0] + (UDinv_r * u)[0]
    return Dinv, u, Ia_r, pa_r


@wp.func
def aba_accelerate(a_par: vec6, c: vec6, S: mat63, U: mat63, Dinv: mat33, u: vec3, nd: int):
    """ABA pass 3 for one body: its joint accelerations (zero-padded) and spatial acceleration."""
    a = a_par + c
    qdd = Dinv * (u - wp.transpose(U) * a)
    for k in range(3):  # (a constant range: see read_dofs)
        if k >= nd:
            qdd[k] = ZERO
    return qdd, a + S * qdd


@wp.func
def root_acceleration(IA0: mat66, pA0: vec6, R0: mat33, v0: vec6, force: vec3, torque_local: vec3):
    """The free root's spatial acceleration from IA0·a0 + pA0 = f0 (``force`` [N] in world at the root origin,
    ``torque_local`` [N·m] in the root frame), and its MuJoCo accelerations: linear in world, angular in the
    root frame."""
    f0 = sv(R0 * torque_local, force)
    a0 = solve_spd66(IA0, f0 - pA0)
    vdot = lin(a0) + wp.cross(ang(v0), lin(v0))
    return a0, vdot, wp.transpose(R0) * ang(a0)


@wp.func
def articulated_body_algorithm(w: int, m: ModelArrays, st: StateArrays, scr: Scratch):
    """Featherstone's ABA (O(B) per world): generalized accelerations into scr.qacc (MuJoCo layout)."""
    nb = m.body_parent.shape[0]
    # pass 2: articulated inertias and bias forces, leaves to root
    for ii in range(nb - 1):
        i = nb - 1 - ii
        par = m.body_parent[i]
        nd = joint_ndof(m.joint_type[i])
        vs = m.v_start[i]
        U, Dinv, u, Ia, pa = aba_articulate(scr.S[w, i], scr.IA[w, i], scr.pA[w, i], scr.c[w, i],
                                            read_dofs(scr.tau, w, vs, nd), read_dofs(scr.arm, w, vs, nd), nd)
        scr.IA[w, par] = scr.IA[w, par] + Ia
        scr.pA[w, par] = scr.pA[w, par] + pa
        scr.U[w, i] = U
        scr.Dinv[w, i] = Dinv
        scr.u[w, i] = u
    # root (free joint): IA0 a0 + pA0 = f0
    a0, vdot, wdot = root_acceleration(scr.IA[w, 0], scr.pA[w, 0], scr.rot[w, 0], scr.v[w, 0],
                                       read_dofs(scr.tau, w, 0, 3), read_dofs(scr.tau, w, 3, 3))
    scr.a[w, 0] = a0
    for k in range(3):
        scr.qacc[w, k] = vdot[k]
        scr.qacc[w, 3 + k] = wdot[k]
    # pass 3: accelerations, root to leaves
    for i in range(1, nb):
        nd = joint_ndof(m.joint_type[i])
        qdd, a = aba_accelerate(scr.a[w, m.body_parent[i]], scr.c[w, i], scr.S[w, i], scr.U[w, i],
                                scr.Dinv[w, i], scr.u[w, i], nd)
        scr.a[w, i] = a
        vs = m.v_start[i]
        for k in range(nd):
            scr.qacc[w, vs + k] = qdd[k]
            # the implicit part of the spring-dampers acted through the armature term
            scr.tau[w, vs + k] = scr.tau[w, vs + k] - scr.arm[w, vs + k] * qdd[k]


@wp.func
def integrate_positions(w: int, m: ModelArrays, q_src: wp.array2d(dtype=real), vel: wp.array2d(dtype=real),
                        h: real, q_dst: wp.array2d(dtype=real)):
    """q_dst = q_src ⊕ h·vel: translations and angles add, quaternions advance by q ⊗ exp(ω·h) (MuJoCo's
    mj_integratePos). ``q_dst`` may be ``q_src``."""
    nb = m.body_parent.shape[0]
    for i in range(nb):
        jt = m.joint_type[i]
        qs = m.q_start[i]
        vs = m.v_start[i]
        if jt == JOINT_FREE:
            for k in range(3):
                q_dst[w, qs + k] = q_src[w, qs + k] + vel[w, vs + k] * h
            q = quat_integrate(read_quat(q_src, w, qs + 3), read_dofs(vel, w, vs + 3, 3), h)
            for k in range(4):
                q_dst[w, qs + 3 + k] = q[k]
        elif jt == JOINT_BALL:
            q = quat_integrate(read_quat(q_src, w, qs), read_dofs(vel, w, vs, 3), h)
            for k in range(4):
                q_dst[w, qs + k] = q[k]
        else:
            for k in range(joint_ndof(jt)):
                q_dst[w, qs + k] = q_src[w, qs + k] + vel[w, vs + k] * h
