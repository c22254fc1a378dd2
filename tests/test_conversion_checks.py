"""The fifteen reasons mocap → SIMBICON conversions fall (research notes §A.3), each checked on warpgait's
conversion of a round-trip capture (canonical walk → synthetic Kinect with 1.5 cm noise → pipeline)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warpgait import Engine, SimOptions
from warpgait.capture.calibrate import calibrate
from warpgait.capture.clean import clean
from warpgait.capture.personal import personal_model
from warpgait.capture.stance import detect_stance
from warpgait.capture.synthetic import synthetic_kinect
from warpgait.controller import Controller, ControllerError, catmull_rom
from warpgait.convert import convert, decompose
from warpgait.engine import Push
from warpgait.gait import steps, walk_summary
from warpgait.kinematics import forward_kinematics
from warpgait.walks import canonical_walk

# every test here shares the module's converted walk (a few minutes to build): one xdist worker builds it once
# (the suite runs with --dist loadgroup)
pytestmark = pytest.mark.xdist_group("conversion_checks")


@pytest.fixture(scope="module")
def conv(simulated):
    model, rec = simulated
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=0.015, seed=11)
    calibrated, cal = calibrate(clean(cap), 1.75)
    personal, _ = personal_model(calibrated, 1.75, 70.0)
    stance = detect_stance(calibrated)
    # half the default calibration generations (the CLI test runs the defaults end to end)
    controller, q0, v0, report = convert(calibrated, personal, stance, iterations=4, calibration_generations=10)
    return dict(model=model, rec=rec, calibrated=calibrated, cal=cal, personal=personal, stance=stance,
                controller=controller, q0=q0, v0=v0, report=report)


def _walk(c, seconds=12.0, pushes=(), record_dt=1 / 240):
    eng = Engine(c["personal"], SimOptions(), controller=c["controller"])
    eng.reset(c["q0"], c["v0"])
    eng.set_controller_state(stance=c["report"]["start_stance"], phase=0.0)
    return eng.simulate(seconds, record_dt=record_dt, pushes=pushes)


def test_01_phase_not_time(conv):
    for t in conv["controller"].states[0].trajectories:
        for comp in t.components:
            assert all(0.0 <= k[0] <= 1.0 for k in comp.knots)
    measured = conv["report"]["step_time_s"]
    true = np.mean([s["duration"] for s in steps(conv["rec"])])
    assert conv["controller"].states[0].duration == pytest.approx(conv["report"]["duration_margin"] * measured)
    assert abs(measured - true) / true < 0.02  # the state's time is the real step time (× the chosen margin)
    d = canonical_walk().to_dict()
    d["states"][0]["trajectories"][1]["components"][0]["knots"] = [[0.2, 1.0], [0.45, 0.5]]
    d["states"][0]["trajectories"][1]["components"][0]["knots"][1][0] = 0.45  # seconds-looking but valid
    d["states"][0]["trajectories"][1]["components"][0]["knots"].append([1.3, 0.0])
    with pytest.raises(ControllerError, match="phases, not seconds"):
        Controller.from_dict(d)


def test_02_transitions_happen_at_swing_foot_contact(conv):
    """Steps end when the swing foot lands (after mid-step), not by the clock: at ≥ 80 % of the transitions the new
    stance foot carries load. (The converted walk's heading drift still makes a few steps of one side time out;
    see the issue note.)"""
    rec = _walk(conv)
    st, phase = rec.stance[0], rec.phase[0]
    change = np.nonzero(np.diff(st) != 0)[0] + 1
    assert len(change) > 10
    feet = [rec.body_names.index("foot_l"), rec.body_names.index("foot_r")]
    fy = rec.contact_force[0, :, :, 1]
    loaded = []
    for i in change[2:]:  # after the first steps out of the initial state
        # the load can bounce off for a frame right after the impact
        loaded.append(fy[i - 1:i + 3][:, rec.contact_body == feet[st[i]]].sum(1).max() > 20.0)
        assert phase[i - 1] > 0.5  # never before mid-step
    assert np.mean(loaded) >= 0.8, f"{np.mean(loaded) * 100:.0f} % of steps ended by contact"


def test_03_component_order_and_axes_round_trip():
    R = Rotation.random(200, random_state=1).as_matrix()
    c = canonical_walk()
    for t in c.states[0].trajectories:
        axes = [comp.axis for comp in t.components]
        if len(axes) == 1:
            continue
        ang = decompose(R, axes)
        rebuilt = np.tile(np.eye(3), (len(R), 1, 1))
        for k, a in enumerate(axes):  # q = q_n ⋯ q_1
            rebuilt = Rotation.from_rotvec(np.outer(ang[:, k], a)).as_matrix() @ rebuilt
        if len(axes) == 3:
            err = np.degrees(Rotation.from_matrix(np.swapaxes(rebuilt, 1, 2) @ R).magnitude())
            assert err.max() < 1e-6, t.joint


def test_04_angles_from_the_t_pose_zero(conv):
    # arms hang down in the capture: the shoulders' z components are ±90° from the T-pose, as in Cartwheel
    for t in conv["controller"].states[0].trajectories:
        if t.joint.endswith("shoulder"):
            z = [k[1] for k in t.components[0].knots]
            assert np.allclose(z, 1.57, atol=0.15), z


def test_05_stance_reversal_signs(conv):
    """Coronal and twist components keep the template's reversal flags, and their captured base angles are
    stored for the template's stance convention (same sign as the generating walk's), so the controller's
    reversal and the unreversed feedback stay negative feedback. (The generating walk's own left/right
    symmetry is tests/test_walk.py::test_mirror_symmetry; the converted walk still drifts in heading, see the
    issue note.)"""
    template = {t.joint: t for t in canonical_walk().states[0].trajectories}
    for t in conv["controller"].states[0].trajectories:
        ref = template[t.joint]
        for comp, rcomp in zip(t.components, ref.components):
            assert comp.reverse_on == rcomp.reverse_on and comp.axis == rcomp.axis
            if comp.feedback:  # the calibration scales the template's gains by factors ≥ 0: signs kept
                for g, g0 in ((comp.feedback.cd, rcomp.feedback.cd), (comp.feedback.cv, rcomp.feedback.cv)):
                    assert g * g0 >= 0.0 and (g0 != 0.0 or g == 0.0)
    hip = {t.joint: t for t in conv["controller"].states[0].trajectories}["SWING_hip"]
    walk_hip = template["SWING_hip"]
    for k in (0, 2):  # twist and coronal: one sign over the step, the generating walk's
        captured = np.mean([v for _, v in hip.components[k].knots])
        generating = walk_hip.components[k].offset + np.mean([v for _, v in walk_hip.components[k].knots])
        assert np.sign(captured) == np.sign(generating) and abs(captured - generating) < 0.1


def test_06_kinect_mapping_is_a_rotation(conv):
    R = np.asarray(conv["cal"].rotation)
    assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    # 180° about Y (within the few degrees the walk turns), never a reflection
    assert np.allclose(R, np.diag([-1.0, 1.0, -1.0]), atol=0.07)
    hips = conv["calibrated"].joint("HipLeft")[:, 0] - conv["calibrated"].joint("HipRight")[:, 0]
    assert np.median(hips) > 0  # Kinect joint 12 (HipLeft) maps to +X


def test_07_sagittal_feedback_places_the_foot_forward_when_pushed(conv):
    calm = steps(_walk(conv, 6.0))
    pushed = steps(_walk(conv, 6.0, pushes=[Push(3.0, "trunk", (0.0, 0.0, 250.0), 0.2)]))
    nxt = lambda st: next(s for s in st if s["start"] > 3.1)  # noqa: E731
    assert nxt(pushed)["length"] > nxt(calm)["length"] + 0.02
    cd = conv["controller"].states[0].trajectories[0].components[1].feedback
    assert cd.cd <= 0 and cd.cv < 0  # Cartwheel's sign: hip flexion is negative about +X


def test_08_balance_feedback_is_on(conv):
    fb = [comp.feedback for t in conv["controller"].states[0].trajectories for comp in t.components if comp.feedback]
    assert len(fb) >= 3 and all(abs(f.cd) + abs(f.cv) > 0 for f in fb)


def test_09_swing_hip_and_root_frames(conv):
    traj = {t.joint: t for t in conv["controller"].states[0].trajectories}
    assert traj["SWING_hip"].frame == "character"
    # the root target is the pelvis relative to its heading: no yaw component, and the desired heading is the
    # walking direction of the calibrated capture (+Z)
    assert all(abs(comp.axis[1]) < 1e-12 for comp in traj["root"].components)
    assert conv["controller"].desired_heading == 0.0


def test_10_ankles_are_heading_relative(conv):
    traj = {t.joint: t for t in conv["controller"].states[0].trajectories}
    assert traj["SWING_ankle"].frame == "character" and traj["STANCE_ankle"].frame == "character"
    # mid-stance: the stance foot is nearly flat relative to the heading frame
    mid = catmull_rom(traj["STANCE_ankle"].components[0].knots, 0.5)
    assert abs(mid) < 0.6


def test_11_initial_state_on_the_ground_with_velocities(conv):
    q0, v0, model = conv["q0"], conv["v0"], conv["personal"]
    pos, rot = forward_kinematics(model, q0)
    low = min(pos[i][1] + (rot[i] @ p)[1] for i, b in enumerate(model.bodies) for p in b.contact_points)
    assert abs(low) < 1e-9
    assert 0.8 < v0[2] < 1.6  # forward root velocity from finite differences
    assert conv["report"]["start_stance"] in ("left", "right")


def test_12_few_smooth_knots(conv):
    """Few knots, no spikes. The bound on the second difference (1.5 rad between knots 0.2 apart) leaves room for
    the swing ankle's real flip at toe-off (phase 0 of its step) that the blend toward the captured curves keeps,
    and refuses noise-fitted zig-zags (± several rad)."""
    for t in conv["controller"].states[0].trajectories:
        for comp in t.components:
            v = np.array([k[1] for k in comp.knots])
            assert len(v) <= 8
            assert np.abs(np.diff(v, 2)).max(initial=0) < 1.5, t.joint


def test_13_time_step_gains_and_inertias(conv):
    """The converted walk is stable at the engine's default dt and at the identification's 1/1200 s, and falls at a
    planted coarse 1/120 s; it survives segment masses ×U[0.8, 1.2] with its gains unchanged; its model's inertias
    are physical and its gains have damping, and a planted violation of either is rejected."""
    from warpgait.model import Model, ModelError, mass_varied_population

    model, controller = conv["personal"], conv["controller"]

    def walked(models, dt, seconds=4.0):
        eng = Engine(models, SimOptions(dt=dt), controller=controller)
        eng.reset(conv["q0"], conv["v0"])
        eng.set_controller_state(stance=conv["report"]["start_stance"], phase=0.0)
        rec = eng.simulate(seconds, record_dt=1 / 24)
        return [not walk_summary(rec, world=w)["terminated"] for w in range(rec.num_worlds)]

    assert SimOptions().dt <= 0.0005
    assert walked(model, SimOptions().dt) == [True] and walked(model, 1 / 1200) == [True]
    assert walked(model, 1 / 120) == [False]  # the defect the check guards against does make it fall
    assert all(walked(mass_varied_population(model, 4, 0.2, seed=3), SimOptions().dt))
    # the conversion's model: physical inertias (triangle inequality), and the check catches a violation
    for b in model.bodies:
        I = b.inertia
        assert all(I[k] <= I[(k + 1) % 3] + I[(k + 2) % 3] for k in range(3)), b.name
    bad = model.to_dict()
    k = model.index("shank_r")
    bad["bodies"][k]["inertia"] = [1.0, 0.1, 0.1]
    with pytest.raises(ModelError, match=r"shank_r.*triangle inequality"):
        Model.from_dict(bad)
    Model.from_dict(model.to_dict())  # the clean model passes
    # every converted joint gain has damping (with kp alone Cartwheel invents kd), and a negative kd is rejected
    assert all(g.kp > 0 and g.kd > 0 for name, g in controller.gains.items() if name != "root")
    d = controller.to_dict()
    d["gains"]["knee"]["kd"] = -1.0
    with pytest.raises(ControllerError, match=r"gains\.knee\.kd"):
        Controller.from_dict(d)
    Controller.from_dict(controller.to_dict())


def test_14_targets_within_joint_limits(conv):
    model = conv["personal"]
    lims = {"knee": model.body("shank_l").joint, "ankle": model.body("foot_l").joint}
    for t in conv["controller"].states[0].trajectories:
        base = t.joint.split("_", 1)[-1]
        if base in lims and t.frame == "parent":
            j = lims[base]
            for k in t.components[0].knots:
                assert j.lower[0] - 0.05 <= k[1] <= j.upper[0] + 0.05, (t.joint, k)


def test_15_fall_criterion_is_early_enough(conv):
    """A 1000 N, 0.3 s forward push topples the converted walk. The termination fires while the COM is still at
    0.7 × its initial height, before the body lies down (without termination the COM passes 0.5 × later: 0.86 s
    later with the uncalibrated conversion, ≥ 0.05 s with the calibrated one, whose stiffer legs fold later and
    faster: 0.08 s measured at 838aa9c); the report's 0.1 × would fire only once the COM is below 0.5 ×; an unpushed
    walk is not terminated. (600 N, the push until 838aa9c, now leaves the calibrated walk crouched at 0.68 × of its
    COM height without falling; 800 N topples it too, 0.06 s apart.)"""
    import copy

    push = [Push(1.0, "trunk", (0.0, 0.0, 1000.0), 0.3)]

    def run(termination=None, pushes=push):
        c = dict(conv)
        if termination is not None:
            c["controller"] = copy.deepcopy(conv["controller"])
            for k, v in termination.items():
                setattr(c["controller"].termination, k, v)
        rec = _walk(c, 4.0, pushes=pushes, record_dt=1 / 120)
        return rec, walk_summary(rec)

    term = conv["controller"].termination
    assert 0.5 <= term.fall_com_fraction <= 0.85 and term.body_contact
    assert not run(pushes=())[1]["terminated"]
    rec, s = run()
    assert s["terminated"] and s["termination_reason"] in ("fall", "body_contact")
    y = rec.com_pos[0, :, 1]
    end = int(np.argmax(rec.terminated[0] > 0))
    free, _ = run({"fall_com_fraction": 0.0, "body_contact": False})
    yf = free.com_pos[0, :, 1]
    down = free.time[0, int(np.argmax(yf < 0.5 * y[0]))]
    print(f"terminated ({s['termination_reason']}) at {s['termination_time_s']:.3f} s with the COM at "
          f"{y[end] / y[0]:.3f} × its initial height; without termination below 0.5 × at {down:.3f} s, lowest "
          f"{yf.min() / y[0]:.3f} ×")
    assert yf.min() < 0.5 * y[0]  # the push really topples it
    assert y[end] >= 0.6 * y[0] and s["termination_time_s"] < down - 0.05
    _, s01 = run({"fall_com_fraction": 0.1, "body_contact": False})
    assert s01["terminated"] and s01["termination_time_s"] >= down
