"""Loss kernels: the tracking loss of the founding report (§3.6–3.7), for every world of a batch at once.

``loss_integrand_kernel`` runs one thread per (world, frame): it measures the nine error norms ‖E_m(t)‖ of the
simulated frame against the target frame, maps each through 1 − exp(−c_m‖E_m‖) and writes it, times the frame's
trapezoid weight [s] and the world's frame weight (1 unless a bootstrap reweights frames), to
``integrand[w, f, m]`` (a tenth term, ``grf``, below). ``loss_finalize_kernel`` (one thread per world) sums each
term's integrand over the frames in order (the integral; the same order on every device, so a GPU scores a
population the same from run to run), applies the threshold and weight, {x}_H = max(0, x − H), and the fall rule
(a fallen world's loss is ``fall_loss`` and its terms are zero).

Two forms of the nine error measures (``LossParams.form``):

* ``FORM_REPORT`` — the report's definitions (eqs. 16–24): pos — whole-body COM [m]; vel — COM velocity [m/s];
  head — pelvis heading about +Y [rad]; local — Σ over bodies of the body origin's position in the character
  frame (pelvis origin, heading-aligned) minus the target's, / number of bodies [m]; angvel — Σ over joints of the
  joint's angular velocity (child relative to parent, child frame) minus the target's, / number of joints
  [rad/s]; end — Σ over end effectors of the character-frame position difference [m]; effort — Σ over joints of
  the joint torque (world frame) / (total mass · number of joints) [N·m/kg]; slide — Σ over feet of (foot in
  contact) · foot velocity at its loaded contact points [m/s]; skip — 1 when neither foot touches the ground. ``sum_norms`` = 0 takes the
  report literally (the norm of a sum of difference vectors, whose terms can cancel); 1 sums their norms instead.
  Velocities of both motions are forward differences of the recorded frames (the same operator on both sides).
  The target's COM is computed with the start model's masses (``target_com`` = 0, literal: the capture has no
  masses of its own) or with the candidate's (1). Fall (eq. 13): the COM below 0.1 × its initial height at any
  frame — or the controller terminated the world (its motion stops there).
* ``FORM_WARPGAIT`` — warpgait's earlier measures: pos — pelvis origin [m]; vel — pelvis velocity [m/s]; head —
  pelvis heading [rad]; local — root-sum-square over joints of the angle between simulated and target joint
  rotations [rad]; angvel — root-sum-square of the joint angular-velocity differences [rad/s]; end —
  root-sum-square of the end-effector position differences relative to the pelvis, in each one's heading frame
  [m]; effort — the joint-torque norm over actuated DOFs [N·m] (no target); slide — root-sum-square of the
  horizontal speeds of contact points loaded in two consecutive frames [m/s]; skip — 1 where the simulated stance
  side differs from the target's (target −1: unknown, ignored). Fall: the controller terminated the world.

Both forms add ``grf`` (warpgait's, not the report's): Σ over feet with a measured force of the ground reaction
on the foot — the recorded interval-mean contact force summed over its points — minus the target's, in body
weights (× ``grf_scale`` = 1 / (M g)); zero where the target has none.
"""

import warp as wp

from .spatial import HALF, ONE, ZERO, heading_of, quat_conj, quat_mul, quat_to_mat, quat_to_rotvec, wrap_angle
from .step import RecordArrays
from .types import JOINT_BALL, JOINT_HINGE, MODULE_OPTIONS, ModelArrays, real, vec3, vec4

wp.set_module_options(MODULE_OPTIONS)  # fast math when WARPGAIT_FAST_MATH is set (kernels.types)

# term order (index of ``integrand``/``terms`` columns): pos, vel, head, local, angvel, end, effort, slide, skip
FORM_WARPGAIT = wp.constant(0)
FORM_REPORT = wp.constant(1)


@wp.struct
class TargetArrays:
    """The motion each world should follow, on the recording's frame grid."""

    body_pos: wp.array3d(dtype=vec3)  # (W, F, B) body-frame origins [m]
    body_quat: wp.array3d(dtype=vec4)  # (W, F, B) body orientations (w, x, y, z)
    stance: wp.array2d(dtype=wp.int32)  # (W, F) 0 left, 1 right, −1 unknown
    frames: wp.array(dtype=wp.int32)  # (W,) frames that count (t ≤ tmax)
    com_pos: wp.array2d(dtype=vec3)  # (W, F) whole-body COM of the target with the start model's masses [m]
    frame_weight: wp.array2d(dtype=real)  # (W, F) multiplies each frame's share of the integrals (1 = plain)
    grf: wp.array3d(dtype=vec3)  # (W, F, 2) measured ground reaction on the left and right foot [N]
    grf_valid: wp.array3d(dtype=wp.int32)  # (W, F, 2) 1 where that force was measured


@wp.struct
class LossParams:
    """Per-term constants, (10,) each, in the order pos, vel, head, local, angvel, end, effort, slide, skip, grf."""

    weight: wp.array(dtype=real)  # W_m
    threshold: wp.array(dtype=real)  # H_m [s]
    scale: wp.array(dtype=real)  # c_m [1 / unit of E_m]
    end_bodies: wp.array(dtype=wp.int32)  # body indices of the end effectors
    feet: wp.array(dtype=wp.int32)  # (2,) body indices of the left and right foot (report form: slide, skip)
    record_dt: real  # [s]
    fall_loss: wp.array(dtype=real)  # (W,) the loss of a fallen world
    form: wp.int32  # FORM_WARPGAIT or FORM_REPORT
    sum_norms: wp.int32  # report form: 0 the norm of each sum of difference vectors (literal), 1 the sum of norms
    target_com: wp.int32  # report form: 0 the target's COM from the start model's masses (literal), 1 the candidate's
    grf_scale: wp.array(dtype=real)  # (W,) 1 / (each world's reference mass · g) [1/N]


@wp.func
def heading_q(q: vec4) -> real:
    """Rotation about +Y [rad] of a body's forward (+Z) axis."""
    return heading_of(quat_to_mat(q))


@wp.func
def rot_y_inv(h: real, v: vec3) -> vec3:
    """R_y(h)^T · v."""
    c = wp.cos(h)
    s = wp.sin(h)
    return vec3(c * v[0] - s * v[2], v[1], s * v[0] + c * v[2])


@wp.func
def joint_rotation(quats: wp.array3d(dtype=vec4), w: int, f: int, i: int, parent: int) -> vec4:
    return quat_mul(quat_conj(quats[w, f, parent]), quats[w, f, i])


NUM_TERMS = 10
vecT = wp.types.vector(length=NUM_TERMS, dtype=real)


@wp.func
def foot_force(m: ModelArrays, rec: RecordArrays, w: int, f: int, foot: int) -> vec3:
    """The ground reaction on body ``foot`` at frame ``f`` [N]: its contact points' interval-mean forces."""
    acc = vec3()
    for k in range(m.contact_body.shape[0]):
        if m.contact_body[k] == foot:
            acc += rec.contact_force_mean[w, f, k]
    return acc


@wp.func
def grf_error(m: ModelArrays, rec: RecordArrays, tgt: TargetArrays, lp: LossParams, w: int, f: int) -> real:
    """‖E_grf‖ [body weights]: Σ over the feet whose force the target measured of the force difference."""
    s = ZERO
    for k in range(2):
        if tgt.grf_valid[w, f, k] != 0:
            s += wp.length(foot_force(m, rec, w, f, lp.feet[k]) - tgt.grf[w, f, k])
    return s * lp.grf_scale[w]


@wp.func
def warpgait_errors(m: ModelArrays, rec: RecordArrays, tgt: TargetArrays, lp: LossParams, w: int, f: int,
                    f0: int, f1: int, dt: real) -> vecT:
    """‖E_m‖ of :data:`FORM_WARPGAIT` (module docstring) at frame ``f``; ``f0``, ``f1`` the difference pair."""
    e = vecT()

    # root: position, velocity, heading
    e[0] = wp.length(rec.body_pos[w, f, 0] - tgt.body_pos[w, f, 0])
    vs = (rec.body_pos[w, f1, 0] - rec.body_pos[w, f0, 0]) / dt
    vt = (tgt.body_pos[w, f1, 0] - tgt.body_pos[w, f0, 0]) / dt
    e[1] = wp.length(vs - vt)
    hs = heading_q(rec.body_quat[w, f, 0])
    ht = heading_q(tgt.body_quat[w, f, 0])
    e[2] = wp.abs(wrap_angle(hs - ht))

    # joints: rotation and angular velocity
    sum_local = ZERO
    sum_angvel = ZERO
    for i in range(1, m.body_parent.shape[0]):
        p = m.body_parent[i]
        rs = joint_rotation(rec.body_quat, w, f, i, p)
        rt = joint_rotation(tgt.body_quat, w, f, i, p)
        d = quat_to_rotvec(quat_mul(quat_conj(rs), rt))
        sum_local += wp.dot(d, d)
        ws = quat_to_rotvec(quat_mul(quat_conj(joint_rotation(rec.body_quat, w, f0, i, p)),
                                     joint_rotation(rec.body_quat, w, f1, i, p))) / dt
        wt = quat_to_rotvec(quat_mul(quat_conj(joint_rotation(tgt.body_quat, w, f0, i, p)),
                                     joint_rotation(tgt.body_quat, w, f1, i, p))) / dt
        sum_angvel += wp.dot(ws - wt, ws - wt)
    e[3] = wp.sqrt(sum_local)
    e[4] = wp.sqrt(sum_angvel)

    # end effectors relative to the pelvis, in the heading frame
    sum_end = ZERO
    for k in range(lp.end_bodies.shape[0]):
        b = lp.end_bodies[k]
        rs3 = rot_y_inv(hs, rec.body_pos[w, f, b] - rec.body_pos[w, f, 0])
        rt3 = rot_y_inv(ht, tgt.body_pos[w, f, b] - tgt.body_pos[w, f, 0])
        sum_end += wp.dot(rs3 - rt3, rs3 - rt3)
    e[5] = wp.sqrt(sum_end)

    # effort over actuated DOFs (after the root's 6)
    sum_tau = ZERO
    for j in range(6, rec.tau.shape[2]):
        sum_tau += rec.tau[w, f, j] * rec.tau[w, f, j]
    e[6] = wp.sqrt(sum_tau)

    # sliding of loaded contact points
    sum_slide = ZERO
    for k in range(rec.contact_pos.shape[2]):
        if rec.contact_depth[w, f0, k] > ZERO and rec.contact_depth[w, f1, k] > ZERO:
            d3 = (rec.contact_pos[w, f1, k] - rec.contact_pos[w, f0, k]) / dt
            sum_slide += d3[0] * d3[0] + d3[2] * d3[2]
    e[7] = wp.sqrt(sum_slide)

    # stance side mismatch
    e[8] = ZERO
    if rec.stance.shape[0] > 0:
        st = tgt.stance[w, f]
        if st >= 0 and st != rec.stance[w, f]:
            e[8] = ONE

    return e


@wp.func
def character_frame_pos(pos: wp.array3d(dtype=vec3), w: int, f: int, b: int, h: real) -> vec3:
    """Body ``b``'s origin in the character frame: relative to the pelvis origin, rotated by −heading ``h``."""
    return rot_y_inv(h, pos[w, f, b] - pos[w, f, 0])


@wp.func
def target_com_at(m: ModelArrays, tgt: TargetArrays, lp: LossParams, w: int, f: int) -> vec3:
    """The target's whole-body COM at frame ``f`` [m] (start model's masses, or the candidate's)."""
    if lp.target_com == 0:
        return tgt.com_pos[w, f]
    acc = vec3()
    total = ZERO
    for b in range(m.body_parent.shape[0]):
        mb = m.body_mass[w, b]
        acc += mb * (tgt.body_pos[w, f, b] + quat_to_mat(tgt.body_quat[w, f, b]) * m.body_com[w, b])
        total += mb
    return acc / total


@wp.func
def joint_torque_world(m: ModelArrays, rec: RecordArrays, w: int, f: int, i: int) -> vec3:
    """The torque of body ``i``'s joint in world axes [N·m]: Σ over its DOFs of τ_k times the DOF's world axis
    (ball: the child frame's axes; hinge: its axis; universal: the first axis in the parent's joint frame, the
    second in the child frame)."""
    jt = m.joint_type[i]
    k = m.v_start[i]
    Rc = quat_to_mat(rec.body_quat[w, f, i])
    if jt == JOINT_BALL:
        return Rc * vec3(rec.tau[w, f, k], rec.tau[w, f, k + 1], rec.tau[w, f, k + 2])
    if jt == JOINT_HINGE:
        return Rc * m.joint_axis0[i] * rec.tau[w, f, k]
    Rp = quat_to_mat(rec.body_quat[w, f, m.body_parent[i]])
    return Rp * m.joint_rot_parent[i] * m.joint_axis0[i] * rec.tau[w, f, k] + Rc * m.joint_axis1[i] * rec.tau[w, f, k + 1]


@wp.func
def foot_in_contact(m: ModelArrays, rec: RecordArrays, w: int, f: int, foot: int) -> int:
    """1 when any ground-contact point of body ``foot`` is loaded at frame ``f``."""
    for k in range(m.contact_body.shape[0]):
        if m.contact_body[k] == foot:
            if rec.contact_depth[w, f, k] > ZERO:
                return 1
    return 0


@wp.func
def contact_velocity(m: ModelArrays, rec: RecordArrays, w: int, foot: int, f0: int, f1: int, dt: real) -> vec3:
    """Velocity [m/s] of body ``foot`` where it touches the ground: the mean over its contact points loaded in
    frames ``f0`` and ``f1`` of their displacement / dt (zero when none is loaded in both). The body origin would
    not do: it moves while the foot rolls over heel and toe without sliding."""
    acc = vec3()
    n = int(0)
    for k in range(m.contact_body.shape[0]):
        if m.contact_body[k] == foot:
            if rec.contact_depth[w, f0, k] > ZERO and rec.contact_depth[w, f1, k] > ZERO:
                acc += rec.contact_pos[w, f1, k] - rec.contact_pos[w, f0, k]
                n += 1
    if n == 0:
        return vec3()
    return acc / (real(n) * dt)


@wp.func
def accumulate(total: vec3, norms: real, d: vec3) -> vec3:
    """Running sum for the report form: the vector sum in total (norms = 0) or, in total[0], the sum of norms."""
    if norms == ZERO:
        return total + d
    return total + vec3(wp.length(d), ZERO, ZERO)


@wp.func
def report_errors(m: ModelArrays, rec: RecordArrays, tgt: TargetArrays, lp: LossParams, w: int, f: int,
                  f0: int, f1: int, dt: real) -> vecT:
    """‖E_m‖ of :data:`FORM_REPORT` (module docstring, the report's eqs. 16–24) at frame ``f``."""
    e = vecT()
    norms = real(lp.sum_norms)
    nb = m.body_parent.shape[0]
    nj = real(nb - 1)
    # pos, vel: whole-body COM
    cs = rec.com_pos[w, f]
    ct = target_com_at(m, tgt, lp, w, f)
    e[0] = wp.length(cs - ct)
    vs = (rec.com_pos[w, f1] - rec.com_pos[w, f0]) / dt
    vt = (target_com_at(m, tgt, lp, w, f1) - target_com_at(m, tgt, lp, w, f0)) / dt
    e[1] = wp.length(vs - vt)
    # head: pelvis heading
    hs = heading_q(rec.body_quat[w, f, 0])
    ht = heading_q(tgt.body_quat[w, f, 0])
    e[2] = wp.abs(wrap_angle(hs - ht))
    # local: body origins in the character frame; angvel: joint angular velocities; effort: joint torques
    s_local = vec3()
    s_angvel = vec3()
    s_tau = vec3()
    mass = m.body_mass[w, 0]
    for i in range(1, nb):
        p = m.body_parent[i]
        d = character_frame_pos(rec.body_pos, w, f, i, hs) - character_frame_pos(tgt.body_pos, w, f, i, ht)
        s_local = accumulate(s_local, norms, d)
        ws = quat_to_rotvec(quat_mul(quat_conj(joint_rotation(rec.body_quat, w, f0, i, p)),
                                     joint_rotation(rec.body_quat, w, f1, i, p))) / dt
        wt = quat_to_rotvec(quat_mul(quat_conj(joint_rotation(tgt.body_quat, w, f0, i, p)),
                                     joint_rotation(tgt.body_quat, w, f1, i, p))) / dt
        s_angvel = accumulate(s_angvel, norms, ws - wt)
        s_tau = accumulate(s_tau, norms, joint_torque_world(m, rec, w, f, i))
        mass += m.body_mass[w, i]
    e[3] = wp.length(s_local) / real(nb)  # the pelvis (body 0) is at the origin of both frames: d = 0
    e[4] = wp.length(s_angvel) / nj
    # end: end effectors in the character frame
    s_end = vec3()
    for k in range(lp.end_bodies.shape[0]):
        b = lp.end_bodies[k]
        d = character_frame_pos(rec.body_pos, w, f, b, hs) - character_frame_pos(tgt.body_pos, w, f, b, ht)
        s_end = accumulate(s_end, norms, d)
    e[5] = wp.length(s_end)
    e[6] = wp.length(s_tau) / (mass * nj)
    # slide, skip: feet in contact
    s_slide = vec3()
    touching = int(0)
    for k in range(2):
        foot = lp.feet[k]
        if foot_in_contact(m, rec, w, f, foot) != 0:
            touching += 1
            s_slide = accumulate(s_slide, norms, contact_velocity(m, rec, w, foot, f0, f1, dt))
    e[7] = wp.length(s_slide)
    e[8] = ZERO
    if touching == 0:
        e[8] = ONE
    return e


@wp.kernel
def loss_integrand_kernel(m: ModelArrays, rec: RecordArrays, tgt: TargetArrays, lp: LossParams,
                          integrand: wp.array3d(dtype=real)):
    """Each term's integrand at frame ``f`` of world ``w`` times its quadrature weight, into ``integrand[w, f]``
    ((W, F, terms); frames past the world's target are not written). Summed over the frames in order by
    :func:`loss_finalize_kernel`, not by atomics here: a GPU's atomics add in no fixed order, and in float32 the
    rounding of a different order moved whole fits (the same seed recovered 2.227 and 2.137 kg on one H100)."""
    w, f = wp.tid()
    nf = tgt.frames[w]
    if f >= nf:
        return
    dt = lp.record_dt
    h = dt * tgt.frame_weight[w, f]
    if f == 0 or f == nf - 1:
        h = HALF * h
    f1 = wp.min(f + 1, nf - 1)
    f0 = f1 - 1
    e = vecT()
    if lp.form == FORM_REPORT:
        e = report_errors(m, rec, tgt, lp, w, f, f0, f1, dt)
    else:
        e = warpgait_errors(m, rec, tgt, lp, w, f, f0, f1, dt)
    e[9] = grf_error(m, rec, tgt, lp, w, f)
    for t in range(NUM_TERMS):
        integrand[w, f, t] = h * (ONE - wp.exp(-lp.scale[t] * e[t]))


@wp.kernel
def loss_finalize_kernel(rec: RecordArrays, tgt: TargetArrays, lp: LossParams, integrand: wp.array3d(dtype=real),
                         terms: wp.array2d(dtype=real), total: wp.array(dtype=real), fell: wp.array(dtype=wp.int32)):
    """Each world's terms and total from its integrands, summed frame after frame (the same order on every
    device); a fallen world's total is its fall loss."""
    w = wp.tid()
    nf = tgt.frames[w]
    down = 0
    if rec.terminated.shape[0] > 0:
        if rec.terminated[w, nf - 1] != 0:
            down = 1
    if lp.form == FORM_REPORT:
        h0 = rec.com_pos[w, 0][1]
        for f in range(nf):
            if rec.com_pos[w, f][1] < real(0.1) * h0:
                down = 1
    fell[w] = down
    s = ZERO
    for t in range(NUM_TERMS):
        v = ZERO
        if down == 0:
            integral = ZERO
            for f in range(nf):
                integral += integrand[w, f, t]
            v = lp.weight[t] * wp.max(integral - lp.threshold[t], ZERO)
        terms[w, t] = v
        s += v
    if down != 0:
        s = lp.fall_loss[w]
    total[w] = s
