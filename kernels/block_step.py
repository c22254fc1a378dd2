"""Engine kernels with one thread block per world: one lane per body (and per contact point), the tree's levels
processed in order with a barrier between them, the bodies' shared quantities in shared-memory tiles for the whole
fused step loop. A lane's joint and contact state is read from the state arrays where a step uses it and written
back where the step changes it (not held in registers through the step: the step is register-bound, and what a
lane holds across the controller and the ABA spills to local memory).

This is the same physics as :mod:`.step` (the per-body functions of :mod:`.articulation`, in the same order and
summation order), scheduled across a block instead of serially in one thread: the serial step is ~20 kflop of
dependent float64 work, which a single GPU thread runs ~40× slower than a CPU core, while its per-body parts are
independent within a tree level. The SIMBICON controller (:mod:`.simbicon`) runs in the same lanes: each joint its
target, PD torque and share of the legs' virtual forces; the root lane the whole-body sums (COM, the support
force's mass, the pelvis's makeup torque) and the FSM. Semi-implicit Euler only (the engine's default). On the CPU the block's lanes run as Warp's cooperative fibers
(``warp.config.enable_cpu_blocks``), which is how the tests compare it with :mod:`.step`.

Shapes as in :mod:`.types`; ``NB`` bodies and ``NC`` contact points are compile-time constants of each kernel
(:func:`make_block_step_kernel`), lanes ≥ max(NB, NC).
"""

import functools
from typing import Any

import warp as wp

from .articulation import (aba_accelerate, aba_articulate_row, aba_articulate_u_row, body_inertia_bias,
                           child_motion_from, contact_point_force, joint_force, joint_ndof, joint_rotations, read_dofs,
                           read_joint_coords, read_quat, root_acceleration, root_motion)
from .simbicon import (advance_fsm_from, body_com_terms, clearance_force, control_fade, hip_with_makeup, joint_control,
                       joint_pd_torque, on_leg_chain, probe_below_ground, root_pd_torque, stance_bodies, stance_share,
                       stance_force_acts, support_force, swing_leg_lift, termination_reason_heading, trajectory_body,
                       trajectory_rotation)
from .spatial import ONE, ZERO, force_at, heading_of, quat_integrate, rot_to_quat, rot_y
from .step import RecordArrays, record_controller_state
from .types import (JOINT_BALL, JOINT_FREE, MODULE_OPTIONS, ControlArrays, ControllerArrays, ControllerState,
                    ModelArrays, Options, Scratch, StateArrays, TreeLevels, mat33, mat63, mat66, real, vec3, vec4,
                    vec6, vec7)

#: what the root lane tells the others about the whole body each step: COM [m] and its velocity [m/s], the
#: clearance force's point and force, the support force's point and force, the stance foot's share of the ground
#: force, and flags (clearance acts, support acts, a foot is loaded)
_N_BODY_INFO = 22
body_info = wp.types.vector(length=_N_BODY_INFO, dtype=real)


@wp.func
def vec3_at(b: Any, k: int) -> vec3:
    """Components k, k+1, k+2 of a packed vector (:data:`body_info`, :data:`com_term`) as a vec3."""
    return vec3(b[k], b[k + 1], b[k + 2])


@wp.func
def whole_body_com(m: ModelArrays, w: int, nb: int, t_rot: Any, t_pos: Any, t_v: Any, o: vec3):
    """The whole-body COM [m] and its velocity [m/s] from the bodies' shared poses and velocities, summed in body
    order (as :func:`.simbicon.com_state`)."""
    total = ZERO
    mc = vec3()
    mv = vec3()
    for b in range(nb):
        mass, cb, vb = body_com_terms(m, w, b, wp.tile_extract(t_rot, b), wp.tile_extract(t_pos, b),
                                      wp.tile_extract(t_v, b), o)
        total += mass
        mc += mass * cb
        mv += mass * vb
    return mc / total, mv / total


@wp.func
def load_joint(st: StateArrays, w: int, jt: int, qs: int, vs: int, nd: int):
    """A lane's joint state from the world's state arrays: (root only) origin [m], the coordinates (a quaternion, or
    angles [rad] zero-padded), (root only) linear velocity [m/s], the rates (zero-padded)."""
    qp = vec3()
    qa = vec4()
    qd = vec3()
    vl = vec3()
    if jt == JOINT_FREE:
        qp = vec3(st.qpos[w, qs], st.qpos[w, qs + 1], st.qpos[w, qs + 2])
        qa = read_quat(st.qpos, w, qs + 3)
        vl = read_dofs(st.qvel, w, vs, 3)
        qd = read_dofs(st.qvel, w, vs + 3, 3)
    else:
        qa = read_joint_coords(st.qpos, w, qs, jt)
        qd = read_dofs(st.qvel, w, vs, nd)
    return qp, qa, vl, qd


@wp.func
def store_joint(st: StateArrays, w: int, jt: int, qs: int, vs: int, nd: int, qp: vec3, qa: vec4, vl: vec3, qd: vec3):
    """:func:`load_joint`'s inverse: a lane's joint state into the world's state arrays."""
    if jt == JOINT_FREE:
        for j in range(3):
            st.qpos[w, qs + j] = qp[j]
            st.qvel[w, vs + j] = vl[j]
            st.qvel[w, vs + 3 + j] = qd[j]
        for j in range(4):
            st.qpos[w, qs + 3 + j] = qa[j]
    elif jt == JOINT_BALL:
        for j in range(4):
            st.qpos[w, qs + j] = qa[j]
        for j in range(3):
            st.qvel[w, vs + j] = qd[j]
    else:
        for j in range(3):
            if j < nd:
                st.qpos[w, qs + j] = qa[j]
                st.qvel[w, vs + j] = qd[j]


@wp.func
def integrate_joint(st: StateArrays, scr: Scratch, w: int, jt: int, qs: int, vs: int, nd: int, vdot: vec3, qdd: vec3,
                    dt: real) -> bool:
    """A lane's joint through one semi-implicit Euler step of ``dt`` [s] from its accelerations (root: ``vdot``
    [m/s²] and the local angular ``qdd``; a joint: ``qdd``, zero-padded), which also go to ``scr.qacc``: velocities,
    then positions with the new velocities, written back to the state arrays. Whether the root's new origin and
    velocity are finite (True for a joint)."""
    if jt == JOINT_FREE:
        for j in range(3):
            scr.qacc[w, vs + j] = vdot[j]
            scr.qacc[w, vs + 3 + j] = qdd[j]
    else:
        for j in range(3):
            if j < nd:
                scr.qacc[w, vs + j] = qdd[j]
    qp, qa, vl, qd = load_joint(st, w, jt, qs, vs, nd)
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
        for j in range(3):
            if j < nd:
                qd[j] = qd[j] + qdd[j] * dt
        for j in range(3):
            if j < nd:
                qa[j] = qa[j] + qd[j] * dt
    store_joint(st, w, jt, qs, vs, nd, qp, qa, vl, qd)
    finite = True
    if jt == JOINT_FREE:
        finite = wp.isfinite(qp[0] + qp[1] + qp[2] + vl[0])
    return finite


#: a body's terms of the whole-body sums: mass [kg], mass × COM [kg·m] and mass × COM velocity [kg·m/s] (world)
com_term = wp.types.vector(length=7, dtype=real)


@wp.func
def body_com_term(mass: real, mc: vec3, mv: vec3) -> com_term:
    return com_term(mass, mc[0], mc[1], mc[2], mv[0], mv[1], mv[2])


#: the step's phases the instrumented kernel (``make_block_step_kernel(..., profile=True)``) times, in order
PHASES = ("kinematics", "controller_sums", "controller_targets", "controller_pd", "controller_joints", "contacts",
          "inertia_bias", "aba_articulate", "aba_accelerate", "integrate", "fsm")
#: each phase's index in :data:`PHASES`, for the kernel's laps; the controller's four phases: the root lane's
#: whole-body sums (COM, clearance and support forces) and their broadcast; each joint's target from its
#: trajectories; its PD torque and the legs' virtual forces; the root's PD torque, the stance-hip makeup and the
#: generalized forces. "aba_accelerate": pass 3 with each joint's semi-implicit Euler step (since 2026-12-23; before,
#: "integrate" held the joints' Euler step); "integrate": the contact impulses and the clock; "fsm": the root lane's
#: FSM and termination checks
PHASE = {name: k for k, name in enumerate(PHASES)}


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return (wp::int64)clock64();
#else
return 0;
#endif
""")
def sm_clock() -> wp.int64:
    """The multiprocessor's cycle counter (``clock64``) on CUDA; 0 on the CPU."""
    ...


phase_counts = wp.types.vector(length=len(PHASES), dtype=wp.int64)


@wp.func
def lap(counts: phase_counts, phase: int, mark: wp.int64):
    """``counts`` with the cycles since ``mark`` added to ``phase``, and the new mark."""
    now = sm_clock()
    counts[phase] = counts[phase] + (now - mark)
    return counts, now


def block_lanes(num_bodies: int, num_contacts: int) -> int:
    """Threads per world: a multiple of 32 (a CUDA warp) covering every body and contact point."""
    n = max(num_bodies, num_contacts, 1)
    return 32 * ((n + 31) // 32)


@functools.lru_cache(maxsize=None)
def make_block_step_kernel(num_bodies: int, num_contacts: int, profile: bool = False, swing_lift: bool = True,
                           assists: bool = True, controller: bool = True):
    """The block-per-world kernel for ``num_bodies`` bodies and ``num_contacts`` contact points; launch with
    ``dim=(W, lanes)``, ``block_dim=lanes`` (:func:`block_lanes`). With ``frame`` < 0 it advances every running
    world by ``n_substeps`` Euler steps (:func:`.step.step_kernel`); with ``frame`` ≥ 0 it records that frame of
    ``rec`` instead, from one explicit evaluation of the current state (:func:`.step.record_kernel`).

    ``profile``: the instrumented variant, the same physics, which adds the root lane's multiprocessor cycles
    spent in each of :data:`PHASES` over the launch's steps to ``phase_cycles[w]`` ((W, len(PHASES)) int64; a
    phase's count includes the wait at its barriers, so it is the block's time in it) — zeros on the CPU. The
    plain kernel ignores ``phase_cycles`` (any (0, k) array).

    ``swing_lift``: with False the controller's swing lift (``Controller.swing_lift``) is compiled out — for
    engines none of whose worlds lifts (weight 0: the default), which then run the kernel without its code (~3,400
    of the float32 step loop's ~18,600 SASS instructions on sm_90); the same physics for them bit for bit.
    ``assists``: the same for the swing-foot clearance force and the stance leg's gravity compensation
    (``Controller.swing_clearance``, ``gravity_compensation``), off in every world of an engine that passes False.
    ``controller``: False compiles the SIMBICON controller, the FSM and termination out (an engine without a
    controller: ``ControllerArrays.enabled`` 0, the standing PD hold of the engine bench)."""
    NB = num_bodies
    CONTROLLED = bool(controller)
    LIFT = bool(swing_lift)
    ASSISTS = bool(assists)
    NC = max(num_contacts, 1)
    LANES = block_lanes(num_bodies, num_contacts)
    PROFILE = bool(profile)

    @wp.kernel(enable_backward=False, module="unique", module_options=MODULE_OPTIONS)
    def block_step(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                   c: ControllerArrays, cs: ControllerState, tree: TreeLevels, n_substeps: int,
                   rec: RecordArrays, frame: int, phase_cycles: wp.array2d(dtype=wp.int64)):
        w, lane = wp.tid()
        # the instrumented variant's cycle counts per phase (PHASES order) and its clock mark
        counts = phase_counts()
        mark = wp.int64(0)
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

        # this lane's joint (root: origin, quaternion, linear and local angular velocity) is read from the state
        # arrays where a step needs it and written back by the integration, not carried in registers through the
        # step (fewer values live across the controller and the ABA)
        # this lane's contact point
        k = wp.min(lane, wp.max(nc - 1, 0))
        # (its anchor, whether it is stuck, and its force's impulse since the last frame are read from and written
        # to the state and scratch arrays where a step needs them, not carried in registers)
        time = st.time[w]
        impulse_time = scr.impulse_time[w]
        com0_y = ZERO  # the initial COM height [m] (set at reset; the fall and flight checks' reference)
        if wp.static(CONTROLLED) and c.enabled != 0:
            com0_y = cs.com0_y[w]
        record = frame >= 0
        h = dt  # the implicit spring-damper step (a recording's evaluation is explicit)
        n_steps = n_substeps
        if record:
            n_steps = 1
            h = ZERO
        elif wp.static(CONTROLLED) and c.enabled != 0:
            if cs.terminated[w] != 0:
                n_steps = 0  # a terminated world is frozen

        t_rot = wp.tile_zeros(shape=(NB,), dtype=mat33, storage="shared")
        t_J0 = wp.tile_zeros(shape=(NB,), dtype=mat33, storage="shared")  # each joint's rotations (joint_rotations)
        t_J1 = wp.tile_zeros(shape=(NB,), dtype=mat33, storage="shared")
        t_pos = wp.tile_zeros(shape=(NB,), dtype=vec3, storage="shared")
        t_v = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")
        # each body's inertia and bias force by rows (row r of the 6×6 inertia, component r of the force): its own,
        # then its subtree's articulated ones, six lanes a body in the ABA's pass 2
        t_Ip = wp.tile_zeros(shape=(NB, 6), dtype=vec7, storage="shared")
        t_X = wp.tile_zeros(shape=(NB, 6), dtype=vec4, storage="shared")  # pass 2's exchange: rows of U, of pA
        t_tau_arm = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")  # each joint's force and armature
        t_a = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")
        # per-body quantities kept in shared memory between the passes instead of each lane's registers
        t_S = wp.tile_zeros(shape=(NB,), dtype=mat63, storage="shared")
        t_c = wp.tile_zeros(shape=(NB,), dtype=vec6, storage="shared")
        t_U = wp.tile_zeros(shape=(NB,), dtype=mat63, storage="shared")
        t_Dinv = wp.tile_zeros(shape=(NB,), dtype=mat33, storage="shared")
        t_u = wp.tile_zeros(shape=(NB,), dtype=vec3, storage="shared")
        t_F = wp.tile_zeros(shape=(NC,), dtype=vec3, storage="shared")
        t_tau = wp.tile_zeros(shape=(NB,), dtype=vec3, storage="shared")  # controller torques, world axes
        t_info = wp.tile_zeros(shape=(1,), dtype=body_info, storage="shared")
        t_com = wp.tile_zeros(shape=(NB,), dtype=com_term, storage="shared")  # each body's mass, m·c, m·ċ
        t_makeup = wp.tile_zeros(shape=(1,), dtype=vec3, storage="shared")
        t_term = wp.tile_zeros(shape=(1,), dtype=wp.int32, storage="shared")
        t_below = wp.tile_zeros(shape=(LANES,), dtype=wp.int32, storage="shared")  # each lane: a probe below ground
        t_sync = wp.tile_zeros(shape=(1,), dtype=wp.int32, storage="shared")  # the instrumented variant's barriers

        for _s in range(n_steps):
            # this step's values (declared per step: nothing but the state is carried from step to step)
            F = vec3()
            depth = ZERO
            tau_ctrl = vec3()
            kp_ctrl = vec3()
            kd_ctrl = vec3()
            tau_w = vec3()
            target = vec4(ONE, ZERO, ZERO, ZERO)
            o = vec3()
            tau = vec3()
            heading0 = ZERO  # the pelvis heading [rad] and its frame (the controller's; the FSM reuses the heading)
            Rh = wp.identity(3, dtype=real)
            stance = int(0)  # the FSM at the step's start (read by the controller, advanced after the step)
            state = int(0)
            phase0 = ZERO
            com_y = ZERO  # the whole-body COM height [m] of this step's evaluation (the controller's sums)
            if wp.static(PROFILE):
                mark = sm_clock()
            # kinematics, root to leaves; first every joint's own rotations, all lanes at once (a level's lanes
            # would take them in turns: the joint types are branches, the hinges' a sin and cos each)
            J0 = wp.identity(3, dtype=real)
            J1 = wp.identity(3, dtype=real)
            if is_body and jt != JOINT_FREE:
                J0, J1 = joint_rotations(m, i, jt, read_joint_coords(st.qpos, w, qs, jt))
            wp.tile_scatter_masked(t_J0, i, J0, is_body)
            wp.tile_scatter_masked(t_J1, i, J1, is_body)
            # the root (level 0) by its lane, then the levels below it
            root = is_body and dep == 0
            R = wp.identity(3, dtype=real)
            p = vec3()
            v = vec6()
            cvp = vec6()
            if root:
                qp, qa, vl, qd = load_joint(st, w, jt, qs, vs, nd)
                R, p, v, cvp = root_motion(qp, qa, vl, qd)
            wp.tile_scatter_masked(t_rot, i, R, root)
            wp.tile_scatter_masked(t_pos, i, p, root)
            wp.tile_scatter_masked(t_v, i, v, root)
            wp.tile_scatter_masked(t_S, i, mat63(), root)
            wp.tile_scatter_masked(t_c, i, cvp, root)
            for lev in range(1, tree.max_depth + 1):
                mine = is_body and dep == lev
                R_k = wp.identity(3, dtype=real)
                p_k = vec3()
                S_k = mat63()
                v_k = vec6()
                c_k = vec6()
                if mine:
                    R_k, p_k, S_k, v_k, c_k = child_motion_from(m, i, jt, wp.tile_extract(t_rot, par),
                                                           wp.tile_extract(t_pos, par), wp.tile_extract(t_v, par),
                                                           wp.tile_extract(t_pos, 0), wp.tile_extract(t_J0, i),
                                                           wp.tile_extract(t_J1, i),
                                                           read_dofs(st.qvel, w, vs, nd))
                wp.tile_scatter_masked(t_rot, i, R_k, mine)
                wp.tile_scatter_masked(t_pos, i, p_k, mine)
                wp.tile_scatter_masked(t_v, i, v_k, mine)
                wp.tile_scatter_masked(t_S, i, S_k, mine)
                wp.tile_scatter_masked(t_c, i, c_k, mine)
            o = wp.tile_extract(t_pos, 0)
            # (this lane's body's pose, velocity and motion subspace are read from the tiles where each phase needs
            # them, not held in registers through the controller and the contacts)

            if wp.static(PROFILE):
                counts, mark = lap(counts, wp.static(PHASE["kinematics"]), mark)
            if wp.static(CONTROLLED) and c.enabled != 0:
                # SIMBICON (kernels.simbicon.simbicon_torques, scheduled across the lanes)
                stance = cs.stance[w]
                state = cs.fsm_state[w]
                phase0 = cs.phase[w]
                phi = wp.min(phase0, ONE)
                stance_foot, stance_hip, swing_foot, swing_hip = stance_bodies(c, stance)
                loaded, share = stance_share(cs.foot_force[w], stance)  # sensed after the previous step
                heading0 = heading_of(wp.tile_extract(t_rot, 0))
                Rh = rot_y(heading0)
                # each lane its body's COM terms; the root lane sums them in body order (the serial step's order):
                # COM, and the clearance and support forces' points and forces
                term = com_term()
                if is_body:
                    bmass, bc, bv = body_com_terms(m, w, i, wp.tile_extract(t_rot, i), wp.tile_extract(t_pos, i),
                                                   wp.tile_extract(t_v, i), o)
                    term = body_com_term(bmass, bmass * bc, bmass * bv)
                wp.tile_scatter_masked(t_com, i, term, is_body)
                info = body_info()
                if lane == 0:
                    total = ZERO
                    mc = vec3()
                    mv = vec3()
                    for b in range(nb):
                        tb = wp.tile_extract(t_com, b)
                        total += tb[0]
                        mc += vec3_at(tb, 1)
                        mv += vec3_at(tb, 4)
                    com = mc / total
                    vcom = mv / total
                    cs.com[w] = com
                    acts = int(0)
                    pc = vec3()
                    fc = vec3()
                    ps = vec3()
                    fs = vec3()
                    supports = int(0)
                    if wp.static(ASSISTS):
                        acts, pc, fc = clearance_force(m, c, w, phase0, swing_foot,
                                                       wp.tile_extract(t_rot, swing_foot),
                                                       wp.tile_extract(t_pos, swing_foot),
                                                       wp.tile_extract(t_v, swing_foot), o)
                        if stance_force_acts(c, w, share):
                            above = ZERO
                            msum = vec3()
                            for b in range(nb):
                                if b != stance_foot:
                                    tb = wp.tile_extract(t_com, b)
                                    above += tb[0]
                                    msum += vec3_at(tb, 1)
                            ps, fs = support_force(opt, c, w, share, above, msum, vcom, Rh)
                            supports = int(1)
                    for j in range(3):
                        info[j] = com[j]
                        info[3 + j] = vcom[j]
                        info[6 + j] = pc[j]
                        info[9 + j] = fc[j]
                        info[12 + j] = ps[j]
                        info[15 + j] = fs[j]
                    info[18] = real(acts)
                    info[19] = real(supports)
                wp.tile_scatter_masked(t_info, 0, info, lane == 0)
                info = wp.tile_extract(t_info, 0)
                com_y = info[1]
                if wp.static(PROFILE):
                    counts, mark = lap(counts, wp.static(PHASE["controller_sums"]), mark)
                d = wp.transpose(Rh) * (vec3_at(info, 0) - wp.tile_extract(t_pos, stance_foot))
                vh = wp.transpose(Rh) * vec3_at(info, 3)
                # this lane's joint: its target (the root lane: the pelvis's), PD torque and the legs' virtual forces
                target = vec4(ONE, ZERO, ZERO, ZERO)
                heading_relative = i == swing_hip  # the swing hip is always heading-relative
                tau_w = vec3()
                if is_body:
                    # this joint's trajectory (the last that drives it, as in the serial step), found first and
                    # evaluated after the loop: evaluated inside it, the lanes matching different trajectories would
                    # take turns (a warp runs one branch at a time), 15 evaluations one after another
                    # (and the swing hip's and knee's, for the swing lift's lanes)
                    mine_t = int(-1)
                    hip_t = int(-1)
                    knee_t = int(-1)
                    knee_heading = int(0)
                    swing_knee = m.body_parent[swing_foot]
                    t_start = c.state_traj_start[state]
                    for t in range(t_start, t_start + c.state_traj_count[state]):
                        driven = trajectory_body(c, t, stance)
                        if driven == i:
                            mine_t = t
                            if c.traj_frame[t] == 1:
                                heading_relative = True
                        if driven == swing_hip:
                            hip_t = t
                        if driven == swing_knee:
                            knee_t = t
                            if c.traj_frame[t] == 1:
                                knee_heading = int(1)
                    if mine_t >= 0:
                        target = trajectory_rotation(c, w, mine_t, stance, phi, d, vh)
                    # the swing leg's lift (kernels.simbicon.swing_leg_lift; compiled in only where a world lifts): the
                    # swing hip's and knee's lanes each need both joints' targets (their own is ``target``) and keep
                    # their own
                    if wp.static(LIFT):
                        if c.swing_lift[w][0] > ZERO and (i == swing_hip or i == swing_knee) and swing_knee > 0 \
                                and m.body_parent[swing_knee] == swing_hip:
                            q_h = target
                            q_k = target
                            if i != swing_hip and hip_t >= 0:
                                q_h = trajectory_rotation(c, w, hip_t, stance, phi, d, vh)
                            elif i != swing_hip:
                                q_h = vec4(ONE, ZERO, ZERO, ZERO)
                            if i != swing_knee and knee_t >= 0:
                                q_k = trajectory_rotation(c, w, knee_t, stance, phi, d, vh)
                            elif i != swing_knee:
                                q_k = vec4(ONE, ZERO, ZERO, ZERO)
                            if knee_heading != 1:
                                par_hip = m.body_parent[swing_hip]
                                lifted, q_h, q_k = swing_leg_lift(m, c, w, phi, swing_hip, swing_knee, swing_foot, Rh,
                                                                  wp.tile_extract(t_rot, par_hip),
                                                                  wp.tile_extract(t_pos, par_hip),
                                                                  wp.tile_extract(t_rot, swing_foot),
                                                                  wp.tile_extract(t_pos, swing_foot), q_h, q_k)
                                if lifted != 0:
                                    if i == swing_hip:
                                        target = q_h
                                    else:
                                        target = q_k
                if wp.static(PROFILE):
                    wp.tile_scatter_masked(t_sync, 0, wp.int32(0), False)  # a barrier: the block's time, not lane 0's
                    counts, mark = lap(counts, wp.static(PHASE["controller_targets"]), mark)
                tau_root = vec3()
                if is_body:
                    if i == 0:
                        # the pelvis's world-frame PD torque, here while the other lanes compute theirs (it needs
                        # only the pelvis's target and state)
                        tau_root, Rd0 = root_pd_torque(c, w, target, wp.tile_extract(t_rot, 0),
                                                       wp.tile_extract(t_v, 0))
                        target = rot_to_quat(Rd0)
                    else:
                        tau_w, target = joint_pd_torque(m, c, w, i, wp.tile_extract(t_rot, i),
                                                        wp.tile_extract(t_rot, par), wp.tile_extract(t_v, i),
                                                        wp.tile_extract(t_v, par),
                                                        wp.tile_extract(t_S, i), target, heading_relative, Rh)
                        if wp.static(ASSISTS):
                            if info[18] != ZERO and on_leg_chain(m, i, swing_foot, swing_hip):
                                tau_w = tau_w + ONE * wp.cross(vec3_at(info, 6) - wp.tile_extract(t_pos, i),
                                                               vec3_at(info, 9))
                            if info[19] != ZERO and on_leg_chain(m, i, stance_foot, stance_hip):
                                tau_w = tau_w + (-ONE) * wp.cross(vec3_at(info, 12) - wp.tile_extract(t_pos, i),
                                                                  vec3_at(info, 15))
                wp.tile_scatter_masked(t_tau, i, tau_w, is_body)
                if wp.static(PROFILE):
                    counts, mark = lap(counts, wp.static(PHASE["controller_pd"]), mark)
                # the pelvis in the world frame, realized through the hips (the root lane sums the makeup)
                makeup = vec3()
                if lane == 0:
                    if loaded:
                        makeup = -tau_root
                        # the root's children in body order (the tree lists them highest index first)
                        n_ch = tree.child_count[0]
                        for cc in range(n_ch):
                            makeup = makeup - wp.tile_extract(t_tau, tree.children[tree.child_start[0] + n_ch - 1 - cc])
                wp.tile_scatter_masked(t_makeup, 0, makeup, lane == 0)
                if loaded and is_body:
                    if i == stance_hip:
                        tau_w = hip_with_makeup(c, i, wp.tile_extract(t_rot, i), tau_w, share,
                                                wp.tile_extract(t_makeup, 0))
                    elif i == swing_hip:
                        tau_w = hip_with_makeup(c, i, wp.tile_extract(t_rot, i), tau_w, ONE - share,
                                                wp.tile_extract(t_makeup, 0))
                if is_body and i > 0:
                    tau_ctrl, kp_ctrl, kd_ctrl = joint_control(m, c, w, i, wp.tile_extract(t_S, i),
                                                               wp.tile_extract(t_rot, i), tau_w, control_fade(c, o[1]))
                if is_body:
                    # the last step's controller outputs (written every step: nothing is carried to the end; a
                    # recording reads its frame's target back from here)
                    cs.target[w, i] = target
                    cs.tau_world[w, i] = tau_w
                if is_body and not record:
                    if jt != JOINT_FREE:
                        for j in range(3):
                            if j < nd:
                                scr.tau_ctrl[w, vs + j] = tau_ctrl[j]
                                scr.ctrl_kp[w, vs + j] = kp_ctrl[j]
                                scr.ctrl_kd[w, vs + j] = kd_ctrl[j]

            if wp.static(PROFILE):
                wp.tile_scatter_masked(t_sync, 0, wp.int32(0), False)  # a barrier: the block's time, not lane 0's
                counts, mark = lap(counts, wp.static(PHASE["controller_joints"]), mark)
            # ground forces, one lane per contact point
            if is_contact:
                cbody = m.contact_body[k]
                x = wp.tile_extract(t_pos, cbody) + wp.tile_extract(t_rot, cbody) * m.contact_pos[k]
                F, new_anchor, new_active, depth = contact_point_force(opt, x, o, wp.tile_extract(t_v, cbody),
                                                                       st.contact_anchor[w, k],
                                                                       st.contact_active[w, k])
                if not record:
                    # the step's new anchor state (nothing later in the step reads it; a recording changes nothing)
                    st.contact_anchor[w, k] = new_anchor
                    st.contact_active[w, k] = new_active
                    scr.contact_force[w, k] = F
                    scr.contact_depth[w, k] = depth
            wp.tile_scatter_masked(t_F, k, F, is_contact)

            if wp.static(PROFILE):
                counts, mark = lap(counts, wp.static(PHASE["contacts"]), mark)
            # each body's inertia, bias force (with its contact points' forces, in point order) and joint force
            M = mat66()
            pA = vec6()
            arm = vec3()
            if is_body:
                R = wp.tile_extract(t_rot, i)
                p = wp.tile_extract(t_pos, i)
                M, pA = body_inertia_bias(w, m, opt, ctl, i, R, p, wp.tile_extract(t_v, i), o)
                for kk in range(tree.contact_count[i]):
                    kc = tree.contact_start[i] + kk
                    pA = pA - force_at(p + R * m.contact_pos[kc] - o, wp.tile_extract(t_F, kc))
                # (the root's force [N, world, at its origin] and torque [N·m, root frame] are ctl.tau_ff's)
                if jt != JOINT_FREE:
                    qp, qa, vl, qd = load_joint(st, w, jt, qs, vs, nd)
                    tau, arm = joint_force(w, m, opt, ctl, i, jt, qa, qd, tau_ctrl, kp_ctrl, kd_ctrl, h)
            if record:
                # the frame (kernels.step.record_kernel): state, the evaluation's forces, COM, controller; a
                # recording needs no accelerations
                if is_body:
                    qp, qa, vl, qd = load_joint(st, w, jt, qs, vs, nd)
                    rec.body_pos[w, frame, i] = wp.tile_extract(t_pos, i)
                    rec.body_quat[w, frame, i] = rot_to_quat(wp.tile_extract(t_rot, i))
                    if jt == JOINT_FREE:
                        for j in range(3):
                            rec.qpos[w, frame, qs + j] = qp[j]
                            rec.qvel[w, frame, vs + j] = vl[j]
                            rec.qvel[w, frame, vs + 3 + j] = qd[j]
                            rec.tau[w, frame, vs + j] = ctl.tau_ff[w, vs + j]
                            rec.tau[w, frame, vs + 3 + j] = ctl.tau_ff[w, vs + 3 + j]
                        for j in range(4):
                            rec.qpos[w, frame, qs + 3 + j] = qa[j]
                    elif jt == JOINT_BALL:
                        for j in range(4):
                            rec.qpos[w, frame, qs + j] = qa[j]
                        for j in range(3):
                            rec.qvel[w, frame, vs + j] = qd[j]
                            rec.tau[w, frame, vs + j] = tau[j]
                    else:
                        for j in range(nd):
                            rec.qpos[w, frame, qs + j] = qa[j]
                            rec.qvel[w, frame, vs + j] = qd[j]
                            rec.tau[w, frame, vs + j] = tau[j]
                    if wp.static(CONTROLLED) and c.enabled != 0:
                        rec.target[w, frame, i] = cs.target[w, i]
                if is_contact:
                    cb = m.contact_body[k]
                    rec.contact_pos[w, frame, k] = (wp.tile_extract(t_pos, cb)
                                                    + wp.tile_extract(t_rot, cb) * m.contact_pos[k])
                    rec.contact_force[w, frame, k] = F
                    rec.contact_depth[w, frame, k] = depth
                    mean = F  # frame 0 (or no step since the last frame): the instantaneous force
                    if frame > 0 and impulse_time > ZERO:
                        mean = scr.contact_impulse[w, k] / impulse_time
                    rec.contact_force_mean[w, frame, k] = mean
                    scr.contact_impulse[w, k] = vec3()
                    scr.contact_force[w, k] = F
                    scr.contact_depth[w, k] = depth
                if lane == 0:
                    rec.time[w, frame] = time
                    com, vcom = whole_body_com(m, w, nb, t_rot, t_pos, t_v, o)
                    rec.com_pos[w, frame] = com
                    rec.com_vel[w, frame] = vcom
                    scr.impulse_time[w] = ZERO
                    if wp.static(CONTROLLED) and c.enabled != 0:
                        record_controller_state(rec, cs, w, frame)
                break
            # each body's own inertia and bias force, which pass 2 replaces by its subtree's, and its joint's
            # force and armature for pass 2's row lanes
            for rw in range(6):
                wp.tile_scatter_masked(t_Ip, i, rw, vec7(M[rw, 0], M[rw, 1], M[rw, 2], M[rw, 3], M[rw, 4], M[rw, 5],
                                                         pA[rw]), is_body)
            wp.tile_scatter_masked(t_tau_arm, i, vec6(tau[0], tau[1], tau[2], arm[0], arm[1], arm[2]), is_body)

            if wp.static(PROFILE):
                counts, mark = lap(counts, wp.static(PHASE["inertia_bias"]), mark)
            # ABA pass 2, leaves to root (a level's children were published in the previous round), each body's
            # 6×6 algebra over six lanes, a row each (kernels.articulation.aba_articulate, split by rows: the same
            # operations); a level with more bodies than a block has groups of six lanes takes several rounds
            slot = lane // 6
            r = lane - 6 * slot
            for ll in range(tree.max_depth + 1):
                lev = tree.max_depth - ll
                n_lev = tree.level_count[lev]
                for first in range(0, n_lev, wp.static(LANES // 6)):
                    mine = slot < wp.static(LANES // 6) and first + slot < n_lev
                    b = int(0)
                    row = vec7()
                    if mine:
                        b = tree.level_bodies[tree.level_start[lev] + first + slot]
                        # this row of the subtree's inertia and bias force: the body's own plus its children's,
                        # highest index first
                        row = wp.tile_extract(t_Ip, b, r)
                        for cc in range(tree.child_count[b]):
                            row = row + wp.tile_extract(t_Ip, tree.children[tree.child_start[b] + cc], r)
                    IA_r = vec6(row[0], row[1], row[2], row[3], row[4], row[5])
                    pA_r = row[6]
                    articulates = mine and lev > 0
                    Sb = mat63()
                    U_r = vec3()
                    if articulates:
                        Sb = wp.tile_extract(t_S, b)
                        U_r = aba_articulate_u_row(IA_r, Sb)
                    wp.tile_scatter_masked(t_X, b, r, vec4(U_r[0], U_r[1], U_r[2], pA_r), articulates)
                    Ub = mat63()
                    Dinv = mat33()
                    u = vec3()
                    if articulates:
                        pAb = vec6()
                        for rr in range(6):
                            xu = wp.tile_extract(t_X, b, rr)
                            for j in range(3):
                                Ub[rr, j] = xu[j]
                            pAb[rr] = xu[3]
                        ta = wp.tile_extract(t_tau_arm, b)
                        Dinv, u, IA_r, pA_r = aba_articulate_row(Sb, Ub, pAb, IA_r, pA_r, U_r, wp.tile_extract(t_c, b),
                                                                 vec3(ta[0], ta[1], ta[2]), vec3(ta[3], ta[4], ta[5]),
                                                                 joint_ndof(m.joint_type[b]))
                    wp.tile_scatter_masked(t_Ip, b, r, vec7(IA_r[0], IA_r[1], IA_r[2], IA_r[3], IA_r[4], IA_r[5], pA_r),
                                           mine)
                    first_row = articulates and r == 0
                    wp.tile_scatter_masked(t_U, b, Ub, first_row)
                    wp.tile_scatter_masked(t_Dinv, b, Dinv, first_row)
                    wp.tile_scatter_masked(t_u, b, u, first_row)

            if wp.static(PROFILE):
                counts, mark = lap(counts, wp.static(PHASE["aba_articulate"]), mark)
            # root, then pass 3, root to leaves; each lane integrates its joint as soon as it has its accelerations
            # (semi-implicit Euler: nothing of another body's state is read until the next step)
            finite = True
            a = vec6()
            if root:  # (the root lane, as in the kinematics)
                IA0 = mat66()
                pA0 = vec6()
                for rr in range(6):
                    x0 = wp.tile_extract(t_Ip, 0, rr)
                    for j in range(6):
                        IA0[rr, j] = x0[j]
                    pA0[rr] = x0[6]
                a, vdot0, qdd0 = root_acceleration(IA0, pA0, wp.tile_extract(t_rot, 0), wp.tile_extract(t_v, 0),
                                                   read_dofs(ctl.tau_ff, w, vs, 3), read_dofs(ctl.tau_ff, w, vs + 3, 3))
                finite = integrate_joint(st, scr, w, jt, qs, vs, nd, vdot0, qdd0, dt)
            wp.tile_scatter_masked(t_a, i, a, root)
            for lev in range(1, tree.max_depth + 1):
                mine = is_body and dep == lev
                a = vec6()
                if mine:
                    qdd_j, a = aba_accelerate(wp.tile_extract(t_a, par), wp.tile_extract(t_c, i),
                                              wp.tile_extract(t_S, i), wp.tile_extract(t_U, i),
                                              wp.tile_extract(t_Dinv, i), wp.tile_extract(t_u, i), nd)
                    integrate_joint(st, scr, w, jt, qs, vs, nd, vec3(), qdd_j, dt)
                wp.tile_scatter_masked(t_a, i, a, mine)

            if wp.static(PROFILE):
                counts, mark = lap(counts, wp.static(PHASE["aba_accelerate"]), mark)
            # the contact impulses and the clock (semi-implicit Euler's rest)
            if is_contact:
                scr.contact_impulse[w, k] = scr.contact_impulse[w, k] + dt * wp.tile_extract(t_F, k)
            impulse_time = impulse_time + dt
            time = time + dt
            if wp.static(PROFILE):
                wp.tile_scatter_masked(t_sync, 0, wp.int32(0), False)  # a barrier: the block's time, not lane 0's
                counts, mark = lap(counts, wp.static(PHASE["integrate"]), mark)
            if wp.static(CONTROLLED) and c.enabled != 0:
                # the body probes below the ground, spread over the lanes (one probe a lane at a time)
                below = int(0)
                if c.body_contact != 0:
                    for pr in range(lane, c.probe_body.shape[0], wp.static(LANES)):
                        b = c.probe_body[pr]
                        if probe_below_ground(c, pr, wp.tile_extract(t_rot, b), wp.tile_extract(t_pos, b)):
                            below = int(1)
                wp.tile_scatter_masked(t_below, lane, below, True)
                reason = int(0)
                if lane == 0:
                    # the FSM and termination (kernels.simbicon.simbicon_advance) in the root lane
                    f_left = ZERO
                    for kk in range(nc):
                        if m.contact_body[kk] == c.foot_left:
                            f_left += wp.tile_extract(t_F, kk)[1]
                    f_right = ZERO
                    for kk in range(nc):
                        if m.contact_body[kk] == c.foot_right:
                            f_right += wp.tile_extract(t_F, kk)[1]
                    stance0 = stance  # the FSM's state, stance and phase as the controller read them this step
                    airborne = advance_fsm_from(c, cs, w, dt, f_left, f_right, state, stance0, phase0)
                    stance_foot, _stance_hip, swing_foot, _swing_hip = stance_bodies(c, stance0)
                    n_below = int(0)
                    for ln in range(wp.static(LANES)):
                        n_below += wp.tile_extract(t_below, ln)
                    probe_below = n_below > 0
                    # the heading: the controller's, from the same pose (this step's kinematics); its frame made
                    # again here (the same rotation: one sin and cos, not 9 values held through the ABA)
                    reason = termination_reason_heading(c, w, finite,
                                                        com_y, com0_y, airborne, probe_below,
                                                        heading0, rot_y(heading0), wp.tile_extract(t_pos, swing_foot),
                                                        wp.tile_extract(t_pos, stance_foot), stance0)
                    if reason != 0:
                        cs.terminated[w] = reason
                        cs.term_time[w] = time
                wp.tile_scatter_masked(t_term, 0, reason, lane == 0)
                if wp.tile_extract(t_term, 0) != 0:
                    if wp.static(PROFILE):
                        counts, mark = lap(counts, wp.static(PHASE["fsm"]), mark)
                    break
            if wp.static(PROFILE):
                counts, mark = lap(counts, wp.static(PHASE["fsm"]), mark)


        if wp.static(PROFILE):
            if lane == 0 and not record:
                for ph in range(wp.static(len(PHASES))):
                    phase_cycles[w, ph] += counts[ph]
        # the clock back to the state (the joints, contacts and the scratch were written where the steps changed
        # them)
        if record or n_steps == 0:
            return
        if lane == 0:
            st.time[w] = time
            scr.impulse_time[w] = impulse_time

    return block_step
