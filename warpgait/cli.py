"""The ``warpgait`` command line. Every command writes into a run folder (default a new folder under
``usd_out/``) with a machine-readable ``summary.json``. Bad input gives one line naming the option or field
and exit code 2."""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from .arguments import OneLineParser as _Parser
from .arguments import (as_float_list, merge_dicts, parse_add_mass, parse_grf, parse_seconds_list, parse_weighed,
                        record_substeps)
from .errors import OptionError, WarpgaitError


def _add_model_args(p):
    p.add_argument("--model", default="standard",
                   help="model JSON file, or 'standard' for the standard human built from --height/--mass/--sex "
                        "(default: standard)")
    p.add_argument("--height", type=float, default=1.75, help="standard model height [m] (default 1.75)")
    p.add_argument("--mass", type=float, default=70.0, help="standard model body mass [kg] (default 70)")
    p.add_argument("--sex", choices=("male", "female"), default="male",
                   help="de Leva table of the standard model (default male)")
    p.add_argument("--add-mass", action="append", default=[], metavar="BODY=KG[@X,Y,Z]",
                   help="rigidly add a point mass KG to BODY at body-frame position X,Y,Z [m] (default: the "
                        "body's COM); repeatable")


def _load_model(args):
    from .model import Model
    from .standard import standard_human

    if args.model == "standard":
        model = standard_human(args.height, args.mass, args.sex)
    else:
        model = Model.load_json(args.model)
    for spec in args.add_mass:
        body, kg, pos = parse_add_mass(spec)
        if body not in model.body_names:
            raise OptionError(f"--add-mass: unknown body {body!r} (bodies: {', '.join(model.body_names)})")
        model = model.with_added_mass(body, kg, pos)
    return model.in_dfs_order()


def _package_versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for name in ("warpgait", "warp-lang", "numpy", "scipy", "usd-core", "cma", "mujoco"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return out


def _options(args) -> dict:
    """The parsed options as JSON-friendly values."""
    return {k: v for k, v in vars(args).items() if not callable(v)}


def _write_summary(run_dir: Path, summary: dict) -> Path:
    from .runfolder import atomic_write_json, mark_done

    summary.setdefault("versions", _package_versions())
    path = atomic_write_json(run_dir / "summary.json", summary)
    mark_done(run_dir, summary.get("command", "run"))
    return path


# ---- export-model ------------------------------------------------------------------------------------

def cmd_export_model(args) -> int:
    from .export.mjcf import export_mjcf
    from .export.usd import export_model_usd
    from .runfolder import new_run_folder

    t0 = time.perf_counter()
    model = _load_model(args)
    run = new_run_folder("export-model", args.out)
    files = {"model_json": run / "model.json", "mjcf": run / "model.xml", "usd": run / "model.usda"}
    model.save_json(files["model_json"])
    export_mjcf(model, files["mjcf"])
    export_model_usd(model, files["usd"])
    _write_summary(run, {
        "command": "export-model", "options": _options(args), "model": model.name, "bodies": model.body_names,
        "total_mass_kg": model.total_mass, "nq": model.nq, "nv": model.nv,
        "outputs": {k: str(v) for k, v in files.items()}, "wall_time_s": time.perf_counter() - t0})
    print(f"wrote {run}/ (model.json, model.xml, model.usda, summary.json)")
    return 0


# ---- simulate ----------------------------------------------------------------------------------------

def _initial_state(args, model):
    from .standard import standing_qpos

    if args.init is None:
        return standing_qpos(model), np.zeros(model.nv)
    path = Path(args.init)
    import zipfile
    import zlib

    try:
        with np.load(path, allow_pickle=False) as z:
            if "qpos" not in z.files:
                raise OptionError(f"--init {path}: no array 'qpos' in the file")
            qpos = np.asarray(z["qpos"], float)
            qvel = np.asarray(z["qvel"], float) if "qvel" in z.files else None
    except AttributeError:  # np.load gave a plain .npy array, which has no context manager
        raise OptionError(f"--init {path}: a .npy array, not an NPZ archive with 'qpos' (and 'qvel')") from None
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile, zlib.error) as e:
        raise OptionError(f"--init {path}: cannot read NPZ ({type(e).__name__}: {e})") from None
    def pick(a):  # (n,) as is; (F, n): first frame; (W, F, n) recording: world 0, last frame
        return a if a.ndim == 1 else a[0] if a.ndim == 2 else a[0, -1]

    qpos = pick(qpos)
    qvel = np.zeros(model.nv) if qvel is None else pick(qvel)
    if qpos.shape != (model.nq,):
        raise OptionError(f"--init {path}: qpos has {qpos.shape[-1]} entries, the model needs nq = {model.nq}")
    if qvel.shape != (model.nv,):
        raise OptionError(f"--init {path}: qvel has {qvel.shape[-1]} entries, the model needs nv = {model.nv}")
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
        raise OptionError(f"--init {path}: qpos/qvel hold non-finite values")
    return qpos, qvel


def _population(model, n: int, vary: float, seed: int) -> list:
    from .model import mass_varied_population

    if not (1 <= n <= 1_000_000):
        raise OptionError(f"--population: must be in 1–1,000,000 worlds, got {n}")
    if not (0 <= vary < 1):
        raise OptionError(f"--vary-mass: must be in [0, 1), got {vary}")
    return mass_varied_population(model, n, vary, seed)


def cmd_simulate(args) -> int:
    from .engine import Engine, Push, SimOptions
    from .export.mjcf import export_mjcf
    from .export.usd import export_motion_usd
    from .gait import walk_summary
    from .runfolder import check_out_folder, new_run_folder

    t0 = time.perf_counter()
    model = _load_model(args)
    if not (args.seconds >= 0 and math.isfinite(args.seconds)):
        raise OptionError(f"--seconds: must be >= 0, got {args.seconds}")
    if not (0 < args.dt <= 0.05):
        raise OptionError(f"--dt: must be in (0, 0.05] s, got {args.dt}")
    if not (args.friction >= 0 and math.isfinite(args.friction)):
        raise OptionError(f"--friction: must be a finite number >= 0, got {args.friction}")
    gravity = as_float_list(args.gravity, 3, "--gravity")
    opts = SimOptions(dt=args.dt, gravity=tuple(gravity), ground=not args.no_ground, friction=args.friction,
                      integrator=args.integrator)
    pd = None
    if args.pd_hold is not None:
        kp, kd = as_float_list(args.pd_hold, 2, "--pd-hold")
        if kp < 0 or kd < 0:
            raise OptionError(f"--pd-hold: gains must be >= 0, got {args.pd_hold!r}")
        pd = {"kp": kp, "kd": kd}
    pushes = [Push.parse(p) for p in args.push]
    for p in pushes:
        if p.body not in model.body_names:
            raise OptionError(f"--push: unknown body {p.body!r} (bodies: {', '.join(model.body_names)})")
    opts.validate()
    record_substeps(args.record_dt, args.dt)
    if args.record_dt > args.seconds > 0:
        raise OptionError(f"--record-dt: {args.record_dt} s is longer than --seconds ({args.seconds} s): nothing "
                          "would be recorded after the first frame")
    check_out_folder(args.out)
    from .pipeline import load_controller

    controller = load_controller(args.controller) if args.controller else None
    if controller is not None:
        from .simbicon import required_joints

        controller.validate(joint_names=model.joint_names, source=args.controller)
        required_joints(model)
    models = _population(model, args.population, args.vary_mass, args.seed)
    if args.init is not None:
        qpos, qvel = _initial_state(args, model)
        init_source = args.init
    elif controller is not None:
        from .walks import walk_initial_state

        qpos, qvel = walk_initial_state(model, controller, options=opts)
        init_source = "mid-stride state on the controller's limit cycle (walks.walk_initial_state)"
    else:
        qpos, qvel = _initial_state(args, model)
        init_source = "zero pose standing on the ground"
    engine = Engine(models, opts, device=args.device, controller=controller)
    engine.reset(qpos, qvel)
    if pd is not None:
        engine.set_pd(pd["kp"], pd["kd"])
    run = new_run_folder("simulate", args.out)
    t_sim = time.perf_counter()
    rec = engine.simulate(args.seconds, args.record_dt, pushes=pushes)
    sim_wall = time.perf_counter() - t_sim
    files = {"recording": run / "recording.npz", "motion_usd": run / "motion.usda", "model_json": run / "model.json",
             "mjcf": run / "model.xml"}
    rec.save_npz(files["recording"])
    export_motion_usd(model, rec, files["motion_usd"], models=models)
    if len(models) > 1:
        files["population_usd"] = run / "population.usda"
        export_motion_usd(model, rec, files["population_usd"], world=list(range(min(len(models), 16))),
                          models=models)
    model.save_json(files["model_json"])
    export_mjcf(model, files["mjcf"], dt=args.dt, gravity=gravity, friction=args.friction,
                ground=not args.no_ground)
    if controller is not None:
        files["controller"] = run / "controller.json"
        controller.save(files["controller"])
    pelvis_y = rec.qpos[:, :, 1]
    finite = bool(np.all(np.isfinite(rec.qpos)))
    summary = {
        "command": "simulate", "options": _options(args),
        "resolved": {"sim": opts.to_dict(), "pd_hold": pd, "device": str(engine.device), "initial_state": init_source,
                     "controller": controller.name if controller else None,
                     "pushes": [vars(p) for p in pushes]},
        "model": model.name, "total_mass_kg": model.total_mass, "worlds": len(models), "frames": rec.num_frames,
        "simulated_s": float(rec.time[0, -1]), "finite": finite,
        "pelvis_height_m": {"start": float(pelvis_y[0, 0]), "end": float(pelvis_y[0, -1]),
                            "min": float(np.nanmin(pelvis_y[0]))},
        "max_contact_depth_m": float(np.nanmax(rec.contact_depth)) if rec.contact_depth.size else 0.0,
        "outputs": {k: str(v) for k, v in files.items()},
        "sim_wall_time_s": sim_wall, "wall_time_s": time.perf_counter() - t0,
    }
    if controller is not None:
        per_world = [dict(walk_summary(rec, world=w), mass_kg=m.total_mass) for w, m in enumerate(models)]
        summary["per_world"] = per_world
        summary["terminated_worlds"] = sum(1 for p in per_world if p["terminated"])
    _write_summary(run, summary)
    line = f"simulated {summary['simulated_s']:.3f} s of {len(models)} world(s) of {model.name} in {sim_wall:.2f} s wall"
    if controller is not None:
        w0 = summary["per_world"][0]
        line += (f"; world 0 walked {w0['distance_m']:.2f} m at {w0['mean_speed_m_s']:.2f} m/s, {w0['steps']} steps"
                 + (f", terminated ({w0['termination_reason']}) at {w0['termination_time_s']:.2f} s"
                    if w0["terminated"] else "") + f"; {summary['terminated_worlds']} of {len(models)} terminated")
    else:
        line += f"; pelvis height {pelvis_y[0, 0]:.3f} → {pelvis_y[0, -1]:.3f} m"
    print(line + f"; wrote {run}/")
    return 0 if finite else 1


# ---- capture -----------------------------------------------------------------------------------------

def capture_files(values) -> list:
    """The capture files of a command-line value or list of values: each value one file, or several joined by
    commas (several sensors of one walk, fused: :mod:`warpgait.capture.fusion`); a value naming an existing file is
    taken whole even if it holds a comma."""
    values = [values] if isinstance(values, (str, Path)) else list(values)
    out = []
    for v in values:
        v = str(v)
        if Path(v).is_file() or "," not in v:
            out.append(v)
            continue
        parts = [p.strip() for p in v.split(",") if p.strip()]
        if not parts:
            raise OptionError(f"expected capture file(s), got {v!r}")
        out += parts
    return out


def _capture_input(value):
    """One capture input of ``warpgait optimize``: a file, or a list of files of one walk (comma-separated)."""
    if value is None:
        return None
    files = capture_files(value)
    return files[0] if len(files) == 1 else files


def cmd_capture(args) -> int:
    from .capture.motion import capture_noise
    from .convert import convert
    from .engine import Engine, SimOptions
    from .export.usd import add_character, new_stage, save_stage
    from .gait import walk_summary
    from .kinematics import forward_kinematics
    from .model import matrix_to_quat
    from .prepare import prepare_capture
    from .runfolder import atomic_save_npz, check_out_folder, new_run_folder

    t0 = time.perf_counter()
    if args.height is None or args.mass is None:  # gait-lab files state the subject's height and mass
        from .capture.gaitlab import fill_subject

        args.height, args.mass, note = fill_subject(args.file, args.height, args.mass)
        if args.height is None or args.mass is None:
            raise OptionError("--height and --mass are required (the file does not state them)")
        print(f"warpgait capture: {note}", flush=True)
    if not (0.5 < args.height < 2.6):
        raise OptionError(f"--height: {args.height} m is outside 0.5–2.6 m")
    if not (10 < args.mass < 300):
        raise OptionError(f"--mass: {args.mass} kg is outside 10–300 kg")
    if not (0.005 <= args.dt <= 0.5):
        raise OptionError(f"--dt: {args.dt} s is outside 0.005–0.5 s")
    if not (0 < args.cutoff < 0.5 / args.dt):
        raise OptionError(f"--cutoff: must be > 0 Hz and below the Nyquist frequency of --dt ({0.5 / args.dt:g} Hz), "
                          f"got {args.cutoff}")
    if not (0 <= args.iterations <= 100):
        raise OptionError(f"--iterations: must be in 0–100, got {args.iterations}")
    if not (0 <= args.calibration_generations <= 500):
        raise OptionError(f"--calibration-generations: must be in 0–500, got {args.calibration_generations}")
    if not (0 <= args.extra_seconds <= 600):
        raise OptionError(f"--extra-seconds: must be in 0–600 s, got {args.extra_seconds}")
    check_out_folder(args.out)
    files_in = capture_files(args.file)
    prepared = prepare_capture(files_in if len(files_in) > 1 else files_in[0], args.height, args.mass, args.sex,
                               cutoff=args.cutoff, dt=args.dt,
                               stance_override=args.stance, denoise=not args.no_denoise, min_contacts=0,
                               foot_landmark=args.foot_landmark)
    calibrated, cal, model, segments = prepared.calibrated, prepared.calibration, prepared.model, prepared.segments
    stance, qpos_capture, raw_report, cleaning = prepared.stance, prepared.qpos, prepared.raw_report, prepared.cleaning
    controller, q0, v0, conv = convert(calibrated, model, stance, iterations=args.iterations,
                                       calibration_generations=args.calibration_generations)
    run = new_run_folder("capture", args.out)
    files = {"cleaned": run / "capture_clean.npz", "model_json": run / "model.json", "model_usd": run / "model.usda",
             "controller": run / "controller.json", "captured_usd": run / "captured.usda",
             "simulated_usd": run / "simulated.usda", "compare_usd": run / "compare.usda",
             "recording": run / "simulated.npz", "model_osim": run / "model.osim",
             "captured_mot": run / "captured.mot", "simulated_mot": run / "simulated.mot"}
    atomic_save_npz(files["cleaned"], time=calibrated.time, positions=calibrated.positions,
                    tracking=calibrated.tracking, qpos=qpos_capture, stance_left=stance["left"],
                    stance_right=stance["right"], joint_names=np.array(calibrated.joint_names))
    model.save_json(files["model_json"])
    from .export.usd import export_model_usd, export_motion_usd

    export_model_usd(model, files["model_usd"])
    from .export.opensim import export_model_osim, export_motion_mot, export_recording_mot

    export_model_osim(model, files["model_osim"])
    export_motion_mot(model, calibrated.time, qpos_capture, files["captured_mot"], name="captured")
    controller.save(files["controller"])
    # captured motion: the personal model posed by the capture's joint rotations
    poses = [forward_kinematics(model, q) for q in qpos_capture]
    cap_pos = np.array([p for p, _ in poses])
    cap_quat = np.array([[matrix_to_quat(r) for r in rot] for _, rot in poses])
    fps = 1.0 / args.dt
    seconds = float(calibrated.time[-1] + args.extra_seconds)
    engine = Engine(model, SimOptions(), controller=controller)
    engine.reset(q0, v0)
    engine.set_controller_state(stance=conv["start_stance"], phase=0.0)
    rec = engine.simulate(seconds, record_dt=args.dt)
    rec.save_npz(files["recording"])
    export_recording_mot(model, rec, files["simulated_mot"], name="simulated")
    walk = walk_summary(rec)
    from .walk_calibration import joint_tracking_rms

    tracking = joint_tracking_rms(model, qpos_capture, calibrated.time, conv["start_frame"], rec)
    stage = new_stage(files["captured_usd"], fps=fps, frames=len(cap_pos))
    add_character(stage, model, "/World/Captured", body_pos=cap_pos, body_quat=cap_quat, physics=False)
    save_stage(stage, files["captured_usd"])
    export_motion_usd(model, rec, files["simulated_usd"], name="Simulated")
    stage = new_stage(files["compare_usd"], fps=fps, frames=max(len(cap_pos), rec.num_frames))
    add_character(stage, model, "/World/Captured", body_pos=cap_pos, body_quat=cap_quat, physics=False,
                  offset=(1.0, 0.0, 0.0))
    add_character(stage, model, "/World/Simulated", body_pos=rec.body_pos[0], body_quat=rec.body_quat[0])
    save_stage(stage, files["compare_usd"])
    from .animation import try_write_comparison_gif

    animation = try_write_comparison_gif(run / "compare.gif", model, cap_pos, rec.body_pos[0], args.dt,
                                         title="captured vs simulated")
    if "error" not in animation:
        files["compare_gif"] = run / "compare.gif"
    summary = {
        "command": "capture", "options": _options(args), "input": files_in[0] if len(files_in) == 1 else files_in,
        "rows_read": raw_report.get("rows_read"), "rows_dropped": raw_report.get("rows_dropped"),
        "dropped": raw_report.get("dropped"), "cleaning": {k: cleaning.get(k) for k in
                                                          ("filled_joint_samples", "pieces", "kept", "frames")},
        "frame_detected": {"input_frame": prepared.raw_frame, **cal.to_dict()},
        "landmark_noise_m": {j: float(v) for j, v in zip(calibrated.joint_names, capture_noise(calibrated))},
        "foot_landmark": prepared.report.get("foot_landmark"),
        "steps_found": conv["steps"], "step_durations_s": conv["step_durations_s"],
        "model": {"total_mass_kg": model.total_mass, "masses_kg": {b.name: b.mass for b in model.bodies},
                  "segment_lengths_m": segments},
        "conversion": conv, "simulation": walk,
        "tracking_rms_rad": {"joints": conv["tracking_rms_rad"],
                             "what": "time-aligned RMS difference between the simulated and the captured joint "
                                     "angles from the start frame to the capture's end (geodesic angle for the "
                                     f"ball-jointed hips); captured: {conv['tracking_reference']}",
                             "joints_vs_captured_usda": tracking,
                             "joints_vs_segments_lowpass": conv["tracking_rms_rad_segments_lowpass"],
                             "joints_step_aligned": conv["tracking_step_aligned"]["rms_rad"],
                             "step_aligned": "the same step by step: each simulated step against the captured one "
                                             "of the same index at the same fraction of it, without the phase drift "
                                             "of a cadence unlike the capture's",
                             "step_time_ratio": conv["tracking_step_aligned"]["step_time_ratio"],
                             "by_angle": conv["tracking_rms_rad_by_angle"],
                             "by_angle_what": "the time-aligned RMS angle by angle, as a gait lab compares curves: "
                                              "a hip's Cardan flexion (X), adduction (Z) and axial rotation (Y), a "
                                              "knee's flexion, an ankle's flexion and inversion",
                             "bias_by_angle": conv["tracking_bias_rad_by_angle"],
                             "bias_what": "each angle's mean difference, simulated minus captured (a posture "
                                          "offset: RMS² = bias² + the rest; a positive knee bias is a walk with "
                                          "its knee more flexed than the capture's)",
                             "joints_still_pose": conv["tracking_rms_rad_still_pose"],
                             "by_angle_still_pose": conv["tracking_rms_rad_still_pose_by_angle"],
                             "still_pose_what": "the baseline: the same RMS for a character that stood still in "
                                                "the best single pose (each joint at the capture's mean angle or "
                                                "orientation); a walk above it follows the capture's motion no "
                                                "better than not moving"},
        "outputs": {k: str(v) for k, v in files.items()}, "animation": animation,
        "wall_time_s": time.perf_counter() - t0,
    }
    agreement = (prepared.fusion or {}).get("joint_angle_agreement") or {}
    if prepared.fusion is not None:
        summary["fusion"] = prepared.fusion
        summary["tracking_rms_rad"]["single_sensor_floor_rad"] = agreement.get("single_view_error_rad")
    _write_summary(run, summary)
    print(f"{prepared.path}: {raw_report.get('rows_dropped')} row(s) dropped, up {cal.up_axis}, forward "
          f"{cal.forward_axis}, {conv['steps']} steps; converted walk "
          + (f"terminated ({walk['termination_reason']}) at {walk['termination_time_s']:.2f} s"
             if walk["terminated"] else f"walked {walk['duration_s']:.1f} s")
          + "; tracking RMS hip/knee/ankle " + _pairs(conv["tracking_rms_rad"])
          + " rad (standing still in the best single pose: " + _pairs(conv["tracking_rms_rad_still_pose"])
          + f"); wrote {run}/")
    if agreement.get("median_rms_difference_rad"):
        d, f = agreement["median_rms_difference_rad"], agreement["single_view_error_rad"]
        print(f"{prepared.path}: where two sensors saw the same moments their joint angles differ by hip/knee/ankle "
              + "/".join(f"{d[j]:.2f}" for j in ("hip", "knee", "ankle")) + f" rad (median RMS over "
              f"{len(agreement['pairs'])} pairs): one sensor's angles are at least "
              + "/".join(f"{f[j]:.2f}" for j in ("hip", "knee", "ankle")) + " rad off (summary.json: fusion → "
              "joint_angle_agreement)")
    if conv.get("walks_capture_only"):
        print(f"warning: {prepared.path}: no controller found that walks 10 s past the capture; the one kept walks "
              f"at least {conv['must_walk_s']:.2f} s from its start frame, through the capture's end, and may fall "
              f"after it (conversion.walks_capture_only in summary.json)", file=sys.stderr)
    return 0


def _pairs(rms: dict) -> str:
    """hip/knee/ankle of a {joint: RMS} dict, each the mean of its left and right joint, as "0.12/0.34/0.56"."""
    return "/".join(f"{(rms[j + '_l'] + rms[j + '_r']) / 2:.2f}" for j in ("hip", "knee", "ankle"))


# ---- devices -----------------------------------------------------------------------------------------

def cmd_devices(args) -> int:
    from .devices import UsbUnavailable, list_kinects

    try:
        found = list_kinects()
    except UsbUnavailable as e:
        print(f"warpgait devices: cannot list USB devices: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(found, indent=1))
    elif not found:
        print("no Kinect v2 connected (looked for USB 045e:02c4 and 045e:02d8). Record with Microsoft's Kinect SDK / "
              "Kinect Studio and export a warpgait Kinect CSV (see the README).")
    else:
        for d in found:
            print(f"{d['vendor']}:{d['product']}  {d['name']}  (bus {d['bus']}, address {d['address']})")
    return 0


# ---- bench -------------------------------------------------------------------------------------------

def cmd_bench(args) -> int:
    if args.workload == "identify":
        from . import twin

        return twin.main(args.rest)
    from . import bench

    return bench.main([args.workload, *args.rest])


# ---- optimize ----------------------------------------------------------------------------------------

#: optimize options that a resumed run takes from its run folder instead
RESUME_IGNORES = ("config", "popsize", "generations", "seed", "restarts", "sigma0", "duration", "dt", "cutoff",
                  "mass_only", "symmetric", "bodies", "staged", "horizons", "calibrate", "weighed", "change",
                  "bootstrap", "preset", "device", "shards", "controller", "height", "mass", "out", "grf",
                  "no_plates")


def _check_option(flag: str, value: dict) -> None:
    """Validate one command-line override (as a configuration fragment) so that its error names ``flag``."""
    import re

    from .identify import IdentifyConfig

    try:
        IdentifyConfig.from_dict(value, "\0")
    except OptionError as e:
        raise OptionError(re.sub(r"^\0(\.[\w.]+)?", flag, str(e))) from None


def _optimize_config(args) -> tuple:
    """(IdentifyConfig, healthy, pathological, height, mass, sex) of a new optimize run: the bundled sample's
    configuration or the --config file, then each command-line option on top (each validated on its own, so
    that a bad value's message names its option)."""
    from .device import check_device_available
    from .identify import IdentifyConfig
    from .pipeline import (SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL, SAMPLE_PERSON, SAMPLE_TRUTH, SAMPLE_WEIGHED,
                           load_config_file, sample_config)

    cfg_dict = {}
    healthy, patho = _capture_input(args.healthy), _capture_input(args.pathological)
    height, mass, sex = args.height, args.mass, args.sex
    if healthy is None and patho is None:
        healthy, patho = SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL
        height, mass, sex = SAMPLE_PERSON["height"], SAMPLE_PERSON["mass"], SAMPLE_PERSON["sex"]
        cfg_dict = sample_config()
        args.controller = args.controller or "walk"
        args.weighed = args.weighed or f"{SAMPLE_WEIGHED['healthy']},{SAMPLE_WEIGHED['pathological']}"
        print(f"warpgait optimize: no captures given: running the bundled sample pair ({healthy.name}, "
              f"{patho.name}: the canonical walk of the standard {height} m, {mass} kg model through synthetic "
              f"Kinect, without and with {SAMPLE_TRUTH}) with the canonical controller and a reduced "
              "configuration: " + json.dumps(cfg_dict), flush=True)
    elif args.mode == "two-capture" and (healthy is None or patho is None):
        raise OptionError("give HEALTHY and PATHOLOGICAL captures (or none for the bundled sample)")
    if args.mode == "single-capture" and patho is None:
        patho, healthy = healthy, None
    if height is None or mass is None:  # gait-lab files state the subject's height and mass
        from .capture.gaitlab import fill_subject

        height, mass, note = fill_subject(patho if healthy is None else healthy, height, mass)
        if note:
            print(f"warpgait optimize: {note}", flush=True)
    if height is None or mass is None:
        raise OptionError("--height and --mass are required with your own captures")
    if args.config:
        file_cfg = load_config_file(args.config)
        IdentifyConfig.from_dict(file_cfg, f"{args.config}: config")  # its errors name the file and field
        cfg_dict = merge_dicts(cfg_dict, file_cfg)
    overrides = []
    for key, value in (("duration", args.duration), ("dt", args.dt), ("device", args.device),
                       ("cutoff", args.cutoff), ("change", args.change), ("bootstrap", args.bootstrap),
                       ("shards", args.shards), ("schedule", args.schedule)):
        if value is not None:
            overrides.append((f"--{key}", {key: value}))
    for key, value in (("popsize", args.popsize), ("generations", args.generations), ("seed", args.seed),
                       ("restarts", args.restarts), ("sigma0", args.sigma0)):
        if value is not None:
            overrides.append((f"--{key}", {"cma": {key: value}}))
    if args.mass_only:
        overrides.append(("--mass-only", {"parameters": {"mass_only": True}}))
    if args.symmetric:
        overrides.append(("--symmetric", {"parameters": {"symmetric": True}}))
    if args.bodies is not None:
        bodies = [b.strip() for b in args.bodies.split(",") if b.strip()]
        if not bodies:
            raise OptionError(f"--bodies: expected comma-separated body names, got {args.bodies!r}")
        overrides.append(("--bodies", {"parameters": {"bodies": bodies}}))
    if args.staged:
        overrides.append(("--staged", {"staged": True}))
    if args.horizons:
        overrides.append(("--horizons", {"horizons": parse_seconds_list(args.horizons, "--horizons")}))
    if args.calibrate:
        overrides.append(("--calibrate", {"calibrate": [c.strip() for c in args.calibrate.split(",") if c.strip()]}))
    if args.preset:
        overrides.append(("--preset", {"loss": {"preset": args.preset}}))
    for flag, fragment in overrides:
        _check_option(flag, fragment)
        cfg_dict = merge_dicts(cfg_dict, fragment)
    cfg = IdentifyConfig.from_dict(cfg_dict, f"{args.config}: config" if args.config else "options")
    if args.bodies is not None:
        from .params import BodyParameters
        from .standard import standard_human

        try:
            BodyParameters(standard_human(height, mass, sex), cfg.parameters)
        except OptionError as e:
            raise OptionError(f"--bodies: {e}") from None
    check_device_available(cfg.device, "--device" if args.device else "device")
    if cfg.shards is not None:  # a missing Ray is an input error, before any capture is read
        from .sweep.runner import import_ray

        import_ray("--shards runs" if args.shards is not None else "the config's shards run",
                   "leave shards out (one process)")
    return cfg, healthy, patho, height, mass, sex


def cmd_optimize(args) -> int:
    from .pipeline import SAMPLE_TRUTH, run_optimize

    if args.address is not None:
        if args.shards is None:
            raise OptionError("--address: the Ray cluster is for --shards N")
        from .sweep.runner import start_ray, import_ray

        start_ray(import_ray("--shards runs", "leave --shards and --address out"), args.address, None)

    if args.resume:
        given = [f"--{k.replace('_', '-')}" for k in RESUME_IGNORES if getattr(args, k) not in (None, False)]
        given += [f"--{k}" for k in ("healthy", "pathological") if getattr(args, k) is not None]
        if given:
            print(f"warpgait optimize: --resume continues {args.resume} with the configuration and inputs stored "
                  f"there (config.toml, inputs.json); ignoring {', '.join(given)}", file=sys.stderr)
        s = run_optimize(None, None, 0, 0, resume=args.resume, progress=not args.no_progress)
    else:
        cfg, healthy, patho, height, mass, sex = _optimize_config(args)
        s = run_optimize(healthy, patho, height, mass, sex, cfg, out=args.out, controller=args.controller,
                         mode=args.mode, progress=not args.no_progress, weighed=parse_weighed(args.weighed, args.mode),
                         grf=parse_grf(args.grf, args.no_plates, args.mode))
    top = max(s["difference"], key=lambda r: abs(r["dmass_kg"]))
    if not args.resume and args.healthy is None and args.pathological is None:
        row = next(r for r in s["difference"] if r["body"] == "shank_r")
        sd = "" if row.get("dmass_sd_kg") is None else f" ± {row['dmass_sd_kg']:.2f}"
        print(f"the sample's truth: {SAMPLE_TRUTH}; fitted Δ shank_r {row['dmass_kg']:+.2f}{sd} kg")
    sd = "" if top.get("dmass_sd_kg") is None else f" ± {top['dmass_sd_kg']:.2f} (1 SD)"
    print(f"largest change: {top['body']} {top['dmass_kg']:+.2f}{sd} kg; " + ", ".join(
        f"{k} fit loss {f['loss']:.4g}" for k, f in s["fits"].items()) + f"; wrote {s['run_folder']}/")
    return 0


# ---- sweep -------------------------------------------------------------------------------------------

def cmd_sweep(args) -> int:
    from .sweep import run

    table = run(args.spec, address=args.address, out=args.out, device=args.device, serial=args.serial,
                num_cpus=args.cpus, gpus_per_fit=args.gpus_per_fit, pack=args.pack,
                progress=None if args.quiet else (lambda line: print(line, flush=True)))
    return 0 if all(r["state"] == "done" for r in table.rows) else 1


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="warpgait", description="Physics-based gait characters: batched Featherstone engine in Warp, "
                                             "SIMBICON control, CMA-ES body-model identification.")
    p.add_argument("--version", action="version", version="warpgait 0.1.0")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    e = sub.add_parser("export-model", help="write a model as JSON, MJCF and USD (UsdPhysics)",
                       description="Write a model (the standard human or a model JSON) as model.json, model.xml "
                                   "(MJCF for MuJoCo) and model.usda (UsdPhysics articulation).")
    _add_model_args(e)
    e.add_argument("--out", help="run folder (default: a new folder under usd_out/)")
    e.set_defaults(func=cmd_export_model)

    s = sub.add_parser("simulate", help="simulate a model and record it (NPZ + USD)",
                       description="Simulate one model from an initial state and write recording.npz, motion.usda "
                                   "(time-sampled), model.json, model.xml and summary.json.")
    _add_model_args(s)
    s.add_argument("--seconds", type=float, default=5.0, help="simulated duration [s] (default 5)")
    s.add_argument("--dt", type=float, default=1 / 2400, help="time step [s] (default 1/2400)")
    s.add_argument("--record-dt", type=float, default=1 / 24,
                   help="recording interval [s], a multiple of --dt (default 1/24)")
    s.add_argument("--init", help="NPZ with 'qpos' (and optionally 'qvel') in MuJoCo layout: (nq,), (F, nq) → "
                                  "first frame, or a warpgait recording (W, F, nq) → world 0's last frame. "
                                  "Default: the zero pose (T-pose) standing on the ground, at rest")
    s.add_argument("--gravity", default="0,-9.81,0", help="gravity X,Y,Z [m/s²] (default 0,-9.81,0; Y is up)")
    s.add_argument("--no-ground", action="store_true", help="no ground contact")
    s.add_argument("--friction", type=float, default=0.8, help="Coulomb friction coefficient (default 0.8)")
    s.add_argument("--pd-hold", metavar="KP,KD",
                   help="hold the initial pose with joint PD gains KP [N·m/rad], KD [N·m·s/rad] on every joint "
                        "(e.g. 1000,100; below ~350 N·m/rad the ankles cannot hold a 70 kg body upright)")
    s.add_argument("--integrator", choices=("euler", "rk4"), default="euler",
                   help="euler: semi-implicit Euler with implicit joint spring-dampers (default); rk4: explicit "
                        "Runge-Kutta 4 for passive-dynamics checks")
    s.add_argument("--controller", metavar="walk|FILE",
                   help="drive the model with a SIMBICON controller: 'walk' (the built-in canonical walk) or a "
                        "controller file (.json or .toml); the walk then starts from a mid-stride state on the "
                        "controller's own limit cycle unless --init is given")
    s.add_argument("--push", action="append", default=[], metavar="T,BODY,FX,FY,FZ,DURATION",
                   help="world-frame force FX,FY,FZ [N] at BODY's COM from time T for DURATION [s]; repeatable")
    s.add_argument("--population", type=int, default=1, metavar="N", help="number of worlds simulated at once")
    s.add_argument("--vary-mass", type=float, default=0.0, metavar="FRACTION",
                   help="scale every segment's mass and inertia of each world by a random factor in "
                        "[1-FRACTION, 1+FRACTION] (default 0)")
    s.add_argument("--seed", type=int, default=0, help="random seed of --vary-mass (default 0)")
    s.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: Warp's default)")
    s.add_argument("--out", help="run folder (default: a new folder under usd_out/)")
    s.set_defaults(func=cmd_simulate)

    c = sub.add_parser("capture", help="Kinect v2 recording → personal model, controller, USD",
                       description="Read a Kinect v2 recording (pathological-gait TSV, warpgait Kinect CSV or NTU "
                                   ".skeleton; also C3D/TRC markers, BVH, CMU .amc/.asf), clean and calibrate it, "
                                   "build the personal model, detect stance, convert it into a SIMBICON controller "
                                   "and simulate it; writes model.json/.usda, controller.json, capture_clean.npz, "
                                   "captured.usda, simulated.usda, compare.usda (side by side), compare.gif "
                                   "(captured vs simulated stick figures) and summary.json.")
    c.add_argument("file", nargs="+", metavar="FILE",
                   help="the recording; several files (or one comma-separated list) are the sensors of one walk on "
                        "a common clock (e.g. the six SkeletonData1..6 files of a pathological-gait walk): their "
                        "frames are registered on their overlaps in time and fused into one capture in the first "
                        "file's frame (the fusion report is summary.json's 'fusion'; docs/capture.md)")
    c.add_argument("--height", type=float, help="the person's height [m] (default: the file's, for a C3D/TRC "
                   "that states it)")
    c.add_argument("--mass", type=float, help="the person's body mass [kg] (default: the file's, for a C3D/TRC "
                   "that states it)")
    c.add_argument("--sex", choices=("male", "female"), default="male", help="de Leva table (default male)")
    c.add_argument("--dt", type=float, default=1 / 24, help="resampling interval [s] (default 1/24)")
    c.add_argument("--cutoff", type=float, default=2.0, help="Butterworth low-pass of joint rotations [Hz] (default 2)")
    c.add_argument("--no-denoise", action="store_true",
                   help="skip the noise-adaptive filter of joint rotations (warpgait.capture.denoise); only the low-pass")
    c.add_argument("--stance", help="stance override JSON {\"left\": [[t0, t1], ...], \"right\": [...]} [s]")
    c.add_argument("--foot-landmark", choices=("capture", "tables"), default="capture",
                   help="where the sensor's Foot landmark sits on the personal model's feet: located from the "
                        "capture's flat-foot stance frames (default; summary.json 'foot_landmark') or the tables' "
                        "ball of the foot (use it for a gait without a flat foot, e.g. toe walking)")
    c.add_argument("--iterations", type=int, default=6,
                   help="iterative-learning iterations moving the walk's targets toward the capture (default 6)")
    c.add_argument("--calibration-generations", type=int, default=20,
                   help="CMA-ES generations of the walk calibration (blend toward the capture, step time, feedback, "
                        "target offsets, initial velocity; 12 candidates each; 0 = off; default 20)")
    c.add_argument("--extra-seconds", type=float, default=10.0,
                   help="simulate this long beyond the capture's duration [s] (default 10)")
    c.add_argument("--out", help="run folder (default: a new folder under usd_out/)")
    c.set_defaults(func=cmd_capture)

    d = sub.add_parser("devices", help="list connected Kinect v2 sensors (USB, via pyusb)",
                       description="List connected Kinect v2 sensors (USB 045e:02c4 and 045e:02d8). Says so when none "
                                   "is connected, or when pyusb/libusb is missing and what to install.")
    d.add_argument("--json", action="store_true", help="print the list as JSON")
    d.set_defaults(func=cmd_devices)

    b = sub.add_parser("bench", help="benchmarks against MuJoCo (see bench/)",
                       description="Run a benchmark: 'engine' (standing PD hold with ground contact, "
                                   "world-steps/s of warpgait vs MuJoCo C on the exported MJCF) or 'walk' (the "
                                   "canonical SIMBICON walk vs MuJoCo C with a PD controller in Python), 'identify' "
                                   "(twin experiments: recover hung weights; see --help) or 'generation' (one CMA "
                                   "generation's wall time, batched vs one candidate at a time).")
    b.add_argument("workload", choices=("engine", "walk", "identify", "generation"), help="which benchmark")
    b.add_argument("rest", nargs=argparse.REMAINDER, help="options of the benchmark (see its --help)")
    b.set_defaults(func=cmd_bench)
    o = sub.add_parser("optimize", help="fit segment masses and inertias to a healthy and a pathological capture",
                       description="CMA-ES over segment masses and inertias of the personal model so that it, walked "
                                   "by one controller, matches each capture; writes fitted models, the per-segment "
                                   "difference, plots, USD, report.md and summary.json. Without captures: the bundled "
                                   "sample pair with a reduced configuration.")
    o.add_argument("healthy", nargs="?", metavar="HEALTHY[,FILE...]",
                   help="healthy capture (any format `warpgait capture` reads); a comma-separated list: the sensors "
                        "of one walk, fused first (see `warpgait capture --help`)")
    o.add_argument("pathological", nargs="?", metavar="PATHOLOGICAL[,FILE...]",
                   help="pathological (weighted) capture; a comma-separated list: the sensors of one walk, fused")
    o.add_argument("--height", type=float, help="the person's height [m]")
    o.add_argument("--mass", type=float, help="the person's body mass [kg]")
    o.add_argument("--sex", choices=("male", "female"), default="male")
    o.add_argument("--mode", choices=("two-capture", "single-capture"), default="two-capture",
                   help="two-capture (default): the controller comes from the healthy capture and walks both; "
                        "single-capture: the report's mode, one capture converted and fitted")
    o.add_argument("--controller", metavar="walk|FILE",
                   help="controller for every fit (default: converted from the healthy capture)")
    o.add_argument("--config", help="TOML/JSON configuration (tables cma, parameters, loss; see the README)")
    o.add_argument("--popsize", type=int)
    o.add_argument("--generations", type=int)
    o.add_argument("--seed", type=int)
    o.add_argument("--restarts", type=int, help="BIPOP restarts after the first run")
    o.add_argument("--sigma0", type=float)
    o.add_argument("--duration", type=float, help="seconds of each capture in the loss")
    o.add_argument("--dt", type=float, help="simulation step [s] (default 1/1200)")
    o.add_argument("--cutoff", type=float, help="low-pass of the captured joint rotations [Hz] (default 6)")
    o.add_argument("--mass-only", action="store_true")
    o.add_argument("--symmetric", action="store_true")
    o.add_argument("--bodies", help="comma-separated bodies to fit (default all)")
    o.add_argument("--staged", action="store_true", help="fit masses first, then inertias")
    o.add_argument("--horizons", metavar="S[,S...]",
                   help="fit over these shorter stretches of the walk [s] first (horizon continuation, e.g. 2)")
    o.add_argument("--calibrate", metavar="PARAMS",
                   help="comma-separated controller adjustments fitted on the healthy walk first (e.g. cd,cv,duration)")
    o.add_argument("--weighed", metavar="HEALTHY_KG,PATHOLOGICAL_KG",
                   help="the person's weighed total mass for each capture (the person; the person + hung weights): "
                        "each fit's segment masses then sum to it exactly (either may be left empty)")
    o.add_argument("--grf", metavar="HEALTHY.mot,PATHOLOGICAL.mot",
                   help="measured ground reaction forces of the captures (OpenSim GRF .mot on the capture's clock; "
                        "either may be empty): the loss's grf term then counts (C3D captures use their own force "
                        "plates without this)")
    o.add_argument("--no-plates", action="store_true", help="ignore the captures' force plates")
    o.add_argument("--change", choices=("sparse", "free"),
                   help="how the pathological walk is explained: sparse (default: single-segment hypotheses, then "
                        "point masses on the top segments, bootstrap uncertainty) or free (every segment refitted, "
                        "the report's form)")
    o.add_argument("--bootstrap", type=int, help="step-bootstrap replicas of the change fit (default 8; 0: none)")
    o.add_argument("--preset", choices=("report", "warpgait"), help="loss preset: report (the report's literal terms) or warpgait; default: the report's terms with "
                        "sums of norms (see docs/identification.md)")
    o.add_argument("--device", help="Warp device (cpu, cuda:0)")
    o.add_argument("--schedule", choices=("auto", "world", "block"),
                   help="the engine's kernel schedule: auto (default: the faster for the device and batch), world "
                        "(one thread per world; the CPU's) or block (one thread block per world, a lane per body; "
                        "for GPUs); same results")
    o.add_argument("--shards", type=int, metavar="N",
                   help="split every generation's batch over N Ray actors (one engine each; with --device cuda one "
                        "GPU each) on a local Ray or the cluster of --address; same result (needs warpgait[cluster])")
    o.add_argument("--address", metavar="auto|HOST:PORT", help="with --shards: the Ray cluster to join")
    o.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    o.add_argument("--no-progress", action="store_true", help="no progress bar")
    o.add_argument("--out", help="run folder (default: a new folder under usd_out/)")
    o.set_defaults(func=cmd_optimize)
    w = sub.add_parser("sweep", help="many fits from one TOML file, as Ray tasks (resumable, GPU-aware)",
                       description="Run the fits of a sweep file (twin experiments, optimize runs on captures or batch "
                                   "conversions; a product of axes or an explicit list) as Ray tasks, each into its own "
                                   "folder with its checkpoints; writes results.csv/.md, a plot per axis and "
                                   "summary.json. Rerunning skips finished fits; a fit whose worker died is retried "
                                   "and resumes from its checkpoints. Needs Ray: pip install warpgait[cluster]. "
                                   "See docs/sweep.md.")
    w.add_argument("spec", metavar="SPEC.toml", help="the sweep file")
    w.add_argument("--address", metavar="auto|HOST:PORT",
                   help="join a running Ray cluster (default: a local Ray with this machine's cores)")
    w.add_argument("--cpus", type=int, help="CPU cores of the local Ray (default: all of this machine's)")
    w.add_argument("--device", choices=("cpu", "cuda"),
                   help="cuda: every fit asks Ray for a GPU (or [sweep].gpus_per_fit of one); default [sweep].device")
    w.add_argument("--gpus-per-fit", type=float, metavar="G",
                   help="GPUs per fit with --device cuda (e.g. 0.25 packs four fits on a GPU; default 1)")
    w.add_argument("--pack", type=int, metavar="N",
                   help="N fits per task, in lockstep in one process (their batches share simulations; default "
                        "[sweep].pack, else 1)")
    w.add_argument("--serial", action="store_true", help="no Ray: run the fits one after another in this process")
    w.add_argument("--quiet", action="store_true", help="no progress lines")
    w.add_argument("--out", help="sweep folder (default [sweep].out, else usd_out/sweep-<name>); rerun with the same "
                                 "folder to continue")
    w.set_defaults(func=cmd_sweep)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    from .runfolder import mark_failed

    try:  # the kernels' build settings, read from the environment at import: a bad one is the user's input
        from .kernels import types as _build  # noqa: F401
    except ValueError as e:
        print(f"warpgait {args.command}: error: {e}", file=sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except WarpgaitError as e:
        mark_failed(args.command, str(e))
        print(f"warpgait {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        folders = mark_failed(args.command, "interrupted")
        hint = (f" (every finished generation is checkpointed: continue with --resume {folders[0] if folders else 'RUN_DIR'})"
                if args.command == "optimize" else "")
        print(f"warpgait {args.command}: interrupted{hint}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
