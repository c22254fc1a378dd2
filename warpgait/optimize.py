"""CMA-ES (pycma) over normalized parameters, one batched evaluation per generation, checkpointed every generation.

Reproducibility: pycma draws its samples through the ``randn`` option, bound here to a :class:`numpy.random.Generator`
seeded from ``seed`` (pycma's own ``seed`` option would reseed numpy's global generator instead); restart decisions
use a second generator from the same seed. A checkpoint holds the whole optimizer (pycma's state with its
generator, the restart bookkeeping, the history and the best point) and is written atomically after every
generation, so a run killed at any moment resumes from the last finished generation to exactly the result of an
uninterrupted run.

Restarts: ``restarts`` > 0 runs BIPOP (Hansen 2009): after each run the regime that has used fewer evaluations so
far goes next (the first, default run counts for neither) — a large-population run (λ doubled each time, σ0) or a small one (λ_s = ⌊λ0 (λ_l / 2λ0)^(u²)⌋,
σ = σ0 · 10^(−2u), u uniform in [0, 1]); batch sizes therefore vary between runs.
"""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import OptionError, WarpgaitError
from .runfolder import atomic_write_bytes


@dataclass
class CMAConfig:
    """CMA-ES settings: ``sigma0`` (normalized units; the report's 0.03), ``popsize`` (None = pycma's
    4 + ⌊3 ln n⌋), ``generations`` per run, ``restarts`` (BIPOP runs after the first), ``seed``, and pycma's
    ``tolfun`` / ``tolx`` stopping tolerances."""

    sigma0: float = 0.03
    popsize: int | None = None
    generations: int = 100
    restarts: int = 0
    seed: int = 1
    tolfun: float = 1e-6
    tolx: float = 1e-5

    @staticmethod
    def from_dict(d: dict, where: str = "[cma]") -> "CMAConfig":
        c = CMAConfig()
        for k, v in d.items():
            if k not in c.__dataclass_fields__:
                raise OptionError(f"{where}.{k}: unknown option (options: {', '.join(c.__dataclass_fields__)})")
            if k == "popsize" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise OptionError(f"{where}.{k}: expected a number, got {v!r}")
            if k in ("popsize", "generations", "restarts", "seed"):
                if int(v) != v or v < (2 if k == "popsize" else 1 if k == "generations" else 0):
                    raise OptionError(f"{where}.{k}: expected a whole number "
                                      f"{'>= 2' if k == 'popsize' else '>= 1' if k == 'generations' else '>= 0'}, got {v!r}")
                v = int(v)
            elif v <= 0:
                raise OptionError(f"{where}.{k}: expected a number > 0, got {v!r}")
            setattr(c, k, v)
        return c

    def to_dict(self) -> dict:
        return asdict(self)


class _Randn:
    """pycma's ``randn(λ, n)`` drawn from a numpy Generator (picklable, so checkpoints carry its state)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


def cma_strategy(x0, sigma0: float, popsize: int, rng: np.random.Generator, cfg: CMAConfig):
    """A pycma strategy over [0, 1]^n drawing its samples from ``rng`` (``cfg``: tolerances and ``generations``
    as pycma's ``maxiter``), silent and writing no files."""
    import cma

    opts = {"bounds": [0.0, 1.0], "popsize": int(popsize), "randn": _Randn(rng), "seed": np.nan, "verbose": -9,
            "tolfun": cfg.tolfun, "tolx": cfg.tolx, "maxiter": cfg.generations, "verb_disp": 0, "verb_log": 0,
            "verb_filenameprefix": "", "CMA_diagonal": False}
    return cma.CMAEvolutionStrategy(np.asarray(x0, float).tolist(), sigma0, opts)


@dataclass
class CMAResult:
    x_best: np.ndarray
    f_best: float
    history: list = field(default_factory=list)  # one dict per generation
    evaluations: int = 0
    runs: int = 1
    wall_s: float = 0.0
    stop: dict = field(default_factory=dict)
    covariance_sd: np.ndarray | None = None  # σ·sqrt(diag C) of the run that found x_best (normalized units)


class _State:
    """Everything a checkpoint holds."""

    def __init__(self, x0, cfg: CMAConfig, dim: int):
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.restart_rng = np.random.default_rng([cfg.seed, 7])
        self.lam0 = cfg.popsize or 4 + int(3 * math.log(dim))
        self.run = 0
        self.large_runs = 0
        self.evals_large = 0
        self.evals_small = 0
        self.regime = "first"
        self.es = None
        self.generation = 0  # within the run
        self.history = []
        self.x_best = np.array(x0, float)
        self.f_best = math.inf
        self.sd_best = None
        self.evaluations = 0
        self.wall_s = 0.0
        self.done = False
        self.stop = {}
        self.x0 = np.array(x0, float)

    def new_run(self):
        cfg = self.cfg
        lam, sigma = self.lam0, cfg.sigma0
        if self.run > 0:
            if self.evals_large <= self.evals_small:
                self.large_runs += 1
                lam, sigma, self.regime = self.lam0 * 2 ** self.large_runs, cfg.sigma0, "large"
            else:
                u = float(self.restart_rng.random())
                lam_l = self.lam0 * 2 ** max(self.large_runs, 1)
                lam = max(2, int(self.lam0 * (0.5 * lam_l / self.lam0) ** (u * u)))
                sigma, self.regime = cfg.sigma0 * 10 ** (-2 * u), "small"
        self.es = cma_strategy(self.x0, sigma, lam, self.rng, cfg)
        self.generation = 0


def _load_checkpoint(path: Path | None, matches):
    """The optimizer state stored at ``path`` (None when there is none); a damaged file, or one whose state
    ``matches(state)`` rejects (made with other settings), is refused with one line."""
    if path is None or not path.exists():
        return None
    try:
        state = pickle.loads(path.read_bytes())
    except Exception as e:  # noqa: BLE001 - any unpickling problem is a damaged checkpoint
        raise WarpgaitError(f"{path}: cannot read the checkpoint ({e}); delete it to start this stage afresh") from None
    if not matches(state):
        raise WarpgaitError(f"{path}: the checkpoint was made with other settings; start a new run folder")
    return state


def minimize(evaluate, x0, config: CMAConfig | None = None, checkpoint: str | Path | None = None,
             progress: bool = True, label: str = "cma", on_generation=None, fall_loss: float = 100.0) -> CMAResult:
    """Minimize ``evaluate(X (λ, n)) -> losses (λ,)`` over [0, 1]^n from ``x0``. ``fall_loss``: the loss of a
    fallen candidate, for the history's count of falls per generation.

    The start point is evaluated first (so the best point is never worse than ``x0``). ``checkpoint``: a file
    written after every generation; when it exists the run resumes from it (a finished
    run returns its stored result). ``on_generation(state_dict)``: called after each generation (e.g. to log).
    """
    cfg = config or CMAConfig()
    x0 = np.clip(np.asarray(x0, float), 0.0, 1.0)
    path = Path(checkpoint) if checkpoint else None
    st = _load_checkpoint(path, lambda s: isinstance(s, _State) and s.cfg == cfg and s.x0.shape == x0.shape
                          and np.allclose(s.x0, x0))
    if st is None:
        st = _State(x0, cfg, len(x0))
    bar = None
    if progress and not st.done:
        from tqdm import tqdm

        total = cfg.generations * (cfg.restarts + 1)
        bar = tqdm(total=total, initial=len(st.history), desc=label, unit="gen", dynamic_ncols=True, leave=True)
    try:
        if not st.history and not math.isfinite(st.f_best):  # the start point itself, so a fit never ends worse
            st.f_best = float(np.asarray(evaluate(st.x0[None]), float)[0])
            st.evaluations += 1
            if path is not None:
                atomic_write_bytes(path, pickle.dumps(st))
        while not st.done:
            if st.es is None:
                st.new_run()
            t0 = time.perf_counter()
            X = np.asarray(st.es.ask())
            f = np.asarray(evaluate(X), float)
            st.es.tell(list(X), f.tolist())
            k = int(np.argmin(f))
            if f[k] < st.f_best:
                st.f_best, st.x_best = float(f[k]), X[k].copy()
                st.sd_best = st.es.sigma * np.sqrt(np.diag(st.es.C)) if hasattr(st.es, "C") else None
            st.evaluations += len(X)
            if st.regime == "large":
                st.evals_large += len(X)
            elif st.regime == "small":
                st.evals_small += len(X)
            st.generation += 1
            dt = time.perf_counter() - t0
            st.wall_s += dt
            st.history.append({"run": st.run, "generation": st.generation, "popsize": len(X),
                               "evaluations": st.evaluations, "best": float(f[k]), "median": float(np.median(f)),
                               "best_so_far": st.f_best, "sigma": float(st.es.sigma), "wall_s": dt,
                               "fell": int(np.sum(f >= fall_loss - 1e-9))})
            stop = dict(st.es.stop())
            if stop or st.generation >= cfg.generations:
                st.stop[f"run {st.run}"] = {k2: str(v) for k2, v in stop.items()} or {"generations": cfg.generations}
                st.run += 1
                st.es = None
                if st.run > cfg.restarts:
                    st.done = True
            if path is not None:
                atomic_write_bytes(path, pickle.dumps(st))
            if on_generation:
                on_generation(st.history[-1])
            if bar is not None:
                bar.set_postfix(best=f"{st.f_best:.4g}", lam=len(X), refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return CMAResult(st.x_best, st.f_best, st.history, st.evaluations, st.run, st.wall_s, st.stop, st.sd_best)


def minimize_replicas(evaluate, x0, replicas: int, config: CMAConfig | None = None, checkpoint=None,
                      progress: bool = True, label: str = "replicas") -> list:
    """``replicas`` independent CMA-ES runs in lockstep: every generation, all replicas' candidates are evaluated in
    one call ``evaluate(X (replicas·λ, n)) -> losses``, replica r owning rows [r·λ, (r+1)·λ) — what a bootstrap
    needs (each replica scores against its own resampled loss, see :class:`~warpgait.population.BodyEvaluator`'s
    ``frame_weights``). Replica r uses seed ``seed + r``; no restarts; a replica that meets pycma's stopping
    criteria keeps its block filled with its best point (results discarded) until all are done or
    ``generations`` is reached. Checkpointed after every generation like :func:`minimize`. Returns one
    :class:`CMAResult` per replica."""
    cfg = replace(config or CMAConfig(), restarts=0)
    x0 = np.clip(np.asarray(x0, float), 0.0, 1.0)
    path = Path(checkpoint) if checkpoint else None
    states = _load_checkpoint(path, lambda s: isinstance(s, list) and len(s) == replicas
                              and s[0].cfg == replace(cfg, seed=cfg.seed) and s[0].x0.shape == x0.shape
                              and np.allclose(s[0].x0, x0))
    if states is None:
        states = [_State(x0, replace(cfg, seed=cfg.seed + r), len(x0)) for r in range(replicas)]
    bar = None
    if progress and not all(st.done for st in states):
        from tqdm import tqdm

        bar = tqdm(total=cfg.generations, initial=states[0].generation, desc=label, unit="gen", dynamic_ncols=True)
    try:
        if not math.isfinite(states[0].f_best) and not states[0].history:
            f0 = np.asarray(evaluate(np.repeat(x0[None], replicas, axis=0)), float)
            for r, st in enumerate(states):
                st.f_best, st.evaluations = float(f0[r]), 1
            if path is not None:
                atomic_write_bytes(path, pickle.dumps(states))
        while not all(st.done for st in states):
            t0 = time.perf_counter()
            blocks = []
            for st in states:
                if st.es is None and not st.done:
                    st.new_run()
                blocks.append(np.asarray(st.es.ask()) if not st.done else None)
            lam = max(len(b) for b in blocks if b is not None)
            X = np.concatenate([b if b is not None else np.repeat(st.x_best[None], lam, axis=0)
                                for b, st in zip(blocks, states)])
            f = np.asarray(evaluate(X), float).reshape(replicas, lam)
            dt = time.perf_counter() - t0
            for r, (st, b) in enumerate(zip(states, blocks)):
                if b is None:
                    continue
                st.es.tell(list(b), f[r].tolist())
                k = int(np.argmin(f[r]))
                if f[r, k] < st.f_best:
                    st.f_best, st.x_best = float(f[r, k]), b[k].copy()
                    st.sd_best = st.es.sigma * np.sqrt(np.diag(st.es.C)) if hasattr(st.es, "C") else None
                st.evaluations += len(b)
                st.generation += 1
                st.wall_s += dt / replicas
                st.history.append({"run": 0, "generation": st.generation, "popsize": len(b),
                                   "evaluations": st.evaluations, "best": float(f[r, k]),
                                   "median": float(np.median(f[r])), "best_so_far": st.f_best,
                                   "sigma": float(st.es.sigma), "wall_s": dt / replicas})
                stop = dict(st.es.stop())
                if stop or st.generation >= cfg.generations:
                    st.stop["run 0"] = {k2: str(v) for k2, v in stop.items()} or {"generations": cfg.generations}
                    st.done, st.es = True, None
            if path is not None:
                atomic_write_bytes(path, pickle.dumps(states))
            if bar is not None:
                bar.set_postfix(best=f"{min(st.f_best for st in states):.4g}", refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return [CMAResult(st.x_best, st.f_best, st.history, st.evaluations, 1, st.wall_s, st.stop, st.sd_best)
            for st in states]
