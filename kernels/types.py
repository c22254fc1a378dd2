"""Warp data types of the engine: scalar/vector aliases and the structs that group kernel arguments.

Precision: float64 by default — the engine is verified against MuJoCo in float64 and must integrate long walks
without drift; float64 costs little on CPUs and on H100-class GPUs. ``WARPGAIT_PRECISION=float32`` in the
environment (read once, at import) builds every kernel and array in float32 instead, for the whole process; its
error against float64 is measured in ``bench/precision.py`` (``bench/results/precision_cpu.json``).

Fast math: ``WARPGAIT_FAST_MATH=1`` (read once, at import, like the precision) compiles every engine and loss
kernel for CUDA with ``--use_fast_math``: float32 division, square root and sin/cos/atan2 by their approximate
hardware forms and denormals flushed to zero. It changes only float32 arithmetic on a GPU: float64 operations keep
their IEEE rounding, and Warp's CPU compiler ignores the option, so the CPU backend (and every test that runs on
it) computes the same with it or without. Its error on a GPU is measured against a CPU float64 reference by
``bench/cuda_check.py`` (docs/speed.md).

Array shapes use ``W`` worlds, ``B`` bodies, ``C`` contact points, ``nq``/``nv`` position/velocity
coordinates (MuJoCo layout), ``F`` recorded frames.
"""

import os

import warp as wp

PRECISION = os.environ.get("WARPGAIT_PRECISION", "float64").strip().lower()
if PRECISION not in ("float64", "float32"):
    raise ValueError(f"WARPGAIT_PRECISION (environment): expected float64 or float32, got {PRECISION!r}")
_fast_math = os.environ.get("WARPGAIT_FAST_MATH", "0").strip().lower()
if _fast_math not in ("0", "1", "false", "true", "no", "yes", "off", "on", ""):
    raise ValueError(f"WARPGAIT_FAST_MATH (environment): expected 1 or 0, got {_fast_math!r}")
FAST_MATH = _fast_math in ("1", "true", "yes", "on")
#: the Warp module options of every kernel module of the engine (``wp.set_module_options`` / ``module_options``)
MODULE_OPTIONS = {"fast_math": FAST_MATH}
if PRECISION == "float32":
    real, vec2, vec3, vec4, mat33 = wp.float32, wp.vec2f, wp.vec3f, wp.vec4f, wp.mat33f
    vec6, mat66 = wp.spatial_vectorf, wp.spatial_matrixf
else:
    real, vec2, vec3, vec4, mat33 = wp.float64, wp.vec2d, wp.vec3d, wp.vec4d, wp.mat33d
    vec6, mat66 = wp.spatial_vectord, wp.spatial_matrixd
# vec4: quaternions in w, x, y, z order (MuJoCo's), not Warp's x, y, z, w
# vec6: spatial vectors (angular; linear), motion [w; v_o], force [n_o; f]
mat63 = wp.types.matrix((6, 3), real)  # motion subspace, up to 3 columns (unused columns zero)
mat16 = wp.types.matrix((1, 6), real)  # one row of a 6×6 or 6×3 product (a lane's row of a body's algebra)
mat13 = wp.types.matrix((1, 3), real)
vec7 = wp.types.vector(length=7, dtype=real)  # a row of an articulated inertia and that component of its bias force

JOINT_FREE = wp.constant(0)
JOINT_BALL = wp.constant(1)
JOINT_HINGE = wp.constant(2)
JOINT_UNIVERSAL = wp.constant(3)

TERM_NONE = wp.constant(0)
TERM_FALL = wp.constant(1)
TERM_BODY_CONTACT = wp.constant(2)
TERM_HEADING = wp.constant(3)
TERM_LEG_CROSSING = wp.constant(4)
TERM_NONFINITE = wp.constant(5)
TERM_FLIGHT = wp.constant(6)  # flew away: no foot loaded for too long, or the COM far above its start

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
class TreeLevels:
    """The kinematic tree by levels, for kernels that give each body its own thread (:mod:`.block_step`):
    bodies of one depth are processed together, parents before children (children before parents going up)."""

    depth: wp.array(dtype=wp.int32)  # (B,) 0 for the root
    max_depth: wp.int32
    child_start: wp.array(dtype=wp.int32)  # (B,) first entry of each body's children in ``children``
    child_count: wp.array(dtype=wp.int32)  # (B,)
    children: wp.array(dtype=wp.int32)  # (max(B - 1, 1),) each body's children, highest index first
    contact_start: wp.array(dtype=wp.int32)  # (B,) first contact point of each body (points are grouped by body)
    contact_count: wp.array(dtype=wp.int32)  # (B,)
    level_start: wp.array(dtype=wp.int32)  # (max_depth + 1,) first entry of each depth's bodies in ``level_bodies``
    level_count: wp.array(dtype=wp.int32)  # (max_depth + 1,)
    level_bodies: wp.array(dtype=wp.int32)  # (B,) the bodies by depth, each depth's in index order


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
    tau_ctrl: wp.array2d(dtype=real)  # (W, nv) controller torques of the last evaluation
    ctrl_kp: wp.array2d(dtype=real)  # (W, nv) controller PD stiffness per DOF (for implicit integration)
    ctrl_kd: wp.array2d(dtype=real)  # (W, nv) controller PD damping per DOF
    arm: wp.array2d(dtype=real)  # (W, nv) implicit spring-damper inertia h·kd + h²·kp [kg·m²]
    qacc: wp.array2d(dtype=real)  # (W, nv) generalized acceleration (MuJoCo layout)
    contact_force: wp.array2d(dtype=vec3)  # (W, C) ground force on each contact point [N], world
    contact_depth: wp.array2d(dtype=real)  # (W, C) penetration [m] (>0 in contact)
    contact_impulse: wp.array2d(dtype=vec3)  # (W, C) ∫ ground force dt since the last recorded frame [N·s]
    impulse_time: wp.array(dtype=real)  # (W,) time that impulse covers [s]


@wp.struct
class RK4Arrays:
    """Per-world work arrays of the RK4 integrator."""

    q0: wp.array2d(dtype=real)  # (W, nq) state at the start of the step
    v0: wp.array2d(dtype=real)  # (W, nv)
    vsum: wp.array2d(dtype=real)  # (W, nv) weighted stage velocities
    asum: wp.array2d(dtype=real)  # (W, nv) weighted stage accelerations


@wp.struct
class ControllerArrays:
    """A SIMBICON controller compiled for a batch: structure shared by all worlds, parameters per world.

    S states, T trajectories, K components, N knots, P ground probes (points of non-foot shapes)."""

    enabled: wp.int32  # 0: no controller (the arrays below may be empty)
    state_stance: wp.array(dtype=wp.int32)  # (S,) 0 left, 1 right, 2 reverse, 3 same (applied on entry)
    state_transition: wp.array(dtype=wp.int32)  # (S,) 0 foot contact, 1 time
    state_next: wp.array(dtype=wp.int32)  # (S,)
    state_min_phase: wp.array(dtype=real)  # (S,)
    state_min_force: wp.array(dtype=real)  # (S,) [N]
    state_traj_start: wp.array(dtype=wp.int32)  # (S,)
    state_traj_count: wp.array(dtype=wp.int32)  # (S,)
    traj_body_left: wp.array(dtype=wp.int32)  # (T,) joint (body index) in left stance; 0 = the root target
    traj_body_right: wp.array(dtype=wp.int32)  # (T,) in right stance
    traj_frame: wp.array(dtype=wp.int32)  # (T,) 0 parent, 1 character (heading)
    traj_comp_start: wp.array(dtype=wp.int32)  # (T,)
    traj_comp_count: wp.array(dtype=wp.int32)  # (T,)
    comp_axis: wp.array(dtype=vec3)  # (K,) unit rotation axis
    comp_reverse: wp.array(dtype=wp.int32)  # (K,) 0 never, 1 on left stance, 2 on right stance
    comp_knot_start: wp.array(dtype=wp.int32)  # (K,)
    comp_knot_count: wp.array(dtype=wp.int32)  # (K,)
    comp_has_feedback: wp.array(dtype=wp.int32)  # (K,)
    comp_fb_axis: wp.array(dtype=vec3)  # (K,) projection axis (heading frame)
    comp_fb_limits: wp.array(dtype=vec4)  # (K,) d_min, d_max, v_min, v_max
    knot_phase: wp.array(dtype=real)  # (N,)
    joint_max_torque: wp.array(dtype=real)  # (B,) [N·m], per child-frame axis
    joint_torque_scale: wp.array(dtype=vec3)  # (B,) child-frame axis scales
    probe_body: wp.array(dtype=wp.int32)  # (P,)
    probe_pos: wp.array(dtype=vec3)  # (P,) body frame [m]
    probe_radius: wp.array(dtype=real)  # (P,) [m]
    hip_left: wp.int32
    hip_right: wp.int32
    foot_left: wp.int32
    foot_right: wp.int32
    fade_start: real  # [m] pelvis height
    fade_end: real
    fall_fraction: real  # COM height fraction
    body_contact: wp.int32
    max_airborne: real  # [s] no foot loaded for longer → TERM_FLIGHT (≤ 0: off)
    rise_fraction: real  # COM above this multiple of its initial height → TERM_FLIGHT (≤ 0: off)
    max_heading_dev: real  # [rad], < 0: off
    leg_crossing: wp.int32
    # per world
    state_duration: wp.array2d(dtype=real)  # (W, S) [s]
    knot_value: wp.array2d(dtype=real)  # (W, N) [rad]
    comp_offset: wp.array2d(dtype=real)  # (W, K) [rad]
    comp_scale: wp.array2d(dtype=real)  # (W, K)
    comp_cd: wp.array2d(dtype=real)  # (W, K) [rad/m]
    comp_cv: wp.array2d(dtype=real)  # (W, K) [rad·s/m]
    kp: wp.array2d(dtype=real)  # (W, B) [N·m/rad]; body 0 = the pelvis (root) gains
    kd: wp.array2d(dtype=real)  # (W, B) [N·m·s/rad]
    desired_heading: wp.array(dtype=real)  # (W,) [rad]
    clearance: wp.array(dtype=vec4)  # (W,) swing-foot clearance: peak height [m], kp [N/m], kd [N·s/m], max force [N]
    clearance_phase: wp.array(dtype=vec2)  # (W,) its phase window (start, end)
    swing_lift: wp.array(dtype=vec4)  # (W,) the swing leg's targets lifted by IK: weight 0…1, peak height [m], phase
    # window (start, end) of its height curve
    support: wp.array(dtype=real)  # (W,) gravity compensation through the stance leg: fraction of the weight
    speed_control: wp.array(dtype=vec3)  # (W,) the stance leg's forward virtual force: speed [m/s], gain [1/s],
    # max force [N] (gain 0: off)


@wp.struct
class ControllerState:
    """Per-world controller state and work arrays."""

    fsm_state: wp.array(dtype=wp.int32)  # (W,)
    stance: wp.array(dtype=wp.int32)  # (W,) 0 left, 1 right
    phase: wp.array(dtype=real)  # (W,)
    steps: wp.array(dtype=wp.int32)  # (W,) transitions so far
    terminated: wp.array(dtype=wp.int32)  # (W,) 0 running, else the reason code (TERM_*)
    term_time: wp.array(dtype=real)  # (W,) [s]
    com0_y: wp.array(dtype=real)  # (W,) initial COM height [m]
    airborne: wp.array(dtype=real)  # (W,) time since a foot last carried load [s]
    com: wp.array(dtype=vec3)  # (W,) COM of the last evaluation [m]
    foot_force: wp.array(dtype=vec2)  # (W,) vertical ground force on the left and right foot after the last
    # step [N]; the controller reads these (not the scratch contact forces, which a recording evaluation rewrites)
    target: wp.array2d(dtype=vec4)  # (W, B) desired joint rotation (joint frame; root: world)
    tau_world: wp.array2d(dtype=vec3)  # (W, B) work: joint torques in world axes
