"""Twin experiments (``warpgait bench identify``): a hidden truth (the standard model plus hung weights) walks with the
canonical controller; its motion — exactly, or through synthetic Kinect (``noise`` cm) and the full capture pipeline —
is the target; CMA-ES fits the standard model to it and the recovered added mass per segment is compared with the
truth. The recovered mass is measured against a ``reference``: ``"start"`` (fit − the standard model) or
``"healthy"`` (fit − the fit of the unweighted standard model's own walk through the same pipeline, with its own
noise: the difference ``warpgait optimize`` reports, in which biases of the capture pipeline cancel).

With noise the target is the capture pipeline's joint coordinates on the start model (read → clean → calibrate →
rotations + IK → low-pass), its stance detected from the capture. The calibrated frame is not the simulation's: the
target is registered into the simulation frame through the exact frame maps (synthetic Kinect's world → camera,
then the calibration's camera → character, inverted) — a rigid yaw, horizontal shift and height offset, fitted
over the whole walk to the target's own pelvis mapped back, so no simulated walk enters the registration (an
earlier version matched the start model's walk over the first second, which pulled every target toward the
start model). The fits start from the truth's initial state (the same for every candidate).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .device import kernel_build
from .errors import OptionError, WarpgaitError
from .identify import IdentifyConfig
from .loss import Target


#: seconds of synthetic capture before a twin target starts when it starts from the capture's own state
CAPTURE_LEAD = 0.5

#: the standard 1.75 m model's body-frame points where real weights sit
ANKLE = (0.0, -0.44257611, 0.0)  # shank_r: the ankle joint (the shank's far end)
WRIST = (-0.27029006, 0.0, 0.0)  # forearm_r: the wrist joint
CHEST = (0.0, 0.25, 0.10)  # trunk: the chest surface, 10 cm in front of the spine axis

#: the twin tables' weight cases (``bench/twin_table.py``, ``warpgait sweep``): name → [(body, kg, body-frame
#: position | None for the COM)] — the report's three weights at the segments' COMs, all three, and each where a
#: real one sits
TWIN_CASES = {"shank": [("shank_r", 2.3, None)], "trunk": [("trunk", 9.5, None)],
              "forearm": [("forearm_r", 1.5, None)],
              "all": [("shank_r", 2.3, None), ("trunk", 9.5, None), ("forearm_r", 1.5, None)],
              "ankle": [("shank_r", 2.3, ANKLE)], "wrist": [("forearm_r", 1.5, WRIST)],
              "vest": [("trunk", 9.5, CHEST)]}


def truth_model(start, add_mass):
    """The start model with weights [(body, kg, pos | None)] rigidly added."""
    m = start
    for body, kg, pos in add_mass:
        if body not in m.body_names:
            raise OptionError(f"--add-mass: unknown body {body!r} (bodies: {', '.join(m.body_names)})")
        m = m.with_added_mass(body, kg, pos)
    return m


#: the simulated force plates' noise per force component and frame [N] (white; a plate filtered to the frame rate
#: is better than this, its calibration and crosstalk errors are of this order)
PLATE_NOISE_N = 10.0


def make_target(start, truth, controller, q0, v0, cfg: IdentifyConfig, noise_cm: float = 0.0, seed: int = 0,
                height: float = 1.75, workdir: Path | None = None, initial: str = "truth",
                plates: bool = False, plate_noise_n: float = PLATE_NOISE_N) -> Target:
    """The truth's walk as a target (exact, or routed through synthetic Kinect + the capture pipeline). With
    noise, ``initial = "capture"`` starts the target as ``warpgait optimize`` starts a capture: ``start_settle``
    after the first foot contact the capture shows past :data:`CAPTURE_LEAD` s, from the state the capture pipeline
    estimates there (:func:`warpgait.convert.initial_state`), with the controller that far into its step
    (:func:`~warpgait.identify.start_after_contact`), mapped into the simulation frame by the same registration;
    ``"truth"`` starts at the capture's first frame from the truth's exact state.

    ``plates``: the target gets simulated force plates (:attr:`Target.grf`): the truth's ground reaction on each
    foot, the mean over each target frame's interval (as the engine records it) plus white noise of
    ``plate_noise_n`` N per component and frame (seeded), under both feet over the whole walk (an instrumented
    walkway or treadmill)."""
    from .engine import Engine

    seconds = cfg.duration or 4.0
    eng = Engine(truth, cfg.sim_options(), controller=controller, device=cfg.device)
    eng.reset(q0, v0)
    rng = np.random.default_rng(10_000 + seed)
    if noise_cm <= 0:
        rec = eng.simulate(seconds + 0.5, record_dt=cfg.record_dt)
        tgt = Target.from_recording(rec, name="truth", ground_forces=plates).resampled(cfg.record_dt, seconds)
        if plates:
            tgt.grf = tgt.grf + rng.normal(0.0, plate_noise_n, tgt.grf.shape)
        return tgt
    import tempfile

    from .capture.readers import write_warpgait_csv
    from .capture.synthetic import synthetic_kinect
    from .identify import prepare_capture
    from .loss import stance_side

    if initial not in ("truth", "capture"):
        raise OptionError(f"--initial: expected 'truth' or 'capture', got {initial!r}")
    lead = CAPTURE_LEAD if initial == "capture" else 0.0
    hi = eng.simulate(lead + 1.0 + seconds + 0.5, record_dt=cfg.dt * max(1, round(1 / 120 / cfg.dt)))
    cap = synthetic_kinect(truth, hi.time[0], hi.body_pos[0], hi.body_quat[0], noise=noise_cm / 100.0, seed=seed)
    with tempfile.TemporaryDirectory(dir=workdir) as d:
        path = write_warpgait_csv(cap, Path(d) / f"twin_seed{seed}.csv")
        pc = prepare_capture(path, height, start.total_mass, model=start, cutoff=cfg.cutoff, dt=cfg.record_dt)
    offset = float(pc.calibrated.report.get("kept", [0.0])[0])
    if offset > 1e-9:
        raise WarpgaitError(f"synthetic capture (seed {seed}): the cleaned capture starts at {offset} s, not 0")
    side = stance_side(pc.calibrated.time, pc.stance)
    k, phase = 0, 0.0
    if initial == "capture":
        from .convert import initial_state
        from .identify import start_after_contact, step_duration_of

        found = start_after_contact(pc.calibrated.time, side, cfg.start_settle, step_duration_of(controller),
                                    earliest=lead, stance=None)
        if found is None:
            raise WarpgaitError(f"synthetic capture (seed {seed}): no foot contact after {lead} s")
        k, phase = found
        q0c, v0c = initial_state(start, pc.calibrated.time, pc.qpos, k)
    else:
        q0c, v0c = q0, v0
    tgt = Target.from_qpos(start, pc.calibrated.time[k:], pc.qpos[k:], side[k:], q0c, v0c,
                           name=f"kinect{noise_cm:g}cm")
    tgt = tgt.resampled(cfg.record_dt, seconds)
    tgt = tgt.aligned_to(calibrated_to_world(tgt.body_pos[:, 0], pc.calibration, cap.report["world_to_camera"]))
    if initial == "truth":
        tgt.qpos0, tgt.qvel0 = np.asarray(q0, float), np.asarray(v0, float)
    if initial == "capture":
        tgt.start_stance = int(side[k]) if side[k] >= 0 else 0
        tgt.start_phase = phase
    else:
        tgt.start_stance = int(hi.stance[0, 0])
    if plates:
        from .capture.forceplates import interval_mean

        at = pc.calibrated.time[k] + tgt.time  # the capture's clock is the simulation's (synthetic Kinect)
        tgt.grf = interval_mean(hi.time[0], hi.foot_forces()[0], at, cfg.record_dt)
        tgt.grf = tgt.grf + rng.normal(0.0, plate_noise_n, tgt.grf.shape)
        tgt.meta["plates"] = {"noise_n": plate_noise_n, "source": "simulated (the truth's contact forces)"}
    return tgt


def calibrated_to_world(points: np.ndarray, calibration, world_to_camera: dict) -> np.ndarray:
    """Points (..., 3) in a calibrated capture's character frame mapped back into the simulation (world) frame:
    the calibration inverted (p_cam = Rᵀ p / scale + origin), then synthetic Kinect's camera map inverted."""
    p_cam = np.asarray(points, float) @ calibration.rotation / calibration.scale + calibration.origin
    A = np.asarray(world_to_camera["matrix"], float)
    b = np.asarray(world_to_camera["offset"], float)
    return (p_cam - b) @ np.linalg.inv(A).T


#: noise seeds of a twin's pathological and healthy captures: these offsets + the twin's seed
PATHOLOGICAL_NOISE_SEED, HEALTHY_NOISE_SEED = 100, 200


def _twin_walk(cfg: IdentifyConfig, height: float, mass: float) -> tuple:
    """(standard model, canonical walk, its initial qpos, qvel): what every twin starts from."""
    from .standard import standard_human
    from .walks import canonical_walk, walk_initial_state

    start = standard_human(height, mass)
    controller = canonical_walk()
    q0, v0 = walk_initial_state(start, controller, options=cfg.sim_options(), device=cfg.device)
    return start, controller, q0, v0


def _seed_config(cfg: IdentifyConfig, seed: int) -> IdentifyConfig:
    """The fit configuration of a twin's seed: CMA-ES seeded with the config's seed + the twin's."""
    return replace(cfg, cma=replace(cfg.cma, seed=cfg.cma.seed + seed))


def _seed_checkpoints(checkpoint_dir, seed: int):
    return None if checkpoint_dir is None else Path(checkpoint_dir) / f"seed{seed}"


def healthy_twin_fit(noise_cm: float = 0.0, seed: int = 0, cfg: IdentifyConfig | None = None, height: float = 1.75,
                     mass: float = 70.0, progress: bool = True, log=print, weighed: bool = True,
                     initial: str = "truth", checkpoint_dir=None, plates: bool = False,
                     plate_noise_n: float = PLATE_NOISE_N):
    """The healthy fit that :func:`run_twin` (``reference="healthy"``) makes for ``seed``, alone: the same target
    (the start model's own walk with its own noise), configuration and checkpoints, so that twins of several weight
    cases can share it (``run_twin(..., healthy_fits={seed: fit})`` then gives the numbers of fitting it in the
    same call). Returns the :class:`~warpgait.identify.BodyFit`."""
    from .identify import fit_healthy

    cfg = cfg or IdentifyConfig()
    start, controller, q0, v0 = _twin_walk(cfg, height, mass)
    target = make_target(start, start, controller, q0, v0, cfg, noise_cm, seed=HEALTHY_NOISE_SEED + seed,
                         height=height, initial=initial, plates=plates, plate_noise_n=plate_noise_n)
    return fit_healthy(start, controller, target, _seed_config(cfg, seed), start.total_mass if weighed else None,
                       _seed_checkpoints(checkpoint_dir, seed), progress, log)[0]


def run_twin(add_mass, noise_cm: float = 0.0, seeds: int = 1, cfg: IdentifyConfig | None = None,
             height: float = 1.75, mass: float = 70.0, progress: bool = True, log=print,
             reference: str = "start", healthy_fits: dict | None = None, weighed: bool = True,
             initial: str = "truth", seed0: int = 0, checkpoint_dir=None, plates: bool = False,
             plate_noise_n: float = PLATE_NOISE_N) -> dict:
    """Recover the truth's added masses with the identification method (:func:`~warpgait.identify.identify_pair`)
    for ``seeds`` seeds: per segment the recovered Δmass against ``reference`` — ``"healthy"``: the unweighted
    model's own walk (with its own noise) is fitted first and the weighted walk is explained from that fit, as
    ``warpgait optimize`` does; ``"start"``: the weighted walk alone, from the standard model. ``weighed``: pass
    the weighed masses (start mass; start + Σ added). ``healthy_fits``: a dict reused across calls with the same
    settings (seed → the healthy BodyFit), so experiments over several weight cases fit each healthy walk once.
    ``checkpoint_dir``: each seed's stages checkpoint under ``checkpoint_dir/seed<k>/`` every generation, so an
    interrupted experiment resumes where it stopped (with the same result). ``plates``: the targets carry
    simulated force plates (:func:`make_target`), so the loss's ``grf`` term counts."""
    if reference not in ("start", "healthy"):
        raise OptionError(f"--reference: expected 'start' or 'healthy', got {reference!r}")
    from .identify import identify_pair
    from .optimize import preload_cma

    preload_cma()  # beside the twin's walk and targets, not at the first generation
    cfg = cfg or IdentifyConfig()
    start, controller, q0, v0 = _twin_walk(cfg, height, mass)
    truth = truth_model(start, add_mass)
    names = start.body_names
    true_add = {n: truth.body(n).mass - start.body(n).mass for n in names}
    rows = []
    t0 = time.perf_counter()
    for s in range(seed0, seed0 + seeds):
        target = make_target(start, truth, controller, q0, v0, cfg, noise_cm, seed=PATHOLOGICAL_NOISE_SEED + s,
                             height=height, initial=initial, plates=plates, plate_noise_n=plate_noise_n)
        c = _seed_config(cfg, s)
        t1 = time.perf_counter()
        targets = {"pathological": target}
        healthy = None
        if reference == "healthy":
            if healthy_fits is not None and s in healthy_fits:
                healthy = healthy_fits[s]
            else:
                targets["healthy"] = make_target(start, start, controller, q0, v0, cfg, noise_cm,
                                                 seed=HEALTHY_NOISE_SEED + s,
                                                 height=height, initial=initial, plates=plates,
                                                 plate_noise_n=plate_noise_n)
        w = {"healthy": start.total_mass, "pathological": truth.total_mass} if weighed else None
        ck = _seed_checkpoints(checkpoint_dir, s)
        out = identify_pair(start, controller, targets, c, weighed=w, progress=progress, log=log, healthy=healthy,
                            checkpoint_dir=ck)
        if reference == "healthy" and healthy is None and healthy_fits is not None:
            healthy_fits[s] = out["fits"]["healthy"]
        h_model = (healthy or out["fits"].get("healthy"))
        diff = {r["body"]: r for r in out["difference"]}
        rec = {n: diff[n]["dmass_kg"] for n in names}
        sd = {n: diff[n]["dmass_sd_kg"] for n in names}
        largest = max(rec, key=lambda n: abs(rec[n]))
        weighted = [n for n in names if true_add[n] > 0]
        rel = {n: (rec[n] - true_add[n]) / true_add[n] for n in weighted}
        covered = {n: (None if sd[n] is None else bool(abs(rec[n] - true_add[n]) <= 2 * sd[n] + 1e-9)) for n in names}
        fit = out["fits"]["pathological"]
        rows.append({"seed": s, "recovered_kg": rec, "sd_kg": sd, "truth_within_2sd": covered,
                     "distinguishable": {n: diff[n]["distinguishable"] for n in names},
                     "healthy_fit_minus_start_kg": None if h_model is None else
                     {n: h_model.model.body(n).mass - start.body(n).mass for n in names},
                     "selected": getattr(fit, "selected", None), "position": getattr(fit, "position", None),
                     "selection": getattr(fit, "selection", None),
                     "hypotheses": [{k: h[k] for k in ("body", "position", "kg", "loss", "loss_sd")}
                                    for h in (getattr(fit, "hypotheses", None) or [])[:8]],
                     "segment_sets": [{k: h[k] for k in ("bodies", "position", "kg", "loss", "loss_sd") if k in h}
                                      for h in (getattr(fit, "segment_sets", None) or [])[:8]] or None,
                     "loss": fit.loss, "fell": fit.fell, "evaluations": fit.evaluations
                     + (0 if healthy is not None or h_model is None else h_model.evaluations),
                     "wall_s": time.perf_counter() - t1,
                     # each CMA-ES generation's wall time (ask, batch evaluation, tell) [s]: what a fit's wall time
                     # is made of besides its one-off costs (kernel compilation on a fresh machine, engine builds)
                     "generation_wall_s": [float(h["wall_s"]) for h in (fit.history or []) if "wall_s" in h],
                     "largest_body": largest, "relative_error": rel,
                     "largest_on_weighted": largest in weighted,
                     "initial_states": {k: (v.to_dict() if v is not None else None)
                                        for k, v in out["initial_states"].items()}})
        log(f"seed {s}: " + ", ".join(f"{n} {rec[n]:+.3f}" + (f" ± {sd[n]:.3f}" if sd[n] is not None else "")
                                      + f" kg (truth {true_add[n]:+.2f}, {100 * rel[n]:+.1f} %)" for n in weighted)
            + f"; largest Δ on {largest}; loss {fit.loss:.4g}; {rows[-1]['evaluations']} evaluations, "
            f"{rows[-1]['wall_s']:.0f} s; other |Δ| max "
            f"{max([abs(rec[n]) for n in names if n not in weighted] + [0.0]):.3f} kg")
    return {"add_mass": [{"body": b, "kg": kg, "pos": None if p is None else list(p)} for b, kg, p in add_mass],
            "noise_cm": noise_cm, "seeds": seeds, "seed0": seed0, "reference": reference, "weighed": weighed,
            "initial": initial, "plates": plates, "plate_noise_n": plate_noise_n if plates else None,
            "truth_added_kg": {n: v for n, v in true_add.items() if v},
            "runs": rows, "config": cfg.to_dict(), "wall_s": time.perf_counter() - t0,
            "evaluations": sum(r["evaluations"] for r in rows), "kernels": kernel_build()}


def print_table(result: dict) -> None:
    names = list(result["runs"][0]["recovered_kg"])
    truth = result["truth_added_kg"]
    print(f"{'segment':12s} {'truth kg':>9s} " + " ".join(f"{'seed ' + str(r['seed']):>9s}" for r in result["runs"]))
    for n in names:
        vals = [r["recovered_kg"][n] for r in result["runs"]]
        print(f"{n:12s} {truth.get(n, 0.0):9.3f} " + " ".join(f"{v:+9.3f}" for v in vals))
    print(f"evaluations {result['evaluations']}, wall {result['wall_s']:.0f} s")


def main(argv=None) -> int:
    """``warpgait bench identify`` (its argument syntax is the CLI's, ``--add-mass`` as in ``simulate``)."""
    from .arguments import OneLineParser, parse_add_mass, parse_seconds_list
    from .identify import IdentifyConfig
    from .optimize import CMAConfig
    from .params import ParameterSpec
    from .runfolder import atomic_write_json, new_run_folder

    p = OneLineParser(prog="warpgait bench identify",
                                description="Twin experiments: recover hung weights from the walk they change.")
    p.add_argument("--add-mass", action="append", default=[], metavar="BODY=KG[@X,Y,Z]", required=True,
                   help="the hidden truth: a point mass on BODY (at X,Y,Z in the body frame, default its COM); "
                        "repeatable")
    p.add_argument("--noise", type=float, default=0.0, metavar="CM",
                   help="route the target through synthetic Kinect with this noise [cm] and the capture pipeline")
    p.add_argument("--seeds", type=int, default=1, help="independent fits with seeds 0..N-1 (default 1)")
    p.add_argument("--mass-only", action="store_true", help="fit masses only (default masses and inertias)")
    p.add_argument("--bodies", help="comma-separated bodies to fit (default all)")
    p.add_argument("--popsize", type=int, default=20)
    p.add_argument("--sigma0", type=float, default=0.1,
                   help="CMA-ES initial step in normalized units (default 0.1; the report's 0.03 moves the mean too "
                        "slowly away from the start model, see the README)")
    p.add_argument("--generations", type=int, default=200)
    p.add_argument("--duration", type=float, default=4.0, help="seconds of walk in the loss (default 4)")
    p.add_argument("--dt", type=float, default=1 / 1200, help="simulation step [s] (default 1/1200)")
    p.add_argument("--horizons", metavar="S[,S...]",
                   help="fit over these shorter stretches of the walk [s] first (horizon continuation, e.g. 2)")
    p.add_argument("--cutoff", type=float, default=6.0,
                   help="with --noise: low-pass of the captured joint rotations [Hz] (default 6; 0 = none)")
    p.add_argument("--reference", choices=("start", "healthy"), default=None,
                   help="recovered mass = fit − the standard model ('start'), or fit − the fit of the unweighted "
                        "model's own walk through the same pipeline ('healthy', what `warpgait optimize` reports); "
                        "default: healthy with --noise, else start")
    p.add_argument("--preset", choices=("report", "warpgait"), default=None,
                   help="loss preset: report (the report's literal terms) or warpgait; default: the report's terms with "
                        "sums of norms (see docs/identification.md)")
    p.add_argument("--change", choices=("sparse", "free"), default="sparse",
                   help="how the weighted walk is explained: hypotheses + point masses (sparse, default) or every "
                        "segment refitted in the report's form (free)")
    p.add_argument("--bootstrap", type=int, default=8, help="step-bootstrap replicas of the change fit (default 8)")
    p.add_argument("--top", type=int, default=3, help="segments kept from the hypothesis ranking (default 3)")
    p.add_argument("--change-generations", type=int, default=40)
    p.add_argument("--no-weighed", action="store_true", help="do not give the fits the weighed total masses")
    p.add_argument("--initial", choices=("truth", "capture"), default=None,
                   help="with --noise: start from the truth's exact state or the one the capture pipeline estimates "
                        "(default capture)")
    p.add_argument("--no-initial-fit", action="store_true", help="do not fit the initial state")
    p.add_argument("--seed0", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--device", default=None)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", help="run folder (default: a new folder under usd_out/)")
    args = p.parse_args(argv)
    adds = [parse_add_mass(a) for a in args.add_mass]
    from .runfolder import check_out_folder
    from .standard import standard_human

    known = standard_human().body_names
    for body, _kg, _pos in adds:
        if body not in known:
            raise OptionError(f"--add-mass: unknown body {body!r} (bodies: {', '.join(known)})")
    if not (0 <= args.noise <= 20):
        raise OptionError(f"--noise: expected a landmark noise in 0–20 cm, got {args.noise}")
    for name in ("popsize", "generations"):
        if getattr(args, name) < (2 if name == "popsize" else 1):
            raise OptionError(f"--{name}: must be >= {2 if name == 'popsize' else 1}, got {getattr(args, name)}")
    if not (0 < args.sigma0 <= 0.5):
        raise OptionError(f"--sigma0: expected a step size in (0, 0.5], got {args.sigma0}")
    if not (args.duration > 0 and args.dt > 0 and args.cutoff >= 0):
        raise OptionError("--duration and --dt must be > 0 s, --cutoff >= 0 Hz")
    check_out_folder(args.out)
    horizons = tuple(parse_seconds_list(args.horizons, "--horizons")) if args.horizons else ()
    from .loss import LossConfig

    cfg = IdentifyConfig(dt=args.dt, duration=args.duration, device=args.device, cutoff=args.cutoff, horizons=horizons,
                         cma=CMAConfig(popsize=args.popsize, generations=args.generations, sigma0=args.sigma0),
                         parameters=ParameterSpec(bodies=tuple(args.bodies.split(",")) if args.bodies else None,
                                                  mass_only=args.mass_only),
                         change=args.change, bootstrap=args.bootstrap, change_top=args.top,
                         change_generations=args.change_generations, initial_state=not args.no_initial_fit)
    if args.preset:
        cfg.loss = LossConfig.named(args.preset)
    for name, low in (("bootstrap", 0), ("top", 1), ("change_generations", 1)):
        if getattr(args, name) < low:
            raise OptionError(f"--{name.replace('_', '-')}: must be >= {low}, got {getattr(args, name)}")
    IdentifyConfig.from_dict({"dt": cfg.dt, "record_dt": cfg.record_dt, "duration": cfg.duration,
                              "horizons": list(horizons)})  # validates the step ratio and the horizons
    if args.seeds < 1:
        raise OptionError(f"--seeds: must be >= 1, got {args.seeds}")
    from .params import BodyParameters

    BodyParameters(standard_human(), cfg.parameters)  # unknown --bodies fail before any work
    reference = args.reference or ("healthy" if args.noise > 0 else "start")
    res = run_twin(adds, args.noise, args.seeds, cfg, progress=not args.no_progress,
                   log=lambda *a: print(*a, flush=True), reference=reference, weighed=not args.no_weighed,
                   initial=args.initial or ("capture" if args.noise > 0 else "truth"), seed0=args.seed0)
    print_table(res)
    run = new_run_folder("identify", args.out)
    atomic_write_json(run / "summary.json", {"command": "bench identify", **res})
    print(f"wrote {run}/summary.json")
    return 0


__all__ = ["run_twin", "healthy_twin_fit", "make_target", "truth_model", "calibrated_to_world", "main"]
