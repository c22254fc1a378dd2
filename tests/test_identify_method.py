"""The identification method: weighed-mass reparameterization, physical candidates, fitted initial states, the sparse
change search and its bootstrap uncertainty, on CI-sized twins."""

from dataclasses import replace

import numpy as np
import pytest

from warpgait.errors import OptionError

DT = 1 / 1200
RD = 1 / 24




def _physical(I):
    I = np.asarray(I)
    return bool(np.all(I > 0) and np.all(I[..., 0] <= I[..., 1] + I[..., 2] + 1e-15)
                and np.all(I[..., 1] <= I[..., 0] + I[..., 2] + 1e-15)
                and np.all(I[..., 2] <= I[..., 0] + I[..., 1] + 1e-15))


def test_weighed_mass_reparameterization_is_exact(walk):
    from warpgait.params import BodyParameters, ParameterSpec

    model = walk[0]
    rng = np.random.default_rng(3)
    for spec, total in ((ParameterSpec(mass_only=True, allowance={}), 70.0),
                        (ParameterSpec(), 72.3), (ParameterSpec(bodies=("trunk", "shank_r")), 71.0)):
        P = BodyParameters(model, spec, total_mass=total)
        X = np.concatenate([rng.random((200, P.dim)), np.zeros((1, P.dim)), np.ones((1, P.dim))])
        mass, inertia = P.physical(X)
        np.testing.assert_allclose(mass.sum(1), total, rtol=0, atol=1e-11)
        assert np.all(mass >= P.mass_lower - 1e-12) and np.all(mass <= P.mass_upper + 1e-12)
        assert _physical(inertia)
    # the start point is a fixed point when the weighed mass is the start model's
    P = BodyParameters(model, ParameterSpec(mass_only=True, allowance={}), total_mass=model.total_mass)
    np.testing.assert_allclose(P.physical(P.x0)[0][0], P.mass0, atol=1e-12)
    with pytest.raises(OptionError, match="cannot be reached"):
        BodyParameters(model, ParameterSpec(mass_only=True, allowance={}), total_mass=90.0)


def test_every_candidate_is_a_physical_body(walk):
    """Principal inertias inside the bounds keep the triangle inequality for every parameter vector (the report's
    independent ±10 % on each moment would break it on slender segments), inertia bounds move with the mass, and
    a fitted model reloads."""
    import tempfile
    from pathlib import Path

    from warpgait.model import Model
    from warpgait.params import AddedMassParameters, BodyParameters

    model = walk[0]
    P = BodyParameters(model)
    corners = np.array(np.meshgrid(*[[0.0, 1.0]] * 3)).reshape(3, -1).T  # the 8 corners of each body's MOI box
    X = np.tile(P.x0, (8, 1))
    for g in range(len(P.groups)):
        cols = [s for s, (gg, k) in enumerate(P.slots) if gg == g and k > 0]
        X[:, cols] = corners
    for x in (X, np.random.default_rng(0).random((500, P.dim))):
        mass, inertia = P.physical(x)
        assert _physical(inertia)
    # slender-segment counterexample of independent moments: I1 + 10 % > I2 − 10 % + I3 − 10 %
    I0 = model.body("forearm_r").inertia
    assert 1.1 * I0[2] > 0.9 * I0[1] + 0.9 * I0[0]
    # inertia follows the mass: doubling a segment's mass range end doubles its moments at x = 0.5
    i = model.index("trunk")
    x = P.x0.copy()
    x[P.names.index("trunk:mass")] = 1.0
    mass, inertia = P.physical(x)
    np.testing.assert_allclose(inertia[0, i] / model.body("trunk").inertia, mass[0, i] / model.body("trunk").mass,
                               rtol=1e-9)
    A = AddedMassParameters(model, ["trunk", "shank_r", "forearm_l"], total_added=5.0)
    Xa = np.random.default_rng(1).random((300, A.dim))
    mass, inertia = A.physical(Xa)
    np.testing.assert_allclose(mass.sum(1), model.total_mass + 5.0, atol=1e-11)
    assert _physical(inertia)
    with tempfile.TemporaryDirectory() as d:
        for m in P.models(X[:2]) + A.models(Xa[:2]):
            path = Path(d) / "m.json"
            m.save_json(path)
            back = Model.load_json(path)
            np.testing.assert_allclose([b.mass for b in back.bodies], [b.mass for b in m.bodies], rtol=1e-12)


def test_added_mass_is_the_hung_weight(walk):
    """A point mass at a body-frame position through AddedMassParameters equals Model.with_added_mass (mass, COM,
    inertia about the new COM), and a weight at a joint is attributed to the proximal segment."""
    from warpgait.params import POSITION_MIN, AddedMassParameters, segment_end

    model = walk[0]
    A = AddedMassParameters(model, ["shank_r"], allowance={"shank_r": 2.3})
    mass, com, I = A.engine_inertials(np.array([[1.0, 1.0]]))
    end = segment_end(model, model.index("shank_r"))
    np.testing.assert_allclose(end, model.body("foot_r").joint.pos_parent)
    ref = model.with_added_mass("shank_r", 2.3, end).body("shank_r")
    i = model.index("shank_r")
    assert mass[0, i] == pytest.approx(ref.mass)
    np.testing.assert_allclose(com[0, i], ref.com, atol=1e-14)
    np.testing.assert_allclose(I[0, i], ref.inertia_matrix(), atol=1e-14)
    assert A.describe()[1]["lower"] == POSITION_MIN


def _planted_heading_target(walk, seconds: float, yaw: float = 0.08):
    """(InitialStateParameters of the walk's start, the walk's own motion as a Target whose initial state has the
    pelvis turned by ``yaw`` rad, the velocity turned with it)."""
    from warpgait.engine import Engine, SimOptions
    from warpgait.initial_state import InitialStateParameters
    from warpgait.loss import Target

    model, c, q0, v0 = walk
    eng = Engine(model, SimOptions(dt=DT), controller=c)
    eng.reset(q0, v0)
    tgt = Target.from_recording(eng.simulate(seconds, RD))
    P = InitialStateParameters(model, q0, v0)
    x = P.x0.copy()
    x[0] = 0.5 + yaw / (2 * P.half[0])
    qb, vb = P.initial_state(x[None])
    return P, Target(tgt.time, tgt.body_pos, tgt.body_quat, tgt.stance, qb[0], vb[0], start_stance=tgt.start_stance)


def test_initial_state_stage_removes_a_planted_heading_error(walk):
    """The truth's own walk as the target, started with the pelvis turned by 0.08 rad (the velocity turned with
    it): the fit of the initial state takes most of the planted yaw back and removes the sideways drift."""
    from warpgait.identify import IdentifyConfig
    from warpgait.initial_state import fit_initial_state
    from warpgait.loss import LossConfig
    from warpgait.optimize import CMAConfig

    model, c, _, _ = walk
    P, bad = _planted_heading_target(walk, 2.5)
    cfg = IdentifyConfig(duration=2.5, loss=LossConfig.report(), initial_state_generations=25,
                         cma=CMAConfig(seed=2))
    fit = fit_initial_state(model, c, bad, cfg, seconds=1.5, progress=False)
    assert fit.loss_after < fit.loss_before
    assert abs(fit.offsets["yaw"] + 0.08) < 0.03  # the correction undoes the planted heading
    assert abs(fit.drift_after["difference_mps"]) < 0.5 * abs(fit.drift_before["difference_mps"])


def test_hypothesis_state_fits_start_from_the_null_hypothesis_fit(walk):
    """The ranking's state fits start where the null hypothesis' own fit ended: with a planted heading error
    (0.08 rad) and hypothesis fits too small to move far by themselves (1 generation of 2), every hypothesis's
    state takes the null fit's correction of the heading, and the null row scores lower over the whole duration
    than with the fits started from the capture's own state."""
    from dataclasses import replace

    from warpgait.change import rank_hypotheses
    from warpgait.identify import IdentifyConfig
    from warpgait.loss import LossConfig
    from warpgait.optimize import CMAConfig

    model, c, _, _ = walk
    P, bad = _planted_heading_target(walk, 2.0)
    cfg = IdentifyConfig(duration=2.0, loss=LossConfig.report(), cma=CMAConfig(seed=2), initial_state_seconds=1.5,
                         hypothesis_state_generations=1, hypothesis_state_popsize=2, hypothesis_state_sigma=0.02,
                         hypothesis_null_generations=20, hypothesis_null_popsize=8, hypothesis_chaos_samples=2)
    ranked = {}
    for n in (20, 0):
        rows = rank_hypotheses(model, c, bad, replace(cfg, hypothesis_null_generations=n), ["shank_r"], 2.3)
        ranked[n] = {(r["body"], r["position"]): r for r in rows}
    assert len(ranked[20]) == 4  # the null hypothesis and shank_r at three positions
    yaw = {n: [P.offsets(np.asarray(r["state_x"])[None])[0, 0] for r in rows.values()] for n, rows in ranked.items()}
    assert all(abs(y + 0.08) < 0.04 for y in yaw[20]), yaw  # the null fit's correction, in every hypothesis
    assert all(abs(y) < 0.03 for y in yaw[0]), yaw  # from the capture's state, one tiny generation keeps the error
    assert ranked[20][(None, None)]["loss"] < ranked[0][(None, None)]["loss"]


def test_threaded_cpu_batches_equal_one_engine(walk, monkeypatch):
    """A CPU batch split over threads (each chunk of worlds its own engine) gives exactly one engine's losses,
    terms and falls — with replica frame weights and per-world initial states, whose rows must follow their
    worlds into the chunks."""
    from warpgait.identify import IdentifyConfig
    from warpgait.initial_state import InitialStateParameters
    from warpgait.params import AddedMassParameters, CombinedParameters
    from warpgait.population import BodyEvaluator, cpu_threads, world_chunks
    from warpgait.twin import make_target, truth_model

    model, c, q0, v0 = walk
    cfg = IdentifyConfig(duration=0.6)
    tgt = make_target(model, truth_model(model, [("shank_r", 2.3, None)]), c, q0, v0, cfg)
    P = CombinedParameters(AddedMassParameters(model, ["shank_r", "trunk"], total_added=2.3),
                           InitialStateParameters(model, tgt.qpos0, tgt.qvel0))
    X = np.random.default_rng(0).random((10, P.dim))
    weights = np.random.default_rng(1).integers(0, 3, (2, tgt.num_frames)).astype(float)
    one = BodyEvaluator(P, c, tgt, cfg.sim_options(), duration=0.6, frame_weights=weights, threads=1)(X)
    ev = BodyEvaluator(P, c, tgt, cfg.sim_options(), duration=0.6, frame_weights=weights, threads=3)
    assert len(ev._chunks(10, False)) == 2 and ev._chunks(10, True) == [(0, 10)]
    for _ in range(2):  # the first call runs the first chunk alone (module loading), later ones all at once
        split = ev(X)
        np.testing.assert_array_equal(split.loss, one.loss)
        np.testing.assert_array_equal(split.terms, one.terms)
        np.testing.assert_array_equal(split.fell, one.fell)
    assert world_chunks(9, 2) == [(0, 4), (4, 9)] or world_chunks(9, 2) == [(0, 5), (5, 9)]
    assert world_chunks(7, 8) == [(0, 7)] and world_chunks(3, 2) == [(0, 3)]
    monkeypatch.setenv("WARPGAIT_CPU_THREADS", "2")
    assert cpu_threads() == 2
    monkeypatch.setenv("WARPGAIT_CPU_THREADS", "zero")
    with pytest.raises(OptionError, match="WARPGAIT_CPU_THREADS"):
        cpu_threads()


def test_chaos_starts_perturb_only_the_initial_state_columns():
    """The indistinguishable starts of the hypothesis ranking and the chaotic-SD measurement: each row repeated,
    only the initial-state columns moved (by ~1 % of their range), inside [0, 1]; one sample is the row itself."""
    from warpgait.change import CHAOS_PERTURBATION, chaos_starts

    X = np.array([[0.2, 0.5, 0.5, 1.0], [0.9, 0.0, 0.3, 0.7]])
    S = chaos_starts(X, 8, 1, 4, seed=3)
    assert S.shape == (16, 4)
    np.testing.assert_array_equal(S[:8, 0], 0.2)
    np.testing.assert_array_equal(S[8:, 0], 0.9)
    moved = S[:, 1:] - np.repeat(X, 8, axis=0)[:, 1:]
    assert 0.3 * CHAOS_PERTURBATION < np.std(moved[S[:, 1:] % 1 != 0]) < 3 * CHAOS_PERTURBATION
    assert S.min() >= 0 and S.max() <= 1
    np.testing.assert_array_equal(chaos_starts(X, 1, 1, 4), X)
    np.testing.assert_array_equal(chaos_starts(X, 8, 1, 4, seed=3), S)  # reproducible


def test_step_bootstrap_weights():
    from warpgait.uncertainty import replica_summary, step_bootstrap_weights, step_segments

    stance = np.array([0] * 5 + [1] * 6 + [0] * 4 + [1] * 5)
    seg = step_segments(stance)
    assert seg.tolist() == [0] * 5 + [1] * 6 + [2] * 4 + [3] * 5
    W = step_bootstrap_weights(stance, 50, seed=1)
    assert np.all(W[0] == 1) and W.shape == (50, 20)
    for w in W[1:]:  # constant over each step, counts summing to the number of steps
        assert sum(w[seg == k][0] for k in range(4)) == 4
        assert all(np.ptp(w[seg == k]) == 0 for k in range(4))
    rows = replica_summary(np.array([[1.0, 0.1], [1.1, 0.3], [0.9, -0.2], [1.0, 0.0]]), ["a", "b"])
    assert rows[0]["distinguishable"] and not rows[1]["distinguishable"]
    with pytest.raises(OptionError):
        step_bootstrap_weights(np.zeros(10, int), 3)


@pytest.mark.slow
def test_sparse_change_finds_the_weight_and_covers_it(walk):
    """A small noise-free twin: +2.3 kg at the right ankle (the shank's far end, off its COM), weighed. The
    hypotheses rank shank_r first; the joint fit puts the weight on shank_r within ±25 % near the ankle; every
    other segment stays within 0.4 kg; the bootstrap's 2 SD covers the truth or the value is within 10 %."""
    from warpgait.identify import IdentifyConfig, identify_pair
    from warpgait.loss import LossConfig
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec
    from warpgait.twin import make_target, truth_model

    model, c, q0, v0 = walk
    cfg = IdentifyConfig(duration=2.5, loss=LossConfig.report(), cma=CMAConfig(popsize=10, generations=12, seed=1),
                         parameters=ParameterSpec(mass_only=True), initial_state=False, change_generations=14,
                         bootstrap=4, change_top=2)
    truth = truth_model(model, [("shank_r", 2.3, model.body("foot_r").joint.pos_parent)])
    tgt = make_target(model, truth, c, q0, v0, cfg)
    out = identify_pair(model, c, {"pathological": tgt}, cfg, weighed={"pathological": truth.total_mass},
                        progress=False)
    ch = out["fits"]["pathological"]
    assert ch.hypotheses[0]["body"] == "shank_r"
    d = {r["body"]: r for r in out["difference"]}
    assert d["shank_r"]["dmass_kg"] == pytest.approx(2.3, rel=0.25)
    assert max(abs(r["dmass_kg"]) for b, r in d.items() if b != "shank_r") <= 0.4
    assert ch.position["shank_r"] > 0.6
    sd = d["shank_r"]["dmass_sd_kg"]
    assert sd is not None and np.isfinite(sd)
    assert abs(d["shank_r"]["dmass_kg"] - 2.3) <= max(2 * sd, 0.23)
    assert sum(r["mass_pathological_kg"] for r in d.values()) == pytest.approx(truth.total_mass, abs=1e-9)
    # the parsimonious decision: sparse models (one segment holds 2.3 kg) fitted beside the joint one, the joint one
    # kept only when it beats the best sparse one by the margin of the loss's measured chaotic spread
    sel = ch.selection
    assert sel["sparse_candidates"][0] == ["shank_r"] and len(sel["joint_segments"]) == 2
    assert sel["chaos_sd"] > 0 and sel["threshold"] == pytest.approx(cfg.change_margin * sel["chaos_sd"])
    # the choice compares each model's best point rescored as a mean over indistinguishable starts, not the fits'
    # own minima (kept beside them)
    assert sel["starts"] == 16 and len(sel["loss_fit_sparse"]) == len(sel["loss_sparse"])
    assert all(np.isfinite(sel["loss_sparse"])) and np.isfinite(sel["loss_fit_joint"])
    joint_kept = sel["loss_joint"] < min(sel["loss_sparse"]) - sel["threshold"]
    assert (sel["chosen"] == "joint") == joint_kept
    assert sum(sel["replica_choices"].values()) == sel["replicas"] == cfg.bootstrap
    if not joint_kept:  # the whole weighed difference on one segment, nothing elsewhere
        one = sel["chosen_segments"][0]
        assert d[one]["dmass_kg"] == pytest.approx(2.3, abs=1e-6)
        assert max(abs(r["dmass_kg"]) for b, r in d.items() if b != one) < 1e-6


def test_several_weights_rank_segment_sets(walk, monkeypatch):
    """Two hung weights (an ankle weight on shank_r, a wrist weight on forearm_r; 3.8 kg weighed) on a small
    noise-free twin, with allowances no single segment can hold 3.8 kg in: the change search ranks the minimal
    segment sets instead of single segments, fits the best set (and those the ranking cannot tell apart), and the
    result puts the whole weighed difference on the chosen set's segments."""
    from warpgait.identify import IdentifyConfig, identify_pair
    from warpgait.loss import LossConfig
    from warpgait.optimize import CMAConfig
    from warpgait.params import ParameterSpec
    from warpgait.twin import make_target, truth_model

    model, c, q0, v0 = walk
    allowance = {"shank_l": 2.3, "shank_r": 2.3, "forearm_l": 1.5, "forearm_r": 1.5}
    cfg = IdentifyConfig(duration=2.5, loss=LossConfig.report(), cma=CMAConfig(popsize=8, generations=8, seed=1),
                         parameters=ParameterSpec(mass_only=True, allowance=allowance), initial_state=False,
                         change_generations=8, bootstrap=2)
    truth = truth_model(model, [("shank_r", 2.3, model.body("foot_r").joint.pos_parent),
                                ("forearm_r", 1.5, model.body("hand_r").joint.pos_parent)])
    tgt = make_target(model, truth, c, q0, v0, cfg)
    out = identify_pair(model, c, {"pathological": tgt}, cfg, weighed={"pathological": truth.total_mass},
                        progress=False)
    ch = out["fits"]["pathological"]
    sets = [r for r in ch.segment_sets if r.get("bodies")]
    assert len(sets) == 5 and all(sum(r["kg"]) == pytest.approx(3.8) for r in sets)
    assert [r["loss"] for r in ch.segment_sets] == sorted(r["loss"] for r in ch.segment_sets)
    assert ch.selected[:len(sets[0]["bodies"])] == sets[0]["bodies"]
    d = {r["body"]: r for r in out["difference"]}
    assert sum(r["mass_pathological_kg"] for r in d.values()) == pytest.approx(truth.total_mass, abs=1e-9)
    chosen = ch.selection["chosen_segments"] if "chosen_segments" in ch.selection else ch.selected
    assert sum(d[b]["dmass_kg"] for b in chosen) == pytest.approx(3.8, abs=1e-6)
    assert max(abs(r["dmass_kg"]) for b, r in d.items() if b not in chosen) < 1e-6
    # noise-free, the right set wins the ranking by far (measured: loss 48.8 against 70.1 for both shanks, 84.8 for
    # no change) and the fit puts each weight where it hangs
    assert sorted(sets[0]["bodies"]) == ["forearm_r", "shank_r"] == sorted(chosen)
    assert d["shank_r"]["dmass_kg"] == pytest.approx(2.3, abs=0.1)
    assert d["forearm_r"]["dmass_kg"] == pytest.approx(1.5, abs=0.1)
    # every set indistinguishable from the best (as when the ranking's SDs are large): the best set and the next two
    # are fitted beside their union, the choice is made among them, and the result is still one model's, its masses
    # summing to the weighed difference
    monkeypatch.setattr("warpgait.change.indistinguishable", lambda rows, cfg: rows[1:])
    wide = replace(cfg, change_alternatives=2)
    out = identify_pair(model, c, {"pathological": tgt}, wide, weighed={"pathological": truth.total_mass},
                        progress=False)
    ch = out["fits"]["pathological"]
    sets = [r["bodies"] for r in ch.segment_sets if r.get("bodies")]
    sel = ch.selection
    assert sel["sparse_candidates"] == sets[:3]
    assert sel["joint_segments"] == list(dict.fromkeys(b for m in sets[:3] for b in m)) == ch.selected
    assert sel["chosen"] in ["+".join(m) for m in sets[:3]] + ["joint"]
    d = {r["body"]: r for r in out["difference"]}
    kept = sel["chosen_segments"]
    assert sum(d[b]["dmass_kg"] for b in kept) == pytest.approx(3.8, abs=1e-6)
    assert max(abs(r["dmass_kg"]) for b, r in d.items() if b not in kept) < 1e-6


def test_sparse_candidates_are_the_hypotheses_the_ranking_cannot_tell_apart():
    """The single-segment models fitted before the choice: the top segment, and each other selected segment that
    can hold the weighed difference alone and whose ranking loss is within the margin (in SDs of one start, the
    default, or in standard errors of the means over the chaos samples) of the top one's; several segments when one
    cannot hold it; none when the fewest segments are all of them."""
    from types import SimpleNamespace

    from warpgait.change import sparse_candidates
    from warpgait.identify import IdentifyConfig
    from warpgait.params import REPORT_ALLOWANCE

    assert IdentifyConfig().change_margin_spread == "sd"
    cfg = SimpleNamespace(change_margin=2.0, hypothesis_chaos_samples=8, change_margin_spread="se")
    ranked = [{"body": "trunk", "loss": 188.3, "loss_sd": 0.9}, {"body": "forearm_r", "loss": 188.7, "loss_sd": 1.4},
              {"body": "trunk", "loss": 189.0, "loss_sd": 1.0}, {"body": None, "loss": 193.2, "loss_sd": 1.4},
              {"body": "shank_l", "loss": 194.6, "loss_sd": 1.5}]
    selected = ["trunk", "forearm_r", "shank_l"]
    # forearm_r: 0.4 above, 2 SE = 2·sqrt((0.81 + 1.96) / 8) = 1.18 -> fitted too; shank_l 6.3 above -> not
    assert sparse_candidates(ranked, selected, 1.5, REPORT_ALLOWANCE, cfg) == [[0], [1]]
    # 2.3 kg: the forearm's 1.5 kg allowance cannot hold it alone
    assert sparse_candidates(ranked, selected, 2.3, REPORT_ALLOWANCE, cfg) == [[0]]
    # 13.3 kg needs all three: no sparse model
    assert sparse_candidates(ranked, selected, 13.3, REPORT_ALLOWANCE, cfg) == []
    # without chaos samples (no SD) only exact ties are candidates
    flat = [dict(r, loss_sd=None) for r in ranked]
    assert sparse_candidates(flat, selected, 1.5, REPORT_ALLOWANCE, cfg) == [[0]]
    # the wrist twin's seed 0: forearm_r 1.45 above the trunk; 2 SE of the means = 2·sqrt((0.91² + 0.97²) / 8) = 0.94
    # leaves it out; 2 SD of one start = 2·sqrt(0.91² + 0.97²) = 2.66 (change_margin_spread "sd") fits it too
    wrist = [{"body": "trunk", "loss": 186.87, "loss_sd": 0.91}, {"body": "forearm_r", "loss": 188.32, "loss_sd": 0.97}]
    assert sparse_candidates(wrist, ["trunk", "forearm_r"], 1.5, REPORT_ALLOWANCE, cfg) == [[0]]
    by_sd = SimpleNamespace(change_margin=2.0, hypothesis_chaos_samples=8, change_margin_spread="sd")
    assert sparse_candidates(wrist, ["trunk", "forearm_r"], 1.5, REPORT_ALLOWANCE, by_sd) == [[0], [1]]
    # ... and shank_l, 6.3 above the trunk, stays out under "sd" too: 2·sqrt(0.9² + 1.5²) = 3.50
    assert sparse_candidates(ranked, selected, 1.5, REPORT_ALLOWANCE, by_sd) == [[0], [1]]


def test_segment_sets_are_the_minimal_sets_that_hold_several_weights():
    """Three hung weights (13.3 kg, the report's allowances): no single segment holds them, so the sets ranked are
    those whose allowances hold it with every member needed — the trunk, a shank and a forearm (13.3 kg exactly), or
    the trunk and both shanks (14.1 kg) — in the members' rank order; each set's row carries the whole difference
    water-filled in proportion to the allowances, each member at its best single hypothesis' position."""
    from warpgait import standard_human
    from warpgait.change import row_parts, segment_sets, set_rows
    from warpgait.params import REPORT_ALLOWANCE

    ranked = [{"body": "shank_l", "position": 0.25}, {"body": "shank_r", "position": 0.25}, {"body": None},
              {"body": "trunk", "position": 0.6}, {"body": "forearm_r", "position": 0.95},
              {"body": "trunk", "position": 0.95}, {"body": "forearm_l", "position": 0.6}]
    sets = segment_sets(ranked, 13.3, REPORT_ALLOWANCE, 3)
    assert sorted(map(sorted, sets)) == sorted(map(sorted, [
        ["trunk", "shank_l", "forearm_r"], ["trunk", "shank_r", "forearm_r"], ["trunk", "shank_l", "forearm_l"],
        ["trunk", "shank_r", "forearm_l"], ["trunk", "shank_l", "shank_r"]]))
    assert sets[0] == ["shank_l", "shank_r", "trunk"]  # ranks 0, 1, 2: the best-ranked members first
    for members in sets:  # minimal: without any member the rest cannot hold it
        held = sum(REPORT_ALLOWANCE[b] for b in members)
        assert held >= 13.3 - 1e-9 and all(held - REPORT_ALLOWANCE[b] < 13.3 for b in members)
    # a single weight that one segment holds: every single segment that can, and the two forearms together
    assert sorted(map(sorted, segment_sets(ranked, 2.3, REPORT_ALLOWANCE, 3))) == sorted(
        [["shank_l"], ["shank_r"], ["trunk"], ["forearm_l", "forearm_r"]])
    assert segment_sets(ranked, 40.0, REPORT_ALLOWANCE, 3) == []
    m = standard_human()
    rows = set_rows(m, ranked, sets, 13.3, REPORT_ALLOWANCE)
    assert row_parts(rows[0]) == []
    for r in rows[1:]:
        assert sum(r["kg"]) == pytest.approx(13.3, abs=1e-9)
        assert all(kg <= REPORT_ALLOWANCE[b] + 1e-9 for b, kg in zip(r["bodies"], r["kg"]))
        assert r["position"] == [next(h["position"] for h in ranked if h["body"] == b) for b in r["bodies"]]
    both = next(r for r in rows[1:] if sorted(r["bodies"]) == ["shank_l", "shank_r", "trunk"])
    assert dict(zip(both["bodies"], both["kg"])) == pytest.approx(
        {b: REPORT_ALLOWANCE[b] * 13.3 / 14.1 for b in both["bodies"]})


def test_the_model_kept_is_the_replicas_majority():
    """The bootstrap replicas vote (the unweighted fit's own choice first): the majority wins, a tie keeps the
    unweighted fit's choice when it is among the tied models, else the tied model fitted first."""
    from warpgait.change import voted_choice

    assert voted_choice([1, 0, 0, 0, 0, 0, 1, 1, 1]) == 0  # 5 of 9 for model 0 (the unweighted fit: model 1)
    assert voted_choice([1, 0, 0, 1]) == 1  # a tie, the unweighted fit's among it
    assert voted_choice([2, 0, 0, 1, 1]) == 0  # a tie without it: the model fitted first
    assert voted_choice([2]) == 2


def test_selected_segments_can_hold_the_weighed_difference():
    """The change search keeps the top segments of its ranking, and more in rank order while their allowances
    cannot hold the weighed difference (three hung weights: 13.3 kg, which no three of the lighter segments can
    carry)."""
    from warpgait.change import top_segments
    from warpgait.params import REPORT_ALLOWANCE

    ranked = [{"body": b} for b in ("forearm_r", "shank_r", "shank_l", None, "trunk", "forearm_l")]
    assert top_segments(ranked, 3) == ["forearm_r", "shank_r", "shank_l"]
    assert top_segments(ranked, 3, 2.3, REPORT_ALLOWANCE) == ["forearm_r", "shank_r", "shank_l"]
    assert top_segments(ranked, 3, 13.3, REPORT_ALLOWANCE) == ["forearm_r", "shank_r", "shank_l", "trunk"]


def test_allowance_modes():
    """The default allowance is the report's hung weights; "weighed" lets every load site carry the whole weighed
    difference, so a weight heavier than the report's (a 4 kg ankle weight) can be represented; "weighed-all" opens
    every segment (a thigh weight); without weighed masses a site may take 15 % of the body mass."""
    from warpgait import standard_human
    from warpgait.change import hypothesis_rows
    from warpgait.params import LOAD_SITES, REPORT_ALLOWANCE, BodyParameters, ParameterSpec, resolve_allowance

    m = standard_human()
    names = m.body_names
    assert resolve_allowance("weighed", names, 70.0, 4.0) == {n: 4.0 for n in LOAD_SITES}
    assert resolve_allowance("weighed", names, 70.0) == {n: pytest.approx(10.5) for n in LOAD_SITES}
    assert resolve_allowance("weighed-all", names, 70.0, 4.0) == {n: 4.0 for n in names}
    assert resolve_allowance("report", names, 70.0, 4.0) == REPORT_ALLOWANCE
    rows = hypothesis_rows(m, names, 4.0, resolve_allowance("weighed-all", names, 70.0, 4.0))
    assert {r["body"] for r in rows[1:]} == set(names) and all(r["kg"] == 4.0 for r in rows[1:])
    assert ParameterSpec().allowance == "report"
    spec = ParameterSpec.from_dict({"allowance": "weighed"})
    assert spec.allowance == "weighed" and ParameterSpec.from_dict(spec.to_dict()).allowance == "weighed"
    assert ParameterSpec.from_dict({"allowance": "report"}).allowance == "report"
    with pytest.raises(OptionError, match="allowance"):
        ParameterSpec.from_dict({"allowance": "lots"})
    # the report's free form with "weighed": a site's upper mass bound holds the whole weighed difference
    bp = BodyParameters(m, ParameterSpec(mass_only=True, allowance="weighed"), total_mass=74.0)
    shank = names.index("shank_r")
    assert bp.mass_upper[shank] == pytest.approx(m.bodies[shank].mass * (1 + 0.2 / 3) + 4.0)


def test_report_shows_the_segment_sets_and_the_vote(tmp_path):
    """report.md names the ranked segment sets (several weights) and, when the replicas voted, the model kept and the
    unweighted fit's own choice."""
    from pathlib import Path

    from warpgait.report import markdown_report

    sel = {"sparse_candidates": [["shank_r"], ["shank_l"]], "loss_sparse": [185.0, 181.8], "loss_joint": 183.0,
           "joint_segments": ["shank_r", "shank_l", "trunk"], "threshold": 1.03, "margin": 2.0, "chaos_sd": 0.51,
           "starts": 16, "chosen": "shank_r", "unweighted_choice": "shank_l", "vote": True,
           "replica_choices": {"shank_r": 5, "shank_l": 3}, "replicas": 8}
    sets = [{"bodies": ["shank_r", "trunk", "forearm_r"], "kg": [2.3, 9.5, 1.5], "position": [0.25, 0.6, 0.95],
             "loss": 180.0, "loss_removed": 5.9}, {"body": None, "kg": 0.0, "position": None, "loss": 185.9,
                                                   "loss_removed": 0.0}]
    s = {"command": "optimize", "mode": "pair", "fits": {}, "difference": [],
         "change": {"method": "sparse", "selected": ["shank_r", "trunk", "forearm_r"],
                    "hypotheses": [{"body": "shank_r", "position": 0.25, "kg": 2.3, "loss": 183.7,
                                    "loss_removed": 1.7}], "segment_sets": sets, "selection": sel}}
    markdown_report(s, tmp_path / "report.md")
    text = Path(tmp_path / "report.md").read_text()
    assert "shank_r 2.30 kg at 0.25, trunk 9.50 kg at 0.60, forearm_r 1.50 kg at 0.95: loss 180 (+5.9)" in text
    assert "**shank_r**" in text and "the most frequent choice" in text and "its own: shank_l" in text
