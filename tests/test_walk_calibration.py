"""The converter's walk calibration (warpgait/walk_calibration.py): settings, their application to a controller, the
tracking measure, and the rescue of captures from which the template falls (issue 14)."""

import copy
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warpgait import Engine, SimOptions, standard_human
from warpgait.capture.calibrate import calibrate
from warpgait.capture.clean import clean
from warpgait.capture.personal import personal_model
from warpgait.capture.stance import detect_stance
from warpgait.capture.synthetic import synthetic_kinect
from warpgait.controller import Component, Trajectory
from warpgait.convert import _set_knots, _template_values, convert
from warpgait.kinematics import _axis_angle
from warpgait.model import matrix_to_quat
from warpgait.walk_calibration import (SETTINGS, apply_settings, joint_tracking_rms, median_step_time,
                                       settings_from_unit, step_aligned_tracking, steps_ended_by_contact,
                                       unit_from_settings)
from warpgait.walks import canonical_walk, fwalk, walk_initial_state


def test_settings_round_trip_and_template_point():
    s = {n: lo + 0.3 * (hi - lo) for n, (lo, hi, _) in SETTINGS.items()}
    assert settings_from_unit(unit_from_settings(s)) == pytest.approx(s)
    neutral = settings_from_unit(unit_from_settings({}))
    assert neutral == pytest.approx({n: v0 for n, (_, _, v0) in SETTINGS.items()})
    assert settings_from_unit(np.full(len(SETTINGS), 7.0)) == pytest.approx({n: hi for n, (_, hi, _) in SETTINGS.items()})


def test_apply_settings_blends_scales_and_offsets():
    tmpl = canonical_walk()
    grid = np.linspace(0.0, 1.0, 6)
    tv = _template_values(tmpl, grid)
    cap = {ti: v + 0.2 for ti, v in tv.items()}
    s = settings_from_unit(unit_from_settings({}))
    same = apply_settings(tmpl, s, grid, tv, cap, 0.6)
    assert same.states[0].duration == pytest.approx(0.6)
    for ti, t in enumerate(same.states[0].trajectories):
        for k, comp in enumerate(t.components):
            assert [v for _, v in comp.knots] == pytest.approx(tv[ti][:, k])
    s.update(blend_legs=1.0, blend_arms=0.5, duration=1.2, sagittal_feedback=2.0, coronal_feedback=0.0,
             stance_ankle_feedback=3.0, swing_knee_offset=0.3, pelvis_pitch=-0.1)
    c = apply_settings(tmpl, s, grid, tv, cap, 0.5)
    by = {t.joint: (ti, t) for ti, t in enumerate(c.states[0].trajectories)}
    t0 = {t.joint: t for t in tmpl.states[0].trajectories}
    assert c.states[0].duration == pytest.approx(0.6)
    ti, knee = by["SWING_knee"]
    assert [v for _, v in knee.components[0].knots] == pytest.approx(cap[ti][:, 0])  # legs: all the way
    assert knee.components[0].offset == pytest.approx(0.3)
    ti, shoulder = by["STANCE_shoulder"]
    assert [v for _, v in shoulder.components[1].knots] == pytest.approx(tv[ti][:, 1] + 0.1)  # arms: half way
    assert by["root"][1].components[0].offset == pytest.approx(-0.1)
    hip, hip0 = by["SWING_hip"][1].components, t0["SWING_hip"].components
    assert hip[1].feedback.cd == pytest.approx(2.0 * hip0[1].feedback.cd)  # sagittal (projection on Z)
    assert hip[2].feedback.cv == 0.0  # coronal × 0
    ank, ank0 = by["STANCE_ankle"][1].components[0], t0["STANCE_ankle"].components[0]
    assert ank.feedback.cd == pytest.approx(6.0 * ank0.feedback.cd)  # sagittal × stance-ankle factor
    c.validate()


def test_joint_tracking_rms_hand_values(walk):
    model = walk[0]
    F = 50
    time = np.arange(F) / 24.0
    cap = np.repeat(model.zero_qpos()[None], F, 0)
    sim = cap.copy()
    qs = model.q_starts()
    knee, hip = model.joint_index("knee_l"), model.joint_index("hip_r")
    sim[:, qs[knee]] += 0.1
    sim[:, qs[hip]:qs[hip] + 4] = matrix_to_quat(_axis_angle([1.0, 0.0, 0.0], 0.2))
    start = 10
    rec = SimpleNamespace(time=(time[start:] - time[start])[None], qpos=sim[None, start:],
                          terminated=np.zeros((1, F - start), bool))
    out = joint_tracking_rms(model, cap, time, start, rec)
    assert out["knee_l"] == pytest.approx(0.1)
    assert out["hip_r"] == pytest.approx(0.2)
    assert out["ankle_l"] == pytest.approx(0.0, abs=1e-12)
    # a walk that terminated is compared only up to its end: the later frames' error does not count
    sim2 = cap.copy()
    sim2[start + 20:, qs[knee]] += 1.0
    term = np.zeros((1, F - start), bool)
    term[0, 20:] = True
    rec2 = SimpleNamespace(time=rec.time, qpos=sim2[None, start:], terminated=term)
    assert joint_tracking_rms(model, cap, time, start, rec2)["knee_l"] == pytest.approx(1.0 / np.sqrt(21))


def test_step_aligned_tracking_removes_the_cadence(walk):
    """A simulated walk with the captured knee curve but steps 0.6 × as long: the time-aligned RMS holds the phase
    drift, the step-aligned one compares each step at the same fraction of it (0 here, up to the nearest-frame
    rounding) and gives the step time ratio; a constant offset stays in both; steps after a termination are not
    compared."""
    model = walk[0]
    qs = model.q_starts()
    knee = qs[model.joint_index("knee_l")]
    cap_t = np.arange(0, 4.0, 1 / 24)
    step = 15 / 24  # captured steps: 0.625 s (15 frames); simulated: 0.375 s
    cap = np.repeat(model.zero_qpos()[None], len(cap_t), 0)
    cap[:, knee] = 0.5 * (1 - np.cos(2 * np.pi * (cap_t % step) / step))
    onsets = np.arange(0, len(cap_t), int(round(step * 24)))
    steps = [("left" if k % 2 == 0 else "right", a, b) for k, (a, b) in enumerate(zip(onsets[:-1], onsets[1:]))]
    sim_t = np.arange(0, 3.0, 1 / 960)
    sim_step = 0.6 * step
    sim = np.repeat(model.zero_qpos()[None], len(sim_t), 0)
    sim[:, knee] = 0.5 * (1 - np.cos(2 * np.pi * (sim_t % sim_step) / sim_step)) + 0.05
    stance = (np.floor(sim_t / sim_step + 1e-9) % 2).astype(int)
    rec = SimpleNamespace(time=sim_t[None], qpos=sim[None], stance=stance[None],
                          terminated=np.zeros((1, len(sim_t)), bool))
    out = step_aligned_tracking(model, cap, cap_t, steps, 0, rec)
    assert out["step_time_ratio"] == pytest.approx(0.6, rel=0.01)
    assert out["steps"] == min(len(steps), int(3.0 / sim_step))
    assert out["rms_rad"]["knee_l"] == pytest.approx(0.05, abs=0.01)
    assert out["rms_rad"]["ankle_l"] == pytest.approx(0.0, abs=1e-12)
    assert joint_tracking_rms(model, cap, cap_t, 0, rec)["knee_l"] > 0.2
    # from a later start frame the pairs begin at the first captured step from it
    assert step_aligned_tracking(model, cap, cap_t, steps, int(onsets[2]), rec)["steps"] == len(steps) - 2
    rec.terminated[0, int(1.0 * 960):] = True  # fell at 1.0 s: the two steps that ended before it
    assert step_aligned_tracking(model, cap, cap_t, steps, 0, rec)["steps"] == int(1.0 / sim_step)


def test_median_step_time_hand_values():
    """Steps are stance changes to stance changes, the first two skipped, none after a termination."""
    time = np.arange(100) / 100.0
    stance = np.zeros(100, int)
    for a, b in ((10, 30), (50, 80)):  # changes at 0.10, 0.30, 0.50, 0.80 s: steps 0.2, 0.2, 0.3 s
        stance[a:b] = 1
    rec = SimpleNamespace(time=time[None], stance=stance[None], terminated=np.zeros((1, 100), bool))
    assert median_step_time(rec, skip=0) == pytest.approx(0.2)
    assert median_step_time(rec, skip=1) == pytest.approx(0.25)
    assert median_step_time(rec, skip=2) == pytest.approx(0.3)
    assert median_step_time(rec, skip=3) is None
    rec.terminated[0, 60:] = True  # the change at 0.80 s comes after the fall
    assert median_step_time(rec, skip=0) == pytest.approx(0.2)


@pytest.mark.parametrize("record_dt", [1 / 120, 1 / 240])
def test_steps_ended_by_contact_tells_the_clock_from_the_foot(record_dt):
    """The canonical walk's steps end at the swing foot's contact: all of them count. The same walk with its state
    ended by time, 10 % before its step time, walks on with every step ended by the clock: none count — though
    the new stance foot carries load within 3 frames of each change (the load alone counted all of them)."""
    model = standard_human(1.75, 70.0)
    q0, v0 = walk_initial_state(model, canonical_walk())
    fractions = []
    for transition, scale in (("foot_contact", 1.0), ("time", 0.9)):
        c = canonical_walk()
        c.states[0].transition, c.states[0].duration = transition, c.states[0].duration * scale
        eng = Engine(model, SimOptions(), controller=c)
        eng.reset(q0, v0)
        rec = eng.simulate(6.0, record_dt=record_dt)
        assert not rec.terminated[0].any() and len(np.nonzero(np.diff(rec.stance[0]))[0]) > 10
        fractions.append(steps_ended_by_contact(model, rec, 0))
        feet = np.array([model.joint_index("ankle_l"), model.joint_index("ankle_r")])
        change = np.nonzero(np.diff(rec.stance[0]) != 0)[0][2:] + 1
        on = rec.contact_body == feet[rec.stance[0][change]][:, None]
        assert all(rec.contact_force[0, i:i + 3, on[n], 1].sum(-1).max() > 20.0 for n, i in enumerate(change))
    assert fractions == [1.0, 0.0]


def _pipeline(model, rec, seed=3):
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=0.015, seed=seed)
    calibrated, _ = calibrate(clean(cap), 1.75)
    personal, _ = personal_model(calibrated, 1.75, 70.0)
    return calibrated, personal, detect_stance(calibrated)


def _walks(personal, controller, q0, v0, report, seconds):
    eng = Engine(personal, SimOptions(), controller=controller)
    eng.reset(q0, v0)
    eng.set_controller_state(stance=report["start_stance"], phase=0.0)
    return not eng.simulate(seconds, record_dt=1 / 24).terminated[0].any()


def test_rescue_when_the_template_falls_from_every_onset(simulated):
    """fwalk (Cartwheel's numbers) falls on the standard model within a second: from a capture of the canonical
    walk, the calibration must still find a controller that walks, and say it rescued the conversion."""
    model, rec = simulated
    calibrated, personal, stance = _pipeline(model, rec)
    with pytest.raises(Exception, match="falls from every step onset"):
        convert(calibrated, personal, stance, template=fwalk(), iterations=0, calibration_generations=0)
    controller, q0, v0, report = convert(calibrated, personal, stance, template=fwalk(), iterations=0,
                                         calibration_generations=12)
    assert report["rescued"] and report["calibration"]["evaluations"] > 0
    assert _walks(personal, controller, q0, v0, report, float(calibrated.time[-1]) + 4.0)
    assert all(np.isfinite(v) and v < 1.0 for v in report["tracking_rms_rad"].values())


def test_a_rescue_that_walks_only_through_the_capture_is_kept_and_said(simulated, monkeypatch):
    """When the rescue calibration finds nothing that walks the capture + VERIFY_EXTRA_S, its best candidate is kept
    if it walks through the capture's end from its step onset (+ CAPTURE_ONLY_MARGIN_S): the report says
    ``walks_capture_only``, and a tracking candidate must walk through the capture's end, and as long as the
    capture lasts where the kept one did, to be taken; it is refused, naming both durations, when it falls inside
    the capture. The rescue's search simulates at least the capture's duration.
    The calibration is stubbed — it returns the template (fwalk, which falls within a second) reported as walking a
    chosen time — so both sides of the line are exercised, and no tracking candidate can be taken."""
    import warpgait.convert as conv_mod
    from warpgait.walk_calibration import Calibration

    model, rec = simulated
    calibrated, personal, stance = _pipeline(model, rec)
    walked = {}

    def stub(model_, template, grid, values, target, step_time, start, qpos_seg, time, start_frame, **kw):
        remaining = float(time[-1] - time[start_frame])
        walked["calls"].append((remaining, kw["sim_seconds"]))
        return Calibration(copy.deepcopy(template), settings_from_unit(unit_from_settings({})), 10.5, False, {}, 1,
                           12, [], remaining + walked["extra"])

    monkeypatch.setattr(conv_mod, "calibrate_walk", stub)
    margin = conv_mod.CAPTURE_ONLY_MARGIN_S
    longer = float(calibrated.time[-1]) + 1.5  # sim_seconds: longer than any onset's remaining capture + 1 s
    walked.update(extra=-0.5, calls=[])  # falls inside the capture: refused, after every onset it survived
    with pytest.raises(Exception, match="no controller found that walks through the capture's end"):
        convert(calibrated, personal, stance, template=fwalk(), iterations=0, calibration_generations=12,
                sim_seconds=longer)
    assert 1 <= len(walked["calls"]) <= conv_mod.RESCUE_STARTS
    assert len({r for r, _ in walked["calls"]}) == len(walked["calls"])  # one try per onset
    assert all(searched == longer for _, searched in walked["calls"])
    # a search shorter than the capture + the margin simulates that instead
    # (a template with no joint stiffness, which collapses at once from every onset, so that it is still a rescue)
    short = min(r for r, _ in walked["calls"]) + 0.5 * margin
    limp = fwalk()
    for g in limp.gains.values():
        g.kp, g.kd = 0.0, 1.0
    walked["calls"] = []
    with pytest.raises(Exception, match="no controller found that walks through the capture's end"):
        convert(calibrated, personal, stance, template=limp, iterations=0, calibration_generations=12,
                sim_seconds=short)
    duration = float(calibrated.time[-1] - calibrated.time[0])
    assert walked["calls"] and all(searched == pytest.approx(max(short, duration + margin))
                                   for _, searched in walked["calls"])
    assert any(searched > short for _, searched in walked["calls"])
    walked.update(extra=1.0, calls=[])  # through the capture's end, short of the capture + VERIFY_EXTRA_S: kept, said
    _, _, _, report = convert(calibrated, personal, stance, template=fwalk(), iterations=2,
                              calibration_generations=12, sim_seconds=longer)
    assert report["rescued"] and report["walks_capture_only"]
    assert report["calibrated_start_time_s"] is None  # fwalk falls from every earlier onset: the walk stays where it was
    # the longest walk is kept (the earliest onset: each try walked its remaining capture + 1 s), and the tracking
    # candidates must walk through the capture's end and as long as the capture lasts where it did
    first = max(r for r, _ in walked["calls"])
    assert report["must_walk_s"] == pytest.approx(max(first + margin, min(first + 1.0, duration)))
    assert report["start_time_s"] == pytest.approx(float(calibrated.time[-1]) - first)
    # fwalk falls long before must_walk_s: the tracking iterations take no candidate
    assert report["tracking"][-1].get("note") in ("no candidate walked closer; stopped",
                                                  "fewer than two simulated steps; no tracking iterations")
    assert len(report["tracking"]) <= 2


def test_a_walk_calibrated_from_a_late_onset_starts_from_the_earliest_it_walks_from(simulated, monkeypatch):
    """A controller the calibration found from a late step onset (the rescues of long fused captures) covers little
    of the capture: the converter simulates it from every earlier onset in one batch and starts the walk from the
    earliest one it walks from as the kept walk did (here the capture + VERIFY_EXTRA_S); the report keeps the onset
    it was calibrated from. The calibration is stubbed: from the template (fwalk, which falls from every onset) the
    rescue calibrates; the stub's result from the capture's earliest onset falls at once, from any other it is the
    canonical walk, reported as walking the verification."""
    import warpgait.convert as conv_mod
    from warpgait.convert import steps_from_stance
    from warpgait.walk_calibration import Calibration

    model, rec = simulated
    calibrated, personal, stance = _pipeline(model, rec)
    earliest = min(a for _, a, _ in steps_from_stance(calibrated.time, stance))
    calls = []

    def stub(model_, template, grid, values, target, step_time, start, qpos_seg, time, start_frame, **kw):
        calls.append(start_frame)
        neutral = settings_from_unit(unit_from_settings({}))
        if start_frame == earliest:
            return Calibration(copy.deepcopy(template), neutral, 19.0, False, {}, 1, 12, [], 0.1)
        walker = canonical_walk()
        _set_knots(walker, grid, _template_values(walker, grid))  # on the converter's knots, as the calibration's
        return Calibration(walker, neutral, 0.4, True, {}, 1, 12, [], kw["verify_seconds"])

    monkeypatch.setattr(conv_mod, "calibrate_walk", stub)
    # the first walk found is kept (the rescue does not go on for coverage: the next test), so that the relocation
    # to an earlier onset is what this one sees
    monkeypatch.setattr(conv_mod, "RESCUE_MIN_COVERAGE", 0.0)
    controller, q0, v0, report = convert(calibrated, personal, stance, template=fwalk(), iterations=0,
                                         calibration_generations=12)
    kept = calls[-1]
    assert report["rescued"] and kept != earliest
    assert report["calibrated_start_time_s"] == pytest.approx(float(calibrated.time[kept]))
    assert report["start_time_s"] < report["calibrated_start_time_s"]
    assert not report["walks_capture_only"]
    verify = max(6.0, float(calibrated.time[-1]) + conv_mod.VERIFY_EXTRA_S)
    assert _walks(personal, controller, q0, v0, report, verify)


def test_a_rescue_goes_on_while_its_walks_cover_little_of_the_capture(simulated, monkeypatch):
    """A rescue tries the step onsets in the order the template survived them; past the first one that walks it goes
    on while the walks found start so late that they cover less than RESCUE_MIN_COVERAGE of the capture, and keeps
    one that covers that much (measured on Kinect rescues whose first walk started at 4.1 s of an 8 s capture). With
    RESCUE_MIN_COVERAGE 0 the first walk is kept. The calibration is stubbed: the canonical walk, reported as walking
    the verification, from every onset."""
    import warpgait.convert as conv_mod
    from warpgait.walk_calibration import Calibration

    model, rec = simulated
    calibrated, personal, stance = _pipeline(model, rec)
    t = calibrated.time
    calls = []

    def stub(model_, template, grid, values, target, step_time, start, qpos_seg, time, start_frame, **kw):
        calls.append(start_frame)
        walker = canonical_walk()
        _set_knots(walker, grid, _template_values(walker, grid))
        # the later the onset, the better its objective: coverage, not the objective, must decide
        return Calibration(walker, settings_from_unit(unit_from_settings({})), 1.0 / (1.0 + start_frame), True, {},
                           1, 12, [], kw["verify_seconds"])

    monkeypatch.setattr(conv_mod, "calibrate_walk", stub)

    def coverage(frame):
        return (t[-1] - t[frame]) / (t[-1] - t[0])

    for goal in (0.0, 0.98):
        monkeypatch.setattr(conv_mod, "RESCUE_MIN_COVERAGE", goal)
        calls.clear()
        _, _, _, report = convert(calibrated, personal, stance, template=fwalk(), iterations=0,
                                  calibration_generations=12)
        assert report["rescued"]
        if goal == 0.0:
            assert len(calls) == 1
        else:
            assert all(coverage(f) < goal for f in calls[:-1])
            assert coverage(calls[-1]) >= goal or len(calls) == conv_mod.RESCUE_STARTS
            assert len(calls) > 1  # the synthetic capture's onsets: the template's best is not its first 2 %
            kept = report["calibrated_start_time_s"] or report["start_time_s"]
            assert coverage(int(np.argmin(np.abs(t - kept)))) >= goal or len(calls) == conv_mod.RESCUE_STARTS


def test_a_trendelenburg_like_walk_converts_walks_and_learns_by_its_rule(walk):
    """A walk with a pelvis drop and a trunk lean toward the stance side, made by the controller itself (a root roll
    and a spine lean trajectory), through synthetic Kinect (1.5 cm) and the pipeline: it converts and walks the
    capture's duration + 4 s; the learning iterations after the calibration never score worse by their rule
    (time-aligned tracking against the report's reference + the clock penalty), and what they measure is the
    report's tracking_rms_rad. Measured (2026-12-24, mean of hips, knees, ankles against the reference): the template
    with the capture's step time alone 0.202 rad (score 0.286), the calibration's hand-over 0.216 (0.314), after
    the learning 0.260 (0.288: fewer steps ended by the clock) — the calibration does not beat the plain template
    on this capture, so the test bounds the result instead of ranking them."""
    model = walk[0]
    c = copy.deepcopy(canonical_walk())
    st = c.states[0]
    root = next(t for t in st.trajectories if t.joint == "root")
    root.components.append(Component([0.0, 0.0, 1.0], [[0.0, 0.0], [0.3, 0.06], [0.7, 0.06], [1.0, 0.0]],
                                      reverse_on="right"))
    spine = next(t for t in st.trajectories if t.joint == "spine")
    spine.components[2].knots = [[0.0, 0.0], [0.4, -0.08], [1.0, 0.0]]
    assert isinstance(spine, Trajectory)
    c.validate()
    eng = Engine(model, SimOptions(), controller=c)
    eng.reset(*walk_initial_state(model, c))
    rec = eng.simulate(6.0, record_dt=1 / 120)
    assert not rec.terminated[0].any()
    roll = Rotation.from_quat(rec.body_quat[0][:, 0][:, [1, 2, 3, 0]]).as_euler("YXZ")[:, 2]
    assert np.ptp(roll) > 0.12  # the pelvis drops and rises ≥ 7° per step (the canonical walk: a few degrees)
    calibrated, personal, stance = _pipeline(model, rec, seed=5)
    _, _, _, plain = convert(calibrated, personal, stance, iterations=0, calibration_generations=0)
    controller, q0, v0, report = convert(calibrated, personal, stance, iterations=3, calibration_generations=10)
    assert _walks(personal, controller, q0, v0, report, float(calibrated.time[-1]) + 4.0)
    # the learning iterations keep a candidate only where it scores better by the calibration's rule (tracking in
    # time + the clock penalty), not merely closer step-averaged: it never gets worse than what the calibration
    # handed over
    score = [h["selection_score"] for h in report["tracking"]]
    assert all(b <= a for a, b in zip(score, score[1:])), report["tracking"]
    ta = [h["time_aligned_rms_rad"] for h in report["tracking"]]
    assert all(s >= t for s, t in zip(score, ta))
    # the learning iterations measure against the report's reference (convert.TRACKING_REFERENCE): the same number
    # as the report's tracking_rms_rad (the final walk, simulated again)
    final = float(np.mean(list(report["tracking_rms_rad"].values())))
    assert final == pytest.approx(ta[-1], abs=0.02), (final, report["tracking"])
    before = float(np.mean(list(plain["tracking_rms_rad"].values())))
    assert final < 0.3 and final < before + 0.1, (before, final)
    assert set(report["tracking_rms_rad"]) == set(report["tracking_rms_rad_segments_lowpass"])
    assert report["tracking_reference"]


def test_calibration_goes_on_only_while_nothing_walks():
    """The search runs its generations and stops there once a candidate walks (the canonical walk's own settings
    walk: 1 generation); when none walks (a template with no joint stiffness collapses) it goes on up to
    max_generations, after three times its generations only while it still improves."""
    from warpgait.standard import standard_human
    from warpgait.walk_calibration import calibrate_walk

    model = standard_human()
    grid = np.linspace(0.0, 1.0, 6)
    opts = SimOptions(dt=1 / 1200)
    for template, expect in ((canonical_walk(), 1), (fwalk(), 3)):
        if expect == 3:
            for g in template.gains.values():
                g.kp, g.kd = 0.0, 1.0
        q0, v0 = walk_initial_state(model, canonical_walk(), options=opts)
        values = _template_values(template, grid)
        t = np.arange(24) / 24
        cal = calibrate_walk(model, template, grid, values, values, template.states[0].duration, (q0, v0, "left"),
                             np.repeat(q0[None], len(t), 0), t, 0, options=opts, generations=1, popsize=4,
                             sim_seconds=1.0, max_generations=3)
        assert cal.generations == expect and cal.walks == (expect == 1)
    # past three budgets the search goes on only while its best candidate walks longer: it stopped before its cap
    # exactly when the last generation brought nothing (the history is the best objective so far)
    cal = calibrate_walk(model, template, grid, values, values, template.states[0].duration, (q0, v0, "left"),
                         np.repeat(q0[None], len(t), 0), t, 0, options=opts, generations=1, popsize=4,
                         sim_seconds=1.0, max_generations=12)
    h = cal.history
    assert not cal.walks and 3 <= cal.generations <= 12 and len(h) == cal.generations
    assert all(b <= a for a, b in zip(h, h[1:]))
    assert (cal.generations < 12) == (h[-1] >= h[-2])
    assert all(b < a for a, b in zip(h[1:-1], h[2:-1]))  # it improved in every generation it went on after
