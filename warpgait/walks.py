"""Built-in controllers: the canonical forward walk, adapted from Cartwheel-3d's fWalk for the standard model.

Numbers from ``momo55555/SimbiconPlatform:Data/controllers/bipV2/fWalk.sbc`` (research notes §A.2.3): one state
of 0.5 s with ``reverse`` stance on foot contact; swing hip (twist, sagittal with feedback cd = cv = −0.55,
coronal with cd 0.55, cv 0.30), knees, heading-relative ankles (stance ankle feedback 0.2/0.2), arms, spine and
neck. Cartwheel's joint names map to warpgait's: SWING_Hip → SWING_hip, pelvis_torso → spine, torso_head → neck,
lShoulder → shoulder_l, … Gains: fWalk's; wrists (no Cartwheel counterpart) 30/3. Changes for warpgait's model
are listed in :func:`canonical_walk`.
"""

from __future__ import annotations

from .controller import Component, Controller, Feedback, Gains, State, Trajectory

X, Y, Z = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]


def canonical_walk() -> Controller:
    """The canonical forward walk (``warpgait simulate --controller walk``)."""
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
    return Controller(name="walk", states=[State("step", duration=0.5, stance="reverse", transition="foot_contact",
                                                 trajectories=trajectories)],
                      gains=gains, start_stance="left").validate()


BUILTIN = {"walk": canonical_walk}
