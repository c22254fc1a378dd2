"""One fit of a sweep, run into its own folder (the same code in a Ray worker and in-process).

Fit folder (``<sweep>/fits/<id>/``)::

    fit.json        kind, parameters and their digest (written by the driver before the fit is started)
    status.json     running | done | failed | interrupted, with pid, host, attempt (rewritten atomically)
    log.txt         the fit's log lines and anything it printed
    checkpoints/    twin: every CMA-ES stage's journal, every generation (warpgait.optimize)
    run/            optimize / convert: the run folder `warpgait optimize` / `warpgait capture` writes
    result.json     written last, atomically: {"complete": true, "digest", "metrics", "result", …}

A fit is *done* when ``result.json`` is complete and its digest is the fit's: a rerun skips it. A fit started again
(a retry after its worker died, or a rerun after Ctrl-C) resumes from what its folder holds: a twin's CMA-ES stages
from their checkpoints (to the same result, :mod:`warpgait.optimize`), an optimize run with ``--resume``; a
conversion (no checkpoints) starts over.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import shutil
import sys
import threading
import time
import traceback
from pathlib import Path

from ..errors import WarpgaitError
from ..runfolder import atomic_write_json
from ..twin import TWIN_CASES




class FitFailed(WarpgaitError):
    """A fit that stopped on an error (the message is one line naming the fit)."""


def _now() -> str:
    return _dt.datetime.now().isoformat(timespec="seconds")


def read_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def completed(folder: Path, digest: str) -> dict | None:
    """The fit's result when its folder holds a complete one made with ``digest``, else None."""
    r = read_json(Path(folder) / "result.json")
    if isinstance(r, dict) and r.get("complete") is True and r.get("digest") == digest:
        return r
    return None


def write_status(folder: Path, state: str, **extra) -> dict:
    old = read_json(Path(folder) / "status.json") or {}
    st = {**{k: old[k] for k in ("attempt", "pid", "host", "started") if k in old}, "state": state, "time": _now(),
          **extra}
    atomic_write_json(Path(folder) / "status.json", st)
    return st


def device_name(device: str) -> str:
    """The Warp device a fit runs on: ``cpu``, or the first GPU Ray made visible to its worker."""
    return "cuda:0" if device == "cuda" else "cpu"


class _ThreadStdout:
    """``sys.stdout`` while fits run: each thread's writes go to its fit's log (the fits of a pack are threads of
    one process, :func:`run_pack`), any other thread's to the stdout it replaced."""

    def __init__(self, fallback):
        self.fallback = fallback
        self.local = threading.local()

    def _target(self):
        return getattr(self.local, "target", None) or self.fallback

    def write(self, text):
        return self._target().write(text)

    def flush(self):
        return self._target().flush()

    def __getattr__(self, name):
        return getattr(self._target(), name)


_STDOUT_LOCK = threading.Lock()


@contextlib.contextmanager
def _thread_stdout(logf):
    """What this thread prints goes to ``logf`` (other threads' output is untouched)."""
    with _STDOUT_LOCK:
        if not isinstance(sys.stdout, _ThreadStdout):
            sys.stdout = _ThreadStdout(sys.stdout)
        proxy = sys.stdout
    saved = getattr(proxy.local, "target", None)
    proxy.local.target = logf
    try:
        yield
    finally:
        proxy.local.target = saved


@contextlib.contextmanager
def _cpu_threads(threads: int | None):
    """``WARPGAIT_CPU_THREADS`` = ``threads`` inside (restored after; None: left as it is)."""
    saved = os.environ.get("WARPGAIT_CPU_THREADS")
    if threads is not None:
        os.environ["WARPGAIT_CPU_THREADS"] = str(threads)
    try:
        yield
    finally:
        if threads is not None:
            if saved is None:
                os.environ.pop("WARPGAIT_CPU_THREADS", None)
            else:
                os.environ["WARPGAIT_CPU_THREADS"] = saved


@contextlib.contextmanager
def _fit_context(folder: Path, threads: int | None):
    """A fit's surroundings: ``WARPGAIT_CPU_THREADS`` = ``threads`` (None: as it is, which a pack sets once for its
    fits) and the folder's ``log.txt`` open for appending; yields ``log(*args)``, and what the fit's thread prints
    goes there too."""
    with _cpu_threads(threads), open(Path(folder) / "log.txt", "a", encoding="utf-8") as logf:
        def log(*a):
            print(*a, file=logf, flush=True)

        with _thread_stdout(logf):
            yield log


def run_fit(kind: str, fit_id: str, digest: str, params: dict, folder, device: str = "cpu",
            threads: int | None = None, healthy: dict | None = None) -> dict:
    """Run one fit into ``folder`` (see the module docstring) and return its result record (as ``result.json``).
    A fit already complete there returns its stored record. Errors are raised after status.json says failed.
    ``healthy``: a twin's shared healthy fit (:func:`run_healthy_fit`'s record)."""
    folder = Path(folder)
    done = completed(folder, digest)
    if done is not None:
        return done
    folder.mkdir(parents=True, exist_ok=True)
    old = read_json(folder / "status.json") or {}
    attempt = int(old.get("attempt", 0)) + 1
    found = sorted(str(p.relative_to(folder)) for p in folder.glob("**/*.ckpt"))
    if kind == "optimize" and (folder / "run" / "inputs.json").is_file():
        found.append("run/ (resumed)")
    write_status(folder, "running", attempt=attempt, pid=os.getpid(), host=platform.node(), started=_now(),
                 resumed_from=found)
    t0 = time.perf_counter()
    try:
        with _fit_context(folder, threads) as log:
            log(f"--- attempt {attempt} on {platform.node()} pid {os.getpid()} at {_now()}"
                + (f"; resuming from {', '.join(found)}" if found else ""))
            extra = {} if healthy is None else {"healthy": healthy}
            result, metrics = _KINDS[kind](params, folder, device_name(device), log, **extra)
    except BaseException as e:
        interrupted = isinstance(e, KeyboardInterrupt)
        msg = "interrupted" if interrupted else (str(e).splitlines() or [type(e).__name__])[0]
        write_status(folder, "interrupted" if interrupted else "failed", error=msg,
                     **({} if interrupted or isinstance(e, WarpgaitError) else {"traceback": traceback.format_exc()}))
        if interrupted or not isinstance(e, WarpgaitError):
            raise
        raise FitFailed(f"fit {fit_id}: {msg}") from None
    record = {"complete": True, "fit": fit_id, "kind": kind, "digest": digest, "metrics": metrics,
              "result": result, "attempt": attempt, "resumed_from": found, "host": platform.node(),
              "device": device_name(device), "threads": threads, "wall_s": time.perf_counter() - t0,
              "finished": _now()}
    atomic_write_json(folder / "result.json", record)
    write_status(folder, "done", wall_s=record["wall_s"])
    return record


def run_pack(kind: str, fits: list, device: str = "cpu", threads: int | None = None, healthy: list | None = None,
             wait_s: float = 0.5) -> list:
    """Several fits in lockstep in this process (:class:`warpgait.lockstep.Lockstep`: their batch evaluations share
    simulations, each fit's numbers as alone), each into its own folder as :func:`run_fit`. ``fits``: (fit id,
    digest, params, folder) each; ``healthy``: each one's shared healthy record or None. Returns per fit ``(True,
    record)`` or ``(False, one-line error)`` for a fit that raised a :class:`~warpgait.errors.WarpgaitError`; any
    other error is raised after every fit has finished."""
    from ..lockstep import Lockstep

    healthy = list(healthy) if healthy is not None else [None] * len(fits)

    def job(k):
        fit_id, digest, params, folder = fits[k]

        def go():
            try:
                return True, run_fit(kind, fit_id, digest, params, folder, device, None, healthy[k])
            except WarpgaitError as e:
                return False, (str(e).splitlines() or [type(e).__name__])[0]
        return go

    with _cpu_threads(threads):
        return Lockstep(wait_s=wait_s).run([job(k) for k in range(len(fits))])


# ---- kinds ---------------------------------------------------------------------------------------

def _identify_config(params: dict, device: str):
    from ..identify import IdentifyConfig

    cfg = IdentifyConfig.from_dict(params["config"], "config")
    cfg.device = device
    return cfg


def twin_add_mass(params: dict) -> list:
    from ..arguments import parse_add_mass

    if params.get("case") is not None:
        return TWIN_CASES[params["case"]]
    return [parse_add_mass(a) for a in params["add_mass"]]


def run_twin_fit(params: dict, folder: Path, device: str, log, healthy: dict | None = None) -> tuple:
    """A twin experiment of one seed (:func:`warpgait.twin.run_twin`), its stages checkpointed in the folder.
    ``healthy``: the shared healthy fit's record (:func:`run_healthy_fit`) to explain the pathological walk from."""
    from ..twin import run_twin

    cfg = _identify_config(params, device)
    shared = None if healthy is None else {params["seed"]: healthy_body_fit(healthy)}
    if params.get("healthy_model"):
        shared = {params["seed"]: given_healthy_fit(params["healthy_model"])}
    r = run_twin(twin_add_mass(params), params["noise_cm"], 1, cfg, height=params["height"], mass=params["mass"],
                 progress=False, log=log, reference=params["reference"], weighed=params["weighed"],
                 initial=params["initial"], seed0=params["seed"], checkpoint_dir=folder / "checkpoints",
                 healthy_fits=shared)
    if healthy is not None:
        r["shared_healthy"] = {"folder": healthy["folder"], "digest": healthy["digest"],
                               "evaluations": healthy["evaluations"]}
    if params.get("healthy_model"):
        r["given_healthy"] = params["healthy_model"]
    return r, twin_metrics(r)


def given_healthy_fit(path):
    """The :class:`~warpgait.identify.BodyFit` of a healthy fit made before (the ``healthy_model`` file): its model,
    no loss or history of its own."""
    from ..identify import BodyFit
    from ..model import Model

    return BodyFit("healthy", Model.load_json(path), None, float("nan"), {}, [], 0, 0.0, None, [])


# ---- the healthy fit twins of one seed share --------------------------------------------------------

#: twin parameters that do not change the healthy fit (the hidden weight)
CASE_KEYS = ("case", "add_mass")


def shares_healthy(kind: str, params: dict) -> bool:
    """Whether a fit explains its walk from a healthy fit that other fits of the sweep can share."""
    return kind == "twin" and params.get("reference") == "healthy" and not params.get("healthy_model")


def healthy_params(params: dict) -> dict:
    """What defines a twin's healthy fit: its parameters without the hidden weight."""
    return {k: v for k, v in params.items() if k not in CASE_KEYS}


def healthy_digest(params: dict) -> str:
    import hashlib

    text = json.dumps({"kind": "twin-healthy", "params": healthy_params(params)}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_healthy_fit(params: dict, folder, device: str = "cpu", threads: int | None = None) -> dict:
    """The healthy fit of a twin's seed into ``folder`` (``<sweep>/healthy/<digest>/``: ``healthy.json`` written
    last, atomically, with the fitted model; ``checkpoints/`` every generation, so a killed worker's retry resumes
    it), or the one already there. Returns its record (JSON-able: it travels to the twins that share it)."""
    from ..twin import healthy_twin_fit

    folder = Path(folder)
    digest = healthy_digest(params)
    done = read_json(folder / "healthy.json")
    if isinstance(done, dict) and done.get("complete") is True and done.get("digest") == digest:
        return done
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / "params.json", {"digest": digest, "params": healthy_params(params)})
    t0 = time.perf_counter()
    with _fit_context(folder, threads) as log:
        fit = healthy_twin_fit(params["noise_cm"], params["seed"], _identify_config(params, device_name(device)),
                               height=params["height"], mass=params["mass"], progress=False, log=log,
                               weighed=params["weighed"], initial=params["initial"],
                               checkpoint_dir=folder / "checkpoints")
    record = {"complete": True, "digest": digest, "folder": str(folder), "model": fit.model.to_dict(),
              "loss": fit.loss, "terms": fit.terms, "evaluations": fit.evaluations, "fell": fit.fell,
              "wall_s": time.perf_counter() - t0, "host": platform.node(), "finished": _now()}
    atomic_write_json(folder / "healthy.json", record)
    return record


def healthy_body_fit(record: dict):
    """The :class:`~warpgait.identify.BodyFit` of a :func:`run_healthy_fit` record (its model exactly: JSON
    floats round-trip)."""
    from ..identify import BodyFit
    from ..model import Model

    return BodyFit("healthy", Model.from_dict(record["model"], "shared healthy fit"), None, record["loss"],
                   record["terms"], [], record["evaluations"], record["wall_s"], None, [], fell=record["fell"])


def twin_metrics(r: dict) -> dict:
    """A twin result's table columns: the largest per-segment error of the recovered change, the weighted
    segments' relative errors, the largest Δ elsewhere, Δ (and SD) per segment."""
    run = r["runs"][0]
    truth = r["truth_added_kg"]
    rec, sd = run["recovered_kg"], run["sd_kg"]
    rel = run["relative_error"]
    covered = [v for n, v in run["truth_within_2sd"].items() if v is not None and n in truth]
    m = {"max_error_kg": max(abs(rec[n] - truth.get(n, 0.0)) for n in rec),
         "max_abs_rel_error": max(abs(v) for v in rel.values()) if rel else None,
         "max_other_abs_kg": max([abs(v) for n, v in rec.items() if n not in truth] + [0.0]),
         "largest_body": run["largest_body"], "largest_on_weighted": run["largest_on_weighted"],
         "truth_within_2sd": f"{sum(covered)}/{len(covered)}" if covered else None,
         "loss": run["loss"], "fell": run["fell"], "evaluations": run["evaluations"]}
    for n in rec:
        m[f"dmass_{n}_kg"] = rec[n]
    for n in rec:
        m[f"sd_{n}_kg"] = sd[n]
    return m


def run_optimize_fit(params: dict, folder: Path, device: str, log) -> tuple:
    """``warpgait optimize`` into ``folder/run`` (resumed with ``--resume`` when an earlier attempt made it)."""
    from ..pipeline import run_optimize

    run = folder / "run"
    if (run / "inputs.json").is_file() and (run / "config.toml").is_file():
        s = run_optimize(None, None, 0, 0, resume=run, progress=False, log=log)
    else:
        if run.exists():  # an attempt killed before its inputs were written: nothing in it to resume
            shutil.rmtree(run)
        s = run_optimize(params["healthy"], params["pathological"], params["height"], params["mass"], params["sex"],
                         _identify_config(params, device), out=run, controller=params["controller"],
                         mode=params["mode"], progress=False, log=log, weighed=params["weighed"])
    diff = s["difference"]
    top = max(diff, key=lambda d: abs(d["dmass_kg"]))
    m = {"largest_dmass_body": top["body"], "largest_abs_dmass_kg": abs(top["dmass_kg"]),
         **{f"{k}_loss": f["loss"] for k, f in s["fits"].items()}}
    for d in diff:
        m[f"dmass_{d['body']}_kg"] = d["dmass_kg"]
    for d in diff:
        m[f"sd_{d['body']}_kg"] = d.get("dmass_sd_kg")
    result = {k: s[k] for k in ("difference", "largest_dmass_body", "uncertainty", "wall_time_s", "run_folder")}
    result["fits"] = {k: {kk: f[kk] for kk in ("loss", "fell", "evaluations", "masses_kg")} for k, f in s["fits"].items()}
    return result, m


def run_convert_fit(params: dict, folder: Path, device: str, log) -> tuple:
    """``warpgait capture`` into ``folder/run`` (from the start: a conversion has no checkpoints), run as its own
    process — the command line is the capture stage's one entry point, and stages do not import the CLI."""
    import subprocess
    import sys

    run = folder / "run"
    if run.exists():
        shutil.rmtree(run)
    argv = ["capture", *params["file"], "--height", str(params["height"]), "--mass", str(params["mass"]),
            "--sex", params["sex"], "--dt", repr(params["dt"]), "--cutoff", repr(params["cutoff"]),
            "--iterations", str(params["iterations"]),
            "--calibration-generations", str(params["calibration_generations"]),
            "--extra-seconds", repr(params["extra_seconds"]), "--out", str(run)]
    if not params["denoise"]:
        argv.append("--no-denoise")
    p = subprocess.run([sys.executable, "-m", "warpgait.cli", *argv], capture_output=True, text=True)
    if p.returncode != 0 or not (run / "summary.json").is_file():
        last = (p.stderr.strip().splitlines() or p.stdout.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        raise WarpgaitError(f"capture {' '.join(argv[1:])}: {last}")
    s = json.loads((run / "summary.json").read_text())
    sim = s["simulation"]
    rms = s["tracking_rms_rad"]["joints"]
    m = {"steps_found": s["steps_found"], "walks": not sim["terminated"],
         "termination_time_s": sim.get("termination_time_s"), "termination_reason": sim.get("termination_reason"),
         "rescued": s["conversion"].get("rescued"),
         "tracking_rms_mean_rad": sum(rms.values()) / len(rms) if rms else None}
    result = {k: s[k] for k in ("input", "steps_found", "simulation", "tracking_rms_rad", "wall_time_s")}
    result["run_folder"] = str(run)
    return result, m


_KINDS = {"twin": run_twin_fit, "optimize": run_optimize_fit, "convert": run_convert_fit}
