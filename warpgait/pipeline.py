"""``warpgait optimize``: two captures → personal model, controller, two body fits, their difference, plots, USD
and a report, in one run folder that can be resumed.

Run folder::

    inputs.json            captures, person, mode, controller source (what --resume needs)
    config.toml            the resolved configuration (IdentifyConfig)
    versions.json          package versions and seeds
    start_model.json       the personal model every fit starts from
    controller.json        the controller every fit walks with
    target_*.npz           the targets (warpgait.loss.Target)
    checkpoints/*.pkl      CMA-ES state after every generation (stage by stage)
    fit_healthy.json/.usda, fit_pathological.json/.usda   fitted models
    difference.csv         Δmass and Δinertia per segment with 1-σ uncertainty
    loss.png, dmass.png, angles_*.png
    compare_*.usda         captured and best simulated motion side by side
    report.md, summary.json

Everything is written atomically; the preparation (capture pipeline, conversion) is cached in the folder, and each
CMA stage resumes from its checkpoint, so ``--resume`` after a kill continues to exactly the uninterrupted result.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path


from .errors import OptionError, WarpgaitError
from .identify import (IdentifyConfig, calibrate_controller, capture_target, identify_pair, prepare_capture,
                       step_duration_of)
from .runfolder import atomic_write_json, atomic_write_text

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
    from .runfolder import read_structured

    return read_structured(path, OptionError, "configuration")


def _controller_source(spec: str | None, healthy_cap):
    """The controller: 'walk' (the canonical walk), a file, or (default) converted from the healthy capture."""
    from .controller import Controller
    from .walks import canonical_walk

    if spec == "walk":
        return canonical_walk(), {"source": "canonical walk"}
    if spec:
        return Controller.load(spec).validate(joint_names=healthy_cap.model.joint_names), {"source": str(spec)}
    from .convert import convert

    controller, _q0, _v0, conv = convert(healthy_cap.calibrated, healthy_cap.model, healthy_cap.stance)
    return controller, {"source": "converted from the healthy capture",
                        "conversion": {k: conv[k] for k in ("steps", "state_duration_s", "start_frame",
                                                            "start_stance", "tracking")}}


def run_optimize(healthy, pathological, height: float, mass: float, sex: str = "male",
                 cfg: IdentifyConfig | None = None, out=None, resume=None, controller: str | None = None,
                 mode: str = "two-capture", progress: bool = True, log=print, weighed: dict | None = None) -> dict:
    """The whole pipeline (see the module docstring); returns the summary dict. ``weighed``: the person's weighed
    total masses [kg], ``{"healthy": …, "pathological": …}`` (either optional): each fit's segment masses then sum
    to it (:func:`~warpgait.identify.identify_pair`)."""
    from .controller import Controller
    from .export.usd import add_character, export_model_usd, new_stage, save_stage
    from .loss import Target
    from .model import Model
    from .report import markdown_report, plot_angle_overlays, plot_dmass, plot_loss
    from .runfolder import new_run_folder

    t_start = time.perf_counter()
    if resume is not None:
        run = Path(resume)
        if not (run / "inputs.json").is_file() or not (run / "config.toml").is_file():
            raise WarpgaitError(f"--resume {run}: not a warpgait optimize run folder (inputs.json/config.toml missing)")
        inputs = json.loads((run / "inputs.json").read_text())
        cfg = IdentifyConfig.from_dict(load_config_file(run / "config.toml"), f"{run / 'config.toml'}")
        healthy, pathological = inputs["healthy"], inputs["pathological"]
        height, mass, sex, controller, mode = (inputs["height_m"], inputs["mass_kg"], inputs["sex"],
                                               inputs["controller"], inputs["mode"])
        weighed = inputs.get("weighed_kg")
        log(f"resuming {run}")
    else:
        cfg = cfg or IdentifyConfig()
        if mode not in ("two-capture", "single-capture"):
            raise OptionError(f"--mode: expected two-capture or single-capture, got {mode!r}")
        for p in ((healthy, pathological) if mode == "two-capture" else (pathological,)):
            if p is None or not Path(p).is_file():
                raise OptionError(f"capture file not found: {p}")
        if not (0.5 < height < 2.6):
            raise OptionError(f"--height: {height} m is outside 0.5–2.6 m")
        if not (10 < mass < 300):
            raise OptionError(f"--mass: {mass} kg is outside 10–300 kg")
        from .params import BodyParameters
        from .standard import standard_human

        BodyParameters(standard_human(height, mass, sex), cfg.parameters)  # bad bounds / names fail before work
        weighed = _check_weighed(weighed, mass)
        run = new_run_folder("optimize", out)
        inputs = {"healthy": str(healthy) if healthy else None, "pathological": str(pathological), "height_m": height,
                  "mass_kg": mass, "sex": sex, "controller": controller, "mode": mode, "weighed_kg": weighed}
        atomic_write_json(run / "inputs.json", inputs)
        atomic_write_text(run / "config.toml", _toml(cfg.to_dict()))
        atomic_write_json(run / "versions.json", {**versions(), "cma_seed": cfg.cma.seed})
        log(f"run folder {run} (if interrupted: warpgait optimize --resume {run})")
    ck = run / "checkpoints"
    ck.mkdir(exist_ok=True)

    # ---- preparation (cached in the run folder) ----
    first = healthy if mode == "two-capture" else pathological
    if (run / "start_model.json").is_file() and (run / "controller.json").is_file():
        start = Model.load_json(run / "start_model.json")
        ctrl = Controller.load(run / "controller.json")
        targets = {k: Target.load_npz(run / f"target_{k}.npz") for k in ("healthy", "pathological")
                   if (run / f"target_{k}.npz").is_file()}
        ctrl_info = json.loads((run / "controller_source.json").read_text())
        log(f"prepared data loaded from {run}")
    else:
        log(f"preparing {first} …")
        cap_first = prepare_capture(first, height, mass, sex, cutoff=cfg.cutoff, dt=cfg.record_dt)
        start = cap_first.model
        ctrl, ctrl_info = _controller_source(controller, cap_first)
        targets = {}
        step = step_duration_of(ctrl)
        if mode == "two-capture":
            targets["healthy"] = capture_target(cap_first, name="healthy", settle=cfg.start_settle, step_duration=step)
            log(f"preparing {pathological} …")
            cap_p = prepare_capture(pathological, height, mass, sex, model=start, cutoff=cfg.cutoff, dt=cfg.record_dt)
            targets["pathological"] = capture_target(cap_p, name="pathological", settle=cfg.start_settle,
                                                     step_duration=step)
        else:
            targets["pathological"] = capture_target(cap_first, name="pathological", settle=cfg.start_settle,
                                                     step_duration=step)
        ctrl_info["captures"] = {"healthy" if mode == "two-capture" else "pathological": cap_first.report}
        start.save_json(run / "start_model.json")
        for k, t in targets.items():
            t.save_npz(run / f"target_{k}.npz")
        atomic_write_json(run / "controller_source.json", ctrl_info)
        ctrl.save(run / "controller.json")  # last: its presence marks the preparation complete
    for k, t in targets.items():
        if cfg.duration and t.duration + 1e-9 < min(cfg.duration, 1.0):
            raise WarpgaitError(f"{inputs[k] if k in inputs else k}: the capture is too short for one step")

    # ---- stage 0: controller calibration on the healthy walk ----
    calib = None
    if cfg.calibrate and mode == "two-capture":
        ctrl, res = calibrate_controller(cfg.calibrate, start, targets["healthy"], cfg, ck / "controller.pkl",
                                         progress)
        calib = {"parameters": list(cfg.calibrate), "loss": res.f_best, "evaluations": res.evaluations}

    # ---- stage 1: initial states, healthy fit, change ----
    result = identify_pair(start, ctrl, targets, cfg, weighed=weighed, checkpoint_dir=ck, progress=progress, log=log)
    fits, diff = result["fits"], result["difference"]
    for key, fit in fits.items():
        fit.model.save_json(run / f"fit_{key}.json")
        export_model_usd(fit.model, run / f"fit_{key}.usda", name=f"fit_{key}")
    _write_difference_csv(run / "difference.csv", diff)

    # ---- best simulated motions, plots, USD ----
    for key, fit in fits.items():
        rec, tgt = fit.recording, fit.target
        plot_angle_overlays(fit.model, tgt, rec, run / f"angles_{key}.png")
        stage = new_stage(run / f"compare_{key}.usda", fps=1.0 / cfg.record_dt, frames=tgt.num_frames)
        add_character(stage, fit.model, "/World/Captured", body_pos=tgt.body_pos, body_quat=tgt.body_quat,
                      physics=False, offset=(1.0, 0.0, 0.0))
        add_character(stage, fit.model, "/World/Simulated", body_pos=rec.body_pos[0], body_quat=rec.body_quat[0])
        save_stage(stage, run / f"compare_{key}.usda")
    plot_loss({k: f.history for k, f in fits.items()}, run / "loss.png")
    plot_dmass(diff, run / "dmass.png")
    from .initial_state import sideways_drift

    change = fits["pathological"]
    summary = {
        "command": "optimize", "mode": mode, "inputs": inputs, "config": cfg.to_dict(), "controller": ctrl_info,
        "controller_calibration": calib,
        "fits": {k: {"loss": f.loss, "terms": f.terms, "fell": f.fell, "evaluations": f.evaluations,
                     "wall_s": f.wall_s, "generations": len(f.history),
                     "masses_kg": {b.name: b.mass for b in f.model.bodies},
                     "total_mass_kg": f.model.total_mass,
                     "inertias_kgm2": {b.name: b.inertia.tolist() for b in f.model.bodies}} for k, f in fits.items()},
        "initial_states": {k: (v.to_dict() if v is not None else None) for k, v in result["initial_states"].items()},
        "change": None if not hasattr(change, "selected") else {
            "method": "sparse: single-segment hypotheses ranked in one batch, the top segments fitted jointly as "
                      "point masses (mass, position along the segment) with the initial state",
            "hypotheses": change.hypotheses, "selected": change.selected, "position_fraction": change.position,
            "initial_state": change.initial_state},
        "sideways_drift": {k: sideways_drift(f.recording, f.target) for k, f in fits.items()},
        "difference": diff,
        "largest_dmass_body": max(diff, key=lambda r: abs(r["dmass_kg"]))["body"],
        "uncertainty": result["uncertainty"],
        "versions": versions(), "wall_time_s": time.perf_counter() - t_start, "run_folder": str(run),
    }
    atomic_write_json(run / "summary.json", summary)
    markdown_report(summary, run / "report.md")
    return summary


def _check_weighed(weighed, mass: float) -> dict | None:
    """Validate ``--weighed`` masses (kg, finite, within 10–400 kg)."""
    if not weighed:
        return None
    out = {}
    for k, v in weighed.items():
        if k not in ("healthy", "pathological"):
            raise OptionError(f"--weighed: unknown capture {k!r} (healthy, pathological)")
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (10.0 < v < 400.0):
            raise OptionError(f"--weighed: {k} mass {v!r} kg is outside 10–400 kg")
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
