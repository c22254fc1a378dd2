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
   its own losses, so the SD includes the choice;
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


class _Hypotheses:
    """A fixed list of single-segment added masses as a 'parameterization': row n of a batch of ``block · len(rows)``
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
            if r["body"] is not None:
                i = base.index(r["body"])
                dm[n, i] = r["kg"]
                pos[n, i] = r["point"]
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
    state = None
    X = np.zeros((len(rows), 1))
    if cfg.initial_state:
        from .initial_state import InitialStateParameters

        state = InitialStateParameters(base, target.qpos0, target.qvel0)
        horizon = min(cfg.initial_state_seconds, target.duration)
        x_start = null_initial_state(base, rows[0], state, controller, target, cfg, horizon, checkpoint, progress)
        X = fit_hypothesis_states(base, rows, state, controller, target, cfg, horizon, x_start,
                                  cfg.hypothesis_state_generations, cfg.hypothesis_state_popsize,
                                  cfg.hypothesis_state_sigma, checkpoint, progress)
    P = _Hypotheses(base, rows, state)
    full = cfg.evaluator(P, controller, target, cfg.duration)
    K = max(1, int(cfg.hypothesis_chaos_samples)) if state is not None else 1
    P.block = K
    losses = full(chaos_starts(X, K, 0, X.shape[1], cfg.cma.seed)).loss.reshape(len(rows), K)
    loss = losses.mean(axis=1)
    null = float(loss[0])
    out = []
    for r, l, ls, x in zip(rows, loss, losses, X):
        out.append({"body": r["body"], "kg": r["kg"], "position": r["position"], "loss": float(l),
                    "loss_removed": null - float(l), "loss_sd": float(np.std(ls, ddof=1)) if K > 1 else None,
                    "state_x": x.tolist() if state is not None else None})
    return sorted(out, key=lambda r: r["loss"])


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


#: relative size of the initial-state perturbations that measure the loss's chaotic spread (normalized units)
CHAOS_PERTURBATION = 0.01
#: indistinguishable starts at which the model choice rescores each fit's best point (their SD: the chaotic spread)
CHAOS_SAMPLES = 16


def sparse_candidates(ranked: list, selected: list, total_added, allowance: dict, cfg) -> list:
    """The parsimonious models of :func:`fit_change`, as lists of indices into ``selected``: the fewest top-ranked
    segments that hold the weighed difference; when that is one segment, also every other selected segment that
    can hold it alone and whose best hypothesis' loss is within ``change_margin`` standard errors of the top
    one's (each loss a mean over ``hypothesis_chaos_samples`` starts, :func:`rank_hypotheses`) — hypotheses the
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
    K = max(1, int(cfg.hypothesis_chaos_samples))
    for j, b in enumerate(selected[1:], 1):
        r = best[b]
        if total_added and allowance.get(b, 0.0) < need - 1e-9:
            continue
        se = math.sqrt(((top.get("loss_sd") or 0.0) ** 2 + (r.get("loss_sd") or 0.0) ** 2) / K)
        if r["loss"] - top["loss"] <= cfg.change_margin * se:
            out.append([j])
    return out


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
    selected = top_segments(ranked, cfg.change_top, total_added or 0.0, allowance)
    A = AddedMassParameters(base, selected, allowance, total_added=total_added, positions=True)
    top = next(r for r in ranked if r["body"] == selected[0])
    x0 = A.x0
    k = len(selected)
    # start from the ranking: the weighed difference filled into the segments in rank order, each up to its
    # allowance (without weighed masses: the best hypothesis alone), each at its best hypothesis' position
    left = total_added if total_added else top["kg"]
    for j, b in enumerate(selected):
        best_b = next(r for r in ranked if r["body"] == b)
        cap = A.allowance[j] if A.allowance[j] > 0 else left
        put = min(left, cap) if (total_added or j == 0) else 0.0
        left -= put
        x0[j] = put / cap if cap > 0 else 0.0
        x0[k + j] = np.clip((best_b["position"] - POSITION_MIN) / (1 - POSITION_MIN), 0.0, 1.0)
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
        if seg != list(range(len(seg))):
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
        counts = {n: int(sum(c == m for c in choice[1:])) for m, n in enumerate(names_of)}
        selection.update({"sparse_candidates": [[selected[j] for j in seg] for seg in models[:-1]],
                          "loss_sparse": f[:-1, 0].tolist(), "loss_joint": float(f[-1, 0]),
                          "loss_fit_sparse": fit_f[:-1, 0].tolist(), "loss_fit_joint": float(fit_f[-1, 0]),
                          "starts": K, "chaos_sd": chaos_sd,
                          "margin": cfg.change_margin, "threshold": threshold, "chosen": names_of[choice[0]],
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
                     sum(r.evaluations for r in fits) + len(ranked) + extra_evaluations,
                     sum(r.wall_s for r in fits), full,
                     bool(ev_best.fell[0]), ev_best.recording, plain.target, best_x, P.names, initial, selection)


__all__ = ["sparse_candidates", "chaos_starts", "rank_hypotheses", "hypothesis_rows", "top_segments", "fit_change", "ChangeFit", "HYPOTHESIS_POSITIONS"]
