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
                    Scratch, StateArrays, mat63, real, vec3, vec4, vec6)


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
    for j in range(n):
        r[j] = qd[w, k + j]
    return r


@wp.func
def root_origin(st: StateArrays, w: int) -> vec3:
    return vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])


@wp.func
def kinematics(w: int, m: ModelArrays, st: StateArrays, scr: Scratch):
    """Body poses, motion subspaces S, spatial velocities v and velocity-product accelerations c."""
    nb = m.body_parent.shape[0]
    o = root_origin(st, w)
    zero6 = vec6()
    for i in range(nb):
        jt = m.joint_type[i]
        qs = m.q_start[i]
        vs = m.v_start[i]
        if jt == JOINT_FREE:
            R = quat_to_mat(read_quat(st.qpos, w, qs + 3))
            scr.rot[w, i] = R
            scr.pos[w, i] = vec3(st.qpos[w, qs], st.qpos[w, qs + 1], st.qpos[w, qs + 2])
            v_lin = vec3(st.qvel[w, vs], st.qvel[w, vs + 1], st.qvel[w, vs + 2])
            omega = R * vec3(st.qvel[w, vs + 3], st.qvel[w, vs + 4], st.qvel[w, vs + 5])
            scr.S[w, i] = mat63()
            scr.v[w, i] = sv(omega, v_lin)
            scr.c[w, i] = sv(vec3(), -wp.cross(omega, v_lin))
        else:
            par = m.body_parent[i]
            Rp = scr.rot[w, par]
            R_jf = Rp * m.joint_rot_parent[i]
            anchor = scr.pos[w, par] + Rp * m.joint_pos_parent[i]
            r = anchor - o
            nd = joint_ndof(jt)
            qd = read_dofs(st.qvel, w, vs, nd)
            R = R_jf
            s0 = zero6
            s1 = zero6
            s2 = zero6
            if jt == JOINT_BALL:
                R = R_jf * quat_to_mat(read_quat(st.qpos, w, qs))
                s0 = motion_axis(vec3(R[0, 0], R[1, 0], R[2, 0]), r)
                s1 = motion_axis(vec3(R[0, 1], R[1, 1], R[2, 1]), r)
                s2 = motion_axis(vec3(R[0, 2], R[1, 2], R[2, 2]), r)
            elif jt == JOINT_HINGE:
                a0 = m.joint_axis0[i]
                s0 = motion_axis(R_jf * a0, r)
                R = R_jf * axis_angle_mat(a0, st.qpos[w, qs])
            else:
                a0 = m.joint_axis0[i]
                a1 = m.joint_axis1[i]
                s0 = motion_axis(R_jf * a0, r)
                R_mid = R_jf * axis_angle_mat(a0, st.qpos[w, qs])
                s1 = motion_axis(R_mid * a1, r)
                R = R_mid * axis_angle_mat(a1, st.qpos[w, qs + 1])
            S = mat63_cols(s0, s1, s2)
            vJ = S * qd
            v_par = scr.v[w, par]
            c = cross_motion(v_par, vJ)
            if jt != JOINT_BALL and jt != JOINT_HINGE:
                c = c + cross_motion(s0 * qd[0], s1 * qd[1])
            scr.rot[w, i] = R
            scr.pos[w, i] = anchor - R * m.joint_pos_child[i]
            scr.S[w, i] = S
            scr.v[w, i] = v_par + vJ
            scr.c[w, i] = c


@wp.func
def limit_force(excess: real, rate: real, stiffness: real, damping: real) -> real:
    """Restoring force magnitude of a violated limit (excess > 0 into the violation, rate along it)."""
    f = stiffness * excess + damping * rate
    return wp.max(f, ZERO)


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
        qs = m.q_start[i]
        vs = m.v_start[i]
        if jt == JOINT_FREE:
            for k in range(6):
                scr.tau[w, vs + k] = ctl.tau_ff[w, vs + k] + scr.tau_ctrl[w, vs + k]
                scr.arm[w, vs + k] = ZERO
        elif jt == JOINT_BALL:
            q = read_quat(st.qpos, w, qs)
            err = quat_to_rotvec(quat_mul(quat_conj(q), read_quat(ctl.qpos_target, w, qs)))
            omega = read_dofs(st.qvel, w, vs, 3)
            tau = vec3()
            for k in range(3):
                d = vs + k
                tau[k] = ctl.tau_ff[w, d] + scr.tau_ctrl[w, d] + ctl.kp[w, d] * err[k] \
                    - (ctl.kd[w, d] + m.dof_damping[d]) * omega[k]
            cone = m.joint_cone[i]
            if cone >= ZERO:
                rv = quat_to_rotvec(q)
                theta = wp.length(rv)
                if theta > cone:
                    n = rv / theta
                    tau = tau - limit_force(theta - cone, wp.dot(omega, n), opt.limit_stiffness, opt.limit_damping) * n
            for k in range(3):
                d = vs + k
                scr.tau[w, d] = tau[k]
                scr.arm[w, d] = h * (ctl.kd[w, d] + scr.ctrl_kd[w, d] + m.dof_damping[d]) \
                    + h * h * (ctl.kp[w, d] + scr.ctrl_kp[w, d])
        else:
            nd = joint_ndof(jt)
            for k in range(nd):
                d = vs + k
                qk = st.qpos[w, qs + k]
                qdk = st.qvel[w, d]
                t = ctl.tau_ff[w, d] + scr.tau_ctrl[w, d] + ctl.kp[w, d] * (ctl.qpos_target[w, qs + k] - qk) \
                    - (ctl.kd[w, d] + m.dof_damping[d]) * qdk
                arm = h * (ctl.kd[w, d] + scr.ctrl_kd[w, d] + m.dof_damping[d]) + h * h * (ctl.kp[w, d] + scr.ctrl_kp[w, d])
                lo = m.dof_lower[d]
                hi = m.dof_upper[d]
                if qk < lo:
                    t = t + limit_force(lo - qk, -qdk, opt.limit_stiffness, opt.limit_damping)
                    arm = arm + h * opt.limit_damping + h * h * opt.limit_stiffness
                if qk > hi:
                    t = t - limit_force(qk - hi, qdk, opt.limit_stiffness, opt.limit_damping)
                    arm = arm + h * opt.limit_damping + h * h * opt.limit_stiffness
                scr.tau[w, d] = t
                scr.arm[w, d] = arm


@wp.func
def body_forces(w: int, m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                update_contacts: int):
    """Spatial inertias (into scr.IA) and bias forces v ×f Iv − f_ext (into scr.pA), with gravity,
    external wrenches and ground contact. ``update_contacts`` = 1 advances the stick anchors (a step);
    0 leaves the state untouched (an evaluation for recording or tests)."""
    nb = m.body_parent.shape[0]
    o = root_origin(st, w)
    for i in range(nb):
        R = scr.rot[w, i]
        mass = m.body_mass[w, i]
        com = scr.pos[w, i] + R * m.body_com[w, i] - o
        M = spatial_inertia(mass, com, R * m.body_inertia[w, i] * wp.transpose(R))
        v = scr.v[w, i]
        f_ext = force_at(com, mass * opt.gravity + ctl.body_force[w, i]) + sv(ctl.body_torque[w, i], vec3())
        scr.IA[w, i] = M
        scr.pA[w, i] = cross_force(v, M * v) - f_ext
    nc = m.contact_body.shape[0]
    for k in range(nc):
        b = m.contact_body[k]
        x = scr.pos[w, b] + scr.rot[w, b] * m.contact_pos[k]
        depth = -x[1]
        F = vec3()
        active = 0
        anchor = st.contact_anchor[w, k]
        if opt.ground != 0 and depth > ZERO:
            r = x - o
            v = scr.v[w, b]
            vp = lin(v) + wp.cross(ang(v), r)
            fn = wp.max(opt.contact_stiffness * depth - opt.contact_damping * vp[1], ZERO)
            if st.contact_active[w, k] == 0:
                anchor = vec3(x[0], ZERO, x[2])
            ft = -opt.tangent_stiffness * vec3(x[0] - anchor[0], ZERO, x[2] - anchor[2]) \
                - opt.tangent_damping * vec3(vp[0], ZERO, vp[2])
            limit = opt.friction * fn
            mag = wp.length(ft)
            if mag > limit:
                # sliding: Coulomb force along the stick force; re-seat the anchor so the spring alone gives it
                if mag > ZERO:
                    ft = ft * (limit / mag)
                anchor = vec3(x[0] + ft[0] / opt.tangent_stiffness, ZERO, x[2] + ft[2] / opt.tangent_stiffness)
            F = vec3(ft[0], fn, ft[2])
            active = 1
            scr.pA[w, b] = scr.pA[w, b] - force_at(r, F)
        if update_contacts != 0:
            st.contact_anchor[w, k] = anchor
            st.contact_active[w, k] = active
        scr.contact_force[w, k] = F
        scr.contact_depth[w, k] = depth


@wp.func
def articulated_body_algorithm(w: int, m: ModelArrays, st: StateArrays, scr: Scratch):
    """Featherstone's ABA (O(B) per world): generalized accelerations into scr.qacc (MuJoCo layout)."""
    nb = m.body_parent.shape[0]
    # pass 2: articulated inertias and bias forces, leaves to root
    for ii in range(nb - 1):
        i = nb - 1 - ii
        par = m.body_parent[i]
        jt = m.joint_type[i]
        nd = joint_ndof(jt)
        S = scr.S[w, i]
        IA = scr.IA[w, i]
        pA = scr.pA[w, i]
        U = IA * S
        D = wp.transpose(S) * U
        vs = m.v_start[i]
        for k in range(3):
            if k < nd:
                D[k, k] = D[k, k] + scr.arm[w, vs + k]
            else:
                D[k, k] = ONE
        Dinv = wp.inverse(D)
        u = read_dofs(scr.tau, w, vs, nd) - wp.transpose(S) * pA
        UDinv = U * Dinv
        Ia = IA - UDinv * wp.transpose(U)
        pa = pA + Ia * scr.c[w, i] + UDinv * u
        scr.IA[w, par] = scr.IA[w, par] + Ia
        scr.pA[w, par] = scr.pA[w, par] + pa
        scr.U[w, i] = U
        scr.Dinv[w, i] = Dinv
        scr.u[w, i] = u
    # root (free joint): IA0 a0 + pA0 = f0
    R0 = scr.rot[w, 0]
    f0 = sv(R0 * vec3(scr.tau[w, 3], scr.tau[w, 4], scr.tau[w, 5]), vec3(scr.tau[w, 0], scr.tau[w, 1], scr.tau[w, 2]))
    a0 = solve_spd66(scr.IA[w, 0], f0 - scr.pA[w, 0])
    scr.a[w, 0] = a0
    v0 = scr.v[w, 0]
    vdot = lin(a0) + wp.cross(ang(v0), lin(v0))
    wdot = wp.transpose(R0) * ang(a0)
    for k in range(3):
        scr.qacc[w, k] = vdot[k]
        scr.qacc[w, 3 + k] = wdot[k]
    # pass 3: accelerations, root to leaves
    for i in range(1, nb):
        par = m.body_parent[i]
        nd = joint_ndof(m.joint_type[i])
        S = scr.S[w, i]
        a = scr.a[w, par] + scr.c[w, i]
        qdd = scr.Dinv[w, i] * (scr.u[w, i] - wp.transpose(scr.U[w, i]) * a)
        for k in range(nd, 3):
            qdd[k] = ZERO
        scr.a[w, i] = a + S * qdd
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
