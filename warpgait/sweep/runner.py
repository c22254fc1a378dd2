"""The sweep driver: checks the spec, prepares the fit folders, runs the fits not yet done (Ray tasks, or in this
process one after another), reports progress, and writes the table, the plots and ``summary.json``.

Sweep folder::

    sweep.toml           the spec of the last run (as given)
    fits.json            the fits: id, axis labels, parameters
    fits/<id>/           one folder per fit (warpgait.sweep.fits)
    results.csv, results.md, plot_<axis>.png, summary.json

Ray: every fit is one task asking for ``cpus_per_fit`` CPUs (and ``gpus_per_fit`` GPUs with device cuda). Ray
retries a task whose worker died up to ``retries`` times (``max_retries``; errors raised by the fit itself only with
``retry_errors``), and the retried fit resumes from its folder. Ctrl-C cancels the tasks (their workers are
stopped), writes the table of what finished and, when this call started Ray, shuts it down.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import platform
import time
from pathlib import Path

from ..errors import OptionError, WarpgaitError
from ..runfolder import RUN_MARKER, atomic_write_json, atomic_write_text, mark_done, mark_running
from .fits import (completed, healthy_digest, read_json, run_fit, run_healthy_fit, run_pack, shares_healthy,
                   write_status)
from .spec import SweepSpec, check_device, check_gpus, load_spec
from .table import Table, plot_axes, write_table

RAY_HINT = "pip install warpgait[cluster]"


def import_ray(what: str = "sweeps run", instead: str = "run the fits in this process with --serial"):
    """The ``ray`` module, or a one-line :class:`WarpgaitError` saying how to install it (``what`` needs Ray; else
    do ``instead``)."""
    try:
        import ray
    except ImportError:
        raise WarpgaitError(f"{what} on Ray, which is not installed: {RAY_HINT} (or pip install 'ray>=2.9'), "
                            f"or {instead}") from None
    return ray


def sweep_folder(spec: SweepSpec) -> Path:
    """The sweep's folder: [sweep] out (or --out), else usd_out/sweep-<name>; refused when it is a file or holds
    another command's run."""
    out = Path(spec.options["out"] or f"usd_out/sweep-{spec.name}")
    if out.exists() and not out.is_dir():
        raise OptionError(f"--out {out}: exists and is not a folder")
    marker = read_json(out / RUN_MARKER) if out.is_dir() else None
    if out.is_dir() and (marker is not None or (out / "summary.json").exists()):
        if not isinstance(marker, dict) or marker.get("command") != "sweep":
            raise OptionError(f"--out {out}: holds another warpgait run (not a sweep); give a new folder")
    return out.resolve()


def task_options(spec: SweepSpec) -> dict:
    """The Ray resources and retry policy of every fit's task."""
    o = spec.options
    cuda = o["device"] == "cuda"
    return {"num_cpus": o["cpus_per_fit"], "num_gpus": o["gpus_per_fit"] if cuda else 0,
            "max_retries": o["retries"], "retry_exceptions": bool(o["retry_errors"])}


def fit_threads(spec: SweepSpec) -> int:
    o = spec.options
    return int(o["threads"] or max(1, round(o["cpus_per_fit"])))


def _prepare(spec: SweepSpec, out: Path) -> tuple:
    """Fit folders (fit.json) and which fits are done already. A fit folder made with other parameters is refused."""
    out.mkdir(parents=True, exist_ok=True)
    mark_running(out, "sweep")
    if spec.source:
        atomic_write_text(out / "sweep.toml", Path(spec.source).read_text(encoding="utf-8"))
    else:
        import tomli_w

        atomic_write_text(out / "sweep.toml", tomli_w.dumps(_toml_clean(spec.raw)))
    atomic_write_json(out / "fits.json", [{"id": f.id, "labels": f.labels, "params": f.params} for f in spec.fits])
    done, todo, resumed = {}, [], []
    for f in spec.fits:
        folder = out / "fits" / f.id
        digest = f.digest(spec.kind)
        meta = read_json(folder / "fit.json")
        if meta is not None and meta.get("digest") != digest:
            raise OptionError(f"{folder}: holds fit {f.id} made with other parameters; give a new --out (or delete "
                              "that folder to refit it)")
        if meta is None:
            atomic_write_json(folder / "fit.json", {"id": f.id, "kind": spec.kind, "digest": digest,
                                                   "labels": f.labels, "params": f.params})
        r = completed(folder, digest)
        if r is not None:
            done[f.id] = r
            continue
        st = read_json(folder / "status.json")
        if isinstance(st, dict) and st.get("state") == "running":
            # this sweep owns the folder and has started nothing yet: the process that wrote it is gone (the sweep
            # that ran it was stopped or its machine went away), so it is neither running nor to be counted so
            write_status(folder, "interrupted", error=f"its sweep stopped while it ran (pid {st.get('pid')} on "
                         f"{st.get('host')}); it resumes from its checkpoints")
            st = {"state": "interrupted"}
        # fits that had started go first: they resume from their checkpoints, and a sweep stopped again loses less
        (resumed if isinstance(st, dict) and st.get("state") == "interrupted" else todo).append(f)
    return done, resumed + todo


def _toml_clean(d):
    if isinstance(d, dict):
        return {k: _toml_clean(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_toml_clean(v) for v in d]
    return d


class _Progress:
    """Counts and progress lines: done / running / failed / queued, and an ETA.

    The ETA is the work left over the fits running at once: each queued fit takes the mean wall time of the fits
    done (this run's and, on a rerun, those done before), each running one that mean less the time it has run
    (from its ``status.json``), shared by as many slots as fits are running. Before any fit is done it reads "–"."""

    def __init__(self, total: int, before: int, todo: int, out: Path, say, interval: float, walls_before=()):
        self.total, self.before, self.todo, self.out, self.say, self.interval = total, before, todo, out, say, interval
        self.t0 = time.perf_counter()
        self.finished = 0
        self.failed = 0
        self.last = self.t0
        self.walls = [float(w) for w in walls_before if isinstance(w, (int, float)) and w > 0]

    def done(self, wall_s) -> None:
        """A fit finished after ``wall_s`` seconds of its own."""
        self.finished += 1
        if isinstance(wall_s, (int, float)) and wall_s > 0:
            self.walls.append(float(wall_s))

    def running(self, pending_ids) -> list:
        """Seconds each running fit has run (its status.json's start; 0 where unreadable)."""
        ran = []
        now = _dt.datetime.now()
        for fid in pending_ids:
            st = read_json(self.out / "fits" / fid / "status.json")
            if isinstance(st, dict) and st.get("state") == "running":
                try:
                    ran.append(max(0.0, (now - _dt.datetime.fromisoformat(st["started"])).total_seconds()))
                except (KeyError, TypeError, ValueError):
                    ran.append(0.0)
        return ran

    def eta(self, queued: int, ran: list) -> float | None:
        """Seconds until the last fit is done, or None while no fit has finished."""
        if not self.walls:
            return None
        mean = sum(self.walls) / len(self.walls)
        work = queued * mean + sum(max(0.0, mean - r) for r in ran)
        return work / max(1, len(ran))

    def line(self, pending_ids, event: str = "") -> None:
        el = time.perf_counter() - self.t0
        left = self.todo - self.finished - self.failed
        ran = self.running(pending_ids)
        queued = max(0, left - len(ran))
        eta = self.eta(queued, ran) if left else None
        tail = (f", ETA {_duration(eta)}" if eta is not None else ", ETA –") if left else ""
        self.say(f"sweep: {self.before + self.finished}/{self.total} done ({self.before} before), {len(ran)} running, "
                 f"{self.failed} failed, {queued} queued; {_duration(el)} elapsed" + tail
                 + (f" — {event}" if event else ""))
        self.last = time.perf_counter()

    def due(self) -> bool:
        return time.perf_counter() - self.last >= self.interval


def progress_of(sp, out_dir: Path, done_before: dict, todo: list, say) -> _Progress:
    return _Progress(len(sp.fits), len(done_before), len(todo), out_dir, say, sp.options["progress_interval"],
                     walls_before=[r.get("wall_s") for r in done_before.values()])


def _duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


def run(spec, address: str | None = None, out=None, device: str | None = None, serial: bool = False,
        num_cpus: int | None = None, gpus_per_fit: float | None = None, pack: int | None = None,
        progress=print) -> Table:
    """Run the sweep ``spec`` (a TOML file path or a dict of its tables) and return its results table
    (:class:`~warpgait.sweep.table.Table`, one row per fit; also written to the sweep folder).

    ``address``: a Ray cluster to join (``"auto"`` or ``"HOST:PORT"``); default: the Ray session this process has
    already started, else a local Ray with ``num_cpus`` (default: this machine's cores). ``serial``: no Ray, the
    fits one after another in this process. ``out``, ``device``, ``gpus_per_fit``, ``pack`` override the spec's
    [sweep] options. ``progress``: called with each progress line (None: quiet)."""
    sp = load_spec(spec, out)
    if device is not None:
        sp.options["device"] = check_device(device, "--device")
    if gpus_per_fit is not None:
        sp.options["gpus_per_fit"] = check_gpus(gpus_per_fit, "--gpus-per-fit")
    if pack is not None:
        if isinstance(pack, bool) or not isinstance(pack, int) or pack < 1:
            raise OptionError(f"--pack: expected a whole number >= 1, got {pack!r}")
        sp.options["pack"] = pack
    if serial and address is not None:
        raise OptionError("--serial runs the fits in this process: it takes no --address")
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 1):
        raise OptionError(f"--cpus: expected a whole number >= 1, got {num_cpus!r}")
    say = progress or (lambda *_: None)
    ray = None if serial else import_ray()  # before any folder is made: a missing Ray is an input error
    out_dir = sweep_folder(sp)
    done_before, todo = _prepare(sp, out_dir)
    say(f"sweep {sp.name}: {len(sp.fits)} {sp.kind} fits, {len(done_before)} done before, {len(todo)} to run; "
        f"folder {out_dir}")
    t0 = time.perf_counter()
    results, failures = {}, {}
    info = {"executor": "serial" if serial else "ray", "threads_per_fit": None if serial else fit_threads(sp)}
    interrupted = False
    try:
        if todo and serial:
            _run_serial(sp, out_dir, todo, results, failures, progress_of(sp, out_dir, done_before, todo, say))
        elif todo:
            info.update(_run_ray(ray, sp, out_dir, todo, results, failures, address, num_cpus,
                                 progress_of(sp, out_dir, done_before, todo, say)))
    except KeyboardInterrupt:
        interrupted = True
    table = _finish(sp, out_dir, done_before, results, failures, info, time.perf_counter() - t0, interrupted)
    if interrupted:
        say(f"sweep {sp.name}: interrupted; {sum(r['state'] == 'done' for r in table.rows)}/{len(table)} fits done "
            f"are kept in {out_dir} (run the same sweep again to continue)")
        raise KeyboardInterrupt
    n_failed = len(failures)
    say(f"sweep {sp.name}: {len(table) - n_failed}/{len(table)} fits done"
        + (f", {n_failed} failed (see results.md)" if n_failed else "") + f"; wrote {out_dir}/")
    return table


def shared_healthy(sp, f, out_dir: Path, shared: dict, start):
    """The healthy fit that ``f`` shares with the other twins of its seed (None if it shares none): ``shared``
    (healthy digest → result) holds those already asked for, else ``start(params, folder)`` makes it; its folder is
    ``<sweep>/healthy/<digest>/``."""
    if not shares_healthy(sp.kind, f.params):
        return None
    hd = healthy_digest(f.params)
    if hd not in shared:
        shared[hd] = start(f.params, out_dir / "healthy" / hd)
    return shared[hd]


def packs(sp, todo: list) -> list:
    """The fits to run, ``[sweep].pack`` at a time (in order): each pack one task, its fits in lockstep."""
    k = int(sp.options.get("pack") or 1)
    return [todo[i:i + k] for i in range(0, len(todo), k)]


def _pack_args(sp, out_dir, pack) -> list:
    return [(f.id, f.digest(sp.kind), f.params, str(out_dir / "fits" / f.id)) for f in pack]


def _collect(pack, outcomes, results, failures, prog, pending=()) -> None:
    """A finished pack's outcomes ((True, record) or (False, one-line error) per fit, as :func:`run_pack`'s) into
    the results and failures, a progress line each (``pending``: the fit ids still running)."""
    for f, (ok, value) in zip(pack, outcomes):
        if ok:
            results[f.id] = value
            prog.done(value.get("wall_s"))
            event = f"{f.id} done in {value['wall_s']:.0f} s" + (
                f" (attempt {value['attempt']})" if value.get("attempt", 1) > 1 else "")
        else:
            failures[f.id] = value
            prog.failed += 1
            event = f"{f.id} failed: {value}"
        prog.line(list(pending), event)


def _run_serial(sp, out_dir, todo, results, failures, prog) -> None:
    shared = {}

    def fit_healthy(params, folder):
        return run_healthy_fit(params, folder, sp.options["device"], sp.options["threads"])

    if int(sp.options.get("pack") or 1) > 1:
        for pack in packs(sp, todo):
            healthy = [shared_healthy(sp, f, out_dir, shared, fit_healthy) for f in pack]
            _collect(pack, run_pack(sp.kind, _pack_args(sp, out_dir, pack), sp.options["device"],
                                    sp.options["threads"], healthy), results, failures, prog)
        return
    for f in todo:
        folder = out_dir / "fits" / f.id
        try:
            healthy = shared_healthy(sp, f, out_dir, shared, fit_healthy)
            results[f.id] = run_fit(sp.kind, f.id, f.digest(sp.kind), f.params, folder, sp.options["device"],
                                    sp.options["threads"], healthy)
            prog.done(results[f.id].get("wall_s"))
            prog.line([], f"{f.id} done in {results[f.id]['wall_s']:.0f} s")
        except WarpgaitError as e:
            failures[f.id] = str(e)
            prog.failed += 1
            prog.line([], f"{f.id} failed: {e}")


def _ray_fit(kind, fit_id, digest, params, folder, device, threads, healthy=None):
    """The Ray task of one fit (a module-level function, so that workers import it from warpgait); ``healthy``:
    the shared healthy fit's record (Ray resolves the healthy task's result before starting this one)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return run_fit(kind, fit_id, digest, params, folder, device, threads, healthy)


def _ray_pack(kind, fits, device, threads, *healthy):
    """The Ray task of a pack of fits in lockstep (:func:`~warpgait.sweep.fits.run_pack`); ``healthy``: each fit's
    shared healthy record or None, as top-level arguments so that Ray resolves them before the task starts."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return run_pack(kind, fits, device, threads, list(healthy))


def _ray_healthy(params, folder, device, threads):
    """The Ray task of a healthy fit that several twins share."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return run_healthy_fit(params, folder, device, threads)


def start_ray(ray, address, num_cpus) -> tuple:
    """(started by this call, cluster description)."""
    started = False
    if address is not None:
        if num_cpus is not None:
            raise OptionError("--cpus is for a local Ray; a cluster joined with --address has its own")
        if ray.is_initialized():
            raise WarpgaitError("Ray is already initialized in this process; call without address to use it")
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise WarpgaitError(f"--address {address}: cannot join the Ray cluster ({str(e).splitlines()[0]})") from None
        started = True
    elif not ray.is_initialized():
        n = num_cpus or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
        ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR,
                 configure_logging=True)
        started = True
    elif num_cpus is not None:
        raise OptionError("--cpus: Ray is already running in this process with its own CPUs")
    res = ray.cluster_resources()
    return started, {"address": address or ("local" if started else "existing session"),
                     "nodes": len([n for n in ray.nodes() if n.get("Alive")]), "cpus": res.get("CPU", 0),
                     "gpus": res.get("GPU", 0)}


def _run_ray(ray, sp, out_dir, todo, results, failures, address, num_cpus, prog) -> dict:
    from ray.exceptions import RayError, RayTaskError

    started, cluster = start_ray(ray, address, num_cpus)
    pending = {}
    try:
        opts = task_options(sp)
        if opts["num_gpus"] and cluster["gpus"] < opts["num_gpus"]:
            raise WarpgaitError(f"--device cuda: each fit asks for {opts['num_gpus']:g} GPU(s) and the Ray cluster "
                                f"has {cluster['gpus']:g}")
        if cluster["cpus"] < opts["num_cpus"]:
            raise WarpgaitError(f"[sweep].cpus_per_fit: each fit asks for {opts['num_cpus']:g} CPUs and the Ray "
                                f"cluster has {cluster['cpus']:g}")
        prog.say(f"sweep {sp.name}: Ray {cluster['address']}, {cluster['nodes']} node(s), {cluster['cpus']:g} CPUs, "
                 f"{cluster['gpus']:g} GPUs; each fit {opts['num_cpus']:g} CPU"
                 + (f", {opts['num_gpus']:g} GPU" if opts["num_gpus"] else "") + f", {fit_threads(sp)} thread(s), "
                 f"{opts['max_retries']} retries")
        remote = ray.remote(_ray_fit)
        pack_remote = ray.remote(_ray_pack)
        healthy_remote = ray.remote(_ray_healthy)
        packed = int(sp.options.get("pack") or 1) > 1
        shared = {}  # healthy digest → the task fitting it (the twins of one seed wait for it, holding no CPU)

        def fit_healthy(params, folder):
            return healthy_remote.options(name=f"warpgait-healthy:{folder.name}", **opts).remote(
                params, str(folder), sp.options["device"], fit_threads(sp))

        for pack in (packs(sp, todo) if packed else [[f] for f in todo]):
            healthy = [shared_healthy(sp, f, out_dir, shared, fit_healthy) for f in pack]
            if packed:
                ref = pack_remote.options(name=f"warpgait-pack:{pack[0].id}+{len(pack) - 1}", **opts).remote(
                    sp.kind, _pack_args(sp, out_dir, pack), sp.options["device"], fit_threads(sp), *healthy)
            else:
                f = pack[0]
                ref = remote.options(name=f"warpgait-fit:{f.id}", **opts).remote(
                    sp.kind, f.id, f.digest(sp.kind), f.params, str(out_dir / "fits" / f.id), sp.options["device"],
                    fit_threads(sp), healthy[0])
            pending[ref] = pack
        if shared:
            prog.say(f"sweep {sp.name}: {len(shared)} healthy fit(s) shared by the twins of each seed "
                     f"({out_dir / 'healthy'})")
        def pending_ids():
            return [f.id for pack in pending.values() for f in pack]

        prog.line(pending_ids(), "started")
        while pending:
            wait = max(0.05, prog.interval - (time.perf_counter() - prog.last))
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=wait)
            for ref in ready:
                pack = pending.pop(ref)
                try:
                    out = ray.get(ref)
                    outcomes = out if packed else [(True, out)]
                except RayTaskError as e:
                    cause = e.cause if getattr(e, "cause", None) is not None else e
                    outcomes = [(False, (str(cause).splitlines() or [type(cause).__name__])[0])] * len(pack)
                except RayError as e:  # the worker died more often than retries allow, or the node was lost
                    msg = f"{type(e).__name__}: {(str(e).splitlines() or [''])[0]}"
                    for f in pack:
                        write_status(out_dir / "fits" / f.id, "failed", error=msg)
                    outcomes = [(False, msg)] * len(pack)
                _collect(pack, outcomes, results, failures, prog, pending_ids())
            if not ready and prog.due():
                prog.line(pending_ids())
    except KeyboardInterrupt:
        prog.say(f"sweep {sp.name}: Ctrl-C: cancelling {len(pending)} unfinished fit(s) …")
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - a task that finished meanwhile cannot be cancelled
                pass
        for f in (g for pack in pending.values() for g in pack):
            st = read_json(out_dir / "fits" / f.id / "status.json")
            if isinstance(st, dict) and st.get("state") == "running":
                write_status(out_dir / "fits" / f.id, "interrupted", error="interrupted (Ctrl-C)")
        raise
    finally:
        if started:
            ray.shutdown()
    return {"ray": cluster, "task_options": task_options(sp)}


def _finish(sp, out_dir, done_before, results, failures, info, wall, interrupted) -> Table:
    rows = []
    for f in sp.fits:
        r = results.get(f.id) or done_before.get(f.id)
        row = {"fit": f.id, **f.labels}
        if r is not None:
            row.update(state="done", attempts=r.get("attempt"), wall_s=r.get("wall_s"), **r["metrics"])
        else:
            st = read_json(out_dir / "fits" / f.id / "status.json") or {}
            state = "failed" if f.id in failures else ("interrupted" if interrupted else "not run")
            row.update(state=state, attempts=st.get("attempt"), wall_s=None,
                       error=failures.get(f.id) or st.get("error"))
        rows.append(row)
    table = Table(rows)
    outputs = write_table(table, out_dir)
    try:
        outputs["plots"] = plot_axes(table, sp.axes or _implicit_axes(sp), sp.metric, out_dir)
    except Exception as e:  # noqa: BLE001 - a plot never fails a sweep; the summary says why it is missing
        outputs["plots"] = {"error": f"{type(e).__name__}: {e}"}
    counts = {"fits": len(rows), "done": sum(r["state"] == "done" for r in rows), "done_before": len(done_before),
              "done_now": len(results), "failed": len(failures),
              "not_finished": sum(r["state"] in ("interrupted", "not run") for r in rows)}
    summary = {"command": "sweep", "name": sp.name, "kind": sp.kind, "spec": sp.source, "folder": str(out_dir),
               "state": "interrupted" if interrupted else ("done" if not failures else "done with failures"),
               **counts, "options": sp.options, "axes": sp.axes, "metric": sp.metric, **info,
               "wall_s": wall, "finished": _dt.datetime.now().isoformat(timespec="seconds"), "host": platform.node(),
               "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
               "outputs": outputs, "table": rows}
    from ..pipeline import versions

    summary["versions"] = versions()
    try:
        import ray

        summary["versions"]["ray"] = ray.__version__
    except ImportError:
        pass
    atomic_write_json(out_dir / "summary.json", summary)
    if not interrupted:
        mark_done(out_dir, "sweep")
    return table


def _implicit_axes(sp) -> dict:
    """For an explicit fit list: every label that takes more than one value, its values in order of appearance."""
    axes = {}
    for f in sp.fits:
        for k, v in f.labels.items():
            axes.setdefault(k, [])
            if v not in axes[k]:
                axes[k].append(v)
    return {k: v for k, v in axes.items() if len(v) > 1}
