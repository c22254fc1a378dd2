"""Several sensors, one walk: captures of one walk on a common clock → one capture in the first one's frame.

A walkway watched by several Kinects gives one file per sensor, each covering a stretch of the walk, on one
clock but each in its own coordinate frame (the pathological-gait dataset: six files per walk, 1&2, 3&4, 5&6
side by side down the walkway, consecutive pairs overlapping by about a second). :func:`fuse_captures`:

1. **clock** — a clock that wraps (the pathological-gait files count seconds within the minute) is first
   continued across the wrap (:func:`unwrap_clock`); then the captures' time ranges [s] must overlap or abut
   (gap ≤ ``max_gap``) in one chain; a capture whose times join no other's (a file of another walk, another
   clock) → :class:`CaptureError` naming it.
2. **noise** — each capture's per-landmark noise SD σ per source frame [m], measured by
   :func:`~warpgait.capture.noise.measured_noise` on the capture resampled at its own frame rate (landmarks it
   cannot measure get the capture's median, else ``default_noise``).
3. **pairs** — for each pair overlapping by ≥ ``min_overlap`` s, the second capture is linearly interpolated
   at the first one's frames in the overlap (where its bracketing frames are ≤ ``max_gap`` apart) and the RMS
   3-D landmark distance between them is the residual *before* registration.
4. **register** — each view's vertical is found as :func:`~warpgait.capture.calibrate.calibrate` finds it (feet →
   head, made orthogonal to the pelvis's trajectory line: :func:`~warpgait.capture.calibrate.vertical`) and turned
   onto the first view's, so the pair fits below turn about that common vertical alone (4 degrees of freedom,
   ``level``, the default): landmarks matched over a second of walking at the sensors' far edges pin a pair's
   tilt down poorly — on the pathological sample's human1_antalgic2, full fits tilted sensors 3–6 by ~9° against
   1–2, the fused floor fell 0.5 m along the walkway, and stance detection found 4 steps in 7.4 s (12 leveled).
   Then per overlapping pair, the rigid transform x_first = R·x_second + t minimising
   Σ w‖x_first − R x_second − t‖² over the matched landmarks (weighted Kabsch: the weighted centroids give t, the
   rotation is :meth:`scipy.spatial.transform.Rotation.align_vectors` of the centred points; leveled, the
   weighted least-squares turn about the vertical of the leveled points), with weights
   w = 1/(σ_first² + σ_second²) (an inferred sample's variance ×``inferred_variance``) times a Tukey bisquare
   weight of the residual, iterated (IRLS) so that mis-tracked landmarks (a swapped leg, a lost hand) do not pull
   the fit; the bisquare's cut-off is ``4.5``× the per-axis residual scale, read robustly as the median residual
   norm / 1.538 (the median of a χ with 3 degrees of freedom). The residual *after* is the same RMS with the
   transform applied. Then the chain: the overlap graph's maximum-overlap spanning tree
   (:func:`scipy.sparse.csgraph.minimum_spanning_tree` of 1/overlap) rooted at the first capture, the pair
   transforms composed along it, so every capture lands in the first capture's frame. A capture that overlaps
   none cannot be registered → :class:`CaptureError` naming it, unless ``registered=True`` (the frames already
   agree: identity transforms). A pair whose median landmark distance after registration stays above
   ``max_residual`` [m] does not show the same person doing the same thing → :class:`CaptureError` naming both
   files (on the 12 real walks the median is 0.03–0.14 m; a walk the other way 0.35 m; a walk merely shifted in
   time by a fraction of a step, 0.06–0.08 m, is not caught).
5. **fuse** — a uniform grid at the captures' median frame interval spanning them all; per grid time and
   landmark, each view covering it (interpolated, in the first frame) counts with the inverse of its variance
   σ²·((1 − u)² + u²) (linear interpolation a fraction u between two frames averages their noise; inferred
   ×``inferred_variance``; missing: weight 0), times a linear ramp over the first and last ``taper`` seconds of
   each view's span so that a view entering or leaving does not put a step into the trajectory; the fused
   landmark is the weighted mean, its variance 1/Σw (two equal views: σ/√2). Tracking state: the best of the
   contributing views. Grid times no view covers are NaN (not tracked) for :func:`~warpgait.capture.clean.clean`
   to fill or cut.

The fused capture's noise is measured again with the same estimator (it is uniformly sampled; the resampling of
each view onto the grid colours its noise a little, which the estimator reads as white); so that before and
after compare like with like, the report also gives each view's noise resampled onto the grid
(``noise_on_grid_m``) and, per pair, the median noise of each view and of the fused capture inside the overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial.transform import Rotation

from .calibrate import vertical
from .clean import clean
from .kinect import INFERRED, NOT_TRACKED
from .noise import measured_noise
from .recording import Capture, CaptureError

#: median of a χ distribution with 3 degrees of freedom (the norm of a 3-D standard normal vector)
_CHI3_MEDIAN = 1.5382
#: Tukey bisquare cut-off in per-axis residual SDs
_TUKEY_C = 4.5


@dataclass
class FusionReport:
    """What :func:`fuse_captures` did; :meth:`to_dict` is JSON-able.

    Attributes:
        inputs: per input capture: ``file`` (its source), ``time_s`` [start, end] on the common clock,
            ``frames``, ``clock_unwrapped`` (its times continued across the clock's wrap, :func:`unwrap_clock`),
            ``noise_m`` {landmark: σ per source frame [m]} (what the fusion weighed it with),
            ``noise_on_grid_m`` (the same view resampled onto the fused grid, measured like the fused capture),
            ``transform`` (to the first capture's frame: ``rotation`` 3×3, ``translation`` [m], ``rotation_deg``)
            and ``registered_via`` (the capture it was registered to; None for the first).
        pairs: per overlapping pair (first, second): ``overlap_s``, ``matched`` landmark samples,
            ``residual_before_m`` / ``residual_after_m`` (RMS 3-D landmark distance [m], before and after
            applying the pair's transform), ``residual_after_median_m`` (median distance after, what
            ``max_residual`` bounds), ``inlier_fraction`` (bisquare weight > 0), ``transform`` (second's
            frame → first's), ``in_chain`` (used to place a capture) and ``noise_in_overlap_m`` (median over
            landmarks of each view's and the fused capture's noise inside the overlap [m], where measurable).
        noise_after_m: {landmark: σ [m]} of the fused capture (same estimator).
        duration_s, frames, dt_s: the fused capture's span [s], frame count and grid interval [s].
        registered: True when the caller declared the frames already registered (identity transforms).
        leveled: True when the pair fits turned about the views' common vertical only (each input's
            ``vertical``: its up direction in its own frame).
    """

    inputs: list = field(default_factory=list)
    pairs: list = field(default_factory=list)
    noise_after_m: dict = field(default_factory=dict)
    duration_s: float = 0.0
    frames: int = 0
    dt_s: float = 0.0
    registered: bool = False
    leveled: bool = False

    def to_dict(self) -> dict:
        return _jsonable({"inputs": self.inputs, "pairs": self.pairs, "noise_after_m": self.noise_after_m,
                          "noise_before_median_m": [_median(i["noise_m"]) for i in self.inputs],
                          "noise_after_median_m": _median(self.noise_after_m),
                          "duration_s": self.duration_s, "frames": self.frames, "dt_s": self.dt_s,
                          "registered": self.registered, "leveled": self.leveled})


def _median(d: dict) -> float | None:
    v = np.array([x for x in d.values() if x is not None and np.isfinite(x)], float)
    return float(np.median(v)) if len(v) else None


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _name(capture: Capture) -> str:
    return capture.source or "capture"


def _has_person(capture: Capture) -> bool:
    seen = np.all(np.isfinite(capture.positions), axis=2) & (capture.tracking != NOT_TRACKED)
    return int(seen.any(axis=1).sum()) >= 2


def _noise(capture: Capture, default: float) -> np.ndarray:
    """(J,) σ per source frame [m]: measured at the capture's own frame rate, gaps filled as clean() does."""
    dt = float(np.median(np.diff(capture.time)))
    try:
        sigma = measured_noise(clean(capture, dt=dt))
    except CaptureError:
        sigma = np.full(len(capture.joint_names), np.nan)
    fill = np.nanmedian(sigma) if np.isfinite(sigma).any() else default
    return np.where(np.isfinite(sigma), sigma, fill)


def _resample(capture: Capture, t: np.ndarray, max_gap: float) -> tuple:
    """Linear interpolation of ``capture`` at times ``t`` (T,): positions (T, J, 3) (NaN outside its span, across
    gaps > ``max_gap`` s, or where a bracketing sample is missing), tracking (T, J) (the worse of the two
    bracketing frames; 0 where missing) and the variance factor (1 − u)² + u² (T,) of the interpolation."""
    src_t = np.asarray(capture.time, float)
    P = np.asarray(capture.positions, float)
    S = len(src_t)
    hi = np.clip(np.searchsorted(src_t, t, side="left"), 1, S - 1)
    lo = hi - 1
    span = src_t[hi] - src_t[lo]
    u = np.clip((t - src_t[lo]) / span, 0.0, 1.0)
    inside = (t >= src_t[0] - 1e-9) & (t <= src_t[-1] + 1e-9) & (span <= max_gap + 1e-9)
    pos = (1.0 - u)[:, None, None] * P[lo] + u[:, None, None] * P[hi]
    # exact hits on a frame take it alone (its neighbour may be missing)
    at_lo = np.isclose(t, src_t[lo], atol=1e-9)
    at_hi = np.isclose(t, src_t[hi], atol=1e-9)
    pos[at_lo] = P[lo[at_lo]]
    pos[at_hi] = P[hi[at_hi]]
    trk = np.minimum(capture.tracking[lo], capture.tracking[hi]).astype(np.int8)
    trk[at_lo] = capture.tracking[lo[at_lo]]
    trk[at_hi] = capture.tracking[hi[at_hi]]
    u = np.where(at_lo | at_hi, 0.0, u)
    ok = inside[:, None] & np.all(np.isfinite(pos), axis=2) & (trk != NOT_TRACKED)
    pos[~ok] = np.nan
    trk[~ok] = NOT_TRACKED
    return pos, trk, (1.0 - u) ** 2 + u ** 2


def _apply(R: np.ndarray, t: np.ndarray, P: np.ndarray) -> np.ndarray:
    return P @ R.T + t


def _turn_about(a: np.ndarray, b: np.ndarray, w: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The rotation about the unit ``axis`` that best maps the centred points ``b`` onto ``a`` (weighted least
    squares: the angle whose tangent is Σw (b × a)·n / Σw (a·b − (a·n)(b·n)))."""
    cross = np.sum(w * (np.cross(b, a) @ axis))
    dot = np.sum(w * (np.sum(a * b, axis=1) - (a @ axis) * (b @ axis)))
    return Rotation.from_rotvec(np.arctan2(cross, dot) * axis).as_matrix()


def robust_rigid_fit(a: np.ndarray, b: np.ndarray, w: np.ndarray, iterations: int = 10,
                     axis: np.ndarray | None = None) -> tuple:
    """(R (3, 3), t (3,), robust weights (N,)) of the rigid map a ≈ R·b + t for matched points ``a``, ``b``
    (N, 3) [m] with prior weights ``w`` (N,) > 0: weighted Kabsch (``Rotation.align_vectors`` about the weighted
    centroids; with a unit ``axis``, the rotation about that axis alone: both point sets already share it as their
    vertical) iterated with Tukey bisquare weights of the residual norms (module docstring)."""
    rho = np.ones(len(a))
    R, t = np.eye(3), np.zeros(3)
    for it in range(iterations + 1):
        ww = w * rho
        keep = ww > 0
        if keep.sum() < 3:
            break
        ca = np.average(a[keep], axis=0, weights=ww[keep])
        cb = np.average(b[keep], axis=0, weights=ww[keep])
        if axis is None:
            rot, _ = Rotation.align_vectors(a[keep] - ca, b[keep] - cb, weights=ww[keep])
            R_new = rot.as_matrix()
        else:
            R_new = _turn_about(a[keep] - ca, b[keep] - cb, ww[keep], axis)
        t_new = ca - R_new @ cb
        converged = it > 0 and np.abs(R_new - R).max() < 1e-9 and np.abs(t_new - t).max() < 1e-9
        R, t = R_new, t_new
        if converged or it == iterations:
            break
        r = np.linalg.norm(a - _apply(R, t, b), axis=1)
        scale = max(float(np.median(r)) / _CHI3_MEDIAN, 1e-6)
        x = r / (_TUKEY_C * scale)
        rho = np.where(x < 1.0, (1.0 - x ** 2) ** 2, 0.0)
    return R, t, rho


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))) if len(a) else float("nan")


def _transform_dict(R: np.ndarray, t: np.ndarray) -> dict:
    return {"rotation": R.tolist(), "translation_m": t.tolist(),
            "rotation_deg": float(np.degrees(Rotation.from_matrix(R).magnitude()))}


def _window_noise(capture: Capture, t0: float, t1: float) -> float | None:
    """Median over landmarks of the noise of ``capture`` inside [t0, t1] (None: too short to measure)."""
    idx = np.nonzero((capture.time >= t0 - 1e-9) & (capture.time <= t1 + 1e-9))[0]
    if len(idx) < 16:
        return None
    return _median(dict(enumerate(measured_noise(capture.subset(idx)))))


#: clock period [s] of each reader format whose timestamps wrap: the pathological-gait files' time is seconds
#: within the minute (human1_antalgic2_SkeletonData5 runs 59.946, 59.979, 0.013, 0.046, …)
WRAPPING_CLOCKS = {"pathological-tsv": 60.0}


def unwrap_clock(captures: list, period: float) -> tuple:
    """(captures, names of those changed) on a clock that wraps every ``period`` s (each time read modulo the
    period, so a file whose reader already continued it across a wrap joins files that start after it): the
    times of all of them, as points on a circle of circumference ``period``, are cut at their largest empty arc
    and continued from there (t → start + (t − start) mod period), each capture re-sorted by its new times. A
    walk of a few seconds leaves one large arc, so the cut is unambiguous; where the largest arc is the one
    across 0 nothing changes."""
    allt = np.sort(np.concatenate([np.mod(np.asarray(c.time, float), period) for c in captures]))
    gaps = np.diff(np.concatenate([allt, [allt[0] + period]]))
    start = allt[(int(np.argmax(gaps)) + 1) % len(allt)]
    out, changed = [], []
    for c in captures:
        t = start + np.mod(np.asarray(c.time, float) - start, period)
        if np.allclose(t, c.time):
            out.append(c)
            continue
        order = np.argsort(t, kind="stable")
        out.append(Capture(t[order], c.positions[order], c.tracking[order], c.frame, c.joint_names, c.source,
                           dict(c.report, clock_unwrapped_s=period)))
        changed.append(_name(c))
    return out, changed


def on_common_clock(captures: list, clock_period: float | str | None = "auto") -> tuple:
    """(captures, names of those changed): the captures of one walk with their times continued across the clock's
    wraps (:func:`unwrap_clock`); ``clock_period`` as :func:`fuse_captures`'s."""
    caps = list(captures)
    if clock_period == "auto":
        fmts = {c.report.get("format") for c in caps}
        fmt = fmts.pop() if len(fmts) == 1 else None
        clock_period = WRAPPING_CLOCKS.get(fmt)
        # the reader already continued a file's own times across its wraps (they may pass the period, as a
        # file that starts at 59.8 s does); the set is unwrapped jointly when each file spans less than one period
        if clock_period is not None and not all(c.time[0] >= 0 and c.time[-1] - c.time[0] < clock_period
                                                for c in caps):
            clock_period = None
    if clock_period is None or len(caps) < 2:
        return caps, []
    return unwrap_clock(caps, float(clock_period))


def fuse_captures(captures: list, registered: bool = False, min_overlap: float = 0.3, max_gap: float = 0.25,
                  max_residual: float = 0.25, taper: float = 0.25, inferred_variance: float = 4.0,
                  default_noise: float = 0.015, dt: float | None = None, clock_period: float | str | None = "auto",
                  level: bool = True) -> tuple:
    """(fused Capture, :class:`FusionReport`) of ``captures`` of one walk on a common clock (module docstring).

    Args:
        captures: the sensors' captures (positions (F_k, J, 3) [m], time (F_k,) [s] on one clock, same joints
            and frame kind); the fused capture is in ``captures[0]``'s frame.
        registered: True: the frames already agree (no registration; captures may then merely abut).
        min_overlap: [s] of common time for a pair to be registered.
        max_gap: [s] longest interval between two frames interpolated across; also how far apart two captures'
            time ranges may be and still continue one another.
        max_residual: [m] largest median landmark distance after registration of a pair before it is refused.
        taper: [s] weight ramp at each end of a view's span.
        inferred_variance: variance multiplier of an inferred sample.
        default_noise: [m] σ assumed for a capture whose noise cannot be measured at all.
        dt: [s] fused grid interval (default: the median frame interval of the inputs).
        clock_period: [s] the clock wraps every so many seconds (:func:`unwrap_clock`); "auto": the reader
            format's (:data:`WRAPPING_CLOCKS`) when every capture is of one such format, starts at t ≥ 0 and
            spans less than one period (a file's own wraps are already continued by its reader, so its times
            may pass the period); None: the clock does not wrap.
        level: the pair fits turn only about the common vertical (module docstring, step 4); False: full
            6-degree-of-freedom fits.

    A single capture is returned as it is (with its report). Raises :class:`CaptureError` naming the file."""
    caps = list(captures)
    if not caps:
        raise CaptureError("fuse_captures: no captures given")
    for c in caps:
        if c.num_frames < 2 or not _has_person(c):
            raise CaptureError(f"{_name(c)}: no person in it (no landmark tracked in at least 2 frames)")
        if c.joint_names != caps[0].joint_names:
            raise CaptureError(f"{_name(c)}: its joints differ from those of {_name(caps[0])}")
        if c.frame != caps[0].frame:
            raise CaptureError(f"{_name(c)}: coordinate frame {c.frame!r} differs from {_name(caps[0])}'s "
                               f"{caps[0].frame!r}")
    caps, unwrapped = on_common_clock(caps, clock_period)
    n = len(caps)
    J = len(caps[0].joint_names)
    names = list(caps[0].joint_names)
    spans = np.array([[float(c.time[0]), float(c.time[-1])] for c in caps])
    sigma = [_noise(c, default_noise) for c in caps]
    inputs = [{"file": _name(c), "time_s": spans[k].tolist(), "frames": int(c.num_frames),
               "clock_unwrapped": _name(c) in unwrapped, "noise_m": dict(zip(names, sigma[k].tolist()))}
              for k, c in enumerate(caps)]
    if n == 1:
        inputs[0].update(transform=_transform_dict(np.eye(3), np.zeros(3)), registered_via=None)
        c = caps[0]
        rep = FusionReport(inputs, [], dict(inputs[0]["noise_m"]), float(c.time[-1] - c.time[0]), c.num_frames,
                           float(np.median(np.diff(c.time))), registered)
        return c, rep

    # 1. one clock: time ranges overlapping or continuing one another
    overlap = np.minimum(spans[:, None, 1], spans[None, :, 1]) - np.maximum(spans[:, None, 0], spans[None, :, 0])
    np.fill_diagonal(overlap, -np.inf)
    joined = overlap >= -max_gap
    n_comp, label = connected_components(csr_matrix(joined.astype(float)), directed=False)
    if n_comp > 1:
        main = label[0]
        other = next(k for k in range(n) if label[k] != main)
        raise CaptureError(f"{_name(caps[other])}: its times ({spans[other, 0]:.3f}–{spans[other, 1]:.3f} s) "
                           f"neither overlap nor continue those of {_name(caps[0])} and the captures chained to it "
                           "(another walk, or not on the same clock?)")

    # each view's vertical, turned onto the first one's: the pair fits then turn about it alone
    ups = None
    if level and not registered:
        try:
            ups = [vertical(c) for c in caps]
        except CaptureError:
            ups = None
    lev = [np.eye(3) if ups is None else Rotation.align_vectors([ups[0]], [ups[k]])[0].as_matrix()
           for k in range(n)]
    if ups is not None:
        for k in range(n):
            inputs[k]["vertical"] = ups[k].tolist()

    # 2.–4. pairs: residual before, robust rigid fit, residual after
    pairs, fits = [], {}
    for i in range(n):
        for j in range(i + 1, n):
            if overlap[i, j] < min_overlap:
                continue
            a_cap, b_cap = caps[i], caps[j]
            sel = (a_cap.time >= spans[j, 0]) & (a_cap.time <= spans[j, 1])
            ta = a_cap.time[sel]
            pa, sa = a_cap.positions[sel], a_cap.tracking[sel]
            pb, sb, fb = _resample(b_cap, ta, max_gap)
            ok = np.all(np.isfinite(pa), axis=2) & (sa != NOT_TRACKED) & np.isfinite(pb[..., 0])
            if ok.sum() < 3 * J:
                continue
            jj = np.broadcast_to(np.arange(J), ok.shape)[ok]
            var = (sigma[i][jj] ** 2 * np.where(sa[ok] == INFERRED, inferred_variance, 1.0)
                   + sigma[j][jj] ** 2 * np.broadcast_to(fb[:, None], ok.shape)[ok]
                   * np.where(sb[ok] == INFERRED, inferred_variance, 1.0))
            A, B = pa[ok], pb[ok]
            before = _rms(A, B)
            if registered:
                R, t, rho = np.eye(3), np.zeros(3), np.ones(len(A))
            elif ups is not None:  # a' = L_i a ≈ R_v L_j b + t_v  ⇒  a ≈ L_iᵀ R_v L_j b + L_iᵀ t_v
                R_v, t_v, rho = robust_rigid_fit(A @ lev[i].T, B @ lev[j].T, 1.0 / var, axis=ups[0])
                R, t = lev[i].T @ R_v @ lev[j], lev[i].T @ t_v
            else:
                R, t, rho = robust_rigid_fit(A, B, 1.0 / var)
            after = _rms(A, _apply(R, t, B))
            after_median = float(np.median(np.linalg.norm(A - _apply(R, t, B), axis=1)))
            fits[(i, j)] = (R, t)
            pairs.append({"first": _name(a_cap), "second": _name(b_cap), "index": [i, j],
                          "overlap_s": float(overlap[i, j]), "matched": int(len(A)),
                          "residual_before_m": before, "residual_after_m": after,
                          "residual_after_median_m": after_median,
                          "inlier_fraction": float(np.mean(rho > 0)), "transform": _transform_dict(R, t),
                          "in_chain": False})

    # the chain: maximum-overlap spanning tree of the overlap graph, rooted at the first capture
    transforms = [None] * n
    via = [None] * n
    transforms[0] = (np.eye(3), np.zeros(3))
    if registered:
        transforms = [(np.eye(3), np.zeros(3))] * n
    else:
        G = np.zeros((n, n))
        for (i, j) in fits:
            G[i, j] = 1.0 / max(overlap[i, j], 1e-6)
        tree = minimum_spanning_tree(csr_matrix(G))
        tree = tree + tree.T
        order, pred = breadth_first_order(tree, 0, directed=False, return_predecessors=True)
        for k in order[1:]:
            p = int(pred[k])
            R_pk, t_pk = _pair_transform(fits, p, int(k))  # k's frame → p's frame
            R0p, t0p = transforms[p]
            transforms[k] = (R0p @ R_pk, R0p @ t_pk + t0p)
            via[k] = p
            for pr in pairs:
                if sorted(pr["index"]) == sorted([p, int(k)]):
                    pr["in_chain"] = True
        unplaced = [k for k in range(n) if transforms[k] is None]
        if unplaced:
            k = unplaced[0]
            raise CaptureError(f"{_name(caps[k])}: overlaps no other capture in time by ≥ {min_overlap:g} s "
                               f"({spans[k, 0]:.3f}–{spans[k, 1]:.3f} s), so its frame cannot be registered "
                               "(pass registered=True if the frames already agree)")
    for pr in pairs:
        if pr["residual_after_median_m"] > max_residual:
            raise CaptureError(f"{pr['second']}: does not match {pr['first']} where they overlap in time: median "
                               f"landmark distance {pr['residual_after_median_m']:.3f} m after registration (> "
                               f"{max_residual:g} m; another walk, or not on the same clock?)")
    for k in range(n):
        R, t = transforms[k]
        inputs[k].update(transform=_transform_dict(R, t), registered_via=None if via[k] is None else
                         _name(caps[via[k]]))

    # 5. fuse on a common grid
    step = float(dt) if dt else float(np.median(np.concatenate([np.diff(c.time) for c in caps])))
    t0, t1 = float(spans[:, 0].min()), float(spans[:, 1].max())
    grid = t0 + step * np.arange(int(np.floor((t1 - t0) / step + 1e-9)) + 1)
    num = np.zeros((len(grid), J, 3))
    den = np.zeros((len(grid), J))
    best = np.zeros((len(grid), J), np.int8)
    views = []
    for k, c in enumerate(caps):
        R, t = transforms[k]
        pos, trk, factor = _resample(c, grid, max_gap)
        pos = _apply(R, t, pos)
        views.append((pos, trk))
        var = sigma[k][None, :] ** 2 * factor[:, None] * np.where(trk == INFERRED, inferred_variance, 1.0)
        ramp = np.ones(len(grid))
        if taper > 0:
            ramp = np.clip(np.minimum(grid - spans[k, 0], spans[k, 1] - grid) / taper, 1e-3, 1.0)
        w = np.where(trk != NOT_TRACKED, ramp[:, None] / var, 0.0)
        num += w[..., None] * np.nan_to_num(pos)
        den += w
        best = np.maximum(best, trk)
    with np.errstate(invalid="ignore", divide="ignore"):
        fused_pos = num / den[..., None]
    fused_pos[den == 0] = np.nan
    best[den == 0] = NOT_TRACKED
    base = caps[0]
    report = {"format": "fused", "rows_read": sum(int(c.report.get("rows_read", c.num_frames)) for c in caps),
              "rows_dropped": sum(int(c.report.get("rows_dropped", 0)) for c in caps),
              "dropped": [dict(d, file=_name(c)) for c in caps for d in c.report.get("dropped", [])],
              "fused_from": [_name(c) for c in caps]}
    fused = Capture(grid, fused_pos, best, base.frame, base.joint_names, " + ".join(_name(c) for c in caps),
                    report)
    noise_after = measured_noise(fused)

    # like-with-like noise: each view on the grid, and inside each overlap
    for k, (pos, trk) in enumerate(views):
        inside = np.nonzero((grid >= spans[k, 0] - 1e-9) & (grid <= spans[k, 1] + 1e-9))[0]
        view = Capture(grid[inside], pos[inside], trk[inside], base.frame, base.joint_names, _name(caps[k]))
        inputs[k]["noise_on_grid_m"] = dict(zip(names, measured_noise(view).tolist()))
    for pr in pairs:
        i, j = pr["index"]
        a, b = max(spans[i, 0], spans[j, 0]) + taper, min(spans[i, 1], spans[j, 1]) - taper
        entry = {}
        for key, k in (("first", i), ("second", j)):
            pos, trk = views[k]
            entry[key] = _window_noise(Capture(grid, pos, trk, base.frame, base.joint_names), a, b)
        entry["fused"] = _window_noise(fused, a, b)
        entry["window_s"] = [a, b]
        pr["noise_in_overlap_m"] = entry
    fused.report["fusion_summary"] = {"inputs": len(caps), "duration_s": float(grid[-1] - grid[0]),
                                      "frames": int(len(grid))}
    rep = FusionReport(inputs, pairs, dict(zip(names, noise_after.tolist())), float(grid[-1] - grid[0]),
                       int(len(grid)), step, registered, ups is not None)
    return fused, rep


def _pair_transform(fits: dict, p: int, k: int) -> tuple:
    """(R, t) mapping capture ``k``'s frame into capture ``p``'s, from the fitted pair (either order)."""
    if (p, k) in fits:
        return fits[(p, k)]
    R, t = fits[(k, p)]  # p's frame → k's: invert
    return R.T, -R.T @ t


def read_and_fuse(paths, **kw) -> tuple:
    """(Capture, FusionReport | None): one path read as it is; several read with
    :func:`~warpgait.capture.readers.read_capture` and fused by :func:`fuse_captures` (keyword arguments)."""
    from .readers import read_capture

    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if len(paths) == 1:
        return read_capture(paths[0]), None
    return fuse_captures([read_capture(p) for p in paths], **kw)


__all__ = ["FusionReport", "fuse_captures", "on_common_clock", "read_and_fuse", "robust_rigid_fit"]
