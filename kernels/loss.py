"""Loss kernels: the founding report's tracking loss, for every world of a batch at once.

``loss_integrand_kernel`` runs one thread per (world, frame): it measures the nine error norms ‖E_m(t)‖ of the
simulated frame against the target frame, maps each through 1 − exp(−c_m‖E_m‖) and adds it, times the frame's
trapezoid weight [s], into ``integral[w, m]``. ``loss_finalize_kernel`` (one thread per world) applies the
threshold and weight of each term, {x}_H = max(0, x − H), and the fall rule (a terminated world's loss is
``fall_loss`` and its terms are zero).

Error norms (units): pos — pelvis origin [m]; vel — pelvis velocity (forward differences of the recorded frames)
[m/s]; head — pelvis heading about +Y [rad]; local — root-sum-square over joints of the angle between simulated and
target joint rotations [rad]; angvel — root-sum-square of the joint angular-velocity differences (differences of
the recorded joint rotations) [rad/s]; end — root-sum-square of the end-effector position differences relative
to the pelvis, in each one's heading frame [m]; effort — the simulation's joint-torque norm over actuated DOFs
[N·m] (no target); slide — root-sum-square of the horizontal speeds of contact points loaded in two consecutive
frames [m/s]; skip — 1 where the simulated stance side differs from the target's (target −1: unknown, ignored).
"""

import warp as wp

from .spatial import HALF, ONE, TWO, ZERO, quat_conj, quat_mul, quat_to_mat, quat_to_rotvec
from .step import RecordArrays
from .types import ModelArrays, real, vec3, vec4

# term order (index of ``integral``/``terms`` columns): pos, vel, head, local, angvel, end, effort, slide, skip


@wp.struct
class TargetArrays:
    """The motion each world should follow, on the recording's frame grid."""

    body_pos: wp.array3d(dtype=vec3)  # (W, F, B) body-frame origins [m]
    body_quat: wp.array3d(dtype=vec4)  # (W, F, B) body orientations (w, x, y, z)
    stance: wp.array2d(dtype=wp.int32)  # (W, F) 0 left, 1 right, −1 unknown
    frames: wp.array(dtype=wp.int32)  # (W,) frames that count (t ≤ tmax)


@wp.struct
class LossParams:
    """Per-term constants, (9,) each, in the order pos, vel, head, local, angvel, end, effort, slide, skip."""

    weight: wp.array(dtype=real)  # W_m
    threshold: wp.array(dtype=real)  # H_m [s]
    scale: wp.array(dtype=real)  # c_m [1 / unit of E_m]
    end_bodies: wp.array(dtype=wp.int32)  # body indices of the end effectors
    record_dt: real  # [s]
    fall_loss: real


@wp.func
def heading_of(q: vec4) -> real:
    """Rotation about +Y [rad] of a body's forward (+Z) axis."""
    R = quat_to_mat(q)
    return wp.atan2(R[0, 2], R[2, 2])


@wp.func
def wrap_angle(a: real) -> real:
    pi = real(3.141592653589793)
    return a - TWO * pi * wp.floor((a + pi) / (TWO * pi))


@wp.func
def rot_y_inv(h: real, v: vec3) -> vec3:
    """R_y(h)^T · v."""
    c = wp.cos(h)
    s = wp.sin(h)
    return vec3(c * v[0] - s * v[2], v[1], s * v[0] + c * v[2])


@wp.func
def joint_rotation(quats: wp.array3d(dtype=vec4), w: int, f: int, i: int, parent: int) -> vec4:
    return quat_mul(quat_conj(quats[w, f, parent]), quats[w, f, i])


@wp.kernel
def loss_integrand_kernel(m: ModelArrays, rec: RecordArrays, tgt: TargetArrays, lp: LossParams,
                          integral: wp.array2d(dtype=real)):
    w, f = wp.tid()
    nf = tgt.frames[w]
    if f >= nf:
        return
    dt = lp.record_dt
    h = dt
    if f == 0 or f == nf - 1:
        h = HALF * dt
    f1 = wp.min(f + 1, nf - 1)
    f0 = f1 - 1
    e = wp.vector(dtype=real, length=9)

    # root: position, velocity, heading
    e[0] = wp.length(rec.body_pos[w, f, 0] - tgt.body_pos[w, f, 0])
    vs = (rec.body_pos[w, f1, 0] - rec.body_pos[w, f0, 0]) / dt
    vt = (tgt.body_pos[w, f1, 0] - tgt.body_pos[w, f0, 0]) / dt
    e[1] = wp.length(vs - vt)
    hs = heading_of(rec.body_quat[w, f, 0])
    ht = heading_of(tgt.body_quat[w, f, 0])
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

    for t in range(9):
        wp.atomic_add(integral, w, t, h * (ONE - wp.exp(-lp.scale[t] * e[t])))


@wp.kernel
def loss_finalize_kernel(rec: RecordArrays, tgt: TargetArrays, lp: LossParams, integral: wp.array2d(dtype=real),
                         terms: wp.array2d(dtype=real), total: wp.array(dtype=real), fell: wp.array(dtype=wp.int32)):
    w = wp.tid()
    nf = tgt.frames[w]
    down = 0
    if rec.terminated.shape[0] > 0:
        if rec.terminated[w, nf - 1] != 0:
            down = 1
    fell[w] = down
    s = ZERO
    for t in range(9):
        v = ZERO
        if down == 0:
            v = lp.weight[t] * wp.max(integral[w, t] - lp.threshold[t], ZERO)
        terms[w, t] = v
        s += v
    if down != 0:
        s = lp.fall_loss
    total[w] = s
