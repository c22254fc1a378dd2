"""Warp data types of the engine: scalar/vector aliases and the structs that group kernel arguments.

Everything is float64: the engine is verified against MuJoCo to 1e-4 in accelerations and must integrate
long walks without drift; float64 costs little on CPUs and on H100-class GPUs.

Array shapes use ``W`` worlds, ``B`` bodies, ``C`` contact points, ``nq``/``nv`` position/velocity
coordinates (MuJoCo layout), ``F`` recorded frames.
"""

import warp as wp

real = wp.float64
vec3 = wp.vec3d
vec4 = wp.vec4d  # quaternions in w, x, y, z order (MuJoCo's), not Warp's x, y, z, w
mat33 = wp.mat33d
vec6 = wp.spatial_vectord  # spatial vectors: (angular; linear), motion [w; v_o], force [n_o; f]
mat66 = wp.spatial_matrixd
mat63 = wp.types.matrix((6, 3), real)  # motion subspace, up to 3 columns (unused columns zero)

JOINT_FREE = wp.constant(0)
JOINT_BALL = wp.constant(1)
JOINT_HINGE = wp.constant(2)
JOINT_UNIVERSAL = wp.constant(3)

INTEGRATOR_EULER = wp.constant(0)
INTEGRATOR_RK4 = wp.constant(1)


@wp.struct
class ModelArrays:
    """Topology (shared by all worlds) and inertial parameters (per world)."""

    body_parent: wp.array(dtype=wp.int32)  # (B,) parent index, -1 for the root; parents precede children
    joint_type: wp.array(dtype=wp.int32)  # (B,) JOINT_*
    q_start: wp.array(dtype=wp.int32)  # (B,) first qpos index of each body's joint
    v_start: wp.array(dtype=wp.int32)  # (B,) first qvel index
    joint_pos_parent: wp.array(dtype=vec3)  # (B,) anchor in the parent frame [m]
    joint_rot_parent: wp.array(dtype=mat33)  # (B,) joint-frame rotation in the parent frame
    joint_pos_child: wp.array(dtype=vec3)  # (B,) anchor in the child frame [m]
    joint_axis0: wp.array(dtype=vec3)  # (B,) hinge / first universal axis (joint frame)
    joint_axis1: wp.array(dtype=vec3)  # (B,) second universal axis (child frame)
    joint_cone: wp.array(dtype=real)  # (B,) ball-joint rotation limit [rad] (<0: none)
    dof_lower: wp.array(dtype=real)  # (nv,) lower limit [rad] (hinge/universal; -1e30 none)
    dof_upper: wp.array(dtype=real)  # (nv,) upper limit [rad]
    dof_damping: wp.array(dtype=real)  # (nv,) viscous damping [N·m·s/rad]
    contact_body: wp.array(dtype=wp.int32)  # (C,) body of each ground-contact point
    contact_pos: wp.array(dtype=vec3)  # (C,) contact point in its body frame [m]
    body_mass: wp.array2d(dtype=real)  # (W, B) [kg]
    body_com: wp.array2d(dtype=vec3)  # (W, B) centre of mass in the body frame [m]
    body_inertia: wp.array2d(dtype=mat33)  # (W, B) inertia about the COM in the body frame [kg·m²]


@wp.struct
class Options:
    """Scalar simulation options shared by all worlds."""

    dt: real  # time step [s]
    gravity: vec3  # [m/s²], world frame
    ground: wp.int32  # 1: ground half-space y <= 0 active
    contact_stiffness: real  # normal spring per contact point [N/m]
    contact_damping: real  # normal damper [N·s/m]
    friction: real  # Coulomb coefficient
    tangent_stiffness: real  # stick spring per contact point [N/m]
    tangent_damping: real  # [N·s/m]
    limit_stiffness: real  # joint-limit spring [N·m/rad]
    limit_damping: real  # joint-limit damper [N·m·s/rad]
    integrator: wp.int32  # INTEGRATOR_EULER or INTEGRATOR_RK4


@wp.struct
class StateArrays:
    """Per-world state; advanced in place by the step kernel."""

    time: wp.array(dtype=real)  # (W,) [s]
    qpos: wp.array2d(dtype=real)  # (W, nq) MuJoCo layout
    qvel: wp.array2d(dtype=real)  # (W, nv) MuJoCo layout
    contact_anchor: wp.array2d(dtype=vec3)  # (W, C) stick anchor on the ground [m]
    contact_active: wp.array2d(dtype=wp.int32)  # (W, C) 1 while the point is in contact


@wp.struct
class ControlArrays:
    """Per-world joint-space control: tau = tau_ff + kp·(q_target ⊖ q) − kd·qvel on every non-root DOF,
    plus external wrenches on bodies."""

    qpos_target: wp.array2d(dtype=real)  # (W, nq) PD targets (root entries ignored)
    kp: wp.array2d(dtype=real)  # (W, nv) [N·m/rad]
    kd: wp.array2d(dtype=real)  # (W, nv) [N·m·s/rad]
    tau_ff: wp.array2d(dtype=real)  # (W, nv) feed-forward generalized force (root entries: force [N], torque [N·m] body frame)
    body_force: wp.array2d(dtype=vec3)  # (W, B) force at the body COM [N], world frame
    body_torque: wp.array2d(dtype=vec3)  # (W, B) torque [N·m], world frame


@wp.struct
class Scratch:
    """Per-world, per-body work arrays of one dynamics evaluation (spatial quantities about the root origin)."""

    rot: wp.array2d(dtype=mat33)  # (W, B) body rotation
    pos: wp.array2d(dtype=vec3)  # (W, B) body-frame origin [m]
    S: wp.array2d(dtype=mat63)  # (W, B) motion subspace
    v: wp.array2d(dtype=vec6)  # (W, B) spatial velocity
    c: wp.array2d(dtype=vec6)  # (W, B) velocity-product acceleration
    IA: wp.array2d(dtype=mat66)  # (W, B) articulated inertia
    pA: wp.array2d(dtype=vec6)  # (W, B) articulated bias force
    U: wp.array2d(dtype=mat63)  # (W, B)
    Dinv: wp.array2d(dtype=mat33)  # (W, B)
    u: wp.array2d(dtype=vec3)  # (W, B)
    a: wp.array2d(dtype=vec6)  # (W, B) spatial acceleration
    tau: wp.array2d(dtype=real)  # (W, nv) total generalized force of the last evaluation
    arm: wp.array2d(dtype=real)  # (W, nv) implicit spring-damper inertia h·kd + h²·kp [kg·m²]
    qacc: wp.array2d(dtype=real)  # (W, nv) generalized acceleration (MuJoCo layout)
    contact_force: wp.array2d(dtype=vec3)  # (W, C) ground force on each contact point [N], world
    contact_depth: wp.array2d(dtype=real)  # (W, C) penetration [m] (>0 in contact)


@wp.struct
class RK4Arrays:
    """Per-world work arrays of the RK4 integrator."""

    q0: wp.array2d(dtype=real)  # (W, nq) state at the start of the step
    v0: wp.array2d(dtype=real)  # (W, nv)
    vsum: wp.array2d(dtype=real)  # (W, nv) weighted stage velocities
    asum: wp.array2d(dtype=real)  # (W, nv) weighted stage accelerations
