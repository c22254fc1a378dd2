"""Identification: loss terms against a numpy reference and hand-computed cases, threshold and fall rules,
batched = one-by-one evaluation, CMA-ES resume = uninterrupted, a reduced twin experiment, bad inputs."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import heading_frame, reference_integral

from warpgait.errors import OptionError
from warpgait.loss import TERMS, LossConfig, Target, stance_side

RD = 1 / 24
DT = 1 / 1200




def _simulate(models, c, q0, v0, seconds, loss_targets=None, cfg=None):
    from warpgait.engine import Engine, SimOptions
    from warpgait.loss import DeviceLoss
    from warpgait.recording import Recording

    models = models if isinstance(models, list) else [models]
    eng = Engine(models, SimOptions(dt=DT), controller=c)
    eng.reset(q0, v0)
    dev = eng.simulate_on_device(seconds, RD)
    rec = Recording.from_device(dev, eng.model, record_dt=RD, dt=DT)
    out = None
    if loss_targets is not None:
        out = DeviceLoss(eng, loss_targets, cfg or LossConfig.warpgait(), RD)(dev)
    return eng, rec, out


def _quat_mul(a, b):
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def _conj(q):
    return q * np.array([1, -1, -1, -1])


def _rotvec(q):
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    ang = 2 * np.arctan2(s, q[..., 0])
    return q[..., 1:] * np.where(s < 1e-12, 2.0, ang / np.maximum(s, 1e-300))[..., None]


def reference_loss(model, rec, w, tgt: Target, cfg: LossConfig):
    """Numpy re-implementation of the nine terms (independent of the kernel), world ``w``."""
    F = tgt.num_frames
    par = model.parent_indices
    end = [model.index(b) for b in cfg.end_bodies]
    P, Q = rec.body_pos[w, :F], rec.body_quat[w, :F]
    Pt, Qt = tgt.body_pos, tgt.body_quat
    f1 = np.minimum(np.arange(F) + 1, F - 1)
    f0 = f1 - 1

    def heading(q):
        x, y, z, ww = q[..., 1], q[..., 2], q[..., 3], q[..., 0]
        return np.arctan2(2 * (x * z + ww * y), 1 - 2 * (x * x + y * y))

    def rel(Qa):
        return _quat_mul(_conj(Qa[:, par[1:]]), Qa[:, 1:])

    E = np.zeros((F, len(TERMS)))
    E[:, 0] = np.linalg.norm(P[:, 0] - Pt[:, 0], axis=-1)
    E[:, 1] = np.linalg.norm((P[f1, 0] - P[f0, 0]) / RD - (Pt[f1, 0] - Pt[f0, 0]) / RD, axis=-1)
    hs, ht = heading(Q[:, 0]), heading(Qt[:, 0])
    E[:, 2] = np.abs((hs - ht + np.pi) % (2 * np.pi) - np.pi)
    rs, rt = rel(Q), rel(Qt)
    E[:, 3] = np.sqrt((np.linalg.norm(_rotvec(_quat_mul(_conj(rs), rt)), axis=-1) ** 2).sum(-1))
    ws = _rotvec(_quat_mul(_conj(rs[f0]), rs[f1])) / RD
    wt = _rotvec(_quat_mul(_conj(rt[f0]), rt[f1])) / RD
    E[:, 4] = np.sqrt(((ws - wt) ** 2).sum((-1, -2)))

    E[:, 5] = np.sqrt(((heading_frame(P, hs, end) - heading_frame(Pt, ht, end)) ** 2).sum((-1, -2)))
    E[:, 6] = np.linalg.norm(rec.tau[w, :F, 6:], axis=-1)
    depth, cp = rec.contact_depth[w, :F], rec.contact_pos[w, :F]
    both = (depth[f0] > 0) & (depth[f1] > 0)
    v = (cp[f1] - cp[f0]) / RD
    E[:, 7] = np.sqrt((both * (v[..., 0] ** 2 + v[..., 2] ** 2)).sum(-1))
    st = tgt.stance
    E[:, 8] = ((st >= 0) & (st != rec.stance[w, :F])).astype(float)
    return reference_integral(E, cfg, RD)


def test_loss_terms_match_numpy_reference_and_hand_values(walk):
    model, c, q0, v0 = walk
    _, rec0, _ = _simulate(model.with_added_mass("shank_r", 2.3), c, q0, v0, 2.0)
    tgt = Target.from_recording(rec0)
    # hand-computable target: the whole motion shifted 0.1 m to the left, stance flipped on frames 10..14
    shifted = Target(tgt.time, tgt.body_pos + np.array([0.1, 0.0, 0.0]), tgt.body_quat, tgt.stance.copy(),
                     tgt.qpos0, tgt.qvel0)
    shifted.stance[10:15] = 1 - shifted.stance[10:15]
    cfg = LossConfig.warpgait()
    _, rec, (total, terms, fell) = _simulate([model, model.with_added_mass("shank_r", 2.3)], c, q0, v0, 2.0,
                                             [tgt, shifted], cfg)
    assert not fell.any()
    for w, t in enumerate([tgt, shifted]):
        ref, _ = reference_loss(model, rec, w, t, cfg)
        np.testing.assert_allclose(terms[w], ref, rtol=1e-9, atol=1e-12)
        assert total[w] == pytest.approx(ref.sum(), rel=1e-12)
    # world 1 is the target's own body: only pos (0.1 m everywhere), skip (5 frames), effort, slide remain
    T = tgt.duration
    assert terms[1, TERMS.index("pos")] == pytest.approx(cfg.weight["pos"] * T * (1 - np.exp(-cfg.scale["pos"] * 0.1)),
                                                         rel=1e-9)
    assert terms[1, TERMS.index("skip")] == pytest.approx(cfg.weight["skip"] * 5 * RD * (1 - np.exp(-1.0)), rel=1e-9)
    for name in ("vel", "head", "local", "angvel", "end"):
        assert terms[1, TERMS.index(name)] < 1e-9, name
    assert terms[0, TERMS.index("local")] > 0.1  # the unweighted body moves differently


def test_threshold_and_fall_rules(walk):
    from warpgait.engine import Engine, SimOptions
    from warpgait.loss import DeviceLoss

    model, c, q0, v0 = walk
    _, rec0, _ = _simulate(model, c, q0, v0, 2.0)
    tgt = Target.from_recording(rec0)
    shifted = Target(tgt.time, tgt.body_pos + np.array([0.1, 0.0, 0.0]), tgt.body_quat, tgt.stance, q0, v0)
    x = tgt.duration * (1 - np.exp(-10.0 * 0.1))  # the pos integral
    for H, expect in ((0.5 * x, 0.5 * x), (2 * x, 0.0)):
        cfg = LossConfig.from_dict({"preset": "warpgait", "pos": {"W": 3.0, "H": H}})
        _, _, (total, terms, _) = _simulate(model, c, q0, v0, 2.0, [shifted], cfg)
        assert terms[0, 0] == pytest.approx(3.0 * expect, rel=1e-9, abs=1e-12)
    # a fall: a 2000 N shove topples the walker; its loss is fall_loss and its terms are zero
    eng = Engine([model, model], SimOptions(dt=DT), controller=c)
    eng.reset(q0, v0)
    from warpgait.engine import Push

    dev = eng.simulate_on_device(2.0, RD, pushes=[Push(0.3, "trunk", (2000.0, 0.0, 0.0), 0.3, worlds=(1,))])
    total, terms, fell = DeviceLoss(eng, [tgt, tgt], LossConfig.warpgait(), RD)(dev)
    assert fell.tolist() == [False, True]
    assert total[1] == 100.0 and not terms[1].any() and total[0] < 100.0


def test_batched_equals_one_by_one(walk):
    from warpgait.params import BodyParameters, ParameterSpec
    from warpgait.population import BodyEvaluator, evaluate

    model, c, q0, v0 = walk
    _, rec0, _ = _simulate(model.with_added_mass("trunk", 4.0), c, q0, v0, 1.5)
    tgt = Target.from_recording(rec0)
    P = BodyParameters(model, ParameterSpec(bodies=("trunk", "shank_r", "forearm_r")))
    ev = BodyEvaluator(P, c, tgt, __import__("warpgait.engine", fromlist=["SimOptions"]).SimOptions(dt=DT),
                       record_dt=RD)
    X = np.clip(P.x0 + np.random.default_rng(0).normal(0, 0.1, (4, P.dim)), 0, 1)
    batch = ev(X)
    single = np.array([ev(x[None]).loss[0] for x in X])
    np.testing.assert_array_equal(batch.loss, single)
    # the triple API: the same candidates as explicit models give the same losses
    from warpgait.engine import SimOptions

    res = evaluate([(m, c, tgt) for m in P.models(X)], SimOptions(dt=DT), record_dt=RD, record=True)
    np.testing.assert_allclose(res.loss, batch.loss, rtol=1e-12)
    assert res.recording.num_worlds == 4 and res.recording.num_frames == tgt.num_frames


def test_reduced_twin_recovers_an_ankle_weight():
    """The free (report's) form, mass-only over three bodies, 3 s of walk, dt 1/1200, σ0 0.1, not weighed: +2.3 kg
    on the right shank within ±15 %."""
    from warpgait.identify import IdentifyConfig
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec
    from warpgait.twin import run_twin

    cfg = IdentifyConfig(dt=DT, duration=3.0, cma=CMAConfig(popsize=10, generations=25, seed=1, sigma0=0.1),
                         parameters=ParameterSpec(bodies=("shank_r", "shank_l", "trunk"), mass_only=True),
                         change="free", initial_state=False)
    res = run_twin([("shank_r", 2.3, None)], 0.0, 1, cfg, progress=False, log=lambda *_: None, weighed=False)
    run = res["runs"][0]
    print(run["recovered_kg"])
    assert abs(run["recovered_kg"]["shank_r"] - 2.3) <= 0.15 * 2.3
    assert run["largest_body"] == "shank_r"


def test_horizon_continuation_fits_the_short_horizon_first():
    """``horizons``: a CMA-ES run over the first 1.5 s, then one over the whole 3 s from its best point with the
    smaller step; both runs in the history, and the ankle weight found."""
    from warpgait.identify import IdentifyConfig, fit_body
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec
    from warpgait.standard import standard_human
    from warpgait.twin import make_target, truth_model
    from warpgait.walks import canonical_walk, walk_initial_state

    cfg = IdentifyConfig(dt=DT, duration=3.0, horizons=(1.5,),
                         cma=CMAConfig(popsize=8, generations=12, seed=2, sigma0=0.1),
                         parameters=ParameterSpec(bodies=("shank_r", "trunk"), mass_only=True))
    assert cfg.horizon_schedule() == [(1.5, 0.1), (3.0, pytest.approx(0.03))]
    start = standard_human(1.75, 70.0)
    ctl = canonical_walk()
    q0, v0 = walk_initial_state(start, ctl, options=cfg.sim_options())
    target = make_target(start, truth_model(start, [("shank_r", 2.3, None)]), ctl, q0, v0, cfg)
    fit = fit_body("h", start, ctl, target, cfg, progress=False)
    stages = [h["stage"] for h in fit.history]
    assert stages[0] == "h-1.5s" and stages[-1] == "h" and len(set(stages)) == 2
    assert fit.evaluations == 2 * (1 + 12 * 8)
    assert abs(fit.model.body("shank_r").mass - start.body("shank_r").mass - 2.3) <= 0.15 * 2.3
    with pytest.raises(OptionError, match="horizons"):
        IdentifyConfig.from_dict({"duration": 3.0, "horizons": [3.0]})
    with pytest.raises(OptionError, match="horizons"):
        IdentifyConfig.from_dict({"horizons": "2"})


def test_twin_registration_maps_the_calibrated_frame_back_to_the_world(simulated):
    """A capture's calibrated frame mapped back through the exact frame maps (calibration and synthetic Kinect's
    camera, both inverted) lands exactly on the simulation's landmarks, though that frame is turned, tilted and
    scaled against the world's."""
    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean
    from warpgait.capture.kinect import JOINTS
    from warpgait.capture.synthetic import landmark_positions, synthetic_kinect
    from warpgait.twin import calibrated_to_world

    model, rec = simulated
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=0.0, dropout_rate=0.0)
    calibrated, cal = calibrate(clean(cap, dt=1 / 30), height=1.75)
    assert abs(cal.heading_deg) > 0.1 or abs(cal.tilt_deg) > 0.01  # a frame that differs from the world's
    world = landmark_positions(model, rec.body_pos[0], rec.body_quat[0])[::4, JOINTS.index("SpineBase")]
    back = calibrated_to_world(calibrated.joint("SpineBase"), cal, cap.report["world_to_camera"])
    n = min(len(world), len(back))
    err = np.linalg.norm(back[:n] - world[:n], axis=1)
    print("registration error [m]: max", err.max())
    assert err.max() < 1e-6


def test_stance_side_from_contacts():
    t = np.arange(10) * RD
    left = np.array([0, 1, 1, 1, 0, 0, 0, 1, 1, 1], bool)
    right = np.array([0, 0, 0, 1, 1, 1, 1, 1, 0, 0], bool)
    assert stance_side(t, {"left": left, "right": right}).tolist() == [-1, 0, 0, 1, 1, 1, 1, 0, 0, 0]


def test_parameters_bounds_and_options():
    from warpgait import standard_human
    from warpgait.params import BodyParameters, ParameterSpec

    m = standard_human(1.75, 70.0)
    P = BodyParameters(m)
    assert P.dim == 4 * len(m.bodies)
    trunk = m.body("trunk").mass
    d = {r["name"]: r for r in P.describe()}
    assert d["trunk:mass"]["lower"] == pytest.approx(trunk * (1 - 0.2 / 3))
    assert d["trunk:mass"]["upper"] == pytest.approx(trunk * (1 + 0.2 / 3) + 9.5)  # the report's w
    assert d["head:mass"]["upper"] == pytest.approx(m.body("head").mass * (1 + 0.2 / 3))  # nothing hung there
    W = {r["name"]: r for r in BodyParameters(m, ParameterSpec(allowance="weighed")).describe()}
    assert W["trunk:mass"]["upper"] == pytest.approx(trunk * (1 + 0.2 / 3) + 0.15 * 70.0)  # unweighed: 15 %
    assert d["head:I1"]["upper"] == pytest.approx(1.1 * m.body("head").inertia[0])
    mass, inertia = P.physical(P.x0)
    np.testing.assert_allclose(mass[0], [b.mass for b in m.bodies])
    np.testing.assert_allclose(inertia[0], [b.inertia for b in m.bodies])
    S = BodyParameters(m, ParameterSpec(symmetric=True, mass_only=True))
    assert S.dim == 9  # pelvis, trunk, head + 6 left/right pairs
    mass, _ = S.physical(np.ones(S.dim))
    assert mass[0, m.index("shank_l")] == mass[0, m.index("shank_r")]
    with pytest.raises(OptionError, match="unknown body 'tail'"):
        BodyParameters(m, ParameterSpec(bodies=("tail",)))
    with pytest.raises(OptionError, match="inverted"):
        ParameterSpec.from_dict({"mass_bounds": {"trunk": [40.0, 20.0]}})
    with pytest.raises(OptionError, match=r"\[loss\]\.pos\.Q"):
        LossConfig.from_dict({"pos": {"Q": 1}})


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "warpgait.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_optimize_bad_inputs_one_line(tmp_path):
    from warpgait.pipeline import SAMPLE_HEALTHY

    cases = [
        (["optimize", str(tmp_path / "missing.csv"), str(tmp_path / "missing2.csv"), "--height", "1.7", "--mass", "65"],
         "not found"),
        (["optimize", str(SAMPLE_HEALTHY), str(SAMPLE_HEALTHY), "--height", "1.7", "--mass", "65", "--bodies",
          "trunk,tail"], "unknown body 'tail'"),
        (["optimize", "--resume", str(tmp_path)], "not a warpgait optimize run folder"),
        (["optimize", str(SAMPLE_HEALTHY), str(SAMPLE_HEALTHY), "--height", "1.7"], "--height and --mass"),
    ]
    bounds = tmp_path / "bounds.toml"
    bounds.write_text("[parameters.mass_bounds]\ntrunk = [40.0, 20.0]\n")
    cases.append((["optimize", str(SAMPLE_HEALTHY), str(SAMPLE_HEALTHY), "--height", "1.7", "--mass", "65",
                   "--config", str(bounds)], "inverted"))
    short = tmp_path / "short.csv"
    short.write_text("\n".join(SAMPLE_HEALTHY.read_text().splitlines()[:3 + 20]) + "\n")  # 20 frames
    cases.append((["optimize", str(short), str(short), "--height", "1.75", "--mass", "70", "--out",
                   str(tmp_path / "run_short")], "short"))
    for args, needle in cases:
        r = _cli(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert needle in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_bench_identify_cli(tmp_path):
    r = _cli("bench", "identify", "--add-mass", "shank_r=2.3", "--mass-only", "--bodies", "shank_r,trunk",
             "--popsize", "6", "--generations", "3", "--duration", "1.5", "--no-progress", "--out", str(tmp_path),
             "--change", "free", "--no-initial-fit", "--no-weighed")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["truth_added_kg"] == {"shank_r": pytest.approx(2.3)}
    assert s["evaluations"] == 19 and s["runs"][0]["recovered_kg"]["pelvis"] == 0.0
    assert "shank_r" in r.stdout and "2.300" in r.stdout


#: a tiny configuration of every stage of the method (initial states, healthy fit, hypotheses, change, bootstrap)
TINY = """duration = 1.5
initial_state_generations = 2
hypothesis_state_generations = 2
hypothesis_state_popsize = 4
change_generations = 2
change_popsize = 4
bootstrap = 2
[cma]
popsize = 4
generations = 3
[parameters]
mass_only = true
bodies = ["shank_r", "trunk"]
"""


def test_optimize_end_to_end_and_resume(tmp_path, monkeypatch):
    """`warpgait optimize` on the bundled pair (tiny configuration, weighed masses) writes every output; the same
    run killed late in the change fit (Ctrl-C inside a generation) and resumed gives exactly the uninterrupted
    result."""
    from warpgait import population
    from warpgait.pipeline import SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL, run_optimize

    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "run"
    args = ["optimize", str(SAMPLE_HEALTHY), str(SAMPLE_PATHOLOGICAL), "--height", "1.75", "--mass", "70",
            "--controller", "walk", "--config", str(tmp_path / "tiny.toml"), "--weighed", "70,72.3", "--no-progress",
            "--out", str(out)]
    r = _cli(*args, timeout=900)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for f in ("config.toml", "versions.json", "inputs.json", "fit_healthy.json", "fit_pathological.usda",
              "fit_pathological.osim", "simulated_healthy.mot",
              "difference.csv", "loss.png", "dmass.png", "angles_healthy.png", "compare_pathological.usda",
              "compare_healthy.gif", "compare_pathological.gif", "report.md", "checkpoints/healthy.ckpt",
              "checkpoints/pathological-change.ckpt"):
        assert (out / f).stat().st_size > 0, f
    assert {r["body"] for r in s["difference"]} >= {"shank_r", "trunk"} and s["fits"]["healthy"]["generations"] == 3
    assert s["fits"]["healthy"]["total_mass_kg"] == pytest.approx(70.0, abs=1e-9)
    assert s["fits"]["pathological"]["total_mass_kg"] == pytest.approx(72.3, abs=1e-9)
    assert s["initial_states"]["healthy"]["drift_after"] is not None and s["change"]["selected"]

    # the same run in process, interrupted inside the change fit's second generation (the first evaluation after
    # its first checkpoint), then resumed: the uninterrupted (command-line) result
    from warpgait.identify import IdentifyConfig
    from warpgait.pipeline import load_config_file

    cfg = IdentifyConfig.from_dict(load_config_file(out / "config.toml"))
    cut = tmp_path / "cut"
    real_call = population.BodyEvaluator.__call__

    def interrupted(self, X, record=False):
        if (cut / "checkpoints" / "pathological-change.ckpt").is_file():
            raise KeyboardInterrupt
        return real_call(self, X, record)

    monkeypatch.setattr(population.BodyEvaluator, "__call__", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_optimize(SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL, 1.75, 70.0, cfg=cfg, out=cut, controller="walk",
                     progress=False, log=lambda *_: None, weighed={"healthy": 70.0, "pathological": 72.3})
    assert (cut / "checkpoints" / "pathological-change.ckpt").is_file() and not (cut / "summary.json").exists()
    monkeypatch.setattr(population.BodyEvaluator, "__call__", real_call)
    s2 = run_optimize(None, None, 0, 0, resume=cut, progress=False, log=lambda *_: None)
    assert s2["difference"] == s["difference"]
    assert (cut / "difference.csv").read_text() == (out / "difference.csv").read_text()


def test_controller_calibration_and_single_capture_mode(tmp_path, walk):
    """Stage 0 takes back a planted controller error: the target walks with a step time of 0.53 s, the canonical
    walk's is 0.4931 s; calibrating (duration, cd) finds the step time within 6 ms and removes most of the loss
    the error caused. (CMA-ES evaluates its start point first, so "no worse than the start" would hold by
    construction; this can fail.) The single-capture mode fits one capture and reports Δ against the start
    model."""
    from warpgait.engine import SimOptions
    from warpgait.identify import IdentifyConfig, calibrate_controller
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec
    from warpgait.pipeline import SAMPLE_PATHOLOGICAL, run_optimize
    from warpgait.population import evaluate
    from warpgait.walks import canonical_walk

    model, c, q0, v0 = walk
    truth = canonical_walk({"duration": 0.53})
    _, rec, _ = _simulate(model, truth, q0, v0, 1.5)
    tgt = Target.from_recording(rec)
    cfg = IdentifyConfig(duration=1.5, calibrate_generations=6, cma=CMAConfig(popsize=6, generations=6, seed=0))
    ctrl, res = calibrate_controller(("duration", "cd"), model, tgt, cfg, progress=False)
    loss = {k: evaluate([(model, ctl, tgt)], SimOptions(dt=DT)).loss[0]
            for k, ctl in (("start", c), ("fit", ctrl), ("truth", truth))}
    print(f"step time {c.states[0].duration} → {ctrl.states[0].duration:.4f} s (truth 0.53); loss", loss)
    assert res.evaluations == 1 + 6 * 6
    assert abs(ctrl.states[0].duration - 0.53) <= 0.006  # measured 0.5272 (start 0.4931)
    # the loss above the truth's own (its effort terms): measured 3 % of the start's excess left
    assert loss["fit"] - loss["truth"] <= 0.15 * (loss["start"] - loss["truth"])
    cfg = IdentifyConfig(duration=1.5, cma=CMAConfig(popsize=4, generations=2),
                         parameters=ParameterSpec(bodies=("shank_r",), mass_only=True), initial_state_generations=2,
                         hypothesis_state_generations=2, hypothesis_state_popsize=4, change_generations=2,
                         change_popsize=4, bootstrap=2)
    s = run_optimize(None, SAMPLE_PATHOLOGICAL, 1.75, 70.0, cfg=cfg, out=tmp_path / "single", controller="walk",
                     mode="single-capture", progress=False, log=lambda *_: None, weighed={"pathological": 72.3})
    assert s["mode"] == "single-capture" and list(s["fits"]) == ["pathological"]
    row = next(r for r in s["difference"] if r["body"] == "shank_r")
    assert row["mass_healthy_kg"] == pytest.approx(model.body("shank_r").mass, rel=0.02)  # the start model


def test_staged_fit_masses_then_inertias(walk):
    """A staged fit runs a mass stage, then an inertia stage that keeps the first stage's masses."""
    from warpgait.identify import IdentifyConfig, fit_body
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec

    model, c, q0, v0 = walk
    _, rec, _ = _simulate(model.with_added_mass("shank_r", 2.3), c, q0, v0, 1.0)
    cfg = IdentifyConfig(duration=1.0, staged=True, cma=CMAConfig(popsize=4, generations=2, sigma0=0.2),
                         parameters=ParameterSpec(bodies=("shank_r",)))
    fit = fit_body("t", model, c, Target.from_recording(rec), cfg, progress=False)
    assert [h["stage"] for h in fit.history] == ["t-masses"] * 2 + ["t-inertias"] * 2
    assert fit.parameter_names == ["shank_r:I1", "shank_r:I2", "shank_r:I3"]
    assert fit.model.body("shank_r").mass != model.body("shank_r").mass
    assert fit.recording.num_frames == fit.target.num_frames == 25 and fit.evaluations == 2 * (1 + 8)
