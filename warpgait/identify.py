"""Body-model identification: the founding report's central experiment.

A healthy and a pathological (weighted) walk become targets; CMA-ES (:mod:`warpgait.optimize`) fits the segment
masses and inertias (:mod:`warpgait.params`) of the personal model so that the model, walked by one fixed
controller, matches each; the difference of the two fits says where the body changed.

Stages (each checkpointed under the run folder's ``checkpoints/``):

0. *controller calibration* (optional, beyond the report): a few controller parameters — the canonical walk's
   adjustments named in ``calibrate`` (e.g. ``cd``, ``cv``, ``duration``, ``swing_hip_offset``) — are fitted so the
   start model walks the healthy target with a low loss; the controller is then fixed;
1. *body fit* on the healthy target, then on the pathological target, from the start model each time (optionally
   staged: masses first, then inertias with the masses fixed). With ``horizons`` (e.g. ``[2.0]``) each stage is
   first fitted over those shorter stretches of the walk, each from the previous best with the step size
   ``sigma0 · horizon_sigma``, and last over the whole ``duration``: a walk is chaotic, so the loss over 4 s is
   rugged near the truth (in twin experiments CMA-ES settled in local minima 5–11 % off), while over 2 s it is
   smoother and already points the right way (horizon continuation).

Modes: ``two-capture`` (the controller comes from the healthy capture and walks both), ``single-capture`` (the
report's: the pathological capture is converted and fitted alone; Δ against the start model).

:func:`identify_pair` is the method (the README's "Identification"), per capture:

* the capture's *initial state* is fitted (:mod:`warpgait.initial_state`: root heading, height, linear and
  angular velocity): for the healthy capture first over its first ``initial_state_seconds`` with the start model,
  then again jointly with the healthy body over the whole duration; for the pathological one jointly with the
  change (sparse) or first with the healthy fit (free);
* the *healthy* body: all segment masses (and inertias unless ``mass_only``) in the report's bounds without the
  added-weight allowance (nothing is hung on a healthy walker), left and right sharing their values
  (``healthy_symmetric``), summing to the weighed mass when it is given;
* the *change*: ``change = "sparse"`` (default) — the healthy fit plus point masses on the few segments that the
  single-segment hypotheses rank highest, Δ ± SD by a step bootstrap (:mod:`warpgait.change`); ``"free"`` — the
  report's form, every segment refitted from the start model (within its bounds + allowance, summing to the
  weighed pathological mass when given), Δ = the difference of the two fits (uncertainty: the CMA-ES spread).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .arguments import record_substeps
from .prepare import PreparedCapture, prepare_capture  # noqa: F401 - re-exported: the capture stage
from .errors import OptionError, WarpgaitError
from .loss import LossConfig, Target
from .optimize import CMAConfig, minimize
from .params import BodyParameters, ParameterSpec
from .population import BodyEvaluator


@dataclass
class IdentifyConfig:
    """Everything that defines a fit (written to the run folder as ``config.toml``)."""

    dt: float = 1.0 / 1200.0  # simulation step [s] (coarser than the engine's default 1/2400, see the README)
    record_dt: float = 1.0 / 24.0  # loss frame spacing [s]
    duration: float | None = 4.0  # seconds of each target used (None = all)
    # Butterworth low-pass of captured joint rotations [Hz]: 6, not the report's 2 Hz, which attenuates the gait's
    # second harmonic (≈ 2.4 Hz; 5–6° at hip and knee) — a bias the fit absorbs into the masses (README)
    cutoff: float = 6.0
    staged: bool = False
    horizons: tuple = ()  # shorter loss horizons [s] fitted first, in order (horizon continuation)
    horizon_sigma: float = 0.3  # step size of each later horizon's CMA-ES run, relative to cma.sigma0
    calibrate: tuple = ()  # controller adjustments fitted in stage 0 (two-capture mode)
    calibrate_generations: int = 30
    initial_state: bool = True  # fit each capture's initial state (nuisance parameters) before its body
    initial_state_seconds: float = 1.5  # horizon of that fit [s]
    initial_state_generations: int = 30
    hypothesis_state_generations: int = 15  # initial-state fit of each single-segment hypothesis
    hypothesis_state_popsize: int = 8
    hypothesis_state_sigma: float = 0.08  # its CMA-ES step (0.15, from the capture's state, until 2026-12-18)
    hypothesis_null_generations: int = 60  # the null hypothesis' initial state fitted first (0: off), every
    hypothesis_null_popsize: int = 16  # hypothesis's own fit then starting from it
    hypothesis_chaos_samples: int = 8  # each hypothesis scored as the mean loss over this many indistinguishable starts
    change: str = "sparse"  # "sparse" (hypotheses + point masses + bootstrap) or "free" (the report's form)
    change_top: int = 3  # segments kept from the hypothesis ranking
    change_generations: int = 40
    change_popsize: int | None = None  # None: pycma's default for 2·change_top parameters
    change_sigma0: float = 0.2
    # "parsimonious": the fewest segments that hold the difference unless the joint top-`change_top` fit lowers the
    # loss by more than change_margin × its chaotic SD (warpgait.change); "joint": always the joint fit
    change_select: str = "parsimonious"
    change_margin: float = 2.0
    # the spread change_margin counts in when the ranking decides which hypotheses (or segment sets) are fitted:
    # "sd", the SD of one start's loss (could a fit from there still win?; fits more candidates; the default since
    # all 7 twin units it changes were measured: docs/identification.md), or "se", the standard error of two means
    # over hypothesis_chaos_samples starts (can the means be told apart?)
    change_margin_spread: str = "sd"
    # several weights (no single segment holds the weighed difference): the segment sets ranked within the margin of
    # the best one, at most this many, are fitted beside it (warpgait.change.rank_segment_sets)
    change_alternatives: int = 2
    change_vote: bool = True  # the model every bootstrap replica chose most often is kept (False: the unweighted fit's)
    bootstrap: int = 8  # step-bootstrap replicas of the change fit (0: no uncertainty)
    healthy_allowance: bool = False  # let the healthy fit use the added-weight allowance (the report's bounds)
    start_settle: float = 0.2  # a capture's target starts this long after its first left-foot contact [s]
    healthy_joint_state: bool = True  # refit the healthy capture's initial state jointly with its body
    healthy_symmetric: bool = True  # left/right pairs share their parameters in the healthy fit (when the start
    # model is symmetric): a healthy body's left/right differences are within the capture's noise, and fitting
    # them freely made the change search confuse the legs (docs/identification.md)
    device: str | None = None
    # the engines' kernel schedule (warpgait.engine.Engine): "auto" (the faster for the device and batch size),
    # "world" (one thread per world; the CPU's) or "block" (one thread block per world, a lane per body; for GPUs).
    # Same results (bit for bit on the CPU)
    schedule: str = "auto"
    # Ray actors every batch is split over (warpgait.sweep.ShardedEvaluator, one engine each; with device cuda one
    # GPU each); None: this process (its CPU threads). Same results either way (bit for bit on the CPU)
    shards: int | None = None
    cma: CMAConfig = field(default_factory=CMAConfig)
    parameters: ParameterSpec = field(default_factory=ParameterSpec)
    loss: LossConfig = field(default_factory=LossConfig)

    def to_dict(self) -> dict:
        return {"dt": self.dt, "record_dt": self.record_dt, "duration": self.duration, "cutoff": self.cutoff,
                "staged": self.staged, "horizons": list(self.horizons), "horizon_sigma": self.horizon_sigma,
                "calibrate": list(self.calibrate), "calibrate_generations": self.calibrate_generations,
                "initial_state": self.initial_state, "initial_state_seconds": self.initial_state_seconds,
                "initial_state_generations": self.initial_state_generations,
                "hypothesis_state_generations": self.hypothesis_state_generations,
                "hypothesis_state_popsize": self.hypothesis_state_popsize,
                "hypothesis_state_sigma": self.hypothesis_state_sigma,
                "hypothesis_null_generations": self.hypothesis_null_generations,
                "hypothesis_null_popsize": self.hypothesis_null_popsize,
                "hypothesis_chaos_samples": self.hypothesis_chaos_samples, "change": self.change,
                "change_top": self.change_top, "change_generations": self.change_generations,
                "change_popsize": self.change_popsize, "change_sigma0": self.change_sigma0,
                "change_select": self.change_select, "change_margin": self.change_margin,
                "change_margin_spread": self.change_margin_spread,
                "change_alternatives": self.change_alternatives, "change_vote": self.change_vote,
                "bootstrap": self.bootstrap, "healthy_allowance": self.healthy_allowance,
                "start_settle": self.start_settle, "healthy_joint_state": self.healthy_joint_state,
                "healthy_symmetric": self.healthy_symmetric,
                "device": self.device, "schedule": self.schedule, "shards": self.shards, "cma": self.cma.to_dict(),
                "parameters": self.parameters.to_dict(),
                "loss": self.loss.to_dict()}

    @staticmethod
    def from_dict(d: dict, where: str = "config") -> "IdentifyConfig":
        from .walks import ADJUSTMENT_NAMES

        if not isinstance(d, dict):
            raise OptionError(f"{where}: expected a table, got {d!r}")
        c = IdentifyConfig()
        for k, v in d.items():
            if k == "cma":
                c.cma = CMAConfig.from_dict(v, f"{where}.cma")
            elif k == "parameters":
                c.parameters = ParameterSpec.from_dict(v, f"{where}.parameters")
            elif k == "loss":
                c.loss = LossConfig.from_dict(v, f"{where}.loss")
            elif k in ("dt", "record_dt", "cutoff"):
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                    raise OptionError(f"{where}.{k}: expected a time > 0 s, got {v!r}")
                setattr(c, k, float(v))
            elif k == "duration":
                if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0):
                    raise OptionError(f"{where}.duration: expected seconds > 0, got {v!r}")
                c.duration = None if v is None else float(v)
            elif k == "horizons":
                if not isinstance(v, (list, tuple)) or not all(
                        isinstance(h, (int, float)) and not isinstance(h, bool) and h > 0 for h in v):
                    raise OptionError(f"{where}.horizons: expected a list of seconds > 0, got {v!r}")
                c.horizons = tuple(float(h) for h in v)
            elif k == "horizon_sigma":
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                    raise OptionError(f"{where}.horizon_sigma: expected a number > 0, got {v!r}")
                c.horizon_sigma = float(v)
            elif k == "staged":
                if not isinstance(v, bool):
                    raise OptionError(f"{where}.staged: expected true or false")
                c.staged = v
            elif k == "calibrate":
                if not isinstance(v, (list, tuple)) or not all(isinstance(a, str) for a in v):
                    raise OptionError(f"{where}.calibrate: expected a list of controller parameter names "
                                      f"({', '.join(ADJUSTMENT_NAMES)}), got {v!r}")
                bad = [a for a in v if a not in ADJUSTMENT_NAMES]
                if bad:
                    raise OptionError(f"{where}.calibrate: unknown controller parameter(s) {', '.join(bad)} "
                                      f"(known: {', '.join(ADJUSTMENT_NAMES)})")
                c.calibrate = tuple(v)
            elif k in ("calibrate_generations", "initial_state_generations", "change_generations", "change_top",
                       "bootstrap", "change_popsize", "hypothesis_state_generations", "hypothesis_state_popsize",
                       "hypothesis_chaos_samples", "hypothesis_null_generations", "hypothesis_null_popsize",
                       "change_alternatives"):
                if k == "change_popsize" and v is None:
                    continue
                low = {"bootstrap": 0, "change_popsize": 2, "hypothesis_state_popsize": 2,
                       "hypothesis_null_generations": 0, "hypothesis_null_popsize": 2,
                       "change_alternatives": 0}.get(k, 1)
                if isinstance(v, bool) or not isinstance(v, int) or v < low:
                    raise OptionError(f"{where}.{k}: expected a whole number >= {low}, got {v!r}")
                setattr(c, k, v)
            elif k == "start_settle":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 0.5:
                    raise OptionError(f"{where}.start_settle: expected seconds in [0, 0.5), got {v!r}")
                c.start_settle = float(v)
            elif k in ("initial_state_seconds", "change_sigma0", "hypothesis_state_sigma"):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                    raise OptionError(f"{where}.{k}: expected a number > 0, got {v!r}")
                setattr(c, k, float(v))
            elif k in ("initial_state", "healthy_allowance", "healthy_joint_state", "healthy_symmetric",
                       "change_vote"):
                if not isinstance(v, bool):
                    raise OptionError(f"{where}.{k}: expected true or false, got {v!r}")
                setattr(c, k, v)
            elif k == "change_select":
                if v not in ("parsimonious", "joint"):
                    raise OptionError(f"{where}.change_select: expected \"parsimonious\" or \"joint\", got {v!r}")
                c.change_select = v
            elif k == "change_margin":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                    raise OptionError(f"{where}.change_margin: expected a number >= 0, got {v!r}")
                c.change_margin = float(v)
            elif k == "change_margin_spread":
                if v not in ("se", "sd"):
                    raise OptionError(f"{where}.change_margin_spread: expected \"se\" or \"sd\", got {v!r}")
                c.change_margin_spread = v
            elif k == "change":
                if v not in ("sparse", "free"):
                    raise OptionError(f"{where}.change: expected \"sparse\" or \"free\", got {v!r}")
                c.change = v
            elif k == "device":
                from .device import check_device_name

                c.device = check_device_name(v, f"{where}.device")
            elif k == "schedule":
                from .engine import SCHEDULES

                if v not in SCHEDULES:
                    raise OptionError(f"{where}.schedule: expected one of {', '.join(SCHEDULES)}, got {v!r}")
                c.schedule = v
            elif k == "shards":
                if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                    raise OptionError(f"{where}.shards: expected a whole number >= 1, got {v!r}")
                c.shards = v
            else:
                raise OptionError(f"{where}.{k}: unknown option")
        record_substeps(c.record_dt, c.dt, f"{where}.record_dt", "dt")
        if c.duration is not None and any(h >= c.duration for h in c.horizons):
            raise OptionError(f"{where}.horizons: each horizon must be shorter than duration ({c.duration} s), "
                              f"got {list(c.horizons)}")
        return c

    def horizon_schedule(self) -> list:
        """[(seconds | None for the whole duration, sigma0)] of one stage's CMA-ES runs."""
        runs = [(h, self.cma.sigma0 if k == 0 else self.cma.sigma0 * self.horizon_sigma)
                for k, h in enumerate(self.horizons)]
        return runs + [(self.duration, self.cma.sigma0 if not runs else self.cma.sigma0 * self.horizon_sigma)]

    def sim_options(self):
        from .engine import SimOptions

        return SimOptions(dt=self.dt)

    def evaluator(self, params, controller, target, duration: float | None, frame_weights=None):
        """The batch evaluator of a fit stage: a :class:`~warpgait.population.BodyEvaluator` on ``device``; inside a
        :class:`~warpgait.lockstep.Lockstep` hub's fit, its :class:`~warpgait.lockstep.LockstepEvaluator` (the
        batches of the hub's fits in shared simulations; same results); with ``shards`` a
        :class:`~warpgait.sweep.ShardedEvaluator` on the process's shared Ray actors."""
        args = (params, controller, target, self.sim_options(), self.loss, self.record_dt, duration)
        if self.shards is None:
            from .lockstep import current

            hub = current()
            if hub is not None:
                return hub.evaluator(*args, device=self.device, frame_weights=frame_weights, schedule=self.schedule)
            return BodyEvaluator(*args, device=self.device, frame_weights=frame_weights, schedule=self.schedule)
        from .sweep.sharded import ShardedEvaluator, shared_pool

        return ShardedEvaluator(*args, device=self.device, frame_weights=frame_weights, schedule=self.schedule,
                                pool=shared_pool(self.shards, self.device))


@dataclass
class BodyFit:
    """The result of fitting one target: the fitted model, its loss and terms, the CMA history, and an
    uncertainty per parameter (σ·sqrt(diag C) of the final CMA distribution, in physical units)."""

    label: str
    model: object
    x: np.ndarray
    loss: float
    terms: dict
    history: list
    evaluations: int
    wall_s: float
    sd: np.ndarray | None
    parameter_names: list
    fell: bool = False
    recording: object = None  # the best candidate's simulated motion (warpgait.recording.Recording)
    target: Target | None = None  # the target on the loss grid


def _stages(spec: ParameterSpec, staged: bool) -> list:
    """(spec, checkpoint suffix, parameterization class) per stage."""
    if not staged or spec.mass_only:
        return [(spec, "", BodyParameters)]
    return [(replace(spec, mass_only=True), "-masses", BodyParameters), (spec, "-inertias", _InertiaOnly)]


def fit_body(label: str, start_model, controller, target: Target, cfg: IdentifyConfig, checkpoint_dir=None,
             progress: bool = True, total_mass: float | None = None, spec: ParameterSpec | None = None,
             initial_state: bool = False) -> BodyFit:
    """Fit ``start_model``'s masses and inertias to ``target`` with CMA-ES (one batched simulation per generation).
    In a staged fit the second stage fits the inertias of the first stage's model, its masses fixed.
    ``total_mass``: the weighed mass every candidate sums to; ``spec``: parameters (default ``cfg.parameters``);
    ``initial_state``: fit the target's initial state (:class:`~warpgait.initial_state.InitialStateParameters`
    around its ``qpos0``/``qvel0``) jointly with the body; the returned ``target`` then carries the fitted state."""
    from pathlib import Path

    from .initial_state import InitialStateParameters
    from .params import CombinedParameters

    model = start_model
    history, evaluations, wall = [], 0, 0.0
    schedule = cfg.horizon_schedule()
    for spec_k, suffix, parameterization in _stages(spec or cfg.parameters, cfg.staged):
        P = parameterization(model, spec_k, total_mass=total_mass if parameterization is BodyParameters else None)
        x = P.x0
        if initial_state:
            P = CombinedParameters(P, InitialStateParameters(model, target.qpos0, target.qvel0))
            x = P.x0
        for seconds, sigma0 in schedule:
            ev = cfg.evaluator(P, controller, target, seconds)
            part = suffix if seconds == cfg.duration else f"{suffix}-{seconds:g}s"
            ck = Path(checkpoint_dir) / f"{label}{part}.ckpt" if checkpoint_dir else None
            res = minimize(lambda X: ev(X).loss, x, replace(cfg.cma, sigma0=sigma0), checkpoint=ck,
                           fall_loss=cfg.loss.fall_value(ev.target.duration),
                           progress=progress, label=f"{label}{part}")
            x = res.x_best
            history += [dict(h, stage=label + part) for h in res.history]
            evaluations += res.evaluations
            wall += res.wall_s
        model = P.models(res.x_best)[0]
        if initial_state:
            q0, v0 = P.initial_state(res.x_best[None])
            target = replace(target, qpos0=q0[0], qvel0=v0[0], meta=dict(target.meta, initial_state="fitted"))
    best = ev(res.x_best[None], record=True)
    sd = None
    if res.covariance_sd is not None:
        sd = np.array([(d["upper"] - d["lower"]) for d in P.describe()]) * res.covariance_sd
    model.name = label
    fitted = ev.target if not initial_state else replace(ev.target, qpos0=target.qpos0, qvel0=target.qvel0)
    return BodyFit(label, model, res.x_best, float(best.loss[0]), best.term_dict(0), history, evaluations, wall,
                   sd, P.names, bool(best.fell[0]), best.recording, fitted)


class _InertiaOnly(BodyParameters):
    """Stage 2 of a staged fit: masses fixed at the model's, inertias fitted."""

    def __init__(self, model, spec, total_mass=None):
        super().__init__(model, replace(spec, mass_cv=1e-9, allowance={}, mass_bounds={}))
        keep = [s for s, (g, k) in enumerate(self.slots) if k > 0]
        self.slots = [self.slots[s] for s in keep]
        self.names = [self.names[s] for s in keep]


# ---- targets -------------------------------------------------------------------------------------

def start_after_contact(time: np.ndarray, side: np.ndarray, settle: float, step_duration: float,
                        earliest: float = 0.0, stance: int | None = 0) -> tuple:
    """Where a target starts: ``settle`` seconds after the first foot contact at or after ``earliest`` [s] (of
    the ``stance`` side, 0 left / 1 right, or either with None), and the controller's phase there
    (settle / step_duration, at most 0.45: before a contact may end the step). A capture's initial velocities are
    worst at a contact (measured on synthetic Kinect of the canonical walk: joint velocities 1.0–1.9 rad/s RMS
    off within a frame of heel strike, 0.4–0.6 a few frames later), so the walk starts a little into the step.
    Returns (frame, phase) or None when there is no such contact."""
    onsets = [f for f in range(1, len(side)) if side[f] >= 0 and side[f] != side[f - 1] and time[f] >= earliest
              and (stance is None or side[f] == stance)]
    if not onsets:
        return None
    f0 = onsets[0]
    f = int(np.searchsorted(time, time[f0] + settle - 1e-9))
    f = min(f, len(time) - 2)
    phase = float(min((time[f] - time[f0]) / max(step_duration, 1e-9), 0.45))
    return f, phase


def step_duration_of(controller) -> float:
    """A controller's typical step [s]: the median duration of its FSM states."""
    return float(np.median([st.duration for st in controller.states]))


def capture_target(cap: PreparedCapture, start_frame: int | None = None, name: str = "capture",
                   settle: float = 0.0, step_duration: float = 0.5) -> Target:
    """The capture as a target, starting at ``start_frame`` or (default) ``settle`` seconds after the first
    left-foot contact (:func:`start_after_contact`; its controller phase with it), its initial state from the
    capture (lowered onto the ground, central-difference velocities)."""
    from .convert import initial_state
    from .loss import stance_side

    side = stance_side(cap.calibrated.time, cap.stance)
    phase = 0.0
    if start_frame is None:
        found = start_after_contact(cap.calibrated.time, side, settle, step_duration)
        if found is None:
            raise WarpgaitError(f"{cap.path}: no left-foot contact found to start from")
        start_frame, phase = found
    q0, v0 = initial_state(cap.model, cap.calibrated.time, cap.qpos, start_frame)
    qpos = cap.qpos[start_frame:].copy()
    qpos[:, 1] += q0[1] - qpos[0, 1]  # the whole motion lowered as its initial state was (feet on the floor)
    t = Target.from_qpos(cap.model, cap.calibrated.time[start_frame:], qpos, side[start_frame:], q0, v0, name=name)
    t.meta.update(source=cap.path, start_frame=int(start_frame), start_time_s=float(cap.calibrated.time[start_frame]))
    if cap.ground_forces is not None:  # measured per foot: the loss's grf term counts
        t.grf = np.array(cap.ground_forces[start_frame:], float)
    t.start_stance = int(side[start_frame]) if side[start_frame] >= 0 else 0
    t.start_phase = phase
    return t


# ---- controller calibration (stage 0) ------------------------------------------------------------

def calibrate_controller(names, start_model, target: Target, cfg: IdentifyConfig, checkpoint=None,
                         progress: bool = True):
    """Fit the canonical walk's adjustments ``names`` (within ±25 % of their search ranges around the canonical
    values) so that ``start_model`` walks ``target`` with the lowest loss. Returns (controller, result)."""
    from .engine import Engine
    from .loss import DeviceLoss
    from .walks import ADJUSTMENT_BOUNDS, ADJUSTMENTS, canonical_walk

    names = list(names)
    lo = np.array([max(ADJUSTMENT_BOUNDS[n][0], ADJUSTMENTS[n] - 0.25 * np.ptp(ADJUSTMENT_BOUNDS[n])) for n in names])
    hi = np.array([min(ADJUSTMENT_BOUNDS[n][1], ADJUSTMENTS[n] + 0.25 * np.ptp(ADJUSTMENT_BOUNDS[n])) for n in names])
    x0 = (np.array([ADJUSTMENTS[n] for n in names]) - lo) / (hi - lo)
    tgt = target.resampled(cfg.record_dt, cfg.duration)

    def controllers(X):
        return [canonical_walk({n: float(lo[i] + x[i] * (hi[i] - lo[i])) for i, n in enumerate(names)}) for x in X]

    def evaluate(X):
        eng = Engine(start_model, cfg.sim_options(), device=cfg.device, worlds=len(X), controller=controllers(X),
                     schedule=cfg.schedule)
        eng.reset(tgt.qpos0, tgt.qvel0)
        eng.set_controller_state(stance=tgt.start_stance, phase=tgt.start_phase)
        dl = DeviceLoss(eng, [tgt] * len(X), cfg.loss, cfg.record_dt)
        return dl(eng.simulate_on_device(dl.seconds, cfg.record_dt))[0]

    ccfg = replace(cfg.cma, generations=cfg.calibrate_generations, restarts=0, sigma0=0.1)
    res = minimize(evaluate, x0, ccfg, checkpoint=checkpoint, progress=progress, label="controller")
    return controllers([res.x_best])[0], res


# ---- differences ---------------------------------------------------------------------------------

def model_difference(healthy, pathological, sd_h=None, sd_p=None, names_h=None) -> list:
    """Per body: Δmass [kg], the COM shift [m, body frame] and Δ inertia [kg·m²] — the diagonal (xx, yy, zz) of the
    difference of the inertia tensors about each model's COM in the body frame (principal moments would be
    compared in whatever order each model's principal axes come in) — pathological − healthy, with 1-σ
    uncertainties combined from the two fits' final CMA distributions where given."""
    rows = []
    sd_map = {}
    if sd_h is not None and sd_p is not None and names_h is not None:
        for name, a, b in zip(names_h, sd_h, sd_p):
            sd_map[name] = float(math.hypot(a, b))
    for bh, bp in zip(healthy.bodies, pathological.bodies):
        key = next((k for k in sd_map if bh.name in k.split(":")[0].split("+") and k.endswith(":mass")), None)
        rows.append({"body": bh.name, "mass_healthy_kg": bh.mass, "mass_pathological_kg": bp.mass,
                     "dmass_kg": bp.mass - bh.mass, "dmass_sd_kg": sd_map.get(key),
                     "dcom_m": (np.asarray(bp.com, float) - np.asarray(bh.com, float)).tolist(),
                     "dinertia_kgm2": np.diag(bp.inertia_matrix() - bh.inertia_matrix()).tolist()})
    return rows


# ---- the method: initial states, healthy fit, change -------------------------------------------

def _is_symmetric(model) -> bool:
    """Every ``_l``/``_r`` pair of bodies has equal mass and principal inertias."""
    names = model.body_names
    for b in model.bodies:
        if b.name.endswith("_l") and b.name[:-2] + "_r" in names:
            o = model.body(b.name[:-2] + "_r")
            if not (np.isclose(b.mass, o.mass) and np.allclose(b.inertia, o.inertia)):
                return False
    return True


def healthy_spec(cfg: IdentifyConfig) -> ParameterSpec:
    """The healthy fit's parameters: ``cfg.parameters`` without the added-weight allowance (unless
    ``healthy_allowance``)."""
    spec = cfg.parameters if cfg.healthy_allowance else replace(cfg.parameters, allowance={})
    return replace(spec, symmetric=True) if cfg.healthy_symmetric else spec


def _with_initial_state(label, model, controller, target, cfg, checkpoint_dir, progress, log):
    from pathlib import Path

    from .initial_state import fit_initial_state

    if not cfg.initial_state:
        return target, None
    ck = Path(checkpoint_dir) / f"{label}-initial-state.ckpt" if checkpoint_dir else None
    fit = fit_initial_state(model, controller, target, cfg, cfg.initial_state_seconds, checkpoint=ck,
                            progress=progress, label=f"{label}-initial-state")
    log(f"{label}: initial state fitted (loss over {fit.seconds:g} s {fit.loss_before:.4g} -> {fit.loss_after:.4g}; "
        f"sideways drift {fit.drift_before['difference_mps']:+.4f} -> {fit.drift_after['difference_mps']:+.4f} m/s "
        "against the target)")
    return fit.target, fit


def fit_healthy(start, controller, target, cfg: IdentifyConfig, weighed_kg: float | None = None,
                checkpoint_dir=None, progress: bool = True, log=print) -> tuple:
    """(BodyFit, InitialStateFit | None) of the healthy walk: its initial state, then its body (the stage of
    :func:`identify_pair`, callable alone so that several pathological walks can share one healthy fit)."""
    tgt, state = _with_initial_state("healthy", start, controller, target, cfg, checkpoint_dir, progress, log)
    spec = healthy_spec(cfg)
    if spec.symmetric and not _is_symmetric(start):
        log("healthy fit: the start model's left and right segments differ; fitting them independently")
        spec = replace(spec, symmetric=False)
    fit = fit_body("healthy", start, controller, tgt, cfg, checkpoint_dir, progress, total_mass=weighed_kg,
                   spec=spec, initial_state=cfg.initial_state and cfg.healthy_joint_state)
    return fit, state


def identify_pair(start, controller, targets: dict, cfg: IdentifyConfig, weighed: dict | None = None,
                  checkpoint_dir=None, progress: bool = True, log=print, healthy: "BodyFit | None" = None) -> dict:
    """The identification method (module docstring) on ``targets`` {"healthy": Target (optional),
    "pathological": Target}; ``weighed``: {"healthy": kg, "pathological": kg} (either may be missing).

    Returns {"fits": {key: BodyFit | ChangeFit}, "initial_states": {key: InitialStateFit | None}, "difference":
    rows per body (``model_difference`` keys plus ``dmass_sd_kg`` from the bootstrap, ``distinguishable``)}.
    ``healthy``: an earlier healthy fit to reuse (its target is then not needed)."""
    from .change import fit_change

    weighed = weighed or {}
    fits, states = {}, {}
    base = start
    if healthy is not None:
        fits["healthy"], states["healthy"] = healthy, None
        base = healthy.model
    elif "healthy" in targets:
        fits["healthy"], states["healthy"] = fit_healthy(start, controller, targets["healthy"], cfg,
                                                         weighed.get("healthy"), checkpoint_dir, progress, log)
        base = fits["healthy"].model
    tgt = targets["pathological"]
    if cfg.change != "sparse":  # the sparse change fit fits the initial state jointly with the added masses
        tgt, states["pathological"] = _with_initial_state("pathological", base, controller, tgt, cfg,
                                                          checkpoint_dir, progress, log)
    if cfg.change == "sparse":
        added = None
        if "pathological" in weighed:
            ref = weighed.get("healthy", base.total_mass)
            added = weighed["pathological"] - ref
            if not added > 0:
                raise OptionError(f"--weighed: the pathological mass ({weighed['pathological']} kg) must exceed the "
                                  f"healthy one ({ref} kg) for the sparse change fit (change = \"free\" fits any)")
        ch = fit_change("pathological", base, controller, tgt, cfg, total_added=added,
                        checkpoint_dir=checkpoint_dir, progress=progress)
        fits["pathological"] = ch
        rows = model_difference(base, ch.model)
        for r in rows:
            r["dmass_sd_kg"] = None if ch.sd is None else ch.sd[r["body"]]
            r["distinguishable"] = None if ch.distinguishable is None else ch.distinguishable[r["body"]]
            r["position_fraction"] = ch.position.get(r["body"])
        uncertainty = (f"SD over {cfg.bootstrap} step-bootstrap replicas of the change fit (the healthy fit held "
                       "fixed); distinguishable: |dmass| > 2 SD") if ch.sd is not None else "none (bootstrap = 0)"
    else:
        fits["pathological"] = fit_body("pathological", start, controller, tgt, cfg, checkpoint_dir, progress,
                                        total_mass=weighed.get("pathological"))
        ref = fits.get("healthy")
        p = fits["pathological"]
        rows = model_difference(base, p.model, None if ref is None else ref.sd, p.sd, p.parameter_names)
        for r in rows:
            r["cma_spread_kg"] = r.pop("dmass_sd_kg")
            r["dmass_sd_kg"] = None
            r["distinguishable"] = None
        uncertainty = "none: cma_spread_kg is the final CMA-ES distribution's spread, not the result's uncertainty"
    return {"fits": fits, "initial_states": states, "difference": rows, "uncertainty": uncertainty}


__all__ = ["IdentifyConfig", "BodyFit", "fit_body", "fit_healthy", "prepare_capture", "capture_target", "start_after_contact",
           "step_duration_of", "calibrate_controller",
           "model_difference", "identify_pair", "healthy_spec"]
