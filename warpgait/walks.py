"""Built-in controllers: the canonical forward walk, adapted from Cartwheel-3d's fWalk for the standard model.

Numbers from ``momo55555/SimbiconPlatform:Data/controllers/bipV2/fWalk.sbc`` (research notes §A.2.3): one state
of 0.5 s with ``reverse`` stance on foot contact; swing hip (twist, sagittal with feedback cd = cv = −0.55,
coronal with cd 0.55, cv 0.30), knees, heading-relative ankles (stance ankle feedback 0.2/0.2), arms, spine and
neck. Cartwheel's joint names map to warpgait's: SWING_Hip → SWING_hip, pelvis_torso → spine, torso_head → neck,
lShoulder → shoulder_l, … Gains: fWalk's (root kd 300 as in Cartwheel's Python Walking.py); wrists (no Cartwheel
counterpart) 30/3.

fWalk was made for Cartwheel's bipV2 character, whose segment lengths and masses differ from the de Leva
standard model; with fWalk's numbers alone the standard model falls within a second. :data:`ADJUSTMENTS` are 16
offsets, scales and gains on top of fWalk's values, found by CMA-ES walking 6 conditions at once (nominal, pushes,
a 9.5 kg vest, ±20 % segment masses): ``bench/tune_walk.py`` reproduces them.
"""

from __future__ import annotations

from .controller import Component, Controller, Feedback, Gains, State, Trajectory

X, Y, Z = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]


#: names and search bounds of the adjustments to fWalk (see the module docstring and bench/tune_walk.py)
ADJUSTMENT_BOUNDS = {
    "swing_hip_offset": (-0.8, 0.3),  # [rad] added to the swing hip's sagittal trajectory
    "swing_hip_scale": (0.3, 2.0),  # × the swing hip's sagittal trajectory
    "swing_knee_offset": (-0.3, 1.2),  # [rad]
    "stance_knee_offset": (-0.1, 0.6),  # [rad]
    "swing_ankle_offset": (-1.0, 1.0),  # [rad]
    "swing_ankle_scale": (0.0, 1.5),
    "stance_ankle_offset": (-0.3, 0.6),  # [rad]
    "cd": (-1.2, 0.0),  # sagittal swing-hip feedback [rad/m]
    "cv": (-1.2, 0.0),  # [rad·s/m]
    "cd_coronal": (0.0, 1.5),
    "cv_coronal": (0.0, 1.5),
    "duration": (0.3, 0.7),  # [s] expected step time
    "pelvis_lean": (-0.1, 0.4),  # [rad] forward pitch of the pelvis target
    "hip_gain": (0.3, 3.0),  # × hip kp and kd
    "swing_hip_coronal_offset": (-0.4, 0.2),  # [rad] (reversed on left stance with the base angle)
    "knee_gain": (0.5, 4.0),  # × knee kp and kd
}
ADJUSTMENT_NAMES = tuple(ADJUSTMENT_BOUNDS)

#: the canonical walk's adjustments (bench/tune_walk.py)
ADJUSTMENTS = {
    "swing_hip_offset": -0.2859,
    "swing_hip_scale": 0.6532,
    "swing_knee_offset": 0.646,
    "stance_knee_offset": 0.2398,
    "swing_ankle_offset": 0.0688,
    "swing_ankle_scale": 0.5071,
    "stance_ankle_offset": 0.4994,
    "cd": -0.0013,
    "cv": -0.2388,
    "cd_coronal": 0.8433,
    "cv_coronal": 0.0819,
    "duration": 0.4931,
    "pelvis_lean": 0.1675,
    "hip_gain": 0.8973,
    "swing_hip_coronal_offset": -0.1764,
    "knee_gain": 1.4218
}


def canonical_walk(adjustments: dict | None = None) -> Controller:
    """The canonical forward walk (``warpgait simulate --controller walk``): fWalk plus :data:`ADJUSTMENTS`
    (or the ``adjustments`` given, missing names taken from :data:`ADJUSTMENTS`)."""
    adj = dict(ADJUSTMENTS)
    if adjustments:
        unknown = set(adjustments) - set(ADJUSTMENT_NAMES)
        if unknown:
            raise ValueError(f"unknown walk adjustment(s): {', '.join(sorted(unknown))}")
        adj.update(adjustments)
    c = fwalk()
    by_joint = {t.joint: t for t in c.states[0].trajectories}
    hip = by_joint["SWING_hip"].components
    hip[1].offset, hip[1].scale = adj["swing_hip_offset"], adj["swing_hip_scale"]
    hip[1].feedback.cd, hip[1].feedback.cv = adj["cd"], adj["cv"]
    hip[2].offset = adj["swing_hip_coronal_offset"]
    hip[2].feedback.cd, hip[2].feedback.cv = adj["cd_coronal"], adj["cv_coronal"]
    by_joint["SWING_knee"].components[0].offset = adj["swing_knee_offset"]
    by_joint["STANCE_knee"].components[0].offset = adj["stance_knee_offset"]
    ankle = by_joint["SWING_ankle"].components[0]
    ankle.offset, ankle.scale = adj["swing_ankle_offset"], adj["swing_ankle_scale"]
    by_joint["STANCE_ankle"].components[0].offset = adj["stance_ankle_offset"]
    c.states[0].duration = adj["duration"]
    c.states[0].trajectories.append(Trajectory("root", components=[Component(X, [[0.0, 0.0]],
                                                                             offset=adj["pelvis_lean"])]))
    for joint, factor in (("hip", adj["hip_gain"]), ("knee", adj["knee_gain"])):
        g = c.gains[joint]
        c.gains[joint] = Gains(g.kp * factor, g.kd * factor, g.max_torque, list(g.torque_scale))
    c.name = "walk"
    return c.validate()


def fwalk() -> Controller:
    """Cartwheel's fWalk mapped onto warpgait's joint names, without adjustments (falls on the standard model)."""
    trajectories = [
        Trajectory("SWING_hip", frame="character", components=[
            Component(Y, [[0.732441, -0.2]], reverse_on="left"),
            Component(X, [[0.023411, -0.091589], [0.230769, -0.476365], [0.521739, -0.218055],
                          [0.709030, -0.035635], [0.842809, -0.002125], [0.986622, -0.000708]],
                      feedback=Feedback(Z, cd=-0.55, cv=-0.55)),
            Component(Z, [[0.732441, -0.021375]], reverse_on="left", feedback=Feedback(X, cd=0.55, cv=0.30)),
        ]),
        Trajectory("SWING_knee", components=[
            Component(X, [[0.016722, 0.887089], [0.250836, 0.800963], [0.428094, 0.659216], [0.555184, 0.478290],
                          [0.632107, 0.142159], [0.775920, -0.027983], [0.993311, -0.031620]])]),
        Trajectory("STANCE_knee", components=[
            Component(X, [[0.046823, 0.396230], [0.207358, 0.134641], [0.662207, -0.011162], [1.0, 0.0]])]),
        Trajectory("SWING_ankle", frame="character", components=[
            Component(X, [[0.0, 1.580395], [0.224080, 0.862791], [0.431438, -0.048689], [0.688963, -0.710860],
                          [0.986622, -0.782532]])]),
        Trajectory("STANCE_ankle", frame="character", components=[
            Component(X, [[0.016722, -0.203606], [0.551839, -0.217268], [1.0, 0.030252]],
                      feedback=Feedback(Z, cd=0.2, cv=0.2))]),
        Trajectory("STANCE_shoulder", components=[
            Component(Z, [[0.0, 1.57], [1.0, 1.57]], reverse_on="left"),
            Component(X, [[0.036789, 0.087916], [0.665552, -0.282452], [0.989967, -0.224412]])]),
        Trajectory("SWING_shoulder", components=[
            Component(Z, [[0.0, 1.57], [1.0, 1.57]], reverse_on="right"),
            Component(X, [[0.003344, 0.030020], [0.180602, 0.002729], [0.494983, -0.011906], [0.802676, 0.068758],
                          [0.986622, 0.078197]])]),
        Trajectory("STANCE_elbow", components=[
            Component(Y, [[0.033445, 0.310933], [0.521739, 0.419418], [0.939799, 0.310933]], reverse_on="left")]),
        Trajectory("SWING_elbow", components=[
            Component(Y, [[0.003344, -0.036889], [0.608696, -0.391027], [1.0, -0.3]], reverse_on="left")]),
        Trajectory("spine", frame="character", components=[
            Component(Y, [[0.010033, 0.000340], [0.505017, -0.000323], [0.986622, -0.001158]], reverse_on="right"),
            Component(X, [[0.117057, -0.001063], [0.511706, 0.024454]]),
            Component(Z, [[0.0, 0.0], [0.280602, 0.015874], [0.99, 0.0]], reverse_on="right")]),
        Trajectory("neck", frame="character", components=[
            Component(Y, [[0.010033, 0.0], [0.508361, 0.05], [0.986622, 0.0]], reverse_on="right")]),
    ]
    gains = {
        "root": Gains(3000.0, 300.0, torque_scale=[1.0, 0.2, 1.0]),
        "spine": Gains(150.0, 25.0, torque_scale=[1.0, 0.2, 1.0]),
        "neck": Gains(275.0, 27.0, torque_scale=[1.0, 0.2, 1.0]),
        "hip": Gains(410.0, 41.0, torque_scale=[1.0, 0.66, 1.0]),
        "knee": Gains(410.0, 40.0),
        "ankle": Gains(65.0, 16.0, torque_scale=[1.0, 0.2, 0.2]),
        "shoulder": Gains(110.0, 11.0, torque_scale=[0.5, 1.0, 1.0]),
        "elbow": Gains(110.0, 11.0, torque_scale=[0.2, 1.0, 1.0]),
        "wrist": Gains(30.0, 3.0),
    }
    return Controller(name="fwalk", states=[State("step", duration=0.5, stance="reverse", transition="foot_contact",
                                                 trajectories=trajectories)],
                      gains=gains, start_stance="left").validate()


BUILTIN = {"walk": canonical_walk, "fwalk": fwalk}


def crude_start(model, speed: float = 1.0):
    """A hand-set left-stance pose a step after right toe-off, moving forward at ``speed`` [m/s]: arms down,
    left leg nearly straight under the pelvis, right leg behind with the knee bent; the lowest contact point
    1 mm above the ground. Only a seed for :func:`walk_initial_state`."""
    import numpy as np

    from .kinematics import _axis_angle, forward_kinematics
    from .model import matrix_to_quat

    q = model.zero_qpos()
    qs = model.q_starts()

    def put(joint, vals):
        i = model.joint_index(joint)
        q[qs[i]:qs[i] + len(vals)] = vals

    put("shoulder_l", matrix_to_quat(_axis_angle(Z, -1.57)))
    put("shoulder_r", matrix_to_quat(_axis_angle(Z, 1.57)))
    hip, knee = 0.35, 0.9
    put("hip_r", matrix_to_quat(_axis_angle(X, hip)))
    put("knee_r", [knee])
    put("ankle_r", [0.3 - hip - knee, 0.0])
    put("hip_l", matrix_to_quat(_axis_angle(X, -0.15)))
    put("knee_l", [0.05])
    put("ankle_l", [0.1, 0.0])
    pos, rot = forward_kinematics(model, q)
    low = min(pos[i][1] + (rot[i] @ p)[1] for i, b in enumerate(model.bodies) for p in b.contact_points)
    q[1] = -low + 0.001
    v = np.zeros(model.nv)
    v[2] = speed
    return q, v


def walk_initial_state(model, controller=None, settle: float = 6.0, options=None, device="cpu"):
    """A consistent mid-stride initial state on the controller's own limit cycle.

    The controller walks from :func:`crude_start` for ``settle`` seconds; the state right after the next
    transition into left stance (phase 0) is returned as (qpos (nq,), qvel (nv,)). Raises
    :class:`~warpgait.errors.WarpgaitError` if the walk does not survive.
    """
    from .engine import Engine
    from .errors import WarpgaitError

    controller = controller or canonical_walk()
    eng = Engine(model, options, device=device, controller=controller)
    eng.reset(*crude_start(model))
    eng.step(int(round(settle / eng.options.dt)))
    cs = eng.controller_state
    steps0 = int(cs.steps.numpy()[0])
    for _ in range(int(round(2.0 / eng.options.dt))):
        if cs.terminated.numpy()[0]:
            break
        eng.step(1)
        if int(cs.steps.numpy()[0]) > steps0 and int(cs.stance.numpy()[0]) == 0:
            return eng.qpos[0].copy(), eng.qvel[0].copy()
    status = eng.controller_status()
    raise WarpgaitError(f"walk_initial_state: the walk of {model.name} did not settle "
                        f"(terminated: {status['terminated'][0]} at {status['termination_time'][0]} s)")
