"""Capture-specific calibration of a converted SIMBICON walk: batched CMA-ES over a few controller settings.

The converter (:mod:`warpgait.convert`) gives every trajectory component a knot curve. Pathological captures
(large trunk lean, pelvis drop, stiff knees, slow asymmetric steps) often fall with either the template's curves
or the captured ones; normal captures walk with the template's curves but do not look like the capture. This
stage searches, per capture, the settings that make the personal model *walk* and *track the captured joint
angles*, all candidates of a generation simulated in one batch:

============================  =================  ==============================================================
setting                       range              meaning
============================  =================  ==============================================================
``blend_legs``                0 … 1.2            fraction of the way from the template's to the captured curves:
``blend_arms``                0 … 1.2            hips, knees, ankles / shoulders, elbows, wrists /
``blend_trunk``               0 … 1.2            spine, neck, pelvis (root)
``duration``                  0.9 … 1.4          × the measured step time: the state's expected duration
``sagittal_feedback``         0 … 3              × every feedback gain (cd, cv) projected on the walking axis
``coronal_feedback``          0 … 3              × every feedback gain projected sideways
``stance_ankle_feedback``     0 … 3              × the stance ankle's feedback gains (on top of sagittal)
``pelvis_pitch``              −0.3 … 0.3 rad     added to the pelvis's world pitch target
``swing_hip_offset``          −0.4 … 0.4 rad     added to the swing hip's sagittal target
``swing_knee_offset``         −0.3 … 0.6 rad     added to the swing knee's target
``stance_knee_offset``        −0.2 … 0.4 rad     added to the stance knee's target
``stance_ankle_offset``       −0.3 … 0.3 rad     added to the stance ankle's target
``initial_velocity``          0 … 1              × the capture's finite-difference initial velocities
============================  =================  ==============================================================

The legs' blend also switches on the controller's virtual-force assists in proportion (:data:`ASSIST_AT_FULL_BLEND`
× min(``blend_legs``, 1)): the swing-foot clearance force and the stance leg's gravity compensation
(:class:`~warpgait.controller.SwingClearance`, ``Controller.gravity_compensation``). The template's curves lift the
swing foot and keep the stance knee near straight by themselves; the captured curves do neither under the weak knee
and ankle PD gains (docs/capture.md), so the further a candidate moves toward them, the more help it gets. Tying
them to the blend keeps the search's dimension and its start (blend 0: no assist, the template as it was).
Measured on 6 captures × 2 seeds at the converter's budget (``bench/results/walk_calibration_assists.txt``):
12/12 calibrations walk their verification against 9/12 without the assists; on the 9 that walk both ways the mean
objective is 0.495 against 0.499 (tracking unchanged); as two free settings instead, 12/12 at a mean of 0.585.

Objective per candidate (lower is better): a candidate that terminates (fall, body contact) within
``sim_seconds`` scores 10 + 10·(1 − t_end / sim_seconds); one that walks scores the mean over hips, knees and
ankles of the time-aligned RMS joint-angle error over the capture (:func:`joint_tracking_rms`), in radians, plus
:data:`CLOCK_PENALTY` × the fraction of its steps ended by the state's clock rather than the swing foot's contact
(:func:`steps_ended_by_contact`; such steps are a classic cause of falls, research notes §A.3).
The search starts at the template's settings (blends 0, scales 1, offsets 0), so it can only improve on the
converter's first walking candidate.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from .capture.agreement import TRACKED_JOINTS, joint_axis_stats, joint_rms
from .controller import Controller, SwingClearance

#: name → (low, high, template value) of the calibrated settings (see the module docstring)
SETTINGS = {
    "blend_legs": (0.0, 1.2, 0.0),
    "blend_arms": (0.0, 1.2, 0.0),
    "blend_trunk": (0.0, 1.2, 0.0),
    "duration": (0.9, 1.4, 1.0),
    "sagittal_feedback": (0.0, 3.0, 1.0),
    "coronal_feedback": (0.0, 3.0, 1.0),
    "stance_ankle_feedback": (0.0, 3.0, 1.0),
    "pelvis_pitch": (-0.3, 0.3, 0.0),
    "swing_hip_offset": (-0.4, 0.4, 0.0),
    "swing_knee_offset": (-0.3, 0.6, 0.0),
    "stance_knee_offset": (-0.2, 0.4, 0.0),
    "stance_ankle_offset": (-0.3, 0.3, 0.0),
    "initial_velocity": (0.0, 1.0, 1.0),
}
SETTING_NAMES = tuple(SETTINGS)
#: the assists at ``blend_legs`` ≥ 1 (linear below): the swing-foot clearance force's peak height [m] with its gains
#: and window (stiff enough to lift a 1 kg foot 5 cm in a tenth of a second, clamped well below the body weight),
#: and the stance leg's gravity compensation (fraction of the weight); what they do to a walk on the captured
#: curves: docs/controller.md.
ASSIST_AT_FULL_BLEND = {"height": 0.12, "kp": 2000.0, "kd": 100.0, "max_force": 400.0, "phase_start": 0.05,
                        "phase_end": 0.7, "gravity_compensation": 0.6}
#: objective added per unit fraction of steps ended by the state's clock instead of the swing foot's contact [rad]
CLOCK_PENALTY = 0.5
#: objective added per unit relative difference between the simulated and the captured step time [rad] (the median
#: simulated step after the first two against the capture's mean step): 0 = off
STEP_TIME_WEIGHT = 0.0
_GROUPS = {"legs": ("hip", "knee", "ankle"), "arms": ("shoulder", "elbow", "wrist"), "trunk": ("spine", "neck", "root")}


def _group(joint: str) -> str:
    base = joint.split("_", 1)[1] if joint.startswith(("SWING_", "STANCE_")) else joint.rsplit("_", 1)[0]
    return next((g for g, names in _GROUPS.items() if base in names or joint in names), "trunk")


def settings_from_unit(u: np.ndarray) -> dict:
    """Settings from a point of the unit cube (clipped)."""
    u = np.clip(np.asarray(u, float), 0.0, 1.0)
    return {n: lo + (hi - lo) * float(x) for (n, (lo, hi, _)), x in zip(SETTINGS.items(), u)}


def unit_from_settings(settings: dict) -> np.ndarray:
    return np.array([(settings.get(n, v0) - lo) / (hi - lo) for n, (lo, hi, v0) in SETTINGS.items()])


def apply_settings(template: Controller, settings: dict, grid: np.ndarray, template_values: dict,
                   captured_values: dict, step_time: float) -> Controller:
    """A copy of ``template`` (one state) with knots blended toward the captured curves, the state's duration,
    feedback scales and target offsets of ``settings``. ``template_values``/``captured_values``: {trajectory
    index: (len(grid), n_components) angles [rad]} (:func:`warpgait.convert.component_curves`'s layout)."""
    c = copy.deepcopy(template)
    state = c.states[0]
    state.duration = float(step_time * settings["duration"])
    for ti, t in enumerate(state.trajectories):
        a = settings[f"blend_{_group(t.joint)}"]
        vals = template_values[ti] + a * (captured_values[ti] - template_values[ti])
        for k, comp in enumerate(t.components):
            comp.knots = [[float(p), float(v)] for p, v in zip(grid, vals[:, k])]
            comp.offset, comp.scale = 0.0, 1.0
            fb = comp.feedback
            if fb is not None:
                ax = np.abs(np.asarray(fb.axis, float))
                s = settings["sagittal_feedback"] * ax[2] + settings["coronal_feedback"] * ax[0]
                if t.joint == "STANCE_ankle":
                    s *= settings["stance_ankle_feedback"]
                fb.cd, fb.cv = fb.cd * s, fb.cv * s
        sagittal = _sagittal_component(t)
        if sagittal is None:
            continue
        offset = {"root": settings["pelvis_pitch"], "SWING_hip": settings["swing_hip_offset"],
                  "SWING_knee": settings["swing_knee_offset"], "STANCE_knee": settings["stance_knee_offset"],
                  "STANCE_ankle": settings["stance_ankle_offset"]}.get(t.joint, 0.0)
        t.components[sagittal].offset = float(offset)
    assist = min(max(float(settings["blend_legs"]), 0.0), 1.0)
    a = ASSIST_AT_FULL_BLEND
    if assist > 0:
        c.swing_clearance = SwingClearance(height=a["height"] * assist, kp=a["kp"], kd=a["kd"],
                                           max_force=a["max_force"], phase_start=a["phase_start"],
                                           phase_end=a["phase_end"])
        c.gravity_compensation = a["gravity_compensation"] * assist
    return c


def _sagittal_component(t) -> int | None:
    """Index of the component of ``t`` about the lateral (X) axis, or None."""
    for k, comp in enumerate(t.components):
        if abs(abs(comp.axis[0]) - 1.0) < 1e-9:
            return k
    return None


def steps_ended_by_contact(model, rec, world: int = 0, skip: int = 2) -> float:
    """Fraction of a recording's stance changes (after the first ``skip``) that the swing foot's contact ended, not
    the state's clock (research notes §A.3, causes 1 and 2): the phase at the last frame before the change, advanced
    by one frame, is still short of 1 (the clock had not run out by the frame after it), and the new stance foot
    carries vertical load (> 20 N) within 3 frames. 0 when there are none.

    The load alone is not enough: a step the clock ends a few milliseconds before the foot lands has the foot loaded
    within 3 frames all the same (measured on a converted walk whose every step timed out at phase 0.995: 100 % by
    load at 120 Hz, 46 % at 240 Hz, 0 % by the clock)."""
    feet_idx = np.array([model.joint_index("ankle_l"), model.joint_index("ankle_r")])
    st, phase = rec.stance[world], rec.phase[world]
    change = np.nonzero(np.diff(st) != 0)[0][skip:] + 1
    if not len(change):
        return 0.0
    rising = np.diff(phase)
    rising = rising[(rising > 0.0) & (np.diff(st) == 0)]
    per_frame = float(np.median(rising)) if len(rising) else 0.0  # the clock's advance per recorded frame
    before_clock = phase[change - 1] + per_frame * (1.0 - 1e-3) < 1.0
    feet = rec.contact_body == feet_idx[st[change]][:, None]  # (n, C)
    loaded = [rec.contact_force[world, i:i + 3, feet[n], 1].sum(-1).max() > 20.0 for n, i in enumerate(change)]
    return float(np.mean(before_clock & np.array(loaded)))


def clock_penalized(model, rec, world: int, tracking_rad: float) -> float:
    """A walking candidate's score: its tracking [rad] + :data:`CLOCK_PENALTY` × the fraction of its steps the
    state's clock ended (:func:`steps_ended_by_contact`) — the calibration's rule, and the learning iterations'."""
    return tracking_rad + CLOCK_PENALTY * (1.0 - steps_ended_by_contact(model, rec, world))


def stance_changes(rec, world: int = 0) -> np.ndarray:
    """Frames of a controlled recording at which the stance side changed, before any termination."""
    st = rec.stance[world]
    term = np.nonzero(rec.terminated[world])[0]
    last = term[0] if len(term) else len(st) - 1
    return np.nonzero(np.diff(st[: last + 1]) != 0)[0] + 1


def median_step_time(rec, world: int = 0, skip: int = 2) -> float | None:
    """Median duration [s] of a recording's steps (stance changes to stance changes, after the first ``skip``,
    before any termination); None when it has none."""
    t = rec.time[world][stance_changes(rec, world)]
    return float(np.median(np.diff(t)[skip:])) if len(t) > skip + 1 else None


def time_aligned_frames(captured_qpos: np.ndarray, capture_time: np.ndarray, start_frame: int, rec,
                        world: int = 0) -> tuple:
    """(simulated (K, nq), captured (K, nq)) coordinates at the same moments: the simulation started at capture
    frame ``start_frame``; every later capture frame it reached before terminating, with the nearest recorded
    frame (K = 0 when it reached none)."""
    time = rec.time[world]
    term = np.nonzero(rec.terminated[world])[0]
    t_end = time[term[0]] if len(term) else time[-1]
    t_cap = capture_time[start_frame:] - capture_time[start_frame]
    t_cap = t_cap[t_cap <= t_end + 1e-9]
    idx = np.clip(np.searchsorted(time, t_cap - 1e-9), 0, len(time) - 1)
    return rec.qpos[world][idx], captured_qpos[start_frame:start_frame + len(t_cap)]


def joint_tracking_rms(model, captured_qpos: np.ndarray, capture_time: np.ndarray, start_frame: int, rec,
                       world: int = 0, joints=TRACKED_JOINTS) -> dict:
    """{joint: RMS [rad]} of the difference between the simulated and the captured joint angles, time-aligned
    (:func:`time_aligned_frames`). ``captured_qpos``: (F, nq) the capture on the model's joints
    (:func:`warpgait.capture.motion.capture_qpos`); ``rec``: a :class:`~warpgait.recording.Recording`. Ball
    joints (hips) compare orientations (geodesic angle), hinges and universal joints their angles."""
    sim, cap = time_aligned_frames(captured_qpos, capture_time, start_frame, rec, world)
    if len(sim) == 0:
        return {j: float("nan") for j in joints}
    return joint_rms(model, sim, cap, joints)


def joint_tracking_axis_rms(model, captured_qpos: np.ndarray, capture_time: np.ndarray, start_frame: int, rec,
                            world: int = 0, joints=TRACKED_JOINTS) -> dict:
    """:func:`joint_tracking_rms` angle by angle: {joint: {angle: RMS [rad]}}
    (:func:`warpgait.capture.agreement.joint_axis_rms`: a hip's flexion, adduction and axial rotation, a knee's
    flexion, an ankle's flexion and inversion)."""
    return joint_tracking_axis_stats(model, captured_qpos, capture_time, start_frame, rec, world, joints)[0]


def joint_tracking_axis_stats(model, captured_qpos: np.ndarray, capture_time: np.ndarray, start_frame: int, rec,
                              world: int = 0, joints=TRACKED_JOINTS) -> tuple:
    """(:func:`joint_tracking_axis_rms`, the constant part of its differences: {joint: {angle: mean simulated −
    captured [rad]}}) over the same time-aligned frames, aligned once
    (:func:`warpgait.capture.agreement.joint_axis_stats`; a positive knee bias: the walk's knee more flexed than the
    capture's). Both ``{}`` when the walk reached no capture frame."""
    sim, cap = time_aligned_frames(captured_qpos, capture_time, start_frame, rec, world)
    if len(sim) == 0:
        return {}, {}
    return joint_axis_stats(model, sim, cap, joints)


def step_aligned_tracking(model, captured_qpos: np.ndarray, capture_time: np.ndarray, capture_steps: list,
                          start_frame: int, rec, world: int = 0, joints=TRACKED_JOINTS) -> dict:
    """The tracking error without the cadence: the k-th simulated step (start → first stance change, then stance
    change to stance change, before any termination) against the k-th captured step from ``start_frame``
    (``capture_steps``: (side, onset frame, end frame) as :func:`warpgait.convert.steps_from_stance`), each
    captured frame of a step compared with the simulated frame at the same fraction of its step (nearest recorded
    frame). Returns ``{"rms_rad": {joint: RMS [rad]}, "steps": pairs compared, "step_time_ratio": median simulated
    over median captured step duration}``; the time-aligned :func:`joint_tracking_rms` holds this error plus the
    phase drift of a walk whose cadence differs from the capture's."""
    time = rec.time[world]
    bounds = np.concatenate([[0.0], time[stance_changes(rec, world)]])  # (stance changes stop at a termination)
    sim_steps = list(zip(bounds[:-1], bounds[1:]))
    cap_steps = [(a, b) for _, a, b in capture_steps if a >= start_frame]
    pairs = list(zip(cap_steps, sim_steps))
    if not pairs:
        return {"rms_rad": {j: float("nan") for j in joints}, "steps": 0, "step_time_ratio": None}
    cap_idx, sim_idx = [], []
    for (fa, fb), (sa, sb) in pairs:
        frames = np.arange(fa, fb)
        phase = (capture_time[frames] - capture_time[fa]) / (capture_time[fb] - capture_time[fa])
        cap_idx.append(frames)
        sim_idx.append(np.clip(np.searchsorted(time, sa + phase * (sb - sa) - 1e-9), 0, len(time) - 1))
    cap, sim = captured_qpos[np.concatenate(cap_idx)], rec.qpos[world][np.concatenate(sim_idx)]
    out = joint_rms(model, sim, cap, joints)
    ratio = (np.median([sb - sa for _, (sa, sb) in pairs])
             / np.median([capture_time[fb] - capture_time[fa] for (fa, fb), _ in pairs]))
    return {"rms_rad": out, "steps": len(pairs), "step_time_ratio": float(ratio)}


@dataclass
class Calibration:
    """The result of :func:`calibrate_walk`."""

    controller: Controller
    settings: dict
    objective: float
    walks: bool
    tracking_rms_rad: dict
    generations: int
    evaluations: int
    history: list  # per generation: best objective so far
    survived_s: float  # how long the returned candidate walked in its last simulation [s]


def calibrate_walk(model, template: Controller, grid: np.ndarray, template_values: dict, captured_values: dict,
                   step_time: float, start: tuple, captured_qpos: np.ndarray, capture_time: np.ndarray, start_frame: int,
                   options=None, device="cpu", generations: int = 30, popsize: int = 16, sim_seconds: float = 6.0,
                   sigma0: float = 0.25, seed: int = 1, verify_seconds: float | None = None,
                   verify_top: int = 8, max_generations: int | None = None,
                   captured_step_s: float | None = None) -> Calibration:
    """CMA-ES over :data:`SETTINGS` (see the module docstring); ``start`` = (qpos, qvel, stance side) of the walk's
    initial state, whose velocities the ``initial_velocity`` setting scales. One engine batch per generation.

    ``generations`` generations are run; when no candidate has walked ``sim_seconds`` by then, the same search goes
    on, up to ``max_generations`` (default: no more), until one does; after ``3 × generations`` only as long as its
    best candidate walked longer within the last ``generations`` generations (pathological captures whose walking
    settings are rare: measured, a lurch file the 20-generation search missed walks after more).
    ``captured_step_s``: the capture's step time [s], for the objective's :data:`STEP_TIME_WEIGHT` term.

    A walk that survives the search's ``sim_seconds`` can still fall later. With ``verify_seconds``, the
    ``verify_top`` best distinct walking candidates of the whole search walk that long in one more batch, and the
    best-tracking one that does not fall is returned (none: the one that walked longest, ``walks`` False)."""
    import cma

    from .engine import Engine

    q0, v0, side = start
    x0 = unit_from_settings({})
    es = cma.CMAEvolutionStrategy(x0, sigma0, {"bounds": [0.0, 1.0], "popsize": popsize, "seed": seed,
                                               "verbose": -9, "maxiter": max(generations, max_generations or 0)})
    history = []

    def run(units: list, seconds: float = sim_seconds):
        settings = [settings_from_unit(u) for u in units]
        ctrls = [apply_settings(template, s, grid, template_values, captured_values, step_time) for s in settings]
        eng = Engine(model, options, device=device, worlds=len(ctrls), controller=ctrls)
        eng.reset(np.repeat(q0[None], len(ctrls), 0), np.array([v0 * s["initial_velocity"] for s in settings]))
        eng.set_controller_state(stance=side, phase=0.0)
        rec = eng.simulate(seconds, record_dt=1 / 240)
        scores, tracks = [], []
        for w in range(len(ctrls)):
            term = np.nonzero(rec.terminated[w])[0]
            track = joint_tracking_rms(model, captured_qpos, capture_time, start_frame, rec, w)
            if len(term):
                scores.append(10.0 + 10.0 * (1.0 - rec.time[w][term[0]] / seconds))
            else:  # steps must end at the swing foot's contact, not by the clock (the converter's rule)
                score = clock_penalized(model, rec, w, float(np.mean(list(track.values()))))
                if STEP_TIME_WEIGHT and captured_step_s:
                    sim_step = median_step_time(rec, w)
                    score += STEP_TIME_WEIGHT * (1.0 if sim_step is None else
                                                 min(abs(sim_step / captured_step_s - 1.0), 1.0))
                scores.append(score)
            tracks.append(track)
        return scores, ctrls, tracks

    def survived(score: float, seconds: float) -> float:
        return seconds if score < 10.0 else seconds * (2.0 - score / 10.0)

    # the template's own settings first: the search reports an improvement over them or keeps them
    scores, ctrls, tracks = run([x0])
    evaluations = 1
    best = (scores[0], x0, ctrls[0], tracks[0])
    archive = {tuple(x0): scores[0]}  # every distinct candidate → its score
    while not es.stop():
        xs = es.ask()
        scores, ctrls, tracks = run(xs)
        evaluations += len(xs)
        es.tell(xs, scores)
        for sc, x in zip(scores, xs):
            archive[tuple(np.asarray(x))] = min(sc, archive.get(tuple(np.asarray(x)), np.inf))
        k = int(np.argmin(scores))
        if scores[k] < best[0]:
            best = (scores[k], np.asarray(xs[k]), ctrls[k], tracks[k])
        history.append(float(best[0]))
        if len(history) >= generations and best[0] < 10.0:  # the budget is spent and a candidate walks
            break
        # past three budgets without a walker: go on only while the search still walks longer (its best improved
        # within the last ``generations`` generations)
        if len(history) >= 3 * generations and history[-1] >= history[-1 - generations]:
            break
    objective, x, ctrl, track = best
    walks, seconds = bool(objective < 10.0), survived(objective, sim_seconds)
    if verify_seconds and verify_seconds > sim_seconds and walks:
        top = sorted((x for x, sc in archive.items() if sc < 10.0), key=archive.get)
        xs = [np.array(x) for x in top[:verify_top]]
        scores, ctrls, tracks = run(xs, verify_seconds)
        evaluations += len(xs)
        k = int(np.argmin(scores))
        objective, x, ctrl, track, walks = scores[k], xs[k], ctrls[k], tracks[k], bool(scores[k] < 10.0)
        seconds = survived(objective, verify_seconds)
    return Calibration(ctrl, settings_from_unit(x), float(objective), walks, track, len(history), evaluations,
                       history, float(seconds))


__all__ = ["ASSIST_AT_FULL_BLEND", "SETTINGS", "SETTING_NAMES", "TRACKED_JOINTS", "Calibration", "apply_settings",
           "calibrate_walk", "clock_penalized", "joint_tracking_axis_rms", "joint_tracking_axis_stats",
           "joint_tracking_rms",
           "time_aligned_frames", "median_step_time", "settings_from_unit", "stance_changes",
           "step_aligned_tracking", "unit_from_settings"]
