"""warpgait sweep on a local Ray with 2 CPUs: the same numbers as the fits run alone, a killed worker's fit retried
to the same result, reruns skipping done fits, one-line spec errors, and the sharded generation evaluator bit for
bit equal to one process. The twins are tiny (0.6–1 s walks, a few small generations) but run the real method."""

from __future__ import annotations

import copy
import json
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from warpgait.errors import OptionError, WarpgaitError  # noqa: E402
from warpgait.sweep import load_spec, run, task_options  # noqa: E402

#: the smallest IdentifyConfig that still runs the whole sparse change search (hypotheses, change fit)
TINY = {"duration": 0.6, "initial_state": False, "bootstrap": 0, "change_top": 1, "change_generations": 2,
        "change_popsize": 4, "hypothesis_state_generations": 1, "hypothesis_state_popsize": 2,
        "hypothesis_chaos_samples": 1, "cma": {"popsize": 4, "generations": 2, "sigma0": 0.1},
        "parameters": {"mass_only": True}}


def spec(axes=None, fits=None, config=None, **sweep):
    d = {"sweep": {"kind": "twin", "name": "t", "progress_interval": 2.0, **sweep},
         "base": {"noise_cm": 0.0, "weighed": False, "config": copy.deepcopy(config or TINY)}}
    if axes is not None:
        d["axes"] = axes
    if fits is not None:
        d["fits"] = fits
    return d


def direct(case: str, seed: int, config: dict) -> dict:
    """The same twin fit run alone in this process, without Ray and without the sweep's code."""
    from warpgait.identify import IdentifyConfig
    from warpgait.sweep import TWIN_CASES
    from warpgait.twin import run_twin

    cfg = IdentifyConfig.from_dict(config)
    cfg.device = "cpu"
    return run_twin(TWIN_CASES[case], 0.0, 1, cfg, progress=False, log=lambda *a: None, reference="start",
                    weighed=False, initial="truth", seed0=seed)


def numbers(run_row: dict) -> dict:
    """What a fit found (everything but wall times)."""
    return {k: run_row[k] for k in ("recovered_kg", "sd_kg", "loss", "fell", "evaluations", "selected", "position",
                                    "hypotheses", "largest_body")}


@pytest.fixture(scope="module")
def session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    yield ray
    ray.shutdown()


def test_six_fit_sweep_matches_fits_run_alone_and_rerun_skips(session, tmp_path):
    lines = []
    s = spec(axes={"case": ["shank", "forearm", "trunk"], "seed": [0, 1]})
    table = run(s, out=tmp_path / "sw", progress=lines.append)
    assert len(table) == 6 and all(r["state"] == "done" for r in table)
    for r in table:
        stored = json.loads((tmp_path / "sw" / "fits" / r["fit"] / "result.json").read_text())
        alone = direct(r["case"], int(r["seed"]), TINY)
        assert numbers(stored["result"]["runs"][0]) == numbers(alone["runs"][0]), r["fit"]
        assert r["dmass_shank_r_kg"] == alone["runs"][0]["recovered_kg"]["shank_r"]
        assert stored["host"] and stored["attempt"] == 1
    # outputs: table, plots per axis, summary
    out = tmp_path / "sw"
    for name in ("results.csv", "results.md", "plot_case.png", "plot_seed.png", "summary.json", "sweep.toml"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["done"] == 6 and summary["failed"] == 0 and summary["executor"] == "ray"
    assert (out / "results.csv").read_text().splitlines()[0].startswith("fit,case,seed,state,attempts,wall_s")
    assert any("done" in line and "ETA" in line for line in lines)
    # rerun: nothing runs again, the same table
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("fits/*/result.json")}
    lines.clear()
    again = run(s, out=out, progress=lines.append)
    assert "6 done before, 0 to run" in lines[0]
    assert {p: p.stat().st_mtime_ns for p in out.glob("fits/*/result.json")} == mtimes
    assert [r["dmass_shank_r_kg"] for r in again] == [r["dmass_shank_r_kg"] for r in table]
    # a fit folder made with other parameters is never taken for this fit's
    changed = spec(axes={"case": ["shank", "forearm", "trunk"], "seed": [0, 1]},
                   config={**TINY, "change_generations": 3})
    with pytest.raises(OptionError, match="made with other parameters"):
        run(changed, out=out, progress=None)


def test_killed_worker_is_retried_and_resumes_to_the_same_result(session, tmp_path):
    from warpgait.optimize import _CK_TAG
    from warpgait.runfolder import read_sealed

    cfg = {**TINY, "duration": 1.0, "change_generations": 40}
    s = spec(fits=[{"id": "victim", "case": "shank", "seed": 3}], config=cfg, retries=2)
    folder = tmp_path / "sw" / "fits" / "victim"
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("table", run(s, out=tmp_path / "sw", progress=None)))
    th.start()
    ck = folder / "checkpoints" / "seed3" / "pathological-change.ckpt"
    deadline = time.time() + 240
    killed = None
    while time.time() < deadline and th.is_alive():
        try:
            gens = len(json.loads(read_sealed(ck, _CK_TAG, ValueError, "checkpoint"))["generations"])
        except (ValueError, OSError):
            gens = 0
        if gens >= 3:
            st = json.loads((folder / "status.json").read_text())
            assert st["state"] == "running" and st["attempt"] == 1
            killed = st["pid"]
            os.kill(killed, signal.SIGKILL)
            break
        time.sleep(0.05)
    th.join(300)
    assert killed is not None, "the fit finished before it could be killed"
    row = out["table"].row("victim")
    assert row["state"] == "done" and row["attempts"] == 2
    stored = json.loads((folder / "result.json").read_text())
    assert stored["resumed_from"] == ["checkpoints/seed3/pathological-change.ckpt"]
    assert "attempt 2" in (folder / "log.txt").read_text()
    alone = direct("shank", 3, cfg)
    assert numbers(stored["result"]["runs"][0]) == numbers(alone["runs"][0])


def test_twins_of_one_seed_share_one_healthy_fit(session, tmp_path):
    """With reference = healthy the twins of a seed explain their walks from one healthy fit, fitted once per seed
    (a Ray task they wait for; in order with --serial) and giving the numbers of each fit run alone."""
    from warpgait.identify import IdentifyConfig
    from warpgait.sweep import TWIN_CASES
    from warpgait.twin import run_twin

    s = spec(axes={"case": ["shank", "forearm"], "seed": [1]})
    s["base"].update(reference="healthy")
    for serial in (False, True):
        out = tmp_path / ("serial" if serial else "ray")
        table = run(copy.deepcopy(s), out=out, progress=None, serial=serial)
        assert all(r["state"] == "done" for r in table)
        shared = list((out / "healthy").glob("*/healthy.json"))
        assert len(shared) == 1
        h = json.loads(shared[0].read_text())
        for case in ("shank", "forearm"):
            cfg = IdentifyConfig.from_dict(TINY)
            cfg.device = "cpu"
            alone = run_twin(TWIN_CASES[case], 0.0, 1, cfg, progress=False, log=lambda *a: None, reference="healthy",
                             weighed=False, initial="truth", seed0=1)["runs"][0]
            fit = next(r for r in table if r["case"] == case)["fit"]
            got = json.loads((out / "fits" / fit / "result.json").read_text())["result"]
            assert got["shared_healthy"]["digest"] == h["digest"]
            row = got["runs"][0]
            assert row["evaluations"] + h["evaluations"] == alone["evaluations"]
            keys = [k for k in numbers(alone) if k != "evaluations"]
            assert {k: row[k] for k in keys} == {k: alone[k] for k in keys}, case
            assert row["healthy_fit_minus_start_kg"] == alone["healthy_fit_minus_start_kg"]
    # a healthy fit made before, given as a model file: no healthy fit in the sweep, the same numbers
    from warpgait.model import Model

    Model.from_dict(h["model"]).save_json(tmp_path / "healthy_model.json")
    s["base"].update(healthy_model=str(tmp_path / "healthy_model.json"))
    out = tmp_path / "given"
    table = run(copy.deepcopy(s), out=out, progress=None, serial=True)
    assert all(r["state"] == "done" for r in table) and not (out / "healthy").exists()
    for case in ("shank", "forearm"):
        fit = next(r for r in table if r["case"] == case)["fit"]
        got = json.loads((out / "fits" / fit / "result.json").read_text())["result"]
        before = json.loads((tmp_path / "serial" / "fits" / fit / "result.json").read_text())["result"]
        assert got["given_healthy"] == str(tmp_path / "healthy_model.json") and "shared_healthy" not in got
        keys = [k for k in numbers(got["runs"][0]) if k != "evaluations"]
        assert {k: got["runs"][0][k] for k in keys} == {k: before["runs"][0][k] for k in keys}, case


def small_problem(body: str, kg: float, seconds: float):
    """A mass-only fit problem on the canonical walk: (parameterization, BodyEvaluator arguments) for a target walked
    ``seconds`` by the standard model with ``kg`` on ``body``, scored over 0.6 s."""
    from warpgait.engine import Engine, SimOptions
    from warpgait.loss import LossConfig, Target
    from warpgait.params import BodyParameters, ParameterSpec
    from warpgait.standard import standard_human
    from warpgait.walks import canonical_walk, walk_initial_state

    model = standard_human()
    ctrl = canonical_walk()
    opts = SimOptions(dt=1 / 1200)
    q0, v0 = walk_initial_state(model, ctrl, options=opts, device="cpu")
    eng = Engine(model.with_added_mass(body, kg), opts, controller=ctrl, device="cpu")
    eng.reset(q0, v0)
    target = Target.from_recording(eng.simulate(seconds, record_dt=1 / 24), name="t").resampled(1 / 24, 0.6)
    P = BodyParameters(model, ParameterSpec(mass_only=True))
    return P, (P, ctrl, target, opts, LossConfig(), 1 / 24, 0.6)


def test_sharded_generation_is_bit_identical_to_one_process(session):
    from warpgait.optimize import CMAConfig, minimize
    from warpgait.population import BodyEvaluator
    from warpgait.sweep import ShardedEvaluator, shard_edges

    assert shard_edges(7, 3) == [(0, 2), (2, 5), (5, 7)] and shard_edges(1, 4) == [(0, 1)]
    P, args = small_problem("shank_r", 2.3, 1.0)
    X = np.random.default_rng(0).uniform(0, 1, (7, P.dim))
    one = BodyEvaluator(*args, device="cpu", threads=1)
    with ShardedEvaluator(*args, device="cpu", shards=2) as sharded:
        assert len(set(sharded.pids())) == 2 and os.getpid() not in sharded.pids()
        a, b = one(X), sharded(X)
        assert np.array_equal(a.loss, b.loss) and np.array_equal(a.terms, b.terms) and np.array_equal(a.fell, b.fell)
        cfg = CMAConfig(popsize=6, generations=2, seed=4, sigma0=0.1)
        r1 = minimize(lambda Z: one(Z).loss, P.x0, cfg, progress=False)
        r2 = minimize(sharded.losses, P.x0, cfg, progress=False)
    assert np.array_equal(r1.x_best, r2.x_best) and r1.f_best == r2.f_best
    assert [h["best"] for h in r1.history] == [h["best"] for h in r2.history]


def test_sharded_bootstrap_weights_and_a_whole_identification_equal_one_process(session):
    """Frame-weighted (bootstrap replica) batches cut per shard, and a whole twin identification with
    ``shards`` — initial-state stages, the hypothesis ranking (whose parameterization changes between calls in the
    caller), the change fit with bootstrap replicas — gives exactly the numbers of one process."""
    from warpgait.population import BodyEvaluator
    from warpgait.sweep import ShardedEvaluator
    from warpgait.sweep.sharded import ShardPool, close_shared_pools

    P, args = small_problem("forearm_r", 1.5, 0.8)
    fw = np.random.default_rng(1).uniform(0, 2, (3, args[2].num_frames))
    X = np.random.default_rng(2).uniform(0, 1, (9, P.dim))
    one = BodyEvaluator(*args, device="cpu", frame_weights=fw, threads=1)
    pool = ShardPool(2, device="cpu")
    try:
        with ShardedEvaluator(*args, device="cpu", frame_weights=fw, pool=pool) as sharded:
            a, b = one(X), sharded(X)
            assert np.array_equal(a.loss, b.loss) and np.array_equal(a.terms, b.terms)
            with pytest.raises(OptionError, match="equal replica blocks"):
                sharded(X[:8])
        assert pool.actors  # a shared pool outlives its evaluators
    finally:
        pool.close()
    cfg = {**TINY, "initial_state": True, "initial_state_generations": 1, "bootstrap": 2, "change_top": 2,
           "hypothesis_chaos_samples": 2}
    alone = direct("forearm", 1, cfg)
    try:
        spread = direct("forearm", 1, {**cfg, "shards": 2})
    finally:
        close_shared_pools()
    assert numbers(spread["runs"][0]) == numbers(alone["runs"][0])


def test_a_failing_fit_is_recorded_not_retried_and_the_others_go_on(session, tmp_path):
    junk = tmp_path / "junk.csv"
    junk.write_text("not,a,capture\n1,2\n")
    s = {"sweep": {"kind": "convert", "name": "c", "retries": 3},
         "base": {"height": 1.7, "mass": 65.0}, "fits": [{"id": "junk", "file": str(junk)}]}
    table = run(s, out=tmp_path / "c", progress=None)
    row = table.row("junk")
    assert row["state"] == "failed" and row["attempts"] == 1 and "\n" not in row["error"]
    assert row["error"].startswith("fit junk: ") and str(junk) in row["error"]
    st = json.loads((tmp_path / "c" / "fits" / "junk" / "status.json").read_text())
    assert st["state"] == "failed" and st["attempt"] == 1
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary["failed"] == 1 and summary["state"] == "done with failures"


def test_gpu_tasks_ask_for_gpus_and_refuse_a_cluster_without_them(session, tmp_path):
    s = load_spec(spec(axes={"case": ["shank"]}, device="cuda", gpus_per_fit=0.25, cpus_per_fit=2, retries=4))
    assert task_options(s) == {"num_cpus": 2, "num_gpus": 0.25, "max_retries": 4, "retry_exceptions": False}
    assert task_options(load_spec(spec(axes={"case": ["shank"]})))["num_gpus"] == 0
    with pytest.raises(WarpgaitError, match="asks for 0.5 GPU.*cluster has 0"):
        run(spec(axes={"case": ["shank"]}), out=tmp_path / "g", device="cuda", gpus_per_fit=0.5, progress=None)


@pytest.mark.parametrize("bad, field", [
    ({"sweep": {"name": "x"}}, "[sweep].kind: missing"),
    ({"sweep": {"kind": "fit"}}, "[sweep].kind: expected one of twin, optimize, convert"),
    ({"sweep": {"kind": "twin", "retires": 2}}, "[sweep].retires: unknown option"),
    ({"sweep": {"kind": "twin", "gpus_per_fit": 1.5}}, "[sweep].gpus_per_fit: expected a fraction"),
    ({"sweep": {"kind": "twin", "pack": 1.5}}, "[sweep].pack: expected a whole number"),
    ({"sweep": {"kind": "twin"}, "axes": {"seed": 3}}, "[axes].seed: expected a non-empty list"),
    ({"sweep": {"kind": "twin"}, "axes": {"seeds": [1]}}, "[axes].seeds: not a parameter of a twin fit"),
    ({"sweep": {"kind": "twin"}, "axes": {"case": ["knee"]}}, "case: unknown case 'knee'"),
    ({"sweep": {"kind": "twin"}, "base": {"case": "shank", "config": {"cma": {"popsize": 1}}}, "axes": {"seed": [0]}},
     "config.cma.popsize: expected a whole number >= 2"),
    ({"sweep": {"kind": "twin"}, "base": {"case": "shank", "noise_cm": 30}, "axes": {"seed": [0]}},
     "noise_cm: expected a landmark noise in 0–20 cm"),
    ({"sweep": {"kind": "twin"}, "base": {"case": "shank"}}, "no fits"),
    ({"sweep": {"kind": "twin"}, "fits": [{"id": "a", "case": "shank"}, {"id": "a", "case": "trunk"}]},
     "two fits have the id 'a'"),
    ({"sweep": {"kind": "optimize"}, "fits": [{"pathological": "nope.csv", "healthy": "nope.csv"}]},
     "healthy: capture file not found"),
    ({"sweep": {"kind": "convert"}, "fits": [{"file": []}]}, "file: expected a file name"),
    ({"sweep": {"kind": "twin"}, "grid": {}}, "grid: unknown table"),
    ({"sweep": {"kind": "twin"}, "base": {"case": "shank", "healthy_model": "nope.json", "reference": "healthy"},
      "axes": {"seed": [0]}}, "healthy_model: model file not found"),
    ({"sweep": {"kind": "twin"}, "base": {"case": "shank", "healthy_model": "nope.json"}, "axes": {"seed": [0]}},
     "healthy_model: needs reference = \"healthy\""),
])
def test_spec_errors_name_the_field(bad, field):
    with pytest.raises(OptionError) as e:
        load_spec(bad)
    assert field in str(e.value) and "\n" not in str(e.value)


def test_cli_errors_are_one_line_with_exit_code_2(tmp_path, capsys, monkeypatch):
    from warpgait.cli import main

    f = tmp_path / "bad.toml"
    f.write_text('[sweep]\nkind = "twin"\n[axes]\nseed = [0, 1\n')
    assert main(["sweep", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"warpgait sweep: error: {f}: not valid TOML") and "\n" not in err
    f.write_text('[sweep]\nkind = "twin"\n[base]\ncase = "shank"\n[axes]\nseed = [0]\n')
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install warpgait[cluster]" in err and "\n" not in err
    assert main(["optimize", "--shards", "2", "--no-progress", "--out", str(tmp_path / "opt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--shards runs on Ray, which is not installed" in err and "\n" not in err
    assert not (tmp_path / "opt").exists()


def test_import_warpgait_does_not_import_ray():
    code = "import sys, warpgait, warpgait.sweep, warpgait.cli; sys.exit('ray' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


@pytest.mark.parametrize("serial", [False, True])
def test_packed_fits_in_lockstep_match_fits_run_alone(session, tmp_path, serial):
    """``pack = 2``: each task runs two fits in lockstep in one process (warpgait.lockstep), their batches in
    shared simulations; every fit's numbers are those it gives alone, each fit keeps its own folder and log, and
    an odd fit out makes a pack of one."""
    s = spec(axes={"case": ["shank", "forearm", "trunk"], "seed": [0]}, pack=2)
    table = run(s, out=tmp_path / "sw", progress=None, serial=serial)
    assert len(table) == 3 and all(r["state"] == "done" for r in table)
    for r in table:
        folder = tmp_path / "sw" / "fits" / r["fit"]
        stored = json.loads((folder / "result.json").read_text())
        alone = direct(r["case"], int(r["seed"]), TINY)
        assert numbers(stored["result"]["runs"][0]) == numbers(alone["runs"][0]), r["fit"]
        log = (folder / "log.txt").read_text()
        assert log.count("--- attempt 1 on") == 1, r["fit"]  # its own log: one fit's lines, not its pack-mate's
    with pytest.raises(OptionError, match=r"\[sweep\].pack: expected a number >= 1"):
        load_spec(spec(pack=0))
    with pytest.raises(OptionError, match="--pack: expected a whole number >= 1, got 0"):
        run(s, out=tmp_path / "sw0", progress=None, serial=True, pack=0)


def test_a_rerun_marks_fits_its_stopped_sweep_left_running_interrupted_and_resumes_them_first(tmp_path):
    """A sweep stopped with fits running (its machine went away) left their status.json at "running": the rerun
    neither counts them as running nor queues them last; they are marked interrupted and go first."""
    from warpgait.sweep.fits import write_status
    from warpgait.sweep.runner import _prepare

    sp = load_spec(spec(axes={"case": ["shank", "forearm", "trunk"], "seed": [0]}))
    out = tmp_path / "sw"
    done, todo = _prepare(sp, out)
    assert not done and [f.id for f in todo] == [f.id for f in sp.fits]
    last = sp.fits[-1].id
    write_status(out / "fits" / last, "running", attempt=1, pid=999999, host="gone", started="2026-01-01T00:00:00")
    done, todo = _prepare(sp, out)
    assert todo[0].id == last and sorted(f.id for f in todo) == sorted(f.id for f in sp.fits)
    st = json.loads((out / "fits" / last / "status.json").read_text())
    assert st["state"] == "interrupted" and "pid 999999 on gone" in st["error"] and st["attempt"] == 1


def test_progress_eta_is_the_work_left_over_the_running_fits(tmp_path):
    """ETA = (queued × mean fit wall + what the running fits have left of it) / fits running at once; the mean
    counts fits done before a rerun; the running fits' ages come from their status.json."""
    import datetime as dt

    from warpgait.sweep.fits import write_status
    from warpgait.sweep.runner import _Progress

    lines = []
    prog = _Progress(total=6, before=2, todo=4, out=tmp_path, say=lines.append, interval=1.0, walls_before=[100, 300])
    assert prog.eta(2, [50.0, 250.0]) == pytest.approx((2 * 200 + 150 + 0) / 2)
    started = (dt.datetime.now() - dt.timedelta(seconds=120)).isoformat(timespec="seconds")
    for fid in ("a", "b"):
        write_status(tmp_path / "fits" / fid, "running", started=started)
    ran = prog.running(["a", "b", "c"])
    assert len(ran) == 2 and all(119 <= r <= 180 for r in ran)
    prog.line(["a", "b", "c"])
    assert "2/6 done (2 before), 2 running, 0 failed, 2 queued" in lines[-1]
    m, sec = map(int, re.search(r"ETA (\d+)m(\d+)s", lines[-1]).groups())
    assert (2 * 200 + 2 * 80) / 2 - 62 <= 60 * m + sec <= (2 * 200 + 2 * 80) / 2 + 1, lines[-1]
    prog.done(500.0)
    assert prog.eta(0, []) == 0.0 and prog.walls == [100.0, 300.0, 500.0]
    assert _Progress(6, 0, 6, tmp_path, lines.append, 1.0).eta(3, []) is None
