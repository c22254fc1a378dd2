"""Capture → SIMBICON controller: one FSM state per step, phase-parameterized trajectories fitted to the capture.

The structure comes from a template controller (default the canonical walk): its states' stance rule and
transition, its trajectories (joints by role, frames, component axes and order, reverse flags), its balance
feedback and its PD gains. Every component's base trajectory is replaced by the captured joint angle:

1. the capture's joint rotations (:func:`warpgait.capture.motion.segment_rotations`) give, per frame, each
   trajectory's rotation in the trajectory's frame — relative to the parent body, or to the heading frame
   (``character``; the swing hip always), or the pelvis in the world relative to its heading (``root``);
2. that rotation is decomposed in exactly the controller's component order (q = q_n ⋯ q_1, extrinsic about the
   frame's axes) into one angle per component;
3. the capture is cut into steps at the detected foot contacts (:mod:`warpgait.capture.stance`); a step of the
   stance side that the component reverses on is negated (the controller negates it back), so left and right
   steps average into one curve over the phase;
4. the state's duration is the measured step time × a margin (chosen in :func:`convert` so that contact, not the
   clock, ends the steps); ``knots`` knots at equally spaced phases carry each component's
   target curve. The targets start at the template's and are moved toward the captured curves by iterative
   learning control on the personal model (see :func:`convert`): a PD controller with zero desired velocity lags
   its targets, so targets equal to the captured angles would not reproduce them.

Feedback stays on with the template's gains; the initial state is the capture's pose at the start of a left
stance with finite-difference velocities, lowered onto the ground.
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.spatial.transform import Rotation

from .capture.agreement import still_pose_baseline
from .capture.ik import fit_frames
from .capture.motion import capture_qpos, segment_rotations
from .capture.recording import Capture, CaptureError
from .controller import Controller, SpeedControl, resolve_joint
from .kinematics import forward_kinematics, forward_kinematics_batch
from .model import Model, quat_to_matrix
from .walk_calibration import (calibrate_walk, clock_penalized, joint_tracking_axis_stats, joint_tracking_rms,
                               stance_changes, step_aligned_tracking, steps_ended_by_contact)
from .walks import canonical_walk

#: steps a capture needs: one step (two contacts, one of each foot) gives every trajectory's curve over a step and
#: the step time; the reverse-stance state mirrors it for the other side. More steps average out noise and the
#: difference between the sides (an asymmetric gait's steps average into one curve).
MIN_STEPS = 1
#: step onsets a rescue calibration tries (those the template survived longest, in turn) before the conversion gives
#: up
RESCUE_STARTS = 8
#: a rescue goes on to the next onset while the walks found cover less of the capture than this share from their
#: onset, and keeps a walk that covers at least this much if one does (0: the first walk found is kept). Measured
#: with 0.75 on the three rescued Kinect units whose walk covered least (the fused human1_trendelenburg1,
#: trendelenburg1 #4, lurch2 #4): coverage 0.48 / 0.28 / 0.51 → 0.95 / 0.99 / 0.95 and tracking 0.63 / 0.61 / 0.69
#: → 0.58 / 0.49 / 0.38 rad; lurch1 #2 found no walk from another onset (0.46 as before, 104 s instead of 25 s)
RESCUE_MIN_COVERAGE = 0.75
#: a calibration that has found no walking candidate after its generations goes on up to this many times as many
#: (past three times as many only while its best candidate still walks longer)
CALIBRATION_EXTENSION = 10
#: the calibrated walk must go on this long past the capture's end [s] (checked in one batch of its best candidates)
VERIFY_EXTRA_S = 10.0
#: a rescued capture from which no controller walks the capture + VERIFY_EXTRA_S keeps the best one that walks this
#: long past the capture's end [s] (its report's ``walks_capture_only``): a short pathological capture is converted for
#: what it shows
CAPTURE_ONLY_MARGIN_S = 0.25
#: what a conversion's ``tracking_rms_rad`` compares the simulated joint angles with: the capture's joint angles by
#: whole-skeleton IK and the noise-adaptive filter, without the fixed 2 Hz low-pass. On the synthetic round trip
#: (tests/test_capture_roundtrip.py) that is the estimate closest to the true angles, noise-free and at 1.5 cm; the
#: segment-wise 2 Hz angles the walk calibration aims at (``tracking_rms_rad_segments_lowpass``) are ~0.1 rad off
#: the truth even noise-free, the 2 Hz filter taking out real knee and hip motion. The learning iterations aim at
#: this reference (its step-averaged curves) and choose by the time-aligned tracking against it (since 2026-12-24;
#: before, both against the segment-wise angles: measured on the Kinect bench's 12 normal and 12 Trendelenburg files,
#: mean tracking 0.462 → 0.416 and 0.589 → 0.568 rad, 19 of 24 closer; against the true angles of the synthetic
#: captures mixed: docs/capture.md).
TRACKING_REFERENCE = "capture joint angles by IK and the noise-adaptive filter, no fixed low-pass"
#: the learning iterations' step sizes along the remaining step-averaged difference, and along its mean alone (each
#: trajectory component's curve shifted by that fraction of its mean difference: the posture offset without the
#: curve's shape, e.g. a crouched walk's knees). The iterations choose by the calibration's rule, the time-aligned
#: tracking + CLOCK_PENALTY × the fraction of steps ended by the state's clock: by the tracking alone, the offset
#: steps (measured on the Kinect bench, bench/results/kinect_pathological_offset_steps.*: 40 of 84 units closer, 2
#: farther) ended every step of the synthetic capture of tests/test_conversion_checks.py by the clock (docs/capture.md)
LEARNING_STEPS = (0.05, 0.1, 0.25, 0.5, 1.0)
LEARNING_OFFSET_STEPS = (0.25, 0.5, 1.0)
#: the converted controller's speed control (``Controller.speed_control``: the stance leg's forward virtual force
#: toward the capture's own walking speed, :func:`capture_speed`) — gain [1/s] and force clamp [N]; None: off (the
#: template's own, if any, is kept either way)
SPEED_CONTROL: dict | None = None
#: how much less often than from the kept step onset the kept walk's steps may end by the swing foot's contact
#: from an earlier onset it is moved to (a fraction of the steps)
RELOCATION_CONTACT_SLACK = 0.05


def _heading_rotations(R_pelvis: np.ndarray) -> np.ndarray:
    """(F, 3, 3) heading frames: the pelvis's rotation about +Y."""
    h = np.arctan2(R_pelvis[:, 0, 2], R_pelvis[:, 2, 2])
    c, s = np.cos(h), np.sin(h)
    out = np.zeros((len(h), 3, 3))
    out[:, 0, 0], out[:, 0, 2], out[:, 1, 1], out[:, 2, 0], out[:, 2, 2] = c, s, 1.0, -s, c
    return out


def decompose(R: np.ndarray, axes) -> np.ndarray:
    """Angles (F, n) of R = R(a_n, θ_n) ⋯ R(a_1, θ_1) for coordinate axes a_i (1 to 3 components)."""
    letters = []
    for a in axes:
        a = np.asarray(a, float)
        k = int(np.argmax(np.abs(a)))
        if abs(abs(a[k]) - 1.0) > 1e-9:
            raise CaptureError(f"component axis {a.tolist()} is not a coordinate axis; cannot decompose")
        letters.append(("xyz"[k], np.sign(a[k])))
    if len(letters) == 1:
        axis = np.asarray(axes[0], float)
        q = Rotation.from_matrix(R).as_quat()  # x, y, z, w
        return (2.0 * np.arctan2(q[:, :3] @ axis, q[:, 3]))[:, None]
    seq = "".join(c for c, _ in letters)
    if len(seq) == 2:
        seq += next(c for c in "xyz" if c not in seq)
    if len(set(seq)) != 3:
        raise CaptureError(f"component axes {seq} repeat an axis; cannot decompose")
    ang = Rotation.from_matrix(R).as_euler(seq)  # lower case: extrinsic, first letter applied first
    return ang[:, :len(letters)] * np.array([s for _, s in letters])


def capture_speed(time: np.ndarray, qpos: np.ndarray) -> float:
    """The capture's mean walking speed [m/s]: the pelvis's horizontal displacement from the first to the last frame
    of ``qpos`` (F, nq) over the time between them (``time`` (F,) [s])."""
    span = float(time[-1] - time[0])
    return float(np.hypot(qpos[-1, 0] - qpos[0, 0], qpos[-1, 2] - qpos[0, 2]) / span) if span > 0 else 0.0


def steps_from_stance(time: np.ndarray, stance: dict) -> list:
    """[(side, start index, end index)]: a step of ``side`` lasts from that foot's contact onset to the other
    foot's next contact onset."""
    onsets = []
    for side in ("left", "right"):
        s = stance[side]
        onsets += [(int(i), side) for i in np.nonzero(s[1:] & ~s[:-1])[0] + 1]
    onsets.sort()
    steps = []
    for (a, side), (b, nxt) in zip(onsets[:-1], onsets[1:]):
        if nxt != side and b - a >= 3:
            steps.append((side, a, b))
    return steps


def component_curves(R: dict, model: Model, steps: list, controller: Controller, grid: np.ndarray) -> dict:
    """Step-averaged angle curves of every trajectory component of ``controller``'s state 0.

    ``R``: body name → (F, 3, 3) world rotations; ``steps``: [(side, start, end)] frame ranges. Returns
    {trajectory index: (len(grid), n_components) mean curve, with reversed sides negated}."""
    names, jnames, parents = model.body_names, model.joint_names, model.parent_indices
    heading = _heading_rotations(R["pelvis"])
    out = {}
    for ti, t in enumerate(controller.states[0].trajectories):
        curves = []
        for side, a, b in steps:
            joint = resolve_joint(t.joint, side, jnames)
            sl = slice(a, b + 1)
            if joint == "root":
                Rt = np.swapaxes(heading[sl], -1, -2) @ R["pelvis"][sl]
            else:
                i = jnames.index(joint)
                char = t.frame == "character" or t.joint == "SWING_hip"
                ref = heading[sl] if char else \
                    R[names[parents[i]]][sl] @ quat_to_matrix(model.bodies[i].joint.quat_parent)
                Rt = np.swapaxes(ref, -1, -2) @ R[names[i]][sl]
            ang = np.unwrap(decompose(Rt, [c.axis for c in t.components]), axis=0)
            for k, comp in enumerate(t.components):
                if comp.reverse_on == side:
                    ang[:, k] = -ang[:, k]
            phase = np.linspace(0.0, 1.0, b - a + 1)
            curves.append(np.stack([np.interp(grid, phase, ang[:, k]) for k in range(len(t.components))], 1))
        out[ti] = (np.mean(curves, axis=0), np.std(curves, axis=0))
    return out


def _knot_values(controller: Controller) -> dict:
    """{trajectory index: (knots, n_components)} angles of state 0's components, offset and scale folded in (every
    component on the same knots)."""
    return {ti: np.stack([[c.offset + c.scale * k[1] for k in c.knots] for c in t.components], 1)
            for ti, t in enumerate(controller.states[0].trajectories)}


def _set_knots(controller: Controller, grid: np.ndarray, values: dict) -> None:
    for ti, t in enumerate(controller.states[0].trajectories):
        for k, comp in enumerate(t.components):
            comp.knots = [[float(p), float(v)] for p, v in zip(grid, values[ti][:, k])]
            comp.offset, comp.scale = 0.0, 1.0


def _template_values(controller: Controller, grid: np.ndarray) -> dict:
    from .controller import catmull_rom

    return {ti: np.stack([[c.offset + c.scale * catmull_rom(c.knots, p) for p in grid] for c in t.components], 1)
            for ti, t in enumerate(controller.states[0].trajectories)}


def recording_rotations(rec, world: int = 0) -> dict:
    """Body name → (F, 3, 3) world rotations of a recording."""
    q = rec.body_quat[world]
    return {name: Rotation.from_quat(q[:, i][:, [1, 2, 3, 0]]).as_matrix() for i, name in enumerate(rec.body_names)}


def qpos_rotations(model: Model, qpos: np.ndarray) -> dict:
    """Body name → (F, 3, 3) world rotations of joint coordinates ``qpos`` (F, nq) (forward kinematics)."""
    _, rot = forward_kinematics_batch(model, qpos)
    return {name: rot[:, i] for i, name in enumerate(model.body_names)}


def recording_steps(rec, world: int = 0) -> list:
    """Completed steps [(side, start, end)] of a controlled recording (before any termination)."""
    st = rec.stance[world]
    change = stance_changes(rec, world)
    return [("left" if st[a] == 0 else "right", int(a), int(b)) for a, b in zip(change[:-1], change[1:]) if b - a >= 3]


def convert(capture: Capture, model: Model, stance: dict, template: Controller | None = None, knots: int = 6,
            cutoff: float = 2.0, iterations: int = 8, sim_seconds: float = 6.0, options=None, device="cpu",
            duration_margins=(1.0, 1.03, 1.06, 1.1), calibration_generations: int = 20,
            calibration_popsize: int = 12) -> tuple:
    """(Controller, initial qpos (nq,), initial qvel (nv,), report) from a calibrated capture. The report's
    ``start_stance`` is the stance to start the controller in (``Engine.set_controller_state``).

    Trajectories start at the template's (a controller that walks) and move toward the captured joint angles
    by iterative learning control: each iteration simulates candidates with step sizes 0.05, 0.1, 0.25, 0.5 and 1 of the
    remaining difference between the captured (:data:`TRACKING_REFERENCE`) and the *simulated* step-averaged
    angles (PD tracking lags, so the targets must lead the motion) and, with :data:`LEARNING_OFFSET_STEPS`, of that
    difference's mean alone (a constant shift of each curve: the walk's posture offset; the history's ``signal`` says
    which kind was kept), in one batch, and keeps, of the candidates that walk the capture's
    duration + :data:`VERIFY_EXTRA_S` without terminating, the one that scores best by the calibration's rule
    (time-aligned tracking against the same reference + ``CLOCK_PENALTY`` × the fraction of steps the state's clock
    ended), if it beats the current controller. ``iterations=0`` gives the template's trajectories with the capture's
    step time; the report says how far the simulated angles are from the captured ones.

    Between the two, ``calibration_generations`` generations of batched CMA-ES
    (:func:`warpgait.walk_calibration.calibrate_walk`, ``calibration_popsize`` candidates per generation, 0 = off)
    tune the blend toward the captured curves, the step duration, the feedback gains, the pelvis and leg target
    offsets and the initial velocity for walking and time-aligned tracking of hips, knees and ankles. It also
    rescues captures from which the template falls at every step onset (pathological gaits): it then starts from
    the onsets the template survived longest, in turn (up to :data:`RESCUE_STARTS`; past the first that walks while
    the walks found cover less than :data:`RESCUE_MIN_COVERAGE` of the capture); a rescue is kept only if it
    walks through the capture's end (+ :data:`CAPTURE_ONLY_MARGIN_S`), and its search simulates at least that
    long. When it walks that long but not the capture + :data:`VERIFY_EXTRA_S`, the report's
    ``walks_capture_only`` is true, and the tracking candidates must walk through the capture's end and as long as
    the capture lasts where it did, instead of the capture +
    :data:`VERIFY_EXTRA_S`. The kept controller then starts from the earliest step onset it walks from as the kept
    walk did (all earlier onsets in one batch; ``calibrated_start_time_s`` is the onset it was calibrated from, None
    when it stays there). The report's ``calibration`` and ``tracking_rms_rad`` (per joint, over the capture from
    the start frame; against :data:`TRACKING_REFERENCE`, and as ``tracking_rms_rad_segments_lowpass`` against
    the segment-wise ``cutoff``-filtered angles the calibration aims at) say what it found;
    ``tracking_step_aligned`` the same against :data:`TRACKING_REFERENCE` step by step, without the cadence's phase
    drift, and the ratio of the simulated to the captured step time; ``tracking_rms_rad_by_angle`` the
    time-aligned one angle by angle ({joint: {angle: RMS}}: a hip's flexion, adduction and axial rotation, a
    knee's flexion, an ankle's flexion and inversion), ``tracking_bias_rad_by_angle`` each angle's mean difference
    (simulated − captured: the part of that RMS that is a posture offset); ``tracking_rms_rad_still_pose`` the
    baseline, the RMS against the same captured angles of the best single pose held still
    (:func:`warpgait.capture.agreement.still_pose_baseline`, from the start frame to the capture's end): a walk's
    ``tracking_rms_rad`` above it follows the capture's motion no better than not moving;
    ``tracking_rms_rad_still_pose_by_angle`` the same angle by angle.
    """
    from .engine import Engine
    from .errors import WarpgaitError

    template = copy.deepcopy(template or canonical_walk())
    if len(template.states) != 1:
        raise CaptureError("the converter needs a one-state (reverse-stance) template controller")
    steps = steps_from_stance(capture.time, stance)
    if len(steps) < MIN_STEPS:
        raise CaptureError(f"{capture.source}: found {len(steps)} step(s); need at least {MIN_STEPS} to build a walk "
                           "(a step: a foot's contact to the other foot's next contact, ≥ 3 frames apart)")
    grid = np.linspace(0.0, 1.0, knots)
    # the segment-wise captured curves the calibration blends toward
    calibration_target = {ti: v[0] for ti, v in component_curves(segment_rotations(capture, model), model, steps,
                                                                 template, grid).items()}
    # the best estimate of the captured joint angles (TRACKING_REFERENCE): what the learning iterations aim at and
    # choose by, and what the report measures the walk against
    reference = capture_qpos(capture, model, cutoff=None, ik=True, denoise=True)
    if SPEED_CONTROL is not None and not template.speed_control.enabled:
        template.speed_control = SpeedControl(speed=capture_speed(capture.time, reference), **SPEED_CONTROL)
    learning_target = {ti: v[0] for ti, v in component_curves(qpos_rotations(model, reference), model, steps,
                                                              template, grid).items()}
    durations = [capture.time[b] - capture.time[a] for _, a, b in steps]
    # the step time from first to last onset (frame quantization averages out over many steps)
    step_time = (capture.time[steps[-1][2]] - capture.time[steps[0][1]]) / len(steps)
    template.name = f"converted:{capture.source}"
    # filtered segment-wise poses for all frames, and whole-skeleton IK at the frames around each step onset
    qpos_seg = capture_qpos(capture, model, cutoff=cutoff, ik=False, denoise=False)
    qpos_ik = qpos_seg.copy()
    onset_frames = sorted({f for _, a, _ in steps for f in (a - 1, a, a + 1) if 0 <= f < capture.num_frames})
    qpos_ik[onset_frames] = fit_frames(model, capture.positions[onset_frames], capture.tracking[onset_frames],
                                       qpos_seg[onset_frames])
    values = _template_values(template, grid)
    _set_knots(template, grid, values)
    # initial state and state duration, chosen in one batch: every step onset of the capture (its pose — by IK
    # or segment-wise — and finite-difference velocities) × duration margins over the step time. Preferred: walks ``sim_seconds``;
    # then the most steps ended by the swing foot's contact rather than by the clock (causes 1 and 2 of the
    # research notes §A.3); then the smallest margin.
    starts = [(a, side, how) for side, a, _ in steps for how in ("ik", "segments")]
    states = [initial_state(model, capture.time, qpos_ik if how == "ik" else qpos_seg, a) for a, _, how in starts]
    trials = [(k, mg) for k in range(len(starts)) for mg in duration_margins]
    controllers = []
    for _, mg in trials:
        c = copy.deepcopy(template)
        c.states[0].duration = float(step_time * mg)
        controllers.append(c)
    eng = Engine(model, options, device=device, worlds=len(trials), controller=controllers)
    eng.reset(np.array([states[k][0] for k, _ in trials]), np.array([states[k][1] for k, _ in trials]))
    eng.set_controller_state(stance=[starts[k][1] for k, _ in trials], phase=0.0)
    trial = eng.simulate(sim_seconds, record_dt=1 / 240)
    scores, survived = [], []
    for w, (k, mg) in enumerate(trials):
        survived.append(_walked(trial, w, sim_seconds))
        if trial.terminated[w].any():
            continue
        scores.append((-steps_ended_by_contact(model, trial, w), mg, w))
    rescued = not scores
    if rescued and calibration_generations <= 0:
        raise WarpgaitError(f"{capture.source}: the template controller falls from every step onset of the capture "
                            f"({len(starts)} tried) and the calibration is off")
    if rescued:  # the (onset, margin) trials the template survived longest, one per onset: calibrated in turn
        tries, onsets = [], set()
        for w in np.argsort(survived, kind="stable")[::-1]:
            if starts[trials[w][0]][0] not in onsets:
                onsets.add(starts[trials[w][0]][0])
                tries.append(int(w))
        tries = tries[:RESCUE_STARTS]
    else:
        tries = [min(scores)[2]]
    # a kept walk must go on VERIFY_EXTRA_S past the capture's end (from any start frame: what `capture` simulates)
    verify = max(sim_seconds, float(capture.time[-1]) + VERIFY_EXTRA_S)
    # calibrated in turn from each try (a rescue: until one walks); the best result (walks, walked longest, tracks
    # closest) is kept when it walks verify s — or, for a rescue, when it walks through the capture's end

    def through_the_end(k: int) -> float:
        """From start k's step onset through the capture's end + CAPTURE_ONLY_MARGIN_S [s]: all a fit to this capture
        simulates from that start frame, and what a rescue must walk."""
        return float(capture.time[-1] - capture.time[starts[k][0]]) + CAPTURE_ONLY_MARGIN_S

    # a rescue's search simulates at least the capture's whole duration (+ the margin) from its onset: with
    # sim_seconds alone, a capture longer than that (a fused walk) got candidates chosen for walking sim_seconds
    # that then fell inside it; the duration rather than through_the_end, so that a walk from a late onset is
    # chosen for walking as long as the capture lasts (measured on the fused antalgic2 and lurch2 walks)
    duration = float(capture.time[-1] - capture.time[0])
    rescue_search_s = max(sim_seconds, duration + CAPTURE_ONLY_MARGIN_S)

    def covers_enough(w: int) -> bool:
        """Whether trial w's step onset leaves RESCUE_MIN_COVERAGE of the capture after it."""
        onset = capture.time[starts[trials[w][0]][0]]
        return float(capture.time[-1] - onset) / max(duration, 1e-9) >= RESCUE_MIN_COVERAGE

    results = []
    for w in tries if calibration_generations > 0 else []:
        k, margin = trials[w]
        cal = calibrate_walk(model, template, grid, values, calibration_target, float(step_time * margin),
                             (*states[k], starts[k][1]), qpos_seg, capture.time, starts[k][0], options=options,
                             device=device, generations=calibration_generations, popsize=calibration_popsize,
                             sim_seconds=rescue_search_s if rescued else sim_seconds,
                             verify_seconds=verify, max_generations=CALIBRATION_EXTENSION * calibration_generations,
                             captured_step_s=float(step_time))
        results.append((cal, w))
        if cal.walks and (not rescued or covers_enough(w)):
            break
    calibration = None
    must_walk = verify  # how long every kept controller (and every tracking candidate below) must walk [s]
    if results:
        # (walked longest, not longest past its own need: that prefers the latest onsets, which cover the least)
        cal, w_cal = max(results, key=lambda r: (r[0].walks, r[0].walks and covers_enough(r[1]), r[0].survived_s,
                                                  -r[0].objective))
        # a rescue must walk through the capture's end; when it does not walk the capture + VERIFY_EXTRA_S, the
        # tracking candidates below must walk through the capture's end and as long as the capture lasts where it
        # did (not verify, which none would; not only through the end, which let them trade the walk's length for
        # tracking: measured, trendelenburg1 sensor 6 then fell at 2.5 s of its 3.5 s capture)
        need = through_the_end(trials[w_cal][0])
        if rescued and cal.survived_s < need:
            raise WarpgaitError(f"{capture.source}: no controller found that walks through the capture's end "
                                f"({need:.2f} s from its step onset; {verify:g} s preferred): the template "
                                f"falls from all {len(starts)} step onsets and the calibration from the {len(tries)} "
                                f"it survived longest found none (best {cal.survived_s:.2f} s, after "
                                f"{cal.evaluations} candidates)")
        if rescued and cal.survived_s < verify:
            must_walk = max(need, min(cal.survived_s, duration))
        if cal.walks or rescued:
            calibration, tries = cal, [w_cal]
    moved_from = None
    if calibration is not None:
        # the kept controller from every earlier step onset, in one batch: a walk found from a late onset (the
        # rescues of long fused captures: the antalgic2 walk from 5.54 s of its 7.38) covers little of the capture,
        # and the same controller can walk from an earlier one. The earliest onset it walks from as the kept walk
        # does (the capture + VERIFY_EXTRA_S where that one did, else through the capture's end) with its steps ended
        # by the swing foot's contact as often as from the kept onset (less RELOCATION_CONTACT_SLACK) is taken: with
        # the walk's length alone, a synthetic Trendelenburg-like capture's walk moved from 1.63 s to 0.25 s, where
        # half its steps ended by the clock and it tracked 0.07 rad worse
        k_cal, margin = trials[w_cal]
        earlier = [kk for kk in range(len(starts)) if starts[kk][0] < starts[k_cal][0]]
        full = calibration.survived_s >= verify
        batch = [*earlier, k_cal]
        walked, contact = _walk_times(model, calibration.controller, [states[kk][0] for kk in batch],
                                      [states[kk][1] * calibration.settings["initial_velocity"] for kk in batch],
                                      [starts[kk][1] for kk in batch], verify, options, device)
        ok = [(starts[kk][0], -t, kk) for kk, t, f in zip(earlier, walked, contact)
              if t >= (verify if full else through_the_end(kk)) and f >= contact[-1] - RELOCATION_CONTACT_SLACK]
        if ok:  # the earliest onset; of its two start poses the one that walks longer
            _, minus_walked, kk = min(ok)
            moved_from = float(capture.time[starts[k_cal][0]])
            tries = [trials.index((kk, margin))]
            if not full:
                must_walk = max(through_the_end(kk), min(-minus_walked, duration))
    w = tries[0]
    k, margin = trials[w]
    first, first_side, start_pose = starts[k]
    qpos, qvel = states[k]
    template.states[0].duration = float(step_time * margin)
    by_contact = 0.0 if rescued else min(scores)[0]
    if calibration is not None:
        template = calibration.controller
        qvel = qvel * calibration.settings["initial_velocity"]
        values = _knot_values(template)

    history = []

    def candidates(vals, err):
        """(signal, step, knot values, controller) of an iteration: steps along the difference, then along its
        mean over the phase grid alone (per trajectory component)."""
        out = []
        mean = {ti: np.broadcast_to(e.mean(axis=0, keepdims=True), e.shape) for ti, e in err.items()}
        for signal, steps, delta in (("curve", LEARNING_STEPS, err), ("offset", LEARNING_OFFSET_STEPS, mean)):
            for alpha in steps:
                new = {ti: vals[ti] + alpha * delta[ti] for ti in vals}
                c = copy.deepcopy(template)
                _set_knots(c, grid, new)
                out.append((signal, alpha, new, c))
        return out

    def simulate(controllers):
        eng = Engine(model, options, device=device, worlds=len(controllers), controller=controllers)
        eng.reset(qpos, qvel)
        eng.set_controller_state(stance=first_side, phase=0.0)
        return eng.simulate(verify, record_dt=1 / 120)  # a candidate is kept only if it walks that long

    def curves_of(rec, w):
        st = recording_steps(rec, w)[1:]
        if len(st) < 2:
            return None
        return {ti: v[0] for ti, v in component_curves(recording_rotations(rec, w), model, st, template, grid).items()}

    def rms(err):
        return float(np.sqrt(np.mean(np.concatenate([e.ravel() for e in err.values()]) ** 2)))

    def time_aligned(rec, w):  # mean time-aligned RMS of hips, knees, ankles against the reference [rad]
        return float(np.mean(list(joint_tracking_rms(model, reference, capture.time, first, rec, w).values())))

    def selection(rec, w):
        """(score, time-aligned RMS [rad]): the calibration's rule — the time-aligned RMS + CLOCK_PENALTY × the
        fraction of steps ended by the state's clock, not the swing foot's contact (with the tracking alone, a
        candidate that tracked closer by ending every step on the clock was kept: measured on the synthetic capture
        of test_conversion_checks with the offset steps on)."""
        ta = time_aligned(rec, w)
        return clock_penalized(model, rec, w, ta), ta

    rec = simulate([template])
    sim = curves_of(rec, 0)
    if sim is None:  # too few simulated steps to compare (a capture-only walk of a very short capture)
        history.append({"iteration": 0, "alpha": 0.0, "rms_angle_error_rad": None,
                        "note": "fewer than two simulated steps; no tracking iterations"})
        iterations = 0
    else:
        err = {ti: learning_target[ti] - sim[ti] for ti in learning_target}
        score, ta = selection(rec, 0)
        history.append({"iteration": 0, "alpha": 0.0, "rms_angle_error_rad": rms(err),
                        "time_aligned_rms_rad": ta, "selection_score": score})
    # each iteration steps the knots along the step-averaged difference (the learning signal) and keeps the walking
    # candidate that scores best by the calibration's rule (tracking in time + the clock penalty); the step-averaged error alone
    # leaves out the phase, and a candidate that lowered it could track the capture far worse in time (measured on a
    # synthetic Trendelenburg-like walk: step-averaged 0.079 → 0.072 rad, time-aligned against the true angles
    # 0.14 → 0.38 rad)
    for it in range(1, iterations + 1):
        cands = candidates(values, err)
        rec = simulate([c for *_, c in cands])
        best = None
        for w, (signal, alpha, new, _c) in enumerate(cands):
            if _walked(rec, w, verify) < must_walk:
                continue
            s = curves_of(rec, w)
            if s is None:
                continue
            e = {ti: learning_target[ti] - s[ti] for ti in learning_target}
            score, ta = selection(rec, w)
            if best is None or score < best[5]:
                best = (alpha, new, e, ta, signal, score)
        if best is None or best[5] >= history[-1]["selection_score"]:
            history.append({**{k: history[-1][k] for k in ("rms_angle_error_rad", "time_aligned_rms_rad",
                                                            "selection_score")},
                            "iteration": it, "alpha": None, "note": "no candidate walked closer; stopped"})
            break
        values, err = best[1], best[2]
        history.append({"iteration": it, "alpha": best[0], "signal": best[4], "rms_angle_error_rad": rms(err),
                        "time_aligned_rms_rad": best[3], "selection_score": best[5]})
    _set_knots(template, grid, values)
    template.validate(joint_names=model.joint_names)
    report = {"steps": len(steps), "step_durations_s": durations, "step_time_s": float(step_time),
              "state_duration_s": template.states[0].duration, "duration_margin": float(template.states[0].duration / step_time),
              "steps_ended_by_contact": float(-by_contact),
              "start_frame": int(first), "start_stance": first_side, "start_pose": start_pose, "start_time_s": float(capture.time[first]),
              "tracking": history, "rescued": bool(rescued), "calibrated_start_time_s": moved_from,
              "walks_capture_only": bool(must_walk < verify), "must_walk_s": float(must_walk),
              "calibration": None if calibration is None else {
                  "settings": calibration.settings, "objective": calibration.objective,
                  "generations": calibration.generations, "evaluations": calibration.evaluations,
                  "tracking_rms_rad": calibration.tracking_rms_rad, "walked_s": calibration.survived_s,
                  "verified_s": verify, "verified": calibration.walks}}
    # the final walk's tracking against the best estimate of the captured joint angles there is (whole-skeleton IK
    # with the noise-adaptive filter, no fixed low-pass), and against the calibration's own reference
    (report["tracking_rms_rad"], report["tracking_rms_rad_segments_lowpass"], report["tracking_step_aligned"],
     report["tracking_rms_rad_by_angle"], report["tracking_bias_rad_by_angle"]) = _final_tracking(
        model, template, qpos, qvel, first_side, (reference, qpos_seg), capture.time, first, sim_seconds, options,
        device, steps)
    report["tracking_reference"] = TRACKING_REFERENCE
    # the baseline: what a character standing still in the best single pose would score over the same frames
    report["tracking_rms_rad_still_pose"], report["tracking_rms_rad_still_pose_by_angle"] = still_pose_baseline(
        model, reference[first:])
    return template, qpos, qvel, report


def _walked(rec, w: int, seconds: float) -> float:
    """How long world ``w`` of a recording walked [s]: its first termination's time, else ``seconds``."""
    term = np.nonzero(rec.terminated[w])[0]
    return float(rec.time[w][term[0]]) if len(term) else float(seconds)


def _walk_times(model, controller, qpos: list, qvel: list, sides: list, seconds: float, options,
                device) -> tuple:
    """How long ``controller`` walks [s] from each initial state (qpos (nq,), qvel (nv,), stance side), in one
    batch — the first termination's time, else ``seconds`` — and the fraction of its steps ended by the swing
    foot's contact (:func:`~warpgait.walk_calibration.steps_ended_by_contact`): two lists."""
    from .engine import Engine

    if not qpos:
        return [], []
    eng = Engine(model, options, device=device, worlds=len(qpos), controller=[controller] * len(qpos))
    eng.reset(np.array(qpos), np.array(qvel))
    eng.set_controller_state(stance=list(sides), phase=0.0)
    rec = eng.simulate(seconds, record_dt=1 / 120)
    return ([_walked(rec, w, seconds) for w in range(len(qpos))],
            [steps_ended_by_contact(model, rec, w) for w in range(len(qpos))])


def _final_tracking(model, controller, qpos, qvel, side, references, time, first, seconds, options, device,
                    steps) -> list:
    """Per-joint time-aligned tracking RMS [rad] of the final controller over the capture against each of
    ``references`` ((F, nq) captured joint coordinates; see :func:`warpgait.walk_calibration.joint_tracking_rms`),
    then the step-aligned tracking against the first (:func:`warpgait.walk_calibration.step_aligned_tracking`,
    over the capture's ``steps``) and the time-aligned one against the first angle by angle
    with its mean offsets (:func:`~warpgait.walk_calibration.joint_tracking_axis_stats`), from one simulation."""
    from .engine import Engine

    eng = Engine(model, options, device=device, controller=controller)
    eng.reset(qpos, qvel)
    eng.set_controller_state(stance=side, phase=0.0)
    rec = eng.simulate(max(seconds, float(time[-1] - time[first])), record_dt=1 / 240)
    return ([joint_tracking_rms(model, ref, time, first, rec) for ref in references]
            + [step_aligned_tracking(model, references[0], time, steps, first, rec),
               *joint_tracking_axis_stats(model, references[0], time, first, rec)])


def initial_state(model: Model, time: np.ndarray, qpos_all: np.ndarray, frame: int) -> tuple:
    """qpos at ``frame`` lowered so the lowest contact point touches the ground, and its central-difference qvel."""
    from .model import quat_to_matrix as q2m

    f0, f1 = max(frame - 1, 0), min(frame + 1, len(time) - 1)
    dt = time[f1] - time[f0]
    q = qpos_all[frame].copy()
    v = np.zeros(model.nv)
    qs, vs = model.q_starts(), model.v_starts()
    for i, b in enumerate(model.bodies):
        j = b.joint
        a, c = qpos_all[f0, qs[i]:qs[i] + j.nq], qpos_all[f1, qs[i]:qs[i] + j.nq]
        if j.type in ("free", "ball"):
            k = 3 if j.type == "free" else 0
            if j.type == "free":
                v[vs[i]:vs[i] + 3] = (c[:3] - a[:3]) / dt
            Ra, Rc = q2m(a[k:k + 4]), q2m(c[k:k + 4])
            w = Rotation.from_matrix(Ra.T @ Rc).as_rotvec() / dt  # body/child-frame angular velocity
            v[vs[i] + (3 if j.type == "free" else 0):vs[i] + (6 if j.type == "free" else 3)] = w
        else:
            v[vs[i]:vs[i] + j.nv] = (c - a) / dt
    pos, rot = forward_kinematics(model, q)
    low = min(pos[i][1] + (rot[i] @ p)[1] for i, b in enumerate(model.bodies) for p in b.contact_points)
    q[1] -= low
    return q, v
