"""Engine kernels with one thread block per world: one lane per body (and per contact point), the tree's levels
processed in order with a barrier between them, each lane's joint state in registers and the bodies' shared
quantities in shared-memory tiles for the whole fused step loop.

This is the same physics as :mod:`.step` (the per-body functions of :mod:`.articulation`, in the same order and
summation order), scheduled across a block instead of serially in one thread: the serial step is ~20 kflop of
dependent float64 work, which a single GPU thread runs ~40× slower than a CPU core, while its per-body parts are
independent within a tree level. For now: no controller, semi-implicit Euler (the standing PD workload of the
engine benchmark). On the CPU the block's lanes run as Warp's cooperative fibers
(``warp.config.enable_cpu_blocks``), which is how the tests compare it with :mod:`.step`.

Shapes as in :mod:`.types`; ``NB`` bodies and ``NC`` contact points are compile-time constants of each kernel
(:func:`make_block_step_kernel`), lanes ≥ max(NB, NC).
"""

import functools

import warp as wp

from .articulation import (aba_accelerate, aba_articulate, body_inertia_bias, child_motion, contact_point_force,
                           joint_force, joint_ndof, read_dofs, read_joint_coords, read_quat, root_acceleration,
                           root_motion)
from .spatial import ZERO, force_at, quat_integrate
from .types import (JOINT_BALL, JOINT_FREE, ControlArrays, ModelArrays, Options, Scratch, StateArrays, TreeLevels,
                    mat33, mat63, mat66, real, vec3, vec4, vec6)


def block_lanes(num_bodies: int, num_contacts: int) -> int:
    """Threads per world: a multiple of 32 (a CUDA warp) covering every body and contact point."""
    n = max(num_bodies, num_contacts, 1)
    return 32 * ((n + 31) // 32)


@functools.lru_cache(maxsize=None)
def make_block_step_kernel(num_bodies: int, num_contacts: int):
    """The block-per-world Euler step kernel for ``num_bodies`` bodies and ``num_contacts`` contact points;
    launch with ``dim=(W, lanes)``, ``block_dim=lanes`` (:func:`block_lanes`)."""
    NB = num_bodies
    NC = max(num_contacts, 1)

    @wp.kernel(enable_backward=False, module="unique")
    def block_step(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                   tree: TreeLevels, n_substeps: int):
        w, lane = wp.tid()
        nb = m.body_parent.shape[0]
        nc = m.contact_body.shape[0]
        is_body = lane < nb
        is_contact = lane < nc
        i = wp.min(lane, nb - 1)
        jt = m.joint_type[i]
        nd = joint_ndof(jt)
        par = m.body_parent[i]
        dep = tree.depth[i]
        qs = m.q_start[i]
        vs = m.v_start[i]
        dt = opt.dt

        # this lane's joint: coordinates and rates (root: origin, quaternion, linear and local angular velocity)
        qp = vec3()
        qa = vec4()
        qd = vec3()
        vl = vec3()
        if is_body:
            if jt == JOINT_FREE:
                qp = vec3(st.qpos[w, qs], st.qpos[w, qs + 1], st.qpos[w, qs + 2])
                qa = read_quat(st.qpos, w, qs + 3)
                vl = read_dofs(st.qvel, w, vs, 3)
                qd = read_dofs(st.qvel, w, vs + 3, 3)
            else:
                qa = read_joint_coords(st.qpos, w, qs, jt)
                qd = read_dofs(st.qvel, w, vs, nd)
        # this lane's contact point
        k = wp.min(lane, wp.max(nc - 1, 0))
        cbody = int(0)
        cpos = vec3()
        anchor = vec3()
        active = int(0)
        impulse = vec3()
        if is_contact:
            cbody = m.contact_body[k]
            cpos = m.contact_pos[k]
            anchor = st.contact_anchor[w, k]
            active = st.contact_active[w, k]
            impulse = scr.contact_impulse[w, k]
        time = st.time[w]
        impulse_time = scr.impulse_time[w]

        t_rot = wp.tile_zeros(shape=(NB,), dtype=mat33, storage="shared")
        t_pos = wp.tile_zeros(shape=(NB,), dtype=vec3, storage="shared")
        t_v = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")
        t_Ia = wp.tile_zeros(shape=(NB,), dtype=mat66, storage="shared")
        t_pa = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")
        t_a = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")
        t_F = wp.tile_zeros(shape=(NC,), dtype=vec3, storage="shared")

        F = vec3()
        depth = ZERO
        qdd = vec3()
        vdot = vec3()
        for _s in range(n_substeps):
            # kinematics, root to leaves
            R = wp.identity(3, dtype=real)
            p = vec3()
            S = mat63()
            v = vec6()
            c = vec6()
            for lev in range(tree.max_depth + 1):
                mine = is_body and dep == lev
                if mine:
                    if lev == 0:
                        R, p, v, c = root_motion(qp, qa, vl, qd)
                    else:
                        R, p, S, v, c = child_motion(m, i, jt, wp.tile_extract(t_rot, par),
                                                     wp.tile_extract(t_pos, par), wp.tile_extract(t_v, par),
                                                     wp.tile_extract(t_pos, 0), qa, qd)
                wp.tile_scatter_masked(t_rot, i, R, mine)
                wp.tile_scatter_masked(t_pos, i, p, mine)
                wp.tile_scatter_masked(t_v, i, v, mine)
            o = wp.tile_extract(t_pos, 0)

            # ground forces, one lane per contact point
            new_anchor = anchor
            new_active = active
            if is_contact:
                x = wp.tile_extract(t_pos, cbody) + wp.tile_extract(t_rot, cbody) * cpos
                F, new_anchor, new_active, depth = contact_point_force(opt, x, o, wp.tile_extract(t_v, cbody),
                                                                       anchor, active)
            wp.tile_scatter_masked(t_F, k, F, is_contact)

            # each body's inertia, bias force (with its contact points' forces, in point order) and joint force
            M = mat66()
            pA = vec6()
            tau = vec3()
            arm = vec3()
            root_force = vec3()  # [N], world, at the root origin
            root_torque = vec3()  # [N·m], root frame
            if is_body:
                M, pA = body_inertia_bias(w, m, opt, ctl, i, R, p, v, o)
                for kk in range(tree.contact_count[i]):
                    kc = tree.contact_start[i] + kk
                    pA = pA - force_at(p + R * m.contact_pos[kc] - o, wp.tile_extract(t_F, kc))
                if jt == JOINT_FREE:
                    root_force = read_dofs(ctl.tau_ff, w, vs, 3)
                    root_torque = read_dofs(ctl.tau_ff, w, vs + 3, 3)
                else:
                    tau, arm = joint_force(w, m, opt, ctl, i, jt, qa, qd, vec3(), vec3(), vec3(), dt)

            # ABA pass 2, leaves to root: a level's children were published in the previous round
            U = mat63()
            Dinv = mat33()
            u = vec3()
            Ia = mat66()
            pa = vec6()
            for ll in range(tree.max_depth + 1):
                lev = tree.max_depth - ll
                mine = is_body and dep == lev
                if mine:
                    for cc in range(tree.child_count[i]):
                        ch = tree.children[tree.child_start[i] + cc]
                        M = M + wp.tile_extract(t_Ia, ch)
                        pA = pA + wp.tile_extract(t_pa, ch)
                    if lev > 0:
                        U, Dinv, u, Ia, pa = aba_articulate(S, M, pA, c, tau, arm, nd)
                if lev > 0:
                    wp.tile_scatter_masked(t_Ia, i, Ia, mine)
                    wp.tile_scatter_masked(t_pa, i, pa, mine)

            # root, then pass 3, root to leaves
            a = vec6()
            root = is_body and dep == 0
            if root:
                a, vdot, qdd = root_acceleration(M, pA, R, v, root_force, root_torque)
            wp.tile_scatter_masked(t_a, i, a, root)
            for lev in range(1, tree.max_depth + 1):
                mine = is_body and dep == lev
                if mine:
                    qdd, a = aba_accelerate(wp.tile_extract(t_a, par), c, S, U, Dinv, u, nd)
                wp.tile_scatter_masked(t_a, i, a, mine)

            # semi-implicit Euler: velocities, then positions with the new velocities
            if is_body:
                if jt == JOINT_FREE:
                    for j in range(3):
                        vl[j] = vl[j] + vdot[j] * dt
                    for j in range(3):
                        qd[j] = qd[j] + qdd[j] * dt
                    for j in range(3):
                        qp[j] = qp[j] + vl[j] * dt
                    qa = quat_integrate(qa, qd, dt)
                elif jt == JOINT_BALL:
                    for j in range(3):
                        qd[j] = qd[j] + qdd[j] * dt
                    qa = quat_integrate(qa, qd, dt)
                else:
                    for j in range(nd):
                        qd[j] = qd[j] + qdd[j] * dt
                    for j in range(nd):
                        qa[j] = qa[j] + qd[j] * dt
            if is_contact:
                anchor = new_anchor
                active = new_active
                impulse = impulse + dt * F
            impulse_time = impulse_time + dt
            time = time + dt

        # back to the state (and the last evaluation's accelerations and contact forces to the scratch)
        if is_body:
            if jt == JOINT_FREE:
                for j in range(3):
                    st.qpos[w, qs + j] = qp[j]
                    st.qvel[w, vs + j] = vl[j]
                    st.qvel[w, vs + 3 + j] = qd[j]
                    scr.qacc[w, vs + j] = vdot[j]
                    scr.qacc[w, vs + 3 + j] = qdd[j]
                for j in range(4):
                    st.qpos[w, qs + 3 + j] = qa[j]
            elif jt == JOINT_BALL:
                for j in range(4):
                    st.qpos[w, qs + j] = qa[j]
                for j in range(3):
                    st.qvel[w, vs + j] = qd[j]
                    scr.qacc[w, vs + j] = qdd[j]
            else:
                for j in range(nd):
                    st.qpos[w, qs + j] = qa[j]
                    st.qvel[w, vs + j] = qd[j]
                    scr.qacc[w, vs + j] = qdd[j]
        if is_contact:
            st.contact_anchor[w, k] = anchor
            st.contact_active[w, k] = active
            scr.contact_impulse[w, k] = impulse
            scr.contact_force[w, k] = F
            scr.contact_depth[w, k] = depth
        if lane == 0:
            st.time[w] = time
            scr.impulse_time[w] = impulse_time

    return block_step
