"""Engine kernels: one thread per world. ``step_kernel`` advances every world by ``n_substeps`` steps inside
a single launch (launch overhead is paid once per recorded frame, not once per step), ``forward_kernel``
evaluates accelerations without stepping, ``record_kernel`` writes one recorded frame. A step is: kinematics →
controller torques (if any) → joint and body forces with ground contact → ABA → integration → controller FSM
and termination. A terminated world is frozen."""

import warp as wp

from .articulation import articulated_body_algorithm, body_forces, integrate_positions, joint_forces, kinematics
from .simbicon import com_state, simbicon_advance, simbicon_torques
from .spatial import ONE, ZERO, rot_to_quat
from .types import (INTEGRATOR_RK4, MODULE_OPTIONS, ControllerArrays, ControllerState, ControlArrays, ModelArrays,
                    Options, RK4Arrays, Scratch, StateArrays, real, vec3, vec4)

wp.set_module_options(MODULE_OPTIONS)  # fast math when WARPGAIT_FAST_MATH is set (kernels.types)


@wp.struct
class RecordArrays:
    """Recorded frames, (W, F, ...) per world."""

    time: wp.array2d(dtype=real)  # (W, F) [s]
    qpos: wp.array3d(dtype=real)  # (W, F, nq)
    qvel: wp.array3d(dtype=real)  # (W, F, nv)
    tau: wp.array3d(dtype=real)  # (W, F, nv) generalized forces applied (control + damping + limits)
    body_pos: wp.array3d(dtype=vec3)  # (W, F, B) body-frame origins [m]
    body_quat: wp.array3d(dtype=vec4)  # (W, F, B) body orientations (w, x, y, z)
    com_pos: wp.array2d(dtype=vec3)  # (W, F) whole-body COM [m]
    com_vel: wp.array2d(dtype=vec3)  # (W, F) [m/s]
    contact_pos: wp.array3d(dtype=vec3)  # (W, F, C) contact points in world [m]
    contact_force: wp.array3d(dtype=vec3)  # (W, F, C) ground force on the point [N]
    contact_force_mean: wp.array3d(dtype=vec3)  # (W, F, C) its mean over the interval ending at the frame [N]
    contact_depth: wp.array3d(dtype=real)  # (W, F, C) penetration [m] (>0 in contact)
    # controller (zero-size when there is none)
    stance: wp.array2d(dtype=wp.int32)  # (W, F) 0 left, 1 right
    fsm_state: wp.array2d(dtype=wp.int32)  # (W, F)
    phase: wp.array2d(dtype=real)  # (W, F)
    target: wp.array3d(dtype=vec4)  # (W, F, B) desired joint rotations (joint frame; body 0: pelvis in world)
    terminated: wp.array2d(dtype=wp.int32)  # (W, F) termination reason so far (0 running)


@wp.func
def evaluate(w: int, m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
             c: ControllerArrays, cs: ControllerState, update_contacts: int, h: real):
    """Full forward dynamics of one world at its current state (``h``: implicit spring-damper step, 0 = explicit).
    With a controller, its torques are computed from the kinematics and the previous step's contact forces."""
    kinematics(w, m, st, scr)
    if c.enabled != 0:
        simbicon_torques(w, m, opt, st, scr, c, cs)
    joint_forces(w, m, opt, st, ctl, scr, h)
    body_forces(w, m, opt, st, ctl, scr, update_contacts)
    articulated_body_algorithm(w, m, st, scr)


@wp.func
def accumulate_impulse(w: int, m: ModelArrays, scr: Scratch, h: real):
    """Add the ground forces of the last evaluation, times ``h`` [s], to each contact point's impulse (the
    recorded mean force over a frame interval is the impulse / its time: what a force plate measures, free of
    the compliant contact's step-to-step chatter)."""
    for k in range(m.contact_body.shape[0]):
        scr.contact_impulse[w, k] = scr.contact_impulse[w, k] + h * scr.contact_force[w, k]


@wp.func
def euler_step(w: int, m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
               c: ControllerArrays, cs: ControllerState):
    """Semi-implicit (symplectic) Euler, MuJoCo's ``Euler``: qvel += qacc·dt, then positions with the new
    qvel. Joint spring-dampers (PD, damping, limits) are implicit per DOF (see :func:`joint_forces`)."""
    evaluate(w, m, opt, st, ctl, scr, c, cs, 1, opt.dt)
    dt = opt.dt
    accumulate_impulse(w, m, scr, dt)
    scr.impulse_time[w] = scr.impulse_time[w] + dt
    nv = st.qvel.shape[1]
    for j in range(nv):
        st.qvel[w, j] = st.qvel[w, j] + scr.qacc[w, j] * dt
    integrate_positions(w, m, st.qpos, st.qvel, dt, st.qpos)
    st.time[w] = st.time[w] + dt


@wp.func
def rk4_step(w: int, m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
             rk: RK4Arrays, c: ControllerArrays, cs: ControllerState):
    """Classical 4th-order Runge-Kutta, as MuJoCo's ``RK4`` (velocities weighted, positions advanced once
    from the start by the weighted velocity). Explicit throughout; contact anchors advance in stage 1; a
    controller's torques are re-evaluated in every stage."""
    dt = opt.dt
    nq = st.qpos.shape[1]
    nv = st.qvel.shape[1]
    for j in range(nq):
        rk.q0[w, j] = st.qpos[w, j]
    for j in range(nv):
        rk.v0[w, j] = st.qvel[w, j]
        rk.vsum[w, j] = ZERO
        rk.asum[w, j] = ZERO
    for stage in range(4):
        update = 0
        if stage == 0:
            update = 1
        evaluate(w, m, opt, st, ctl, scr, c, cs, update, ZERO)
        b = real(1.0) / real(6.0)
        c_next = real(0.5)
        if stage == 1 or stage == 2:
            b = real(1.0) / real(3.0)
        if stage == 2:
            c_next = ONE
        accumulate_impulse(w, m, scr, b * dt)  # the RK4 quadrature of the step's impulse
        for j in range(nv):
            rk.vsum[w, j] = rk.vsum[w, j] + b * st.qvel[w, j]
            rk.asum[w, j] = rk.asum[w, j] + b * scr.qacc[w, j]
        if stage < 3:
            integrate_positions(w, m, rk.q0, st.qvel, c_next * dt, st.qpos)
            for j in range(nv):
                st.qvel[w, j] = rk.v0[w, j] + c_next * dt * scr.qacc[w, j]
    for j in range(nv):
        st.qvel[w, j] = rk.v0[w, j] + dt * rk.asum[w, j]
    scr.impulse_time[w] = scr.impulse_time[w] + dt
    integrate_positions(w, m, rk.q0, rk.vsum, dt, st.qpos)
    st.time[w] = st.time[w] + dt


@wp.kernel(enable_backward=False)
def step_kernel(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch, rk: RK4Arrays,
                c: ControllerArrays, cs: ControllerState, n_substeps: int):
    w = wp.tid()
    for _s in range(n_substeps):
        if c.enabled != 0:
            if cs.terminated[w] != 0:
                return
        if opt.integrator == INTEGRATOR_RK4:
            rk4_step(w, m, opt, st, ctl, scr, rk, c, cs)
        else:
            euler_step(w, m, opt, st, ctl, scr, c, cs)
        if c.enabled != 0:
            simbicon_advance(w, m, opt, st, scr, c, cs)


@wp.kernel(enable_backward=False)
def forward_kernel(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                   c: ControllerArrays, cs: ControllerState):
    w = wp.tid()
    evaluate(w, m, opt, st, ctl, scr, c, cs, 0, real(0.0))


@wp.func
def record_controller_state(rec: RecordArrays, cs: ControllerState, w: int, frame: int):
    """The controller's stance, FSM state, phase and termination into ``frame`` of the recording."""
    rec.stance[w, frame] = cs.stance[w]
    rec.fsm_state[w, frame] = cs.fsm_state[w]
    rec.phase[w, frame] = cs.phase[w]
    rec.terminated[w, frame] = cs.terminated[w]


@wp.kernel(enable_backward=False)
def record_kernel(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                  c: ControllerArrays, cs: ControllerState, rec: RecordArrays, frame: int):
    w = wp.tid()
    evaluate(w, m, opt, st, ctl, scr, c, cs, 0, real(0.0))
    rec.time[w, frame] = st.time[w]
    for j in range(st.qpos.shape[1]):
        rec.qpos[w, frame, j] = st.qpos[w, j]
    for j in range(st.qvel.shape[1]):
        rec.qvel[w, frame, j] = st.qvel[w, j]
        rec.tau[w, frame, j] = scr.tau[w, j]
    nb = m.body_parent.shape[0]
    for i in range(nb):
        rec.body_pos[w, frame, i] = scr.pos[w, i]
        rec.body_quat[w, frame, i] = rot_to_quat(scr.rot[w, i])
    c6 = com_state(w, m, st, scr, True)
    rec.com_pos[w, frame] = vec3(c6[0], c6[1], c6[2])
    rec.com_vel[w, frame] = vec3(c6[3], c6[4], c6[5])
    for k in range(m.contact_body.shape[0]):
        b = m.contact_body[k]
        rec.contact_pos[w, frame, k] = scr.pos[w, b] + scr.rot[w, b] * m.contact_pos[k]
        rec.contact_force[w, frame, k] = scr.contact_force[w, k]
        rec.contact_depth[w, frame, k] = scr.contact_depth[w, k]
        mean = scr.contact_force[w, k]  # frame 0 (or no step since the last frame): the instantaneous force
        if frame > 0 and scr.impulse_time[w] > ZERO:
            mean = scr.contact_impulse[w, k] / scr.impulse_time[w]
        rec.contact_force_mean[w, frame, k] = mean
        scr.contact_impulse[w, k] = vec3()
    scr.impulse_time[w] = ZERO
    if c.enabled != 0:
        record_controller_state(rec, cs, w, frame)
        for i in range(nb):
            rec.target[w, frame, i] = cs.target[w, i]
