"""``warpgait optimize``: two captures → personal model, controller, two body fits, their difference, plots, USD
and a report, in one run folder that can be resumed.

Run folder::

    inputs.json            captures, person, mode, controller source (what --resume needs)
    config.toml            the resolved configuration (IdentifyConfig)
    versions.json          package versions and seeds
    start_model.json       the personal model every fit starts from
    controller.json        the controller every fit walks with
    target_*.npz           the targets (warpgait.loss.Target)
    checkpoints/*.ckpt     CMA-ES journal after every generation, stage by stage (sealed JSON, no pickle)
    fit_healthy.json/.usda, fit_pathological.json/.usda   fitted models
    difference.csv         Δmass and Δinertia per segment with 1-σ uncertainty
    loss.png, dmass.png, angles_*.png
    compare_*.usda         captured and best simulated motion side by side
    compare_*.gif          the same as a stick-figure animation (side and front view, captured grey, simulated red)
    report.md, summary.json

Everything is written atomically; the preparation (capture pipeline, conversion) is cached in the folder, and each
CMA stage resumes from its checkpoint, so ``--resume`` after a kill continues to exactly the uninterrupted result.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np

from .errors import OptionError, WarpgaitError
from .identify import (IdentifyConfig, calibrate_controller, capture_target, identify_pair, prepare_capture,
                       step_duration_of)
from .optimize import preload_cma
from .runfolder import atomic_write_json, atomic_write_text
from .textfiles import read_structured

SAMPLE_DIR = Path(__file__).resolve().parent / "data"
SAMPLE_HEALTHY = SAMPLE_DIR / "sample_healthy.csv"
SAMPLE_PATHOLOGICAL = SAMPLE_DIR / "sample_weighted.csv"
#: the bundled sample pair's person and hidden truth (see warpgait/sample.py)
SAMPLE_PERSON = {"height": 1.75, "mass": 70.0, "sex": "male"}
SAMPLE_TRUTH = "+2.3 kg at the right ankle (on the right shank, shank_r, at its far end)"
#: the weighed masses of the sample pair's person [kg]: healthy, and with the hung weight
SAMPLE_WEIGHED = {"healthy": 70.0, "pathological": 72.3}


def sample_config() -> dict:
    """The configuration of the embedded default run (≤ 10 minutes on 2 CPU cores): all 15 segment masses of the
    healthy fit, the sparse change fit with its bootstrap, the initial states fitted."""
    return {"duration": 4.0, "dt": 1.0 / 1200.0, "cma": {"popsize": 16, "generations": 60, "seed": 1, "sigma0": 0.1},
            "parameters": {"mass_only": True}}


def versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("warpgait", "warp-lang", "numpy", "scipy", "cma", "usd-core", "matplotlib"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _toml(cfg: dict) -> str:
    import tomli_w

    def clean(d):
        if isinstance(d, dict):
            return {k: clean(v) for k, v in d.items() if v is not None}
        if isinstance(d, (list, tuple)):
            return [clean(v) for v in d]
        return d

    return tomli_w.dumps(clean(cfg))


def load_config_file(path) -> dict:
    return read_structured(path, OptionError, "configuration")


def _controller_source(spec: str | None, healthy_cap):
    """The controller: a built-in one ('walk', 'fwalk', see warpgait.walks.BUILTIN), a file, or (default) converted
    from the healthy capture."""
    if spec:
        return (load_controller(spec).validate(joint_names=healthy_cap.model.joint_names, source=spec),
                {"source": spec if not Path(spec).is_file() else str(spec)})
    from .convert import convert

    controller, _q0, _v0, conv = convert(healthy_cap.calibrated, healthy_cap.model, healthy_cap.stance)
    return controller, {"source": "converted from the healthy capture",
                        "conversion": {k: conv[k] for k in ("steps", "state_duration_s", "start_frame",
                                                            "start_stance", "tracking", "tracking_rms_rad",
                                                            "tracking_rms_rad_segments_lowpass",
                                                            "tracking_step_aligned", "tracking_rms_rad_by_angle",
                                                            "tracking_bias_rad_by_angle",
                                                            "tracking_rms_rad_still_pose", "tracking_rms_rad_still_pose_by_angle",
                                                            "tracking_reference",
                                                            "rescued", "walks_capture_only", "calibration")}}


def run_optimize(healthy, pathological, height: float, mass: float, sex: str = "male",
                 cfg: IdentifyConfig | None = None, out=None, resume=None, controller: str | None = None,
                 mode: str = "two-capture", progress: bool = True, log=print, weighed: dict | None = None,
                 grf: dict | None = None) -> dict:
    """The whole pipeline (see the module docstring); returns the summary dict. ``weighed``: the person's weighed
    total masses [kg], ``{"healthy": …, "pathological": …}`` (either optional): each fit's segment masses then sum
    to it (:func:`~warpgait.identify.identify_pair`). ``grf``: each capture's measured ground forces,
    ``{"healthy": path | "auto" | None, …}`` (default "auto": a C3D capture's own force plates; a path: an OpenSim
    GRF .mot; None: none) — where there are any, the loss's ``grf`` term counts.

    Stages: :func:`check_inputs` (every option and file checked) → :func:`prepare_run` (captures → start model,
    controller, targets) → :func:`create_run` (the run folder, its inputs and the cached preparation; with
    ``resume``: :func:`open_run` reads them back) → the controller calibration and
    :func:`~warpgait.identify.identify_pair` (checkpointed) → :func:`write_run_outputs`."""
    t_start = time.perf_counter()
    preload_cma()  # beside the captures' preparation, not at the first generation
    if resume is not None:
        run, inputs, cfg = open_run(resume, log)
        prepared = prepare_run(run, inputs, cfg, log)
    else:  # every input is read and checked before the run folder is made
        inputs, cfg = check_inputs(healthy, pathological, height, mass, sex, cfg, out, controller, mode, weighed,
                                   grf)
        prepared = prepare_run(None, inputs, cfg, log)
        run = create_run(inputs, cfg, out, log)
        _save_preparation(run, *prepared)
    start, ctrl, targets, ctrl_info = prepared
    ck = run / "checkpoints"
    ck.mkdir(exist_ok=True)
    calib = None
    if cfg.calibrate and inputs["mode"] == "two-capture":
        ctrl, res = calibrate_controller(cfg.calibrate, start, targets["healthy"], cfg, ck / "controller.ckpt",
                                         progress)
        calib = {"parameters": list(cfg.calibrate), "loss": res.f_best, "evaluations": res.evaluations}
    result = identify_pair(start, ctrl, targets, cfg, weighed=inputs.get("weighed_kg"), checkpoint_dir=ck,
                           progress=progress, log=log)
    summary = write_run_outputs(run, inputs, cfg, ctrl_info, calib, result, t_start)
    from .runfolder import mark_done

    mark_done(run, "optimize")
    return summary


def _read_json_file(path: Path, what: str) -> dict:
    return read_structured(path, WarpgaitError, what)


def open_run(resume, log) -> tuple:
    """(run folder, inputs dict, IdentifyConfig) of the run folder ``resume``, read back and checked (a damaged
    file is refused with one line naming it)."""
    from .runfolder import mark_running

    run = Path(resume)
    if not (run / "inputs.json").is_file() or not (run / "config.toml").is_file():
        raise WarpgaitError(f"--resume {run}: not a warpgait optimize run folder (inputs.json/config.toml missing)")
    mark_running(run, "optimize")  # a failure below marks it failed (warpgait.runfolder.mark_failed)
    inputs = _read_json_file(run / "inputs.json", "optimize run's inputs")
    need = {"healthy": (str, list, type(None)), "pathological": (str, list), "height_m": (int, float),
            "mass_kg": (int, float), "sex": str, "controller": (str, type(None)), "mode": str}
    for k, types in need.items():
        if k not in inputs or not isinstance(inputs[k], types) or isinstance(inputs[k], bool):
            raise WarpgaitError(f"{run / 'inputs.json'}: field {k!r} is missing or has the wrong type")
    if inputs["mode"] not in ("two-capture", "single-capture"):
        raise WarpgaitError(f"{run / 'inputs.json'}: field 'mode': expected two-capture or single-capture")
    if not isinstance(inputs.get("grf", {}), dict):
        raise WarpgaitError(f"{run / 'inputs.json'}: field 'grf': expected a table of ground-force sources")
    inputs["weighed_kg"] = _check_weighed(inputs.get("weighed_kg"), inputs["mass_kg"],
                                          where=f"{run / 'inputs.json'}: field 'weighed_kg'")
    digest = inputs.get("config_sha256")
    if digest is not None:  # (run folders made before the digest have none)
        try:
            text = (run / "config.toml").read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise WarpgaitError(f"{run / 'config.toml'}: cannot read the run's configuration ({e})") from None
        if _sha256(text) != digest:
            raise WarpgaitError(f"{run / 'config.toml'}: damaged or edited (its digest is not the one inputs.json "
                                "recorded when the run began); a run resumes with the configuration it began with — "
                                "start a new run for another one")
    cfg = IdentifyConfig.from_dict(load_config_file(run / "config.toml"), f"{run / 'config.toml'}: config")
    log(f"resuming {run}")
    return run, inputs, cfg


def check_inputs(healthy, pathological, height, mass, sex, cfg, out, controller, mode, weighed, grf=None) -> tuple:
    """(inputs dict, IdentifyConfig) of a new run, every option checked (captures are read by prepare_run)."""
    from .runfolder import check_out_folder

    cfg = cfg or IdentifyConfig()
    if mode not in ("two-capture", "single-capture"):
        raise OptionError(f"--mode: expected two-capture or single-capture, got {mode!r}")
    for p in ((healthy, pathological) if mode == "two-capture" else (pathological,)):
        for f in (p if isinstance(p, (list, tuple)) else [p]):  # a list: the sensors of one walk, fused
            if f is None or not Path(f).is_file():
                raise OptionError(f"capture file not found: {f}")
    if not (0.5 < height < 2.6):
        raise OptionError(f"--height: {height} m is outside 0.5–2.6 m")
    if not (10 < mass < 300):
        raise OptionError(f"--mass: {mass} kg is outside 10–300 kg")
    from .params import BodyParameters
    from .standard import standard_human

    try:  # bad bounds / names fail before any work
        space = BodyParameters(standard_human(height, mass, sex), cfg.parameters)
    except OptionError as e:
        raise OptionError(f"parameters: {e}") from None
    if space.dim == 1 and cfg.cma.sigma0 > 0.25:
        raise OptionError(f"cma.sigma0: {cfg.cma.sigma0:g} is too large for a one-parameter fit (at most 0.25 of "
                          "the normalized range; pycma cannot start one wider)")
    weighed = _check_weighed(weighed, mass)
    if cfg.duration:  # before the capture pipeline: a duration no recording has fails at once
        _check_duration_fits(cfg.duration, (healthy, pathological) if mode == "two-capture" else (pathological,))
    if controller:
        load_controller(controller)
    check_out_folder(out)
    def name(p):
        return [str(f) for f in p] if isinstance(p, (list, tuple)) else (str(p) if p else None)

    grf = dict({"healthy": "auto", "pathological": "auto"}, **(grf or {}))
    for k, v in grf.items():
        if k not in ("healthy", "pathological") or not (v in (None, "auto") or Path(str(v)).is_file()):
            raise OptionError(f"--grf: {k}: expected a ground-force .mot file, 'auto' or none, got {v!r}")
    inputs = {"healthy": name(healthy), "pathological": name(pathological), "height_m": height,
              "mass_kg": mass, "sex": sex, "controller": controller, "mode": mode, "weighed_kg": weighed,
              "grf": {k: (None if v is None else str(v)) for k, v in grf.items()}}
    return inputs, cfg


def _sha256(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def create_run(inputs: dict, cfg: IdentifyConfig, out, log) -> Path:
    """The new run folder with inputs.json, config.toml and versions.json."""
    from .runfolder import new_run_folder

    run = new_run_folder("optimize", out)
    text = _toml(cfg.to_dict())
    # the configuration's digest: a damaged config.toml that still parses (cut at a line end) would otherwise resume
    # silently with the defaults of whatever it lost
    atomic_write_json(run / "inputs.json", {**inputs, "config_sha256": _sha256(text)})
    atomic_write_text(run / "config.toml", text)
    atomic_write_json(run / "versions.json", {**versions(), "cma_seed": cfg.cma.seed})
    log(f"run folder {run} (if interrupted: warpgait optimize --resume {run})")
    return run


def load_controller(spec: str):
    """A controller given by name (see warpgait.walks.BUILTIN) or file; one line naming --controller otherwise."""
    from .controller import Controller
    from .walks import BUILTIN

    if spec in BUILTIN:
        return BUILTIN[spec]()
    if not Path(spec).is_file():
        raise OptionError(f"--controller: {spec!r} is neither a built-in controller ({', '.join(BUILTIN)}) nor a file")
    return Controller.load(spec)


def prepare_run(run: Path | None, inputs: dict, cfg: IdentifyConfig, log) -> tuple:
    """(start model, controller, {name: Target}, controller source info): read back from the run folder when a
    previous attempt finished the preparation, else computed from the captures (and cached in ``run`` if given)."""
    names = ("healthy", "pathological") if inputs["mode"] == "two-capture" else ("pathological",)
    if run is not None and (run / "start_model.json").is_file() and (run / "controller.json").is_file():
        prepared = _load_preparation(run, names)
        log(f"prepared data loaded from {run}")
    else:
        prepared = _compute_preparation(inputs, cfg, names, log)
        if run is not None:
            _save_preparation(run, *prepared)
    for k, t in prepared[2].items():
        if cfg.duration and t.duration + 1e-9 < min(cfg.duration, 1.0):
            raise WarpgaitError(f"{inputs[k] if k in inputs else k}: the capture is too short for one step")
    return prepared


def _compute_preparation(inputs: dict, cfg: IdentifyConfig, names: tuple, log) -> tuple:
    mode, height, mass, sex = inputs["mode"], inputs["height_m"], inputs["mass_kg"], inputs["sex"]
    first = inputs[names[0]]
    log(f"preparing {first} …")
    grf = inputs.get("grf") or {}
    cap_first = prepare_capture(first, height, mass, sex, cutoff=cfg.cutoff, dt=cfg.record_dt,
                                grf=grf.get(names[0], "auto"))
    start = cap_first.model
    ctrl, ctrl_info = _controller_source(inputs["controller"], cap_first)
    step = step_duration_of(ctrl)
    caps = {names[0]: cap_first}
    if mode == "two-capture":
        log(f"preparing {inputs['pathological']} …")
        caps["pathological"] = prepare_capture(inputs["pathological"], height, mass, sex, model=start,
                                               cutoff=cfg.cutoff, dt=cfg.record_dt,
                                               grf=grf.get("pathological", "auto"))
    targets = {}
    for k, cap in caps.items():
        if cfg.duration and cap.calibrated.time[-1] + 1e-9 < cfg.duration:
            raise OptionError(f"duration: {cfg.duration} s is longer than {inputs[k]} "
                              f"({cap.calibrated.time[-1]:.2f} s after cleaning)")
        targets[k] = capture_target(cap, name=k, settle=cfg.start_settle, step_duration=step)
    ctrl_info["captures"] = {names[0]: cap_first.report}
    fusion = {k: cap.fusion for k, cap in caps.items() if cap.fusion is not None}
    if fusion:
        ctrl_info["fusion"] = fusion
    return start, ctrl, targets, ctrl_info


def _save_preparation(run: Path, start, ctrl, targets: dict, ctrl_info: dict) -> None:
    start.save_json(run / "start_model.json")
    for k, t in targets.items():
        t.save_npz(run / f"target_{k}.npz")
    atomic_write_json(run / "controller_source.json", ctrl_info)
    ctrl.save(run / "controller.json")  # last: its presence marks the preparation complete


def _load_preparation(run: Path, names: tuple) -> tuple:
    """The cached preparation of ``run``; a damaged or inconsistent file is refused with one line naming it."""
    from .controller import Controller
    from .loss import Target
    from .model import Model

    start = Model.load_json(run / "start_model.json")
    ctrl = Controller.load(run / "controller.json").validate(joint_names=start.joint_names,
                                                             source=str(run / "controller.json"))
    missing = [k for k in names if not (run / f"target_{k}.npz").is_file()]
    if missing:
        raise WarpgaitError(f"{run}: target_{missing[0]}.npz is missing from the prepared run folder")
    targets = {k: Target.load_npz(run / f"target_{k}.npz") for k in names}
    for k, t in targets.items():
        if t.body_pos.shape[1] != len(start.bodies) or t.qpos0.shape != (start.nq,):
            raise WarpgaitError(f"{run / f'target_{k}.npz'}: does not match start_model.json "
                                f"({t.body_pos.shape[1]} bodies, nq {t.qpos0.shape})")
    ctrl_info = _read_json_file(run / "controller_source.json", "controller source")
    return start, ctrl, targets, ctrl_info


def write_run_outputs(run: Path, inputs: dict, cfg: IdentifyConfig, ctrl_info: dict, calib, result: dict,
                      t_start: float) -> dict:
    """Fitted models (JSON, USD, OpenSim .osim), difference.csv, plots, captured-vs-simulated USD and GIF, the
    simulated motions as OpenSim .mot, summary.json, report.md."""
    from .export.opensim import export_model_osim, export_recording_mot
    from .export.usd import add_character, export_model_usd, new_stage, save_stage
    from .initial_state import sideways_drift
    from .animation import try_write_comparison_gif
    from .report import markdown_report, plot_angle_overlays, plot_dmass, plot_loss

    fits, diff = result["fits"], result["difference"]
    animations = {}
    for key, fit in fits.items():
        fit.model.save_json(run / f"fit_{key}.json")
        export_model_usd(fit.model, run / f"fit_{key}.usda", name=f"fit_{key}")
        export_model_osim(fit.model, run / f"fit_{key}.osim")
    _write_difference_csv(run / "difference.csv", diff)
    for key, fit in fits.items():
        rec, tgt = fit.recording, fit.target
        export_recording_mot(fit.model, rec, run / f"simulated_{key}.mot", name=f"simulated_{key}")
        plot_angle_overlays(fit.model, tgt, rec, run / f"angles_{key}.png")
        stage = new_stage(run / f"compare_{key}.usda", fps=1.0 / cfg.record_dt, frames=tgt.num_frames)
        add_character(stage, fit.model, "/World/Captured", body_pos=tgt.body_pos, body_quat=tgt.body_quat,
                      physics=False, offset=(1.0, 0.0, 0.0))
        add_character(stage, fit.model, "/World/Simulated", body_pos=rec.body_pos[0], body_quat=rec.body_quat[0])
        save_stage(stage, run / f"compare_{key}.usda")
        animations[key] = try_write_comparison_gif(run / f"compare_{key}.gif", fit.model, tgt.body_pos,
                                                   rec.body_pos[0], cfg.record_dt, title=f"{key}: captured vs simulated")
    plot_loss({k: f.history for k, f in fits.items()}, run / "loss.png")
    plot_dmass(diff, run / "dmass.png")
    change = fits["pathological"]
    summary = {
        "command": "optimize", "mode": inputs["mode"], "inputs": inputs, "config": cfg.to_dict(),
        "controller": ctrl_info, "controller_calibration": calib,
        "fits": {k: {"loss": f.loss, "terms": f.terms, "fell": f.fell, "evaluations": f.evaluations,
                     "wall_s": f.wall_s, "generations": len(f.history),
                     "masses_kg": {b.name: b.mass for b in f.model.bodies},
                     "total_mass_kg": f.model.total_mass,
                     "inertias_kgm2": {b.name: b.inertia.tolist() for b in f.model.bodies}} for k, f in fits.items()},
        "initial_states": {k: (v.to_dict() if v is not None else None) for k, v in result["initial_states"].items()},
        "change": None if not hasattr(change, "selected") else {
            "method": "sparse: single-segment hypotheses ranked in one batch (each its mean loss over "
                      "indistinguishable starts); the top segments fitted jointly, and beside them each single "
                      "model the ranking cannot tell apart, as point masses (mass, position along the segment) with "
                      "the initial state; the best single model kept unless the joint fit beats it by the margin",
            "hypotheses": change.hypotheses, "selected": change.selected, "position_fraction": change.position,
            "initial_state": change.initial_state, "selection": change.selection,
            "segment_sets": [{k: v for k, v in r.items() if k != "state_x"} for r in change.segment_sets]
            if change.segment_sets else None},
        "sideways_drift": {k: sideways_drift(f.recording, f.target) for k, f in fits.items()},
        "ground_forces": {k: _ground_force_summary(f.target) for k, f in fits.items()},
        **({"fusion": ctrl_info["fusion"]} if ctrl_info.get("fusion") else {}),
        "difference": diff,
        "largest_dmass_body": max(diff, key=lambda r: abs(r["dmass_kg"]))["body"],
        "uncertainty": result["uncertainty"], "animations": animations,
        "versions": versions(), "wall_time_s": time.perf_counter() - t_start, "run_folder": str(run),
    }
    atomic_write_json(run / "summary.json", summary)
    markdown_report(summary, run / "report.md")
    return summary


def _check_duration_fits(duration: float, captures) -> None:
    """``duration`` [s] against each capture's recorded time span (the sensors of one walk: the longest file's;
    cleaning can only shorten it). A file that cannot be read is left to the capture pipeline, which names it."""
    from .capture.readers import read_capture

    for cap in captures:
        files = cap if isinstance(cap, (list, tuple)) else [cap]
        spans = []
        for f in files:
            try:
                t = read_capture(f).time
            except WarpgaitError:
                return
            spans.append(float(t[-1] - t[0]))
        if duration > max(spans) + 1e-9:
            raise OptionError(f"duration: {duration} s is longer than {', '.join(map(str, files))} "
                              f"({max(spans):.2f} s recorded)")


def _ground_force_summary(target) -> dict | None:
    """Whether a target's loss had measured ground forces (the ``grf`` term), and over how many frames per foot."""
    if target is None or not target.has_ground_forces:
        return None
    known = np.isfinite(target.grf).all(-1)
    return {"frames": int(target.num_frames), "measured_frames": {"left": int(known[:, 0].sum()),
                                                                  "right": int(known[:, 1].sum())},
            "source": target.meta.get("plates", {}).get("source", "force plates")}


def _check_weighed(weighed, mass: float, where: str = "--weighed") -> dict | None:
    """Validate ``--weighed`` masses (kg, finite, within 10–400 kg)."""
    if not weighed:
        return None
    if not isinstance(weighed, dict):
        raise OptionError(f"{where}: expected {{\"healthy\": kg, \"pathological\": kg}}, got {weighed!r}")
    out = {}
    for k, v in weighed.items():
        if k not in ("healthy", "pathological"):
            raise OptionError(f"{where}: unknown capture {k!r} (healthy, pathological)")
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (10.0 < v < 400.0):
            raise OptionError(f"{where}: {k} mass {v!r} kg is outside 10–400 kg")
        out[k] = float(v)
    return out or None


def _write_difference_csv(path, rows) -> None:
    lines = ["body,mass_healthy_kg,mass_pathological_kg,dmass_kg,dmass_sd_kg,distinguishable,position_fraction,"
             "dIxx_kgm2,dIyy_kgm2,dIzz_kgm2"]
    for r in rows:
        sd = "" if r.get("dmass_sd_kg") is None else f"{r['dmass_sd_kg']:.6g}"
        dist = "" if r.get("distinguishable") is None else str(bool(r["distinguishable"])).lower()
        pos = "" if r.get("position_fraction") is None else f"{r['position_fraction']:.4g}"
        lines.append(f"{r['body']},{r['mass_healthy_kg']:.6g},{r['mass_pathological_kg']:.6g},{r['dmass_kg']:.6g},"
                     f"{sd},{dist},{pos}," + ",".join(f"{v:.6g}" for v in r["dinertia_kgm2"]))
    atomic_write_text(path, "\n".join(lines) + "\n")
