"""Where did the body change? A sparse search for hung weights, from the healthy fit to the pathological walk.

Fitting all segment masses freely to a noisy pathological capture invents changes (noise is explained with mass
moved between segments). Here the pathological body is the healthy fit plus point masses on a few segments
(:class:`~warpgait.params.AddedMassParameters`: each a mass and a position along its segment, so a weight hung at
the ankle, off the shank's COM, is represented with its COM shift and parallel-axis inertia):

1. **hypotheses** (:func:`rank_hypotheses`): every candidate segment (those with an allowance: where weights can
   hang) × a few positions along it, each carrying the whole weighed difference (or, without weighed masses, the
   segment's allowance; never more than the allowance), plus the null hypothesis — each with its own fitted initial state, all in one batch per
   generation; ranked by the loss over the whole duration, averaged over ``hypothesis_chaos_samples`` starts no
   capture could tell apart (:func:`chaos_starts`): one walk's loss scatters by its chaotic SD, as much as
   neighbouring hypotheses differ (measured: a wrist weight's forearm and trunk hypotheses swapped places between
   two CMA-ES seeds of their initial-state fits);
   When no single segment's allowance holds the weighed difference (several weights), the *minimal segment sets*
   that hold it (:func:`segment_sets`) are ranked the same way instead (:func:`rank_segment_sets`), and the best
   set, with up to ``change_alternatives`` sets the ranking cannot tell apart from it, takes the single segments'
   place below;
2. **joint fit** (:func:`fit_change`): the masses and positions of the top ``top`` segments by CMA-ES (with the
   weighed difference the masses are water-filled within the segments' allowances: their sum is exact; more
   segments are taken in rank order while the top ones' allowances cannot hold the difference), every other
   segment stays the healthy fit's — no segment outside the hypotheses can change;
   and, with ``initial_state``, the capture's initial state fitted jointly with them, starting from the best
   hypothesis (whose own initial state was fitted in the ranking: a state fitted for the unchanged body would
   absorb part of the weight's effect on the first steps and favour "no change");
   With ``change_select = "parsimonious"`` (default) the *sparse* models (:func:`sparse_candidates`) — the fewest
   top-ranked segments whose allowances hold the weighed difference (one, for a single weight), and each other
   selected segment that the ranking cannot tell apart from the top one — are fitted beside the joint one in the
   same batch; each fit's best point is rescored as its mean loss over indistinguishable starts (a fit's own best
   loss is a minimum over many chaotic walks, biased low by luck), the best sparse model is kept, and the joint
   model only when it lowers that mean by more than ``change_margin`` × the loss's chaotic spread (its SD over
   those starts, :func:`chaos_starts`): on noisy captures the joint fit's extra freedom explains noise by moving
   part of a weight onto another segment (measured: a wrist weight ranked first on the forearm, then fitted
   jointly as 1.24 kg on the trunk and 0.17 kg on the forearm); every bootstrap replica makes the same decision on
   its own losses, so the SD includes the choice, and with ``change_vote`` the model most replicas chose is kept
   (:func:`voted_choice`);
3. **uncertainty**: the joint fit repeated on ``replicas`` step-bootstrap reweightings of the loss, in the same
   batch per generation (:mod:`warpgait.uncertainty`); Δ ± SD per segment, distinguishable from zero when
   |Δ| > 2 SD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import OptionError
from .loss import Target
from .params import (POSITION_MIN, resolve_allowance, AddedMassParameters, CombinedParameters, add_point_masses,
                     model_inertials, segment_end)

#: positions probed along each candidate segment (fraction from its joint to its far end)
HYPOTHESIS_POSITIONS = (0.25, 0.6, 0.95)


def row_parts(row: dict) -> list:
    """(body, kg, point in the body frame) of each point mass of a hypothesis row: none for the null hypothesis,
    one for a single-segment row (keys ``body``, ``kg``, ``point``), several for a segment-set row (``parts``)."""
    if "parts" in row:
        return list(row["parts"])
    return [] if row["body"] is None else [(row["body"], row["kg"], row["point"])]


class _Hypotheses:
    """A fixed list of added-mass hypotheses (:func:`row_parts`) as a 'parameterization': row n of a batch of ``block · len(rows)``
    candidates carries hypothesis ``n // block``; with ``state`` (an InitialStateParameters) the rows' parameters
    are initial-state vectors, else ignored."""

    def __init__(self, base, rows, state=None):
        self.model = base
        self.state = state
        if state is None:
            self.initial_state = None  # every world starts from the target's state (BodyEvaluator)
        self.block = 1
        B = len(base.bodies)
        self.mass0, self.com0, self.I0 = model_inertials(base)
        dm = np.zeros((len(rows), B))
        pos = np.broadcast_to(self.com0, (len(rows), B, 3)).copy()
        for n, r in enumerate(rows):
            for b, kg, point in row_parts(r):
                i = base.index(b)
                dm[n, i] = kg
                pos[n, i] = point
        self.arrays = add_point_masses(self.mass0, self.com0, self.I0, dm, pos)

    def engine_inertials(self, X):
        idx = np.arange(len(np.atleast_2d(X))) // self.block
        return tuple(a[idx] for a in self.arrays)

    def initial_state(self, X):
        return self.state.initial_state(X)


def hypothesis_rows(base, candidates, total_added: float | None, allowance: dict,
                    positions=HYPOTHESIS_POSITIONS) -> list:
    """The null hypothesis and one row per (candidate segment, position): body, kg, position fraction, point
    (body frame)."""
    rows = [{"body": None, "kg": 0.0, "position": None, "point": None}]
    for b in candidates:
        kg = min(total_added, allowance.get(b, total_added)) if total_added else allowance.get(b, 0.0)
        if kg <= 0:
            continue
        end = segment_end(base, base.index(b))
        for s in positions:
            rows.append({"body": b, "kg": float(kg), "position": float(s), "point": s * end})
    return rows


def fit_hypothesis_states(base, rows, state, controller, target: Target, cfg, horizon: float, x0, generations: int,
                          popsize: int, sigma: float, checkpoint=None, progress: bool = False,
                          label: str = "hypotheses") -> np.ndarray:
    """(len(rows), 8) initial-state parameters of ``rows`` (hypothesis rows), each fitted by its own CMA-ES run over
    the first ``horizon`` s from ``x0``, all runs replicas of one lockstep batch per generation."""
    from .optimize import minimize_replicas

    P = _Hypotheses(base, rows, state)
    ev = cfg.evaluator(P, controller, target, horizon)
    cma = replace(cfg.cma, sigma0=sigma, generations=generations, restarts=0, popsize=popsize)

    def evaluate(Xs):
        P.block = len(Xs) // len(rows)
        return ev(Xs).loss

    res = minimize_replicas(evaluate, x0, len(rows), cma, checkpoint=checkpoint, progress=progress, label=label)
    return np.array([r.x_best for r in res])


def null_initial_state(base, null_row, state, controller, target: Target, cfg, horizon: float, checkpoint=None,
                       progress: bool = False) -> np.ndarray:
    """Initial-state parameters where every hypothesis's own state fit starts: the null hypothesis' (the healthy
    body) fitted over ``horizon`` s with ``hypothesis_null_generations`` × ``hypothesis_null_popsize`` (0
    generations: the capture's own state, ``state.x0``). The hypotheses differ by one weight, so their best states
    lie near it; from the capture's state, the hypotheses' small fits (8 × 15 over 8 parameters) left some of them
    far from their best — measured on the noisy shank twins, seeds 0 and 3: shank_r (the truth) ranked below the
    null hypothesis, 6 loss units above its well-fitted value, and shank_l won (docs/identification.md)."""
    if cfg.hypothesis_null_generations <= 0:
        return state.x0
    ck = None if checkpoint is None else Path(checkpoint).with_name(Path(checkpoint).stem + "-null.ckpt")
    return fit_hypothesis_states(base, [null_row], state, controller, target, cfg, horizon, state.x0,
                                 cfg.hypothesis_null_generations, cfg.hypothesis_null_popsize, 0.15, ck, progress,
                                 "null hypothesis")[0]


def rank_hypotheses(base, controller, target: Target, cfg, candidates, total_added: float | None = None,
                    allowance: dict | None = None, progress: bool = False, checkpoint=None) -> list:
    """Loss of every single-segment hypothesis over the whole duration; rows sorted by loss, each with
    ``loss_removed`` (null − its loss). With ``cfg.initial_state`` each hypothesis first gets its own initial
    state (CMA-ES over the first ``initial_state_seconds``, every hypothesis a replica of one lockstep batch) — a
    state fitted for the unchanged body alone would favour the null hypothesis — starting where the null hypothesis'
    own fit ended (:func:`null_initial_state`), and ``state_x`` holds it."""
    allowance = resolve_allowance("report" if allowance is None else allowance, base.body_names, base.total_mass,
                                  total_added)
    rows = hypothesis_rows(base, candidates, total_added, allowance)
    if len(rows) < 2:
        raise OptionError("hypotheses: no candidate segment can carry a weight (no allowance, no weighed masses)")
    return _rank_rows(base, rows, controller, target, cfg, None, checkpoint, progress)


def _rank_rows(base, rows, controller, target: Target, cfg, x_start, checkpoint, progress: bool,
               label: str = "hypotheses") -> list:
    """:func:`rank_hypotheses` for any hypothesis rows (``rows[0]`` the null hypothesis); the state fits start at
    ``x_start`` (None: :func:`null_initial_state`)."""
    state = None
    X = np.zeros((len(rows), 1))
    if cfg.initial_state:
        from .initial_state import InitialStateParameters

        state = InitialStateParameters(base, target.qpos0, target.qvel0)
        horizon = min(cfg.initial_state_seconds, target.duration)
        if x_start is None:
            x_start = null_initial_state(base, rows[0], state, controller, target, cfg, horizon, checkpoint,
                                         progress)
        X = fit_hypothesis_states(base, rows, state, controller, target, cfg, horizon, x_start,
                                  cfg.hypothesis_state_generations, cfg.hypothesis_state_popsize,
                                  cfg.hypothesis_state_sigma, checkpoint, progress, label)
    P = _Hypotheses(base, rows, state)
    full = cfg.evaluator(P, controller, target, cfg.duration)
    K = max(1, int(cfg.hypothesis_chaos_samples)) if state is not None else 1
    P.block = K
    losses = full(chaos_starts(X, K, 0, X.shape[1], cfg.cma.seed)).loss.reshape(len(rows), K)
    loss = losses.mean(axis=1)
    null = float(loss[0])
    out = []
    for r, l, ls, x in zip(rows, loss, losses, X):
        out.append({**{k: r[k] for k in ("body", "bodies", "kg", "position") if k in r}, "loss": float(l),
                    "loss_removed": null - float(l), "loss_sd": float(np.std(ls, ddof=1)) if K > 1 else None,
                    "state_x": x.tolist() if state is not None else None})
    return sorted(out, key=lambda r: r["loss"])


#: at most this many segments (the best-ranked distinct ones) and sets enter the segment-set ranking
SET_SEGMENTS = 6
SET_LIMIT = 24


def segment_sets(ranked: list, need: float, allowance: dict, max_size: int, segments: int = SET_SEGMENTS,
                 limit: int = SET_LIMIT) -> list:
    """The minimal sets of segments whose allowances hold ``need`` kg (the weighed difference): every member needed
    (without any one of them the rest cannot hold it), at most ``max_size`` members (more when no smaller set
    holds it), drawn from the ``segments`` best-ranked distinct segments of a single-segment ranking; in order of
    the members' ranks (their summed rank positions), at most ``limit``."""
    from itertools import combinations

    order = []
    for r in ranked:
        if r["body"] is not None and r["body"] not in order and allowance.get(r["body"], 0.0) > 0:
            order.append(r["body"])
    order = order[:segments]
    cap = [allowance[b] for b in order]
    out = []
    for size in range(1, len(order) + 1):
        if size > max_size and out:
            break
        for c in combinations(range(len(order)), size):
            held = sum(cap[i] for i in c)
            if held >= need - 1e-9 and all(held - cap[i] < need - 1e-9 for i in c):
                out.append(c)
    out.sort(key=lambda c: (sum(c), len(c)))
    return [[order[i] for i in c] for c in out[:limit]]


def set_rows(base, ranked: list, sets: list, need: float, allowance: dict) -> list:
    """The null hypothesis and one row per segment set: the weighed difference water-filled over the members in
    proportion to their allowances (each at most its allowance), each member at its best single hypothesis'
    position."""
    from .params import _water_fill

    rows = [{"body": None, "kg": 0.0, "position": None, "point": None}]
    for members in sets:
        cap = np.array([allowance[b] for b in members], float)
        kg = _water_fill(cap[None], cap, need)[0]
        where = [next(r["position"] for r in ranked if r["body"] == b) for b in members]
        parts = [(b, float(m), s * segment_end(base, base.index(b))) for b, m, s in zip(members, kg, where)]
        rows.append({"bodies": list(members), "kg": kg.tolist(), "position": [float(s) for s in where],
                     "parts": parts})
    return rows


def rank_segment_sets(base, controller, target: Target, cfg, ranked: list, need: float, allowance: dict,
                      progress: bool = False, checkpoint=None) -> list:
    """Loss of every minimal segment set that holds the weighed difference (:func:`segment_sets`, :func:`set_rows`),
    ranked as :func:`rank_hypotheses` ranks single segments (each set its own initial state, from the null
    hypothesis' state of ``ranked``; the null hypothesis again as row 0) — for a weighed difference no single
    segment can hold (several weights): a segment that carries one of several weights explains only part of the
    change alone, and ranked alone its loss scatters as much as its neighbours' (measured: docs/identification.md)."""
    sets = segment_sets(ranked, need, allowance, cfg.change_top)
    if not sets:
        raise OptionError(f"hypotheses: no set of segments can hold the weighed difference {need:.3g} kg within "
                          "their allowances ([parameters].allowance)")
    null = next(r for r in ranked if r["body"] is None and "bodies" not in r)
    x_start = None if null.get("state_x") is None else np.asarray(null["state_x"], float)
    rows = set_rows(base, ranked, sets, need, allowance)
    return _rank_rows(base, rows, controller, target, cfg, x_start, checkpoint, progress, "segment sets")


def top_segments(ranked: list, k: int, need: float = 0.0, allowance: dict | None = None) -> list:
    """The first ``k`` distinct segments of a ranking (the null hypothesis skipped) — and, when their allowances
    cannot hold ``need`` kg (the weighed difference), the next ones in rank order until they can."""
    out = []
    allowance = allowance or {}
    for r in ranked:
        if r["body"] is not None and r["body"] not in out:
            out.append(r["body"])
        if len(out) >= k and sum(allowance.get(b, 0.0) for b in out) >= need - 1e-9:
            break
    return out


@dataclass
class ChangeFit:
    """The pathological model as healthy fit + point masses, with bootstrap uncertainty.

    ``added``: per body name Δm [kg] (0 for segments outside the hypotheses); ``sd``: bootstrap SD [kg] (None with
    one replica); ``position``: fitted fraction along each selected segment; ``replica_added`` (R, B)."""

    label: str
    model: object
    base: object
    hypotheses: list
    selected: list
    added: dict
    sd: dict | None
    distinguishable: dict | None
    position: dict
    loss: float
    terms: dict
    history: list
    evaluations: int
    wall_s: float
    replica_added: np.ndarray
    fell: bool = False
    recording: object = None
    target: Target | None = None
    x: np.ndarray | None = None
    parameter_names: list = field(default_factory=list)
    initial_state: dict | None = None  # fitted initial-state offsets (InitialStateParameters units)
    selection: dict | None = None  # the parsimonious-vs-joint decision (fit_change)
    segment_sets: list | None = None  # the segment-set ranking (several weights; rank_segment_sets), else None


#: relative size of the initial-state perturbations that measure the loss's chaotic spread (normalized units)
CHAOS_PERTURBATION = 0.01
#: indistinguishable starts at which the model choice rescores each fit's best point (their SD: the chaotic spread)
CHAOS_SAMPLES = 16


def sparse_candidates(ranked: list, selected: list, total_added, allowance: dict, cfg) -> list:
    """The parsimonious models of :func:`fit_change`, as lists of indices into ``selected``: the fewest top-ranked
    segments that hold the weighed difference; when that is one segment, also every other selected segment that
    can hold it alone and whose best hypothesis' loss is within the margin of the top one's (:func:`_within_margin`;
    each loss a mean over ``hypothesis_chaos_samples`` starts, :func:`rank_hypotheses`) — hypotheses the
    ranking cannot tell apart are each fitted before the choice. None when the fewest segments are all of them."""
    need = total_added or 0.0
    k_sparse = len(top_segments(ranked, 1, need, allowance))
    if k_sparse >= len(selected):
        return []
    out = [list(range(k_sparse))]
    if k_sparse > 1:
        return out
    best = {b: next(r for r in ranked if r["body"] == b) for b in selected}
    top = best[selected[0]]
    for j, b in enumerate(selected[1:], 1):
        if total_added and allowance.get(b, 0.0) < need - 1e-9:
            continue
        if _within_margin(top, best[b], cfg):
            out.append([j])
    return out


def _within_margin(top: dict, row: dict, cfg) -> bool:
    """Whether a ranked hypothesis' loss is within ``change_margin`` spreads of the top one's: with
    ``change_margin_spread`` "sd" (default) the SD of the difference of two single starts — a fit from the
    lower-ranked one could still win (fits more candidates); with "se" the standard error of the difference of the
    two means (each over ``hypothesis_chaos_samples`` starts) — the ranking cannot tell them apart."""
    K = 1 if getattr(cfg, "change_margin_spread", "sd") == "sd" else max(1, int(cfg.hypothesis_chaos_samples))
    spread = math.sqrt(((top.get("loss_sd") or 0.0) ** 2 + (row.get("loss_sd") or 0.0) ** 2) / K)
    return row["loss"] - top["loss"] <= cfg.change_margin * spread


def indistinguishable(rows: list, cfg) -> list:
    """The ranked rows after the first that the ranking cannot tell apart from it (:func:`_within_margin`)."""
    return [r for r in rows[1:] if _within_margin(rows[0], r, cfg)]


def voted_choice(choices: list) -> int:
    """The model chosen most often over the bootstrap replicas (``choices[0]``: the unweighted fit's own choice,
    which also wins a tie; otherwise the tied model fitted first, the most parsimonious). One fit's choice between
    models the data barely tell apart flips with the noise of one walk (measured: a right-shank weight put on the
    left shank by the unweighted fit, 3 of 8 replicas agreeing, docs/identification.md); the majority over the
    replicas is the more stable answer of the same fits (bagging)."""
    votes = np.bincount(np.asarray(choices, int))
    winners = np.flatnonzero(votes == votes.max())
    return int(choices[0]) if choices[0] in winners else int(winners[0])


def chaos_columns(n: int, body_dim: int) -> tuple:
    """[lo, hi) of the parameters that :func:`chaos_starts` moves in a vector of ``n``: the initial-state ones
    (after ``body_dim``), or without them the positions along the segments (the second half)."""
    return (body_dim, n) if n > body_dim else (n // 2, n)


def chaos_starts(X, samples: int, lo: int, hi: int, seed: int = 0, size: float = CHAOS_PERTURBATION) -> np.ndarray:
    """Each row of X (N, n) repeated ``samples`` times (rows n·samples … (n+1)·samples − 1), columns [lo, hi) —
    the initial-state parameters — moved by ``size`` × N(0, 1) (normalized units, clipped to [0, 1]); with one
    sample, X itself. A walk is chaotic (contact events switch), so the loss of nearly the same body and start
    scatters: the ranking averages each hypothesis over such starts, and the model choice of :func:`fit_change`
    rescores each fit's best point over :data:`CHAOS_SAMPLES` of them (their SD: the loss's chaotic spread; a model
    with more segments must lower the mean by a margin of it to be kept)."""
    X = np.repeat(np.atleast_2d(np.asarray(X, float)), samples, axis=0)
    if samples > 1 and hi > lo:
        rng = np.random.default_rng(seed + 7919)
        X[:, lo:hi] = np.clip(X[:, lo:hi] + size * rng.standard_normal((len(X), hi - lo)), 0.0, 1.0)
    return X


def fit_change(label: str, base, controller, target: Target, cfg, candidates=None, total_added: float | None = None,
               checkpoint_dir=None, progress: bool = True) -> ChangeFit:
    """Steps 1–3 of the module docstring. ``cfg``: :class:`~warpgait.identify.IdentifyConfig` (``change_top``,
    ``bootstrap``, ``change_generations``, ``change_popsize``, its loss and simulation options)."""
    from .optimize import minimize_replicas
    from .uncertainty import replica_summary, step_bootstrap_weights

    names = base.body_names
    allowance = resolve_allowance(cfg.parameters.allowance, cfg.parameters.bodies or names, base.total_mass,
                                  total_added)
    if not candidates:  # the segments that may carry a weight, within [parameters].bodies when it is given
        chosen = cfg.parameters.bodies or names
        candidates = [b for b in names if b in chosen and allowance.get(b, 0.0) > 0]
    ck_h = Path(checkpoint_dir) / f"{label}-hypotheses.ckpt" if checkpoint_dir else None
    ranked = rank_hypotheses(base, controller, target, cfg, candidates, total_added, allowance, progress, ck_h)
    need = total_added or 0.0
    set_ranked = None
    if total_added and len(top_segments(ranked, 1, need, allowance)) > 1:
        # several weights: rank the minimal segment sets that hold the weighed difference instead of single segments
        ck_s = Path(checkpoint_dir) / f"{label}-sets.ckpt" if checkpoint_dir else None
        set_ranked = rank_segment_sets(base, controller, target, cfg, ranked, need, allowance, progress, ck_s)
        sets = [r for r in set_ranked if r.get("bodies")]
        alternatives = indistinguishable(sets, cfg)[:cfg.change_alternatives]
        selected = list(dict.fromkeys(b for r in [sets[0]] + alternatives for b in r["bodies"]))
        top = sets[0]
        start = {b: (kg, s) for r in reversed([sets[0]] + alternatives) for b, kg, s in
                 zip(r["bodies"], r["kg"], r["position"])}  # the best set's values win
    else:
        selected = top_segments(ranked, cfg.change_top, need, allowance)
        top = next(r for r in ranked if r["body"] == selected[0])
        start = None
    A = AddedMassParameters(base, selected, allowance, total_added=total_added, positions=True)
    x0 = A.x0
    k = len(selected)
    # start from the ranking: the weighed difference filled into the segments in rank order, each up to its
    # allowance (without weighed masses: the best hypothesis alone), each at its best hypothesis' position; after a
    # segment-set ranking, each segment with its set's mass and position
    left = total_added if total_added else top["kg"]
    for j, b in enumerate(selected):
        cap = A.allowance[j] if A.allowance[j] > 0 else left
        if start is not None:
            put, where = start[b]
        else:
            where = next(r for r in ranked if r["body"] == b)["position"]
            put = min(left, cap) if (total_added or j == 0) else 0.0
            left -= put
        x0[j] = put / cap if cap > 0 else 0.0
        x0[k + j] = np.clip((where - POSITION_MIN) / (1 - POSITION_MIN), 0.0, 1.0)
    if total_added and not A.capped:
        x0[:k] = np.maximum(x0[:k], 1e-3)
    P = A
    state_x = None
    if cfg.initial_state:
        from .initial_state import InitialStateParameters

        P = CombinedParameters(A, InitialStateParameters(base, target.qpos0, target.qvel0))
        state_x = np.asarray(top["state_x"], float)
        x0 = np.concatenate([x0, state_x])
    tgt = target.resampled(cfg.record_dt, cfg.duration)
    R = max(1, cfg.bootstrap + 1)
    weights = step_bootstrap_weights(tgt.stance, R, seed=cfg.cma.seed)
    # the parsimonious models — the fewest top-ranked segments that can hold the difference and, for a single
    # segment, every other selected one whose ranking loss is within the margin of its own — fitted beside the joint
    # model of all selected segments, in the same batch (model m owns replicas [m·R, (m+1)·R); the joint one last)
    models = [list(range(k))]
    if cfg.change_select == "parsimonious":
        if set_ranked is not None:
            sets_fitted = [r["bodies"] for r in [top] + alternatives]
            models = ([[selected.index(b) for b in m] for m in sets_fitted] + models) if len(sets_fitted) > 1 \
                else models
        else:
            models = sparse_candidates(ranked, selected, total_added, allowance, cfg) + models
    M = len(models)
    ev = cfg.evaluator(P, controller, target, cfg.duration, frame_weights=np.concatenate([weights] * M))

    def restricted(X, m):
        """Rows X of model m: no mass on its segments' complement; a single segment j takes column 0's share
        (the top segment's, which the start fills) — with weighed masses the share does not matter."""
        X = np.array(X, float)
        seg = models[m]
        if len(seg) == k:
            return X
        if len(seg) == 1 and seg[0] != 0:
            X[:, seg[0]] = X[:, 0]
        X[:, seg] = np.maximum(X[:, seg], 1e-6)  # (all-zero shares would be equal shares)
        X[:, [j for j in range(k) if j not in seg]] = 0.0
        return X

    def evaluate(X):
        X = np.array(X, float)
        rows = len(X) // M
        for m in range(M - 1):
            X[m * rows:(m + 1) * rows] = restricted(X[m * rows:(m + 1) * rows], m)
        return ev(X).loss

    cma = replace(cfg.cma, popsize=cfg.change_popsize, generations=cfg.change_generations, sigma0=cfg.change_sigma0)
    ck = Path(checkpoint_dir) / f"{label}-change.ckpt" if checkpoint_dir else None
    fits = minimize_replicas(evaluate, x0, M * R, cma, checkpoint=ck, progress=progress, label=f"{label}-change")
    plain = cfg.evaluator(P, controller, target, cfg.duration)
    names_of = ["+".join(selected[j] for j in seg) for seg in models[:-1]] + ["joint"]
    choice = [M - 1] * R
    selection = {"method": cfg.change_select, "joint_segments": list(selected), "chosen": "joint"}
    extra_evaluations = 0
    if M > 1:
        fit_f = np.array([r.f_best for r in fits]).reshape(M, R)
        # every model's best point of every replica rescored at indistinguishable starts, with its replica's frame
        # weights (row block q = m·R + r of the batch takes ev's weights q): the fits' own best losses are minima
        # over hundreds of chaotic walks, each biased low by its luck, and two models' minima differ by chance
        points = np.array([restricted(fits[q].x_best[None], q // R)[0] for q in range(M * R)])
        K = CHAOS_SAMPLES
        scores = ev(chaos_starts(points, K, *chaos_columns(points.shape[1], A.dim), cfg.cma.seed)).loss
        scores = scores.reshape(M, R, K)
        extra_evaluations = M * R * K
        f = scores.mean(axis=-1)  # (M, R) mean loss over the starts
        best_sparse = np.argmin(f[:-1], axis=0)  # per replica
        m0 = int(best_sparse[0])
        chaos_sd = float(np.std(scores[m0, 0], ddof=1))
        threshold = cfg.change_margin * chaos_sd
        choice = [M - 1 if f[-1, r] < f[best_sparse[r], r] - threshold else int(best_sparse[r]) for r in range(R)]
        own = choice[0]
        if cfg.change_vote and R > 1:
            choice[0] = voted_choice(choice)
        counts = {n: int(sum(c == m for c in choice[1:])) for m, n in enumerate(names_of)}
        selection.update({"sparse_candidates": [[selected[j] for j in seg] for seg in models[:-1]],
                          "loss_sparse": f[:-1, 0].tolist(), "loss_joint": float(f[-1, 0]),
                          "loss_fit_sparse": fit_f[:-1, 0].tolist(), "loss_fit_joint": float(fit_f[-1, 0]),
                          "starts": K, "chaos_sd": chaos_sd,
                          "margin": cfg.change_margin, "threshold": threshold, "chosen": names_of[choice[0]],
                          "vote": bool(cfg.change_vote and R > 1), "unweighted_choice": names_of[own],
                          "chosen_segments": [selected[j] for j in models[choice[0]]],
                          "replica_choices": {n: c for n, c in counts.items() if c}, "replicas": R - 1})
    results = [fits[choice[r] * R + r] for r in range(R)]
    chosen_x = [restricted(res.x_best[None], choice[r])[0] for r, res in enumerate(results)]
    body_x = [x[:A.dim] for x in chosen_x]
    dm = np.array([A.added(x[None])[0][0] for x in body_x])  # (R, k)
    full = np.zeros((R, len(names)))
    for j, b in enumerate(selected):
        full[:, names.index(b)] = dm[:, j]
    summary = {row["name"]: row for row in replica_summary(full, names)} if R > 2 else None
    best = results[0]
    best_x = chosen_x[0]
    ev_best = plain(best_x[None], record=True)
    model = P.models(best_x[None])[0]
    model.name = label
    pos = A.added(body_x[0][None])[1][0]
    position = {b: float(np.dot(pos[j], A.ends[j]) / np.dot(A.ends[j], A.ends[j]))
                for j, b in enumerate(selected) if dm[0, j] > 1e-9}
    initial = None
    if P is not A:
        initial = {"best_hypothesis": dict(zip(P.state.names, P.state.offsets(state_x[None])[0].tolist())),
                   "joint_fit": dict(zip(P.state.names, P.state.offsets(best_x[None, A.dim:])[0].tolist()))}
    history = [dict(h, stage=f"{label}-change") for h in best.history]
    return ChangeFit(label, model, base, ranked, selected, dict(zip(names, full[0].tolist())),
                     {n: summary[n]["sd"] for n in names} if summary else None,
                     {n: summary[n]["distinguishable"] for n in names} if summary else None,
                     position, float(ev_best.loss[0]), ev_best.term_dict(0), history,
                     sum(r.evaluations for r in fits) + len(ranked) + len(set_ranked or []) + extra_evaluations,
                     sum(r.wall_s for r in fits), full,
                     bool(ev_best.fell[0]), ev_best.recording, plain.target, best_x, P.names, initial, selection,
                     set_ranked)


__all__ = ["voted_choice", "sparse_candidates", "segment_sets", "set_rows", "rank_segment_sets", "indistinguishable", "chaos_starts", "rank_hypotheses", "hypothesis_rows", "top_segments", "fit_change", "ChangeFit", "HYPOTHESIS_POSITIONS"]
