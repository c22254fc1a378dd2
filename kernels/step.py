"""Engine kernels: one thread per world. ``step_kernel`` advances every world by ``n_substeps`` steps inside
a single launch (launch overhead is paid once per recorded frame, not once per step), ``forward_kernel``
evaluates accelerations without stepping, ``record_kernel`` writes one recorded frame."""

import warp as wp

from .articulation import euler_step, evaluate, rk4_step, rot_to_quat
from .types import INTEGRATOR_RK4, ControlArrays, ModelArrays, Options, RK4Arrays, Scratch, StateArrays, real, vec3, vec4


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
    contact_depth: wp.array3d(dtype=real)  # (W, F, C) penetration [m] (>0 in contact)


@wp.kernel(enable_backward=False)
def step_kernel(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch, rk: RK4Arrays,
                n_substeps: int):
    w = wp.tid()
    for _s in range(n_substeps):
        if opt.integrator == INTEGRATOR_RK4:
            rk4_step(w, m, opt, st, ctl, scr, rk)
        else:
            euler_step(w, m, opt, st, ctl, scr)


@wp.kernel(enable_backward=False)
def forward_kernel(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch):
    w = wp.tid()
    evaluate(w, m, opt, st, ctl, scr, 0, real(0.0))


@wp.kernel(enable_backward=False)
def record_kernel(m: ModelArrays, opt: Options, st: StateArrays, ctl: ControlArrays, scr: Scratch,
                  rec: RecordArrays, frame: int):
    w = wp.tid()
    evaluate(w, m, opt, st, ctl, scr, 0, real(0.0))
    rec.time[w, frame] = st.time[w]
    for j in range(st.qpos.shape[1]):
        rec.qpos[w, frame, j] = st.qpos[w, j]
    for j in range(st.qvel.shape[1]):
        rec.qvel[w, frame, j] = st.qvel[w, j]
        rec.tau[w, frame, j] = scr.tau[w, j]
    nb = m.body_parent.shape[0]
    total = real(0.0)
    mc = vec3()
    mv = vec3()
    for i in range(nb):
        R = scr.rot[w, i]
        p = scr.pos[w, i]
        rec.body_pos[w, frame, i] = p
        rec.body_quat[w, frame, i] = rot_to_quat(R)
        mass = m.body_mass[w, i]
        c = p + R * m.body_com[w, i]
        v = scr.v[w, i]
        # velocity of the COM point: v_o + ω × (c − o)
        c_rel = c - vec3(st.qpos[w, 0], st.qpos[w, 1], st.qpos[w, 2])
        vc = vec3(v[3], v[4], v[5]) + wp.cross(vec3(v[0], v[1], v[2]), c_rel)
        total += mass
        mc += mass * c
        mv += mass * vc
    rec.com_pos[w, frame] = mc / total
    rec.com_vel[w, frame] = mv / total
    for k in range(m.contact_body.shape[0]):
        b = m.contact_body[k]
        rec.contact_pos[w, frame, k] = scr.pos[w, b] + scr.rot[w, b] * m.contact_pos[k]
        rec.contact_force[w, frame, k] = scr.contact_force[w, k]
        rec.contact_depth[w, frame, k] = scr.contact_depth[w, k]
