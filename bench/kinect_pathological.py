"""Real Kinect v2 captures through `warpgait capture`'s pipeline: does each converted controller walk, and how closely
does it track the captured joint angles?

Units: every file of the Kinect v2 pathological-gait sample (shared/data/kinect2-pathological: one subject, 6 gaits
× 2 walks × 6 sensors = 72 files) alone, and each of its 12 walks fused from its six sensors
(:func:`warpgait.capture.fusion.fuse_captures`). Each runs what `warpgait capture FILE[,FILE…] --height 1.70
--mass 65` runs, with its defaults (resampling 1/24 s, male de Leva table, automatic stance, the walk calibration,
6 iterative-learning iterations): read (→ fuse) → clean → calibrate → personal model → stance → conversion →
simulation of the personal model with the converted controller for the capture's duration + 10 s. A unit "walks"
when the conversion succeeds and the simulated walk is not terminated (fall, body contact) within that time;
``walks_capture_duration`` is the same over the capture's duration only. ``tracking_rms_rad``: per joint, the
time-aligned RMS difference between simulated and captured joint angles over the capture from the start frame
(:func:`warpgait.walk_calibration.joint_tracking_rms`), the captured ones by IK and the noise-adaptive filter
(``warpgait.convert.TRACKING_REFERENCE``; rows before 2026-12-20 against the segment-wise 2 Hz angles, which
``tracking_rms_rad_segments_lowpass`` keeps); ``tracking_rms_rad_step_aligned`` the same step by step, without the
phase drift of a different cadence, with ``step_time_ratio`` (:func:`warpgait.walk_calibration.
step_aligned_tracking`); ``covered_fraction``: the share of the capture from the walk's start to its end, and
``calibrated_start_time_s`` the onset the controller was calibrated from when it starts earlier;
``tracking_rms_rad_by_angle`` the time-aligned RMS angle by angle (a hip's flexion, adduction and axial rotation, a
knee's flexion, an ankle's flexion and inversion: :func:`warpgait.walk_calibration.joint_tracking_axis_rms`), whose
flexion angles the table's sagittal column summarizes, and ``tracking_bias_rad_by_angle`` each angle's mean
difference, simulated − captured (:func:`warpgait.walk_calibration.joint_tracking_axis_stats`; the table's offset
column: a walk whose knees bend more throughout than the capture's reads positive there);
``tracking_rms_rad_still_pose`` the baseline, the same RMS for the best single pose held still
(:func:`warpgait.capture.agreement.still_pose_rms`): a walk above it follows the capture's motion no better than
standing still (``--add-still-pose`` adds it to rows computed before it existed). Writes
bench/results/kinect_pathological.json (per unit, rewritten after each, so a rerun resumes) and
kinect_pathological.md (the table the README cites).

    python bench/kinect_pathological.py [--data DIR] [--jobs N] [--out FILE] [--only normal,lurch] [--no-fused]
                                        [--add-still-pose]
"""

from __future__ import annotations

import argparse
import functools
import glob
import json
import os
import platform
import re
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.join(HERE, "..", "..", "shared", "data", "kinect2-pathological")
HEIGHT, MASS, EXTRA_S, ITERATIONS, RESAMPLE_DT = 1.70, 65.0, 10.0, 6, 1 / 24


def run_file(path, calibration_generations: int = 20) -> dict:
    """One unit: a file, or a list of files of one walk (fused); ``calibration_generations`` as ``convert``'s."""
    from warpgait import Engine, SimOptions
    from warpgait.convert import convert
    from warpgait.errors import WarpgaitError
    from warpgait.gait import walk_summary
    from warpgait.prepare import prepare_capture

    files = path if isinstance(path, list) else [path]
    name = os.path.basename(files[0]) if len(files) == 1 else os.path.basename(os.path.dirname(files[0])) + " (fused)"
    gait = re.sub(r"\d+$", "", os.path.basename(os.path.dirname(files[0])).split("_", 1)[1])
    row = {"file": name, "gait": gait, "fused": len(files) > 1}
    t0 = time.perf_counter()
    try:
        prepared = prepare_capture(files if len(files) > 1 else files[0], HEIGHT, MASS, "male", dt=RESAMPLE_DT,
                                   min_contacts=0)
        calibrated, model = prepared.calibrated, prepared.model
        fl = prepared.report.get("foot_landmark")
        if fl is not None:
            row["foot_landmark"] = {"used": fl["used"], "pitch_deg": round(fl.get("pitch_deg", float("nan")), 1),
                                    "offset_m": [round(x, 4) for x in fl.get("offset_m", [])]}
        if prepared.fusion:
            fu = prepared.fusion
            row["fusion"] = {"sensors": len(fu["inputs"]), "duration_s": fu["duration_s"],
                             "noise_before_median_m": fu["noise_before_median_m"],
                             "noise_after_median_m": fu["noise_after_median_m"]}
        controller, q0, v0, conv = convert(calibrated, model, prepared.stance, iterations=ITERATIONS,
                                           calibration_generations=calibration_generations)
    except WarpgaitError as e:  # CaptureError included: too few steps, too short
        row.update(converted=False, error=str(e).replace(os.path.dirname(files[0]) + os.sep, ""), walks=False,
                   walks_capture_duration=False, wall_s=round(time.perf_counter() - t0, 1))
        return row
    duration = float(calibrated.time[-1])
    eng = Engine(model, SimOptions(), controller=controller)
    eng.reset(q0, v0)
    eng.set_controller_state(stance=conv["start_stance"], phase=0.0)
    s = walk_summary(eng.simulate(duration + EXTRA_S, record_dt=RESAMPLE_DT))
    t_end = s["termination_time_s"]
    track = conv["tracking_rms_rad"]
    row.update(converted=True, capture_s=round(duration, 3), steps_found=conv["steps"], rescued=conv["rescued"],
               walks_capture_only=conv["walks_capture_only"],
               start_time_s=round(conv["start_time_s"], 3),
               calibrated_start_time_s=conv.get("calibrated_start_time_s"),
               covered_fraction=round((duration - conv["start_time_s"]) / (duration - float(calibrated.time[0])), 3),
               terminated=s["terminated"], termination_reason=s["termination_reason"],
               termination_time_s=None if t_end is None else round(float(t_end), 3),
               walks=not s["terminated"],
               walks_capture_duration=not s["terminated"] or float(t_end) >= duration,
               tracking_rms_rad={k: round(v, 4) for k, v in track.items()},
               tracking_rms_mean_rad=round(float(np.mean(list(track.values()))), 4),
               tracking_reference=conv.get("tracking_reference"),
               tracking_rms_rad_segments_lowpass={k: round(v, 4) for k, v in
                                                   conv.get("tracking_rms_rad_segments_lowpass", {}).items()},
               tracking_rms_rad_step_aligned={k: round(v, 4) for k, v in
                                              conv["tracking_step_aligned"]["rms_rad"].items()},
               tracking_rms_rad_by_angle={j: {k: round(v, 4) for k, v in a.items()}
                                          for j, a in conv["tracking_rms_rad_by_angle"].items()},
               tracking_bias_rad_by_angle={j: {k: round(v, 4) for k, v in a.items()}
                                           for j, a in conv["tracking_bias_rad_by_angle"].items()},
               tracking_rms_rad_still_pose={k: round(v, 4) for k, v in conv["tracking_rms_rad_still_pose"].items()},
               tracking_rms_rad_still_pose_by_angle={j: {k: round(v, 4) for k, v in a.items()} for j, a in
                                                     conv["tracking_rms_rad_still_pose_by_angle"].items()},
               aligned_steps=conv["tracking_step_aligned"]["steps"],
               step_time_ratio=conv["tracking_step_aligned"]["step_time_ratio"] and
               round(conv["tracking_step_aligned"]["step_time_ratio"], 3),
               calibration=conv["calibration"] and {k: round(v, 4) for k, v in conv["calibration"]["settings"].items()},
               wall_s=round(time.perf_counter() - t0, 1))
    return row


def still_pose_baseline(unit, start_time_s: float) -> tuple:
    """A converted unit's still-pose baselines, per joint and angle by angle
    (:func:`warpgait.capture.agreement.still_pose_baseline` of the conversion's reference angles from its start
    frame), from the capture alone: what ``run_file`` records since
    they were added, for the rows computed before (the capture pipeline unchanged since then)."""
    from warpgait.capture.agreement import still_pose_baseline
    from warpgait.capture.motion import capture_qpos
    from warpgait.prepare import prepare_capture

    prepared = prepare_capture(unit, HEIGHT, MASS, "male", dt=RESAMPLE_DT, min_contacts=0)
    cal, model = prepared.calibrated, prepared.model
    reference = capture_qpos(cal, model, cutoff=None, ik=True, denoise=True)
    first = int(np.argmin(np.abs(cal.time - start_time_s)))
    if abs(cal.time[first] - start_time_s) > 1e-3:
        raise ValueError(f"{unit_name(unit)}: no frame at its start time {start_time_s} s")
    per_joint, by_angle = still_pose_baseline(model, reference[first:])
    return ({k: round(v, 4) for k, v in per_joint.items()},
            {j: {k: round(v, 4) for k, v in a.items()} for j, a in by_angle.items()})


def units(data: str, only=None, fused: bool = True) -> list:
    walks = sorted(d for d in glob.glob(os.path.join(data, "*")) if os.path.isdir(d))
    if only:
        walks = [d for d in walks if any(g in os.path.basename(d) for g in only)]
    out = [f for d in walks for f in sorted(glob.glob(os.path.join(d, "*.csv")))]
    if fused:
        out += [sorted(glob.glob(os.path.join(d, "*.csv"))) for d in walks]
    return [u for u in out if u]


def unit_name(u) -> str:
    return os.path.basename(u) if isinstance(u, str) else os.path.basename(os.path.dirname(u[0])) + " (fused)"


def gait_key(r: dict) -> str:
    """A row's gait and kind: ``normal``, ``fused lurch``, …"""
    return ("fused " if r["fused"] else "") + r["gait"]


def group_key(r: dict) -> str:
    """A row's group, as the README's table counts them: normal files, abnormal-gait files, fused walks."""
    return "fused walks" if r["fused"] else "normal files" if r["gait"] == "normal" else "abnormal-gait files"


def summarize(rows: list, key=gait_key) -> dict:
    """Per ``key`` (default: gait and kind, single file / fused): counts and the tracking RMS of hips, knees and
    ankles."""
    out = {}
    for r in rows:
        g = out.setdefault(key(r),
                           {"units": 0, "converted": 0, "walks": 0, "walks_capture_duration": 0, "rescued": 0,
                            "not_converted": {}, "_track": [], "_low": [], "_covered": [], "_aligned": [],
                            "_ratio": [], "_flexion": [], "_bias": [], "_still": [], "_still_flexion": [],
                            "_beats": []})
        g["units"] += 1
        for k in ("converted", "walks", "walks_capture_duration", "rescued"):
            g[k] += bool(r.get(k))
        if not r["converted"]:
            why = ("too few steps" if "step(s); need at least" in r["error"] else
                   "no walking controller found" if "no controller found that walks" in r["error"] else "other")
            g["not_converted"][why] = g["not_converted"].get(why, 0) + 1
        if r.get("converted"):
            g["_covered"].append(r.get("covered_fraction"))
        if r.get("walks_capture_duration"):
            # rows from before the tracking reference changed (2026-12-20) have only the segment-wise 2 Hz one
            new = bool(r.get("tracking_reference"))
            g["_track"].append(r["tracking_rms_rad"] if new else None)
            g["_low"].append(r["tracking_rms_rad_segments_lowpass"] if new else r["tracking_rms_rad"])
            g["_aligned"].append(r.get("tracking_rms_rad_step_aligned"))
            g["_ratio"].append(r.get("step_time_ratio"))
            by = r.get("tracking_rms_rad_by_angle")  # rows since 2026-12-24 (second session)
            g["_flexion"].append({j: a["flexion"] for j, a in by.items()} if by else None)
            bias = r.get("tracking_bias_rad_by_angle")  # rows since 2026-12-24 (third session)
            g["_bias"].append({j: a["flexion"] for j, a in bias.items()} if bias else None)
            still = r.get("tracking_rms_rad_still_pose")  # rows since 2026-12-25
            g["_still"].append(still)
            still_by = r.get("tracking_rms_rad_still_pose_by_angle")
            g["_still_flexion"].append({j: a["flexion"] for j, a in still_by.items()} if still_by else None)
            g["_beats"].append(None if not (still and new) else
                               bool(np.mean(list(r["tracking_rms_rad"].values())) < np.mean(list(still.values()))))

    def medians(tr):
        tr = [t for t in tr if t]
        return {j: round(float(np.median([t[f"{j}_l"] for t in tr] + [t[f"{j}_r"] for t in tr])), 3)
                for j in ("hip", "knee", "ankle")} if tr else None

    for g in out.values():
        track = g.pop("_track")  # against the reference: only where every row of the group has it
        g["tracking_rms_median_rad"] = medians(track) if all(track) else None
        g["tracking_rms_segments_lowpass_median_rad"] = medians(g.pop("_low"))
        aligned, ratio = g.pop("_aligned"), g.pop("_ratio")  # rows since 2026-12-24
        g["tracking_rms_step_aligned_median_rad"] = medians(aligned) if all(aligned) else None
        flexion = g.pop("_flexion")
        g["tracking_rms_flexion_median_rad"] = medians(flexion) if flexion and all(flexion) else None
        bias = g.pop("_bias")  # the flexion angles' mean offset, simulated − captured (signed; median)
        g["tracking_bias_flexion_median_rad"] = medians(bias) if bias and all(bias) else None
        g["step_time_ratio_median"] = (round(float(np.median(ratio)), 2) if ratio and None not in ratio else None)
        still, beats = g.pop("_still"), g.pop("_beats")  # the baseline: the best single pose held still
        g["still_pose_rms_median_rad"] = medians(still) if still and all(still) else None
        still_flexion = g.pop("_still_flexion")
        g["still_pose_rms_flexion_median_rad"] = (medians(still_flexion) if still_flexion and all(still_flexion)
                                                  else None)
        g["walks_closer_than_still_pose"] = sum(beats) if beats and None not in beats else None
        covered = g.pop("_covered")  # the share of the capture the walk starts before the end of (rows since 2026-12-24)
        g["covered_fraction_median"] = (round(float(np.median(covered)), 2) if covered and None not in covered
                                        else None)
    return out


def markdown(out: dict) -> str:
    return ("# Kinect v2 pathological gaits through `warpgait capture` (bench/kinect_pathological.py)\n\n"
            f"{out['what']}. Commit {out['commit']}; {out['wall_s']:.0f} s on {out['machine']}.\n\n"
            + (f"{out['note']}\n\n" if out.get("note") else "")
            + summary_table(out["summary"], "gait")
            + ("\n\nBy group (the README's rows):\n\n" + summary_table(out["groups"], "group")
               if out.get("groups") else "") + "\n")


def summary_table(summary: dict, first: str) -> str:
    """The Markdown table of a :func:`summarize` result, its first column named ``first``."""
    head = (f"| {first} | units | converted | walks capture + 10 s | walks the capture | rescued (template fell) | "
            "tracking RMS hip / knee / ankle [rad] (median) | the same against the segment-wise 2 Hz angles | "
            "step by step (no phase drift) | flexion angles only (sagittal; median) | "
            "flexion offset, simulated − captured (median) | simulated / captured step time (median) | "
            "capture walked from the onset (median share) | a still pose (baseline; median) | "
            "walks closer than their still pose (mean of the six) | not converted |\n" + "|---" * 16 + "|")
    lines = [head]
    for gait, g in sorted(summary.items(), key=lambda kv: (kv[0].startswith("fused"), kv[0])):
        t, low = g["tracking_rms_median_rad"], g["tracking_rms_segments_lowpass_median_rad"]
        al = g.get("tracking_rms_step_aligned_median_rad")
        fx = g.get("tracking_rms_flexion_median_rad")
        fb = g.get("tracking_bias_flexion_median_rad")
        sp = g.get("still_pose_rms_median_rad")
        sf = g.get("still_pose_rms_flexion_median_rad")
        lines.append(f"| {gait} | {g['units']} | {g['converted']} | {g['walks']} | {g['walks_capture_duration']} | "
                     f"{g['rescued']} | " + (f"{t['hip']:.2f} / {t['knee']:.2f} / {t['ankle']:.2f}" if t else "–")
                     + " | " + (f"{low['hip']:.2f} / {low['knee']:.2f} / {low['ankle']:.2f}" if low else "–")
                     + " | " + (f"{al['hip']:.2f} / {al['knee']:.2f} / {al['ankle']:.2f}" if al else "–")
                     + " | " + (f"{fx['hip']:.2f} / {fx['knee']:.2f} / {fx['ankle']:.2f}" if fx else "–")
                     + " | " + (f"{fb['hip']:+.2f} / {fb['knee']:+.2f} / {fb['ankle']:+.2f}" if fb else "–")
                     + " | " + (f"{g['step_time_ratio_median']:.2f}" if g.get("step_time_ratio_median") is not None
                                else "–")
                     + " | " + (f"{g['covered_fraction_median']:.2f}" if g.get("covered_fraction_median") is not None
                                else "–")
                     + " | " + (f"{sp['hip']:.2f} / {sp['knee']:.2f} / {sp['ankle']:.2f}" if sp else "–")
                     + (f" (flexion {sf['hip']:.2f} / {sf['knee']:.2f} / {sf['ankle']:.2f})" if sf else "")
                     + " | " + (f"{g['walks_closer_than_still_pose']} / {g['walks_capture_duration']}"
                                if g.get("walks_closer_than_still_pose") is not None else "–")
                     + " | " + (", ".join(f"{k}: {v}" for k, v in g["not_converted"].items()) or "–") + " |")
    return "\n".join(lines)


def _set_speed_control(speed) -> None:
    """A worker's conversion setting (``--speed-control``)."""
    import warpgait.convert

    warpgait.convert.SPEED_CONTROL = speed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=DEFAULT_DATA, help="the kinect2-pathological folder")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (one file each)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "kinect_pathological.json"))
    ap.add_argument("--only", help="comma-separated gait names (folder name parts) to run")
    ap.add_argument("--no-fused", action="store_true", help="single files only")
    ap.add_argument("--calibration-generations", type=int, default=20,
                    help="the walk calibration's generations (0: the conversion without it, for comparison)")
    ap.add_argument("--speed-control", metavar="GAIN,FORCE",
                    help="convert with the speed control toward the capture's speed (warpgait.convert.SPEED_CONTROL: "
                         "gain [1/s], force clamp [N]; an experiment, off by default)")
    ap.add_argument("--add-still-pose", action="store_true",
                    help="add the still-pose baseline to the results file's converted rows that lack it (from "
                         "their captures and start frames; no conversion), then rewrite the table")
    args = ap.parse_args(argv)
    todo = units(args.data, args.only.split(",") if args.only else None, not args.no_fused)
    if not todo:
        print(f"no *.csv files under {args.data}", file=sys.stderr)
        return 2
    previous, note = {}, None
    if os.path.exists(args.out):
        before = json.load(open(args.out))
        previous, note = {r["file"]: r for r in before.get("files", [])}, before.get("note")
    t0 = time.perf_counter()
    rows = [previous[unit_name(u)] for u in todo if unit_name(u) in previous]
    wall0 = sum(r["wall_s"] for r in rows)
    if args.add_still_pose:
        missing = [(u, previous[unit_name(u)]) for u in todo if unit_name(u) in previous
                   and previous[unit_name(u)].get("converted") and "tracking_rms_rad_still_pose_by_angle" not in
                   previous[unit_name(u)]]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for (u, row), base in zip(missing, pool.map(still_pose_baseline, [u for u, _ in missing],
                                                        [r["start_time_s"] for _, r in missing])):
                row["tracking_rms_rad_still_pose"], row["tracking_rms_rad_still_pose_by_angle"] = base
                print(unit_name(u), base[0], flush=True)
        todo = [u for u in todo if unit_name(u) in previous]  # nothing is converted in this mode
        if missing:
            head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                                  text=True).stdout.strip()
            note = ((note + " ") if note else "") + (
                f"The still-pose baseline of {len(missing)} rows was added at {head} from their captures and start "
                "frames, without converting them again (--add-still-pose).")
    speed = None
    if args.speed_control:
        try:
            gain, force = (float(x) for x in args.speed_control.split(","))
        except ValueError:
            ap.error(f"--speed-control: expected GAIN,FORCE (two numbers), got {args.speed_control!r}")
        speed = {"gain": gain, "max_force": force}
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=_set_speed_control, initargs=(speed,)) as pool:
        for row in pool.map(functools.partial(run_file, calibration_generations=args.calibration_generations),
                            [u for u in todo if unit_name(u) not in previous]):
            rows.append(row)
            print(json.dumps(row), flush=True)
            write(args.out, rows, args, wall0 + time.perf_counter() - t0, note)
    out = write(args.out, rows, args, wall0 + time.perf_counter() - t0, note)
    with open(os.path.splitext(args.out)[0] + ".md", "w") as f:
        f.write(markdown(out))
    print(markdown(out))
    return 0


def write(path: str, rows: list, args, wall: float, note: str | None = None) -> dict:
    """The results file (atomically), summary included, and the resumed file's ``note`` (a free-text line, e.g.
    which rows an earlier commit computed); returns its content."""
    from warpgait.runfolder import atomic_write_json

    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=HERE, capture_output=True, text=True).stdout
        except OSError:
            return ""
    import warp

    single = [r for r in rows if not r["fused"]]
    abnormal = [r for r in single if r["gait"] != "normal"]
    out = {
        "bench": "kinect_pathological",
        "what": "warpgait capture's pipeline and defaults on every file and on every walk fused from its six sensors; "
                "walks = converted and not terminated within the capture's duration + 10 s",
        "height_m": HEIGHT, "mass_kg": MASS, "extra_seconds": EXTRA_S, "iterations": ITERATIONS,
        "calibration_generations": args.calibration_generations,
        **({"speed_control": args.speed_control} if getattr(args, "speed_control", None) else {}),
        "resample_dt": RESAMPLE_DT, "data": os.path.relpath(os.path.abspath(args.data), os.path.join(HERE, "..")),
        "commit": git("rev-parse", "HEAD").strip() or None,
        "modified_tracked_files": [line[3:] for line in git("status", "--porcelain", "--untracked-files=no").splitlines()
                                   if line],
        "python": platform.python_version(), "warp": warp.__version__, "machine": platform.machine(),
        "cpu_count": os.cpu_count(), "wall_s": round(wall, 1), **({"note": note} if note else {}),
        "totals": {"abnormal_files": len(abnormal), "abnormal_walks_capture_duration":
                   sum(r["walks_capture_duration"] for r in abnormal),
                   "abnormal_walks": sum(r["walks"] for r in abnormal)},
        "summary": summarize(rows),
        "groups": summarize(rows, group_key),
        "files": rows,
    }
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    atomic_write_json(path, out)
    return out


if __name__ == "__main__":
    sys.exit(main())
