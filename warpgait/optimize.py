"""CMA-ES (pycma) over normalized parameters, one batched evaluation per generation, checkpointed every generation.

Reproducibility: pycma draws its samples through the ``randn`` option, bound here to a :class:`numpy.random.Generator`
seeded from ``seed`` (pycma's own ``seed`` option would reseed numpy's global generator instead); restart decisions
use a second generator from the same seed. A checkpoint is written atomically after every generation, so a run
killed at any moment resumes from the last finished generation to exactly the result of an uninterrupted run.

Checkpoints are pickle-free: a journal, not a snapshot. pycma's ``CMAEvolutionStrategy`` is a graph of a dozen
objects (options, sampler, step-size adaptation, boundary handler, best-solution record …) whose attributes change
between pycma versions, and its options may be strings that pycma ``eval``s (behind a word filter of its own) when
a strategy is built — so a restricted unpickler admitting its classes would still let a tampered file call their
constructors with arguments of its choosing and set any attribute, and its safety would rest on auditing all of
pycma. Instead a checkpoint holds only numbers: the settings (:class:`CMAConfig`, the start point, the replica
count), the start point's loss and, per generation, the losses told to pycma, the generation's wall time and a
SHA-256 prefix of the candidates it drew. Resuming builds a fresh optimizer from the caller's settings (a
checkpoint made with others is refused) and replays the generations — ``ask`` (pycma's sampling is a deterministic
function of its seeded generator) then ``tell`` with the stored losses, no evaluation — which rebuilds every object,
generator, restart decision, the history and the best point bit for bit; a generation that draws other candidates
than were evaluated (another numpy or pycma) is refused rather than resumed to a different result. Replaying costs
pycma's own ``ask`` and ``tell`` per generation (milliseconds), no evaluation.

The file is compact JSON behind a ``warpgait-checkpoint 1 sha256:<64 hex>`` first line
(:func:`~warpgait.runfolder.read_sealed`; the digest is inside the file so that one atomic rename replaces both): a
damaged, truncated, unreadable or unsealed checkpoint (an older pickle one included) is refused with one line,
:class:`CheckpointError`, before it is parsed. The digest detects corruption, not a deliberate edit (an editor can
reseal); an edited journal can at worst steer the search, never run code.

Restarts: ``restarts`` > 0 runs BIPOP (Hansen 2009): after each run the regime that has used fewer evaluations so
far goes next (the first, default run counts for neither) — a large-population run (λ doubled each time, σ0) or a small one (λ_s = ⌊λ0 (λ_l / 2λ0)^(u²)⌋,
σ = σ0 · 10^(−2u), u uniform in [0, 1]); batch sizes therefore vary between runs.
"""

from __future__ import annotations

import atexit
import hashlib
import json
import math
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import OptionError, WarpgaitError
from .runfolder import _json_default, atomic_write_sealed, read_sealed

_CK_TAG = b"warpgait-checkpoint 1"
_CK_HINT = "delete it to start this stage afresh"


class CheckpointError(WarpgaitError):
    """A checkpoint that cannot be resumed (unreadable, damaged, made with other settings, or not replaying);
    the message is one line naming the file."""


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
        if not isinstance(d, dict):
            raise OptionError(f"{where}: expected a table (e.g. [cma] popsize = 16), got {d!r}")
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
            if k == "sigma0" and v > 0.5:
                raise OptionError(f"{where}.sigma0: expected a step size in (0, 0.5] of the normalized parameters "
                                  f"(each in [0, 1]), got {v!r}")
            setattr(c, k, v)
        return c

    def to_dict(self) -> dict:
        return asdict(self)


class _Randn:
    """pycma's ``randn(λ, n)`` drawn from a numpy Generator."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


_preload: threading.Thread | None = None


def _import_cma() -> None:
    try:
        import cma  # noqa: F401
    except Exception:  # noqa: BLE001  (the fit's own import raises it, where it is reported)
        pass


def preload_cma() -> None:
    """Start importing pycma in a background thread, once: its import takes 1–2 s (it imports scipy.stats and
    matplotlib), which a command that will run CMA-ES then spends beside its set-up (the target's walk, building
    models, loading kernels: a GPU's waits release the GIL) instead of at its first generation. The fit's own
    ``import cma`` waits for it (Python's import lock); the process waits for it at exit."""
    global _preload
    if _preload is not None or "cma" in sys.modules:
        return
    _preload = threading.Thread(target=_import_cma, name="warpgait-import-cma", daemon=True)
    _preload.start()
    atexit.register(_preload.join)


def cma_strategy(x0, sigma0: float, popsize: int, rng: np.random.Generator, cfg: CMAConfig) -> "BoxedStrategy":
    """A pycma strategy over [0, 1]^n drawing its samples from ``rng`` (``cfg``: tolerances and ``generations``
    as pycma's ``maxiter``), silent and writing no files; the box as :class:`BoxedStrategy` handles it."""
    if np.size(x0) == 1 and sigma0 > 0.25:  # pycma cannot start a one-dimensional search with a larger step
        raise OptionError(f"sigma0: {sigma0:g} is too large for a one-parameter search (at most 0.25 of the "
                          "normalized range)")
    return BoxedStrategy(x0, sigma0, popsize, rng, cfg)


class BoxedStrategy:
    """pycma's CMA-ES over the box [0, 1]^n, the box handled here for the whole population at once.

    pycma's ``bounds`` option maps each sampled point (genotype) into the box by its linear-quadratic transformation
    (``cma.transformations.BoxConstraintsLinQuadTransformation``: the identity inside, quadratic near and mirrored
    beyond each bound) one point at a time in Python, and keeps every point in an archive to map it back in ``tell``:
    at λ 4,096 and n 60, ask and tell took 0.18 s a generation on the 2-core development machine from the box's centre
    (``bench/results/cma_overhead.json``; 0.30 s from a start on the bounds), about a GPU's whole evaluation of a
    small population. Here pycma samples without bounds, :meth:`ask` applies the same transformation with the same
    arithmetic to the whole (λ, n) array, and :meth:`tell` hands pycma the genotypes it drew, so the search is the
    one pycma runs with ``bounds = [0, 1]`` bit for bit (candidates, mean, step size, stop conditions;
    ``tests/test_cma_box.py``), at 0.094 s a generation there. The start point enters as pycma's ``bounds`` would
    take it (its inverse transformation), and the per-coordinate step size is capped at pycma's
    ``maxstd_boundrange`` of the box's width, as pycma caps it for bounded searches."""

    def __init__(self, x0, sigma0: float, popsize: int, rng: np.random.Generator, cfg: CMAConfig):
        import cma
        from cma.boundary_handler import BoundTransform
        from cma.transformations import BoxConstraintsLinQuadTransformation

        x0 = np.atleast_1d(np.asarray(x0, float))
        n = x0.size
        tf = BoxConstraintsLinQuadTransformation([[0.0, 1.0]])
        tf.initialize(n)
        self._lb, self._ub, self._al, self._au = (np.asarray(a, float) for a in (tf._lb, tf._ub, tf._al, tf._au))
        boundrange = float(cma.CMAOptions().eval("maxstd_boundrange"))
        opts = {"popsize": int(popsize), "randn": _Randn(rng), "seed": np.nan, "verbose": -9,
                "tolfun": cfg.tolfun, "tolx": cfg.tolx, "maxiter": cfg.generations, "verb_disp": 0, "verb_log": 0,
                "verb_filenameprefix": "", "CMA_diagonal": False, "maxstd": ((self._ub - self._lb) * boundrange).tolist()}
        mean0 = np.asarray(BoundTransform([0.0, 1.0]).inverse(x0.copy()), float)
        self.es = cma.CMAEvolutionStrategy(mean0.tolist(), sigma0, opts)
        self._genotypes = None

    def into_box(self, genotypes: np.ndarray) -> np.ndarray:
        """pycma's linear-quadratic box transformation of (λ, n) genotypes, row by row as pycma computes it for one
        point (the same operations in the same order, so the same bits) → (λ, n) points in [0, 1]^n."""
        y = np.array(genotypes, dtype=float, copy=True)
        shape = y.shape
        lb, ub, al, au = (np.broadcast_to(a, shape) for a in (self._lb, self._ub, self._al, self._au))
        far = (y < lb - 2 * al - (ub - lb) / 2.0) | (y > ub + 2 * au + (ub - lb) / 2.0)
        if far.any():  # shift by whole periods into [lb - 2 al - w/2, ub + 2 au + w/2]
            r = 2 * (ub[far] - lb[far] + al[far] + au[far])
            start = lb[far] - 2 * al[far] - (ub[far] - lb[far]) / 2.0
            y[far] -= r * ((y[far] - start) // r)
        i = y > ub + au  # mirror at the outer edges
        y[i] -= 2 * (y[i] - ub[i] - au[i])
        i = y < lb - al
        y[i] += 2 * (lb[i] - al[i] - y[i])
        i = y < lb + al  # quadratic near the bounds
        y[i] = lb[i] + (y[i] - (lb[i] - al[i])) ** 2 / 4 / al[i]
        i = y > ub - au
        y[i] = ub[i] - (y[i] - (ub[i] + au[i])) ** 2 / 4 / au[i]
        return y

    def ask(self) -> np.ndarray:
        """This generation's candidates, (λ, n) in [0, 1]^n."""
        self._genotypes = np.asarray(self.es.ask())
        return self.into_box(self._genotypes)

    def tell(self, f) -> None:
        """The losses (λ,) of the candidates of the last :meth:`ask`, in their order."""
        if self._genotypes is None or len(f) != len(self._genotypes):
            raise ValueError(f"tell: {len(f)} losses for the {0 if self._genotypes is None else len(self._genotypes)} "
                             "candidates of the last ask")
        self.es.tell(list(self._genotypes), [float(v) for v in f])
        self._genotypes = None

    @property
    def sigma(self) -> float:
        return float(self.es.sigma)

    @property
    def covariance(self) -> np.ndarray | None:
        """pycma's covariance matrix C (n, n) of the genotypes, in units of σ², or None when it keeps none."""
        return getattr(self.es, "C", None)

    def stop(self) -> dict:
        return dict(self.es.stop())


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
    """One optimizer: pycma's strategy, its generators, the BIPOP bookkeeping, the history and the best point
    (rebuilt on resume by replaying the checkpoint's generations through :meth:`ask` / :meth:`tell`)."""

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

    def ask(self) -> np.ndarray:
        """This generation's candidates (λ, n), starting the next run first if the last one ended."""
        if self.es is None:
            self.new_run()
        return self.es.ask()

    def tell(self, X, f, dt: float, fall_loss: float | None):
        """Pass the losses ``f`` of the candidates ``X`` from :meth:`ask` to pycma and keep the books
        (``fall_loss`` None: no count of falls in the history)."""
        cfg = self.cfg
        self.es.tell(f)
        k = int(np.argmin(f))
        if f[k] < self.f_best:
            self.f_best, self.x_best = float(f[k]), X[k].copy()
            C = self.es.covariance
            self.sd_best = None if C is None else self.es.sigma * np.sqrt(np.diag(C))
        self.evaluations += len(X)
        if self.regime == "large":
            self.evals_large += len(X)
        elif self.regime == "small":
            self.evals_small += len(X)
        self.generation += 1
        self.wall_s += dt
        h = {"run": self.run, "generation": self.generation, "popsize": len(X), "evaluations": self.evaluations,
             "best": float(f[k]), "median": float(np.median(f)), "best_so_far": self.f_best,
             "sigma": self.es.sigma, "wall_s": dt}
        if fall_loss is not None:
            h["fell"] = int(np.sum(f >= fall_loss - 1e-9))
        self.history.append(h)
        stop = self.es.stop()
        if stop or self.generation >= cfg.generations:
            self.stop[f"run {self.run}"] = {k2: str(v) for k2, v in stop.items()} or {"generations": cfg.generations}
            self.run += 1
            self.es = None
            if self.run > cfg.restarts:
                self.done = True


def _x_digest(X) -> str:
    """A SHA-256 prefix of a generation's candidates (float64 bytes), to check that a replay draws them again."""
    return hashlib.sha256(np.ascontiguousarray(X, dtype=np.float64).tobytes()).hexdigest()[:16]


def _numbers(v, n: int | None, what: str) -> np.ndarray:
    if not isinstance(v, list) or (n is not None and len(v) != n) \
            or not all(type(a) in (int, float) for a in v):
        raise ValueError(f"{what}: expected {n if n is not None else 'a list of'} numbers")
    return np.array(v, dtype=float)


class _Checkpoint:
    """The journal a checkpoint holds (see the module docstring) and its file."""

    def __init__(self, path: Path | None, kind: str, cfg: CMAConfig, x0: np.ndarray, replicas: int):
        import cma

        self.path, self.kind, self.replicas = path, kind, replicas
        self.payload = {"format": 1, "kind": kind, "config": cfg.to_dict(), "x0": x0.tolist(), "replicas": replicas,
                        "versions": {"numpy": np.__version__, "cma": cma.__version__}, "f0": None,
                        "generations": []}

    def load(self) -> dict | None:
        """The stored journal (None when there is no file), verified and checked against these settings; its
        generations are replayed by the caller through :meth:`replayed`. Refusals raise :class:`CheckpointError`."""
        path = self.path
        if path is None:
            return None
        try:
            if not path.exists():
                return None
        except OSError as e:
            raise CheckpointError(f"{path}: cannot read the checkpoint ({e.strerror or e}); {_CK_HINT}") from None
        data = read_sealed(path, _CK_TAG, CheckpointError, "checkpoint", _CK_HINT)
        mine = self.payload
        try:
            p = json.loads(data)
            if not isinstance(p, dict) or p.get("format") != 1 or not isinstance(p.get("generations"), list):
                raise ValueError("not a format-1 journal")
            same = (p.get("kind") == self.kind and p.get("replicas") == self.replicas
                    and p.get("config") == mine["config"] and isinstance(p.get("x0"), list)
                    and len(p["x0"]) == len(mine["x0"]))
            if same:
                x0 = _numbers(p["x0"], len(mine["x0"]), "x0")
                same = bool(np.allclose(x0, mine["x0"]))
            if not same:
                raise CheckpointError(f"{path}: the checkpoint was made with other settings; start a new run folder")
            _numbers(p["f0"], self.replicas, "f0")
            for i, g in enumerate(p["generations"]):
                if not isinstance(g, dict) or set(g) != {"f", "x", "wall_s"} or not isinstance(g["x"], str) \
                        or type(g["wall_s"]) not in (int, float):
                    raise ValueError(f"generation {i + 1}: malformed")
                _numbers(g["f"], None, f"generation {i + 1}")
        except CheckpointError:
            raise
        except (ValueError, TypeError, KeyError, OverflowError, RecursionError) as e:
            raise CheckpointError(f"{path}: malformed checkpoint ({e}); {_CK_HINT}") from None
        self.stored = p
        self.payload = {**mine, "x0": p["x0"]}
        return p

    def replayed(self, i: int, X, n_losses: int) -> tuple:
        """Stored generation ``i`` (losses, wall time) for candidates ``X`` just drawn again; refused when
        ``X`` are not the candidates it evaluated."""
        g = self.stored["generations"][i]
        if _x_digest(X) != g["x"]:
            made, now = self.stored.get("versions"), self.payload["versions"]
            made = ", ".join(f"{k} {made.get(k)!r}"[:40] for k in now) if isinstance(made, dict) else "unknown versions"
            now = ", ".join(f"{k} {v}" for k, v in now.items())
            raise CheckpointError(f"{self.path}: generation {i + 1} of the checkpoint replays to other candidates "
                                  f"than it evaluated (made with {made}; now {now}); {_CK_HINT}")
        f = np.array(g["f"], dtype=float)
        if len(f) != n_losses:
            raise CheckpointError(f"{self.path}: generation {i + 1} of the checkpoint holds {len(f)} losses for "
                                  f"{n_losses} candidates; {_CK_HINT}")
        self.payload["generations"].append(g)
        return f, float(g["wall_s"])

    def too_many(self):
        raise CheckpointError(f"{self.path}: the checkpoint holds more generations than the run has; {_CK_HINT}")

    def record(self, X, f, dt: float):
        self.payload["generations"].append({"f": np.asarray(f, float).reshape(-1).tolist(), "x": _x_digest(X),
                                            "wall_s": float(dt)})
        self.write()

    def write(self):
        if self.path is not None:
            data = json.dumps(self.payload, separators=(",", ":"), default=_json_default).encode("utf-8")
            atomic_write_sealed(self.path, data, _CK_TAG)


def minimize(evaluate, x0, config: CMAConfig | None = None, checkpoint: str | Path | None = None,
             progress: bool = True, label: str = "cma", on_generation=None, fall_loss: float = 100.0) -> CMAResult:
    """Minimize ``evaluate(X (λ, n)) -> losses (λ,)`` over [0, 1]^n from ``x0``. ``fall_loss``: the loss of a
    fallen candidate, for the history's count of falls per generation.

    The start point is evaluated first (so the best point is never worse than ``x0``). ``checkpoint``: a file
    written after every generation; when it exists the run resumes from it (a finished
    run returns its stored result; a damaged one, or one made with other settings, raises :class:`CheckpointError`).
    ``on_generation(state_dict)``: called after each generation (e.g. to log).
    """
    cfg = config or CMAConfig()
    x0 = np.clip(np.asarray(x0, float), 0.0, 1.0)
    ck = _Checkpoint(Path(checkpoint) if checkpoint else None, "minimize", cfg, x0, 1)
    stored = ck.load()
    if stored is not None:
        x0 = np.array(stored["x0"], float)  # the start point exactly as the run began from it
    st = _State(x0, cfg, len(x0))
    if stored is not None:
        st.f_best, st.evaluations = float(stored["f0"][0]), 1
        ck.payload["f0"] = stored["f0"]
        for i in range(len(stored["generations"])):
            if st.done:
                ck.too_many()
            X = st.ask()
            f, dt = ck.replayed(i, X, len(X))
            st.tell(X, f, dt, fall_loss)
    bar = None
    if progress and not st.done:
        from tqdm import tqdm

        total = cfg.generations * (cfg.restarts + 1)
        bar = tqdm(total=total, initial=len(st.history), desc=label, unit="gen", dynamic_ncols=True, leave=True)
    try:
        if ck.payload["f0"] is None:  # the start point itself, so a fit never ends worse
            st.f_best = float(np.asarray(evaluate(st.x0[None]), float).reshape(-1)[0])
            st.evaluations += 1
            ck.payload["f0"] = [st.f_best]
            ck.write()
        while not st.done:
            t0 = time.perf_counter()
            X = st.ask()
            f = np.asarray(evaluate(X), float).reshape(len(X))
            dt = time.perf_counter() - t0
            st.tell(X, f, dt, fall_loss)
            ck.record(X, f, dt)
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
    ck = _Checkpoint(Path(checkpoint) if checkpoint else None, "replicas", cfg, x0, replicas)
    stored = ck.load()
    if stored is not None:
        x0 = np.array(stored["x0"], float)
    states = [_State(x0, replace(cfg, seed=cfg.seed + r), len(x0)) for r in range(replicas)]

    def ask():
        blocks = [st.ask() if not st.done else None for st in states]
        lam = max(len(b) for b in blocks if b is not None)
        X = np.concatenate([b if b is not None else np.repeat(st.x_best[None], lam, axis=0)
                            for b, st in zip(blocks, states)])
        return blocks, X, lam

    def tell(blocks, f, lam, dt):
        f = f.reshape(replicas, lam)
        for r, (st, b) in enumerate(zip(states, blocks)):
            if b is not None:
                st.tell(b, f[r], dt / replicas, None)

    if stored is not None:
        for st, f0 in zip(states, stored["f0"]):
            st.f_best, st.evaluations = float(f0), 1
        ck.payload["f0"] = stored["f0"]
        for i in range(len(stored["generations"])):
            if all(st.done for st in states):
                ck.too_many()
            blocks, X, lam = ask()
            f, dt = ck.replayed(i, X, replicas * lam)
            tell(blocks, f, lam, dt)
    bar = None
    if progress and not all(st.done for st in states):
        from tqdm import tqdm

        bar = tqdm(total=cfg.generations, initial=states[0].generation, desc=label, unit="gen", dynamic_ncols=True)
    try:
        if ck.payload["f0"] is None:
            f0 = np.asarray(evaluate(np.repeat(x0[None], replicas, axis=0)), float).reshape(replicas)
            for r, st in enumerate(states):
                st.f_best, st.evaluations = float(f0[r]), 1
            ck.payload["f0"] = f0.tolist()
            ck.write()
        while not all(st.done for st in states):
            t0 = time.perf_counter()
            blocks, X, lam = ask()
            f = np.asarray(evaluate(X), float).reshape(replicas * lam)
            dt = time.perf_counter() - t0
            tell(blocks, f, lam, dt)
            ck.record(X, f, dt)
            if bar is not None:
                bar.set_postfix(best=f"{min(st.f_best for st in states):.4g}", refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return [CMAResult(st.x_best, st.f_best, st.history, st.evaluations, 1, st.wall_s, st.stop, st.sd_best)
            for st in states]
